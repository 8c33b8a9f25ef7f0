"""The records a run's recordings are written from, besides the evaluations themselves.

The writers (:mod:`trackdeg.io.recordings.mcap`, :mod:`trackdeg.io.recordings.rerun`) take a
:class:`RunSummary`, one :class:`TrackRecord` per measured track, the run's
:class:`~trackdeg.network.evaluation.Evaluation` objects and ``hotspot_ids`` (section key -> the
store's hotspot id, which names the channels and entities). :func:`check_evaluations` holds the
checks the writers need beyond :class:`~trackdeg.network.evaluation.Evaluation`'s own.

Every field name carries its unit; values are written as given, with no conversion.

This module also holds the one profile decimation of the package (:func:`decimate_indices`):
the pipeline keeps each track's softest sleepers for the store and the recordings, and the
store decimates what it is given with the same rule.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.errors import RecordingError

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation

#: Longest per-track stiffness profile handed to the store and the recordings [points];
#: longer ones keep each block's softest sleeper (:func:`decimate_indices`).
MAX_PROFILE_POINTS = 5000

#: Seconds per day and nanoseconds per second / microsecond (the MCAP log time is integer ns).
_S_PER_DAY = 86_400
_NS_PER_S = 1_000_000_000
_NS_PER_US = 1000


def decimate_indices(stiffness: np.ndarray, max_points: int = MAX_PROFILE_POINTS) -> tuple[int, np.ndarray]:
    """The sleepers kept of a long stiffness profile: each block's softest.

    Parameters
    ----------
    stiffness : ndarray
        (n,) support stiffness of consecutive sleepers [any unit].
    max_points : int
        Most points kept [-], >= 1.

    Returns
    -------
    step : int
        Sleepers per block, ``ceil(n / max_points)`` (1 = every sleeper kept) [-].
    indices : ndarray of int
        (ceil(n / step),) index of the softest (smallest) stiffness of each block of ``step``
        consecutive sleepers, the first on ties; ``arange(n)`` when ``step`` is 1. Soft spots
        survive the decimation.
    """
    k = np.asarray(stiffness, dtype=float)
    step = max(1, -(-k.size // max_points))  # ceil(n / max_points)
    if step == 1:
        return 1, np.arange(k.size)
    # blocks of `step` sleepers (the last one padded with +inf), the softest of each
    blocks = np.pad(k, (0, -k.size % step), constant_values=np.inf).reshape(-1, step)
    return step, np.argmin(blocks, axis=1) + step * np.arange(blocks.shape[0])


def read_only_array(name: str, values: Any, dtype: type, ndim: int = 1) -> np.ndarray:
    """``values`` as a read-only ``dtype`` array of ``ndim`` dimensions.

    A read-only array that owns its data is shared as it is (no copy of every history of a
    network); anything else is copied and the copy made read-only. Raises
    :class:`~trackdeg.errors.RecordingError` naming ``name`` for another number of dimensions.
    """
    arr: np.ndarray = np.asarray(values, dtype=dtype)
    if arr.ndim != ndim:
        raise RecordingError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if arr.flags.writeable or not arr.flags.owndata:
        arr = arr.copy()
        arr.flags.writeable = False
    return arr


def check_same_length(owner: str, **arrays: np.ndarray) -> None:
    """:class:`~trackdeg.errors.RecordingError` naming ``owner`` if ``arrays`` differ in length."""
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise RecordingError(f"{owner}: arrays differ in length: {lengths}")


@dataclass(frozen=True)
class TrackRecord:
    """The measured stiffness profile of one track, one value per (kept) sleeper.

    Attributes
    ----------
    line_id, track : str
        As in the input file (made safe for paths by the writers, written unchanged into messages).
    sleeper : ndarray of int
        Sleeper numbers as in the input file.
    chainage_m : ndarray
        Chainage of each sleeper [m].
    stiffness_MN_per_m : ndarray
        Measured support stiffness [MN/m].
    baseline_MN_per_m : ndarray
        Rolling-median baseline stiffness [MN/m].
    r : ndarray
        Stiffness ratio stiffness / baseline [-].
    """

    line_id: str
    track: str
    sleeper: np.ndarray
    chainage_m: np.ndarray
    stiffness_MN_per_m: np.ndarray
    baseline_MN_per_m: np.ndarray
    r: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "line_id", str(self.line_id))
        object.__setattr__(self, "track", str(self.track))
        object.__setattr__(self, "sleeper", read_only_array("sleeper", self.sleeper, np.int64))
        for name in ("chainage_m", "stiffness_MN_per_m", "baseline_MN_per_m", "r"):
            object.__setattr__(self, name, read_only_array(name, getattr(self, name), np.float64))
        check_same_length(
            f"track {self.line_id!r}/{self.track!r}",
            sleeper=self.sleeper,
            chainage_m=self.chainage_m,
            stiffness_MN_per_m=self.stiffness_MN_per_m,
            baseline_MN_per_m=self.baseline_MN_per_m,
            r=self.r,
        )


@dataclass(frozen=True)
class RunSummary:
    """What a run did, for the recordings' headers.

    Attributes
    ----------
    run_id : int
        The store's run id (the files are ``run-<run_id>.mcap`` / ``.rrd``).
    run_key : str
        The store's run key (content hash of inputs and settings).
    created_at : datetime
        Run start, timezone-aware (converted to UTC); ``t0`` of the MCAP log-time rule.
    n_tracks, n_hotspots, n_evaluations : int
        Counts of the run.
    top : tuple of dict
        Ranked hotspots, best first: ``rank``, ``line_id``, ``track``, ``first_sleeper``,
        ``last_sleeper``, ``score_J_per_year`` and any further keys (``hotspot_id`` where known).
    timings : dict
        Step name -> duration [s].
    """

    run_id: int
    run_key: str
    created_at: datetime
    n_tracks: int
    n_hotspots: int
    n_evaluations: int
    top: Sequence[Mapping[str, Any]] = ()
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.created_at.tzinfo is None or self.created_at.utcoffset() is None:
            raise RecordingError("RunSummary.created_at must be timezone-aware (UTC)")
        object.__setattr__(self, "created_at", self.created_at.astimezone(UTC))
        for name in ("run_id", "n_tracks", "n_hotspots", "n_evaluations"):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "run_key", str(self.run_key))
        object.__setattr__(self, "top", tuple(dict(row) for row in self.top))
        object.__setattr__(self, "timings", {str(k): float(v) for k, v in self.timings.items()})

    @property
    def t0_ns(self) -> int:
        """Run start in ns since the Unix epoch (exact integer arithmetic, no float rounding)."""
        delta = self.created_at - datetime(1970, 1, 1, tzinfo=UTC)
        return (delta.days * _S_PER_DAY + delta.seconds) * _NS_PER_S + delta.microseconds * _NS_PER_US


def evaluation_group(e: Evaluation) -> str:
    """``<direction>_<traffic>``: the evaluations of one hotspot that differ only in speed
    (traffic ``design`` for the design wheel)."""
    return f"{e.direction}_{e.traffic if e.traffic is not None else 'design'}"


def evaluation_label(e: Evaluation) -> str:
    """``<direction>_<traffic>_<speed>kmh``, e.g. ``up_freight_100kmh`` (before
    :func:`~trackdeg.io.recordings.naming.safe_name`)."""
    return f"{evaluation_group(e)}_{e.speed_kmh:g}kmh"


def _check_evaluation(e: Evaluation, hotspot_ids: Mapping[str, int]) -> None:
    owner = f"hotspot {e.section_key!r} ({e.direction}, {e.traffic}, {e.speed_kmh:g} km/h)"
    if e.section_key not in hotspot_ids:
        raise RecordingError(f"{owner}: no hotspot id for its section key ({len(hotspot_ids)} ids given)")
    n = len(e.sleepers)
    if n < 2:
        raise RecordingError(f"{owner}: dd_J needs at least 2 supports, got {n}")
    if not 0 <= e.mdd_index < n - 1:
        raise RecordingError(f"{owner}: mdd_index {e.mdd_index} outside 0..{n - 2}")
    if not e.speed_kmh > 0:
        raise RecordingError(f"{owner}: speed_kmh must be > 0")


def check_evaluations(evaluations: Iterable[Evaluation], hotspot_ids: Mapping[str, int]) -> None:
    """What the writers need beyond :class:`~trackdeg.network.evaluation.Evaluation`'s own checks.

    Every evaluation's ``section_key`` has a hotspot id, its period has at least two supports
    (so DD_i = E_{i+1} - E_i, Eq. (45) in [1], has N - 1 >= 1 values), its ``mdd_index`` names
    one of those N - 1 differences and its speed is > 0 [km/h]. Raises
    :class:`~trackdeg.errors.RecordingError` naming the evaluation.
    """
    for e in evaluations:
        _check_evaluation(e, hotspot_ids)


@dataclass
class EvaluationScan:
    """What the writers need to know of all of a run's evaluations before writing any, from
    one pass (:func:`scan_evaluations`): small tables, never the evaluations themselves.

    Attributes
    ----------
    pairs : list of tuple
        (line_id, track) of the evaluations, in first-seen order.
    order : list of int
        Hotspot ids in first-seen order.
    index : dict
        Hotspot id -> positions of its evaluations in the sequence.
    worst_mdd : dict
        Hotspot id -> its largest finite MDD [J] (-inf if none).
    place : dict
        Hotspot id -> (line_id, track, first_sleeper, last_sleeper).
    contiguous : bool
        Whether each hotspot's evaluations are consecutive (the pipeline's order: every class
        of one section after another), so one sequential pass groups them.
    """

    pairs: list[tuple[str, str]]
    order: list[int]
    index: dict[int, list[int]]
    worst_mdd: dict[int, float]
    place: dict[int, tuple[str, str, int, int]]
    contiguous: bool


def scan_evaluations(evaluations: Iterable[Evaluation], hotspot_ids: Mapping[str, int]) -> EvaluationScan:
    """:func:`check_evaluations` and the :class:`EvaluationScan` of ``evaluations``, in one pass."""
    pairs: dict[tuple[str, str], None] = {}
    index: dict[int, list[int]] = {}
    worst: dict[int, float] = {}
    place: dict[int, tuple[str, str, int, int]] = {}
    contiguous, last = True, None
    for i, e in enumerate(evaluations):
        _check_evaluation(e, hotspot_ids)
        hid = int(hotspot_ids[e.section_key])
        pairs.setdefault((e.line_id, e.track), None)
        if hid not in index:
            index[hid] = []
            place[hid] = (e.line_id, e.track, int(e.first_sleeper), int(e.last_sleeper))
        elif hid != last:
            contiguous = False
        index[hid].append(i)
        last = hid
        mdd = e.mdd_J if math.isfinite(e.mdd_J) else -math.inf
        worst[hid] = max(worst.get(hid, -math.inf), mdd)
    return EvaluationScan(list(pairs), list(index), index, worst, place, contiguous)


def hotspot_groups(evaluations: Sequence[Evaluation], scan: EvaluationScan,
                   hotspot_ids: Mapping[str, int]) -> Iterator[tuple[int, list[Evaluation]]]:
    """``(hotspot id, its evaluations)`` for every hotspot of ``scan``, in first-seen order,
    one hotspot in memory at a time: a sequential pass where the evaluations are contiguous
    per hotspot, else by position."""
    if scan.contiguous:
        for hid, group in itertools.groupby(evaluations, key=lambda e: int(hotspot_ids[e.section_key])):
            yield hid, list(group)
        return
    for hid in scan.order:
        yield hid, [evaluations[i] for i in scan.index[hid]]
