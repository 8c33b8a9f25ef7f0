"""Reading and validating measured support-stiffness profiles and operations files.

The input contract (``docs/INPUT.md``) is held as versioned JSON Schemas in
``schemas/v1/profile.schema.json`` and ``schemas/v1/operations.schema.json``: column names,
types, units, bounds and the SI name and factor of every column come from there. Rows are
checked column-wise with numpy (a JSON-Schema validator per row would be ~1000x slower for
10 M rows); :func:`row_validator` gives the per-row jsonschema validator for tests.

Layout as in ``pvlib.iotools``: ``read_x(path)`` opens the file and hands a buffer to
``_parse_x(buffer, name)``; both return ``(data, meta)``. The data are in **SI units** with
the names of :data:`PROFILE_VARIABLE_MAP` / :data:`OPERATIONS_VARIABLE_MAP` (MN/m -> N/m,
kNs/m -> N s/m, km/h -> m/s, kN -> N, converted here, once); ``row`` keeps the row number of
each record as numbered in the file (header = row 1, first data row = row 2).

Every problem is collected (file, row, column) and raised at the end as one
:class:`~trackdeg.io.problems.InputError`; warnings (suspect but usable values) are
returned in ``meta["warnings"]``, never raised.

Big profiles are streamed: :func:`iter_profile` reads ``chunk_rows`` rows at a time and yields
one validated :class:`TrackProfile` per (line_id, track); peak memory is one chunk plus the
longest track, not the file.
"""

from __future__ import annotations

import difflib
import io
import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from trackdeg.core.params import NOMINAL_SUPPORT, TABLE1, Rail, Support, Wheel, rail_profile
from trackdeg.io.problems import InputError, Problem, ProblemLog
from trackdeg.io.schemas import SCHEMA_VERSION, load_schema
from trackdeg.io.schemas import row_validator as row_validator  # re-exported
from trackdeg.io.schemas import schemas_dir as schemas_dir  # re-exported

#: Rows read per chunk when streaming a profile.
DEFAULT_CHUNK_ROWS = 500_000

#: Allowed relative deviation of a sleeper step from the track's ``sleeper_spacing_m``.
SPACING_TOLERANCE = 0.25

#: Ballast damping per unit ballast stiffness of Table 1 in [1]: c_b / k_b = 55 kNs/m / 50 MN/m
#: [s]; the constant-ratio damping model (§3.4 in [1]) used where no damping was measured.
BALLAST_DAMPING_RATIO = TABLE1["ballast_damping"].nominal / TABLE1["ballast_stiffness"].nominal

#: The rail profile used where the operations file gives none (Table 1 nominal in [1]).
DEFAULT_RAIL_PROFILE = "54E1"
DIRECTIONS = ("up", "down", "both")

# The parquet/CSV suffixes understood by read_profile.
_PARQUET_SUFFIXES = (".parquet", ".pq")
_DELIMITERS = {";": "semicolon", "\t": "tab", "|": "pipe"}


@dataclass(frozen=True)
class ColumnSpec:
    """One column of the contract, read from the schema.

    ``kind`` is ``text``, ``integer`` or ``number``; bounds are in file units; values are
    multiplied by ``si_factor`` to give ``si_name`` in SI units.
    """

    name: str
    kind: str
    required: bool
    nullable: bool
    si_name: str
    si_factor: float = 1.0
    unit: str = ""
    exclusive_minimum: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_maximum: float | None = None
    warn_minimum: float | None = None
    warn_maximum: float | None = None
    enum: tuple[str, ...] = ()


def column_specs(name: str, version: str = SCHEMA_VERSION) -> dict[str, ColumnSpec]:
    """The columns of schema ``name`` as :class:`ColumnSpec`, in contract order."""
    schema = load_schema(name, version)
    required = set(schema["required"])
    specs: dict[str, ColumnSpec] = {}
    for col, prop in schema["properties"].items():
        types = prop["type"] if isinstance(prop["type"], list) else [prop["type"]]
        kind = "text" if "string" in types else ("integer" if "integer" in types else "number")
        specs[col] = ColumnSpec(
            name=col,
            kind=kind,
            required=col in required,
            nullable="null" in types,
            si_name=prop.get("x-si-name", col),
            si_factor=float(prop.get("x-si-factor", 1.0)),
            unit=prop.get("x-unit", ""),
            exclusive_minimum=prop.get("exclusiveMinimum"),
            minimum=prop.get("minimum"),
            maximum=prop.get("maximum"),
            exclusive_maximum=prop.get("exclusiveMaximum"),
            warn_minimum=prop.get("x-warn-minimum"),
            warn_maximum=prop.get("x-warn-maximum"),
            enum=tuple(v for v in prop.get("enum", ()) if v is not None),
        )
    return specs


#: File column -> SI column of the profile (pvlib ``VARIABLE_MAP`` style).
PROFILE_VARIABLE_MAP: dict[str, str] = {c: s.si_name for c, s in column_specs("profile").items()}
#: File column -> SI column of the operations file.
OPERATIONS_VARIABLE_MAP: dict[str, str] = {
    c: s.si_name for c, s in column_specs("operations").items()
}


# --------------------------------------------------------------------------------------
# Data objects
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrafficClass:
    """One traffic class on a track (SI units).

    Attributes
    ----------
    name : str
    speed : float
        [m/s].
    unsprung_mass : float
        m_w [kg].
    wheel_load : float
        Static wheel load Q [N].
    axles_per_day : float
        [1/day].
    """

    name: str
    speed: float
    unsprung_mass: float
    wheel_load: float
    axles_per_day: float

    @property
    def wheel(self) -> Wheel:
        """The :class:`~trackdeg.core.params.Wheel` of this class."""
        return Wheel(unsprung_mass=self.unsprung_mass, static_load=self.wheel_load)


@dataclass(frozen=True)
class TrackOperations:
    """Traffic and design of one track from the operations file (SI units); missing design
    values are Table 1 nominal values of [1].

    Attributes
    ----------
    line_id, track : str
    traffic : tuple of TrafficClass
    rail : Rail
    sleeper_spacing : float
        l_s [m].
    pad_stiffness : float
        k_p [N/m].
    pad_damping : float
        c_p [N s/m].
    sleeper_mass : float
        M_s [kg].
    direction : {"up", "down", "both"}
    row : int
        Row of the track's first record in the operations file.
    """

    line_id: str
    track: str
    traffic: tuple[TrafficClass, ...]
    rail: Rail = field(default_factory=lambda: rail_profile(DEFAULT_RAIL_PROFILE))
    sleeper_spacing: float = TABLE1["sleeper_spacing"].nominal
    pad_stiffness: float = NOMINAL_SUPPORT.pad_stiffness
    pad_damping: float = NOMINAL_SUPPORT.pad_damping
    sleeper_mass: float = NOMINAL_SUPPORT.sleeper_mass
    direction: str = "both"
    row: int = 2

    def fastest(self) -> TrafficClass:
        """The traffic class with the highest speed (the longest downstream wake)."""
        return max(self.traffic, key=lambda t: t.speed)

    def support(self, ballast_stiffness: float, ballast_damping: float | None = None) -> Support:
        """The track's design support on ballast stiffness ``ballast_stiffness`` [N/m];
        ballast damping [N s/m] by the constant-ratio model unless given."""
        if ballast_damping is None or not math.isfinite(ballast_damping):
            ballast_damping = ballast_stiffness * BALLAST_DAMPING_RATIO
        return Support(self.pad_stiffness, self.pad_damping, self.sleeper_mass,
                       ballast_stiffness, ballast_damping)


@dataclass(frozen=True, eq=False)
class TrackProfile:
    """The validated profile of one track, sorted by sleeper, in SI units.

    Optional per-sleeper arrays are NaN where the file gives no value.

    Attributes
    ----------
    line_id, track : str
    sleeper : ndarray of int64
        Sleeper numbers as in the file, strictly increasing (gaps possible).
    chainage : ndarray
        [m].
    ballast_stiffness : ndarray
        k_b [N/m] (the file's ``support_stiffness_MN_per_m``).
    ballast_damping : ndarray
        c_b [N s/m] or NaN.
    pad_stiffness : ndarray
        k_p [N/m] or NaN.
    sleeper_mass : ndarray
        M_s [kg] or NaN.
    row : ndarray of int64
        Row of each sleeper in the file (header = row 1).
    """

    line_id: str
    track: str
    sleeper: np.ndarray
    chainage: np.ndarray
    ballast_stiffness: np.ndarray
    ballast_damping: np.ndarray
    pad_stiffness: np.ndarray
    sleeper_mass: np.ndarray
    row: np.ndarray

    @property
    def key(self) -> tuple[str, str]:
        """(line_id, track)."""
        return (self.line_id, self.track)

    @property
    def n_sleepers(self) -> int:
        """Number of sleepers [-]."""
        return int(self.sleeper.size)

    @property
    def length(self) -> float:
        """Chainage span from the first to the last sleeper [m]."""
        return float(self.chainage[-1] - self.chainage[0]) if self.sleeper.size else 0.0

    def segments(self) -> list[slice]:
        """Index ranges of consecutively numbered sleepers (split at numbering gaps)."""
        breaks = np.flatnonzero(np.diff(self.sleeper) != 1) + 1
        edges = [0, *breaks.tolist(), self.sleeper.size]
        return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]

    def to_frame(self) -> pd.DataFrame:
        """The profile as a DataFrame with the SI column names."""
        n = self.sleeper.size
        return pd.DataFrame({
            "line_id": np.full(n, self.line_id, dtype=object),
            "track": np.full(n, self.track, dtype=object),
            "sleeper": self.sleeper,
            "chainage": self.chainage,
            "ballast_stiffness": self.ballast_stiffness,
            "ballast_damping": self.ballast_damping,
            "pad_stiffness": self.pad_stiffness,
            "sleeper_mass": self.sleeper_mass,
            "row": self.row,
        })


# --------------------------------------------------------------------------------------
# Generic checks
# --------------------------------------------------------------------------------------
def _fmt(value: float) -> str:
    text = f"{value:.6g}"
    return f"{value:.0f}" if "e+" in text else text  # 50000000, not 5e+07


def _stiffness_hint(value: float) -> str:
    """Why a support stiffness [MN/m] outside 1-2000 MN/m may be in the wrong unit."""
    if 1e6 <= value <= 2e9:
        return f"; it looks like N/m: {_fmt(value)} N/m = {_fmt(value / 1e6)} MN/m"
    if 1e3 <= value < 1e6:
        return f"; it looks like kN/m: {_fmt(value)} kN/m = {_fmt(value / 1e3)} MN/m"
    if 1e-3 <= value < 1.0:
        return f"; it looks like GN/m: {_fmt(value)} GN/m = {_fmt(value * 1e3)} MN/m"
    return ""


def _report(log: ProblemLog, mask: np.ndarray, rows: np.ndarray, column: str,
            message: Any, values: Any = None, *, warning: bool = False) -> None:
    """Log ``message`` (str, or callable of a value) on every row where ``mask`` is true."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return
    add = log.add_warning if warning else log.add_error
    shown = idx[:200]
    for i in shown:
        text = message(values[i]) if callable(message) else message
        add(int(rows[i]), column, text)
    if idx.size > shown.size:
        add(int(rows[idx[shown.size]]), column,
            f"(the same problem on {idx.size - shown.size} further rows)",
            count=idx.size - shown.size)


def _suggest(name: str, candidates: Iterable[str]) -> str:
    candidates = list(candidates)
    lower = {c.lower(): c for c in candidates}
    if name.lower() in lower:
        return lower[name.lower()]
    match = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    if not match:
        match = difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.6)
        match = [lower[m] for m in match]
    return match[0] if match else ""


def _check_columns(columns: list[str], specs: dict[str, ColumnSpec], log: ProblemLog) -> bool:
    """Missing/misspelled/duplicate/unknown columns. True if all required columns are there."""
    present = [c.strip() for c in columns]
    ok = True
    for c in {c for c in present if present.count(c) > 1}:
        log.add_error(1, c, f"column {c!r} appears {present.count(c)} times in the header")
        ok = False
    unknown = [c for c in present if c not in specs]
    for col, spec in specs.items():
        if col in present or not spec.required:
            continue
        ok = False
        guess = _suggest(col, unknown)
        hint = f"; did you mean {guess!r} (rename it to {col!r})?" if guess else ""
        log.add_error(1, col, f"required column {col!r} is missing{hint}")
    for c in unknown:
        guess = _suggest(c, specs)
        if guess and specs[guess].required and guess not in present:
            continue  # already reported as the misspelling of a required column
        hint = f" (did you mean {guess!r}?)" if guess and guess not in present else ""
        log.add_warning(1, c, f"unknown column {c!r} ignored{hint}")
    return ok


def _numeric(raw: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """(float values, unparseable mask) of a column however pandas typed it."""
    if pd.api.types.is_bool_dtype(raw.dtype):
        return raw.to_numpy(dtype=float), np.zeros(len(raw), dtype=bool)
    if pd.api.types.is_numeric_dtype(raw.dtype):
        return raw.to_numpy(dtype=float, na_value=np.nan), np.zeros(len(raw), dtype=bool)
    text = raw.astype("string").str.strip()
    num = pd.to_numeric(text, errors="coerce")
    values = num.to_numpy(dtype=float, na_value=np.nan)
    blank = text.isna() | (text == "")
    bad = (~blank.to_numpy(dtype=bool)) & np.isnan(values)
    # "nan"/"inf" spelled out parse as NaN/inf: not a type error, caught as non-finite
    return values, bad


def _check_column(raw: pd.Series, spec: ColumnSpec, rows: np.ndarray, log: ProblemLog,
                  bad_rows: np.ndarray) -> np.ndarray:
    """Validate one column; mark rows with errors in ``bad_rows``; return the values
    (text: object array of str; numbers: float in FILE units)."""
    col = spec.name
    if spec.kind == "text":
        text = raw.astype("string").str.strip()
        missing = (text.isna() | (text == "")).to_numpy(dtype=bool)
        values = text.fillna("").to_numpy(dtype=object)
        if spec.nullable:
            missing_err = np.zeros(len(raw), dtype=bool)
        else:
            missing_err = missing
            _report(log, missing_err, rows, col, "missing value (empty cell)")
        bad = missing_err.copy()
        if spec.enum:
            unknown = ~missing & ~np.isin(values, spec.enum)
            valid = ", ".join(spec.enum)

            def msg(v: str, valid: str = valid) -> str:
                guess = _suggest(v, spec.enum)
                hint = f" (did you mean {guess!r}?)" if guess else ""
                return f"unknown value {v!r}; valid: {valid}{hint}"

            _report(log, unknown, rows, col, msg, values)
            bad |= unknown
        bad_rows |= bad
        return values

    values, unparsed = _numeric(raw)
    what = "an integer" if spec.kind == "integer" else "a number"
    raw_values = raw.to_numpy()
    _report(log, unparsed, rows, col, lambda v: f"wrong type: {v!r} is not {what}", raw_values)
    nan = np.isnan(values) & ~unparsed
    if not spec.nullable:
        _report(log, nan, rows, col, "missing value (empty or NaN)")
    inf = np.isinf(values)
    _report(log, inf, rows, col, lambda v: f"value {v} is not finite", values)
    bad = unparsed | inf | (nan if not spec.nullable else False)
    finite = np.isfinite(values)
    if spec.kind == "integer":
        frac = finite & (values != np.round(values))
        _report(log, frac, rows, col, lambda v: f"wrong type: {_fmt(v)} is not an integer", values)
        bad |= frac
    unit = f" {spec.unit}" if spec.unit and spec.unit != "1/day" else ""
    with np.errstate(invalid="ignore"):
        if spec.exclusive_minimum is not None:
            low = finite & (values <= spec.exclusive_minimum)
            label = "non-positive" if spec.exclusive_minimum == 0 else "too small"
            _report(log, low, rows, col,
                    lambda v: f"{label} value {_fmt(v)}{unit}: must be > "
                              f"{_fmt(spec.exclusive_minimum)}{unit}", values)  # type: ignore[arg-type]
            bad |= low
        else:
            low = np.zeros(len(values), dtype=bool)
        if spec.exclusive_maximum is not None:
            high = finite & (values >= spec.exclusive_maximum)
            _report(log, high, rows, col,
                    lambda v: f"value {_fmt(v)}{unit} out of range: must be < "
                              f"{_fmt(spec.exclusive_maximum)}{unit}", values)  # type: ignore[arg-type]
            bad |= high
        lo = spec.minimum if spec.minimum is not None else -np.inf
        hi = spec.maximum if spec.maximum is not None else np.inf
        implausible = finite & ~low & ((values < lo) | (values > hi))
        is_stiffness = spec.unit == "MN/m"

        def implausible_msg(v: float) -> str:
            hint = _stiffness_hint(v) if is_stiffness else ""
            if spec.minimum is not None and spec.maximum is not None:
                rng = f"outside {_fmt(lo)}-{_fmt(hi)}{unit}"
            elif spec.minimum is not None:
                rng = f"below {_fmt(lo)}{unit}"
            else:
                rng = f"above {_fmt(hi)}{unit}"
            return f"implausible value {_fmt(v)}{unit}: {rng}{hint}"

        _report(log, implausible, rows, col, implausible_msg, values)
        bad |= implausible
        ok = finite & ~bad
        if spec.warn_minimum is not None:
            _report(log, ok & (values < spec.warn_minimum), rows, col,
                    lambda v: f"suspect value {_fmt(v)}{unit}: below {_fmt(spec.warn_minimum)}"  # type: ignore[arg-type]
                              f"{unit} (used as given)", values, warning=True)
        if spec.warn_maximum is not None:
            _report(log, ok & (values > spec.warn_maximum), rows, col,
                    lambda v: f"suspect value {_fmt(v)}{unit}: above {_fmt(spec.warn_maximum)}"  # type: ignore[arg-type]
                              f"{unit} (used as given)", values, warning=True)
    bad_rows |= bad
    return values


def _validate_frame(frame: pd.DataFrame, specs: dict[str, ColumnSpec], rows: np.ndarray,
                    log: ProblemLog) -> pd.DataFrame:
    """Check every contract column of ``frame`` and return it in SI units (``si_name``
    columns, plus ``row`` and ``_bad``, True on rows with an error)."""
    bad = np.zeros(len(frame), dtype=bool)
    out: dict[str, Any] = {}
    for col, spec in specs.items():
        if col not in frame.columns:
            if spec.kind == "text":
                out[spec.si_name] = np.full(len(frame), "", dtype=object)
            else:
                out[spec.si_name] = np.full(len(frame), np.nan)
            continue
        values = _check_column(frame[col], spec, rows, log, bad)
        if spec.kind == "text":
            out[spec.si_name] = values
        else:
            # unit conversion to SI, once, here: value_SI = value_file * x-si-factor
            # (MN/m -> N/m: 1e6; kNs/m -> N s/m: 1e3; km/h -> m/s: 1/3.6; kN -> N: 1e3)
            out[spec.si_name] = values * spec.si_factor if spec.si_factor != 1.0 else values
    out["row"] = rows
    out["_bad"] = bad
    return pd.DataFrame(out)


# --------------------------------------------------------------------------------------
# File pre-flight: encoding, delimiter, empty file
# --------------------------------------------------------------------------------------
def _preflight_csv(head: bytes, log: ProblemLog) -> list[str] | None:
    """Check the first bytes of a CSV file; return the header's column names or None."""
    if not head:
        log.add_error(None, None, "the file is empty (0 bytes); expected a header on line 1")
        return None
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        log.add_error(None, None, "wrong file encoding: the file is UTF-16; save it as UTF-8 CSV")
        return None
    first = head.split(b"\n", 1)[0]
    try:
        header = first.decode("utf-8-sig").rstrip("\r")
    except UnicodeDecodeError as err:
        log.add_error(1, None, f"wrong file encoding: the header is not valid UTF-8 (byte "
                           f"0x{first[err.start]:02x}); re-export the file as UTF-8")
        return None
    if not header.strip():
        log.add_error(1, None, "line 1 is empty; the header must be on line 1")
        return None
    if "," not in header:
        for delim, name in _DELIMITERS.items():
            if delim in header:
                log.add_error(1, None, f"wrong delimiter: the header is {name}-separated "
                                   f"({delim!r}); the contract requires comma-separated values")
                return None
    return [c.strip().strip('"') for c in header.split(",")]


def _locate_bad_utf8(buffer: IO[bytes], log: ProblemLog, limit: int = 50) -> None:
    """Log every line of ``buffer`` that is not valid UTF-8 (up to ``limit``, counting all)."""
    buffer.seek(0)
    for lineno, line in enumerate(buffer, start=1):
        try:
            line.decode("utf-8")
        except UnicodeDecodeError as err:
            if log.error_count < limit:
                log.add_error(lineno, None, f"wrong file encoding: byte 0x{line[err.start]:02x} is "
                                        "not valid UTF-8 (Latin-1/Windows-1252?); re-export as UTF-8")
            else:
                log.error_count += 1


_FIELDS_RE = re.compile(r"Expected (\d+) fields in line (\d+), saw (\d+)")


def _parser_error(err: Exception, log: ProblemLog) -> None:
    m = _FIELDS_RE.search(str(err))
    if m:
        log.add_error(int(m.group(2)), None, f"{m.group(3)} fields where the header has "
                                         f"{m.group(1)}: a stray comma (decimal comma?) or a "
                                         "wrong delimiter")
    else:
        log.add_error(None, None, f"the file cannot be parsed as CSV: {err}")


def _csv_chunks(buffer: IO[bytes], columns: list[str], text_columns: Iterable[str],
                chunk_rows: int, log: ProblemLog) -> Iterator[pd.DataFrame]:
    """Chunks of a comma-separated UTF-8 buffer; parse problems go to ``log``."""
    dtype = {c: "string" for c in text_columns if c in columns}
    text = io.TextIOWrapper(buffer, encoding="utf-8-sig", newline="")
    try:
        with pd.read_csv(text, chunksize=chunk_rows, dtype=dtype, skip_blank_lines=False,
                         low_memory=False, skipinitialspace=True) as reader:
            for chunk in reader:
                chunk.columns = [str(c).strip() for c in chunk.columns]  # " sleeper" = "sleeper"
                yield chunk
    except UnicodeDecodeError:
        _locate_bad_utf8(buffer, log)
    except pd.errors.EmptyDataError:
        log.add_error(None, None, "the file is empty; expected a header on line 1")
    except pd.errors.ParserError as err:
        _parser_error(err, log)
    finally:
        text.detach()  # the caller owns (and closes) the binary buffer


def _is_parquet(path: Path, head: bytes) -> bool:
    return path.suffix.lower() in _PARQUET_SUFFIXES or head.startswith(b"PAR1")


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
    with path.open("rb") as buffer:
        data, meta, log = _parse_operations(buffer, str(path))
    if not log.ok:
        raise InputError.from_logs(log)
    return data, meta


def _parse_operations(buffer: IO[bytes], name: str) -> tuple[pd.DataFrame, dict[str, Any], ProblemLog]:
    """Parse an operations buffer; problems are in the returned log (nothing raised)."""
    log = ProblemLog(name)
    specs = column_specs("operations")
    meta: dict[str, Any] = {"file": name, "schema": f"operations/{SCHEMA_VERSION}",
                            "columns": [], "tracks": {}, "warnings": log.warnings}
    empty = pd.DataFrame(columns=[*OPERATIONS_VARIABLE_MAP.values(), "row"])
    columns = _preflight_csv(buffer.read(65536), log)
    buffer.seek(0)
    if columns is None:
        return empty, meta, log
    meta["columns"] = columns
    if not _check_columns(columns, specs, log):
        return empty, meta, log
    text_cols = [c for c, s in specs.items() if s.kind == "text"]
    chunks = list(_csv_chunks(buffer, columns, text_cols, 1_000_000, log))
    if not log.ok:
        return empty, meta, log
    frame = pd.concat(chunks) if chunks else pd.DataFrame(columns=columns)
    frame = frame.dropna(how="all")  # blank lines
    if frame.empty:
        log.add_error(None, None, "the file has a header but no data rows")
        return empty, meta, log
    rows = frame.index.to_numpy(dtype=np.int64) + 2
    data = _validate_frame(frame, specs, rows, log)
    data = data[["line_id", "track", "traffic", *[s.si_name for c, s in specs.items()
                 if c not in ("line_id", "track", "traffic")], "row", "_bad"]]
    meta["tracks"] = _operations_by_track(data, log)
    return data.drop(columns="_bad").reset_index(drop=True), meta, log


def _operations_by_track(data: pd.DataFrame, log: ProblemLog) -> dict[tuple[str, str], TrackOperations]:
    """Group validated operations rows per track; check uniqueness and design agreement."""
    out: dict[tuple[str, str], TrackOperations] = {}
    col_of = {v: k for k, v in OPERATIONS_VARIABLE_MAP.items()}
    dup = data.duplicated(["line_id", "track", "traffic"], keep="first").to_numpy()
    _report(log, dup & ~data["_bad"].to_numpy(), data["row"].to_numpy(), "traffic",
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
    frames = [t.to_frame() for t in tracks]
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
    with path.open("rb") as buffer:
        yield from _parse_profile(buffer, str(path), log, operations, chunk_rows, meta,
                                  parquet=_is_parquet(path, buffer.read(4)))


def _parse_profile(buffer: IO[bytes], name: str, log: ProblemLog,
                   operations: dict[tuple[str, str], TrackOperations] | None,
                   chunk_rows: int, meta: dict[str, Any], *, parquet: bool) -> Iterator[TrackProfile]:
    specs = column_specs("profile")
    buffer.seek(0)
    if parquet:
        chunks, columns = _parquet_chunks(buffer, chunk_rows, log)
    else:
        columns = _preflight_csv(buffer.read(65536), log)
        buffer.seek(0)
        chunks = iter(()) if columns is None else _csv_chunks(
            buffer, columns, [c for c, s in specs.items() if s.kind == "text"], chunk_rows, log)
    if columns is None:
        return
    meta["columns"] = columns
    if not _check_columns(columns, specs, log):
        return
    assembler = _TrackAssembler(log)
    start = 0
    for chunk in chunks:
        rows = np.arange(start, start + len(chunk), dtype=np.int64) + 2
        start += len(chunk)
        blank = chunk.isna().all(axis=1).to_numpy()
        chunk = chunk[~blank] if blank.any() else chunk  # blank lines carry no data
        rows = rows[~blank]
        if not len(chunk):
            continue
        data = _validate_frame(chunk, specs, rows, log)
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


def _parquet_chunks(buffer: IO[bytes], chunk_rows: int,
                    log: ProblemLog) -> tuple[Iterator[pd.DataFrame], list[str] | None]:
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(buffer)
    except Exception as err:  # pyarrow raises ArrowInvalid/OSError for non-Parquet bytes
        log.add_error(None, None, f"not a readable Parquet file: {err}")
        return iter(()), None
    columns = list(pf.schema_arrow.names)
    if pf.metadata.num_rows == 0:
        log.add_error(None, None, "the file has no data rows")
        return iter(()), None

    def gen() -> Iterator[pd.DataFrame]:
        for batch in pf.iter_batches(batch_size=chunk_rows):
            yield batch.to_pandas()

    return gen(), columns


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
    valid = np.isfinite(sleeper)
    if not valid.all():
        frame = frame[valid]
        sleeper = sleeper[valid]
    order = np.argsort(sleeper, kind="stable")
    frame = frame.iloc[order]
    s = sleeper[order].astype(np.int64)
    rows = frame["row"].to_numpy()
    dup = np.flatnonzero(s[1:] == s[:-1]) + 1
    for i in dup[:200]:
        log.add_error(int(rows[i]), "sleeper",
                  f"duplicate sleeper {s[i]} on track {trk!r} of line {line!r} "
                  f"(also on row {rows[i - 1]})")
    if dup.size > 200:
        log.add_error(None, "sleeper", "(further duplicate sleepers)", count=dup.size - 200)
    if dup.size:
        keep = np.ones(s.size, dtype=bool)
        keep[dup] = False
        frame, s, rows = frame[keep], s[keep], rows[keep]
    ds = np.diff(s)
    for i in np.flatnonzero(ds > 1)[:200]:
        log.add_warning(int(rows[i + 1]), "sleeper",
                 f"gap in sleeper numbering on track {trk!r} of line {line!r}: sleepers "
                 f"{s[i] + 1}-{s[i + 1] - 1} missing ({ds[i] - 1} sleepers, between rows "
                 f"{rows[i]} and {rows[i + 1]}); the gap is not bridged: no section spans it")
    chain = frame["chainage"].to_numpy()
    dch = np.diff(chain)
    ok = np.isfinite(dch)
    with np.errstate(invalid="ignore"):
        not_inc = ok & (dch <= 0)
        step = dch / np.maximum(ds, 1)
        off = ok & ~not_inc & (np.abs(step - spacing) > SPACING_TOLERANCE * spacing)
    for i in np.flatnonzero(not_inc)[:200]:
        log.add_error(int(rows[i + 1]), "chainage_m",
                  f"chainage not increasing with sleeper: sleeper {s[i + 1]} at "
                  f"{_fmt(chain[i + 1])} m follows sleeper {s[i]} at {_fmt(chain[i])} m "
                  f"(row {rows[i]})")
    if not_inc.sum() > 200:
        log.add_error(None, "chainage_m", "(further non-increasing chainages)",
                  count=int(not_inc.sum()) - 200)
    for i in np.flatnonzero(off)[:200]:
        log.add_error(int(rows[i + 1]), "chainage_m",
                  f"sleeper spacing {_fmt(step[i])} m between sleepers {s[i]} and {s[i + 1]} "
                  f"is off {spacing_src} {_fmt(spacing)} m by more than "
                  f"{SPACING_TOLERANCE:.0%}")
    if off.sum() > 200:
        log.add_error(None, "chainage_m", "(further spacing errors)", count=int(off.sum()) - 200)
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
