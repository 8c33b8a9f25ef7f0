"""Ready-made Arrow columns and batched chunks for the Rerun writer (:mod:`trackdeg.io.recordings.rerun`).

The writer builds its Arrow columns itself instead of going through the archetype constructors
(their conversion and validation cost ~70 us per ``Scalars`` column and ~450 us per ``BarChart``
tensor, measured on the 100 km network's 965 evaluations), and sends its entities as
``rerun.chunk.Chunk.from_columns`` chunks in batches (:class:`ChunkWriter`). The arrays have
exactly the Arrow types the archetypes produce, for float64 values; ``tests/test_recordings.py``
checks them against the SDK's arrays, and a file written this way against one written through
the archetypes.

``pyarrow`` and ``rerun`` are imported inside the functions that need them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: Type code of the F64 variant of the TensorData buffer union (``rerun.datatypes.TensorBuffer``).
TENSOR_F64 = 11


class ArrowBatch:
    """A ready ``pyarrow`` array as a Rerun ``ComponentBatchLike`` (the SDK's protocol: an object
    with ``as_arrow_array()``). Wrapped in an ``rr.ComponentColumn`` it goes to the native layer
    as is, without the archetype constructors' per-call conversion and validation."""

    __slots__ = ("array",)

    def __init__(self, array: Any) -> None:
        self.array = array

    def as_arrow_array(self) -> Any:
        """The wrapped array."""
        return self.array


def scalars_column(values: np.ndarray) -> Any:
    """``rr.Scalars.columns(scalars=values)``: one float64 scalar per row."""
    import pyarrow as pa
    import rerun as rr

    return rr.ComponentColumn(rr.Scalars.descriptor_scalars(), ArrowBatch(pa.array(values, type=pa.float64())))


def series_name(name: str) -> list[Any]:
    """``rr.SeriesLines(names=name)`` as a one-row column (sent static: the legend name)."""
    import pyarrow as pa
    import rerun as rr

    return [rr.ComponentColumn(rr.SeriesLines.descriptor_names(), ArrowBatch(pa.array([name], type=pa.utf8())))]


class ChunkWriter:
    """Sends entities to a recording as ``rerun.chunk.Chunk.from_columns`` chunks, in batches of
    :attr:`BATCH` with ``rr.send_chunks``. Per entity this takes about half the CPU of
    ``rec.log`` + ``rec.send_columns`` (16,000 entities with a static name each: 1.65–1.92 →
    0.95–1.05 s CPU): each batch goes to the native layer in one call, and the static names do
    not pass through the stream's batcher. The file holds the same chunks either way
    (``tests/test_recordings.py``)."""

    BATCH = 2048

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.pending: list[Any] = []

    def static(self, entity: str, columns: Sequence[Any]) -> None:
        """One static row of ``columns`` (one-row ``ComponentColumn`` s) at ``entity``."""
        from rerun.chunk import Chunk

        self._add(Chunk.from_columns(entity, [], columns))

    def temporal(self, entity: str, indexes: Sequence[Any], columns: Sequence[Any]) -> None:
        """``columns`` at ``entity`` on the time columns ``indexes`` (as ``rec.send_columns``)."""
        from rerun.chunk import Chunk

        self._add(Chunk.from_columns(entity, indexes, columns))

    def _add(self, chunk: Any) -> None:
        self.pending.append(chunk)
        if len(self.pending) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        """Send what is pending."""
        import rerun as rr

        if self.pending:
            rr.send_chunks(self.pending, recording=self.rec)
            self.pending = []


class BarValues:
    """Builds ``BarChart:values`` (TensorData) Arrow arrays: row k = the values of
    ``rr.BarChart(arrays[k])`` for a 1-D float64 array (shape ``[len]``, no dimension names, an
    F64 buffer; every array is converted to float64 here). The Arrow type is read once from the
    SDK itself; the empty union variants are built once."""

    def __init__(self) -> None:
        import pyarrow as pa
        import rerun as rr

        (batch,) = rr.BarChart(np.zeros(1)).as_component_batches()
        self.type = batch.as_arrow_array().type
        self.union_type = self.type.field("buffer").type
        union = self.union_type
        self.f64 = next(k for k in range(union.num_fields) if union.type_codes[k] == TENSOR_F64)
        self.empty = [pa.array([], type=union.field(k).type) for k in range(union.num_fields)]

    def rows(self, arrays: Sequence[np.ndarray]) -> Any:
        """A struct array of ``len(arrays)`` rows with buffers of its own (so a chunk exports
        only its rows: a slice of a bigger array would export all of it)."""
        import pyarrow as pa

        n = len(arrays)
        lengths = np.array([len(a) for a in arrays], dtype=np.int64)
        offsets = pa.array(np.concatenate(([0], np.cumsum(lengths))).astype(np.int32))
        values = pa.array(np.concatenate([np.asarray(a, dtype=np.float64) for a in arrays]))
        children = list(self.empty)
        children[self.f64] = pa.ListArray.from_arrays(offsets, values, type=self.union_type.field(self.f64).type)
        type_ids = pa.array(np.full(n, TENSOR_F64, dtype=np.int8))
        value_offsets = pa.array(np.arange(n, dtype=np.int32))
        # from_buffers, not UnionArray.from_dense: that drops the children's non-null flags
        buffer = pa.Array.from_buffers(self.union_type, n, [None, type_ids.buffers()[1], value_offsets.buffers()[1]],
                                       children=children)  # fmt: skip
        shape_type = self.type.field("shape").type
        shape = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32)),
                                         pa.array(lengths.astype(np.uint64)), type=shape_type)  # fmt: skip
        names = pa.nulls(n, type=self.type.field("names").type)
        return pa.StructArray.from_arrays([shape, names, buffer], fields=list(self.type))
