"""The MCAP file of a run (``run-<id>.mcap``): writer, in-memory bytes and readers.

JSON messages (``message_encoding="json"``) with ``jsonschema`` schemas read from
``schemas/v1/mcap_*.schema.json``; zstd-compressed chunks. Channels:

- ``/run/summary`` (``mcap_run_summary``): one message.
- ``/track/<line>/<track>/stiffness`` (``mcap_stiffness``): one message per sleeper.
- ``/hotspot/<id>/dissipation`` (``mcap_dissipation``): one message per evaluation; ``dd_J`` is
  DD_i = E_{i+1} - E_i (Eq. (45) in [1]), N - 1 values.
- ``/hotspot/<id>/response`` (``mcap_response``): contact force and displacement histories, one
  message per evaluation.

**log_time rule**: ``log_time = t0 + round(chainage_m * 1e6)`` ns, with ``t0`` the run start
(``RunSummary.created_at``) in ns since the Unix epoch: one millisecond of log time per metre of
chainage (:data:`LOG_TIME_NS_PER_M`), so scrubbing the time line of a Foxglove-style player moves
along the track (1 km = 1 s). The summary is at ``t0``; a stiffness message at its sleeper's
chainage; a dissipation or response message at the smallest chainage of its period.
``publish_time = log_time``. Non-finite floats are written as JSON ``null`` (JSON has no NaN).

``mcap`` is imported inside the functions that need it.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from trackdeg.errors import RecordingError
from trackdeg.io.recordings.files import atomic_file
from trackdeg.io.recordings.naming import RecordingNames
from trackdeg.io.recordings.records import RunSummary, TrackRecord, scan_evaluations

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation

#: Version of the recording layout (channels, schemas, entity tree); the schemas live in ``schemas/<version>/``.
RECORDINGS_VERSION = "v1"
#: Nanoseconds of MCAP log time per metre of chainage (1 ms per metre): a rule of the layout.
LOG_TIME_NS_PER_M = 1_000_000

LOG_TIME_RULE = (
    "log_time_ns = created_at_ns + round(chainage_m * 1e6): 1 ms of log time per metre of chainage; "
    "/run/summary at created_at; stiffness at the sleeper's chainage; dissipation and response at the "
    "smallest chainage of the period"
)

#: Message kind -> schema name (``schemas/v1/<name>.schema.json``).
SCHEMA_NAMES = {
    "summary": "mcap_run_summary",
    "stiffness": "mcap_stiffness",
    "dissipation": "mcap_dissipation",
    "response": "mcap_response",
}

_MAGIC = b"\x89MCAP0\r\n"


# --------------------------------------------------------------------------------------
# JSON values and messages
# --------------------------------------------------------------------------------------
def _num(x: float) -> float | None:
    """A finite float, or None (JSON null) for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _nums(a: np.ndarray) -> list[float | None]:
    """``a`` as a list of floats, non-finite ones as None (JSON null)."""
    values: list[float] = a.tolist()
    if np.isfinite(a).all():
        return list(values)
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


def dissipation_message(e: Evaluation, hotspot_id: int) -> dict[str, Any]:
    """The ``/hotspot/<id>/dissipation`` message of one evaluation (``mcap_dissipation`` schema):
    E_i and DD_i = E_{i+1} - E_i [J] (N and N - 1 values, Eqs. (42), (45) in [1]) and the
    indicators."""
    return {
        "hotspot_id": int(hotspot_id),
        "line_id": e.line_id,
        "track": e.track,
        "direction": e.direction,
        "traffic": e.traffic,
        "speed_kmh": float(e.speed_kmh),
        "unsprung_mass_kg": float(e.unsprung_mass_kg),
        "wheel_load_kN": float(e.wheel_load_kN),
        "first_sleeper": int(e.first_sleeper),
        "last_sleeper": int(e.last_sleeper),
        "sleepers": e.sleepers.tolist(),
        "chainage_m": e.chainage_m.tolist(),
        "energy_J": _nums(e.energy_J),
        "dd_J": _nums(e.dd_J),
        "rms_J": _num(e.rms_J),
        "mdd_J": _num(e.mdd_J),
        "mdd_index": int(e.mdd_index),
        "rms_dd_J": _num(e.rms_dd_J),
        "converged": bool(e.converged),
    }


def response_message(e: Evaluation, hotspot_id: int) -> dict[str, Any]:
    """The ``/hotspot/<id>/response`` message of one evaluation (``mcap_response`` schema)."""
    return {
        "hotspot_id": int(hotspot_id),
        "direction": e.direction,
        "traffic": e.traffic,
        "speed_kmh": float(e.speed_kmh),
        "contact_time_s": e.contact_force_time_s.tolist(),
        "contact_force_N": _nums(e.contact_force_N),
        "history_time_s": e.history_time_s.tolist(),
        "rail_displacement_m": _nums(e.rail_displacement_m),
        "sleeper_displacement_m": _nums(e.sleeper_displacement_m),
    }


def log_time_ns(t0_ns: int, chainage_m: float) -> int:
    """The MCAP log time of something at ``chainage_m`` [m]: ``t0_ns + round(chainage_m * 1e6)`` [ns]."""
    t = t0_ns + round(float(chainage_m) * LOG_TIME_NS_PER_M)
    if t < 0:
        raise RecordingError(f"chainage {chainage_m} m gives a negative MCAP log time")
    return t


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------
def write_mcap(
    path: str | os.PathLike[str],
    summary: RunSummary,
    tracks: Sequence[TrackRecord],
    evaluations: Sequence[Evaluation],
    hotspot_ids: Mapping[str, int],
) -> Path:
    """Write the run's MCAP file (layout in the module docstring); returns its path.

    ``hotspot_ids`` maps each evaluation's ``section_key`` to the store's hotspot id (the
    ``<id>`` of its channels). The file is written next to ``path`` under a temporary name and
    renamed when complete, so ``path`` never holds a partial file. Raises
    :class:`~trackdeg.errors.RecordingError` for evaluations the layout cannot hold
    (:func:`~trackdeg.io.recordings.records.check_evaluations`).
    """
    names = _names(tracks, evaluations, hotspot_ids)
    with atomic_file(path) as tmp, tmp.open("wb") as stream:
        _write_mcap_stream(stream, summary, tracks, evaluations, hotspot_ids, names)
    return Path(path)


def _names(tracks: Sequence[TrackRecord], evaluations: Sequence[Evaluation],
           hotspot_ids: Mapping[str, int]) -> RecordingNames:
    """The checks of the evaluations and the names of the tracks, in one pass over them."""
    scan = scan_evaluations(evaluations, hotspot_ids)
    return RecordingNames.of_pairs([*((t.line_id, t.track) for t in tracks), *scan.pairs])


def mcap_bytes(summary: RunSummary, tracks: Sequence[TrackRecord], evaluations: Sequence[Evaluation],
               hotspot_ids: Mapping[str, int]) -> bytes:
    """The bytes :func:`write_mcap` writes, in memory (for a file written in another process:
    :func:`~trackdeg.io.recordings.files.write_file_atomically` then stores them; the pipeline
    writes its files itself, streaming)."""
    names = _names(tracks, evaluations, hotspot_ids)
    stream = io.BytesIO()
    _write_mcap_stream(stream, summary, tracks, evaluations, hotspot_ids, names)
    return stream.getvalue()


def _write_mcap_stream(stream: IO[bytes], summary: RunSummary, tracks: Sequence[TrackRecord],
                       evaluations: Sequence[Evaluation], hotspot_ids: Mapping[str, int],
                       names: RecordingNames) -> None:
    from mcap.writer import CompressionType, Writer

    from trackdeg.io.schemas import load_schema

    t0 = summary.t0_ns
    writer: Any = Writer(stream, compression=CompressionType.ZSTD)  # mcap's writer is partly untyped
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
        return int(writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[kind],
                                            metadata=meta))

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
        hid = int(hotspot_ids[e.section_key])
        if hid not in hotspot_channels:
            meta = {"line_id": e.line_id, "track": e.track,
                    "first_sleeper": str(e.first_sleeper), "last_sleeper": str(e.last_sleeper)}  # fmt: skip
            hotspot_channels[hid] = (
                channel(f"/hotspot/{hid}/dissipation", "dissipation", **meta),
                channel(f"/hotspot/{hid}/response", "response", **meta),
            )
        d_id, r_id = hotspot_channels[hid]
        seq = sequence.get(hid, 0)
        sequence[hid] = seq + 1
        when = log_time_ns(t0, float(np.min(e.chainage_m)))
        add(d_id, when, dissipation_message(e, hid), seq)
        add(r_id, when, response_message(e, hid), seq)
    writer.finish()


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------
def _open_mcap(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such file")
    with p.open("rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(f"{p}: not an MCAP file")
    return p


def _iter_messages(path: str | os.PathLike[str]) -> Iterator[tuple[str, Any]]:
    """``(topic, message)`` of every message of an MCAP file, in file order."""
    from mcap.reader import make_reader

    p = _open_mcap(path)
    with p.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            yield channel.topic, message


def read_mcap(path: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """``topic -> [decoded JSON message, ...]`` of an MCAP file, each topic's messages in file order."""
    out: dict[str, list[dict[str, Any]]] = {}
    for topic, message in _iter_messages(path):
        out.setdefault(topic, []).append(json.loads(message.data))
    return out


def read_mcap_log_times(path: str | os.PathLike[str]) -> dict[str, list[int]]:
    """``topic -> [log_time_ns, ...]`` in the same order as :func:`read_mcap`."""
    out: dict[str, list[int]] = {}
    for topic, message in _iter_messages(path):
        out.setdefault(topic, []).append(message.log_time)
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
