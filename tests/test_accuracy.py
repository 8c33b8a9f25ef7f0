"""Issue 14: every number as accurate as it says.

The four cases of the issue's table, where nh = 1 was 1.3-9.3 % off but reported converged,
and the receptance at 800 Hz, as regression tests against a fine-setting solve of this solver:

- reference: raw passes at nh = 8 and 12 (one-support tracks: 64 and 128, where harmonics are
  cheap), quadrature tolerance 1e-6, extrapolated by the 1/Nt law of the truncation error
  (docs/MODEL.md, "Harmonic truncation"): E_ref = E_12 + (E_12 - E_8) Nt_8 / (Nt_12 - Nt_8).
  Its own uncertainty is taken as that extrapolation step, measured 0.03-0.22 % here (the
  largest, 0.22 %, for the stiff constant-damping track of case 2);
- the tolerance: a result flagged ``converged`` must have every E_i and the RMS within 0.5 % of
  the reference (the default tolerance, which the solver claims) and MDD within 2 x 0.5 % x
  max E_i (a difference of two E_i); a result whose estimate is above 0.5 % must say so
  (``converged`` False); and in both cases the truncation + quadrature estimate must not be
  below the true error by more than the reference's own uncertainty (the period part does not
  enter: reference and result share the period).

Each case is solved with automatic harmonics and with ``"harmonics": 1`` (the pipeline's and
the studies' old shortcut). Slow (~1 min on the development machine, most of it in case 2's
automatic choice, nh = 17): marked slow, it still runs in CI.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from trackdeg.core import SolverSettings, calibrate_section_lengths, solve, solve_pass
from trackdeg.core.harmonics import relative_change
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import RAIL_PROFILES, DampingModel, Rail, Support, Track, Wheel, hotspot_track
from trackdeg.core.receptance import receptance
from trackdeg.core.solution import Result

pytestmark = pytest.mark.filterwarnings("ignore::trackdeg.errors.ConvergenceWarning")

R54, R60 = RAIL_PROFILES["54E1"], RAIL_PROFILES["60E1"]
KMH = 1 / 3.6
TOL = 0.005


def support(kp: float = 200e6, cp: float = 30e3, ms: float = 142.5, kb: float = 50e6, cb: float = 55e3) -> Support:
    return Support(kp, cp, ms, kb, cb)


#: "Every parameter off-nominal" (the issue names none): 60E1 rail, pads 120 MN/m and 25 kNs/m,
#: sleepers 180 kg at 0.65 m, ballast 70 MN/m and 80 kNs/m, wheel 1,100 kg at 110 kN.
OFF_NOMINAL = support(kp=120e6, cp=25e3, ms=180.0, kb=70e6, cb=80e3)
OFF_WHEEL = Wheel(unsprung_mass=1100.0, static_load=110e3)


def _hotspot(rail: Rail, nominal: Support, ratios: list[float], kmh: float, damping: DampingModel = "constant_ratio",
             spacing: float = 0.6, wheel: Wheel | None = None) -> Track:
    """The period with N1/N3 calibrated at the case's speed (§3.2), as a case file without n1/n3."""
    n1, n3 = calibrate_section_lengths(rail, nominal, ratios, wheel or Wheel(), kmh * KMH, sleeper_spacing=spacing,
                                       damping_model=damping)
    return hotspot_track(rail, nominal, ratios, n1, n3, spacing, damping)


#: name -> (track builder, wheel, km/h); the rows of the issue's table
CASES = {
    "uniform_kb200_constant_135": (lambda: Track(R54, 0.6, (support(kb=200e6),)), Wheel(), 135.0),
    "kb100_constant_r075_110": (lambda: _hotspot(R54, support(kb=100e6), [0.75], 110.0, "constant"), Wheel(), 110.0),
    "pads1000_r025_300": (lambda: _hotspot(R54, support(kp=1000e6), [0.25], 300.0), Wheel(), 300.0),
    "off_nominal_200": (lambda: _hotspot(R60, OFF_NOMINAL, [0.7, 0.3, 0.55], 200.0, spacing=0.65,
                                         wheel=OFF_WHEEL), OFF_WHEEL, 200.0),
}


@functools.cache
def track_of(name: str) -> Track:
    return CASES[name][0]()


@functools.cache
def reference(name: str) -> tuple[np.ndarray, float]:
    """(E_ref [J], its uncertainty [-]): the 1/Nt extrapolation of two fine passes."""
    track, (_, wheel, kmh) = track_of(name), CASES[name]
    a, b = (64, 128) if track.n_supports == 1 else (8, 12)
    fine = SolverSettings(quadrature_tolerance=1e-6)
    ea = solve_pass(track, wheel, kmh * KMH, a, fine).energy
    eb = solve_pass(track, wheel, kmh * KMH, b, fine).energy
    na, nb = harmonic_count(track.n_supports, a), harmonic_count(track.n_supports, b)
    ref = eb + (eb - ea) * na / (nb - na)
    return ref, relative_change(eb, ref)


@functools.cache
def result(name: str, harmonics: int | None) -> Result:
    _, wheel, kmh = CASES[name]
    return solve(track_of(name), wheel, kmh * KMH, SolverSettings(harmonics=harmonics, histories=False))


@pytest.mark.slow
@pytest.mark.parametrize("harmonics", [None, 1])
@pytest.mark.parametrize("name", sorted(CASES))
def test_table_case_within_half_a_percent_or_flagged(name: str, harmonics: int | None) -> None:
    ref, unc = reference(name)
    assert unc < 0.0025  # the reference is sharper than the tolerance it checks
    r = result(name, harmonics)
    err = relative_change(r.energy, ref)
    rms_ref = float(np.sqrt(np.mean(ref**2)))
    if r.converged:
        assert err <= TOL
        assert abs(r.rms / rms_ref - 1) <= TOL
        mdd_ref = float(np.max(np.abs(np.diff(ref)))) if ref.size > 1 else 0.0
        assert abs(r.mdd - mdd_ref) <= 2 * TOL * float(np.max(ref))
    else:
        assert r.error_estimate > TOL
        assert "NOT CONVERGED" in r.settings["status"]
    # the estimate covers the true error (truncation + quadrature: reference and result share the period)
    assert err <= r.settings["truncation_error"] + r.settings["quadrature_error"] + unc


@pytest.mark.slow
def test_automatic_harmonics_converge_on_every_table_case() -> None:
    """The default settings reach the tolerance on all four (measured nh = 9, 17, 4, 4)."""
    for name in CASES:
        assert result(name, None).converged, (name, result(name, None).settings["status"])


@pytest.mark.slow
def test_pinned_harmonics_off_nominal_report_their_truncation_error() -> None:
    """Case 2 with ``harmonics = 1``: E_i -4.3 % off (the issue: -3.5 % on E_0 and RMS, -3.2 % on
    MDD, reported converged with an estimate of 1e-5). Now its truncation is estimated against
    nh = 2 and the uniform-track proxy, it is at least the true error, the result is flagged,
    and the message names truncation as the failing part with its size."""
    name = "kb100_constant_r075_110"
    ref, unc = reference(name)
    r = result(name, 1)
    true = relative_change(r.energy, ref)
    assert true > 0.03
    s = r.settings
    assert s["truncation_check"] == "pair"
    assert s["truncation_reference_harmonics"] == 2
    assert s["truncation_error"] >= true - unc
    assert not r.converged
    assert r.error_estimate == pytest.approx(s["quadrature_error"] + s["truncation_error"] + s["period_error"])
    assert f"truncation {100 * s['truncation_error']:.3g} %" in s["status"]
    # the uniform track of case 1 is checked against its own converged series: nh = 1 is 9.4 % low
    u = result("uniform_kb200_constant_135", 1)
    u_true = relative_change(u.energy, reference("uniform_kb200_constant_135")[0])
    assert u_true > 0.09
    assert u.settings["truncation_check"] == "uniform-series"
    assert u.settings["truncation_error"] == pytest.approx(u_true, rel=0.02)


@pytest.mark.parametrize("midspan", [False, True])
def test_receptance_at_800_hz_to_its_tolerance(midspan: bool) -> None:
    """The receptance at 800 Hz (nh = 8 was 2.0 % off at a support, 0.8 % at mid-span): the
    automatic choice reaches 1 % of |alpha| and says so, the true error against nh = 512
    (extrapolated with 256, uncertainty ~3e-4) is within it, and a pinned nh = 8 reports an
    estimate not below its true error."""
    track = Track(R54, 0.6, (support(),))
    f = np.array([800.0])
    fine = {nh: receptance(track, f, midspan=midspan, sleeper_harmonics=nh, rtol=1e-6).receptance
            for nh in (256, 512)}
    ref = 2 * fine[512] - fine[256]
    unc = float(np.abs(fine[512] - ref)[0] / np.abs(ref)[0])
    auto = receptance(track, f, midspan=midspan)
    true = float(np.abs(auto.receptance - ref)[0] / np.abs(ref)[0])
    assert auto.converged
    assert auto.error_estimate <= 0.01
    assert true <= auto.error_estimate + unc
    pinned = receptance(track, f, midspan=midspan, sleeper_harmonics=8)
    true8 = float(np.abs(pinned.receptance - ref)[0] / np.abs(ref)[0])
    assert pinned.sleeper_harmonics == 8
    assert true8 <= pinned.error_estimate + unc
    assert pinned.converged == (pinned.error_estimate <= 0.01)
