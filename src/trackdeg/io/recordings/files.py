"""Writing a recording file atomically: under a temporary name beside it, renamed when complete.

A crash or an error never leaves a partial ``run-<id>.*``: the file appears only whole.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temporary_name(path: str | os.PathLike[str]) -> Path:
    """A fresh hidden temporary name beside ``path`` (``.<name>.<pid>.<random>.partial``), its
    folder created if needed: written there, the file is renamed to ``path`` when complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")


@contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write into; renamed to ``path`` when the block ends
    normally, removed when it raises (so ``path`` never holds a partial file). The folder of
    ``path`` is created if needed."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_file_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` under a temporary name beside it, then rename it into place."""
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
