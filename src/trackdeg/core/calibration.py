"""The section lengths N1 and N3 of a hotspot period, by the convergence criterion of §3.2 in [1].

A hotspot period is N1 nominal supports, the N2 degraded ones and N3 nominal supports, repeated
every l* = N l_s. It is long enough when the influence of the non-uniformity has vanished at both
extremities: E at the first and the last support within a tolerance of the uniform-track value
(:func:`end_deviation`). This module holds the one §3.2 lengthening step (:func:`lengthened`,
x :data:`PERIOD_GROWTH`), the solve-and-lengthen loop built on it (:func:`solve_with_clean_ends`),
the calibration of N1/N3 for a hotspot (:func:`calibrate_section_lengths`) and the hotspot solve
that uses it (:func:`solve_hotspot`).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from trackdeg.core.indicators import end_deviation
from trackdeg.core.params import DampingModel, Rail, Support, Track, Wheel, hotspot_track
from trackdeg.core.passes import solve_pass
from trackdeg.core.solution import Result, SolverSettings
from trackdeg.core.solver import solve, uniform_energy, uniform_settings
from trackdeg.errors import ConvergenceWarning
from trackdeg.units import KMH_PER_M_PER_S

__all__ = ["MAX_CALIBRATED_SUPPORTS", "PERIOD_GROWTH", "PERIOD_SHARE", "calibrate_section_lengths", "end_deviation",
           "lengthened", "solve_hotspot", "solve_with_clean_ends"]

#: Growth factor of N1/N3 per lengthening step of a period that is too short (§3.2) [-].
PERIOD_GROWTH = 1.5

#: The share of the tolerance that calibrated lengths leave to the period part of a result's
#: error (its end deviation); the rest is for truncation and quadrature, which cost far more
#: to lower (a pass costs ~N^2 in the period length but ~nh^3 in the harmonics) [-].
PERIOD_SHARE = 0.25


def lengthened(n1: int, n3: int, *, upstream: bool = True, downstream: bool = True,
               factor: float = PERIOD_GROWTH) -> tuple[int, int]:
    """N1 and/or N3 times ``factor``, rounded up: the §3.2 step for a period that is too short.

    Parameters
    ----------
    n1, n3 : int
        Nominal supports before (N1) and after (N3) the degraded ones [-].
    upstream, downstream : bool
        Lengthen N1 (before the defect) and/or N3 (after it, the wake).
    factor : float
        Growth factor [-], default :data:`PERIOD_GROWTH`.

    Returns
    -------
    tuple of int
        The new (N1, N3) [-]; a side not lengthened is returned unchanged.
    """
    new1 = int(math.ceil(factor * n1)) if upstream else int(n1)
    new3 = int(math.ceil(factor * n3)) if downstream else int(n3)
    return new1, new3


def solve_with_clean_ends(
    build: Callable[[int, int], Track],
    n1: int,
    n3: int,
    wheel: Wheel,
    speed: float,
    settings: SolverSettings,
    *,
    tolerance: float,
    max_extensions: int,
    upstream: bool = True,
    start_harmonics: int | None = None,
) -> tuple[Result, int, int]:
    """Solve the period ``build(n1, n3)``, lengthening it until its ends are clean (§3.2 in [1]).

    While the solution's :func:`end_deviation` (from its ``energy`` and ``uniform_energy``)
    exceeds ``tolerance``, N1 (if ``upstream``) and N3 grow by :func:`lengthened` and the
    period is solved again, at most ``max_extensions`` times. Only the last solve's
    :class:`~trackdeg.errors.ConvergenceWarning` reaches the caller.

    Parameters
    ----------
    build : callable
        (N1, N3) -> the period :class:`~trackdeg.core.params.Track`.
    n1, n3 : int
        Initial N1, N3 [-].
    wheel : Wheel
        The wheel.
    speed : float
        v [m/s].
    settings : SolverSettings
        Numerical settings of every solve.
    tolerance : float
        Largest accepted end deviation [-].
    max_extensions : int
        Largest number of lengthenings (0: one solve, no lengthening) [-].
    upstream : bool
        Lengthen N1 as well as N3 (default); False grows only the wake side N3.
    start_harmonics : int, optional
        Automatic harmonics: the nh every solve's search starts at
        (:func:`trackdeg.core.solver.solve`; a family of cases carries it from one to the next).

    Returns
    -------
    tuple
        (result, N1, N3) of the last solve.
    """
    attempt = 0
    while True:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            result = solve(build(n1, n3), wheel, speed, settings, start_harmonics=start_harmonics)
        if attempt >= max_extensions or end_deviation(result.energy, result.uniform_energy) <= tolerance:
            for w in caught:
                warnings.warn(w.message, w.category, stacklevel=2)
            return result, n1, n3
        n1, n3 = lengthened(n1, n3, upstream=upstream)
        attempt += 1


# --------------------------------------------------------------------------------------
# Section lengths N1, N3 of a hotspot by the convergence criterion of §3.2
# --------------------------------------------------------------------------------------


def _initial_lengths(speed: float) -> tuple[int, int]:
    """A generous trial N1, N3 [-] at speed ``speed`` [m/s]: the wake behind a defect lengthens
    with speed."""
    kmh = round(speed * KMH_PER_M_PER_S, 6)  # round: 300/3.6*3.6 is not 300
    return 10, 15 + int(math.ceil(kmh / 6.0))


#: Largest period the calibration will propose [supports].
MAX_CALIBRATED_SUPPORTS = 241


def calibrate_section_lengths(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
    settings: SolverSettings | None = None,
    max_iterations: int = 6,
) -> tuple[int, int]:
    """N1 and N3 [-] for a hotspot of degraded supports with stiffness ratios ``ratios``.

    The convergence criterion of §3.2 in [1]: the influence of the non-uniformity has
    vanished at both extremities of the period, i.e. E at the first and the last support is
    within ``tolerance`` of the uniform-track value (:func:`end_deviation`). Here
    :data:`PERIOD_SHARE` of it (the period part of a result's error budget, the rest left to
    truncation and quadrature), and read off one long trial period: the
    influence extends upstream to the farthest support before the defect, and downstream to
    the farthest one after it, that is off the uniform value by more than that; N1 and N3 reach
    one support beyond (the wake oscillates, so it is its farthest excursion that counts, not
    the last support). The trial period grows by :func:`lengthened` until its own ends are
    clean; the chosen lengths are then verified by a solve. Warns (ConvergenceWarning) and
    returns the best lengths found if ``max_iterations`` trials or MAX_CALIBRATED_SUPPORTS do
    not suffice.

    Parameters
    ----------
    rail : Rail
        The rail.
    nominal : Support
        The nominal (reference) support.
    ratios : sequence of float
        r = k_b / k_b,nominal of the N2 degraded supports, in the direction of travel [-].
    wheel : Wheel
        The wheel.
    speed : float
        v [m/s].
    sleeper_spacing : float
        l_s [m].
    damping_model : {"constant_ratio", "constant"}
        Ballast damping of the degraded supports.
    tolerance : float
        The §3.2 end tolerance [-].
    settings : SolverSettings, optional
        Settings of the trial solves (default nh = 1 at ``tolerance``, no histories): raw
        passes (:func:`~trackdeg.core.passes.solve_pass`), whose ends are compared with E_u at
        the same harmonics, so their common truncation cancels.
    max_iterations : int
        Largest number of trial periods [-].

    Returns
    -------
    tuple of int
        (N1, N3) [-].
    """
    settings = settings or SolverSettings(harmonics=1, tolerance=tolerance, histories=False)
    ratios = [float(r) for r in ratios]
    n2 = len(ratios)
    target = PERIOD_SHARE * tolerance
    nh = settings.harmonics or 1
    base = Track(rail, sleeper_spacing, (nominal,), nominal)
    e_uni = uniform_energy(base, wheel, speed, uniform_settings(settings, nh))

    def energies(n1: int, n3: int) -> np.ndarray:
        # raw passes: only the ends' energies are read, against E_u at the same harmonics
        track = hotspot_track(rail, nominal, ratios, n1, n3, sleeper_spacing, damping_model)
        return solve_pass(track, wheel, speed, nh, settings).energy

    # 1. a trial period long enough that its own ends are clean
    t1, t3 = _initial_lengths(speed)
    for _ in range(max_iterations):
        energy = energies(t1, t3)
        if end_deviation(energy, e_uni) <= target:
            break
        if t1 + t3 + n2 >= MAX_CALIBRATED_SUPPORTS:
            warnings.warn(
                f"N1/N3 calibration did not converge at {speed * KMH_PER_M_PER_S:.0f} km/h within "
                f"{MAX_CALIBRATED_SUPPORTS} supports; using N1={t1}, N3={t3}",
                ConvergenceWarning,
                stacklevel=2,
            )
            return t1, t3
        t1, t3 = lengthened(t1, t3)
        t3 = min(t3, MAX_CALIBRATED_SUPPORTS - n2 - t1)
    # 2. the influence's extents read off it: one clean support beyond the farthest excursion
    dev = np.abs(energy - e_uni) / e_uni
    off_up = np.flatnonzero(dev[:t1] > target)
    off_down = np.flatnonzero(dev[t1 + n2 :] > target)
    n1 = max(2, t1 - int(off_up[0]) + 1) if off_up.size else 2
    n3 = max(3, int(off_down[-1]) + 2) if off_down.size else 3
    # 3. verified on the short period (the periodic images now overlap a little)
    for _ in range(8):
        if n1 >= t1 and n3 >= t3:
            break
        end = np.abs(energies(n1, n3) - e_uni) / e_uni
        if end[0] <= target and end[-1] <= target:
            return n1, n3
        if end[-1] > target:
            n3 = min(int(math.ceil(1.2 * n3)) + 1, t3)
        if end[0] > target:
            n1 = min(n1 + 1 + n1 // 4, t1)
    return t1, t3


def solve_hotspot(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    n1: int | None = None,
    n3: int | None = None,
    damping_model: DampingModel = "constant_ratio",
    settings: SolverSettings | None = None,
) -> Result:
    """Solve the period N1 nominal + degraded (``ratios``) + N3 nominal supports (§3.2 in [1]).

    Parameters
    ----------
    rail, nominal, ratios, wheel, speed, sleeper_spacing, damping_model
        As for :func:`calibrate_section_lengths` (speed [m/s], spacing [m], ratios [-]).
    n1, n3 : int, optional
        N1, N3 [-]; one left as None is chosen by :func:`calibrate_section_lengths` at the
        settings' tolerance.
    settings : SolverSettings, optional
        Settings of the solve (default :class:`SolverSettings`).

    Returns
    -------
    Result
        The solution; ``settings["n1"]``, ``["n2"]``, ``["n3"]`` give the period used.
    """
    settings = settings or SolverSettings()
    if n1 is None or n3 is None:
        c1, c3 = calibrate_section_lengths(
            rail, nominal, ratios, wheel, speed,
            sleeper_spacing=sleeper_spacing, damping_model=damping_model, tolerance=settings.tolerance,
        )
        n1 = c1 if n1 is None else n1
        n3 = c3 if n3 is None else n3
    track = hotspot_track(rail, nominal, ratios, n1, n3, sleeper_spacing, damping_model)
    return solve(track, wheel, speed, settings)

