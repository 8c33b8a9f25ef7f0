"""Append-only sequences of picklable records on local disk: what lets a run's memory stay flat.

A national network run makes ~10 evaluations per track-kilometre, each with its per-sleeper
energies and histories (~10 kB), plus its sections, per-track profiles and store inputs. Held
as lists, they grow with the network (1.5 GB at 1,000 km, docs/PERFORMANCE.md). A
:class:`Spill` holds them in a temporary file instead: :meth:`Spill.append` pickles one record
at the end, iteration unpickles them back one at a time, in order, as often as a consumer
needs (the store writer, each recording writer). Only the records' byte offsets stay in memory
(8 bytes each). The pipeline's steps take any sequence; a :class:`Spill` is one, so the same
functions work on lists (tests, small runs) and on spilled runs.

A spill lives in a :class:`SpillFolder` (a private temporary folder, removed with everything
in it when the run ends, whatever happens; a folder left by a run that was killed, whose
process is gone, is removed by the next run's); a :class:`Spill` pickles as its file's path and
offsets, so it may be passed to a task in the same process (Prefect's thread runner); an
unpickled copy is read-only. It is local to the machine that wrote it: the Dask workers get
their jobs as data, never a spill. Every open spill is flushed before this process forks (the
local solver pool), so a child never holds bytes of the parent's files.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import re
import shutil
import tempfile
import weakref
from collections.abc import Hashable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, TypeVar, overload

__all__ = ["FOLDER_PREFIX", "Spill", "SpillFolder", "SpilledMapping", "new_sequence", "remove_stale_folders"]

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)

#: Bytes read at once while iterating a spill [B].
READ_BUFFER = 1 << 20
#: Prefix of a run's spill folder: ``trackdeg-spill-<origin>-<pid>-<random>``.
FOLDER_PREFIX = "trackdeg-spill-"
_FOLDER_NAME = re.compile(rf"^{re.escape(FOLDER_PREFIX)}(?P<origin>.+)-(?P<pid>\d+)-(?P<token>[^-]+)$")

#: The spills of this process with a writer (flushed before a fork, closed by their folder).
_OPEN: weakref.WeakSet[Spill[Any]] = weakref.WeakSet()


def _flush_open_spills() -> None:
    for spill in list(_OPEN):
        with contextlib.suppress(OSError, ValueError):
            spill._flush()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_flush_open_spills)


class Spill(Sequence[T], Generic[T]):
    """An append-only sequence of pickled records in one file of ``folder``.

    Parameters
    ----------
    folder : path
        Where the file goes (a :class:`SpillFolder`'s path).
    name : str
        A prefix for the file's name (for a human looking into the folder).
    """

    def __init__(self, folder: str | os.PathLike[str], name: str = "spill") -> None:
        fd, path = tempfile.mkstemp(prefix=f"{name}-", suffix=".pickles", dir=folder)
        os.close(fd)
        self.path = Path(path)
        self._offsets: list[int] = []
        self._end = 0
        self._writer: Any = None
        self._read_only = False
        _OPEN.add(self)

    def append(self, item: T) -> None:
        """Pickle ``item`` at the end (not on an unpickled copy: it is read-only)."""
        if self._read_only:
            raise TypeError(f"{self!r} is an unpickled copy: read-only")
        if self._writer is None:
            self._writer = self.path.open("ab")
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        self._writer.write(data)
        self._offsets.append(self._end)
        self._end += len(data)

    def extend(self, items: Iterable[T]) -> None:
        """:meth:`append` every item of ``items``, in order."""
        for item in items:
            self.append(item)

    def _flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Close the file for writing (reading stays possible; a later append reopens it)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __del__(self) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._offsets)

    def __iter__(self) -> Iterator[T]:
        self._flush()
        n = len(self._offsets)
        if n == 0:
            return
        with self.path.open("rb", buffering=READ_BUFFER) as f:
            for _ in range(n):
                yield pickle.load(f)

    @overload
    def __getitem__(self, index: int) -> T: ...

    @overload
    def __getitem__(self, index: slice) -> list[T]: ...

    def __getitem__(self, index: int | slice) -> T | list[T]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        n = len(self._offsets)
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"spill index {index} out of range ({n} records)")
        self._flush()
        with self.path.open("rb") as f:
            f.seek(self._offsets[index])
            item: T = pickle.load(f)
            return item

    def __getstate__(self) -> dict[str, Any]:
        self._flush()
        return {"path": self.path, "offsets": list(self._offsets), "end": self._end}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path, self._offsets, self._end = state["path"], state["offsets"], state["end"]
        self._writer = None
        self._read_only = True

    def __repr__(self) -> str:
        return f"Spill({self.path.name!r}, {len(self)} records, {self._end} bytes)"


class SpilledMapping(Mapping[K, T], Generic[K, T]):
    """An insertion-ordered mapping whose values are in a :class:`Spill` (the keys and their
    positions stay in memory): the per-track profiles of a run.

    Parameters
    ----------
    folder : path
        Where the spill's file goes.
    name : str
        The file's prefix.
    """

    def __init__(self, folder: str | os.PathLike[str], name: str = "mapping") -> None:
        self._values: Spill[T] = Spill(folder, name)
        self._index: dict[K, int] = {}

    def __setitem__(self, key: K, value: T) -> None:
        if key in self._index:
            raise KeyError(f"{key!r} is already spilled (a spilled mapping is append-only)")
        self._index[key] = len(self._values)
        self._values.append(value)

    def __getitem__(self, key: K) -> T:
        return self._values[self._index[key]]

    def __iter__(self) -> Iterator[K]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def values(self) -> Any:  # an iterable view, in insertion order, one value at a time
        return _Values(self._values)


class _Values(Sequence[T], Generic[T]):
    def __init__(self, spill: Spill[T]) -> None:
        self._spill = spill

    def __len__(self) -> int:
        return len(self._spill)

    def __iter__(self) -> Iterator[T]:
        return iter(self._spill)

    def __getitem__(self, index: Any) -> Any:
        return self._spill[index]


def new_sequence(folder: str | os.PathLike[str] | None, name: str) -> list[Any] | Spill[Any]:
    """A :class:`Spill` in ``folder``, or a plain list without one (a run that does not spill)."""
    return [] if folder is None else Spill(folder, name)


def _stale(folder: Path, here: str) -> bool:
    """True for a spill folder of this origin whose process is gone (a killed run's)."""
    from trackdeg.pipeline.outdir import pid_alive

    match = _FOLDER_NAME.match(folder.name)
    if match is None or match["origin"] != here:
        return False
    pid = int(match["pid"])
    return pid != os.getpid() and not pid_alive(pid)


def remove_stale_folders(parent: str | os.PathLike[str] | None = None) -> list[Path]:
    """Remove the spill folders in ``parent`` (default the system's temporary folder) left by
    runs of this host whose process is gone (SIGKILL, OOM, a power cut); returns them. Folders
    of live runs and of other hosts or PID namespaces are left alone."""
    from trackdeg.pipeline.outdir import origin

    root = Path(parent if parent is not None else tempfile.gettempdir())
    here = origin()
    removed = []
    with contextlib.suppress(OSError):
        for folder in root.glob(f"{FOLDER_PREFIX}*"):
            if folder.is_dir() and _stale(folder, here):
                shutil.rmtree(folder, ignore_errors=True)
                removed.append(folder)
    return removed


class SpillFolder:
    """A private temporary folder for a run's spills, removed on exit (a context manager).

    Its name carries this process's origin (host, PID namespace) and PID, so that the next run
    removes it if this one is killed before it could (:func:`remove_stale_folders`, called
    here first).

    Parameters
    ----------
    parent : path, optional
        Where to create it (default: the system's temporary folder, ``TMPDIR``).
    """

    def __init__(self, parent: str | os.PathLike[str] | None = None) -> None:
        from trackdeg.pipeline.outdir import origin

        remove_stale_folders(parent)
        self.path = Path(tempfile.mkdtemp(prefix=f"{FOLDER_PREFIX}{origin()}-{os.getpid()}-", dir=parent))

    def spill(self, name: str = "spill", items: Iterable[T] = ()) -> Spill[T]:
        """A new :class:`Spill` in this folder, holding ``items``."""
        s: Spill[T] = Spill(self.path, name)
        s.extend(items)
        return s

    def remove(self) -> None:
        """Close every spill in this folder (errors ignored: a full disk) and remove it."""
        try:
            for spill in list(_OPEN):
                if spill.path.parent == self.path:
                    with contextlib.suppress(OSError, ValueError):
                        spill.close()
        finally:
            shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> SpillFolder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.remove()
