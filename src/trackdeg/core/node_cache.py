"""The prepared kernel data a solver pass keeps between the rounds of its adaptive quadrature.

:class:`NodeCache` holds, within a byte budget, the per-node data (``Kernel.prepare``) of the
nodes the adaptive Gauss-Kronrod rule of :mod:`trackdeg.core.quadrature` may still keep, drops
those it abandons, and hands back the final rule's data part by part;
:func:`nodes_per_chunk` is how many nodes a pass prepares at once. Used by
:func:`trackdeg.core.passes.solve_pass`; no physics here.
"""

from __future__ import annotations

import numpy as np

from trackdeg.core.kernels import Kernel
from trackdeg.core.structured_kernel import StructuredKernel
from trackdeg.errors import SolverInvariantError

__all__ = ["NodeCache", "nodes_per_chunk"]


class NodeCache:
    """The prepared kernel data of the nodes an adaptive rule may still keep, within a byte budget.

    :func:`trackdeg.core.quadrature.adaptive` evaluates the integrand once per round (one or
    more parts here per call: the round's nodes in chunks) and then says which of that round's
    nodes it abandoned (those of the panels it split); they are dropped at once, so a pass holds
    the data of (about) its final rule's nodes, once, and never a gathered copy of them: the
    theta(0) integral and the first round of the energy integral run part by part
    (:meth:`parts_of`). Nodes are told apart by position, not by value: two panels may share a
    node's omega.

    A cache that would hold more than ``max_bytes`` drops everything it holds and keeps nothing
    more (:attr:`overflowed`): the pass then recomputes its final rule's data in chunks
    (:func:`solve_pass`, a *bounded* pass), so its memory does not grow with the rule.
    """

    #: A part is compacted (its live nodes copied out) once this fraction of it is dead [-].
    COMPACT_AT = 0.25
    #: Most bytes of prepared data a pass keeps between its rounds (:attr:`max_bytes` default):
    #: above it the pass recomputes them in chunks (~1.3-1.5x its time) instead [bytes].
    MAX_BYTES = 256 * 2**20

    def __init__(self, max_bytes: float | None = None) -> None:
        self._parts: list[dict[str, np.ndarray]] = []
        self._alive: list[np.ndarray] = []
        self._bytes = 0
        self.max_bytes = self.MAX_BYTES if max_bytes is None else max_bytes
        self.overflowed = False

    @staticmethod
    def _size(prep: dict[str, np.ndarray]) -> int:
        return int(sum(v.nbytes for v in prep.values()))

    def add(self, prep: dict[str, np.ndarray]) -> None:
        """Keep the prepared data of one chunk of a round's nodes (nothing once overflowed).

        Parameters
        ----------
        prep : dict
            Per-node arrays with the nodes on axis 0 (``Kernel.prepare``), the nodes [rad/s]
            under ``"omega"``.
        """
        if self.overflowed:
            return
        size = self._size(prep)
        if self._bytes + size > self.max_bytes:
            self.overflowed = True
            self._parts.clear()
            self._alive.clear()
            self._bytes = 0
            return
        self._parts.append(prep)
        self._alive.append(np.ones(prep["omega"].size, dtype=bool))
        self._bytes += size

    def discard(self, split: np.ndarray) -> None:
        """Forget the nodes of the newest round where ``split`` is True.

        Parameters
        ----------
        split : ndarray
            Boolean, one per node of the newest round (the newest parts whose sizes add up to
            its length, in the order they were added): the nodes the adaptive rule abandoned.

        Raises
        ------
        SolverInvariantError
            No run of newest parts has ``split``'s length: a solver defect.
        """
        if self.overflowed or not self._parts:
            return
        split = np.asarray(split, dtype=bool)
        first, total = len(self._parts), 0
        while total < split.size and first > 0:
            first -= 1
            total += self._alive[first].size
        if total != split.size:
            raise SolverInvariantError(f"a round of {split.size} nodes does not match the cache's newest parts")
        bounds = np.cumsum([0] + [self._alive[i].size for i in range(first, len(self._parts))])
        for i in range(len(self._parts) - 1, first - 1, -1):  # newest first: deletions keep the rest in place
            lo, hi = bounds[i - first], bounds[i - first + 1]
            alive = self._alive[i]
            alive &= ~split[lo:hi]
            n = int(alive.sum())
            if n == 0:
                self._bytes -= self._size(self._parts[i])
                del self._parts[i], self._alive[i]
            elif n <= (1.0 - self.COMPACT_AT) * alive.size:
                old = self._size(self._parts[i])
                self._parts[i] = {k: v[alive] for k, v in self._parts[i].items()}
                self._alive[i] = np.ones(n, dtype=bool)
                self._bytes -= old - self._size(self._parts[i])

    def parts_of(self, omega: np.ndarray) -> list[tuple[np.ndarray, dict[str, np.ndarray]]] | None:
        """The kept data, part by part, with each kept node's position in the final rule; None
        where the cache overflowed (the caller recomputes them).

        Nodes of equal omega (two panels sharing an end point's node) are matched in order; the
        prepared data of a node depend on its omega only. Each part is replaced by its kept
        nodes' copy as it goes (the original freed at once), and the cache is left empty.

        Parameters
        ----------
        omega : ndarray
            (K,) the final rule's nodes [rad/s].

        Returns
        -------
        list of (ndarray, dict) or None
            Per part: the positions in ``omega`` of its kept nodes (each position in exactly one
            part, once), and its data of those nodes.

        Raises
        ------
        SolverInvariantError
            The kept nodes are not exactly ``omega`` (as a multiset): a solver defect.
        """
        if self.overflowed:
            return None
        subs: list[dict[str, np.ndarray]] = []
        while self._parts:
            part, alive = self._parts.pop(0), self._alive.pop(0)
            subs.append(part if alive.all() else {k: v[alive] for k, v in part.items()})
            del part
        self._bytes = 0
        kept = np.concatenate([sub["omega"] for sub in subs]) if subs else np.zeros(0)
        if kept.size != omega.size:
            raise SolverInvariantError(f"the kernel cache holds {kept.size} quadrature nodes, the final rule "
                                       f"{omega.size}")
        by_value_kept = np.argsort(kept, kind="stable")
        by_value_final = np.argsort(omega, kind="stable")
        if not np.array_equal(kept[by_value_kept], omega[by_value_final]):
            raise SolverInvariantError("a kept quadrature node is not in the final rule")
        position = np.empty(kept.size, dtype=np.int64)
        position[by_value_kept] = by_value_final
        bounds = np.cumsum([0] + [sub["omega"].size for sub in subs])
        return [(position[lo:hi], sub) for lo, hi, sub in zip(bounds[:-1], bounds[1:], subs, strict=True)]


def nodes_per_chunk(kern: Kernel) -> int:
    """How many frequency nodes a pass prepares at once [-]: their per-node data within about
    ``StructuredKernel.INTEGRAL_CHUNK_WORDS`` complex words (one chunk per round for most
    passes; several for the large ones, whose rounds would otherwise hold a round's data twice)."""
    if isinstance(kern, StructuredKernel):
        N, b = kern.lay.members.shape
        words = 4 * N * b + N * max(int(kern.diff.size), 1) + (2 * N * N if kern.class_space else 0)
    else:
        words = 2 * kern.M * kern.M
    return max(1, int(StructuredKernel.INTEGRAL_CHUNK_WORDS) // int(words))
