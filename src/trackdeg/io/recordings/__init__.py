"""Per-run recordings: an MCAP file for Foxglove-style tools and a Rerun ``.rrd`` for the Rerun viewer.

Pure writers and readers: the records below are filled by the pipeline; nothing here touches the
store, Prefect or the solver. ``mcap`` and ``rerun`` are imported lazily inside the functions that
need them, so importing this module is cheap. The layout is documented in ``docs/RECORDINGS.md``.

Units
-----
Every field name carries its unit (``_m``, ``_J``, ``_N``, ``_s``, ``_kmh``, ``_kN``, ``_kg``,
``_MN_per_m``); values are written as given, with no conversion, so a value read back from either
file equals the record's value.

MCAP (``run-<id>.mcap``)
------------------------
JSON messages (``message_encoding="json"``) with ``jsonschema`` schemas read from
``schemas/v1/mcap_*.schema.json``; zstd-compressed chunks. Channels:

- ``/run/summary`` (``mcap_run_summary``): one message.
- ``/track/<line>/<track>/stiffness`` (``mcap_stiffness``): one message per sleeper.
- ``/hotspot/<id>/dissipation`` (``mcap_dissipation``): one message per evaluation.
- ``/hotspot/<id>/response`` (``mcap_response``): contact force and displacement histories, one
  message per evaluation.

**log_time rule**: ``log_time = t0 + round(chainage_m * 1e6)`` ns, with ``t0`` the run start
(``RunSummary.created_at``) in ns since the Unix epoch: one millisecond of log time per metre of
chainage, so scrubbing the time line of a Foxglove-style player moves along the track (1 km =
1 s). The summary is at ``t0``; a stiffness message at its sleeper's chainage; a dissipation or
response message at the smallest chainage of its period. ``publish_time = log_time``. The rule is
also written into the file (``/run/summary`` field ``log_time_rule`` and metadata ``trackdeg``).
Non-finite floats are written as JSON ``null`` (JSON has no NaN).

Rerun (``run-<id>.rrd``)
------------------------
Timelines: ``chainage`` (integer millimetres, ``round(chainage_m * 1000)``), ``sleeper`` (sleeper
number), ``speed_kmh`` (integer km/h, ``round(speed_kmh)``) and ``time`` (duration, seconds; the
contact force against time over one period with the wheel at x = v t, the displacements against
time relative to the wheel passing the first degraded support). Entities (``<line>``, ``<track>``
and ``<label>`` are :func:`safe_name` parts, ``<label>`` = ``<direction>_<traffic>_<speed>kmh``,
``<group>`` = ``<direction>_<traffic>``):

- ``run/summary`` (static markdown), ``tracks/<line>/<track>/{stiffness,baseline,r}`` (on
  ``chainage`` and ``sleeper``),
- ``hotspots/<id>/info`` (static markdown), ``hotspots/<id>/energy/<label>`` and
  ``hotspots/<id>/dd/<label>`` (on ``chainage`` and ``sleeper``; DD_i at the mid chainage of supports
  i and i+1 and at sleeper i), ``hotspots/<id>/energy_by_speed/<group>`` (bar chart of E_i on
  ``speed_kmh``), ``hotspots/<id>/indicators/{rms,mdd,rms_dd}/<group>`` (on ``speed_kmh``),
  ``hotspots/<id>/contact_force/<label>`` and ``hotspots/<id>/displacement/{rail,sleeper}/<label>``
  (on ``time``).

A default blueprint opens on a run-summary tab, a tracks tab and one tab per hotspot (the first
:data:`BLUEPRINT_MAX_TRACKS` tracks and :data:`BLUEPRINT_MAX_HOTSPOTS` hotspots in ranking order).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import unicodedata
import uuid
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from trackdeg.errors import TrackdegError

#: Version of the recording layout (channels, schemas, entity tree); the schemas live in ``schemas/<version>/``.
RECORDINGS_VERSION = "v1"
#: Rerun application id of every recording.
RERUN_APP_ID = "trackdeg"
#: Nanoseconds of MCAP log time per metre of chainage (1 ms per metre).
LOG_TIME_NS_PER_M = 1_000_000
#: Millimetres per metre: the ``chainage`` timeline of the ``.rrd`` is integer millimetres.
CHAINAGE_MM_PER_M = 1000
#: Tracks and hotspots given their own views in the default Rerun blueprint (the data holds all).
BLUEPRINT_MAX_TRACKS = 8
BLUEPRINT_MAX_HOTSPOTS = 12
#: Longest :func:`safe_name` result (longer names are cut and end in a hash of the original).
SAFE_NAME_MAX_LENGTH = 64

LOG_TIME_RULE = (
    "log_time_ns = created_at_ns + round(chainage_m * 1e6): 1 ms of log time per metre of chainage; "
    "/run/summary at created_at; stiffness at the sleeper's chainage; dissipation and response at the "
    "smallest chainage of the period"
)

SCHEMA_NAMES = {
    "summary": "mcap_run_summary",
    "stiffness": "mcap_stiffness",
    "dissipation": "mcap_dissipation",
    "response": "mcap_response",
}


class RecordingError(TrackdegError, ValueError):
    """A record handed to a recording writer is inconsistent (array lengths, naive datetime), or a
    recording file cannot be read (missing, not an MCAP/RRD file)."""


# --------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------
def _array(name: str, values: Any, dtype: type, ndim: int = 1) -> np.ndarray:
    arr = np.asarray(values, dtype=dtype)
    if arr.ndim != ndim:
        raise RecordingError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if arr.flags.writeable or not arr.flags.owndata:
        # an own, read-only copy; a read-only array that owns its data (the pipeline's outcomes)
        # is shared as it is: no copy of every history of a network
        arr = arr.copy()
        arr.flags.writeable = False
    return arr


def _same_length(owner: str, **arrays: np.ndarray) -> None:
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise RecordingError(f"{owner}: arrays differ in length: {lengths}")


@dataclass(frozen=True)
class TrackRecord:
    """The measured stiffness profile of one track, one value per sleeper.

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
        object.__setattr__(self, "sleeper", _array("sleeper", self.sleeper, np.int64))
        for name in ("chainage_m", "stiffness_MN_per_m", "baseline_MN_per_m", "r"):
            object.__setattr__(self, name, _array(name, getattr(self, name), np.float64))
        _same_length(
            f"track {self.line_id!r}/{self.track!r}",
            sleeper=self.sleeper,
            chainage_m=self.chainage_m,
            stiffness_MN_per_m=self.stiffness_MN_per_m,
            baseline_MN_per_m=self.baseline_MN_per_m,
            r=self.r,
        )


@dataclass(frozen=True)
class EvaluationRecord:
    """One solve: one hotspot period x direction x traffic class x speed.

    Attributes
    ----------
    hotspot_id : int
        The store's hotspot id (names the channel ``/hotspot/<id>/...`` and entity ``hotspots/<id>``).
    line_id, track, direction : str
        As in the input; direction ``up`` or ``down``.
    traffic : str or None
        Traffic class name; None for the design wheel.
    speed_kmh : float
        Wheel speed [km/h].
    unsprung_mass_kg : float
        Unsprung wheel mass [kg].
    wheel_load_kN : float
        Static wheel load Q [kN].
    first_sleeper, last_sleeper : int
        First and last degraded sleeper of the hotspot (input numbering).
    sleepers : ndarray of int
        (N,) sleeper numbers of the period's supports, as in the input file.
    chainage_m : ndarray
        (N,) chainage of each support [m].
    energy_J : ndarray
        (N,) E_i, ballast dissipation per wheel passage [J] (Eq. 42).
    dd_J : ndarray
        (N-1,) DD_i = E_{i+1} - E_i [J] (Eq. 45).
    rms_J, mdd_J, rms_dd_J : float
        RMS of E_i, max |DD_i|, RMS of DD_i [J] (Eqs. 43, 44, 46).
    mdd_index : int
        0-based i of the largest |DD_i| (between supports i and i+1).
    converged : bool
        Whether the solve met its tolerance.
    contact_time_s : ndarray
        (T,) time over one period, wheel at x = v t [s].
    contact_force_N : ndarray
        (T,) contact force on the wheel [N], negative = compression.
    history_time_s : ndarray
        (H,) time relative to the wheel passing the first degraded support [s].
    rail_displacement_m, sleeper_displacement_m : ndarray
        (H,) rail and sleeper displacement at the first degraded support [m], positive downward.
    """

    hotspot_id: int
    line_id: str
    track: str
    direction: str
    traffic: str | None
    speed_kmh: float
    unsprung_mass_kg: float
    wheel_load_kN: float
    first_sleeper: int
    last_sleeper: int
    sleepers: np.ndarray
    chainage_m: np.ndarray
    energy_J: np.ndarray
    dd_J: np.ndarray
    rms_J: float
    mdd_J: float
    mdd_index: int
    rms_dd_J: float
    converged: bool
    contact_time_s: np.ndarray
    contact_force_N: np.ndarray
    history_time_s: np.ndarray
    rail_displacement_m: np.ndarray
    sleeper_displacement_m: np.ndarray

    def __post_init__(self) -> None:
        setter = object.__setattr__
        for name in ("hotspot_id", "first_sleeper", "last_sleeper", "mdd_index"):
            setter(self, name, int(getattr(self, name)))
        for name in ("line_id", "track", "direction"):
            setter(self, name, str(getattr(self, name)))
        setter(self, "traffic", None if self.traffic is None else str(self.traffic))
        for name in ("speed_kmh", "unsprung_mass_kg", "wheel_load_kN", "rms_J", "mdd_J", "rms_dd_J"):
            setter(self, name, float(getattr(self, name)))
        setter(self, "converged", bool(self.converged))
        setter(self, "sleepers", _array("sleepers", self.sleepers, np.int64))
        for name in (
            "chainage_m", "energy_J", "dd_J", "contact_time_s", "contact_force_N", "history_time_s",
            "rail_displacement_m", "sleeper_displacement_m",
        ):  # fmt: skip
            setter(self, name, _array(name, getattr(self, name), np.float64))
        owner = f"hotspot {self.hotspot_id} ({self.direction}, {self.traffic}, {self.speed_kmh:g} km/h)"
        _same_length(owner, sleepers=self.sleepers, chainage_m=self.chainage_m, energy_J=self.energy_J)
        if len(self.sleepers) < 2 or len(self.dd_J) != len(self.sleepers) - 1:
            raise RecordingError(
                f"{owner}: dd_J must have one fewer value than the {len(self.sleepers)} supports, got {len(self.dd_J)}"
            )
        _same_length(owner, contact_time_s=self.contact_time_s, contact_force_N=self.contact_force_N)
        _same_length(
            owner,
            history_time_s=self.history_time_s,
            rail_displacement_m=self.rail_displacement_m,
            sleeper_displacement_m=self.sleeper_displacement_m,
        )
        if not 0 <= self.mdd_index < len(self.dd_J):
            raise RecordingError(f"{owner}: mdd_index {self.mdd_index} outside 0..{len(self.dd_J) - 1}")
        if not self.speed_kmh > 0:
            raise RecordingError(f"{owner}: speed_kmh must be > 0")

    @property
    def group(self) -> str:
        """``<direction>_<traffic>``: the evaluations of one hotspot that differ only in speed."""
        return f"{self.direction}_{self.traffic if self.traffic is not None else 'design'}"

    @property
    def label(self) -> str:
        """``<direction>_<traffic>_<speed>kmh``, e.g. ``up_freight_100kmh`` (before :func:`safe_name`)."""
        return f"{self.group}_{self.speed_kmh:g}kmh"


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
        return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


# --------------------------------------------------------------------------------------
# From the pipeline
# --------------------------------------------------------------------------------------
#: Ranked hotspots in ``RunSummary.top`` built by :func:`from_pipeline`.
TOP_N = 10


def from_pipeline(
    mapped: Any,
    outcomes: Sequence[Any],
    store_inputs: Any,
    *,
    run_id: int,
    run_key: str,
    hotspot_ids: Mapping[str, int] | None = None,
    created_at: datetime | None = None,
    top_n: int = TOP_N,
) -> tuple[RunSummary, list[TrackRecord], list[EvaluationRecord]]:
    """The records of one run from the pipeline's objects (duck-typed; no pipeline import).

    Parameters
    ----------
    mapped
        ``trackdeg.pipeline.steps.MappedNetwork``: ``profiles`` ((line_id, track) -> profile with
        ``line_id, track, sleeper, chainage_m, stiffness_MN_per_m, baseline_MN_per_m, r``) and
        ``sections`` (each with ``key``, ``direction`` and ``hotspot.line_id/track/first_sleeper/last_sleeper``).
    outcomes
        ``trackdeg.pipeline.steps.EvaluationOutcome`` per solve (``section_key``, ``traffic``, ``speed_kmh``,
        ..., ``energy_J``, ``contact_force_time_s``, ...). The record's ``dd_J`` is DD_i = E_{i+1} - E_i
        (Eq. 45) over the N - 1 pairs inside the period (the store's profile adds the wrap-around pair).
    store_inputs
        ``trackdeg.pipeline.steps.StoreInputs``: ``run`` (``started_at``, ``finished_at``, ``timings``),
        ``tracks``, ``hotspots`` and ``evaluations`` (ranked with the store's own
        :func:`trackdeg.store.write.rank`, so ``top`` equals the store's ranking).
    run_id, run_key
        The store's run id and key.
    hotspot_ids
        Hotspot key -> the store's hotspot id; default: 1-based position in ``store_inputs.hotspots``.
    created_at
        Run start (UTC); default ``store_inputs.run.started_at``, else ``finished_at``, else now.
    top_n
        Ranked hotspots kept in ``RunSummary.top``.
    """
    from trackdeg.store.write import rank

    hotspot_inputs = list(store_inputs.hotspots)
    ids = dict(hotspot_ids) if hotspot_ids is not None else {h.key: i for i, h in enumerate(hotspot_inputs, 1)}
    sections = {s.key: s for s in mapped.sections}
    tracks = [
        TrackRecord(p.line_id, p.track, p.sleeper, p.chainage_m, p.stiffness_MN_per_m, p.baseline_MN_per_m, p.r)
        for p in mapped.profiles.values()
    ]
    evaluations = []
    for o in outcomes:
        section = sections[o.section_key]
        h = section.hotspot
        energy = np.asarray(o.energy_J, dtype=np.float64)
        evaluations.append(
            EvaluationRecord(
                hotspot_id=ids[o.section_key],
                line_id=h.line_id,
                track=h.track,
                direction=section.direction,
                traffic=o.traffic,
                speed_kmh=o.speed_kmh,
                unsprung_mass_kg=o.unsprung_mass_kg,
                wheel_load_kN=o.wheel_load_kN,
                first_sleeper=h.first_sleeper,
                last_sleeper=h.last_sleeper,
                sleepers=o.sleepers,
                chainage_m=o.chainage_m,
                energy_J=energy,
                dd_J=np.diff(energy),  # DD_i = E_{i+1} - E_i (Eq. 45)
                rms_J=o.rms_J,
                mdd_J=o.mdd_J,
                mdd_index=o.mdd_index,
                rms_dd_J=o.rms_dd_J,
                converged=o.converged,
                contact_time_s=o.contact_force_time_s,
                contact_force_N=o.contact_force_N,
                history_time_s=o.history_time_s,
                rail_displacement_m=o.rail_displacement_m,
                sleeper_displacement_m=o.sleeper_displacement_m,
            )
        )
    by_key = {h.key: h for h in hotspot_inputs}
    top = []
    for score in rank(hotspot_inputs, list(store_inputs.evaluations))[:top_n]:
        h = by_key[score.hotspot]
        top.append(
            {
                "rank": score.rank,
                "hotspot_id": ids.get(score.hotspot),
                "hotspot_key": score.hotspot,
                "line_id": score.line_id,
                "track": score.track,
                "first_sleeper": h.first_sleeper,
                "last_sleeper": h.last_sleeper,
                "direction": h.direction,
                "score_J_per_year": score.score_J_per_year,
                "score_rms_J_per_year": score.score_rms_J_per_year,
                "worst_traffic": score.worst_traffic,
                "worst_mdd_J": score.worst_mdd_J,
            }
        )
    run = store_inputs.run
    when = created_at or run.started_at or run.finished_at or datetime.now(UTC)
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)  # the store's naive datetimes are UTC
    summary = RunSummary(
        run_id=run_id,
        run_key=run_key,
        created_at=when,
        n_tracks=len(store_inputs.tracks) or len(tracks),
        n_hotspots=len(hotspot_inputs),
        n_evaluations=len(evaluations),
        top=top,
        timings=dict(run.timings),
    )
    return summary, tracks, evaluations


# --------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------
_UNSAFE_RUN = re.compile(r"[^\w.\-]+")  # anything but unicode letters, digits, _, ., -
_WINDOWS_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)), *(f"LPT{i}" for i in range(1, 10))}


def safe_name(text: object, max_length: int = SAFE_NAME_MAX_LENGTH) -> str:
    """A readable name that is safe as one file-name part, MCAP topic level and Rerun entity-path part.

    Path separators, control characters, whitespace and other punctuation become ``_`` (runs
    collapsed); ``..`` collapses to ``.``; leading/trailing ``._-`` are stripped; letters of any
    script are kept (NFC-normalised). Empty results become ``unnamed``; Windows device names get
    a trailing ``_``; names longer than ``max_length`` are cut and end in ``-`` + 8 hex digits of
    the original's SHA-1, so distinct long names stay distinct.

    Examples: ``"../../etc"`` -> ``"etc"``, ``"A/B"`` -> ``"A_B"``, ``"ü ñ"`` -> ``"ü_ñ"``,
    ``""`` -> ``"unnamed"``. Different inputs can give one name (``"A/B"``, ``"A B"``); the writers
    disambiguate such collisions within a run (:func:`_unique_names`).
    """
    original = str(text)
    s = unicodedata.normalize("NFC", original)
    s = "".join(ch if ch.isprintable() else " " for ch in s)
    s = _UNSAFE_RUN.sub("_", s)
    s = re.sub(r"\.{2,}", ".", s)
    s = re.sub(r"_{2,}", "_", s).strip("._-")
    s = re.sub(r"_?\._?", ".", s) if "." in s else s
    if not s:
        s = "unnamed"
    if s.split(".")[0].upper() in _WINDOWS_RESERVED:
        s += "_"
    if len(s) > max_length:
        digest = hashlib.sha1(original.encode("utf-8")).hexdigest()[:8]
        s = s[: max(1, max_length - 9)].rstrip("._-") + "-" + digest
    return s


def _unique_names(originals: Iterable[str]) -> dict[str, str]:
    """``original -> safe_name(original)``, with ``-<sha1[:6]>`` appended where distinct originals collide."""
    groups: dict[str, list[str]] = {}
    for original in dict.fromkeys(originals):
        groups.setdefault(safe_name(original), []).append(original)
    out: dict[str, str] = {}
    for name, members in groups.items():
        for original in members:
            suffix = hashlib.sha1(original.encode("utf-8")).hexdigest()[:6]
            out[original] = name if len(members) == 1 else f"{name}-{suffix}"
    return out


@dataclass(frozen=True)
class _Names:
    """Safe path parts of a run's tracks and evaluations."""

    line: dict[str, str]
    track: dict[tuple[str, str], str]
    label: dict[int, str]  # id(evaluation) -> unique label within its hotspot
    group: dict[int, str]

    @classmethod
    def of(cls, tracks: Sequence[TrackRecord], evaluations: Sequence[EvaluationRecord]) -> _Names:
        pairs = list(dict.fromkeys([(t.line_id, t.track) for t in [*tracks, *evaluations]]))
        line = _unique_names(p[0] for p in pairs)
        track: dict[tuple[str, str], str] = {}
        for line_id in dict.fromkeys(p[0] for p in pairs):
            names = _unique_names(p[1] for p in pairs if p[0] == line_id)
            track.update({(line_id, t): n for t, n in names.items()})
        label: dict[int, str] = {}
        group: dict[int, str] = {}
        seen: dict[tuple[int, str], int] = {}
        groups: dict[int, dict[str, str]] = {}
        for e in evaluations:
            groups.setdefault(e.hotspot_id, {})
        for hid in groups:
            groups[hid] = _unique_names(e.group for e in evaluations if e.hotspot_id == hid)
        for e in evaluations:
            g = groups[e.hotspot_id][e.group]
            base = f"{g}_{safe_name(f'{e.speed_kmh:g}')}kmh"
            n = seen.get((e.hotspot_id, base), 0) + 1
            seen[(e.hotspot_id, base)] = n
            label[id(e)] = base if n == 1 else f"{base}-{n}"
            group[id(e)] = g
        return cls(line=line, track=track, label=label, group=group)

    def track_path(self, line_id: str, track: str) -> str:
        return f"{self.line[line_id]}/{self.track[(line_id, track)]}"


def recording_paths(out_dir: str | os.PathLike[str], run_id: int) -> tuple[Path, Path]:
    """``(out_dir/run-<id>.mcap, out_dir/run-<id>.rrd)``: the file names of a run's recordings."""
    out = Path(out_dir)
    return out / f"run-{int(run_id)}.mcap", out / f"run-{int(run_id)}.rrd"


# --------------------------------------------------------------------------------------
# JSON helpers
# --------------------------------------------------------------------------------------
def _num(x: float) -> float | None:
    """A finite float, or None (JSON null) for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _nums(a: np.ndarray) -> list[float | None]:
    values = a.tolist()
    if np.isfinite(a).all():
        return values
    return [v if math.isfinite(v) else None for v in values]


def _jsonable(value: Any) -> Any:
    """Plain JSON types for dict/list/numpy values (non-finite floats -> None)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return _num(float(value))
    if isinstance(value, datetime):
        return value.isoformat()
    if value is None or isinstance(value, str):
        return value
    return str(value)


# one encoder for every message (json.dumps with options builds a new one per call)
_ENCODER = json.JSONEncoder(allow_nan=False, ensure_ascii=False, separators=(",", ":"))


def _dumps(message: dict[str, Any]) -> bytes:
    return _ENCODER.encode(message).encode("utf-8")


def summary_message(summary: RunSummary) -> dict[str, Any]:
    """The ``/run/summary`` message of ``summary`` (``mcap_run_summary`` schema)."""
    return {
        "run_id": summary.run_id,
        "run_key": summary.run_key,
        "created_at": summary.created_at.isoformat(),
        "n_tracks": summary.n_tracks,
        "n_hotspots": summary.n_hotspots,
        "n_evaluations": summary.n_evaluations,
        "top": _jsonable(list(summary.top)),
        "timings": _jsonable(dict(summary.timings)),
        "log_time_rule": LOG_TIME_RULE,
    }


def dissipation_message(e: EvaluationRecord) -> dict[str, Any]:
    """The ``/hotspot/<id>/dissipation`` message of one evaluation (``mcap_dissipation`` schema)."""
    return {
        "hotspot_id": e.hotspot_id,
        "line_id": e.line_id,
        "track": e.track,
        "direction": e.direction,
        "traffic": e.traffic,
        "speed_kmh": e.speed_kmh,
        "unsprung_mass_kg": e.unsprung_mass_kg,
        "wheel_load_kN": e.wheel_load_kN,
        "first_sleeper": e.first_sleeper,
        "last_sleeper": e.last_sleeper,
        "sleepers": e.sleepers.tolist(),
        "chainage_m": e.chainage_m.tolist(),
        "energy_J": _nums(e.energy_J),
        "dd_J": _nums(e.dd_J),
        "rms_J": _num(e.rms_J),
        "mdd_J": _num(e.mdd_J),
        "mdd_index": e.mdd_index,
        "rms_dd_J": _num(e.rms_dd_J),
        "converged": e.converged,
    }


def response_message(e: EvaluationRecord) -> dict[str, Any]:
    """The ``/hotspot/<id>/response`` message of one evaluation (``mcap_response`` schema)."""
    return {
        "hotspot_id": e.hotspot_id,
        "direction": e.direction,
        "traffic": e.traffic,
        "speed_kmh": e.speed_kmh,
        "contact_time_s": e.contact_time_s.tolist(),
        "contact_force_N": _nums(e.contact_force_N),
        "history_time_s": e.history_time_s.tolist(),
        "rail_displacement_m": _nums(e.rail_displacement_m),
        "sleeper_displacement_m": _nums(e.sleeper_displacement_m),
    }


def log_time_ns(t0_ns: int, chainage_m: float) -> int:
    """The MCAP log time of something at ``chainage_m``: ``t0_ns + round(chainage_m * 1e6)`` [ns]."""
    t = t0_ns + round(float(chainage_m) * LOG_TIME_NS_PER_M)
    if t < 0:
        raise RecordingError(f"chainage {chainage_m} m gives a negative MCAP log time")
    return t


@contextmanager
def _atomic_file(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write into; renamed to ``path`` when the block ends
    normally, removed when it raises (so ``path`` never holds a partial file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")
    try:
        yield tmp
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------
# MCAP
# --------------------------------------------------------------------------------------
def write_mcap(
    path: str | os.PathLike[str],
    summary: RunSummary,
    tracks: Sequence[TrackRecord],
    evaluations: Sequence[EvaluationRecord],
) -> Path:
    """Write the run's MCAP file (layout in the module docstring); returns its path.

    The file is written next to ``path`` under a temporary name and renamed when complete, so
    ``path`` never holds a partial file.
    """
    with _atomic_file(path) as tmp, tmp.open("wb") as stream:
        _write_mcap_stream(stream, summary, tracks, evaluations)
    return Path(path)


def mcap_bytes(summary: RunSummary, tracks: Sequence[TrackRecord], evaluations: Sequence[EvaluationRecord]) -> bytes:
    """The bytes :func:`write_mcap` writes, in memory (for writing the file in another process,
    e.g. on a Dask worker: :func:`write_file_atomically` then stores them)."""
    stream = io.BytesIO()
    _write_mcap_stream(stream, summary, tracks, evaluations)
    return stream.getvalue()


def write_file_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` under a temporary name beside it, then rename it into place."""
    with _atomic_file(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _write_mcap_stream(
    stream: IO[bytes], summary: RunSummary, tracks: Sequence[TrackRecord], evaluations: Sequence[EvaluationRecord]
) -> None:
    from mcap.writer import CompressionType, Writer

    from trackdeg.io.schemas import load_schema

    names = _Names.of(tracks, evaluations)
    t0 = summary.t0_ns
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"trackdeg recordings {RECORDINGS_VERSION}")
    schema_ids = {
        key: writer.register_schema(
            name=f"trackdeg.{name}",
            encoding="jsonschema",
            data=json.dumps(load_schema(name, RECORDINGS_VERSION), separators=(",", ":")).encode("utf-8"),
        )
        for key, name in SCHEMA_NAMES.items()
    }
    writer.add_metadata(
        "trackdeg",
        {
            "run_id": str(summary.run_id),
            "run_key": summary.run_key,
            "created_at": summary.created_at.isoformat(),
            "layout_version": RECORDINGS_VERSION,
            "log_time_rule": LOG_TIME_RULE,
        },
    )

    def channel(topic: str, kind: str, **meta: str) -> int:
        return writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[kind], metadata=meta)

    def add(channel_id: int, log_time: int, message: dict[str, Any], seq: int) -> None:
        writer.add_message(channel_id, log_time=log_time, data=_dumps(message), publish_time=log_time, sequence=seq)

    add(channel("/run/summary", "summary"), t0, summary_message(summary), 0)
    for t in tracks:
        cid = channel(f"/track/{names.track_path(t.line_id, t.track)}/stiffness", "stiffness",
                      line_id=t.line_id, track=t.track)  # fmt: skip
        stiffness, baseline, ratio = _nums(t.stiffness_MN_per_m), _nums(t.baseline_MN_per_m), _nums(t.r)
        for i, (sleeper, chainage) in enumerate(zip(t.sleeper.tolist(), t.chainage_m.tolist(), strict=True)):
            message = {
                "line_id": t.line_id,
                "track": t.track,
                "sleeper": sleeper,
                "chainage_m": chainage,
                "stiffness_MN_per_m": stiffness[i],
                "baseline_MN_per_m": baseline[i],
                "r": ratio[i],
            }
            add(cid, log_time_ns(t0, chainage), message, i)
    hotspot_channels: dict[int, tuple[int, int]] = {}
    sequence: dict[int, int] = {}
    for e in evaluations:
        if e.hotspot_id not in hotspot_channels:
            meta = {"line_id": e.line_id, "track": e.track,
                    "first_sleeper": str(e.first_sleeper), "last_sleeper": str(e.last_sleeper)}  # fmt: skip
            hotspot_channels[e.hotspot_id] = (
                channel(f"/hotspot/{e.hotspot_id}/dissipation", "dissipation", **meta),
                channel(f"/hotspot/{e.hotspot_id}/response", "response", **meta),
            )
        d_id, r_id = hotspot_channels[e.hotspot_id]
        seq = sequence.get(e.hotspot_id, 0)
        sequence[e.hotspot_id] = seq + 1
        when = log_time_ns(t0, float(np.min(e.chainage_m)))
        add(d_id, when, dissipation_message(e), seq)
        add(r_id, when, response_message(e), seq)
    writer.finish()


def _open_mcap(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    with p.open("rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise RecordingError(f"{p}: not an MCAP file")
    return p


def read_mcap(path: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """``topic -> [decoded JSON message, ...]`` of an MCAP file, each topic's messages in file order."""
    from mcap.reader import make_reader

    p = _open_mcap(path)
    out: dict[str, list[dict[str, Any]]] = {}
    with p.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def read_mcap_log_times(path: str | os.PathLike[str]) -> dict[str, list[int]]:
    """``topic -> [log_time_ns, ...]`` in the same order as :func:`read_mcap`."""
    from mcap.reader import make_reader

    p = _open_mcap(path)
    out: dict[str, list[int]] = {}
    with p.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(message.log_time)
    return out


def mcap_schemas(path: str | os.PathLike[str]) -> dict[str, tuple[str, str, dict[str, Any]]]:
    """``topic -> (schema name, schema encoding, schema)`` of an MCAP file's channels."""
    from mcap.reader import make_reader

    p = _open_mcap(path)
    with p.open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise RecordingError(f"{p}: MCAP file without summary section")
    return {
        ch.topic: (summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].encoding,
                   json.loads(summary.schemas[ch.schema_id].data))
        for ch in summary.channels.values()
    }  # fmt: skip


# --------------------------------------------------------------------------------------
# Rerun
# --------------------------------------------------------------------------------------
def _mm(chainage_m: np.ndarray) -> np.ndarray:
    # factor 1000 converts m to the integer-millimetre `chainage` timeline
    return np.round(np.asarray(chainage_m, dtype=np.float64) * CHAINAGE_MM_PER_M).astype(np.int64)


def _hotspot_order(summary: RunSummary, evaluations: Sequence[EvaluationRecord]) -> list[int]:
    """Hotspot ids in ranking order (``summary.top``), the rest by decreasing largest MDD."""
    by_key: dict[tuple[str, str, int, int], int] = {}
    worst: dict[int, float] = {}
    for e in evaluations:
        by_key.setdefault((e.line_id, e.track, e.first_sleeper, e.last_sleeper), e.hotspot_id)
        worst[e.hotspot_id] = max(worst.get(e.hotspot_id, -math.inf), e.mdd_J if math.isfinite(e.mdd_J) else -math.inf)
    ordered: list[int] = []
    for row in sorted(summary.top, key=lambda r: r.get("rank", math.inf)):
        hid = row.get("hotspot_id")
        if hid is None:
            key = (str(row.get("line_id")), str(row.get("track")), row.get("first_sleeper"), row.get("last_sleeper"))
            hid = by_key.get(key)
        if hid is not None and int(hid) in worst and int(hid) not in ordered:
            ordered.append(int(hid))
    ordered += sorted((h for h in worst if h not in ordered), key=lambda h: -worst[h])
    return ordered


def _blueprint(
    summary: RunSummary, tracks: Sequence[TrackRecord], evaluations: Sequence[EvaluationRecord], names: _Names
) -> Any:
    import rerun.blueprint as rrb

    track_views = [
        rrb.Vertical(
            rrb.TimeSeriesView(
                origin=f"tracks/{names.track_path(t.line_id, t.track)}",
                contents=["$origin/stiffness", "$origin/baseline"],
                name=f"{t.line_id} {t.track}: stiffness [MN/m]",
            ),
            rrb.TimeSeriesView(
                origin=f"tracks/{names.track_path(t.line_id, t.track)}",
                contents="$origin/r",
                name=f"{t.line_id} {t.track}: r [-]",
            ),
            name=f"{t.line_id} {t.track}",
        )
        for t in tracks[:BLUEPRINT_MAX_TRACKS]
    ]
    first = {}
    for e in evaluations:
        first.setdefault(e.hotspot_id, e)
    hotspot_tabs = []
    for hid in _hotspot_order(summary, evaluations)[:BLUEPRINT_MAX_HOTSPOTS]:
        e = first[hid]
        root = f"hotspots/{hid}"
        hotspot_tabs.append(
            rrb.Grid(
                rrb.TimeSeriesView(origin=f"{root}/energy", name="E_i along the track [J] (chainage/sleeper)"),
                rrb.TimeSeriesView(origin=f"{root}/dd", name="DD_i [J] (chainage/sleeper)"),
                rrb.BarChartView(origin=f"{root}/energy_by_speed", name="E_i per support [J] (speed_kmh)"),
                rrb.TimeSeriesView(origin=f"{root}/indicators", name="RMS, MDD, RMS_DD [J] (speed_kmh)"),
                rrb.TimeSeriesView(origin=f"{root}/contact_force", name="contact force [N] (time)"),
                rrb.TimeSeriesView(origin=f"{root}/displacement", name="displacement at degraded support [m] (time)"),
                rrb.TextDocumentView(origin=f"{root}/info", name="hotspot"),
                grid_columns=2,
                name=f"hotspot {hid}: {e.line_id} {e.track} {e.first_sleeper}-{e.last_sleeper}",
            )
        )
    tabs = [rrb.TextDocumentView(origin="run/summary", name=f"run {summary.run_id}")]
    if track_views:
        tabs.append(rrb.Tabs(*track_views, name="tracks"))
    tabs += hotspot_tabs
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline="chainage"), collapse_panels=False)


def _summary_markdown(summary: RunSummary) -> str:
    lines = [
        f"# trackdeg run {summary.run_id}",
        "",
        f"- run key: `{summary.run_key}`",
        f"- created: {summary.created_at.isoformat()}",
        f"- tracks: {summary.n_tracks}, hotspots: {summary.n_hotspots}, evaluations: {summary.n_evaluations}",
        "",
    ]
    if summary.top:
        lines += ["| rank | line | track | sleepers | score [J/year] |", "|---:|---|---|---|---:|"]
        for row in summary.top:
            score = row.get("score_J_per_year")
            score_text = f"{score:.4g}" if isinstance(score, int | float) else str(score)
            lines.append(
                f"| {row.get('rank')} | {row.get('line_id')} | {row.get('track')} | "
                f"{row.get('first_sleeper')}-{row.get('last_sleeper')} | {score_text} |"
            )
    if summary.timings:
        lines += ["", "| step | s |", "|---|---:|"]
        lines += [f"| {k} | {v:.3g} |" for k, v in summary.timings.items()]
    lines += ["", "Timelines: `chainage` [mm], `sleeper`, `speed_kmh` [km/h], `time` [s]."]
    return "\n".join(lines)


def _hotspot_markdown(e: EvaluationRecord, labels: list[str]) -> str:
    return "\n".join(
        [
            f"# hotspot {e.hotspot_id}",
            "",
            f"- line {e.line_id}, track {e.track}",
            f"- degraded sleepers {e.first_sleeper}-{e.last_sleeper}",
            f"- period: sleepers {int(e.sleepers[0])}-{int(e.sleepers[-1])} ({len(e.sleepers)} supports), "
            f"chainage {float(np.min(e.chainage_m)):.1f}-{float(np.max(e.chainage_m)):.1f} m",
            f"- evaluations: {', '.join(labels)}",
        ]
    )


class _ArrowBatch:
    """A ready ``pyarrow`` array as a Rerun ``ComponentBatchLike`` (the SDK's protocol: an object
    with ``as_arrow_array()``). Wrapped in an ``rr.ComponentColumn`` it goes to the native layer
    as is, without the archetype constructors' per-call conversion
    and validation (~70 us per Scalars column, ~450 us per BarChart tensor, measured on the
    100 km network's 965 evaluations). The arrays are built here with the exact Arrow types
    the archetypes produce, for the float64 values the records hold;
    ``tests/test_recordings.py`` checks them against the SDK's arrays, and the file read back
    against one written through the archetypes."""

    __slots__ = ("array",)

    def __init__(self, array: Any) -> None:
        self.array = array

    def as_arrow_array(self) -> Any:
        return self.array


def _scalars_column(values: np.ndarray) -> Any:
    """``rr.Scalars.columns(scalars=values)``: one float64 scalar per row."""
    import pyarrow as pa
    import rerun as rr

    return rr.ComponentColumn(rr.Scalars.descriptor_scalars(), _ArrowBatch(pa.array(values, type=pa.float64())))


def _series_name(name: str) -> list[Any]:
    """``rr.SeriesLines(names=name)`` as a one-row column (sent static: the legend name)."""
    import pyarrow as pa
    import rerun as rr

    return [rr.ComponentColumn(rr.SeriesLines.descriptor_names(), _ArrowBatch(pa.array([name], type=pa.utf8())))]


class _ChunkWriter:
    """Sends entities to a recording as ``rerun.chunk.Chunk.from_columns`` chunks, in batches of
    :attr:`BATCH` with ``rr.send_chunks``. Per entity this takes about half the CPU of
    ``rec.log`` + ``rec.send_columns`` (16,000 entities with a static name each: 1.65–1.92 →
    0.95–1.05 s CPU): each batch goes to the native layer in one call, and the static names do
    not pass through the stream's batcher. The file holds the same chunks either way
    (``tests/test_recordings.py``)."""

    BATCH = 2048

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.pending: list[Any] = []

    def static(self, entity: str, columns: Sequence[Any]) -> None:
        """One static row of ``columns`` (one-row ``ComponentColumn`` s) at ``entity``."""
        from rerun.chunk import Chunk

        self._add(Chunk.from_columns(entity, [], columns))

    def temporal(self, entity: str, indexes: Sequence[Any], columns: Sequence[Any]) -> None:
        """``columns`` at ``entity`` on the time columns ``indexes`` (as ``rec.send_columns``)."""
        from rerun.chunk import Chunk

        self._add(Chunk.from_columns(entity, indexes, columns))

    def _add(self, chunk: Any) -> None:
        self.pending.append(chunk)
        if len(self.pending) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        """Send what is pending."""
        import rerun as rr

        if self.pending:
            rr.send_chunks(self.pending, recording=self.rec)
            self.pending = []


_TENSOR_F64 = 11  # type code of the F64 variant of the TensorData buffer union (rerun.datatypes.TensorBuffer)


class _BarValues:
    """Builds ``BarChart:values`` (TensorData) Arrow arrays: row k = the values of
    ``rr.BarChart(arrays[k])`` for a 1-D float64 array (shape ``[len]``, no dimension names, an
    F64 buffer; every array logged here is float64: :class:`EvaluationRecord` makes it so). The
    Arrow type is read once from the SDK itself; the empty union variants are built once."""

    def __init__(self) -> None:
        import pyarrow as pa
        import rerun as rr

        (batch,) = rr.BarChart(np.zeros(1)).as_component_batches()
        self.type = batch.as_arrow_array().type
        self.union_type = self.type.field("buffer").type
        union = self.union_type
        self.f64 = next(k for k in range(union.num_fields) if union.type_codes[k] == _TENSOR_F64)
        self.empty = [pa.array([], type=union.field(k).type) for k in range(union.num_fields)]

    def rows(self, arrays: Sequence[np.ndarray]) -> Any:
        """A struct array of ``len(arrays)`` rows with buffers of its own (so a chunk exports
        only its rows: a slice of a bigger array would export all of it)."""
        import pyarrow as pa

        n = len(arrays)
        lengths = np.array([len(a) for a in arrays], dtype=np.int64)
        offsets = pa.array(np.concatenate(([0], np.cumsum(lengths))).astype(np.int32))
        values = pa.array(np.concatenate([np.asarray(a, dtype=np.float64) for a in arrays]))
        children = list(self.empty)
        children[self.f64] = pa.ListArray.from_arrays(offsets, values, type=self.union_type.field(self.f64).type)
        type_ids = pa.array(np.full(n, _TENSOR_F64, dtype=np.int8))
        value_offsets = pa.array(np.arange(n, dtype=np.int32))
        # from_buffers, not UnionArray.from_dense: that drops the children's non-null flags
        buffer = pa.Array.from_buffers(self.union_type, n, [None, type_ids.buffers()[1], value_offsets.buffers()[1]],
                                       children=children)  # fmt: skip
        shape_type = self.type.field("shape").type
        shape = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32)),
                                         pa.array(lengths.astype(np.uint64)), type=shape_type)  # fmt: skip
        names = pa.nulls(n, type=self.type.field("names").type)
        return pa.StructArray.from_arrays([shape, names, buffer], fields=list(self.type))


def _log_along(out: _ChunkWriter, entity: str, chainage_mm: np.ndarray, sleepers: np.ndarray, values: np.ndarray,
               name: str) -> None:
    """A series on the ``chainage`` [mm] and ``sleeper`` timelines, with its legend name (static)."""
    import rerun as rr

    out.static(entity, _series_name(name))
    out.temporal(
        entity,
        [rr.TimeColumn("chainage", sequence=chainage_mm), rr.TimeColumn("sleeper", sequence=sleepers)],
        [_scalars_column(values)],
    )


def _log_over_time(out: _ChunkWriter, entity: str, time_s: np.ndarray, values: np.ndarray, name: str) -> None:
    """A series on the ``time`` timeline [s], with its legend name (static)."""
    import rerun as rr

    out.static(entity, _series_name(name))
    out.temporal(entity, [rr.TimeColumn("time", duration=time_s)], [_scalars_column(values)])


def _log_tracks(out: _ChunkWriter, tracks: Sequence[TrackRecord], names: _Names) -> None:
    for t in tracks:
        root = f"tracks/{names.track_path(t.line_id, t.track)}"
        mm = _mm(t.chainage_m)
        _log_along(out, f"{root}/stiffness", mm, t.sleeper, t.stiffness_MN_per_m, "stiffness [MN/m]")
        _log_along(out, f"{root}/baseline", mm, t.sleeper, t.baseline_MN_per_m, "baseline [MN/m]")
        _log_along(out, f"{root}/r", mm, t.sleeper, t.r, "r [-]")


def _log_hotspots(out: _ChunkWriter, evaluations: Sequence[EvaluationRecord], names: _Names) -> None:
    """Every ``hotspots/<id>/...`` entity of ``evaluations``."""
    import rerun as rr

    by_hotspot: dict[int, list[EvaluationRecord]] = {}
    for e in evaluations:
        by_hotspot.setdefault(e.hotspot_id, []).append(e)
    bars = _BarValues()
    for hid, evals in by_hotspot.items():
        root = f"hotspots/{hid}"
        labels = [names.label[id(e)] for e in evals]
        out.rec.log(f"{root}/info", rr.TextDocument(_hotspot_markdown(evals[0], labels), media_type="text/markdown"),
                    static=True)  # fmt: skip
        for e, label in zip(evals, labels, strict=True):
            mm = _mm(e.chainage_m)
            _log_along(out, f"{root}/energy/{label}", mm, e.sleepers, e.energy_J, f"E_i {label} [J]")
            # DD_i lies between supports i and i+1: logged at their mid chainage and at sleeper i
            mid = _mm(0.5 * (e.chainage_m[:-1] + e.chainage_m[1:]))
            _log_along(out, f"{root}/dd/{label}", mid, e.sleepers[:-1], e.dd_J, f"DD_i {label} [J]")
            _log_over_time(out, f"{root}/contact_force/{label}", e.contact_time_s, e.contact_force_N,
                           f"F_c {label} [N]")  # fmt: skip
            _log_over_time(out, f"{root}/displacement/rail/{label}", e.history_time_s, e.rail_displacement_m,
                           f"rail {label} [m]")  # fmt: skip
            _log_over_time(out, f"{root}/displacement/sleeper/{label}", e.history_time_s, e.sleeper_displacement_m,
                           f"sleeper {label} [m]")  # fmt: skip
        by_group: dict[str, list[EvaluationRecord]] = {}
        for e in evals:
            by_group.setdefault(names.group[id(e)], []).append(e)
        for group, same in by_group.items():
            speeds = np.array([round(e.speed_kmh) for e in same], dtype=np.int64)
            # one rr.BarChart(E_i) per speed, as one chunk
            bar_values = _ArrowBatch(bars.rows([e.energy_J for e in same]))
            out.temporal(f"{root}/energy_by_speed/{group}", [rr.TimeColumn("speed_kmh", sequence=speeds)],
                         [rr.ComponentColumn(rr.BarChart.descriptor_values(), bar_values)])
            for metric, attr in (("rms", "rms_J"), ("mdd", "mdd_J"), ("rms_dd", "rms_dd_J")):
                entity = f"{root}/indicators/{metric}/{group}"
                out.static(entity, _series_name(f"{metric} {group} [J]"))
                out.temporal(entity, [rr.TimeColumn("speed_kmh", sequence=speeds)],
                             [_scalars_column(np.array([getattr(e, attr) for e in same]))])


def write_rrd(
    path: str | os.PathLike[str],
    summary: RunSummary,
    tracks: Sequence[TrackRecord],
    evaluations: Sequence[EvaluationRecord],
) -> Path:
    """Write the run's Rerun recording with its default blueprint (layout in the module docstring).

    Fully offline (``RecordingStream.save``); the recording id is derived from ``run_key``, so a
    re-run of the same inputs gives the same recording id. Written under a temporary name and
    renamed when complete.
    """
    import rerun as rr

    names = _Names.of(tracks, evaluations)
    rec = rr.RecordingStream(RERUN_APP_ID, recording_id=uuid.uuid5(uuid.NAMESPACE_URL, f"trackdeg:{summary.run_key}"))
    with _atomic_file(path) as tmp:
        rec.save(tmp, default_blueprint=_blueprint(summary, tracks, evaluations, names))
        rec.set_log_time_enabled(False)  # no wall-clock timeline: the file depends on its inputs only
        rec.set_log_tick_enabled(False)
        rec.send_recording_name(f"trackdeg run {summary.run_id}")
        rec.send_recording_start_time_nanos(summary.t0_ns)
        rec.log("run/summary", rr.TextDocument(_summary_markdown(summary), media_type="text/markdown"), static=True)
        out = _ChunkWriter(rec)
        _log_tracks(out, tracks, names)
        _log_hotspots(out, evaluations, names)
        out.flush()
        rec.flush()
        rec.disconnect()
    return Path(path)


@dataclass(frozen=True)
class RrdContents:
    """What :func:`read_rrd` found in a ``.rrd`` file.

    Attributes
    ----------
    application_id, recording_id : str
        Of the (first) recording store.
    temporal : dict
        entity path (no leading ``/``) -> column -> list of row values, rows in logging order.
        Columns are the timeline names (sequence timelines as int, duration timelines in seconds)
        and the component columns as Rerun names them (``Scalars:scalars`` -> float per row,
        ``BarChart:values`` -> 1-D ndarray per row).
    static : dict
        entity path -> component column -> value (last logged).
    timelines : frozenset of str
        Every timeline of the temporal data.
    views : list of dict
        The blueprint's views: ``class`` (``TimeSeries``, ``BarChart``, ``TextDocument``), ``name``, ``origin``.
    time_panel_timeline : str or None
        The timeline the blueprint's time panel opens on.
    """

    application_id: str
    recording_id: str
    temporal: dict[str, dict[str, list[Any]]]
    static: dict[str, dict[str, Any]]
    timelines: frozenset[str]
    views: list[dict[str, str]]
    time_panel_timeline: str | None

    @property
    def entity_paths(self) -> set[str]:
        """Every entity path with data (temporal or static)."""
        return set(self.temporal) | set(self.static)

    def scalars(self, entity: str) -> np.ndarray:
        """The ``Scalars`` values of ``entity`` in logging order."""
        return np.asarray(self.temporal[entity]["Scalars:scalars"], dtype=np.float64)

    def index(self, entity: str, timeline: str) -> np.ndarray:
        """The ``timeline`` values of ``entity``'s rows (int for sequences, seconds for durations)."""
        return np.asarray(self.temporal[entity][timeline])


def _column_values(column: Any) -> list[Any]:
    import pyarrow as pa
    import pyarrow.compute as pc

    if pa.types.is_duration(column.type):
        unit = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[column.type.unit]
        return [None if v is None else v * unit for v in column.cast(pa.int64()).to_pylist()]
    if pa.types.is_timestamp(column.type):
        return column.cast(pa.int64()).to_pylist()
    if pa.types.is_list(column.type) and pa.types.is_floating(column.type.value_type):
        lengths = pc.list_value_length(column)
        if len(column) and pc.all(pc.equal(lengths, 1)).as_py() and column.null_count == 0:
            return column.flatten().to_pylist()  # one scalar per row (Scalars)
    values = column.to_pylist()
    out: list[Any] = []
    for v in values:
        if isinstance(v, list) and len(v) == 1:
            v = v[0]
        if isinstance(v, dict) and "buffer" in v and "shape" in v:
            v = np.asarray(v["buffer"], dtype=np.float64).reshape(v["shape"])
        out.append(v)
    return out


def read_rrd(path: str | os.PathLike[str]) -> RrdContents:
    """Read a ``.rrd`` file back (``rerun.chunk.RrdReader``): entity paths, values, timelines, blueprint views."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    try:
        reader = RrdReader(p)
        recordings = reader.recordings()
    except Exception as err:  # rerun raises plain exceptions for files that are not RRD
        raise RecordingError(f"{p}: not a Rerun recording ({err})") from err
    if not recordings:
        raise RecordingError(f"{p}: no recording in the file")

    parts: dict[str, list[tuple[list[bytes], dict[str, list[Any]]]]] = {}
    static: dict[str, dict[str, Any]] = {}
    timelines: set[str] = set()
    for chunk in reader.stream(store=recordings[0]):
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__"):  # recording properties
            continue
        batch = chunk.to_record_batch()
        columns = {name: _column_values(batch.column(name)) for name in batch.schema.names}
        row_ids = columns.pop("rerun.controls.RowId")
        if chunk.is_static:
            for name, values in columns.items():
                static.setdefault(entity, {})[name] = values[-1]
            continue
        timelines.update(chunk.timeline_names)
        parts.setdefault(entity, []).append((row_ids, columns))
    temporal: dict[str, dict[str, list[Any]]] = {}
    for entity, chunks in parts.items():
        row_ids = [r for ids, _ in chunks for r in ids]
        order = np.argsort(np.array(row_ids, dtype="S16"), kind="stable")  # row ids increase in logging order
        names = list(dict.fromkeys(name for _, columns in chunks for name in columns))
        merged = {
            name: [v for ids, columns in chunks for v in columns.get(name, [None] * len(ids))] for name in names
        }
        temporal[entity] = {name: [values[i] for i in order] for name, values in merged.items()}

    views: list[dict[str, str]] = []
    panel: str | None = None
    for store in reader.blueprints()[:1]:
        for chunk in reader.stream(store=store):
            d = chunk.to_record_batch().to_pydict()
            if "ViewBlueprint:class_identifier" in d:
                views.append(
                    {
                        "class": _first(d["ViewBlueprint:class_identifier"]),
                        "name": _first(d.get("ViewBlueprint:display_name", [None])),
                        "origin": _first(d.get("ViewBlueprint:space_origin", [None])),
                    }
                )
            if "TimePanelBlueprint:timeline" in d:
                panel = _first(d["TimePanelBlueprint:timeline"])
    return RrdContents(
        application_id=recordings[0].application_id,
        recording_id=recordings[0].recording_id,
        temporal=temporal,
        static=static,
        timelines=frozenset(timelines),
        views=views,
        time_panel_timeline=panel,
    )


def _first(values: list[Any]) -> Any:
    v = values[-1] if values else None
    while isinstance(v, list):
        v = v[0] if v else None
    return v


def check_rrd(path: str | os.PathLike[str]) -> int:
    """The number of recording stores in a ``.rrd`` file; raises :class:`RecordingError` if it is not one."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    try:
        n = len(RrdReader(p).recordings())
    except Exception as err:  # rerun raises plain exceptions for files that are not RRD
        raise RecordingError(f"{p}: not a Rerun recording ({err})") from err
    if n == 0:
        raise RecordingError(f"{p}: no recording in the file")
    return n
