"""Ranking hotspots by their expected yearly differential dissipation (pure functions).

A *physical* hotspot is one stretch of one track (line, track, first..last degraded sleeper).
It is evaluated once per direction of travel of its track (one model section per direction,
:mod:`trackdeg.network.sections`) and, in each direction, once per traffic class that runs
there. The maximum differential dissipation MDD [J per axle passage] of one class in one
direction, times that class's axle passages per year (as the operations file gives them for
the track, in each direction it is run), is that evaluation's yearly contribution; the
hotspot's score is the sum over its directions d and classes c:

    score_J_per_year = sum_d sum_c MDD_dc * axles_per_day_c * 365    [J/yr]

The RMS-based score replaces MDD_c by RMS(DD)_c, the root mean square of the differential
dissipation over the supports of the period (a measure of the whole section rather than its
worst support):

    score_rms_J_per_year = sum_d sum_c RMS(DD)_dc * axles_per_day_c * 365  [J/yr]

``worst_traffic`` and ``worst_direction`` are the class and direction of the largest yearly MDD
contribution (ties: the class name, then the direction, first in alphabetical order),
``worst_mdd_J`` that evaluation's MDD per passage, and the score's ``hotspot`` is that
direction's section key (the section the store links the ranking to).

The loads of one physical hotspot share a :attr:`TrafficLoad.physical` key
(:func:`trackdeg.network.physical.physical_key`); a load without one is a hotspot of its own
(its section key), as before physical hotspots existed.

Hotspots are ranked 1, 2, ... by descending score, within the whole run (the network of the run,
``rank``), within their line (``rank_in_line``) and within their track (``rank_in_track``).
Equal scores are ordered by the physical key, so ranks are always 1..n without gaps or ties.

Nothing here touches a database; :func:`trackdeg.store.write.rank` is the one adapter from a
run's hotspots and evaluations to :func:`rank_hotspots`, called once per run.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

from trackdeg.errors import ParameterError
from trackdeg.units import DAYS_PER_YEAR


@dataclass(frozen=True)
class TrafficLoad:
    """One evaluation as the ranking sees it: a hotspot under one traffic class.

    Attributes
    ----------
    hotspot : str
        Key of the evaluated section (hotspot and direction; unique within the run).
    line_id, track : str
        Where the hotspot lies.
    traffic : str
        Traffic class name.
    mdd_J : float
        Maximum differential dissipation per axle passage [J].
    rms_dd_J : float
        RMS over the supports of the differential dissipation per axle passage [J].
    axles_per_day : float
        Axle passages of this class per day [1/d].
    direction : str
        Direction of travel of the section (``up`` or ``down``).
    physical : str or None
        Key of the physical hotspot the section belongs to; None: the section is its own.
    """

    hotspot: str
    line_id: str
    track: str
    traffic: str
    mdd_J: float
    rms_dd_J: float
    axles_per_day: float
    direction: str = "up"
    physical: str | None = None

    @property
    def group(self) -> str:
        """The key the ranking groups by: :attr:`physical`, else :attr:`hotspot`."""
        return self.physical if self.physical is not None else self.hotspot

    def __post_init__(self) -> None:
        for name in ("mdd_J", "rms_dd_J", "axles_per_day"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ParameterError(name, f"must be finite, got {value!r} ({self.hotspot}, {self.traffic})")
        if self.axles_per_day < 0.0:
            raise ParameterError("axles_per_day", f"must be >= 0, got {self.axles_per_day!r}")


@dataclass(frozen=True)
class HotspotScore:
    """The ranking of one hotspot (see the module docstring for the definitions).

    Attributes
    ----------
    hotspot : str
        Section key of the worst direction (the section the store links the ranking to).
    line_id, track : str
    score_J_per_year : float
        Sum over directions and classes of MDD x axle passages per year [J/yr].
    score_rms_J_per_year : float
        Sum over directions and classes of RMS(DD) x axle passages per year [J/yr].
    worst_traffic : str
        Class with the largest yearly MDD contribution.
    worst_mdd_J : float
        MDD per axle passage of ``worst_traffic`` in ``worst_direction`` [J].
    rank, rank_in_line, rank_in_track : int
        1 = highest score, within the run, the line and the track.
    physical : str
        Key of the physical hotspot (:attr:`TrafficLoad.group`).
    sections : tuple of str
        Section keys of every evaluated direction, sorted.
    worst_direction : str
        Direction of the largest yearly MDD contribution.
    direction_count : int
        Directions the hotspot was evaluated in [-].
    """

    hotspot: str
    line_id: str
    track: str
    score_J_per_year: float
    score_rms_J_per_year: float
    worst_traffic: str
    worst_mdd_J: float
    rank: int
    rank_in_line: int
    rank_in_track: int
    physical: str = ""
    sections: tuple[str, ...] = ()
    worst_direction: str = "up"
    direction_count: int = 1


def annual_energy(energy_per_passage_J: float, axles_per_day: float) -> float:
    """Energy per year [J/yr] of ``energy_per_passage_J`` [J] dissipated at every one of
    ``axles_per_day`` [1/d] axle passages: E * n * 365 (:data:`trackdeg.units.DAYS_PER_YEAR`)."""
    return energy_per_passage_J * axles_per_day * DAYS_PER_YEAR


def rank_hotspots(loads: Iterable[TrafficLoad]) -> list[HotspotScore]:
    """Score and rank the (physical) hotspots of ``loads``; returns one :class:`HotspotScore`
    per hotspot (:attr:`TrafficLoad.group`), ordered by ``rank``.

    Raises :class:`~trackdeg.errors.ParameterError` if a section has the same traffic class
    twice, a hotspot appears under two different tracks, or two sections of one hotspot run in
    the same direction.
    """
    by_hotspot: dict[str, list[TrafficLoad]] = defaultdict(list)
    for load in loads:
        by_hotspot[load.group].append(load)

    partial: list[tuple[str, str, str, float, float, TrafficLoad, tuple[str, ...], int]] = []
    for key, group in by_hotspot.items():
        places = {(g.line_id, g.track) for g in group}
        if len(places) != 1:
            raise ParameterError("hotspot", f"{key!r} appears on several tracks: {sorted(places)}")
        evaluated = [(g.hotspot, g.traffic) for g in group]
        if len(set(evaluated)) != len(evaluated):
            classes = sorted(g.traffic for g in group)
            raise ParameterError("traffic", f"hotspot {key!r} has a traffic class twice: {classes}")
        section_of: dict[str, str] = {}
        for g in group:
            if section_of.setdefault(g.direction, g.hotspot) != g.hotspot:
                raise ParameterError("direction", f"hotspot {key!r} has two sections in direction {g.direction!r}: "
                                     f"{sorted({section_of[g.direction], g.hotspot})}")
        contributions = [(annual_energy(g.mdd_J, g.axles_per_day), g) for g in group]
        score = math.fsum(c for c, _ in contributions)
        score_rms = math.fsum(annual_energy(g.rms_dd_J, g.axles_per_day) for g in group)
        # Largest contribution; among equals, the alphabetically first class, then direction.
        _, worst = min(contributions, key=lambda cg: (-cg[0], cg[1].traffic, cg[1].direction))
        line_id, track = places.pop()
        sections = tuple(sorted(set(section_of.values())))
        partial.append((key, line_id, track, score, score_rms, worst, sections, len(section_of)))

    partial.sort(key=lambda p: (-p[3], p[0]))
    in_line: dict[str, int] = defaultdict(int)
    in_track: dict[tuple[str, str], int] = defaultdict(int)
    scores: list[HotspotScore] = []
    for rank, (key, line_id, track, score, score_rms, worst, sections, n_dir) in enumerate(partial, start=1):
        in_line[line_id] += 1
        in_track[(line_id, track)] += 1
        scores.append(
            HotspotScore(
                hotspot=worst.hotspot,
                line_id=line_id,
                track=track,
                score_J_per_year=score,
                score_rms_J_per_year=score_rms,
                worst_traffic=worst.traffic,
                worst_mdd_J=worst.mdd_J,
                rank=rank,
                rank_in_line=in_line[line_id],
                rank_in_track=in_track[(line_id, track)],
                physical=key,
                sections=sections,
                worst_direction=worst.direction,
                direction_count=n_dir,
            )
        )
    return scores
