"""Sleeper harmonics for the thousands of sections of a network: chosen once per group, checked per section.

:func:`trackdeg.core.solver.solve` with automatic harmonics (``SolverSettings(harmonics=None)``)
chooses the number of sleeper harmonics nh of each solve and pays for it: every pass at nh is
checked against one at nh + 1 (the *pair* estimate of the truncation error,
:func:`trackdeg.core.harmonics.pair_error`), so a converged result costs at least two passes.
A network's sections are alike within a group of the same track parameters and traffic class
(:func:`harmonics_group_key`: rail, reference support, sleeper spacing, wheel, speed), and the
harmonic truncation error is set by the frequencies the wheel excites on that track
((nh + 1/2) v / l_s [Hz], docs/MODEL.md "Harmonic truncation"), not by the section. So:

1. :func:`calibrate_group` solves the group's most severe section (:func:`section_severity`)
   with automatic harmonics: its nh and its measured pair estimate become the group's
   :class:`GroupHarmonics`;
2. :func:`checked_solve` solves every section of the group at that nh (pinned) with the
   group's pair estimate as ``truncation_estimate``: one pass, whose own error estimate is
   still quadrature + max(group pair, the section's own uniform-track proxy,
   :func:`trackdeg.core.harmonics.proxy_error`) + the section's own period check;
3. a section whose estimate exceeds the tolerance although its quadrature and period parts
   are within it (so more harmonics can help) is *refined*: solved again with automatic
   harmonics from the group's nh (``start_harmonics``), which measures its own pair.

Why the most severe section: the truncation error comes from the support's contrast with the
reference (the harmonic coupling of Eqs. (25)-(27) in [1] is proportional to k_i - k_ref), so
the section with the softest support relative to its reference (smallest min r) needs the
most harmonics; among equally soft ones, more degraded supports (a wider defect) and a
shorter period (fewer Fourier terms Nt = nh N + (N - 1) // 2 for the same nh, so a larger
1/Nt error) are worse. A milder section solved at the group's nh is then over- rather than
under-resolved; the per-section check (proxy, period) catches what the group estimate cannot
see, and a section that still fails is refined instead of stored as non-converged.

Pure functions and frozen dataclasses (no I/O, no warnings filter: the caller decides what a
:class:`~trackdeg.errors.ConvergenceWarning` does). Units: SI; errors relative [-].

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

from trackdeg.core import solve
from trackdeg.core.calibration import lengthened
from trackdeg.core.params import Track
from trackdeg.core.solution import Result, SolverSettings
from trackdeg.errors import ParameterError
from trackdeg.network.lengths import network_section_lengths, quantised_support
from trackdeg.network.sections import Section
from trackdeg.network.types import TrafficClass

__all__ = [
    "CheckedSolve",
    "GroupHarmonics",
    "HarmonicsGroupKey",
    "automatic",
    "calibrate_group",
    "checked_solve",
    "harmonics_group_key",
    "lengthened_section",
    "section_severity",
    "solve_section",
    "worst_jobs",
]

#: A group of sections that share one harmonic count: (rail, quantised reference support,
#: sleeper spacing [m], wheel, speed [m/s]), all hashable and picklable.
HarmonicsGroupKey = tuple[Any, ...]


@dataclass(frozen=True)
class GroupHarmonics:
    """The harmonic count of a group and its measured truncation estimate.

    Attributes
    ----------
    harmonics : int
        Sleeper harmonics nh [-] the group's sections are solved with (pinned).
    truncation_estimate : float
        The pair estimate (nh against nh + 1, :func:`trackdeg.core.harmonics.pair_error`)
        measured on the group's most severe section [-]; handed to every section's solve as
        ``truncation_estimate``.
    """

    harmonics: int
    truncation_estimate: float

    def __post_init__(self) -> None:
        if self.harmonics < 1:
            raise ParameterError("harmonics", f"must be >= 1, got {self.harmonics}")
        if not self.truncation_estimate >= 0.0:  # also refuses NaN
            raise ParameterError("truncation_estimate", f"must be >= 0, got {self.truncation_estimate!r}")


@dataclass(frozen=True)
class CheckedSolve:
    """What :func:`checked_solve` solved.

    Attributes
    ----------
    section : Section
        The section solved (lengthened for its class where §3.2 asked for it).
    result : Result
        The solver's result (``result.settings["sleeper_harmonics"]`` is the nh used).
    refined : bool
        True where the group's nh failed the section's check and the section was solved
        again with automatic harmonics.
    """

    section: Section
    result: Result
    refined: bool


def harmonics_group_key(section: Section, traffic: TrafficClass) -> HarmonicsGroupKey:
    """The group of ``section`` under ``traffic``: (rail, reference support on the N1/N3
    calibration's grid, sleeper spacing [m], wheel, speed [m/s]) — what sets the frequencies
    the wheel excites and the track's resonances, hence the harmonic count.

    The reference support of an idealised section is the local baseline (a rolling median), a
    little different at every hotspot; it is quantised as the N1/N3 keys are
    (:func:`trackdeg.network.lengths.quantised_support`: ballast stiffness rounded down on a
    20 % grid), so a track's hotspots share a few groups. The traffic class enters by its
    physics (wheel and speed), not by its name or axle count."""
    t = section.track
    return (t.rail, quantised_support(t.reference), t.sleeper_spacing, traffic.wheel, traffic.speed)


def section_severity(section: Section) -> tuple[float, int, int, str]:
    """Sort key of a section's need for harmonics, most severe first (smallest key): the
    smallest r = k_b,i / k_b,ref over the period's supports [-] (0 for a reference without
    ballast stiffness), then more degraded supports, then fewer supports (a shorter period),
    then the section key (a deterministic tie-break)."""
    t = section.track
    k_ref = t.reference.ballast_stiffness
    r_min = min(s.ballast_stiffness for s in t.supports) / k_ref if k_ref > 0 else 0.0
    return (float(r_min), -len(t.degraded), t.n_supports, section.key)


def worst_jobs(jobs: Iterable[tuple[Section, TrafficClass]]) -> dict[HarmonicsGroupKey, tuple[Section, TrafficClass]]:
    """The most severe (:func:`section_severity`) ``(section, traffic)`` job of every group
    (:func:`harmonics_group_key`), in the order the groups first appear."""
    out: dict[HarmonicsGroupKey, tuple[Section, TrafficClass]] = {}
    for section, traffic in jobs:
        key = harmonics_group_key(section, traffic)
        if key not in out or section_severity(section) < section_severity(out[key][0]):
            out[key] = (section, traffic)
    return out


def lengthened_section(section: Section, traffic: TrafficClass) -> Section | None:
    """An ``idealised`` section whose period is too short (§3.2) under ``traffic``, with N1/N3
    chosen again for that class (:func:`trackdeg.network.lengths.network_section_lengths`; if the
    calibration agrees with the old ones, both grow by the §3.2 step,
    :func:`trackdeg.core.calibration.lengthened`) by adding nominal supports at both ends;
    None for ``measured`` sections (their ends are measured, not nominal, supports)."""
    t = section.track
    if section.mode != "idealised" or not t.degraded or t.reference.ballast_stiffness <= 0:
        return None
    ref = t.reference
    ratios = [t.supports[i].ballast_stiffness / ref.ballast_stiffness for i in t.degraded]
    n1, n3 = network_section_lengths(t.rail, ref, ratios, traffic.wheel, traffic.speed,
                                     sleeper_spacing=t.sleeper_spacing)
    n1, n3 = max(n1, section.n1), max(n3, section.n3)
    if (n1, n3) == (section.n1, section.n3):
        n1, n3 = lengthened(n1, n3)
    supports = (ref,) * (n1 - section.n1) + t.supports + (ref,) * (n3 - section.n3)
    track = Track(t.rail, t.sleeper_spacing, supports, ref, tuple(i + n1 - section.n1 for i in t.degraded))
    return replace(section, n1=n1, n3=n3, track=track)


def automatic(settings: SolverSettings) -> SolverSettings:
    """``settings`` with automatic harmonics (``harmonics=None``)."""
    return replace(settings, harmonics=None)


def solve_section(section: Section, traffic: TrafficClass, settings: SolverSettings, *,
                  start_harmonics: int | None = None,
                  truncation_estimate: float | None = None) -> tuple[Section, Result]:
    """:func:`trackdeg.core.solver.solve` of ``section`` under ``traffic``; a period too short
    for this class (its §3.2 end deviation above the tolerance) is solved once more on
    :func:`lengthened_section` (the lengths were chosen for the track's fastest class; the wake
    is longest near the wheel/track resonance, not always at the top speed). Returns the
    section solved and its result."""
    result = solve(section.track, traffic.wheel, traffic.speed, settings, start_harmonics=start_harmonics,
                   truncation_estimate=truncation_estimate)
    end_dev = result.settings.get("end_deviation")
    if end_dev is not None and end_dev > settings.tolerance:
        longer = lengthened_section(section, traffic)
        if longer is not None:
            section = longer
            result = solve(section.track, traffic.wheel, traffic.speed, settings, start_harmonics=start_harmonics,
                           truncation_estimate=truncation_estimate)
    return section, result


def calibrate_group(section: Section, traffic: TrafficClass, settings: SolverSettings) -> GroupHarmonics:
    """The :class:`GroupHarmonics` of a group, measured on its most severe section
    (:func:`worst_jobs`): :func:`solve_section` with automatic harmonics (no histories), its
    nh (``result.settings["sleeper_harmonics"]``) and the pair estimate at that nh
    (``"truncation_pair"``; the uniform track's series estimate where the period is uniform).
    Where even the automatic choice stopped short (``max_harmonics`` or the work budget) the
    estimate is what it reached: the group's sections then fail their check and are refined."""
    _, result = solve_section(section, traffic, replace(automatic(settings), histories=False))
    info = result.settings
    pair = info.get("truncation_pair")
    estimate = float(pair if pair is not None else info["truncation_error"])
    return GroupHarmonics(int(info["sleeper_harmonics"]), estimate if math.isfinite(estimate) else math.inf)


def checked_solve(section: Section, traffic: TrafficClass, settings: SolverSettings,
                  group: GroupHarmonics | None = None) -> CheckedSolve:
    """One section under one class at its group's harmonics, checked, refined where it fails.

    Without ``group``: :func:`solve_section` with automatic harmonics. With it: pinned at
    ``group.harmonics`` with ``truncation_estimate=group.truncation_estimate`` (one pass; the
    result's error estimate = quadrature + max(group pair, the section's uniform-track proxy)
    + the section's period error). If that exceeds ``settings.tolerance`` while quadrature +
    period are within it (the truncation is what fails, so more harmonics help), the section
    is solved again with automatic harmonics starting at the group's nh (it measures its own
    pair; ``refined=True``). A failing period or quadrature is not refined: more harmonics
    cannot mend it, the result stays flagged ``converged=False``.
    """
    if group is None:
        solved, result = solve_section(section, traffic, automatic(settings))
        return CheckedSolve(solved, result, False)
    pinned = replace(settings, harmonics=group.harmonics)
    solved, result = solve_section(section, traffic, pinned, truncation_estimate=group.truncation_estimate)
    if result.converged:
        return CheckedSolve(solved, result, False)
    info = result.settings
    if info["quadrature_error"] + info["period_error"] > settings.tolerance:
        return CheckedSolve(solved, result, False)
    solved, result = solve_section(solved, traffic, automatic(settings), start_harmonics=group.harmonics)
    return CheckedSolve(solved, result, True)
