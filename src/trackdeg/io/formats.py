"""The file formats of the measurement files: CSV pre-flight (encoding, delimiter, empty file)
and chunked reading of CSV and Parquet into DataFrames.

Nothing is raised here: every problem goes to the :class:`~trackdeg.io.problems.ProblemLog` of the
file, located by row where possible (header = row 1). The readers of :mod:`trackdeg.io.readers`
validate the chunks.
"""

from __future__ import annotations

import csv
import io
import re
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd

from trackdeg.io.problems import ProblemLog

#: The suffixes read as Parquet (any other file is read as CSV unless its bytes say Parquet).
PARQUET_SUFFIXES = (".parquet", ".pq")
#: Bytes read to check the header of a CSV file.
HEAD_BYTES = 65536
_DELIMITERS = {";": "semicolon", "\t": "tab", "|": "pipe"}


def preflight_csv(head: bytes, log: ProblemLog) -> list[str] | None:
    """Check the first bytes of a CSV file (empty, UTF-16, not UTF-8, empty header line, a
    delimiter other than the comma); return the header's column names, or None with the
    problem in ``log``."""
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
_OPEN_QUOTE_RE = re.compile(r"EOF inside string starting at row (\d+)")


def _record_line(lines: np.ndarray | None, record: int) -> int:
    """The line of the file on which record ``record`` (0 = the header) starts."""
    if lines is not None and 0 <= record < lines.size:
        return int(lines[record])
    return record + 1


def _parser_error(err: Exception, log: ProblemLog, lines: np.ndarray | None = None) -> None:
    m = _FIELDS_RE.search(str(err))
    if m:  # pandas counts records from 1 (the header), not lines
        log.add_error(_record_line(lines, int(m.group(2)) - 1), None,
                      f"{m.group(3)} fields where the header has {m.group(1)}: a stray comma "
                      "(decimal comma?) or a wrong delimiter")
        return
    m = _OPEN_QUOTE_RE.search(str(err))
    if m:  # pandas counts records from 0 (the header)
        log.add_error(_record_line(lines, int(m.group(1))), None,
                      'a quoted field starting on this row is never closed (an unmatched \'"\')')
        return
    log.add_error(None, None, f"the file cannot be parsed as CSV: {err}")


_TOO_MANY_FIELDS = pd.DataFrame()


def _next_chunk(reader: Iterator[pd.DataFrame]) -> pd.DataFrame | None:
    """The reader's next chunk (``None`` at the end), or :data:`_TOO_MANY_FIELDS` where pandas
    warns that the first row has more fields than the header (it would drop them). Other
    warnings pass on."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chunk = next(reader, None)
    too_many = False
    for w in caught:
        if issubclass(w.category, pd.errors.ParserWarning) and "Length of header" in str(w.message):
            too_many = True
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return _TOO_MANY_FIELDS if too_many else chunk


def csv_chunks(buffer: IO[bytes], columns: list[str], text_columns: Iterable[str],
               chunk_rows: int, log: ProblemLog, lines: np.ndarray | None = None) -> Iterator[pd.DataFrame]:
    """Chunks of ``chunk_rows`` rows of a comma-separated UTF-8 buffer, column names stripped;
    ``text_columns`` (those of ``columns`` present) are read as strings. Parse problems (bad
    UTF-8, a wrong field count, an unclosed quote) go to ``log``, located by the line of the
    file (``lines``: :func:`record_lines`), and end the stream."""
    dtype = {c: "string" for c in text_columns if c in columns}
    text = io.TextIOWrapper(buffer, encoding="utf-8-sig", newline="")
    try:
        # index_col=False: rows with more fields than the header never become an index
        with pd.read_csv(text, chunksize=chunk_rows, dtype=dtype, skip_blank_lines=False, index_col=False,
                         low_memory=False, skipinitialspace=True) as reader:
            while (chunk := _next_chunk(reader)) is not None:
                if chunk is _TOO_MANY_FIELDS:
                    log.add_error(_record_line(lines, 1), None,
                                  "more fields than the header has: a stray comma (decimal comma?) or a wrong "
                                  "delimiter")
                    return
                chunk.columns = [str(c).strip() for c in chunk.columns]  # " sleeper" = "sleeper"
                yield chunk
    except UnicodeDecodeError:
        _locate_bad_utf8(buffer, log)
    except pd.errors.EmptyDataError:
        log.add_error(None, None, "the file is empty; expected a header on line 1")
    except pd.errors.ParserError as err:
        _parser_error(err, log, lines)
    finally:
        text.detach()  # the caller owns (and closes) the binary buffer


#: Bytes scanned at a time by :func:`record_lines`.
SCAN_BYTES = 1 << 24
_QUOTE, _LF, _CR = 34, 10, 13


def _has_quoted_line_break(buffer: IO[bytes]) -> bool:
    """True if a line break of the CSV bytes lies between an odd and an even double quote (a
    line break inside a quoted field): one fast scan; a file without quotes needs only a byte
    search per block."""
    inside = 0  # parity of the quotes seen so far
    while chunk := buffer.read(SCAN_BYTES):
        if b'"' not in chunk:
            if inside and (b"\n" in chunk or b"\r" in chunk):
                return True
            continue
        arr = np.frombuffer(chunk, dtype=np.uint8)
        quotes = np.flatnonzero(arr == _QUOTE)
        breaks = np.flatnonzero((arr == _LF) | (arr == _CR))
        if breaks.size and ((inside + np.searchsorted(quotes, breaks)) & 1).any():
            return True
        inside = (inside + quotes.size) & 1
    return False


def record_lines(buffer: IO[bytes]) -> np.ndarray | None:
    """The line of the file on which each CSV record starts (index 0: the header, line 1), for
    files where a quoted field holds a line break, so a record spans several lines and the
    record number is no longer the line an editor shows; ``None`` where every record is one
    line (the common case: found by one fast scan) or the file cannot be parsed (its problems
    are reported by the reader). Blank lines are records, as the readers count them."""
    buffer.seek(0)
    try:
        if not _has_quoted_line_break(buffer):
            return None
        buffer.seek(0)
        text = io.TextIOWrapper(buffer, encoding="utf-8-sig", errors="replace", newline="")
        try:
            reader = csv.reader(text, skipinitialspace=True)
            ends = [reader.line_num for _ in reader]
        except csv.Error:  # e.g. a field beyond the csv module's size limit: keep record numbers
            return None
        finally:
            text.detach()
    finally:
        buffer.seek(0)
    return np.asarray([1, *(e + 1 for e in ends[:-1])], dtype=np.int64)


def file_rows(lines: np.ndarray | None, data_rows: np.ndarray) -> np.ndarray:
    """The row (line in the file, header = 1) of each data row ``data_rows`` (0 = the first
    record after the header), from :func:`record_lines`: ``data_rows + 2`` where every record
    is one line."""
    data_rows = np.asarray(data_rows, dtype=np.int64)
    if lines is None:
        return data_rows + 2
    index = data_rows + 1
    inside = index < lines.size
    return np.where(inside, lines[np.minimum(index, lines.size - 1)], data_rows + 2)


def is_parquet(path: Path, head: bytes) -> bool:
    """True if ``path`` is to be read as Parquet: its suffix (:data:`PARQUET_SUFFIXES`) or its
    first bytes (``head``, the magic ``PAR1``) say so."""
    return path.suffix.lower() in PARQUET_SUFFIXES or head.startswith(b"PAR1")


def parquet_chunks(buffer: IO[bytes], chunk_rows: int,
                   log: ProblemLog) -> tuple[Iterator[pd.DataFrame], list[str] | None]:
    """Chunks of ``chunk_rows`` rows of a Parquet buffer and its column names; ``(empty, None)``
    with the problem in ``log`` if the bytes are no Parquet file or it has no rows (pyarrow is
    imported here, lazily)."""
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
