"""The records of a run's recordings, from the pipeline's objects.

The recording writers (:mod:`trackdeg.io.recordings`) know nothing of the pipeline or the
store: they take a :class:`~trackdeg.io.recordings.RunSummary`, one
:class:`~trackdeg.io.recordings.TrackRecord` per track, the run's
:class:`~trackdeg.network.evaluation.Evaluation` objects and the store's hotspot ids. This
module builds the first two from a :class:`~trackdeg.pipeline.results.MappedNetwork`, the
:class:`~trackdeg.pipeline.results.StoreInputs` and the run's one ranking
(:func:`trackdeg.pipeline.steps.rank_run`), so the summary's ``top`` equals the store's ranking.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np

from trackdeg.io.recordings import RunSummary, TrackRecord
from trackdeg.network.evaluation import Evaluation
from trackdeg.network.ranking import HotspotScore
from trackdeg.pipeline.results import TOP_N, MappedNetwork, StoreInputs, TrackProfileData


def summary_top(inputs: StoreInputs, ranking: Sequence[HotspotScore], hotspot_ids: Mapping[str, int],
                top_n: int = TOP_N) -> list[dict[str, Any]]:
    """The ``top_n`` first hotspots of ``ranking`` as rows of ``RunSummary.top``: rank, store
    id and key, line, track, degraded sleepers, direction, scores [J/yr], worst class and its
    MDD [J]."""
    first = list(ranking)[:top_n]
    wanted = {score.hotspot for score in first}
    by_key = {h.key: h for h in inputs.hotspots if h.key in wanted}  # only those: the inputs may be spilled
    rows = []
    for score in first:
        h = by_key[score.hotspot]
        rows.append({"rank": score.rank, "hotspot_id": hotspot_ids.get(score.hotspot), "hotspot_key": score.hotspot,
                     "line_id": score.line_id, "track": score.track, "first_sleeper": h.first_sleeper,
                     "last_sleeper": h.last_sleeper, "direction": h.direction,
                     "score_J_per_year": score.score_J_per_year, "score_rms_J_per_year": score.score_rms_J_per_year,
                     "worst_traffic": score.worst_traffic, "worst_mdd_J": score.worst_mdd_J})
    return rows


class TrackRecords(Sequence[TrackRecord]):
    """The :class:`~trackdeg.io.recordings.TrackRecord` of every per-track profile, built one at
    a time as a writer iterates (the profiles of a spilled run stay on disk)."""

    def __init__(self, profiles: Iterable[TrackProfileData]) -> None:
        self._profiles = profiles if isinstance(profiles, Sequence) else list(profiles)

    @staticmethod
    def record(p: TrackProfileData) -> TrackRecord:
        """The record of one profile."""
        return TrackRecord(p.line_id, p.track, np.asarray(p.sleeper, dtype=np.int64), np.asarray(p.chainage_m),
                           np.asarray(p.stiffness_MN_per_m), np.asarray(p.baseline_MN_per_m), np.asarray(p.r))

    def __len__(self) -> int:
        return len(self._profiles)

    def __iter__(self) -> Iterator[TrackRecord]:
        return (self.record(p) for p in self._profiles)

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return [self.record(p) for p in self._profiles[index]]
        return self.record(self._profiles[index])


def run_records(mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
                ranking: Sequence[HotspotScore], *, run_id: int, run_key: str, hotspot_ids: Mapping[str, int],
                created_at: datetime | None = None, top_n: int = TOP_N,
                ) -> tuple[RunSummary, Sequence[TrackRecord], Sequence[Evaluation]]:
    """``(summary, tracks, evaluations)`` of one run, for the recording writers.

    Parameters
    ----------
    mapped : MappedNetwork
        Its ``profiles`` (the decimated per-track profiles) become the track records.
    evaluations : sequence of Evaluation
        Passed through, in order.
    inputs : StoreInputs
        ``run`` (``started_at``, ``finished_at``, ``timings``), ``tracks`` and ``hotspots``.
    ranking : sequence of HotspotScore
        The run's ranking (:func:`trackdeg.pipeline.steps.rank_run`), best first.
    run_id, run_key : int, str
        The store's run id and key.
    hotspot_ids : mapping
        Section key -> the store's hotspot id.
    created_at : datetime, optional
        Run start (UTC); default ``inputs.run.started_at``, else ``finished_at``, else now (a
        naive datetime is taken as UTC, as the store's are).
    top_n : int
        Ranked hotspots kept in ``RunSummary.top``.
    """
    tracks = TrackRecords(mapped.profiles.values())
    run = inputs.run
    when = created_at or run.started_at or run.finished_at or datetime.now(UTC)
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)  # the store's naive datetimes are UTC
    summary = RunSummary(run_id=run_id, run_key=run_key, created_at=when,
                         n_tracks=len(inputs.tracks) or len(tracks), n_hotspots=len(inputs.hotspots),
                         n_evaluations=len(evaluations), top=summary_top(inputs, ranking, hotspot_ids, top_n),
                         timings=dict(run.timings))
    return summary, tracks, evaluations
