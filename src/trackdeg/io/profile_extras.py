"""The profile's optional campaign columns: ``measured_on`` (the measurement date) and
``longitude_deg`` / ``latitude_deg`` (WGS 84 per sleeper), read in a pass of their own after
the main reader (:mod:`trackdeg.io.readers`) has validated the file against the schema
(their types and bounds are in ``schemas/v1/profile.schema.json``).

The file is read :data:`CHUNK_ROWS` rows at a time (Parquet batches, CSV chunks); what is kept
is the date and each track's coordinates. The rules beyond one value (each problem located by
file, row and column, all raised at once as :class:`~trackdeg.errors.InputError`): a row gives
both coordinates or neither; a ``measured_on`` is a calendar date (``2026-02-30`` is not); the
file holds one measurement date
(the run's campaign; several dates are several runs).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path

import numpy as np
import pandas as pd

from trackdeg.errors import InputError
from trackdeg.io.formats import file_rows, is_parquet, record_lines
from trackdeg.io.problems import ProblemLog

#: The optional columns read here.
EXTRA_COLUMNS = ("measured_on", "longitude_deg", "latitude_deg")
KEY_COLUMNS = ("line_id", "track", "sleeper")


@dataclass(frozen=True)
class TrackCoordinates:
    """WGS 84 coordinates of the sleepers of one track that have them, sorted by sleeper."""

    sleeper: np.ndarray
    longitude_deg: np.ndarray
    latitude_deg: np.ndarray

    def of(self, first_sleeper: int, last_sleeper: int) -> list[tuple[float, float]] | None:
        """``[(lon, lat), ...]`` of every sleeper first..last, or None if one lacks them."""
        lo = int(np.searchsorted(self.sleeper, first_sleeper, side="left"))
        hi = int(np.searchsorted(self.sleeper, last_sleeper, side="right"))
        wanted = last_sleeper - first_sleeper + 1
        if hi - lo != wanted or wanted <= 0:
            return None
        return [(float(x), float(y)) for x, y in zip(self.longitude_deg[lo:hi], self.latitude_deg[lo:hi],
                                                     strict=True)]

    def at(self, sleepers: np.ndarray) -> list[tuple[float, float]] | None:
        """The coordinates of each of ``sleepers``, or None if one lacks them."""
        idx = np.searchsorted(self.sleeper, sleepers)
        idx = np.minimum(idx, max(self.sleeper.size - 1, 0))
        if self.sleeper.size == 0 or not np.array_equal(self.sleeper[idx], sleepers):
            return None
        return [(float(x), float(y)) for x, y in zip(self.longitude_deg[idx], self.latitude_deg[idx], strict=True)]


@dataclass(frozen=True)
class ProfileExtras:
    """What the optional columns of a profile file give.

    Attributes
    ----------
    file_name : str
        The file's name (no folder).
    measured_on : date or None
        The file's measurement date.
    coordinates : dict
        (line_id, track) -> :class:`TrackCoordinates`, for tracks with coordinates.
    """

    file_name: str
    measured_on: date | None = None
    coordinates: dict[tuple[str, str], TrackCoordinates] = field(default_factory=dict)


def _columns(path: Path, parquet: bool) -> list[str]:
    if parquet:
        import pyarrow.parquet as pq

        return list(pq.ParquetFile(path).schema_arrow.names)
    return [str(c).strip() for c in pd.read_csv(path, nrows=0, encoding="utf-8-sig").columns]


#: Rows read at a time (as the main reader's ``DEFAULT_CHUNK_ROWS``): the columns of a national
#: profile are never all in memory at once, only the coordinates kept (24 bytes per sleeper).
CHUNK_ROWS = 500_000
#: Rows named for a coordinate given without its partner (the rest counted by the message) [-].
MAX_PAIR_ERRORS = 50


def _frames(path: Path, parquet: bool, wanted: list[str], chunk_rows: int) -> Iterator[pd.DataFrame]:
    """The columns ``wanted`` of the file, ``chunk_rows`` rows at a time (Parquet row-group
    batches; CSV chunks), keys as strings."""
    if parquet:
        import pyarrow.parquet as pq

        for batch in pq.ParquetFile(path).iter_batches(batch_size=chunk_rows, columns=wanted):
            frame = batch.to_pandas()
            frame["line_id"] = frame["line_id"].astype(str)
            frame["track"] = frame["track"].astype(str)
            yield frame
        return
    with pd.read_csv(path, encoding="utf-8-sig", skipinitialspace=True, skip_blank_lines=False, index_col=False,
                     dtype={"line_id": "string", "track": "string", "measured_on": "string"},
                     usecols=lambda c: str(c).strip() in wanted, chunksize=chunk_rows) as chunks:
        for frame in chunks:
            frame.columns = [str(c).strip() for c in frame.columns]
            yield frame


@dataclass
class _Campaign:
    """What the chunks have given so far: the date and its first row, the coordinates per track."""

    measured_on: date | None = None
    measured_row: int = 0
    pair_errors: int = 0
    coordinates: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = field(default_factory=dict)


def read_profile_extras(path: str | Path, *, chunk_rows: int = CHUNK_ROWS) -> ProfileExtras:
    """The measurement date and coordinates of a profile file already validated by the main
    reader, read ``chunk_rows`` rows at a time. Raises :class:`~trackdeg.errors.InputError`
    for the rules of the module docstring (every problem of the file at once)."""
    path = Path(path)
    with path.open("rb") as f:
        parquet = is_parquet(path, f.read(4))
    columns = _columns(path, parquet)
    present = [c for c in EXTRA_COLUMNS if c in columns]
    if not present:
        return ProfileExtras(path.name)
    log = ProblemLog(str(path))
    with_coordinates = bool({"longitude_deg", "latitude_deg"} & set(present))
    if with_coordinates:
        for name, other in (("longitude_deg", "latitude_deg"), ("latitude_deg", "longitude_deg")):
            if name not in present:
                log.add_error(None, name, f"the file has {other} but no {name} column: give both (WGS 84 degrees)")
                with_coordinates = False
    wanted = [c for c in (*KEY_COLUMNS, *present) if c in columns]
    lines = None
    if not parquet:
        with path.open("rb") as f:
            lines = record_lines(f)
    state = _Campaign()
    start = 0
    for frame in _frames(path, parquet, wanted, chunk_rows):
        rows = file_rows(lines, np.arange(start, start + len(frame), dtype=np.int64))
        start += len(frame)
        keep = ~frame[list(KEY_COLUMNS)].isna().all(axis=1).to_numpy()  # blank lines
        frame, rows = frame[keep].reset_index(drop=True), rows[keep]
        if "measured_on" in frame:
            _measured_on(frame, rows, log, state)
        if with_coordinates:
            _coordinates(frame, rows, log, state)
    if state.pair_errors > MAX_PAIR_ERRORS:
        log.add_error(None, "latitude_deg", f"{state.pair_errors - MAX_PAIR_ERRORS} more sleepers with one "
                      "coordinate only (WGS 84 degrees)")
    if not log.ok:
        raise InputError.from_logs(log)
    coordinates = {}
    for key, pieces in state.coordinates.items():
        sleeper = np.concatenate([p[0] for p in pieces])
        order = np.argsort(sleeper, kind="stable")
        coordinates[key] = TrackCoordinates(sleeper[order], np.concatenate([p[1] for p in pieces])[order],
                                            np.concatenate([p[2] for p in pieces])[order])
    return ProfileExtras(path.name, state.measured_on, coordinates)


def _measured_on(frame: pd.DataFrame, rows: np.ndarray, log: ProblemLog, state: _Campaign) -> None:
    for value, row in zip(frame["measured_on"], rows, strict=True):
        if value is None or (not isinstance(value, str) and pd.isna(value)) or str(value).strip() == "":
            continue
        text = str(value).strip()
        try:
            day = date.fromisoformat(text)
        except ValueError:
            log.add_error(int(row), "measured_on", f"{text!r} is no calendar date (YYYY-MM-DD)")
            continue
        if state.measured_on is None:
            state.measured_on, state.measured_row = day, int(row)
        elif day != state.measured_on:
            log.add_error(int(row), "measured_on", f"{day.isoformat()} differs from {state.measured_on.isoformat()} "
                          f"(row {state.measured_row}): a profile file holds one campaign; split it into one file "
                          "per date")


def _coordinates(frame: pd.DataFrame, rows: np.ndarray, log: ProblemLog, state: _Campaign) -> None:
    lon = pd.to_numeric(frame["longitude_deg"], errors="coerce").to_numpy(dtype=float)
    lat = pd.to_numeric(frame["latitude_deg"], errors="coerce").to_numpy(dtype=float)
    has_lon, has_lat = np.isfinite(lon), np.isfinite(lat)
    for i in np.flatnonzero(has_lon != has_lat):
        state.pair_errors += 1
        if state.pair_errors <= MAX_PAIR_ERRORS:
            missing = "latitude_deg" if has_lon[i] else "longitude_deg"
            log.add_error(int(rows[i]), missing, "a sleeper with one coordinate needs the other too (WGS 84 degrees)")
    both = has_lon & has_lat
    data = pd.DataFrame({"line_id": frame["line_id"].astype(str), "track": frame["track"].astype(str),
                         "sleeper": pd.to_numeric(frame["sleeper"], errors="coerce"), "lon": lon, "lat": lat})[both]
    for (line_id, track), group in data.groupby(["line_id", "track"], sort=False):
        state.coordinates.setdefault((str(line_id), str(track)), []).append(
            (group["sleeper"].to_numpy(dtype=np.int64), group["lon"].to_numpy(dtype=float),
             group["lat"].to_numpy(dtype=float)))
