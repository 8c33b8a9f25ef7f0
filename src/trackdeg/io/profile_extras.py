"""The profile's optional campaign columns: ``measured_on`` (the measurement date) and
``longitude_deg`` / ``latitude_deg`` (WGS 84 per sleeper), read in a pass of their own after
the main reader (:mod:`trackdeg.io.readers`) has validated the file against the schema
(their types and bounds are in ``schemas/v1/profile.schema.json``).

The rules beyond one value (each problem located by file, row and column, all raised at once
as :class:`~trackdeg.errors.InputError`): a row gives both coordinates or neither; a
``measured_on`` is a calendar date (``2026-02-30`` is not); the file holds one measurement date
(the run's campaign; several dates are several runs).
"""

from __future__ import annotations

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


def read_profile_extras(path: str | Path) -> ProfileExtras:
    """The measurement date and coordinates of a profile file already validated by the main
    reader. Raises :class:`~trackdeg.errors.InputError` for the rules of the module docstring."""
    path = Path(path)
    with path.open("rb") as f:
        parquet = is_parquet(path, f.read(4))
    columns = _columns(path, parquet)
    present = [c for c in EXTRA_COLUMNS if c in columns]
    if not present:
        return ProfileExtras(path.name)
    wanted = [*KEY_COLUMNS, *present]
    lines = None
    if parquet:
        import pyarrow.parquet as pq

        frame = pq.read_table(path, columns=[c for c in wanted if c in columns]).to_pandas()
        frame["line_id"] = frame["line_id"].astype(str)
        frame["track"] = frame["track"].astype(str)
    else:
        with path.open("rb") as f:
            lines = record_lines(f)
        frame = pd.read_csv(path, encoding="utf-8-sig", skipinitialspace=True, skip_blank_lines=False,
                            index_col=False, dtype={"line_id": "string", "track": "string", "measured_on": "string"},
                            usecols=lambda c: str(c).strip() in wanted)
        frame.columns = [str(c).strip() for c in frame.columns]
    rows = file_rows(lines, np.arange(len(frame), dtype=np.int64))
    keep = ~frame[list(KEY_COLUMNS)].isna().all(axis=1).to_numpy()  # blank lines
    frame, rows = frame[keep].reset_index(drop=True), rows[keep]
    log = ProblemLog(str(path))
    measured = _measured_on(frame, rows, log) if "measured_on" in frame else None
    coordinates = _coordinates(frame, rows, log) if {"longitude_deg", "latitude_deg"} & set(frame) else {}
    if not log.ok:
        raise InputError.from_logs(log)
    return ProfileExtras(path.name, measured, coordinates)


def _measured_on(frame: pd.DataFrame, rows: np.ndarray, log: ProblemLog) -> date | None:
    found: date | None = None
    found_row = 0
    for value, row in zip(frame["measured_on"], rows, strict=True):
        if value is None or (not isinstance(value, str) and pd.isna(value)) or str(value).strip() == "":
            continue
        text = str(value).strip()
        try:
            day = date.fromisoformat(text)
        except ValueError:
            log.add_error(int(row), "measured_on", f"{text!r} is no calendar date (YYYY-MM-DD)")
            continue
        if found is None:
            found, found_row = day, int(row)
        elif day != found:
            log.add_error(int(row), "measured_on", f"{day.isoformat()} differs from {found.isoformat()} (row "
                          f"{found_row}): a profile file holds one campaign; split it into one file per date")
    return found


def _coordinates(frame: pd.DataFrame, rows: np.ndarray, log: ProblemLog) -> dict[tuple[str, str], TrackCoordinates]:
    for name in ("longitude_deg", "latitude_deg"):
        if name not in frame:
            log.add_error(None, name, f"the file has {'latitude_deg' if name == 'longitude_deg' else 'longitude_deg'} "
                          f"but no {name} column: give both (WGS 84 degrees)")
            return {}
    lon = pd.to_numeric(frame["longitude_deg"], errors="coerce").to_numpy(dtype=float)
    lat = pd.to_numeric(frame["latitude_deg"], errors="coerce").to_numpy(dtype=float)
    has_lon, has_lat = np.isfinite(lon), np.isfinite(lat)
    for i in np.flatnonzero(has_lon != has_lat)[:50]:
        missing = "latitude_deg" if has_lon[i] else "longitude_deg"
        log.add_error(int(rows[i]), missing, "a sleeper with one coordinate needs the other too (WGS 84 degrees)")
    both = has_lon & has_lat
    out: dict[tuple[str, str], TrackCoordinates] = {}
    data = pd.DataFrame({"line_id": frame["line_id"].astype(str), "track": frame["track"].astype(str),
                         "sleeper": pd.to_numeric(frame["sleeper"], errors="coerce"), "lon": lon, "lat": lat})[both]
    for (line_id, track), group in data.groupby(["line_id", "track"], sort=False):
        group = group.sort_values("sleeper")
        out[(str(line_id), str(track))] = TrackCoordinates(group["sleeper"].to_numpy(dtype=np.int64),
                                                           group["lon"].to_numpy(dtype=float),
                                                           group["lat"].to_numpy(dtype=float))
    return out
