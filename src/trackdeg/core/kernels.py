"""The harmonic layout and the kernels that evaluate Theta(omega) = CO(omega)^-1 (Eq. (29) in [1]).

At each angular frequency omega the rail harmonics n = -Nt..Nt of one period (Eq. (11) in [1])
are coupled through the supports by the matrix CO(omega) = diag(Lambda_n) + C (Eqs. (25)-(27),
with the sign of the Dirac-comb phase corrected, see docs/MODEL.md); Theta(omega) = CO^-1 maps
force harmonics to rail harmonics (Eqs. (29)-(30)). This module holds the bookkeeping of the
harmonics by residue class n mod N (:class:`HarmonicLayout`), the interface every kernel
implements (:class:`Kernel`), the dense kernel that inverts CO directly (:class:`DenseKernel`,
for cross-checks) and :func:`select_prepared`, which gathers cached per-node kernel data. The
structured (default) kernel is in :mod:`trackdeg.core.structured_kernel`.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from trackdeg.core.dynamics import rail_dynamic_stiffness, support_arrays, support_dynamic_stiffness
from trackdeg.core.params import Track
from trackdeg.errors import SolverInvariantError

__all__ = ["DenseKernel", "HarmonicLayout", "Kernel", "Method", "harmonic_count", "select_prepared"]

#: How Theta(omega) is computed: ``"structured"`` (default) or ``"dense"`` (cross-checks).
Method = Literal["structured", "dense"]


def harmonic_count(n_supports: int, sleeper_harmonics: int) -> int:
    """The highest rail harmonic Nt = nh N + (N - 1) // 2 of the expansion of Eq. (11) in [1].

    The rail harmonics -Nt..Nt then keep ``nh`` sleeper-spacing harmonics: every residue
    class n mod N gets 2 nh + 1 members for odd N.

    Parameters
    ----------
    n_supports : int
        N, supports per period [-].
    sleeper_harmonics : int
        nh >= 1 [-].

    Returns
    -------
    int
        Nt [-]; the expansion has M = 2 Nt + 1 harmonics.
    """
    return sleeper_harmonics * n_supports + (n_supports - 1) // 2


@dataclass(frozen=True)
class HarmonicLayout:
    """Index bookkeeping of the harmonics -Nt..Nt for a period of N supports, by residue
    class q = n mod N (harmonics of one class are coupled by the nominal supports)."""

    n_supports: int
    nt: int
    n: np.ndarray  # (M,) harmonic numbers
    cls: np.ndarray  # (M,) residue class n mod N
    members: np.ndarray  # (N, b) harmonic positions of each class, -1 padded
    mask: np.ndarray  # (N, b) True where members is real

    @classmethod
    def make(cls, n_supports: int, nt: int) -> HarmonicLayout:
        """The layout of the harmonics -``nt``..``nt`` for ``n_supports`` supports per period."""
        n = np.arange(-nt, nt + 1)
        c = np.mod(n, n_supports)
        counts = np.bincount(c, minlength=n_supports)
        b = int(counts.max())
        members = -np.ones((n_supports, b), dtype=int)
        fill = np.zeros(n_supports, dtype=int)
        for pos, q in enumerate(c):
            members[q, fill[q]] = pos
            fill[q] += 1
        return cls(n_supports, nt, n, c, members, members >= 0)


# --------------------------------------------------------------------------------------
# Kernels: Theta(omega) = CO(omega)^-1 by two methods
# --------------------------------------------------------------------------------------


class Kernel:
    """Evaluates Theta(omega) = CO(omega)^-1 of Eq. 29 for a track, speed and harmonic set.

    ``shift`` is the Bloch wavenumber in k_n = 2 pi n / l* - shift; the moving load uses
    shift = omega / v (Eq. 11), the stationary receptance an independent wavenumber.
    """

    def __init__(self, track: Track, nt: int) -> None:
        self.track = track
        self.rail = track.rail
        self.N = track.n_supports
        self.lstar = track.period_length
        self.ls = track.sleeper_spacing
        self.lay = HarmonicLayout.make(self.N, nt)
        self.M = 2 * nt + 1
        self.k0 = 2.0 * np.pi * self.lay.n / self.lstar  # (M,)
        self.arrays = support_arrays(track.supports)
        self.ref_arrays = support_arrays([track.reference])

    def lam(self, omega: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Lambda_n (K, M)."""
        k = self.k0[None, :] - shift[:, None]
        return rail_dynamic_stiffness(self.rail, k, omega[:, None])

    def supports_G(self, omega: np.ndarray) -> np.ndarray:
        """G_i (K, N)."""
        pk, pc, ms, kb, cb = (a[None, :] for a in self.arrays)
        return support_dynamic_stiffness(pk, pc, ms, kb, cb, omega[:, None])

    def prepare(self, omega: np.ndarray, shift: np.ndarray, *, for_integral: bool = True) -> dict[str, np.ndarray]:
        """Per-node data for :meth:`apply` and :meth:`integral` (every array has the nodes on
        axis 0, so prepared data can be sliced and concatenated). With ``for_integral`` False
        the data need only serve :meth:`apply` (a kernel may then skip work)."""
        raise NotImplementedError

    def apply(self, prep: dict[str, np.ndarray], rhs: np.ndarray) -> np.ndarray:
        """Theta(omega) @ rhs at the prepared nodes; rhs (M,) -> (K, M), or (P, M) -> (K, P, M)."""
        raise NotImplementedError

    def integral(self, prep: dict[str, np.ndarray], weight: np.ndarray) -> np.ndarray:
        """sum_k weight_k Theta(omega_k) over the prepared nodes: (M, M)."""
        raise NotImplementedError

    def monitor(self, prep: dict[str, np.ndarray], column: np.ndarray) -> np.ndarray:
        """What the adaptive quadrature of theta(0) watches: Theta @ column and diag(Theta),
        (K, 2M). The diagonal is computed at no extra cost where the method allows."""
        raise NotImplementedError


def select_prepared(parts: list[dict[str, np.ndarray]], omega: np.ndarray) -> dict[str, np.ndarray]:
    """The prepared data of the nodes ``omega`` (all evaluated before) from the cache,
    gathered part by part into one new array per key (one copy).

    Parameters
    ----------
    parts : list of dict
        Outputs of :meth:`Kernel.prepare`, each with its nodes under ``"omega"`` [rad/s].
    omega : ndarray
        (K,) the nodes wanted, every one present in some part [rad/s].

    Returns
    -------
    dict
        The prepared arrays of those nodes, in the order of ``omega``.

    Raises
    ------
    SolverInvariantError
        A node of ``omega`` is in no part (a solver defect).
    """
    if len(parts) == 1 and np.array_equal(parts[0]["omega"], omega):
        return parts[0]
    all_omega = np.concatenate([p["omega"] for p in parts])
    order = np.argsort(all_omega, kind="stable")
    pos = order[np.searchsorted(all_omega, omega, sorter=order)]
    if not np.array_equal(all_omega[pos], omega):  # pragma: no cover - internal invariant
        raise SolverInvariantError("quadrature nodes missing from the kernel cache")
    starts = np.cumsum([0] + [p["omega"].size for p in parts])
    which = np.searchsorted(starts, pos, side="right") - 1  # the part of each node
    picks = [(j, np.flatnonzero(which == j)) for j in range(len(parts))]
    out = {}
    for key, first in parts[0].items():
        dest = np.empty((omega.size,) + first.shape[1:], dtype=first.dtype)
        for j, sel in picks:
            if sel.size:
                dest[sel] = parts[j][key][pos[sel] - starts[j]]
        out[key] = dest
    return out


class DenseKernel(Kernel):
    """Direct inverse of CO at every node (Eq. 26-29), for cross-checks."""

    def __init__(self, track: Track, nt: int, speed: float | None) -> None:
        super().__init__(track, nt)
        self.speed = speed
        n = self.lay.n
        # coupling C_nm = (1/l*) sum_i G_i exp(j 2 pi (m - n) i / N)   (Eq. 25, corrected sign: docs/MODEL.md)
        self.lag = np.mod(n[None, :] - n[:, None], self.N)  # (M, M): (m - n) mod N

    def matrix(self, omega: np.ndarray, shift: np.ndarray) -> np.ndarray:
        G = self.supports_G(omega)  # (K, N)
        Ghat = np.fft.ifft(G, axis=-1) * self.N  # Ghat_p = sum_i G_i exp(j 2 pi p i / N)
        C = Ghat[:, self.lag] / self.lstar
        idx = np.arange(self.M)
        C[:, idx, idx] += self.lam(omega, shift)
        return C

    def _chunks(self, K: int) -> list[slice]:
        step = max(1, int(2e7 // (self.M * self.M * 16)))
        return [slice(s, min(K, s + step)) for s in range(0, K, step)]

    def prepare(self, omega: np.ndarray, shift: np.ndarray, *, for_integral: bool = True) -> dict[str, np.ndarray]:
        return {"omega": omega, "shift": shift}

    def apply(self, prep: dict[str, np.ndarray], rhs: np.ndarray) -> np.ndarray:
        omega, shift = prep["omega"], prep["shift"]
        rhs2 = np.atleast_2d(rhs)  # (P, M)
        out = np.empty((omega.size, rhs2.shape[0], self.M), dtype=complex)
        for sl in self._chunks(omega.size):
            mat = self.matrix(omega[sl], shift[sl])
            out[sl] = np.linalg.solve(mat, np.broadcast_to(rhs2.T, (mat.shape[0],) + rhs2.T.shape)).transpose(0, 2, 1)
        return out[:, 0] if rhs.ndim == 1 else out

    def monitor(self, prep: dict[str, np.ndarray], column: np.ndarray) -> np.ndarray:
        omega, shift = prep["omega"], prep["shift"]
        out = np.empty((omega.size, 2 * self.M), dtype=complex)
        for sl in self._chunks(omega.size):
            inv = np.linalg.inv(self.matrix(omega[sl], shift[sl]))
            out[sl, : self.M] = inv @ column
            out[sl, self.M :] = np.einsum("knn->kn", inv)
        return out

    def integral(self, prep: dict[str, np.ndarray], weight: np.ndarray) -> np.ndarray:
        omega, shift = prep["omega"], prep["shift"]
        acc = np.zeros((self.M, self.M), dtype=complex)
        for sl in self._chunks(omega.size):
            inv = np.linalg.inv(self.matrix(omega[sl], shift[sl]))
            acc += np.einsum("k,knm->nm", weight[sl], inv)
        return acc


