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
in it when the run ends, whatever happens); a :class:`Spill` pickles as its file's path and
offsets, so it may be passed to a task in the same process (Prefect's thread runner). It is
local to the machine that wrote it: the Dask workers get their jobs as data, never a spill.
"""

from __future__ import annotations

import os
import pickle
import shutil
import tempfile
from collections.abc import Hashable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, TypeVar, overload

__all__ = ["Spill", "SpillFolder", "SpilledMapping", "new_sequence"]

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)

#: Bytes read at once while iterating a spill [B].
READ_BUFFER = 1 << 20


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

    def append(self, item: T) -> None:
        """Pickle ``item`` at the end."""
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
        return {"path": self.path, "offsets": self._offsets, "end": self._end}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path, self._offsets, self._end = state["path"], state["offsets"], state["end"]
        self._writer = None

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


class SpillFolder:
    """A private temporary folder for a run's spills, removed on exit (a context manager).

    Parameters
    ----------
    parent : path, optional
        Where to create it (default: the system's temporary folder, ``TMPDIR``).
    """

    def __init__(self, parent: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(tempfile.mkdtemp(prefix="trackdeg-spill-", dir=parent))
        self._spills: list[Spill[Any]] = []

    def spill(self, name: str = "spill", items: Iterable[T] = ()) -> Spill[T]:
        """A new :class:`Spill` in this folder, holding ``items``."""
        s: Spill[T] = Spill(self.path, name)
        s.extend(items)
        self._spills.append(s)
        return s

    def remove(self) -> None:
        """Close every spill and remove the folder."""
        for s in self._spills:
            s.close()
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> SpillFolder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.remove()
