"""The file formats of the measurement files: CSV pre-flight (encoding, delimiter, empty file)
and chunked reading of CSV and Parquet into DataFrames.

Nothing is raised here: every problem goes to the :class:`~trackdeg.io.problems.ProblemLog` of the
file, located by row where possible (header = row 1). The readers of :mod:`trackdeg.io.readers`
validate the chunks.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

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


def _parser_error(err: Exception, log: ProblemLog) -> None:
    m = _FIELDS_RE.search(str(err))
    if m:
        log.add_error(int(m.group(2)), None, f"{m.group(3)} fields where the header has "
                                         f"{m.group(1)}: a stray comma (decimal comma?) or a "
                                         "wrong delimiter")
    else:
        log.add_error(None, None, f"the file cannot be parsed as CSV: {err}")


def csv_chunks(buffer: IO[bytes], columns: list[str], text_columns: Iterable[str],
               chunk_rows: int, log: ProblemLog) -> Iterator[pd.DataFrame]:
    """Chunks of ``chunk_rows`` rows of a comma-separated UTF-8 buffer, column names stripped;
    ``text_columns`` (those of ``columns`` present) are read as strings. Parse problems (bad
    UTF-8, a wrong field count) go to ``log`` and end the stream."""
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
