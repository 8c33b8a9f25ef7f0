"""Column-wise validation of the measurement files against the column contract.

Rows are checked column by column with numpy (a JSON-Schema validator per row would be ~1000x
slower for 10 M rows; :func:`trackdeg.io.schemas.row_validator` gives it for tests). Every
problem goes to a :class:`~trackdeg.io.problems.ProblemLog` located by row and column, nothing
is raised here; :func:`validate_frame` returns the columns in SI units.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import pandas as pd

from trackdeg.io.columns import ColumnSpec
from trackdeg.io.problems import ProblemLog
from trackdeg.units import N_PER_KN, N_PER_M_PER_MN_PER_M

#: Rows on which one problem is listed one by one; further rows are counted in one entry.
ROWS_LISTED = 200


#: Largest magnitude :func:`format_value` writes out in full digits; beyond it, ``%.6g``.
FULL_DIGITS_BELOW = 1e15
#: Longest value quoted in a message [characters]; longer ones are cut (``...``).
QUOTED_MAX_LENGTH = 60


def format_value(value: float) -> str:
    """``value`` compactly: 6 significant digits (``%.6g``), whole numbers below
    :data:`FULL_DIGITS_BELOW` in full (50000000, not 5e+07), so a huge number reads ``1e+308``,
    never 309 digits."""
    text = f"{value:.6g}"
    if "e+" in text and abs(value) < FULL_DIGITS_BELOW:
        return f"{value:.0f}"
    return text


def quoted(value: object, limit: int = QUOTED_MAX_LENGTH) -> str:
    """``repr`` of ``value`` for a message (control characters escaped), cut to ``limit``
    characters of the value with ``...`` and its length where longer."""
    text = str(value)
    if len(text) <= limit:
        return repr(text) if isinstance(value, str) else repr(value)
    return f"{text[:limit]!r}... ({len(text)} characters)"


def _first_unprintable(text: str) -> str:
    """`` (U+XXXX at character i)`` of the first non-printable character of ``text``, or ``""``."""
    for i, ch in enumerate(text, start=1):
        if not ch.isprintable():
            return f" (U+{ord(ch):04X} at character {i})"
    return ""


def _stiffness_hint(value: float) -> str:
    """Why a stiffness [MN/m] outside 1-2000 MN/m may be in the wrong unit (N/m, kN/m, GN/m)."""
    n_per_mn = N_PER_M_PER_MN_PER_M  # N/m per MN/m
    n_per_gn = N_PER_KN * n_per_mn  # N/m per GN/m (1 GN = 1e3 MN)
    if n_per_mn <= value <= 2000 * n_per_mn:
        return f"; it looks like N/m: {format_value(value)} N/m = {format_value(value / n_per_mn)} MN/m"
    if N_PER_KN <= value < n_per_mn:
        return (f"; it looks like kN/m: {format_value(value)} kN/m = "
                f"{format_value(value * N_PER_KN / n_per_mn)} MN/m")
    if n_per_mn / n_per_gn <= value < 1.0:
        return (f"; it looks like GN/m: {format_value(value)} GN/m = "
                f"{format_value(value * n_per_gn / n_per_mn)} MN/m")
    return ""


def report_rows(log: ProblemLog, mask: np.ndarray, rows: np.ndarray, column: str,
                message: str | Callable[[Any], str], values: Any = None, *,
                warning: bool = False) -> None:
    """Log ``message`` on every row where ``mask`` is true.

    Parameters
    ----------
    log : ProblemLog
        Where the problems go.
    mask : ndarray of bool
        True on the rows with the problem.
    rows : ndarray of int
        Row number in the file of each element (header = row 1).
    column : str
        The column as the file names it.
    message : str or callable
        The text, or a function of the row's value (``values[i]``) giving it.
    values : array, optional
        The values handed to ``message``.
    warning : bool
        Log warnings instead of errors.

    The first :data:`ROWS_LISTED` rows are listed one by one, the rest counted in one entry.
    """
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return
    add = log.add_warning if warning else log.add_error
    shown = idx[:ROWS_LISTED]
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


def check_columns(columns: list[str], specs: dict[str, ColumnSpec], log: ProblemLog) -> bool:
    """Check a file's header: missing (with the likely misspelling), duplicate and unknown
    columns go to ``log``. True if every required column of ``specs`` is there."""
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


def _check_text(raw: pd.Series, spec: ColumnSpec, rows: np.ndarray, log: ProblemLog,
                bad_rows: np.ndarray) -> np.ndarray:
    """Validate a text column (missing values, enum); return an object array of str."""
    col = spec.name
    text = raw.astype("string").str.strip()
    missing = (text.isna() | (text == "")).to_numpy(dtype=bool)
    values: np.ndarray = text.fillna("").to_numpy(dtype=object)
    if spec.nullable:
        missing_err = np.zeros(len(raw), dtype=bool)
    else:
        missing_err = missing
        report_rows(log, missing_err, rows, col, "missing value (empty cell)")
    bad = missing_err.copy()
    if spec.enum:
        unknown = ~missing & ~np.isin(values, spec.enum)
        valid = ", ".join(spec.enum)

        def msg(v: str, valid: str = valid) -> str:
            guess = _suggest(v, spec.enum) if len(v) <= QUOTED_MAX_LENGTH else ""
            hint = f" (did you mean {guess!r}?)" if guess else ""
            return f"unknown value {quoted(v)}; valid: {valid}{hint}"

        report_rows(log, unknown, rows, col, msg, values)
        bad |= unknown
    if spec.max_length is not None or spec.pattern is not None:
        # ids repeat on every row of a track: check each distinct value once
        codes, uniques = pd.factorize(values)
        distinct = [str(u) for u in uniques]
    if spec.max_length is not None:
        limit = spec.max_length
        too_long = ~missing & np.array([len(u) > limit for u in distinct] or [False])[codes]
        report_rows(log, too_long, rows, col,
                    lambda v: f"{quoted(v)} is too long: at most {limit} characters (the store's column width)",
                    values)
        bad |= too_long
    if spec.pattern is not None:
        regex = re.compile(spec.pattern)
        unmatched = ~missing & np.array([regex.search(u) is None for u in distinct] or [False])[codes]
        what = spec.pattern_description or f"text matching {spec.pattern}"
        report_rows(log, unmatched, rows, col,
                    lambda v: f"{quoted(v)} is not {what}{_first_unprintable(v)}", values)
        bad |= unmatched
    bad_rows |= bad
    return values


def _check_column(raw: pd.Series, spec: ColumnSpec, rows: np.ndarray, log: ProblemLog,
                  bad_rows: np.ndarray) -> np.ndarray:
    """Validate one column; mark rows with errors in ``bad_rows``; return the values
    (text: object array of str; numbers: float in FILE units)."""
    if spec.kind == "text":
        return _check_text(raw, spec, rows, log, bad_rows)
    col = spec.name
    fmt = format_value
    values, unparsed = _numeric(raw)
    what = "an integer" if spec.kind == "integer" else "a number"
    raw_values = raw.to_numpy()
    report_rows(log, unparsed, rows, col, lambda v: f"wrong type: {quoted(v)} is not {what}", raw_values)
    nan = np.isnan(values) & ~unparsed
    if not spec.nullable:
        report_rows(log, nan, rows, col, "missing value (empty or NaN)")
    inf = np.isinf(values)
    report_rows(log, inf, rows, col, lambda v: f"value {v} is not finite", values)
    bad = unparsed | inf | (nan if not spec.nullable else False)
    finite = np.isfinite(values)
    if spec.kind == "integer":
        frac = finite & (values != np.round(values))
        report_rows(log, frac, rows, col, lambda v: f"wrong type: {fmt(v)} is not an integer", values)
        bad |= frac
    unit = f" {spec.unit}" if spec.unit and spec.unit != "1/day" else ""
    with np.errstate(invalid="ignore"):
        if spec.exclusive_minimum is not None:
            x_min = spec.exclusive_minimum
            low = finite & (values <= x_min)
            label = "non-positive" if x_min == 0 else "too small"
            report_rows(log, low, rows, col,
                        lambda v: f"{label} value {fmt(v)}{unit}: must be > {fmt(x_min)}{unit}", values)
            bad |= low
        else:
            low = np.zeros(len(values), dtype=bool)
        if spec.exclusive_maximum is not None:
            x_max = spec.exclusive_maximum
            high = finite & (values >= x_max)
            report_rows(log, high, rows, col,
                        lambda v: f"value {fmt(v)}{unit} out of range: must be < {fmt(x_max)}{unit}", values)
            bad |= high
        lo = spec.minimum if spec.minimum is not None else -np.inf
        hi = spec.maximum if spec.maximum is not None else np.inf
        implausible = finite & ~low & ((values < lo) | (values > hi))
        is_stiffness = spec.unit == "MN/m"

        def implausible_msg(v: float) -> str:
            hint = _stiffness_hint(v) if is_stiffness else ""
            if spec.minimum is not None and spec.maximum is not None:
                rng = f"outside {fmt(lo)}{' to ' if lo < 0 else '-'}{fmt(hi)}{unit}"
            elif spec.minimum is not None:
                rng = f"below {fmt(lo)}{unit}"
            else:
                rng = f"above {fmt(hi)}{unit}"
            return f"implausible value {fmt(v)}{unit}: {rng}{hint}"

        report_rows(log, implausible, rows, col, implausible_msg, values)
        bad |= implausible
        ok = finite & ~bad
        if spec.warn_minimum is not None:
            w_min = spec.warn_minimum
            report_rows(log, ok & (values < w_min), rows, col,
                        lambda v: f"suspect value {fmt(v)}{unit}: below {fmt(w_min)}{unit} (used as given)",
                        values, warning=True)
        if spec.warn_maximum is not None:
            w_max = spec.warn_maximum
            report_rows(log, ok & (values > w_max), rows, col,
                        lambda v: f"suspect value {fmt(v)}{unit}: above {fmt(w_max)}{unit} (used as given)",
                        values, warning=True)
    bad_rows |= bad
    return values


def validate_frame(frame: pd.DataFrame, specs: dict[str, ColumnSpec], rows: np.ndarray,
                   log: ProblemLog) -> pd.DataFrame:
    """Check every contract column of ``frame`` and return it in SI units.

    Parameters
    ----------
    frame : DataFrame
        Rows as read from the file (file column names, file units).
    specs : dict
        The contract (:func:`trackdeg.io.columns.column_specs`).
    rows : ndarray of int
        Row number in the file of each row of ``frame`` (header = row 1).
    log : ProblemLog
        Where every problem goes.

    Returns
    -------
    DataFrame
        The ``si_name`` columns in SI units (value_SI = value_file * ``si_factor``; text
        columns as str, absent optional columns "" / NaN), plus ``row`` and ``_bad`` (True on
        rows with an error).
    """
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
            # unit conversion to SI, once, here: value_SI = value_file * x-si-factor of the
            # schema (MN/m -> N/m, kNs/m -> N s/m, km/h -> m/s, kN -> N); a value too large
            # to convert is an error already (out of range): no overflow warning for it
            with np.errstate(over="ignore", invalid="ignore"):
                out[spec.si_name] = values * spec.si_factor if spec.si_factor != 1.0 else values
    out["row"] = rows
    out["_bad"] = bad
    return pd.DataFrame(out)
