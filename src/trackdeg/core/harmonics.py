"""The harmonic truncation error of a solve: the pair estimate and the uniform-track proxy.

The rail and contact-force expansions keep nh sleeper harmonics (Eq. (11) in [1]; Nt = nh N +
(N - 1) // 2). Truncating them errs in two ways (docs/MODEL.md, "Harmonic truncation"):

- slowly, like ~1/Nt: the rail's Fourier coefficients decay algebraically (the shear force
  jumps at every support and under the wheel);
- in jumps: the force harmonics reach (nh + 1/2) v / l_s [Hz], and where a resonance of the
  wheel on the track lies above that (the coupled wheel/track resonance at ~40-70 Hz, the
  rail-on-pad resonance at 300-400 Hz with stiff pads), the harmonic that reaches it changes the
  energies by up to ~20 %, however small the change from nh to nh + 1 was below it.

Every :class:`~trackdeg.core.solution.Result` therefore carries the larger of two estimates:

- :func:`pair_error`: the solve at nh against one at nh + 1 (the 1/Nt extrapolation of the
  change, :data:`PAIR_SAFETY` times);
- :func:`proxy_error`: the uniform track of the period's nominal (and of its stiffest) support,
  a one-support period whose harmonics are cheap, solved at nh + 1 and at enough harmonics to
  reach :data:`PROXY_TOP_FREQUENCY`: how much the energies still change beyond nh + 1 there,
  :data:`PROXY_SAFETY` times. It sees the resonances the pair cannot.

The constants were chosen on 77 cases (11 tracks x 7 speeds, nh = 1..7 against a reference of
nh = 8 and 12 extrapolated; docs/MODEL.md gives the table and the script).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import functools
import math

import numpy as np

from trackdeg.core.budget import MAX_PASS_WORK, pass_cost
from trackdeg.core.kernels import Method
from trackdeg.core.params import Rail, Support, Track, Wheel
from trackdeg.core.passes import solve_pass
from trackdeg.core.solution import SolverSettings

__all__ = ["PAIR_SAFETY", "PROXY_MAX_HARMONICS", "PROXY_SAFETY", "PROXY_TOP_FREQUENCY", "RELATIVE_FLOOR",
           "TRUNCATION_SAFETY", "clear_harmonic_caches", "pair_error", "proxy_error", "proxy_reference_harmonics",
           "proxy_supports", "relative_change", "truncation_error", "uniform_limit", "uniform_pass_energy",
           "uniform_truncation_error"]

#: Safety factor of :func:`pair_error` on the 1/Nt extrapolation of the change from nh to
#: nh + 1 [-].
PAIR_SAFETY = 1.0
#: Safety factor of :func:`proxy_error` on the uniform track's change beyond nh + 1 [-]: a
#: defect excites a resonance more broadly than the sleeper passing alone (measured: up to 3x
#: the uniform track's jump for a hanging sleeper or a measured period).
PROXY_SAFETY = 3.0
#: How far up the uniform proxy's harmonics reach [Hz]: above the rail-on-pad resonance of
#: the Table 1 range (~415 Hz nominal, ~340 Hz with 1,000 MN/m pads).
PROXY_TOP_FREQUENCY = 600.0
#: Largest nh of the proxy's reference solve, unless 4 (nh + 1) is more [-]: below ~20 km/h
#: the reference then stops short of PROXY_TOP_FREQUENCY (298 Hz at 10 km/h), where the
#: rail-on-pad resonance changes the energies by <= 0.05 % (1,000 MN/m pads; measured) and
#: the reference's cost would grow like 1/v^3.
PROXY_MAX_HARMONICS = 64
#: Supports dissipating less than this fraction of the largest E_i are measured against it
#: (a hanging sleeper with c_b = 0 dissipates nothing) [-].
RELATIVE_FLOOR = 1e-3
#: Safety factor of :func:`truncation_error` (the estimate of the finer of two solves) [-].
TRUNCATION_SAFETY = 2.0


def relative_change(energy: np.ndarray, reference: np.ndarray) -> float:
    """max_i |E_i - R_i| / max(|R_i|, RELATIVE_FLOOR max_j |R_j|) [-]; 0 if every R_i is 0."""
    e = np.asarray(energy, dtype=float)
    ref = np.asarray(reference, dtype=float)
    top = float(np.max(np.abs(ref))) if ref.size else 0.0
    if top <= 0.0:
        return 0.0 if not np.any(e) else float("inf")
    scale = np.maximum(np.abs(ref), RELATIVE_FLOOR * top)
    return float(np.max(np.abs(e - ref) / scale))


def pair_error(energy: np.ndarray, nt: int, energy_ref: np.ndarray, nt_ref: int) -> float:
    """Estimated relative truncation error of ``energy`` (Nt = ``nt``) from a solve at more
    harmonics (Nt_ref = ``nt_ref`` > ``nt``) [-].

    With err(Nt) ~ c / Nt, E(Nt_ref) - E(Nt) = c (1/Nt - 1/Nt_ref), so the error of the
    coarser solve is |E(Nt_ref) - E(Nt)| Nt_ref / (Nt_ref - Nt), times :data:`PAIR_SAFETY`.

    Parameters
    ----------
    energy, energy_ref : ndarray
        (N,) E_i at Nt and at Nt_ref [J].
    nt, nt_ref : int
        The two Nt [-].

    Returns
    -------
    float
        The max over supports [-] (relative to each support's energy, :func:`relative_change`).
    """
    return PAIR_SAFETY * relative_change(energy, energy_ref) * nt_ref / (nt_ref - nt)


def truncation_error(e_prev: np.ndarray, nt_prev: int, e: np.ndarray, nt: int) -> float:
    """Estimated relative truncation error of the *finer* of two solves, ``e`` (Nt = ``nt``),
    from the coarser ``e_prev`` (Nt = ``nt_prev`` < ``nt``): the 1/Nt extrapolation
    |E - E_prev| Nt_prev / (Nt - Nt_prev), times :data:`TRUNCATION_SAFETY` [-].

    Kept for callers of trackdeg 0.2; :func:`trackdeg.core.solver.solve` estimates the error
    of the solve it reports with :func:`pair_error` and :func:`proxy_error`.
    """
    return float(TRUNCATION_SAFETY * relative_change(e, e_prev) * nt_prev / (nt - nt_prev))


# --------------------------------------------------------------------------------------
# The uniform-track proxy
# --------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=16384)
def uniform_pass_energy(rail: Rail, spacing: float, support: Support, wheel: Wheel, speed: float, nh: int,
                        quad_rtol: float, method: Method) -> tuple[float, float]:
    """E [J] and the quadrature error [-] of the one-support uniform track of ``support`` at
    ``nh`` sleeper harmonics (Nt = nh): a raw pass, cached on its frozen inputs."""
    track = Track(rail, spacing, (support,), support)
    settings = SolverSettings(quadrature_tolerance=quad_rtol, method=method, histories=False)
    p = solve_pass(track, wheel, speed, nh, settings)
    return float(p.energy[0]), float(p.quad_error)


def proxy_reference_harmonics(spacing: float, speed: float, nh: int) -> int:
    """nh of the proxy's reference [-]: reaching PROXY_TOP_FREQUENCY, (nh + 1/2) v / l_s >= f_top,
    and at least 4 (nh + 1); at most PROXY_MAX_HARMONICS unless 4 (nh + 1) is more. Below
    ~100 km/h the frequency term decides, so the solves at nh = 1, 2, ... share one reference."""
    need = max(4 * (nh + 1), int(math.ceil(PROXY_TOP_FREQUENCY * spacing / speed - 0.5)), 2)
    return int(min(need, max(PROXY_MAX_HARMONICS, 4 * (nh + 1))))


def uniform_limit(rail: Rail, spacing: float, support: Support, wheel: Wheel, speed: float,
                  settings: SolverSettings, nh: int = 1) -> tuple[float, int]:
    """The converged E [J] of the one-support uniform track of ``support``, and the nh of its
    reference solve [-].

    E(nh_hi) extrapolated with E(nh_hi / 2) by 1/Nt (Nt = nh for one support), nh_hi reaching
    :data:`PROXY_TOP_FREQUENCY` (and at least 4 (``nh`` + 1)), within the work budget.
    """
    top = proxy_reference_harmonics(spacing, speed, nh)
    one = Track(rail, spacing, (support,), support)
    while top > 2 and pass_cost(one, top, speed, settings.method).work > 0.2 * MAX_PASS_WORK:
        top //= 2
    half = max(1, top // 2)
    e_hi, _ = uniform_pass_energy(rail, spacing, support, wheel, speed, top, settings.quad_rtol, settings.method)
    e_half, _ = uniform_pass_energy(rail, spacing, support, wheel, speed, half, settings.quad_rtol, settings.method)
    return e_hi + (e_hi - e_half) * half / (top - half), top


def uniform_truncation_error(rail: Rail, spacing: float, support: Support, wheel: Wheel, speed: float,
                             settings: SolverSettings, nh: int) -> float:
    """|E(nh) / E_converged - 1| of the one-support uniform track of ``support`` [-]
    (:func:`uniform_limit`); 0 where it dissipates nothing (c_b = 0)."""
    e_inf, _ = uniform_limit(rail, spacing, support, wheel, speed, settings, nh)
    if e_inf <= 0.0:
        return 0.0
    e, _ = uniform_pass_energy(rail, spacing, support, wheel, speed, nh, settings.quad_rtol, settings.method)
    return abs(e / e_inf - 1.0)


def proxy_supports(track: Track) -> tuple[Support, ...]:
    """The supports whose uniform tracks stand in for ``track``'s resonances: the nominal
    (reference) support and, if another, the one with the stiffest ballast (a hard spot or a
    measured period resonates higher and less damped)."""
    stiff = max(track.supports, key=lambda s: (s.ballast_stiffness, -s.ballast_damping))
    if stiff == track.reference or stiff.ballast_stiffness <= track.reference.ballast_stiffness:
        return (track.reference,)
    return (track.reference, stiff)


def proxy_error(track: Track, wheel: Wheel, speed: float, settings: SolverSettings, nh: int) -> float:
    """:data:`PROXY_SAFETY` times the largest :func:`uniform_truncation_error` at ``nh`` + 1
    over :func:`proxy_supports`: the change the uniform tracks still undergo beyond the
    comparison solve at nh + 1 [-]."""
    return PROXY_SAFETY * max(
        uniform_truncation_error(track.rail, track.sleeper_spacing, s, wheel, speed, settings, nh + 1)
        for s in proxy_supports(track)
    )


def clear_harmonic_caches() -> None:
    """Forget the cached uniform-track passes (benchmarks measure cold solves)."""
    uniform_pass_energy.cache_clear()
