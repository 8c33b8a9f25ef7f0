"""Reading a Rerun recording back (``rerun.chunk.RrdReader``): for the tests, ``trackdeg replay``
and anyone checking a ``.rrd`` file without the viewer.

``rerun`` and ``pyarrow`` are imported inside the functions that need them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trackdeg.errors import RecordingError

#: Seconds per unit of an Arrow duration column.
_SECONDS_PER = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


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


def _open_rrd(path: str | os.PathLike[str]) -> tuple[Any, list[Any]]:
    """``(RrdReader, its recording stores)``; :class:`~trackdeg.errors.RecordingError` if the
    file is missing, is not a Rerun recording or holds no recording."""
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
    return reader, recordings


def _column_values(column: Any) -> list[Any]:
    import pyarrow as pa
    import pyarrow.compute as pc

    if pa.types.is_duration(column.type):
        unit = _SECONDS_PER[column.type.unit]
        return [None if v is None else v * unit for v in column.cast(pa.int64()).to_pylist()]
    if pa.types.is_timestamp(column.type):
        return list(column.cast(pa.int64()).to_pylist())
    if pa.types.is_list(column.type) and pa.types.is_floating(column.type.value_type):
        lengths = pc.list_value_length(column)
        if len(column) and pc.all(pc.equal(lengths, 1)).as_py() and column.null_count == 0:
            return list(column.flatten().to_pylist())  # one scalar per row (Scalars)
    values = column.to_pylist()
    out: list[Any] = []
    for v in values:
        if isinstance(v, list) and len(v) == 1:
            v = v[0]
        if isinstance(v, dict) and "buffer" in v and "shape" in v:
            v = np.asarray(v["buffer"], dtype=np.float64).reshape(v["shape"])
        out.append(v)
    return out


def _first(values: list[Any]) -> Any:
    v = values[-1] if values else None
    while isinstance(v, list):
        v = v[0] if v else None
    return v


def _blueprint_views(reader: Any) -> tuple[list[dict[str, str]], str | None]:
    """The views of the file's (first) blueprint and the timeline of its time panel."""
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
    return views, panel


def read_rrd(path: str | os.PathLike[str], *, with_parts: bool = True) -> RrdContents:
    """Read a ``.rrd`` file back (``rerun.chunk.RrdReader``): entity paths, values, timelines, blueprint views.

    With ``with_parts`` (the default) the recording's part files beside it
    (:func:`~trackdeg.io.recordings.naming.rrd_parts_of`: a run of many evaluations is written
    in several files) are read too, as the one recording they make.

    Raises :class:`~trackdeg.errors.RecordingError` if a file is missing or not a Rerun
    recording, or a part belongs to another recording.
    """
    streams = [(reader, store) for _, reader, store in _open_rrd_set(path, with_parts=with_parts)]
    reader, first = streams[0]
    parts: dict[str, list[tuple[list[bytes], dict[str, list[Any]]]]] = {}
    static: dict[str, dict[str, Any]] = {}
    timelines: set[str] = set()
    for chunk in (c for r, store in streams for c in r.stream(store=store)):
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
    views, panel = _blueprint_views(reader)
    return RrdContents(
        application_id=first.application_id,
        recording_id=first.recording_id,
        temporal=temporal,
        static=static,
        timelines=frozenset(timelines),
        views=views,
        time_panel_timeline=panel,
    )


def _open_rrd_set(path: str | os.PathLike[str], *, with_parts: bool = True) -> list[tuple[Path, Any, Any]]:
    """``(file, RrdReader, its first recording store)`` of ``path`` and (``with_parts``) of its
    part files beside it (:func:`~trackdeg.io.recordings.naming.rrd_parts_of`), each opened once;
    :class:`~trackdeg.errors.RecordingError` if one is not a Rerun recording or a part carries
    another recording id than ``path``."""
    from trackdeg.io.recordings.naming import rrd_parts_of

    reader, recordings = _open_rrd(path)
    out = [(Path(path), reader, recordings[0])]
    for part in rrd_parts_of(path) if with_parts else []:
        part_reader, part_recordings = _open_rrd(part)
        if part_recordings[0].recording_id != recordings[0].recording_id:
            raise RecordingError(f"{part}: a part of another recording (recording id "
                                 f"{part_recordings[0].recording_id}, not {recordings[0].recording_id})")
        out.append((part, part_reader, part_recordings[0]))
    return out


def check_rrd_set(path: str | os.PathLike[str]) -> list[Path]:
    """The files of the Rerun recording ``path``: ``path`` and its part files beside it
    (:func:`~trackdeg.io.recordings.naming.rrd_parts_of`), each checked to be a Rerun recording
    of the same recording id as ``path``; raises :class:`~trackdeg.errors.RecordingError`
    otherwise."""
    return [f for f, _, _ in _open_rrd_set(path)]


def check_rrd(path: str | os.PathLike[str]) -> int:
    """The number of recording stores in a ``.rrd`` file; raises
    :class:`~trackdeg.errors.RecordingError` if it is not one."""
    _, recordings = _open_rrd(path)
    return len(recordings)
