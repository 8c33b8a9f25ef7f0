"""The frequency-domain solver against analytical limits, invariants, the paper's trends and
the dense (direct) method."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from trackdeg.core.calibration import (
    PERIOD_GROWTH,
    calibrate_section_lengths,
    lengthened,
    solve_hotspot,
    solve_with_clean_ends,
)
from trackdeg.core.dynamics import support_dynamic_stiffness
from trackdeg.core.indicators import degradation_differences, end_deviation, indicators
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Rail, Support, Track, Wheel, hotspot_track
from trackdeg.core.passes import NodeCache, solve_pass
from trackdeg.core.receptance import receptance
from trackdeg.core.solution import SolverSettings
from trackdeg.core.solver import solve
from trackdeg.core.structured_kernel import StructuredKernel
from trackdeg.errors import ConvergenceWarning, ParameterError, SolverInvariantError

# The physics tests below read the numbers of nh = 1 solves whose truncation estimate is near
# or above the 0.5 % tolerance (flagged with a ConvergenceWarning); the convergence tests
# assert `converged` and the warnings explicitly (pytest.warns records regardless).
pytestmark = pytest.mark.filterwarnings("ignore::trackdeg.errors.ConvergenceWarning")

RAIL = RAIL_PROFILES["54E1"]
WHEEL = Wheel()
NH1 = SolverSettings(harmonics=1)
KMH = 1 / 3.6


def nominal_hotspot(ratios: list[float], n1: int = 7, n3: int = 25, rail: Rail = RAIL) -> Track:
    return hotspot_track(rail, NOMINAL_SUPPORT, ratios, n1, n3)


# ---------------------------------------------------------------------------- uniform track


@pytest.mark.parametrize("speed_kmh", [20.0, 150.0, 300.0])
@pytest.mark.parametrize(("n1", "n3"), [(3, 4), (7, 25)])
def test_r_equal_one_is_the_one_support_model(speed_kmh: float, n1: int, n3: int) -> None:
    """r = 1: identical E_i at all supports, equal to the one-support model, whatever N1/N3."""
    tight = SolverSettings(harmonics=1, quadrature_tolerance=1e-8)
    one = solve(Track(RAIL, 0.6, (NOMINAL_SUPPORT,)), WHEEL, speed_kmh * KMH, tight)
    many = solve(nominal_hotspot([1.0], n1, n3), WHEEL, speed_kmh * KMH, tight)
    # only residue class 0 is excited; the adaptive frequency grids differ, so agreement is
    # to the quadrature tolerance (1e-8 here, measured ~1e-10), not to rounding
    assert np.ptp(many.energy) / many.energy.mean() < 1e-9
    np.testing.assert_allclose(many.energy, one.energy[0], rtol=1e-8)
    assert many.uniform_energy == pytest.approx(one.energy[0], rel=1e-8)
    assert many.mdd < 1e-8 * many.rms


def test_uniform_energy_matches_orientation_values() -> None:
    """docs/MODEL.md, "Reference values" (an independent implementation): 0.17, 2.19, 3.71,
    5.91 J at 10/100/200/300 km/h; given there to two or three digits, hence rtol 1 %."""
    base = Track(RAIL, 0.6, (NOMINAL_SUPPORT,))
    got = [solve(base, WHEEL, v * KMH, NH1).energy[0] for v in (10, 100, 200, 300)]
    np.testing.assert_allclose(got, [0.17, 2.19, 3.71, 5.91], rtol=0.01)


def test_energy_roughly_linear_in_speed() -> None:
    """§3/§4(i): uniform-track dissipation is roughly linear in speed (away from resonance)."""
    base = Track(RAIL, 0.6, (NOMINAL_SUPPORT,))
    v = np.array([50.0, 100.0, 200.0, 300.0])
    e = np.array([solve(base, WHEEL, s * KMH, NH1).energy[0] for s in v])
    assert np.all(np.diff(e) > 0)
    slope = np.polyfit(v, e, 1)
    fit = np.polyval(slope, v)
    assert np.max(np.abs(fit - e) / e) < 0.15


# ------------------------------------------------------------------------- static limits


def _scaled_support(spacing: float) -> Support:
    """Nominal support scaled so that stiffness, damping and mass per metre stay fixed."""
    f = spacing / 0.6
    n = NOMINAL_SUPPORT
    return Support(n.pad_stiffness * f, n.pad_damping * f, n.sleeper_mass * f, n.ballast_stiffness * f,
                   n.ballast_damping * f)


def _winkler(rail: Rail, support: Support, spacing: float, load: float) -> float:
    k = support.static_stiffness / spacing
    beta = (k / (4 * rail.bending_stiffness)) ** 0.25
    return load * beta / (2 * k)


def test_low_speed_deflection_near_winkler() -> None:
    """At 5 km/h the mean rail deflection under the wheel is within 10 % of the
    Euler-Bernoulli Winkler value w0 = Q beta / (2k) (discrete supports and shear add ~7 %)."""
    r = solve(Track(RAIL, 0.6, (NOMINAL_SUPPORT,)), WHEEL, 5 * KMH, NH1)
    w0 = _winkler(RAIL, NOMINAL_SUPPORT, 0.6, WHEEL.static_load)
    assert r.static_deflection > 0  # downward
    assert abs(r.static_deflection / w0 - 1) < 0.10
    # docs/MODEL.md, "Reference values": 1.10 mm over a support, 1.16 mm at mid-span; the mean lies between
    assert 1.10e-3 < r.static_deflection < 1.16e-3


def test_converges_to_winkler_as_spacing_shrinks() -> None:
    """With k = k_s / l_s fixed and an Euler-Bernoulli rail (huge shear stiffness), the
    deflection tends to the Winkler value as l_s -> 0."""
    eb_rail = Rail(RAIL.bending_stiffness, RAIL.mass_per_length, shear_coefficient=1e4)
    errors = []
    for spacing in (0.6, 0.3, 0.15):
        sup = _scaled_support(spacing)
        r = solve(Track(eb_rail, spacing, (sup,)), WHEEL, 5 * KMH, SolverSettings(harmonics=2))
        errors.append(abs(r.static_deflection / _winkler(eb_rail, sup, spacing, WHEEL.static_load) - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-3


def test_timoshenko_rail_converges_to_continuous_timoshenko_foundation() -> None:
    """The real (Timoshenko) rail tends to the continuously supported Timoshenko beam, whose
    static deflection under a point load is (Q/pi) int_0^inf dk / (EI k^4/(1 + EI k^2/kAG) + k_f)
    (an independent closed-form integral)."""
    spacing = 0.1
    sup = _scaled_support(spacing)
    kf = sup.static_stiffness / spacing
    EI, kag = RAIL.bending_stiffness, RAIL.shear_stiffness
    val, _ = integrate.quad(lambda k: 1.0 / (EI * k**4 / (1 + EI * k**2 / kag) + kf), 0, np.inf, limit=200)
    w_cont = WHEEL.static_load * val / np.pi
    r = solve(Track(RAIL, spacing, (sup,)), WHEEL, 5 * KMH, SolverSettings(harmonics=4))
    assert abs(r.static_deflection / w_cont - 1) < 2e-3


# ------------------------------------------------------------------ non-uniform properties


def test_energy_positive_and_force_real() -> None:
    r = solve(nominal_hotspot([0.25]), WHEEL, 300 * KMH, NH1)
    assert np.all(r.energy > 0)
    F = r.contact_force_harmonics
    np.testing.assert_allclose(F, np.conj(F[::-1]), atol=1e-9 * WHEEL.static_load)  # F_-m = conj(F_m)
    assert F[r.harmonics == 0][0] == pytest.approx(-WHEEL.static_load)
    assert r.contact_force.mean() == pytest.approx(-WHEEL.static_load, rel=1e-9)
    assert np.all(r.contact_force < 0)  # contact stays closed under this defect


def test_defect_acts_where_it_is_not_mirrored() -> None:
    """docs/MODEL.md, "Corrections" (Eq. 25/27): with one degraded support at N1 the
    disturbance sits at N1 and in the wake after it; with the printed (wrong) sign of Eq. 25
    it would appear mirrored at N - N1."""
    n1, n3 = 7, 25
    r = solve(nominal_hotspot([0.25], n1, n3), WHEEL, 300 * KMH, NH1)
    dev = np.abs(r.energy - r.uniform_energy) / r.uniform_energy
    assert int(np.argmax(r.energy)) == n1 + 1  # the support after the weak one takes most
    assert r.energy[n1 + 1] / r.uniform_energy == pytest.approx(2.9, abs=0.3)  # "about 3x"
    assert r.energy[n1] < r.uniform_energy  # the weak support's weak damper dissipates little
    assert dev[n1 + 2 : n1 + 8].mean() > 5 * dev[n1 - 6 : n1 - 1].mean()  # wake downstream
    assert r.mdd_index in (n1 - 1, n1, n1 + 1)


def test_quasi_static_response_symmetric_about_defect() -> None:
    """At walking speed the pattern is symmetric about the degraded support."""
    n = 10
    r = solve(nominal_hotspot([0.25], n, n), WHEEL, 5 * KMH, NH1)
    left, right = r.energy[n - 5 : n][::-1], r.energy[n + 1 : n + 6]
    np.testing.assert_allclose(left, right, rtol=2e-3)


def test_indicators_definitions() -> None:
    e = np.array([1.0, 1.0, 3.0, 0.5, 1.0])
    dd, mdd, idx, rms, rms_dd = indicators(e)
    np.testing.assert_allclose(dd, [0.0, 2.0, -2.5, 0.5])
    assert (mdd, idx) == (2.5, 2)
    assert rms == pytest.approx(math.sqrt(np.mean(e**2)))
    assert rms_dd == pytest.approx(math.sqrt(np.mean(dd**2)))


def test_degradation_differences_and_end_deviation() -> None:
    """DD_i = E_{i+1} - E_i for i = 0..N-2, no wrap-around (Eq. 45); the §3.2 end deviation is
    the larger of the two ends' relative deviations from E_u."""
    e = np.array([2.0, 2.5, 1.0, 2.2])
    np.testing.assert_allclose(degradation_differences(e), [0.5, -1.5, 1.2])
    assert degradation_differences(np.array([3.0])).shape == (0,)
    assert end_deviation(e, 2.0) == pytest.approx(0.1)  # |2.2/2 - 1| beats |2/2 - 1| = 0
    assert end_deviation(np.array([1.0, 5.0, 2.0]), 2.0) == pytest.approx(0.5)  # the first end


def test_lengthened_rounds_up_on_the_chosen_sides() -> None:
    assert PERIOD_GROWTH == 1.5
    assert lengthened(5, 15) == (8, 23)  # ceil(7.5), ceil(22.5)
    assert lengthened(5, 15, upstream=False) == (5, 23)
    assert lengthened(5, 15, downstream=False) == (8, 15)
    assert lengthened(4, 10, factor=2.0) == (8, 20)


def test_solve_with_clean_ends_lengthens_a_short_period() -> None:
    """§3.2: a period too short at 300 km/h is lengthened until its ends are clean; with no
    extension allowed the short period comes back, flagged (warning and converged=False)."""

    def build(n1: int, n3: int) -> Track:
        return nominal_hotspot([0.25], n1, n3)

    speed = 300 * KMH
    result, n1, n3 = solve_with_clean_ends(build, 3, 4, WHEEL, speed, NH1, tolerance=0.005, max_extensions=6)
    assert n3 > 4
    assert n1 >= 3
    assert (result.settings["n1"], result.settings["n3"]) == (n1, n3)
    assert end_deviation(result.energy, result.uniform_energy) <= 0.005
    # the period part of its error is the §3.2 end deviation (nh = 1's truncation is its own part)
    assert result.settings["period_error"] == pytest.approx(result.settings["end_deviation"])
    assert result.settings["period_check"] == "ends"
    # only the wake side grows when upstream=False (N1 = 7 is long enough upstream)
    wake, m1, m3 = solve_with_clean_ends(build, 7, 4, WHEEL, speed, NH1, tolerance=0.005, max_extensions=6,
                                         upstream=False)
    assert m1 == 7
    assert m3 > 4
    assert end_deviation(wake.energy, wake.uniform_energy) <= 0.005
    with pytest.warns(ConvergenceWarning, match="lengthen N1/N3"):
        short, k1, k3 = solve_with_clean_ends(build, 3, 4, WHEEL, speed, NH1, tolerance=0.005, max_extensions=0)
    assert (k1, k3) == (3, 4)
    assert not short.converged
    assert short.settings["period_error"] > 0.005


def test_result_indicators_consistent() -> None:
    r = solve(nominal_hotspot([0.5, 0.25]), WHEEL, 200 * KMH, NH1)
    np.testing.assert_allclose(r.dd, np.diff(r.energy))
    assert r.mdd == pytest.approx(np.max(np.abs(r.dd)))
    assert r.dd_degraded == pytest.approx(r.energy[9] - r.energy[8])  # after the last degraded (index 8)


# ------------------------------------------------------------------------- paper's trends


@pytest.mark.parametrize("speed_kmh", [140.0, 300.0])
def test_lower_r_higher_mdd(speed_kmh: float) -> None:
    """§3.4 / conclusion (ii)."""
    mdd = [solve(nominal_hotspot([r]), WHEEL, speed_kmh * KMH, NH1).mdd for r in (0.25, 0.5, 0.75)]
    assert mdd[0] > mdd[1] > mdd[2] > 0


def test_60e1_lower_mdd_than_54e1_at_300() -> None:
    """Conclusion (viii): the paper says roughly -30 %; we find about -37 %."""
    m54 = solve(nominal_hotspot([0.25]), WHEEL, 300 * KMH, NH1).mdd
    m60 = solve(nominal_hotspot([0.25], rail=RAIL_PROFILES["60E1"]), WHEEL, 300 * KMH, NH1).mdd
    assert m60 < m54
    assert 0.2 < 1 - m60 / m54 < 0.5


def test_mdd_grows_with_speed_outside_resonance() -> None:
    mdd = [solve(nominal_hotspot([0.25]), WHEEL, v * KMH, NH1).mdd for v in (200, 250, 300)]
    assert mdd[0] < mdd[1] < mdd[2]


# ----------------------------------------------------------------------- dense vs structured


CASES = {
    "uniform": lambda: Track(RAIL, 0.6, (NOMINAL_SUPPORT,) * 9),
    "single": lambda: nominal_hotspot([0.25], 4, 8),
    "multi": lambda: nominal_hotspot([0.6, 0.3, 0.45], 3, 7),
    "measured": lambda: Track(
        RAIL, 0.6,
        tuple(NOMINAL_SUPPORT.with_ballast_ratio(r) for r in np.random.default_rng(1).uniform(0.4, 1.5, 13)),
        NOMINAL_SUPPORT,
    ),
    # the structured kernel's other code paths: an even period (classes of unequal size),
    # 12 of 27 supports differing (class-pair integral, core by two thin products), 18 of 45
    # (core by a 2-D DFT), and a measured even period (core solved in class space)
    "even": lambda: nominal_hotspot([0.25], 4, 7),
    "many": lambda: nominal_hotspot(list(np.linspace(0.3, 0.8, 12)), 5, 10),
    "wide": lambda: nominal_hotspot(list(np.linspace(0.2, 0.9, 18)), 9, 18),
    "measured_even": lambda: Track(
        RAIL, 0.6,
        tuple(NOMINAL_SUPPORT.with_ballast_ratio(r) for r in np.random.default_rng(2).uniform(0.4, 1.5, 12)),
        NOMINAL_SUPPORT,
    ),
}


def test_structured_cases_cover_every_kernel_path() -> None:
    """Each CASES entry takes the structured path its comment says (guards the list above)."""
    def paths(track: Track) -> tuple[bool, bool, bool, int]:
        k = StructuredKernel(track, harmonic_count(track.n_supports, 1), 100 * KMH)
        return k.full_classes, k.class_space, k.core_by_dft, k.diff.size

    assert paths(CASES["multi"]())[1:] == (False, False, 3)  # low-rank integral
    assert paths(CASES["even"]()) == (False, False, False, 1)
    assert paths(CASES["many"]()) == (True, False, False, 12)
    assert paths(CASES["wide"]()) == (True, False, True, 18)
    assert paths(CASES["measured"]())[1:] == (True, True, 13)
    assert paths(CASES["measured_even"]())[0:2] == (False, True)
    assert StructuredKernel.LOW_RANK_MAX < 12  # "many" takes the class-pair integral


def test_dense_and_structured_agree_full_size() -> None:
    """The paper's period (N = 33) with two sleeper harmonics (Nt = 82, 165 x 165 dense)."""
    track = nominal_hotspot([0.25])
    a = solve_pass(track, WHEEL, 200 * KMH, 2, SolverSettings(histories=False))
    b = solve_pass(track, WHEEL, 200 * KMH, 2, SolverSettings(method="dense", histories=False))
    np.testing.assert_allclose(a.energy, b.energy, rtol=1e-8)


def test_fully_hanging_sleeper() -> None:
    """r = 0: no ballast contact (k_b = c_b = 0): its damper dissipates nothing, and the
    support after it takes the load (docs/MODEL.md, "Reference values")."""
    r = solve(nominal_hotspot([0.0], 7, 45), WHEEL, 300 * KMH, SolverSettings(histories=False))
    assert r.energy[7] == 0.0
    assert r.energy[8] > 5 * r.uniform_energy
    assert r.converged


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("speed_kmh", [30.0, 140.0, 300.0])
def test_dense_and_structured_agree(name: str, speed_kmh: float) -> None:
    track = CASES[name]()
    a = solve_pass(track, WHEEL, speed_kmh * KMH, 1, SolverSettings(method="structured"))
    b = solve_pass(track, WHEEL, speed_kmh * KMH, 1, SolverSettings(method="dense"))
    np.testing.assert_allclose(a.energy, b.energy, rtol=1e-8)
    # both methods watch the same diag(Theta), so they refine the same frequency panels and
    # agree to rounding (measured: E_i 2.4e-13, force harmonics 3.6e-11 N at worst)
    np.testing.assert_allclose(a.F, b.F, rtol=1e-8, atol=1e-8)


# ------------------------------------------------------------------------- convergence


@pytest.mark.slow
@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_one_sleeper_harmonic_within_half_a_percent(speed_kmh: float) -> None:
    """nh = 1 (Nt = 49 for N = 33) puts every E_i within 0.5 % of nh = 8: the basis of the
    pipeline's default. (Measured: 0.37 % at 100 km/h, 0.27 % at 300 km/h.)"""
    track = nominal_hotspot([0.25])
    coarse = solve_pass(track, WHEEL, speed_kmh * KMH, 1, NH1).energy
    fine = solve_pass(track, WHEEL, speed_kmh * KMH, 8, NH1).energy
    assert np.max(np.abs(coarse - fine) / fine) < 0.005


@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_automatic_harmonics_meet_the_tolerance(speed_kmh: float) -> None:
    """The automatic choice says converged, and its E_i are truly within the tolerance of a
    fine (nh = 8) solution; its estimate is not below the true error."""
    track = nominal_hotspot([0.25], 7, 35)
    r = solve(track, WHEEL, speed_kmh * KMH, SolverSettings())
    fine = solve_pass(track, WHEEL, speed_kmh * KMH, 8, NH1).energy
    true_error = np.max(np.abs(r.energy - fine) / fine)
    assert r.converged
    assert r.settings["truncation_error"] is not None
    assert true_error <= 0.005
    assert r.error_estimate >= true_error


def test_unreachable_tolerance_is_flagged() -> None:
    with pytest.warns(ConvergenceWarning):
        r = solve(nominal_hotspot([0.25], 5, 15), WHEEL, 100 * KMH, SolverSettings(tolerance=1e-5, max_harmonics=2))
    assert not r.converged
    assert r.error_estimate > 1e-5


def test_calibrated_lengths_meet_the_end_criterion() -> None:
    """§3.2: the end supports within tolerance of the uniform track; the wake grows with speed."""
    lengths = {}
    for v in (80.0, 300.0):
        n1, n3 = calibrate_section_lengths(RAIL, NOMINAL_SUPPORT, [0.25], WHEEL, v * KMH, sleeper_spacing=0.6)
        r = solve(nominal_hotspot([0.25], n1, n3), WHEEL, v * KMH, NH1)
        assert abs(r.energy[0] / r.uniform_energy - 1) <= 0.005
        assert abs(r.energy[-1] / r.uniform_energy - 1) <= 0.005
        lengths[v] = (n1, n3)
    assert lengths[300.0][1] > lengths[80.0][1]


# ----------------------------------------------------------------------------- receptance


def test_receptance_peaks_uniform_track() -> None:
    """docs/MODEL.md, "Reference values": full-track resonance ~75 Hz, rail-on-pad ~415 Hz, pinned-pinned ~945 Hz at
    mid-span (Timoshenko); the static limit equals the static deflection per unit load."""
    base = Track(RAIL, 0.6, (NOMINAL_SUPPORT,))
    f = np.geomspace(5, 2500, 240)
    at_support = receptance(base, f)
    assert 70 < at_support.peaks_Hz[0] < 80
    assert np.any(np.abs(at_support.peaks_Hz - 415) < 25)
    mid = receptance(base, f, midspan=True)
    assert np.any(np.abs(mid.peaks_Hz - 945) < 50)
    assert abs(at_support.receptance[0]) == pytest.approx(1.10e-8, rel=0.02)  # 1.10 mm / 100 kN


def test_degraded_support_lowers_first_peak() -> None:
    f = np.linspace(40, 120, 161)
    base = receptance(Track(RAIL, 0.6, (NOMINAL_SUPPORT,)), f)
    weak = receptance(nominal_hotspot([0.25], 7, 7), f)  # above the degraded support
    f0, f1 = base.peaks_Hz[0], weak.peaks_Hz[0]
    assert 0.05 < 1 - f1 / f0 < 0.10
    assert np.abs(weak.receptance).max() > 1.5 * np.abs(base.receptance).max()


# ------------------------------------------------------------------------ input checking


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: Support(-1.0, 3e4, 142.5, 5e7, 5.5e4), "pad_stiffness"),
        (lambda: Support(2e8, -1.0, 142.5, 5e7, 5.5e4), "pad_damping"),
        (lambda: Support(2e8, 3e4, 0.0, 5e7, 5.5e4), "sleeper_mass"),
        (lambda: Support(2e8, 3e4, 142.5, float("nan"), 5.5e4), "ballast_stiffness"),
        (lambda: Wheel(unsprung_mass=-900), "unsprung_mass"),
        (lambda: NOMINAL_SUPPORT.with_ballast_ratio(-0.5), "r"),
        (lambda: solve(nominal_hotspot([0.5]), WHEEL, 0.0), "speed"),
        (lambda: solve(nominal_hotspot([0.5]), WHEEL, 2000 * KMH), "speed"),
    ],
)
def test_non_physical_input_raises_named_error(make, name: str) -> None:  # noqa: ANN001
    with pytest.raises(ParameterError) as info:
        make()
    assert info.value.parameter == name


def test_support_dynamic_stiffness_static_limit() -> None:
    """G(0) = k_p k_b / (k_p + k_b) (Eq. 21)."""
    n = NOMINAL_SUPPORT
    g0 = support_dynamic_stiffness(n.pad_stiffness, n.pad_damping, n.sleeper_mass, n.ballast_stiffness,
                                   n.ballast_damping, np.array(0.0))
    assert g0.real == pytest.approx(n.static_stiffness)
    assert g0.imag == 0.0


# ------------------------------------------------------------------ histories and properties


@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_histories_carry_the_energy(speed_kmh: float) -> None:
    """Parseval the other way round: c_b int v_s(t)^2 dt from the sleeper displacement history
    equals E_i (history from the same spectrum, so this checks the inverse transform and the
    time window; 2 % allows the finite-difference velocity; measured <= 1.2 %)."""
    track = nominal_hotspot([0.25])
    r = solve(track, WHEEL, speed_kmh * KMH, SolverSettings(harmonics=1, history_points=2048))
    vs = np.gradient(r.sleeper_displacement, r.history_time, axis=1)
    cb = track.support_array("ballast_damping")
    e_hist = cb * np.trapezoid(vs**2, r.history_time, axis=1)
    np.testing.assert_allclose(e_hist, r.energy, rtol=0.02)
    # the rail over the hanging sleeper and the next one deflects ~50 % more than elsewhere
    # (at 300 km/h the wheel's rebound makes the next one the largest)
    peak = r.rail_displacement.max(axis=1)
    assert int(np.argmax(peak)) in (7, 8)
    assert peak[7] > 1.4 * np.median(peak)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    pad=st.floats(30e6, 1000e6),
    ballast=st.floats(30e6, 200e6),
    mass=st.floats(50.0, 202.0),
    spacing=st.floats(0.5, 0.7),
    speed_kmh=st.floats(10.0, 300.0),
    ratio=st.floats(0.1, 1.5),
)
def test_energy_invariants_over_table1_ranges(
    pad: float, ballast: float, mass: float, spacing: float, speed_kmh: float, ratio: float
) -> None:
    """Over the Table 1 ranges: every E_i finite and > 0; r = 1 is uniform; the end supports
    of a generous period are back near the uniform value."""
    nominal = Support(pad, 30e3, mass, ballast, ballast * 55e3 / 50e6)
    track = hotspot_track(RAIL, nominal, [ratio], 6, 30, spacing)
    with warnings.catch_warnings():
        # a fixed 6 + 30 period can be a little short at the range's corners (§3.2 flag, tested
        # elsewhere); the invariants below hold regardless
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = solve(track, WHEEL, speed_kmh * KMH, NH1)
    assert np.all(np.isfinite(r.energy))
    assert np.all(r.energy > 0)
    assert abs(r.energy[0] / r.uniform_energy - 1) < 0.02
    u = solve(hotspot_track(RAIL, nominal, [1.0], 2, 3, spacing), WHEEL, speed_kmh * KMH, NH1)
    assert np.ptp(u.energy) / u.energy.mean() < 1e-9


def test_solve_hotspot_chooses_lengths_that_meet_the_end_criterion() -> None:
    r = solve_hotspot(RAIL, NOMINAL_SUPPORT, [0.5, 0.25], WHEEL, 200 * KMH, sleeper_spacing=0.6, settings=NH1)
    n1, n3 = calibrate_section_lengths(RAIL, NOMINAL_SUPPORT, [0.5, 0.25], WHEEL, 200 * KMH, sleeper_spacing=0.6)
    assert (r.settings["n1"], r.settings["n2"], r.settings["n3"]) == (n1, 2, n3)
    # the calibrated lengths leave the period PERIOD_SHARE of the tolerance (at nh = 1)
    assert r.settings["end_deviation"] <= 0.25 * 0.005 * 1.1


@pytest.mark.parametrize("name", ["multi", "many", "wide", "measured", "measured_even"])
def test_integral_in_node_chunks_equals_one_product(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The theta(0) integral taken over chunks of a few nodes (the bounded-memory form of
    StructuredKernel.integral) gives the pass of the default chunking to rounding, on every
    Woodbury path (low-rank, class-pair by two products and by DFT, class space)."""
    track = CASES[name]()
    a = solve_pass(track, WHEEL, 140 * KMH, 1, SolverSettings())
    monkeypatch.setattr(StructuredKernel, "INTEGRAL_CHUNK_WORDS", 1)  # one node per chunk
    b = solve_pass(track, WHEEL, 140 * KMH, 1, SolverSettings())
    np.testing.assert_array_equal(a.quad_theta.omega, b.quad_theta.omega)
    np.testing.assert_allclose(b.theta0, a.theta0, rtol=1e-12, atol=1e-12 * np.abs(a.theta0).max())
    np.testing.assert_allclose(b.energy, a.energy, rtol=1e-11)


def test_node_cache_keeps_exactly_the_undiscarded_nodes() -> None:
    """NodeCache drops what the adaptive rule abandoned in each round (by position in that
    round's call, compacting a part once a quarter of it is dead) and hands back every kept
    node's data with its position in the final rule, each position once."""
    rng = np.random.default_rng(7)
    cache = NodeCache()

    def part(om: np.ndarray) -> dict[str, np.ndarray]:
        return {"omega": om, "value": 2.0 * om, "block": np.outer(om, [1.0, -1.0])}

    first = np.sort(rng.uniform(0.0, 1e4, 30))
    cache.add(part(first))
    cache.discard(np.arange(30) < 3)  # 10 % of it: marked, not copied
    assert len(cache._parts) == 1
    assert cache._parts[0]["omega"].size == 30
    cache.discard(np.arange(30) < 10)  # now a third: compacted to its 20 live nodes
    assert cache._parts[0]["omega"].size == 20
    second = np.sort(rng.uniform(0.0, 1e4, 12))
    second[0] = first[15]  # a node of the same omega as a kept one (two panels sharing it)
    cache.add(part(second))
    third = np.sort(rng.uniform(0.0, 1e4, 8))
    cache.add(part(third))
    cache.discard(np.ones(8, dtype=bool))  # the whole newest part: gone
    assert len(cache._parts) == 2
    final = np.sort(np.concatenate([first[10:], second]))
    got = cache.parts_of(final)
    assert len(got) == 2
    assert not cache._parts
    seen = np.concatenate([pos for pos, _ in got])
    np.testing.assert_array_equal(np.sort(seen), np.arange(final.size))  # each position once
    for pos, prep in got:
        np.testing.assert_array_equal(prep["omega"], final[pos])
        np.testing.assert_array_equal(prep["value"], 2.0 * final[pos])
        np.testing.assert_array_equal(prep["block"][:, 1], -final[pos])
    for wrong in (final[:-1], np.append(final[:-1], final[-1] + 1.0)):  # one node too few; one not kept
        cache = NodeCache()
        cache.add(part(final))
        with pytest.raises(SolverInvariantError):
            cache.parts_of(wrong)


@pytest.mark.parametrize("name", ["uniform", "single", "multi", "even", "many", "wide", "measured", "measured_even"])
def test_bounded_and_chunked_passes_equal_the_cached_pass(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A pass whose rounds are prepared in chunks of a few nodes, and a *bounded* pass (its node
    cache over budget from the first chunk: the final rule's data recomputed chunk by chunk for
    theta(0), the reference class and the energy's first round), give the default pass's
    numbers: the same quadrature nodes, E_i, F_m and the uniform-track energy to rounding, on
    every kernel path."""
    track = CASES[name]()
    default = solve_pass(track, WHEEL, 140 * KMH, 2, SolverSettings(), with_uniform=True)
    monkeypatch.setattr(StructuredKernel, "INTEGRAL_CHUNK_WORDS", 2**12)  # a few nodes per chunk
    chunked = solve_pass(track, WHEEL, 140 * KMH, 2, SolverSettings(), with_uniform=True)
    monkeypatch.setattr(NodeCache, "MAX_BYTES", 1)
    bounded = solve_pass(track, WHEEL, 140 * KMH, 2, SolverSettings(), with_uniform=True)
    assert bounded.theta0 is not None  # formed: the iterative solve needs the kept data
    for p in (chunked, bounded):
        np.testing.assert_array_equal(p.quad_theta.omega, default.quad_theta.omega)
        np.testing.assert_array_equal(p.quad_energy.omega, default.quad_energy.omega)
        np.testing.assert_allclose(p.energy, default.energy, rtol=1e-12)
        np.testing.assert_allclose(p.F, default.F, rtol=0, atol=1e-12 * np.abs(default.F).max())
        if default.uniform_energy is not None:
            assert p.uniform_energy == pytest.approx(default.uniform_energy, rel=1e-12)


def test_node_cache_rounds_in_several_parts_and_its_byte_budget() -> None:
    """A round added as several parts is discarded across them by position (the newest parts
    whose sizes make the round's length); a cache over its byte budget drops everything,
    ignores what follows and hands back None."""
    def part(om: np.ndarray) -> dict[str, np.ndarray]:
        return {"omega": om, "value": 3.0 * om}

    cache = NodeCache()
    old = np.arange(10.0)
    cache.add(part(old))
    cache.discard(np.zeros(10, dtype=bool))
    new = np.arange(100.0, 112.0)
    for chunk in (new[:5], new[5:9], new[9:]):  # one round in three parts
        cache.add(part(chunk))
    split = np.zeros(12, dtype=bool)
    split[[0, 1, 2, 3, 4, 7]] = True  # all of the first part, one of the second
    cache.discard(split)
    final = np.concatenate([old, new[~split]])
    got = cache.parts_of(final)
    assert got is not None
    seen = np.concatenate([pos for pos, _ in got])
    np.testing.assert_array_equal(np.sort(seen), np.arange(final.size))
    for pos, prep in got:
        np.testing.assert_array_equal(prep["value"], 3.0 * final[pos])
    cache = NodeCache()
    cache.add(part(old))
    with pytest.raises(SolverInvariantError):
        cache.discard(np.zeros(7, dtype=bool))  # no run of newest parts is 7 long
    small = NodeCache(max_bytes=200)
    small.add(part(old))  # 160 bytes: kept
    assert not small.overflowed
    small.add(part(new))  # over the budget: everything dropped
    assert small.overflowed
    small.add(part(old))
    small.discard(np.ones(10, dtype=bool))
    assert small.parts_of(old) is None
