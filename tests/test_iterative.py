"""The contact force without theta(0): the integral operator, the preconditioned GMRES solve and
the rule that picks it (trackdeg.core.passes.contact_force_iterative)."""

from __future__ import annotations

import numpy as np
import pytest

from trackdeg.core import passes
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Track, Wheel, hotspot_track
from trackdeg.core.passes import contact_force, solve_pass, solves_iteratively
from trackdeg.core.solution import SolverSettings
from trackdeg.core.structured_kernel import StructuredKernel, ThetaIntegral

RAIL = RAIL_PROFILES["54E1"]
WHEEL = Wheel()
KMH = 1.0 / 3.6

TRACKS = {
    "single (odd N)": lambda: hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25], 4, 8),
    "single (even N)": lambda: hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25], 4, 7),
    "three": lambda: hotspot_track(RAIL, NOMINAL_SUPPORT, [0.6, 0.3, 0.45], 3, 7),
    "class pairs (12)": lambda: hotspot_track(RAIL, NOMINAL_SUPPORT, list(np.linspace(0.3, 0.8, 12)), 5, 10),
    "class space": lambda: Track(
        RAIL, 0.6,
        tuple(NOMINAL_SUPPORT.with_ballast_ratio(r) for r in np.random.default_rng(2).uniform(0.4, 1.5, 13)),
        NOMINAL_SUPPORT,
    ),
}


@pytest.mark.parametrize("name", list(TRACKS))
def test_operator_applies_the_formed_integral(name: str) -> None:
    """ThetaIntegral.matvec(X) equals (sum_k w_k Theta_k) X of StructuredKernel.integral, on
    every Woodbury path, for even and odd N; and the prepared y it re-lays out still serves
    the formed integral (the same numbers)."""
    track = TRACKS[name]()
    nt = harmonic_count(track.n_supports, 2)
    kern = StructuredKernel(track, nt, 120 * KMH)
    rng = np.random.default_rng(5)
    omega = np.sort(rng.uniform(1.0, 3000.0, 37))
    weight = rng.uniform(0.1, 2.0, omega.size)
    prep = kern.prepare(omega, omega / (120 * KMH))
    formed_before = kern.integral(prep, weight)
    op = ThetaIntegral(kern, [(prep, weight)])
    X = rng.normal(size=(3, kern.M)) + 1j * rng.normal(size=(3, kern.M))
    got = op.matvec(X)
    want = X @ formed_before.T
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * np.abs(want).max())
    np.testing.assert_allclose(kern.integral(prep, weight), formed_before, rtol=0,
                               atol=1e-13 * np.abs(formed_before).max())


def test_operator_sums_its_parts() -> None:
    """Nodes split over several parts give the operator of all nodes at once."""
    track = TRACKS["three"]()
    kern = StructuredKernel(track, harmonic_count(track.n_supports, 2), 80 * KMH)
    rng = np.random.default_rng(8)
    omega = np.sort(rng.uniform(1.0, 2000.0, 30))
    w = rng.uniform(0.1, 1.0, 30)
    whole = ThetaIntegral(kern, [(kern.prepare(omega, omega / (80 * KMH)), w)])
    split = ThetaIntegral(kern, [(kern.prepare(omega[s], omega[s] / (80 * KMH)), w[s])
                                 for s in (slice(0, 7), slice(7, 19), slice(19, 30))])
    X = rng.normal(size=(2, kern.M)) + 0j
    np.testing.assert_allclose(split.matvec(X), whole.matvec(X), rtol=1e-12, atol=1e-14 * np.abs(whole.matvec(X)).max())


def _force_rule(monkeypatch: pytest.MonkeyPatch, on: bool) -> None:
    monkeypatch.setattr(passes, "ITERATIVE_MIN_HARMONICS", 0 if on else 10**9)
    monkeypatch.setattr(passes, "ITERATIVE_MIN_WORK", 0 if on else 10**9)


@pytest.mark.parametrize(("name", "kmh", "nh"), [("single (odd N)", 300.0, 2), ("single (even N)", 60.0, 3),
                                                 ("three", 140.0, 2), ("three", 20.0, 4)])
def test_iterative_pass_equals_the_formed_pass(name: str, kmh: float, nh: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same pass with theta(0) formed and solved directly and with the iterative solve: the
    same quadrature nodes, E_i to 1e-11, F_m to 1e-11 of the largest, the static deflection to
    1e-8 (it is a small difference of large harmonics), the uniform-track energy to 1e-12 (the
    same sums in another memory order)."""
    track = TRACKS[name]()
    _force_rule(monkeypatch, False)
    formed = solve_pass(track, WHEEL, kmh * KMH, nh, SolverSettings(), with_uniform=True)
    _force_rule(monkeypatch, True)
    iterative = solve_pass(track, WHEEL, kmh * KMH, nh, SolverSettings(), with_uniform=True)
    assert formed.theta0 is not None  # each took the path asked for
    assert iterative.theta0 is None
    np.testing.assert_array_equal(iterative.quad_theta.omega, formed.quad_theta.omega)
    np.testing.assert_allclose(iterative.energy, formed.energy, rtol=1e-11)
    np.testing.assert_allclose(iterative.F, formed.F, rtol=0, atol=1e-11 * np.abs(formed.F).max())
    assert iterative.static_deflection == pytest.approx(formed.static_deflection, rel=1e-8)
    assert iterative.uniform_energy == pytest.approx(formed.uniform_energy, rel=1e-12)
    # the formed pass's static deflection is its theta(0)'s row 0 times F
    assert formed.static_deflection == pytest.approx(
        float(np.real(-(formed.theta0[formed.nt, :] @ formed.F) / (kmh * KMH))), rel=1e-14)


def test_iterative_force_solves_the_formed_system() -> None:
    """contact_force_iterative returns the F of contact_force on the same nodes, with a
    handful of iterations (the reference track's preconditioner)."""
    track = TRACKS["three"]()
    v = 100 * KMH
    kern = StructuredKernel(track, harmonic_count(track.n_supports, 3), v)
    omega = np.linspace(5.0, 4000.0, 400)
    weight = np.full(omega.size, omega[1] - omega[0])
    prep = kern.prepare(omega, omega / v)
    A = kern.integral(prep, weight)
    theta0 = (A + np.conj(A[::-1, ::-1])) / (2.0 * np.pi)
    Omega = 2.0 * np.pi * v / track.period_length
    want = contact_force(theta0, kern.lay.n, WHEEL, v, Omega)
    got = passes.contact_force_iterative(ThetaIntegral(kern, [(prep, weight)]), kern.lay.n, WHEEL, v, Omega)
    assert got is not None
    F, theta0_F, iterations = got
    np.testing.assert_allclose(F, want, rtol=0, atol=1e-11 * np.abs(want).max())
    assert theta0_F == pytest.approx(complex(theta0[kern.lay.nt, :] @ want), rel=1e-9)
    assert 1 <= iterations <= 60


def test_stalled_gmres_falls_back_to_the_formed_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    """GMRES that cannot reach ITERATIVE_ACCEPT (here: one iteration allowed) returns None, and
    the pass forms theta(0) and solves directly: the same numbers as the formed pass."""
    track = TRACKS["three"]()
    _force_rule(monkeypatch, False)
    formed = solve_pass(track, WHEEL, 140 * KMH, 2, SolverSettings())
    _force_rule(monkeypatch, True)
    monkeypatch.setattr(passes, "ITERATIVE_MAX_ITERATIONS", 1)
    fallback = solve_pass(track, WHEEL, 140 * KMH, 2, SolverSettings())
    assert fallback.theta0 is not None
    np.testing.assert_allclose(fallback.energy, formed.energy, rtol=1e-13)


def test_rule_takes_the_iterative_path_only_where_it_pays() -> None:
    """The default rule: a low-rank period with M >= ITERATIVE_MIN_HARMONICS and M r >=
    ITERATIVE_MIN_WORK solves iteratively; a single-sleeper hotspot at few harmonics, the
    class-pair and the class-space periods, and the dense method do not."""
    six = hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25, 0.4, 0.3, 0.5, 0.6, 0.7], 7, 30)
    assert solves_iteratively(StructuredKernel(six, harmonic_count(six.n_supports, 6), 60 * KMH))
    assert not solves_iteratively(StructuredKernel(six, harmonic_count(six.n_supports, 2), 60 * KMH))
    one = TRACKS["single (odd N)"]()
    assert not solves_iteratively(StructuredKernel(one, harmonic_count(one.n_supports, 2), 60 * KMH))
    for name in ("class pairs (12)", "class space"):
        t = TRACKS[name]()
        assert not solves_iteratively(StructuredKernel(t, harmonic_count(t.n_supports, 12), 60 * KMH))
    assert not solves_iteratively(passes.make_kernel(six, harmonic_count(six.n_supports, 6), 60 * KMH, "dense"))


def test_default_iterative_pass_matches_the_formed_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pass the default rule solves iteratively (six degraded sleepers, nh = 6, M = 559)
    gives the formed pass's E_i to 1e-11."""
    six = hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25, 0.4, 0.3, 0.5, 0.6, 0.7], 7, 30)
    iterative = solve_pass(six, WHEEL, 60 * KMH, 6, SolverSettings())
    assert iterative.theta0 is None
    _force_rule(monkeypatch, False)
    formed = solve_pass(six, WHEEL, 60 * KMH, 6, SolverSettings())
    np.testing.assert_allclose(iterative.energy, formed.energy, rtol=1e-11)
