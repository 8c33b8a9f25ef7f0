"""Reading and validating measured support-stiffness profiles and operations files.

The input contract (``docs/INPUT.md``) is held as versioned JSON Schemas in the package,
``trackdeg/io/schemas/v1/profile.schema.json`` and ``.../operations.schema.json``: column names,
types, units, bounds and the SI name and factor of every column come from there
(:mod:`trackdeg.io.columns`). Rows are checked column-wise with numpy
(:mod:`trackdeg.io.validation`); :func:`row_validator` gives the per-row jsonschema validator for
tests.

Layout as in ``pvlib.iotools``: ``read_x(path)`` opens the file and hands a buffer to
``parse_x(buffer, name)``; both return ``(data, meta)``. The data are in **SI units** with
the names of :data:`~trackdeg.io.columns.PROFILE_VARIABLE_MAP` /
:data:`~trackdeg.io.columns.OPERATIONS_VARIABLE_MAP` (MN/m -> N/m, kNs/m -> N s/m, km/h -> m/s,
kN -> N, converted once, by the schema's ``x-si-factor``); ``row`` keeps the row number of each
record as numbered in the file (header = row 1, first data row = row 2).

Every problem is collected (file, row, column) and raised at the end as one
:class:`~trackdeg.errors.InputError`; warnings (suspect but usable values) are
returned in ``meta["warnings"]``, never raised.

Big profiles are streamed: :func:`iter_profile` reads ``chunk_rows`` rows at a time and yields
one validated :class:`~trackdeg.network.types.TrackProfile` per (line_id, track); peak memory is
one chunk plus the longest track, not the file.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from trackdeg.core.params import BALLAST_DAMPING_RATIO as BALLAST_DAMPING_RATIO  # re-exported
from trackdeg.core.params import TABLE1, rail_profile
from trackdeg.errors import InputError, Problem
from trackdeg.io.columns import OPERATIONS_VARIABLE_MAP as OPERATIONS_VARIABLE_MAP  # re-exported
from trackdeg.io.columns import PROFILE_VARIABLE_MAP as PROFILE_VARIABLE_MAP  # re-exported
from trackdeg.io.columns import ColumnSpec as ColumnSpec  # re-exported
from trackdeg.io.columns import column_specs
from trackdeg.io.formats import (
    HEAD_BYTES,
    csv_chunks,
    file_rows,
    is_parquet,
    parquet_chunks,
    preflight_csv,
    record_lines,
)
from trackdeg.io.problems import ProblemLog
from trackdeg.io.schemas import SCHEMA_VERSION
from trackdeg.io.schemas import load_schema as load_schema  # re-exported
from trackdeg.io.schemas import row_validator as row_validator  # re-exported
from trackdeg.io.schemas import schemas_dir as schemas_dir  # re-exported
from trackdeg.io.validation import ROWS_LISTED, check_columns, format_value, report_rows, validate_frame
from trackdeg.network.types import DEFAULT_RAIL_PROFILE as DEFAULT_RAIL_PROFILE  # re-exported
from trackdeg.network.types import DIRECTIONS as DIRECTIONS  # re-exported
from trackdeg.network.types import TrackOperations, TrackProfile, TrafficClass

# The names marked "re-exported" keep the old path ``trackdeg.ingest`` (deprecated) working; new
# code imports them from where they live (trackdeg.core.params, trackdeg.io.columns,
# trackdeg.io.schemas, trackdeg.network.types).

#: Rows read per chunk when streaming a profile.
DEFAULT_CHUNK_ROWS = 500_000

#: Allowed relative deviation of a sleeper step from the track's ``sleeper_spacing_m``.
SPACING_TOLERANCE = 0.25


def _bounds(name: str, column: str) -> tuple[float, float]:
    spec = column_specs(name)[column]
    lo = -np.inf if spec.minimum is None else float(spec.minimum)
    hi = np.inf if spec.maximum is None else float(spec.maximum)
    return lo, hi


# the schema's plausible ranges of the sleeper number and the chainage [m]
_SLEEPER_MIN, _SLEEPER_MAX = _bounds("profile", "sleeper")
_CHAINAGE_MIN, _CHAINAGE_MAX = _bounds("profile", "chainage_m")


def input_file_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be read as an input file (``"no such file"``, ``"is a directory,
    not a file"``, ``"is not a regular file ..."``, ``"cannot be read: permission denied"``),
    or ``None`` if it can. The readers report it as a problem of the whole file; the commands
    check their file arguments with it before anything else."""
    p = Path(path)
    try:
        info = p.stat()
    except FileNotFoundError:
        return "no such file"
    except NotADirectoryError:
        return "no such file (a part of the path is a file, not a folder)"
    except PermissionError:
        return "cannot be read: permission denied"
    except (OSError, ValueError) as err:  # a name too long, a NUL byte, a loop of links
        return f"cannot be read: {getattr(err, 'strerror', None) or err}"
    if stat.S_ISDIR(info.st_mode):
        return "is a directory, not a file"
    if not stat.S_ISREG(info.st_mode):
        return "is not a regular file (a pipe, device or socket); save the data to a file first"
    if not os.access(p, os.R_OK):
        return "cannot be read: permission denied"
    return None


def _open_problem(path: Path, log: ProblemLog) -> bool:
    """Log :func:`input_file_problem` of ``path`` as an error of the whole file; True if any."""
    problem = input_file_problem(path)
    if problem is not None:
        log.add_error(None, None, problem)
    return problem is not None


def profile_frame(profile: TrackProfile) -> pd.DataFrame:
    """The profile of one track as a DataFrame with the SI column names (``line_id, track,
    sleeper, chainage`` [m], ``ballast_stiffness`` [N/m], ``ballast_damping`` [N s/m],
    ``pad_stiffness`` [N/m], ``sleeper_mass`` [kg], ``row``)."""
    n = profile.sleeper.size
    return pd.DataFrame({
        "line_id": np.full(n, profile.line_id, dtype=object),
        "track": np.full(n, profile.track, dtype=object),
        "sleeper": profile.sleeper,
        "chainage": profile.chainage,
        "ballast_stiffness": profile.ballast_stiffness,
        "ballast_damping": profile.ballast_damping,
        "pad_stiffness": profile.pad_stiffness,
        "sleeper_mass": profile.sleeper_mass,
        "row": profile.row,
    })


# --------------------------------------------------------------------------------------
# Operations
# --------------------------------------------------------------------------------------
_DESIGN_COLUMNS = ("rail_profile", "sleeper_spacing", "pad_stiffness", "pad_damping",
                   "sleeper_mass", "direction")


def read_operations(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read and validate an operations file (CSV).

    Parameters
    ----------
    path : str or Path
        The operations CSV (columns: ``schemas/v1/operations.schema.json``).

    Returns
    -------
    data : DataFrame
        One row per traffic class, SI units: ``line_id, track, traffic, speed`` [m/s],
        ``unsprung_mass`` [kg], ``wheel_load`` [N], ``axles_per_day`` [1/day] and the design
        columns ``rail_profile, sleeper_spacing`` [m], ``pad_stiffness`` [N/m],
        ``pad_damping`` [N s/m], ``sleeper_mass`` [kg], ``direction`` (NaN/"" where not
        given), ``row`` (row in the file).
    meta : dict
        ``file``, ``schema``, ``columns`` (as in the file), ``tracks`` (dict (line_id, track) ->
        :class:`TrackOperations`) and ``warnings`` (list of Problem).

    Raises
    ------
    InputError
        With every problem of the file.
    """
    path = Path(path)
    log = ProblemLog(str(path))
    if _open_problem(path, log):
        raise InputError.from_logs(log)
    with path.open("rb") as buffer:
        data, meta, log = parse_operations(buffer, str(path))
    if not log.ok:
        raise InputError.from_logs(log)
    return data, meta


def parse_operations(buffer: IO[bytes], name: str) -> tuple[pd.DataFrame, dict[str, Any], ProblemLog]:
    """Parse and validate an operations buffer (CSV bytes); nothing is raised.

    Parameters
    ----------
    buffer : binary file
        The operations CSV, at position 0.
    name : str
        The file's name as the problems should show it.

    Returns
    -------
    data, meta
        As :func:`read_operations`.
    log : ProblemLog
        Every problem found; ``data`` and ``meta["tracks"]`` are only valid if ``log.ok``.
    """
    log = ProblemLog(name)
    specs = column_specs("operations")
    meta: dict[str, Any] = {"file": name, "schema": f"operations/{SCHEMA_VERSION}",
                            "columns": [], "tracks": {}, "warnings": log.warnings}
    empty = pd.DataFrame(columns=[*OPERATIONS_VARIABLE_MAP.values(), "row"])
    columns = preflight_csv(buffer.read(HEAD_BYTES), log)
    buffer.seek(0)
    if columns is None:
        return empty, meta, log
    meta["columns"] = columns
    if not check_columns(columns, specs, log):
        return empty, meta, log
    text_cols = [c for c, s in specs.items() if s.kind == "text"]
    lines = record_lines(buffer)
    chunks = list(csv_chunks(buffer, columns, text_cols, 1_000_000, log, lines))
    if not log.ok:
        return empty, meta, log
    frame = pd.concat(chunks) if chunks else pd.DataFrame(columns=columns)
    frame = frame.dropna(how="all")  # blank lines
    if frame.empty:
        log.add_error(None, None, "the file has a header but no data rows")
        return empty, meta, log
    rows = file_rows(lines, frame.index.to_numpy(dtype=np.int64))
    data = validate_frame(frame, specs, rows, log)
    data = data[["line_id", "track", "traffic", *[s.si_name for c, s in specs.items()
                 if c not in ("line_id", "track", "traffic")], "row", "_bad"]]
    meta["tracks"] = _operations_by_track(data, log)
    return data.drop(columns="_bad").reset_index(drop=True), meta, log


def _operations_by_track(data: pd.DataFrame, log: ProblemLog) -> dict[tuple[str, str], TrackOperations]:
    """Group validated operations rows per track; check uniqueness and design agreement."""
    out: dict[tuple[str, str], TrackOperations] = {}
    col_of = {v: k for k, v in OPERATIONS_VARIABLE_MAP.items()}
    dup = data.duplicated(["line_id", "track", "traffic"], keep="first").to_numpy()
    report_rows(log, dup & ~data["_bad"].to_numpy(), data["row"].to_numpy(), "traffic",
            lambda v: f"duplicate traffic class {v!r} on this track",
            data["traffic"].to_numpy())
    for (line, trk), grp in data.groupby(["line_id", "track"], sort=False):
        if grp["_bad"].any() or not line or not trk:
            continue
        design: dict[str, Any] = {}
        for name in _DESIGN_COLUMNS:
            vals = grp[name]
            given = vals[vals.notna() & (vals.astype(str) != "")]
            uniq = pd.unique(given)
            if len(uniq) > 1:
                log.add_error(int(grp["row"].iloc[0]), col_of[name],
                          f"per-track design value differs between the rows of track "
                          f"{trk!r} of line {line!r}: {', '.join(map(str, uniq))}; give one value")
            elif len(uniq) == 1:
                design[name] = uniq[0]
        traffic = tuple(
            TrafficClass(str(r.traffic), float(r.speed), float(r.unsprung_mass),
                         float(r.wheel_load), float(r.axles_per_day))
            for r in grp.itertuples(index=False)
        )
        kwargs: dict[str, Any] = {k: float(v) for k, v in design.items()
                                  if k not in ("rail_profile", "direction")}
        if "rail_profile" in design:
            kwargs["rail"] = rail_profile(str(design["rail_profile"]))
        if "direction" in design:
            kwargs["direction"] = str(design["direction"])
        out[(str(line), str(trk))] = TrackOperations(str(line), str(trk), traffic,
                                                     row=int(grp["row"].iloc[0]), **kwargs)
    return out


# --------------------------------------------------------------------------------------
# Profile
# --------------------------------------------------------------------------------------
def read_profile(path: str | Path,
                 operations: dict[tuple[str, str], TrackOperations] | None = None,
                 *, chunk_rows: int = DEFAULT_CHUNK_ROWS) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read and validate a whole support-stiffness profile (CSV or Parquet).

    Parameters
    ----------
    path : str or Path
        Profile file; Parquet if the suffix is ``.parquet``/``.pq`` (or the bytes say so).
    operations : dict, optional
        ``meta["tracks"]`` of :func:`read_operations`: enables the checks across files
        (every track has operations rows; sleeper spacing within 25 % of
        ``sleeper_spacing_m``, else of 0.6 m).
    chunk_rows : int
        Rows read at a time.

    Returns
    -------
    data : DataFrame
        SI units, sorted by track then sleeper: ``line_id, track, sleeper, chainage`` [m],
        ``ballast_stiffness`` [N/m], ``ballast_damping`` [N s/m], ``pad_stiffness`` [N/m],
        ``sleeper_mass`` [kg] (NaN where not given), ``row`` (row in the file).
    meta : dict
        ``file``, ``schema``, ``columns``, ``n_rows``, ``tracks`` (list of (line_id, track)),
        ``warnings``.

    Raises
    ------
    InputError
        With every problem of the file. For files too big for memory use :func:`iter_profile`.
    """
    log = ProblemLog(str(path))
    meta: dict[str, Any] = {}
    tracks = list(iter_profile(path, operations, log=log, chunk_rows=chunk_rows, meta=meta))
    if not log.ok:
        raise InputError.from_logs(log)
    frames = [profile_frame(t) for t in tracks]
    data = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    meta["tracks"] = [t.key for t in tracks]
    return data, meta


def iter_profile(path: str | Path,
                 operations: dict[tuple[str, str], TrackOperations] | None = None,
                 *, log: ProblemLog | None = None, chunk_rows: int = DEFAULT_CHUNK_ROWS,
                 meta: dict[str, Any] | None = None) -> Iterator[TrackProfile]:
    """Stream a profile file track by track.

    Yields one :class:`TrackProfile` per (line_id, track) that has no error; every problem
    (also of the tracks not yielded) goes to ``log``. **The caller must check** ``log.ok``
    after the last track and discard all results if it is false (:func:`read_profile` and
    :func:`trackdeg.pipeline.mapping.map_network` do). Peak memory: one chunk plus one track.
    """
    path = Path(path)
    log = log if log is not None else ProblemLog(str(path))
    meta = meta if meta is not None else {}
    meta.update({"file": str(path), "schema": f"profile/{SCHEMA_VERSION}", "columns": [],
                 "n_rows": 0, "warnings": log.warnings})
    if _open_problem(path, log):
        return
    with path.open("rb") as buffer:
        yield from _parse_profile(buffer, str(path), log, operations, chunk_rows, meta,
                                  parquet=is_parquet(path, buffer.read(4)))


def _parse_profile(buffer: IO[bytes], name: str, log: ProblemLog,
                   operations: dict[tuple[str, str], TrackOperations] | None,
                   chunk_rows: int, meta: dict[str, Any], *, parquet: bool) -> Iterator[TrackProfile]:
    specs = column_specs("profile")
    buffer.seek(0)
    lines = None
    if parquet:
        chunks, columns = parquet_chunks(buffer, chunk_rows, log)
    else:
        columns = preflight_csv(buffer.read(HEAD_BYTES), log)
        buffer.seek(0)
        if columns is not None:
            lines = record_lines(buffer)
        chunks = iter(()) if columns is None else csv_chunks(
            buffer, columns, [c for c, s in specs.items() if s.kind == "text"], chunk_rows, log, lines)
    if columns is None:
        return
    meta["columns"] = columns
    if not check_columns(columns, specs, log):
        return
    assembler = _TrackAssembler(log)
    start = 0
    for chunk in chunks:
        rows = file_rows(lines, np.arange(start, start + len(chunk), dtype=np.int64))
        start += len(chunk)
        blank = chunk.isna().all(axis=1).to_numpy()
        chunk = chunk[~blank] if blank.any() else chunk  # blank lines carry no data
        rows = rows[~blank]
        if not len(chunk):
            continue
        data = validate_frame(chunk, specs, rows, log)
        for key, frame in assembler.feed(data):
            track = _check_track(key, frame, log, operations)
            if track is not None:
                yield track
    for key, frame in assembler.finish():
        track = _check_track(key, frame, log, operations)
        if track is not None:
            yield track
    meta["n_rows"] = start
    if start == 0 and log.ok:
        log.add_error(None, None, "the file has a header but no data rows")
    if operations is not None and log.ok:
        for key in sorted(set(operations) - assembler.seen_keys):
            log.add_warning(None, None, f"track {key[1]!r} of line {key[0]!r} has operations rows "
                                 "but no profile rows")


class _TrackAssembler:
    """Cuts a stream of validated chunks into contiguous (line_id, track) blocks."""

    def __init__(self, log: ProblemLog) -> None:
        self.log = log
        self.key: tuple[str, str] | None = None
        self.parts: list[pd.DataFrame] = []
        self.seen: dict[tuple[str, str], tuple[int, int]] = {}
        self.reported: set[tuple[str, str]] = set()

    @property
    def seen_keys(self) -> set[tuple[str, str]]:
        return set(self.seen)

    def feed(self, data: pd.DataFrame) -> Iterator[tuple[tuple[str, str], pd.DataFrame]]:
        line = data["line_id"].to_numpy(dtype=object)
        trk = data["track"].to_numpy(dtype=object)
        change = np.flatnonzero((line[1:] != line[:-1]) | (trk[1:] != trk[:-1])) + 1
        edges = [0, *change.tolist(), len(data)]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            key = (str(line[a]), str(trk[a]))
            block = data.iloc[a:b]
            if key != self.key:
                yield from self._close()
                if key in self.seen:
                    self._not_contiguous(key, block)
                    continue
                self.key = key
            self.parts.append(block)

    def finish(self) -> Iterator[tuple[tuple[str, str], pd.DataFrame]]:
        yield from self._close()

    def _close(self) -> Iterator[tuple[tuple[str, str], pd.DataFrame]]:
        if self.key is None or not self.parts:
            self.key = None
            return
        frame = pd.concat(self.parts, ignore_index=True) if len(self.parts) > 1 else self.parts[0]
        key, self.key, self.parts = self.key, None, []
        self.seen[key] = (int(frame["row"].iloc[0]), int(frame["row"].iloc[-1]))
        if key[0] and key[1]:  # rows without line/track are already errors
            yield key, frame

    def _not_contiguous(self, key: tuple[str, str], block: pd.DataFrame) -> None:
        if not (key[0] and key[1]):
            return
        first, last = self.seen[key]
        row = int(block["row"].iloc[0])
        if key in self.reported:
            self.log.add_error(row, "track", "(rows of a non-contiguous track, see above)",
                           count=1)
            return
        self.reported.add(key)
        self.log.add_error(row, "track", f"the rows of track {key[1]!r} of line {key[0]!r} are not "
                                     f"contiguous (rows {first}-{last}, again from row {row}); "
                                     "sort the file by line_id, track, sleeper")


def _log_listed(log: ProblemLog, indices: np.ndarray, column: str,
                problem: Callable[[int], tuple[int, str]], further: str) -> None:
    """Log the error ``problem(i) -> (row, message)`` for the first :data:`ROWS_LISTED` of
    ``indices``, then one entry ``further`` counting the rest."""
    for i in indices[:ROWS_LISTED]:
        row, message = problem(int(i))
        log.add_error(row, column, message)
    if indices.size > ROWS_LISTED:
        log.add_error(None, column, further, count=int(indices.size) - ROWS_LISTED)


def _check_track(key: tuple[str, str], frame: pd.DataFrame, log: ProblemLog,
                 operations: dict[tuple[str, str], TrackOperations] | None) -> TrackProfile | None:
    """Checks across the rows of one track; the TrackProfile if the track has no error."""
    line, trk = key
    errors_before = log.error_count
    bad_rows = bool(frame["_bad"].any())
    rows_all = frame["row"].to_numpy()
    spacing = TABLE1["sleeper_spacing"].nominal
    spacing_src = "the Table 1 nominal"
    if operations is not None:
        ops = operations.get(key)
        if ops is None:
            log.add_error(int(rows_all[0]), "track",
                      f"track {trk!r} of line {line!r} has no rows in the operations file; "
                      "add its traffic classes")
        else:
            spacing = ops.sleeper_spacing
            spacing_src = "the track's sleeper_spacing_m"
    sleeper = frame["sleeper"].to_numpy()
    # rows whose sleeper number is an error already (not a number, not whole, out of range) take
    # no part in the checks across rows: no second, misleading message about them
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(sleeper) & (sleeper == np.round(sleeper))
        valid &= (sleeper >= _SLEEPER_MIN) & (sleeper <= _SLEEPER_MAX)
    if not valid.all():
        frame = frame[valid]
        sleeper = sleeper[valid]
    order = np.argsort(sleeper, kind="stable")
    frame = frame.iloc[order]
    s = sleeper[order].astype(np.int64)
    rows = frame["row"].to_numpy()
    dup = np.flatnonzero(s[1:] == s[:-1]) + 1
    _log_listed(log, dup, "sleeper", lambda i: (
        int(rows[i]), f"duplicate sleeper {s[i]} on track {trk!r} of line {line!r} (also on row {rows[i - 1]})"),
        "(further duplicate sleepers)")
    if dup.size:
        keep = np.ones(s.size, dtype=bool)
        keep[dup] = False
        frame, s, rows = frame[keep], s[keep], rows[keep]
    ds = np.diff(s)
    for i in np.flatnonzero(ds > 1)[:ROWS_LISTED]:
        log.add_warning(int(rows[i + 1]), "sleeper",
                 f"gap in sleeper numbering on track {trk!r} of line {line!r}: sleepers "
                 f"{s[i] + 1}-{s[i + 1] - 1} missing ({ds[i] - 1} sleepers, between rows "
                 f"{rows[i]} and {rows[i + 1]}); the gap is not bridged: no section spans it")
    chain = frame["chainage"].to_numpy()
    with np.errstate(invalid="ignore"):
        usable = np.isfinite(chain) & (chain >= _CHAINAGE_MIN) & (chain <= _CHAINAGE_MAX)
    dch = np.diff(np.where(usable, chain, 0.0))
    ok = usable[:-1] & usable[1:]
    with np.errstate(invalid="ignore", over="ignore"):
        not_inc = ok & (dch <= 0)
        step = dch / np.maximum(ds, 1)
        off = ok & ~not_inc & (np.abs(step - spacing) > SPACING_TOLERANCE * spacing)
    _log_listed(log, np.flatnonzero(not_inc), "chainage_m", lambda i: (
        int(rows[i + 1]), f"chainage not increasing with sleeper: sleeper {s[i + 1]} at "
                          f"{format_value(chain[i + 1])} m follows sleeper {s[i]} at "
                          f"{format_value(chain[i])} m (row {rows[i]})"),
        "(further non-increasing chainages)")
    _log_listed(log, np.flatnonzero(off), "chainage_m", lambda i: (
        int(rows[i + 1]), f"sleeper spacing {format_value(step[i])} m between sleepers {s[i]} and "
                          f"{s[i + 1]} is off {spacing_src} {format_value(spacing)} m by more than "
                          f"{SPACING_TOLERANCE:.0%}"),
        "(further spacing errors)")
    if bad_rows or log.error_count > errors_before:
        return None
    return TrackProfile(
        line_id=line, track=trk, sleeper=s, chainage=chain,
        ballast_stiffness=frame["ballast_stiffness"].to_numpy(dtype=float),
        ballast_damping=frame["ballast_damping"].to_numpy(dtype=float),
        pad_stiffness=frame["pad_stiffness"].to_numpy(dtype=float),
        sleeper_mass=frame["sleeper_mass"].to_numpy(dtype=float),
        row=rows.astype(np.int64),
    )


def problems_of(*logs: ProblemLog) -> list[Problem]:
    """All stored errors then warnings of ``logs``."""
    return [p for log in logs for p in (*log.errors, *log.warnings)]
