"""Tests of the time-domain finite-element model :mod:`trackdeg.core.timedomain`.

They check the method, not only numbers: the element against its defining integrals, the
interior compliance against static condensation of exact elements, the static limit against an
analytic periodic solution and the Winkler estimate, and the dynamic energies for properties
that hold whatever the reference values (uniformity, mesh and time-step independence, momentum
balance). The test that drops the interior compliance shows that the mesh-independence test is
sharp enough to catch the trap described in docs/MODEL.md ("Numerical facts the solver relies on").
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import trackdeg.core.timedomain as td
from trackdeg import NOMINAL_SUPPORT, RAIL_PROFILES, Rail, Track, Wheel, hotspot_track
from trackdeg.core.indicators import indicators
from trackdeg.errors import ParameterError

REFERENCE = Path(__file__).resolve().parents[1] / "validation" / "data" / "timedomain_reference.json"
RAIL = RAIL_PROFILES["54E1"]
WHEEL = Wheel()
KMH = 1.0 / 3.6  # factor converting km/h to m/s
L_S = 0.6  # nominal sleeper spacing [m]


@pytest.fixture(scope="module")
def hotspot() -> Track:
    """The nominal track with one support at r = 0.25 (N1 = 7, N3 = 25, N = 33)."""
    return hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25], n1=7, n3=25)


@pytest.fixture(scope="module")
def hotspot_300(hotspot: Track) -> td.TimeDomainResult:
    """The default run of the hotspot track at 300 km/h (about 1 s)."""
    return td.simulate_passage(hotspot, WHEEL, 300.0 * KMH)


# --------------------------------------------------------------------------------------------
# The element
# --------------------------------------------------------------------------------------------
def test_shape_functions_nodal_values_and_rigid_modes() -> None:
    h = 0.15
    n_w, n_psi = td.shape_functions(RAIL, h, np.array([0.0, 1.0]))
    np.testing.assert_allclose(n_w[:, [0, 2]], np.eye(2), atol=1e-14)
    np.testing.assert_allclose(n_w[:, [1, 3]], 0.0, atol=1e-14)
    np.testing.assert_allclose(n_psi[:, [1, 3]], np.eye(2), atol=1e-14)
    np.testing.assert_allclose(n_psi[:, [0, 2]], 0.0, atol=1e-14)
    xi = np.linspace(0.0, 1.0, 11)
    n_w, n_psi = td.shape_functions(RAIL, h, xi)
    # rigid translation w = 1, psi = 0 and rigid rotation w = x, psi = 1 are represented exactly
    np.testing.assert_allclose(n_w @ [1.0, 0.0, 1.0, 0.0], 1.0, rtol=1e-13)
    np.testing.assert_allclose(n_psi @ [1.0, 0.0, 1.0, 0.0], 0.0, atol=1e-12)
    np.testing.assert_allclose(n_w @ [0.0, 1.0, h, 1.0], xi * h, atol=1e-15)
    np.testing.assert_allclose(n_psi @ [0.0, 1.0, h, 1.0], 1.0, rtol=1e-13)


def test_element_stiffness_is_the_strain_energy_integral() -> None:
    """K = int EI psi'^T psi' + kAG (w' - psi)^T (w' - psi) dx, by 5-point Gauss quadrature
    (exact for the polynomial integrands) and central differences (exact up to round-off for
    these cubics: the truncation error of the third derivative term is ~1e-12 relative)."""
    h = 0.15
    pts, wts = np.polynomial.legendre.leggauss(5)
    xi = 0.5 * (pts + 1.0)
    d = 1e-5
    n_w_p, n_psi_p = td.shape_functions(RAIL, h, xi + d)
    n_w_m, n_psi_m = td.shape_functions(RAIL, h, xi - d)
    _, n_psi = td.shape_functions(RAIL, h, xi)
    dw = (n_w_p - n_w_m) / (2 * d * h)
    dpsi = (n_psi_p - n_psi_m) / (2 * d * h)
    gamma = dw - n_psi  # shear strain shape functions; constant along the element
    w = 0.5 * h * wts
    k_num = RAIL.bending_stiffness * np.einsum("q,qi,qj->ij", w, dpsi, dpsi)
    k_num += RAIL.shear_stiffness * np.einsum("q,qi,qj->ij", w, gamma, gamma)
    k = td.element_stiffness(RAIL, h)
    np.testing.assert_allclose(k_num, k, rtol=1e-7, atol=1e-7 * np.abs(k).max())
    np.testing.assert_allclose(np.ptp(gamma, axis=0), 0.0, atol=1e-6)


def test_element_mass_rigid_body_inertia() -> None:
    h = 0.15
    m = td.element_mass(RAIL, h)
    translation = np.array([1.0, 0.0, 1.0, 0.0])
    rotation = np.array([0.0, 1.0, h, 1.0])  # w = x, psi = 1 about the left node
    assert translation @ m @ translation == pytest.approx(RAIL.mass_per_length * h, rel=1e-13)
    expected = RAIL.mass_per_length * h**3 / 3.0 + RAIL.rotary_inertia * h
    assert rotation @ m @ rotation == pytest.approx(expected, rel=1e-13)
    np.testing.assert_allclose(m, m.T, rtol=1e-14)


# --------------------------------------------------------------------------------------------
# The interior compliance (the fix of the trap)
# --------------------------------------------------------------------------------------------
def _condensed_compliance(length: float, a: float) -> float:
    """Deflection per unit load at x = a of a clamped-clamped beam made of two exact elements
    (lengths a and L - a): the element is exact for nodal loads in statics, so this is exact."""
    ka = td.element_stiffness(RAIL, a)
    kb = td.element_stiffness(RAIL, length - a)
    k_mid = ka[2:, 2:] + kb[:2, :2]  # the free middle node (w, psi); both ends clamped
    return float(np.linalg.inv(k_mid)[0, 0])


@pytest.mark.parametrize("frac", [0.03, 0.25, 0.5, 0.61, 0.9])
@pytest.mark.parametrize("length", [0.075, 0.15, 0.6])
def test_interior_compliance_is_exact(length: float, frac: float) -> None:
    a = frac * length
    c = float(td.interior_compliance(RAIL, length, a))
    assert c == pytest.approx(_condensed_compliance(length, a), rel=1e-10)


def test_interior_compliance_limits() -> None:
    length = 0.15
    np.testing.assert_allclose(td.interior_compliance(RAIL, length, [0.0, length]), 0.0)
    # central load: Euler-Bernoulli plus shear-beam term, L^3/(192 EI) + L/(4 kAG)
    c_mid = float(td.interior_compliance(RAIL, length, 0.5 * length))
    expected = length**3 / (192 * RAIL.bending_stiffness) + length / (4 * RAIL.shear_stiffness)
    assert c_mid == pytest.approx(expected, rel=1e-12)
    # the Euler-Bernoulli limit (kAG -> infinity): a^3 b^3 / (3 EI L^3)
    stiff_shear = Rail(RAIL.bending_stiffness, RAIL.mass_per_length, shear_coefficient=1e9)
    a, b = 0.04, length - 0.04
    c_eb = float(td.interior_compliance(stiff_shear, length, a))
    assert c_eb == pytest.approx(a**3 * b**3 / (3 * RAIL.bending_stiffness * length**3), rel=1e-6)
    # on 54E1 the compliance is not small against the contact spring: ~28 % of 1/k_H mid-element
    assert 0.2 < c_mid * WHEEL.contact_stiffness < 0.35


# --------------------------------------------------------------------------------------------
# Static limit
# --------------------------------------------------------------------------------------------
def _periodic_green(x: np.ndarray, period: float) -> np.ndarray:
    """Deflection [m/N] of a free periodic Timoshenko beam (period L) under a unit periodic load
    at 0, mean removed: G = (1/L) sum_{m != 0} e^{j q_m x} (1/(EI q_m^4) + 1/(kAG q_m^2)),
    summed in closed form with the Bernoulli polynomials B4 and B2."""
    t = np.mod(x / period, 1.0)
    b4 = t**4 - 2 * t**3 + t**2 - 1.0 / 30.0
    b2 = t**2 - t + 1.0 / 6.0
    return -(period**3) * b4 / (24 * RAIL.bending_stiffness) + period * b2 / (2 * RAIL.shear_stiffness)


def _static_deflection_under_load(x_load: float, n_supports: int) -> float:
    """Rail deflection under a static load Q at x_load [m] on a periodic track of n_supports
    nominal supports (series stiffness k_s) per period: an analytic solution independent of the
    finite-element model. Unknowns: reactions R_i and the mean deflection; sum R_i = Q."""
    period = n_supports * L_S
    x_s = np.arange(n_supports) * L_S
    k_s = NOMINAL_SUPPORT.static_stiffness
    q = WHEEL.static_load
    g_ss = _periodic_green(x_s[:, None] - x_s[None, :], period)
    g_sl = _periodic_green(x_s - x_load, period)
    a = np.zeros((n_supports + 1, n_supports + 1))
    rhs = np.zeros(n_supports + 1)
    a[:n_supports, :n_supports] = np.eye(n_supports) / k_s + g_ss  # R_i/k_s = w(x_i)
    a[:n_supports, n_supports] = -1.0  # the mean deflection
    rhs[:n_supports] = q * g_sl
    a[n_supports, :n_supports] = 1.0
    rhs[n_supports] = q
    sol = np.linalg.solve(a, rhs)
    reactions, mean = sol[:n_supports], sol[n_supports]
    g_ls = _periodic_green(x_load - x_s, period)
    return float(mean + q * _periodic_green(np.array(0.0), period) - reactions @ g_ls)


@pytest.fixture(scope="module")
def slow_wheel() -> td.TimeDomainResult:
    """A quasi-static passage at 10 km/h on uniform nominal track (N = 11, 3 periods). dt = 2 ms
    is 27 steps per element passing time; the start is static, so nothing is excited."""
    track = Track(RAIL, L_S, (NOMINAL_SUPPORT,) * 11)
    return td.simulate_passage(track, WHEEL, 10.0 * KMH, periods=3, dt=2e-3)


def test_static_deflection_over_support(slow_wheel: td.TimeDomainResult) -> None:
    res = slow_wheel
    w_support = np.array(
        [
            np.interp(x, res.contact_position, res.rail_displacement_at_supports[:, i])
            for i, x in enumerate(res.support_position)
        ]
    )
    k = NOMINAL_SUPPORT.static_stiffness / L_S
    beta = (k / (4 * RAIL.bending_stiffness)) ** 0.25
    winkler = WHEEL.static_load * beta / (2 * k)
    # the Winkler beam smears the supports and ignores shear: 4 % below the discrete value
    np.testing.assert_allclose(w_support, winkler, rtol=0.10)
    # independent analytic periodic solution (33 supports per period, effectively isolated);
    # rtol: dynamic amplification at 10 km/h and the start transient are ~1e-4
    exact = _static_deflection_under_load(0.0, 33)
    assert 1.05e-3 < exact < 1.15e-3
    np.testing.assert_allclose(w_support, exact, rtol=1e-3)


def test_static_deflection_under_the_wheel_inside_elements() -> None:
    """The rail deflection under the wheel, w_w + F_c/k_H, at positions inside elements matches
    the exact static solution. Without the interior compliance it would be low by up to
    Q c(h/2) = 20 um (1.8 %) mid-element: this is the trap of docs/MODEL.md.

    Run at 2 km/h (dt = 4 ms, 68 steps per element): at 10 km/h the wheel already rings after
    each support crossing (the deflection under a moving point load on a Timoshenko rail has a
    slope discontinuity over a support), by up to 0.2 %, which would blunt this test; at 2 km/h
    that dynamic part is below 1e-4 (measured). 27 supports; the probed bay is 13 bays from
    either clamped rail end, so the comparison with the periodic solution of 33 supports per
    period is one of two effectively infinite tracks.
    """
    track = Track(RAIL, L_S, (NOMINAL_SUPPORT,) * 9)
    res = td.simulate_passage(track, WHEEL, 2.0 * KMH, periods=3, dt=4e-3)
    under_wheel = res.wheel_displacement + res.contact_force / WHEEL.contact_stiffness
    x_probe = 3 * L_S + np.linspace(0.0, L_S, 13)  # a bay in the evaluated period
    fe = np.interp(x_probe, res.contact_position, under_wheel)
    exact = np.array([_static_deflection_under_load(x, 33) for x in x_probe])
    np.testing.assert_allclose(fe, exact, rtol=3e-4)
    # mid-span deflects more than over a support (docs/MODEL.md, "Reference values": 1.16 vs 1.10 mm)
    assert fe[6] > fe[0] * 1.03


# --------------------------------------------------------------------------------------------
# Dynamic passage
# --------------------------------------------------------------------------------------------
def test_uniform_track_gives_equal_energies() -> None:
    """Every support of a uniform track sees the same passage. Tolerance 0.5 %: what varies is
    the decayed start-up transient and the Newmark sampling of the passage (the contact is at
    a different phase of the time grid at each support); both measured below 0.1 %."""
    uniform = Track(RAIL, L_S, (NOMINAL_SUPPORT,) * 5)
    res = td.simulate_passage(uniform, WHEEL, 300.0 * KMH)
    assert res.energy.shape == (5,)
    assert np.all(res.energy > 0.0)
    np.testing.assert_allclose(res.energy, res.energy.mean(), rtol=5e-3)


def test_result_layout(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    res = hotspot_300
    n = hotspot.n_supports
    n_t = len(res.time)
    assert res.energy.shape == (n,)
    assert res.rail_displacement_at_supports.shape == (n_t, n)
    assert res.sleeper_displacement.shape == (n_t, n)
    assert res.contact_force.shape == res.contact_position.shape == (n_t,)
    assert res.periods == 3
    assert res.evaluated_period == 1
    assert res.elements_per_bay == 4
    np.testing.assert_allclose(np.diff(res.time), res.dt)
    np.testing.assert_allclose(res.support_position, np.arange(n) * L_S)
    assert res.contact_position[0] < -10.0
    assert res.contact_position[-1] > hotspot.period_length + 10.0


def test_energies_are_non_negative_and_show_the_hotspot(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    energy = hotspot_300.energy
    assert np.all(energy >= 0.0)
    weak = hotspot.degraded[0]
    # the support after the weak one takes the largest share (docs/MODEL.md, "Reference values")
    assert int(np.argmax(energy)) == weak + 1
    assert energy[weak] < energy[weak + 1]


def test_contact_force_mean_is_minus_q(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    """Momentum balance of the wheel: the mean of F_c over the passage of one period is
    -Q + m_w (w'_w(end) - w'_w(start)) / T, and the wheel velocity is small (mm/s)."""
    res = hotspot_300
    window = (res.contact_position >= 0.0) & (res.contact_position <= hotspot.period_length)
    mean = float(np.mean(res.contact_force[window]))
    assert mean == pytest.approx(-WHEEL.static_load, rel=1e-3)


def test_committed_reference_matches_the_code(hotspot_300: td.TimeDomainResult) -> None:
    """validation/data/timedomain_reference.json was made by this code: its coarse-mesh 300 km/h
    energies (the default settings) are reproduced. rtol 1e-8: only round-off may differ
    between machines (sparse LU and BLAS summation order). Its fine-mesh (8 elements per bay)
    energies, the reference of tests/test_validation.py, agree with a fresh coarse run within
    the mesh tolerance of test_mesh_independence (0.2 %; measured 1.7e-4), and the indicators
    stored with them are those of the fresh run's energies."""
    payload = json.loads(REFERENCE.read_text())
    case = next(c for c in payload["cases"] if c["speed_kmh"] == 300.0)
    assert case["coarse"]["dt_s"] == hotspot_300.dt
    assert case["coarse"]["periods"] == hotspot_300.periods
    np.testing.assert_allclose(hotspot_300.energy, case["energy_coarse_J"], rtol=1e-8)
    np.testing.assert_allclose(hotspot_300.energy, case["energy_fine_J"], rtol=2e-3)
    _, mdd, mdd_index, rms, _ = indicators(hotspot_300.energy)
    assert mdd_index == case["argmax_abs_dd_fine"]
    assert mdd == pytest.approx(case["max_abs_dd_fine_J"], rel=2e-3)
    assert rms == pytest.approx(case["rms_fine_J"], rel=2e-3)


@pytest.mark.slow
def test_mesh_independence(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    """4 and 8 elements per bay agree within 0.2 % on every support (measured ~0.02 %)."""
    fine = td.simulate_passage(hotspot, WHEEL, 300.0 * KMH, elements_per_bay=8)
    np.testing.assert_allclose(hotspot_300.energy, fine.energy, rtol=2e-3)


@pytest.mark.slow
def test_without_interior_compliance_the_energy_is_mesh_dependent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The trap of docs/MODEL.md, reproduced: with shape-function interpolation alone the wheel
    runs over a spurious roughness of the element length. At 100 km/h with 4 elements per bay
    its node-passing frequency v/h = 185 Hz sits on the ~200 Hz contact resonance and E is
    inflated by 8 %, by 5 % with 2 elements per bay (measured). With the interior compliance
    the same two meshes agree within 0.2 % (measured 2e-5): the mesh-independence test is
    sharp."""
    uniform = Track(RAIL, L_S, (NOMINAL_SUPPORT,) * 5)
    speed = 100.0 * KMH

    def energy(epb: int) -> float:
        return float(np.mean(td.simulate_passage(uniform, WHEEL, speed, elements_per_bay=epb).energy))

    fixed_2, fixed_4 = energy(2), energy(4)
    assert fixed_2 == pytest.approx(fixed_4, rel=2e-3)
    monkeypatch.setattr(td, "interior_compliance", lambda rail, length, a: np.zeros(np.shape(a)))
    trap_2, trap_4 = energy(2), energy(4)
    assert trap_4 / fixed_4 - 1.0 > 0.05
    assert abs(trap_2 / trap_4 - 1.0) > 0.02


@pytest.mark.slow
def test_time_step_convergence(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    """Halving dt changes no energy by more than 0.05 % (measured ~0.015 %)."""
    half = td.simulate_passage(hotspot, WHEEL, 300.0 * KMH, dt=hotspot_300.dt / 2)
    np.testing.assert_allclose(hotspot_300.energy, half.energy, rtol=5e-4)


@pytest.mark.slow
def test_lead_length_is_enough(hotspot: Track, hotspot_300: td.TimeDomainResult) -> None:
    """Five periods instead of three change no energy by more than 0.1 % (measured 0.016 %,
    the start-up transient at 300 km/h): start-up and end effects do not reach the evaluated
    period."""
    longer = td.simulate_passage(hotspot, WHEEL, 300.0 * KMH, periods=5)
    assert longer.evaluated_period == 2
    np.testing.assert_allclose(hotspot_300.energy, longer.energy, rtol=1e-3)


# --------------------------------------------------------------------------------------------
# Bad settings
# --------------------------------------------------------------------------------------------
def test_too_few_periods_for_a_short_period_raise() -> None:
    """With one support per period, three periods would put the wheel's start (four bays from
    the clamped rail end) inside the evaluated period."""
    short = Track(RAIL, L_S, (NOMINAL_SUPPORT,))
    with pytest.raises(ParameterError, match="periods"):
        td.simulate_passage(short, WHEEL, 100.0 * KMH, periods=3)
    assert td.simulate_passage(short, WHEEL, 100.0 * KMH, periods=9).evaluated_period == 4


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"speed": 0.0}, "speed"),
        ({"speed": -10.0}, "speed"),
        ({"speed": math.nan}, "speed"),
        ({"speed": 1000.0}, "speed"),  # above the critical speed
        ({"elements_per_bay": 0}, "elements_per_bay"),
        ({"elements_per_bay": 2.5}, "elements_per_bay"),
        ({"periods": 2}, "periods"),
        ({"periods": 4.0}, "periods"),
        ({"dt": 0.0}, "dt"),
        ({"dt": 1e-2}, "dt"),  # larger than half the element passing time
    ],
)
def test_bad_settings_raise(hotspot: Track, kwargs: dict[str, float], parameter: str) -> None:
    args: dict[str, float] = {"speed": 300.0 * KMH, **kwargs}
    speed = args.pop("speed")
    with pytest.raises(ParameterError) as info:
        td.simulate_passage(hotspot, WHEEL, speed, **args)  # type: ignore[arg-type]
    assert info.value.parameter == parameter
