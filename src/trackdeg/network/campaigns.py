"""Campaigns: what changed between two measurement runs, and the priority of a hotspot (pure).

**Matching.** Two runs' physical hotspots (:mod:`trackdeg.network.physical`) match where they
lie on the same line and track and their sleeper spans overlap (``first_a <= last_b`` and
``first_b <= last_a``). A hotspot that grew into two, or two that merged, form one *change*:
the connected group of overlapping hotspots of both runs, spanning the first to the last of
their sleepers, its score in each run the sum of its members' scores there.

**Status** of a change, from the score a [J/yr] in run A (the earlier) to b in run B:

- ``new``: only in B; ``gone``: only in A (repaired, or no longer below the threshold);
- ``unchanged``: |b - a| <= band x a (:data:`DEFAULT_UNCHANGED_BAND`, relative);
- ``worse``: b > a (1 + band); ``better``: b < a (1 - band).

**Priority band** of a score: ``urgent`` from :attr:`PriorityThresholds.urgent_J_per_year`,
``plan`` from :attr:`PriorityThresholds.plan_J_per_year`, else ``monitor``
(``docs/WORKLIST.md`` justifies the defaults).

The standard library only.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from trackdeg.errors import ParameterError

#: Relative change of a hotspot's yearly score within which it is ``unchanged`` [-].
DEFAULT_UNCHANGED_BAND = 0.10

#: The statuses of a change, in the order the reports list them.
STATUSES = ("new", "worse", "better", "unchanged", "gone")

#: Priority bands, most pressing first.
BANDS = ("urgent", "plan", "monitor")

#: Default score thresholds of the bands [J/yr] (``docs/WORKLIST.md``).
DEFAULT_URGENT_J_PER_YEAR = 2.0e6
DEFAULT_PLAN_J_PER_YEAR = 1.0e6


@dataclass(frozen=True)
class PriorityThresholds:
    """Score thresholds of the priority bands [J/yr]: ``urgent`` at or above
    ``urgent_J_per_year``, ``plan`` at or above ``plan_J_per_year``, else ``monitor``."""

    urgent_J_per_year: float = DEFAULT_URGENT_J_PER_YEAR
    plan_J_per_year: float = DEFAULT_PLAN_J_PER_YEAR

    def __post_init__(self) -> None:
        for name in ("urgent_J_per_year", "plan_J_per_year"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ParameterError(name, f"must be finite and >= 0 J/yr, got {value!r}")
        if self.plan_J_per_year > self.urgent_J_per_year:
            raise ParameterError("plan_J_per_year", f"the plan threshold {self.plan_J_per_year:g} J/yr is above "
                                 f"the urgent one {self.urgent_J_per_year:g} J/yr")

    def band(self, score_J_per_year: float) -> str:
        """The band of ``score_J_per_year`` [J/yr]."""
        if score_J_per_year >= self.urgent_J_per_year:
            return "urgent"
        if score_J_per_year >= self.plan_J_per_year:
            return "plan"
        return "monitor"


@dataclass(frozen=True)
class CampaignHotspot:
    """A physical hotspot of one run as the comparison sees it.

    Attributes
    ----------
    line_id, track : str
    first_sleeper, last_sleeper : int
        The degraded sleepers (inclusive).
    score_J_per_year : float
        Its yearly score [J/yr].
    """

    line_id: str
    track: str
    first_sleeper: int
    last_sleeper: int
    score_J_per_year: float


@dataclass(frozen=True)
class Change:
    """One matched physical hotspot between run A and run B (see the module docstring).

    Attributes
    ----------
    line_id, track : str
    first_sleeper, last_sleeper : int
        The span of every member of both runs.
    status : str
        One of :data:`STATUSES`.
    score_a_J_per_year, score_b_J_per_year : float or None
        Summed score of the members in A and B [J/yr]; None where the hotspot is absent.
    members_a, members_b : tuple of (int, int)
        The ``(first_sleeper, last_sleeper)`` of the members in A and B.
    """

    line_id: str
    track: str
    first_sleeper: int
    last_sleeper: int
    status: str
    score_a_J_per_year: float | None
    score_b_J_per_year: float | None
    members_a: tuple[tuple[int, int], ...] = ()
    members_b: tuple[tuple[int, int], ...] = ()


def classify(score_a: float | None, score_b: float | None, band: float = DEFAULT_UNCHANGED_BAND) -> str:
    """The status of a change from ``score_a`` to ``score_b`` [J/yr] (None: absent)."""
    if not (math.isfinite(band) and band >= 0.0):
        raise ParameterError("band", f"must be finite and >= 0, got {band!r}")
    if score_a is None and score_b is None:
        raise ParameterError("score", "a change needs a score in at least one run")
    if score_a is None:
        return "new"
    if score_b is None:
        return "gone"
    if abs(score_b - score_a) <= band * abs(score_a):
        return "unchanged"
    return "worse" if score_b > score_a else "better"


def _spans_overlap(a: CampaignHotspot, b: CampaignHotspot) -> bool:
    return a.first_sleeper <= b.last_sleeper and b.first_sleeper <= a.last_sleeper


def compare_campaigns(run_a: Iterable[CampaignHotspot], run_b: Iterable[CampaignHotspot],
                      band: float = DEFAULT_UNCHANGED_BAND) -> list[Change]:
    """The changes from run A (earlier) to run B: one :class:`Change` per connected group of
    overlapping hotspots on the same track, ordered by line, track and first sleeper."""
    a_list, b_list = list(run_a), list(run_b)
    for h in (*a_list, *b_list):
        if h.last_sleeper < h.first_sleeper or not math.isfinite(h.score_J_per_year):
            raise ParameterError("hotspot", f"bad hotspot {h!r}")
    by_track: dict[tuple[str, str], tuple[list[CampaignHotspot], list[CampaignHotspot]]] = defaultdict(
        lambda: ([], []))
    for h in a_list:
        by_track[(h.line_id, h.track)][0].append(h)
    for h in b_list:
        by_track[(h.line_id, h.track)][1].append(h)
    changes: list[Change] = []
    for (line_id, track), (in_a, in_b) in by_track.items():
        changes.extend(_track_changes(line_id, track, in_a, in_b, band))
    changes.sort(key=lambda c: (c.line_id, c.track, c.first_sleeper, c.last_sleeper))
    return changes


def _track_changes(line_id: str, track: str, in_a: Sequence[CampaignHotspot], in_b: Sequence[CampaignHotspot],
                   band: float) -> list[Change]:
    """The changes of one track: union-find over the overlaps of A's and B's hotspots."""
    nodes = [("a", h) for h in in_a] + [("b", h) for h in in_b]
    parent = list(range(len(nodes)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    # sweep by first sleeper: each node against the ones still open (O(n log n + overlaps))
    order = sorted(range(len(nodes)), key=lambda i: (nodes[i][1].first_sleeper, nodes[i][1].last_sleeper))
    open_nodes: list[int] = []
    for i in order:
        h = nodes[i][1]
        open_nodes = [j for j in open_nodes if nodes[j][1].last_sleeper >= h.first_sleeper]
        for j in open_nodes:
            if _spans_overlap(nodes[j][1], h):
                parent[find(i)] = find(j)
        open_nodes.append(i)
    groups: dict[int, list[int]] = defaultdict(list)
    for i in range(len(nodes)):
        groups[find(i)].append(i)
    out = []
    for members in groups.values():
        a = [nodes[i][1] for i in members if nodes[i][0] == "a"]
        b = [nodes[i][1] for i in members if nodes[i][0] == "b"]
        score_a = math.fsum(h.score_J_per_year for h in a) if a else None
        score_b = math.fsum(h.score_J_per_year for h in b) if b else None
        every = a + b
        out.append(Change(
            line_id=line_id, track=track,
            first_sleeper=min(h.first_sleeper for h in every), last_sleeper=max(h.last_sleeper for h in every),
            status=classify(score_a, score_b, band), score_a_J_per_year=score_a, score_b_J_per_year=score_b,
            members_a=tuple(sorted((h.first_sleeper, h.last_sleeper) for h in a)),
            members_b=tuple(sorted((h.first_sleeper, h.last_sleeper) for h in b)),
        ))
    return out


def trends(previous: Iterable[CampaignHotspot], current: Sequence[CampaignHotspot],
           band: float = DEFAULT_UNCHANGED_BAND) -> list[str]:
    """The trend of each hotspot of ``current`` against the ``previous`` campaign (the status of
    the change it belongs to: ``new``, ``worse``, ``better`` or ``unchanged``), in the order of
    ``current``."""
    changes = compare_campaigns(previous, current, band)
    status: dict[tuple[str, str, int, int], str] = {}
    for c in changes:
        for first, last in c.members_b:
            status[(c.line_id, c.track, first, last)] = c.status
    return [status[(h.line_id, h.track, h.first_sleeper, h.last_sleeper)] for h in current]
