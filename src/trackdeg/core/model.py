"""The double-periodic frequency-domain wheel/track model of Sadri, Lu & Steenbergen [1].

A Timoshenko rail on discrete pad-sleeper-ballast supports, one period of N = N1 + N2 + N3
supports repeated every l* = N l_s, and an unsprung wheel mass on a linearised Hertz spring
moving at constant speed v towards increasing support index. The contact force is l*/v
periodic, F_c(t) = sum_m F_m exp(j m Omega t) with Omega = 2 pi v / l* (Eq. 8); the rail
response is expanded in the harmonics n = -Nt..Nt of the period (Eq. 11) and the coupling of
harmonics through the supports (Eq. 25-27, with the sign of MODEL_NOTES) gives, at each
frequency omega, the matrix CO(omega) whose inverse Theta(omega) relates rail harmonics to
force harmonics (Eq. 29-30). The force harmonics follow from theta(0) = (1/2pi) int Theta
(Eq. 33-40); the energy dissipated in ballast damper i per wheel passage follows by Parseval
from the sleeper velocity spectrum (Eq. 41-42).

Conventions
-----------
- SI units everywhere; displacements positive **downward**.
- F_c = k_H (w_b(vt, t) - w_w(t)) is the force on the wheel (Eq. 2); F_0 = -Q.
- Supports at x_i = i l_s, i = 0..N-1; the wheel is at x = v t.
- Fourier transform as Eq. 10: X(omega) = int x(t) exp(-j omega t) dt.
- E_i [J] is the energy dissipated in the ballast damper of support i during one passage.

Two methods compute Theta(omega):
``dense``
    the direct inverse of the (2Nt+1)^2 matrix CO at every frequency node (Eq. 29);
``structured`` (default)
    CO = CO_u + B_D diag(G_D - G_ref) B_D^H / l*: for the reference (nominal) support the
    coupling is block-diagonal by residue class n mod N with rank-one blocks, inverted in
    closed form (Sherman-Morrison), and the supports that differ from the reference are a
    rank-|D| Woodbury update. Both give the same numbers to rounding.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from trackdeg.core import quadrature as quad
from trackdeg.core.params import DampingModel, Rail, Support, Track, Wheel, hotspot_track
from trackdeg.errors import ConvergenceWarning, ParameterError

Method = Literal["structured", "dense"]

SOLVER_VERSION = "1.0"


# --------------------------------------------------------------------------------------
# Element functions
# --------------------------------------------------------------------------------------


def rail_dynamic_stiffness(rail: Rail, wavenumber: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Dynamic stiffness of the free Timoshenko rail for a wave exp(j k x) at frequency omega,
    Lambda(k, omega) [N/m^2] (Eqs. 18-19 in [1]):

        Lambda = kAG k^2 + j k kAG Pi - rhoA omega^2,
        Pi = j k kAG / (kAG + EI k^2 - rhoI omega^2),

    i.e. Lambda = kAG k^2 (EI k^2 - rhoI omega^2) / (kAG + EI k^2 - rhoI omega^2) - rhoA omega^2.
    In the moving-frame expansion k = 2 pi n / l* - omega / v. Real for real arguments.
    """
    k2 = wavenumber * wavenumber
    om2 = omega * omega
    kag = rail.shear_stiffness
    bend = rail.bending_stiffness * k2 - rail.rotary_inertia * om2
    return kag * k2 * bend / (kag + bend) - rail.mass_per_length * om2


def _pad_and_ground(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The pad's dynamic stiffness j w c_p + k_p and the sleeper-on-ballast one
    -w^2 M_s + j w c_b + k_b [N/m] (the factors of Eqs. 21 and 41)."""
    jw = 1j * omega
    return jw * pad_damping + pad_stiffness, -(omega**2) * sleeper_mass + jw * ballast_damping + ballast_stiffness


def support_dynamic_stiffness(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> np.ndarray:
    """Dynamic stiffness of a support seen by the rail, G(omega) = R / w_b [N/m] (Eq. 21 in [1]):

        G = (j w c_p + k_p)(-w^2 M_s + j w c_b + k_b) / (-w^2 M_s + j w (c_p + c_b) + k_p + k_b).

    Arrays broadcast; ``omega`` [rad/s].
    """
    pad, ground = _pad_and_ground(pad_stiffness, pad_damping, sleeper_mass, ballast_stiffness, ballast_damping, omega)
    return pad * ground / (pad + ground)


def sleeper_transfer(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> np.ndarray:
    """Sleeper over rail displacement at a support, w_s / w_b [-] (Eq. 41 in [1] without j omega):

        T = (j w c_p + k_p) / (-w^2 M_s + j w (c_p + c_b) + k_p + k_b).
    """
    pad, ground = _pad_and_ground(pad_stiffness, pad_damping, sleeper_mass, ballast_stiffness, ballast_damping, omega)
    return pad / (pad + ground)


def _support_arrays(supports: Sequence[Support]) -> tuple[np.ndarray, ...]:
    return tuple(
        np.array([getattr(s, name) for s in supports], dtype=float)
        for name in ("pad_stiffness", "pad_damping", "sleeper_mass", "ballast_stiffness", "ballast_damping")
    )


# --------------------------------------------------------------------------------------
# Harmonic layout
# --------------------------------------------------------------------------------------


def harmonic_count(n_supports: int, sleeper_harmonics: int) -> int:
    """Nt = nh N + (N - 1) // 2: the rail harmonics -Nt..Nt keep ``nh`` sleeper-spacing
    harmonics (every residue class n mod N gets 2 nh + 1 members for odd N)."""
    return sleeper_harmonics * n_supports + (n_supports - 1) // 2


@dataclass(frozen=True)
class _Layout:
    """Index bookkeeping of the harmonics -Nt..Nt for a period of N supports."""

    n_supports: int
    nt: int
    n: np.ndarray  # (M,) harmonic numbers
    cls: np.ndarray  # (M,) residue class n mod N
    members: np.ndarray  # (N, b) harmonic positions of each class, -1 padded
    mask: np.ndarray  # (N, b) True where members is real

    @classmethod
    def make(cls, n_supports: int, nt: int) -> _Layout:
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


class _Kernel:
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
        self.lay = _Layout.make(self.N, nt)
        self.M = 2 * nt + 1
        self.k0 = 2.0 * np.pi * self.lay.n / self.lstar  # (M,)
        self.arrays = _support_arrays(track.supports)
        self.ref_arrays = _support_arrays([track.reference])

    def lam(self, omega: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Lambda_n (K, M)."""
        k = self.k0[None, :] - shift[:, None]
        return rail_dynamic_stiffness(self.rail, k, omega[:, None])

    def supports_G(self, omega: np.ndarray) -> np.ndarray:
        """G_i (K, N)."""
        return support_dynamic_stiffness(*(a[None, :] for a in self.arrays), omega[:, None])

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


def _select_prepared(parts: list[dict[str, np.ndarray]], omega: np.ndarray) -> dict[str, np.ndarray]:
    """The prepared data of the nodes ``omega`` (all evaluated before) from the cache,
    gathered part by part into one new array per key (one copy)."""
    if len(parts) == 1 and np.array_equal(parts[0]["omega"], omega):
        return parts[0]
    all_omega = np.concatenate([p["omega"] for p in parts])
    order = np.argsort(all_omega, kind="stable")
    pos = order[np.searchsorted(all_omega, omega, sorter=order)]
    if not np.array_equal(all_omega[pos], omega):  # pragma: no cover - internal invariant
        raise RuntimeError("quadrature nodes missing from the kernel cache")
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


class _DenseKernel(_Kernel):
    """Direct inverse of CO at every node (Eq. 26-29), for cross-checks."""

    def __init__(self, track: Track, nt: int, speed: float | None) -> None:
        super().__init__(track, nt)
        self.speed = speed
        n = self.lay.n
        # coupling C_nm = (1/l*) sum_i G_i exp(j 2 pi (m - n) i / N)   (Eq. 25, sign of MODEL_NOTES)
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


class _StructuredKernel(_Kernel):
    """Block-diagonal (residue class) inverse of the reference track plus a Woodbury update
    for the supports that differ from the reference.

    For the reference support alone, CO_u couples harmonic n only to m = n (mod N), with the
    rank-one block diag(Lambda) + g 1 1^T, g = G_ref / l_s. With t_n = 1 / Lambda_n,
    s_q = sum_{n in q} t_n and D_q = 1 + g s_q, Sherman-Morrison gives

        Theta_u,nn = (1 + g s_q,-n) y_n,   Theta_u,nm = -g D_q y_n y_m,   y_n = t_n / D_q,

    written (y_n = 1 / (Lambda_n (1 + g s_q,-n) + g), s_q,-n = the class sum without n)
    so that a vanishing Lambda_n (a free rail wave) causes no cancellation. The supports D
    that differ add B_D diag(dG) B_D^H / l* with B_ni = exp(-j 2 pi n i / N); Woodbury:

        Theta = Theta_u - U Z V,  U_ni = y_n exp(-j 2 pi q_n d_i / N),
        V_in = y_n exp(+j 2 pi q_n d_i / N),  Z = (l* I + dG K)^-1 dG,
        K_ik = sum_q Y_q exp(j 2 pi q (d_i - d_k) / N),  Y_q = s_q / D_q.
    """

    def __init__(self, track: Track, nt: int, speed: float | None) -> None:
        super().__init__(track, nt)
        self.speed = speed
        ref = track.reference
        self.diff = np.array([i for i, s in enumerate(track.supports) if s != ref], dtype=int)
        lay = self.lay
        self.diff_arrays = tuple(a[self.diff] for a in self.arrays)
        # where each entry of the (N, b, b) class blocks goes in the (M, M) matrix
        b = lay.members.shape[1]
        q, a, c = np.meshgrid(np.arange(self.N), np.arange(b), np.arange(b), indexing="ij")
        ok = lay.mask[q, a] & lay.mask[q, c]
        self._block_index = (lay.members[q, a][ok], lay.members[q, c][ok], np.flatnonzero(ok))
        # Phi_qi = exp(-j 2 pi q d_i / N) (N, r), and where harmonic m sits in the flattened
        # (class, member) layout: slot[m] = q_m b + a_m
        self._phic = np.exp(-2j * np.pi * np.outer(np.arange(self.N), self.diff) / self.N)
        self.phi = self._phic[lay.cls]  # (M, r): exp(-j 2 pi q_n d_i / N) per harmonic
        slot = np.empty(self.M, dtype=int)
        slot[lay.members[lay.mask]] = np.flatnonzero(lay.mask.ravel())
        self._harmonic_slot = slot
        self._full_classes = bool(lay.mask.all())
        # most supports differ (measured periods): the Woodbury core in class space (N x N)
        self._class_space = self.diff.size > self.LOW_RANK_MAX and 2 * self.diff.size >= self.N
        r = self.diff.size
        self._core_by_dft = r * (r + self.N) > 4.0 * self.N * max(np.log2(self.N), 1.0)  # see class_core
        self._diff_lag = np.mod(self.diff[:, None] - self.diff[None, :], self.N)  # (d_i - d_k) mod N
        self._circulant = np.mod(np.arange(self.N)[:, None] - np.arange(self.N)[None, :], self.N)

    def _uniform(self, omega: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per class: y (K, N, b), diagonal (K, N, b), g D (K, N), Y (K, N), g (K,)."""
        lay = self.lay
        lam = self.lam(omega, shift)  # (K, M)
        lam = np.where(lam == 0.0, 1e-300, lam)
        Gref = support_dynamic_stiffness(*self.ref_arrays, omega)  # (K,)
        g = (Gref / self.ls)[:, None, None]
        mask = lay.mask[None]
        full = self._full_classes
        if full:  # every class has b members (odd N): no padding to mask
            lam_c = lam[:, lay.members]  # (K, N, b)
            t = 1.0 / lam_c
        else:
            lam_c = np.where(mask, lam[:, np.maximum(lay.members, 0)], 1e200)  # pads decouple
            t = np.where(mask, 1.0 / lam_c, 0.0)
        # class sums without each member, from exclusive prefix and suffix sums over the b
        # members (no cancellation, unlike s - t_n), one (K, N) pass per member
        b = t.shape[-1]
        excl = np.empty_like(t)
        run = np.zeros(t.shape[:-1], dtype=t.dtype)
        for a in range(b):
            excl[..., a] = run
            run = run + t[..., a]
        s = run  # (K, N) the class sums
        run = np.zeros(t.shape[:-1], dtype=t.dtype)
        for a in range(b - 1, -1, -1):
            excl[..., a] += run
            run = run + t[..., a]
        one_g_excl = 1.0 + g * excl
        y = 1.0 / (lam_c * one_g_excl + g)
        if not full:
            y = np.where(mask, y, 0.0)
        diag = one_g_excl * y
        D = 1.0 + g[..., 0] * s
        Y = s / D
        return y, diag, g[..., 0] * D, Y, g[:, 0, 0]

    def _woodbury(self, omega: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Z (K, r, r) of the Woodbury update."""
        r = self.diff.size
        K = omega.size
        if r == 0:
            return np.zeros((K, 0, 0), dtype=complex)
        Gd = support_dynamic_stiffness(*(a[None, :] for a in self.diff_arrays), omega[:, None])
        Gref = support_dynamic_stiffness(*self.ref_arrays, omega)
        dG = Gd - Gref[:, None]  # (K, r)
        c = np.fft.ifft(Y, axis=-1) * self.N  # c_p = sum_q Y_q exp(j 2 pi q p / N)
        Kmat = c[:, self._diff_lag]  # (K, r, r)
        A = self.lstar * np.eye(r)[None] + dG[:, :, None] * Kmat
        return np.linalg.inv(A) * dG[:, None, :]  # (l* I + dG K)^-1 diag(dG)

    def _class_woodbury(self, omega: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Zhat (K, N, N) directly in class space, for periods where most supports differ.

        With every support's dG_i = G_i - G_ref (zero where it equals the reference) and the
        N-point DFT F_qi = exp(-j 2 pi q i / N), the d-space core Z = (l* I + dG K)^-1 dG,
        K = F^H diag(Y) F, transforms to Zhat = F Z F^H = N Ahat^-1 C with the circulant
        C = F diag(dG) F^-1, C_qp = ghat[(q - p) mod N], ghat = fft(dG) / N, and
        Ahat = l* I + N C diag(Y): one N x N solve per node and no 2-D DFT."""
        Ahat, C = self._class_system(omega, Y)
        return self.N * np.linalg.solve(Ahat, C)

    def _class_system(self, omega: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ahat and C (K, N, N) of :meth:`_class_woodbury`."""
        N = self.N
        G = support_dynamic_stiffness(*(a[None, :] for a in self.arrays), omega[:, None])  # (K, N)
        Gref = support_dynamic_stiffness(*self.ref_arrays, omega)
        ghat = np.fft.fft(G - Gref[:, None], axis=-1) / N
        C = ghat[:, self._circulant]  # (K, N, N)
        Ahat = C * (N * Y)[:, None, :]
        idx = np.arange(N)
        Ahat[:, idx, idx] += self.lstar
        return Ahat, C

    def _to_harmonics(self, per_class: np.ndarray) -> np.ndarray:
        """(..., N, b) in the class layout -> (..., M) per harmonic (a gather; pads dropped)."""
        lead = per_class.shape[:-2]
        return per_class.reshape(lead + (-1,))[..., self._harmonic_slot]

    def prepare(self, omega: np.ndarray, shift: np.ndarray, *, for_integral: bool = True) -> dict[str, np.ndarray]:
        y, diag, gD, Y, _ = self._uniform(omega, shift)
        # Theta_u f per class = (diag + g D y^2) f - g D y (y . f): its two per-node factors
        prep = {"omega": omega, "y": y, "diag": diag, "gD": gD, "dd": diag + gD[..., None] * y * y}
        if self._class_space:
            if for_integral:
                prep["Zhat"] = self._class_woodbury(omega, Y)
            else:  # apply only: one right-hand side per node, solved when applied
                prep["Ahat"], prep["C"] = self._class_system(omega, Y)
        elif self.diff.size:
            prep["Z"] = self._woodbury(omega, Y)
            prep["PZ"] = np.matmul(self._phic[None], prep["Z"])  # Phi Z (K, N, r), for apply and integral
        return prep

    def apply(self, prep: dict[str, np.ndarray], rhs: np.ndarray) -> np.ndarray:
        lay = self.lay
        y, dd, gD = prep["y"], prep["dd"], prep["gD"]
        rhs2 = np.atleast_2d(rhs)  # (P, M)
        f = rhs2[:, np.maximum(lay.members, 0)]  # (P, N, b)
        if not self._full_classes:
            f = np.where(lay.mask[None], f, 0.0)
        yf = np.einsum("knb,pnb->kpn", y, f)  # (K, P, N): y . f per class
        # per class the scalar multiplying y: g D (y . f), plus the Woodbury term
        # (U Z V f)_n = y_n (Phi Z Phi^H (y . f))[q_n]
        coef = gD[:, None, :] * yf
        if self._class_space and "Zhat" in prep:
            coef += np.matmul(yf, prep["Zhat"].transpose(0, 2, 1))
        elif self._class_space:
            # Zhat g = N Ahat^-1 (C g) per node and right-hand side: one LU, P solves
            cg = np.matmul(prep["C"], yf.transpose(0, 2, 1))  # (K, N, P)
            coef += (self.N * np.linalg.solve(prep["Ahat"], cg)).transpose(0, 2, 1)
        elif self.diff.size:
            vf = yf @ self._phic.conj()  # (K, P, r)
            coef += np.matmul(vf, prep["PZ"].transpose(0, 2, 1))  # (Phi Z) V f per class
        out = self._to_harmonics(dd[:, None] * f[None] - y[:, None] * coef[..., None])  # (K, P, M)
        return out[:, 0] if rhs.ndim == 1 else out

    def monitor(self, prep: dict[str, np.ndarray], column: np.ndarray) -> np.ndarray:
        # diag(Theta) = diag(Theta_u) - y_n^2 Zhat[q_n, q_n]: the same quantity the dense method
        # watches, so both methods refine the frequency panels alike
        diag = prep["diag"]
        if "Zhat" in prep:
            zdiag = np.einsum("kqq->kq", prep["Zhat"])
        elif self.diff.size:
            # (Phi Z Phi^H)[q, q] = sum_ij Phi[q, i] Z[i, j] conj(Phi[q, j])
            zdiag = (prep["PZ"] * self._phic.conj()[None]).sum(axis=-1)
        else:
            zdiag = None
        if zdiag is not None:
            diag = diag - prep["y"] ** 2 * zdiag[..., None]
        return np.concatenate([self.apply(prep, column), self._to_harmonics(diag)], axis=1)

    #: Up to this many differing supports the Woodbury part of the theta(0) integral is one
    #: (M x K r)(K r x M) matrix product; above it the class-pair form (K N^2 b^2 operations,
    #: independent of r) wins: crossover at r = 12 for N = 33 and 12-16 for N = 60 on the
    #: development machine (``benchmarks/bench_kernel.py``).
    LOW_RANK_MAX = 11

    def class_core(self, prep: dict[str, np.ndarray]) -> np.ndarray:
        """Zhat (K, N, N) = Phi Z Phi^H with Phi_qi = exp(-j 2 pi q d_i / N): the Woodbury
        core in class space, (U Z V)_nm = y_n y_m Zhat[q_n, q_m]. For few differing supports
        two thin products (K N r (r + N) operations), for many a 2-D DFT of Z scattered onto
        the period (K N^2 log N)."""
        if "Zhat" in prep:
            return prep["Zhat"]
        Z = prep["Z"]
        K, r = Z.shape[0], self.diff.size
        N = self.N
        if not self._core_by_dft:
            return (prep["PZ"].reshape(K * N, r) @ self._phic.conj().T).reshape(K, N, N)
        full = np.zeros((K, N, N), dtype=complex)
        full[:, self.diff[:, None], self.diff[None, :]] = Z
        return np.fft.ifft(np.fft.fft(full, axis=1), axis=2) * N  # (K, q, p)

    def integral(self, prep: dict[str, np.ndarray], weight: np.ndarray) -> np.ndarray:
        y, diag, gD = prep["y"], prep["diag"], prep["gD"]
        K, N, b = y.shape
        r = self.diff.size
        # reference part per class q: sum_k w_k Theta_u,k[q] = -sum_k w_k g D y_a y_c off the
        # diagonal, sum_k w_k diag on it: (N, b, b)
        wy = weight[:, None, None] * y  # (K, N, b)
        blocks = -np.matmul(y.transpose(1, 2, 0), (gD[:, :, None] * wy).transpose(1, 0, 2))
        ia = np.arange(b)
        blocks[:, ia, ia] = np.tensordot(weight, diag, axes=(0, 0))
        if r > self.LOW_RANK_MAX:
            # many differing supports: per class pair (q, p) the Woodbury part
            # -sum_k w_k y_k[q, a] Zhat_k[q, p] y_k[p, c], one (b x K)(K x N b) product per q
            zt = np.ascontiguousarray(self.class_core(prep).transpose(1, 0, 2))  # (q, K, p)
            wyt = np.ascontiguousarray(wy.transpose(1, 2, 0))  # (q, a, K)
            full = np.empty((N, b, N * b), dtype=complex)
            for q in range(N):
                np.matmul(wyt[q], (zt[q][:, :, None] * y).reshape(K, N * b), out=full[q])
            full = -full.reshape(N, b, N, b)
            iq = np.arange(N)
            full[iq, :, iq, :] += blocks
            return full.reshape(N * b, N * b)[np.ix_(self._harmonic_slot, self._harmonic_slot)]
        acc = np.zeros((self.M, self.M), dtype=complex)
        rows, cols, src = self._block_index
        acc[rows, cols] = blocks.reshape(-1)[src]
        if r:
            # few: sum_k w_k (U_k Z_k)(V_k) as one (M x K r)(K r x M) product (BLAS-bound)
            yh = self._to_harmonics(y)
            # U_k Z_k = y_n (Phi Z_k)[q_n, :]: the (N r) product per node, then gathered by class
            pz = prep["PZ"][:, self.lay.cls, :]  # (K, M, r)
            L = np.ascontiguousarray(((weight[:, None] * yh)[:, :, None] * pz).transpose(1, 0, 2))  # (M, K, r)
            R = yh[:, None, :] * self.phi.conj().T[None, :, :]  # (K, r, M)
            acc -= L.reshape(self.M, K * r) @ R.reshape(K * r, self.M)
        return acc


def _kernel(track: Track, nt: int, speed: float | None, method: Method) -> _Kernel:
    if method == "dense":
        return _DenseKernel(track, nt, speed)
    if method == "structured":
        return _StructuredKernel(track, nt, speed)
    raise ParameterError("method", f"unknown method {method!r}; valid: structured, dense")


# --------------------------------------------------------------------------------------
# Settings and results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of :func:`solve`.

    Attributes
    ----------
    tolerance : float
        Target relative error on every E_i [-] (default 0.5 %).
    harmonics : int or None
        Sleeper-spacing harmonics nh >= 1 kept (Nt = nh N + (N-1)//2). ``None`` chooses nh
        automatically: nh = 1, 2, ... until the estimated truncation error plus the
        quadrature error is within the tolerance. A pinned nh is not checked for truncation
        (``settings["truncation_error"]`` is None): nh = 1 is validated within 0.4 % of nh = 8
        on the Table 1 track (tests/test_model.py, tests/test_validation.py).
    max_harmonics : int
        Upper bound of the automatic choice.
    quadrature_tolerance : float or None
        Relative tolerance of the frequency integrals; default tolerance / 50.
    method : {"structured", "dense"}
        How Theta(omega) is computed (same numbers; dense is for cross-checks).
    history_points : int
        Samples of the contact-force history over one period and of the support histories.
    histories : bool
        Compute the rail/sleeper displacement histories at the supports (for replay).
    """

    tolerance: float = 0.005
    harmonics: int | None = None
    max_harmonics: int = 6
    quadrature_tolerance: float | None = None
    method: Method = "structured"
    history_points: int = 128
    histories: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and 0.0 < self.tolerance < 0.5):
            raise ParameterError("tolerance", f"must be in (0, 0.5), got {self.tolerance}")
        if self.harmonics is not None and self.harmonics < 1:
            raise ParameterError("harmonics", f"must be >= 1 (nh = 0 keeps no sleeper harmonic), got {self.harmonics}")
        if self.method not in ("structured", "dense"):
            raise ParameterError("method", f"unknown method {self.method!r}; valid: structured, dense")

    @property
    def quad_rtol(self) -> float:
        return self.quadrature_tolerance if self.quadrature_tolerance is not None else self.tolerance / 50.0


@dataclass(frozen=True)
class Result:
    """The solution of one wheel passage over one period of the track.

    Attributes
    ----------
    energy : ndarray
        (N,) E_i, energy dissipated in the ballast damper of support i per wheel passage [J]
        (Eq. 42 by Parseval); index 0 = first support of N1.
    dd : ndarray
        (N-1,) differential dissipation DD_i = E_{i+1} - E_i [J] (Eq. 45).
    mdd : float
        MDD = max |DD_i| [J] (Eq. 44).
    mdd_index : int
        The 0-based i of the largest |DD_i|: the hotspot lies between supports i and i+1.
    rms : float
        RMS of E_i over the whole period (Eq. 43 with N_e = N) [J].
    rms_dd : float
        RMS of DD_i over the N-1 differences (Eq. 46) [J].
    dd_degraded : float
        DD between the last degraded support and the one after it [J] (measure (d) of §3.3);
        NaN if the track has no degraded support.
    uniform_energy : float
        E per support of the uniform track of the reference support, same settings [J].
    speed : float
        v [m/s].
    harmonics : ndarray
        (M,) harmonic numbers m = -Nt..Nt.
    contact_force_harmonics : ndarray
        (M,) complex F_m [N] (Eq. 8); F_0 = -Q.
    contact_force_time : ndarray
        (T,) times over one period l*/v [s], wheel at x = v t.
    contact_force : ndarray
        (T,) F_c(t), force on the wheel [N] (negative = compression).
    static_deflection : float
        Mean rail deflection under the wheel [m], positive downward.
    history_time : ndarray
        (T,) time relative to the wheel passing each support [s].
    rail_displacement : ndarray
        (N, T) rail displacement at each support vs history_time [m], positive downward.
    sleeper_displacement : ndarray
        (N, T) sleeper displacement at each support [m], positive downward.
    converged : bool
        Whether the error estimate met the tolerance and, for a hotspot period, the end
        supports are within the tolerance of the uniform track (§3.2; else the period is too
        short for the defect's influence to vanish).
    error_estimate : float
        Estimated relative error on the E_i: quadrature plus, where estimated (automatic
        harmonics), harmonic truncation [-].
    settings : dict
        The numerical settings used (method, nh, Nt, nodes, tolerances, errors).
    """

    energy: np.ndarray
    dd: np.ndarray
    mdd: float
    mdd_index: int
    rms: float
    rms_dd: float
    dd_degraded: float
    uniform_energy: float
    speed: float
    harmonics: np.ndarray
    contact_force_harmonics: np.ndarray
    contact_force_time: np.ndarray
    contact_force: np.ndarray
    static_deflection: float
    history_time: np.ndarray
    rail_displacement: np.ndarray
    sleeper_displacement: np.ndarray
    converged: bool
    error_estimate: float
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The JSON form used by ``trackdeg solve --json`` (keys are a contract)."""
        return {
            "energy_J": self.energy.tolist(),
            "dd_J": self.dd.tolist(),
            "rms_J": self.rms,
            "rms_dd_J": self.rms_dd,
            "mdd_J": self.mdd,
            "mdd_index": self.mdd_index,
            "uniform_energy_J": self.uniform_energy,
            "converged": self.converged,
            "settings": {**self.settings, "error_estimate": self.error_estimate},
        }


def indicators(energy: np.ndarray) -> tuple[np.ndarray, float, int, float, float]:
    """DD_i (Eq. 45), MDD and its index (Eq. 44), RMS over all supports (Eq. 43) and RMS(DD)
    (Eq. 46) of the per-support energies ``energy`` [J]."""
    energy = np.asarray(energy, dtype=float)
    dd = np.diff(energy)
    if dd.size:
        idx = int(np.argmax(np.abs(dd)))
        mdd = float(abs(dd[idx]))
        rms_dd = float(np.sqrt(np.mean(dd**2)))
    else:
        idx, mdd, rms_dd = 0, 0.0, 0.0
    rms = float(np.sqrt(np.mean(energy**2)))
    return dd, mdd, idx, rms, rms_dd


# --------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------


def _check_speed(track: Track, speed: float) -> None:
    if not math.isfinite(speed) or speed <= 0.0:
        raise ParameterError("speed", f"must be > 0, got {speed!r} m/s")
    vcr = track.critical_speed()
    if speed >= vcr:
        raise ParameterError(
            "speed",
            f"{speed * 3.6:.1f} km/h is at or above the track's critical speed "
            f"(estimate {vcr * 3.6:.0f} km/h); the model is not valid there",
        )


#: Initial panels of the frequency quadrature: the linear part's step in units of
#: max(Omega, v beta / 2) and the geometric ratio above it. Measured on the nominal hotspot
#: (10/100/300 km/h): the adaptive rule then meets its tolerance with ~350 nodes, and the
#: energies agree with a 1e-9 run to ~2e-9 (the GK error estimate is far more pessimistic).
PANEL_STEP = 6.0
PANEL_RATIO = 1.5


def _initial_panels(fmap: quad.FrequencyMap, speed: float, track: Track, nt: int) -> np.ndarray:
    """Initial panels in tau: fine where the moving-load harmonics live (omega <~ (Nt+1) Omega
    plus the quasi-static width), geometric above up to the cut-off, a few tail panels."""
    omega_c = fmap.omega_c
    Omega = 2.0 * np.pi * speed / track.period_length
    k_s = track.reference.static_stiffness / track.sleeper_spacing
    beta = (k_s / (4.0 * track.rail.bending_stiffness)) ** 0.25
    width = speed * beta  # quasi-static peak width [rad/s]
    om_h = min((nt + 1) * Omega + 4.0 * width, omega_c)
    step = PANEL_STEP * max(Omega, 0.5 * width)
    lin = np.arange(0.0, om_h, step)
    geo = om_h * PANEL_RATIO ** np.arange(1, 400)
    geo = geo[geo < omega_c]
    pts = np.unique(np.concatenate([lin, [om_h], geo, [omega_c]]))
    tau = pts / omega_c
    tail = 1.0 + np.array([0.0, 0.5, 0.75, 0.875, 0.9375, 1.0])
    tau = np.concatenate([tau[tau < 1.0], tail])
    return np.stack([tau[:-1], tau[1:]], axis=1)


@dataclass(frozen=True)
class _Pass:
    energy: np.ndarray
    F: np.ndarray
    theta0: np.ndarray
    quad_theta: quad.Quadrature
    quad_energy: quad.Quadrature
    quad_error: float
    quad_converged: bool
    nt: int
    rail_spectrum: np.ndarray  # (K, N) w_b(x_i, omega) at the energy rule's nodes [m s]
    uniform_energy: float | None  # E of the reference support's uniform track [J], if computed


def _contact_force(theta0: np.ndarray, n: np.ndarray, wheel: Wheel, speed: float, Omega: float) -> np.ndarray:
    """Contact-force harmonics F_m [N] from theta(0) over the harmonics ``n`` (Eqs. 36-40):
    H f = (Q/v) theta*, h_mn = theta_mn(0)/v + delta_mn (1/k_H - 1/(m_w (m Omega)^2)), F_0 = -Q."""
    Q = wheel.static_load
    nz = n != 0
    m_nz = n[nz].astype(float)
    H = theta0[np.ix_(nz, nz)] / speed
    H[np.diag_indices_from(H)] += 1.0 / wheel.contact_stiffness - 1.0 / (wheel.unsprung_mass * (m_nz * Omega) ** 2)
    F = np.empty(n.size, dtype=complex)
    zero = int(np.flatnonzero(~nz)[0])
    F[nz] = np.linalg.solve(H, (Q / speed) * theta0[nz, zero])
    F[~nz] = -Q
    return F


def _uniform_class(prep: dict[str, np.ndarray], b0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y, diagonal and g D of residue class 0 (the harmonics n = 0 mod N), which alone carry
    the uniform track of the reference support: (K, b0), (K, b0), (K,)."""
    return prep["y"][:, 0, :b0], prep["diag"][:, 0, :b0], prep["gD"][:, 0]


def _apply_class(y: np.ndarray, diag: np.ndarray, gD: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Theta_u f within one class (Sherman-Morrison form of :class:`_StructuredKernel`)."""
    yf = y @ f
    return diag * f[None, :] - gD[:, None] * y * (yf[:, None] - y * f[None, :])


def _solve_fixed(
    track: Track, wheel: Wheel, speed: float, nh: int, settings: SolverSettings, with_uniform: bool = False
) -> _Pass:
    """One solution at a fixed harmonic count nh.

    With ``with_uniform`` (structured method, N > 1) the uniform track of the reference
    support is solved on the same nodes at almost no cost: only residue class 0 of the
    reference part is excited by it, and that class is the one-support model."""
    N = track.n_supports
    nt = harmonic_count(N, nh)
    kern = _kernel(track, nt, speed, settings.method)
    M = kern.M
    lstar = track.period_length
    Omega = 2.0 * np.pi * speed / lstar
    rtol = settings.quad_rtol
    omega_c = max(3.0 * (nt + 1) * Omega, 2.0 * np.pi * 2500.0)
    fmap = quad.FrequencyMap(omega_c)
    panels = _initial_panels(fmap, speed, track, nt)

    # --- pass 1: theta(0), driven by the static column of Theta and the per-harmonic diagonal
    n = kern.lay.n
    probe = np.zeros(M, dtype=complex)
    probe[nt] = 1.0
    cache: list[dict[str, np.ndarray]] = []

    def f_probe(om: np.ndarray) -> np.ndarray:
        prep = kern.prepare(om, om / speed)
        cache.append(prep)
        return kern.monitor(prep, probe)

    _, q1, ok1 = quad.adaptive(f_probe, panels, fmap, rtol, per_component=False)
    prep1 = _select_prepared(cache, q1.omega)
    A = kern.integral(prep1, q1.weight)
    # Theta(-omega) = P conj(Theta(omega)) P, P flips m -> -m  (real-signal symmetry)
    theta0 = (A + np.conj(A[::-1, ::-1])) / (2.0 * np.pi)

    # --- contact force harmonics, Eqs. 36-40
    F = _contact_force(theta0, n, wheel, speed, Omega)
    uni = with_uniform and isinstance(kern, _StructuredKernel) and N > 1
    if uni:
        lay = kern.lay
        b0 = int(lay.mask[0].sum())
        pos0 = lay.members[0][:b0]  # harmonics n = 0 mod N, ascending
        y0, d0, gD0 = _uniform_class(prep1, b0)
        A0 = -np.einsum("k,ka,kb->ab", q1.weight * gD0, y0, y0)
        A0[np.diag_indices(b0)] = q1.weight @ d0
        theta_u = (A0 + np.conj(A0[::-1, ::-1])) / (2.0 * np.pi)
        F_u = _contact_force(theta_u, n[pos0], wheel, speed, Omega)
        ref = kern.ref_arrays

    # --- pass 2: E_i = (c_b,i / pi) int_0^inf |v_s,i|^2 d omega  (Eq. 41-42, Parseval)
    pk, pc, ms, bk, bc = kern.arrays
    expo = np.exp(2j * np.pi * np.outer(n, np.arange(N)) / N)  # (M, N): sum_m exp(j 2 pi m i / N)
    spectra: list[dict[str, np.ndarray]] = []

    def f_energy(om: np.ndarray) -> np.ndarray:
        prep = prep1 if np.array_equal(om, q1.omega) else kern.prepare(om, om / speed, for_integral=False)
        # w_b(x_i, omega) = -(1/v) sum_m exp(j 2 pi m i/N) (Theta F)_m, without exp(-j omega x_i/v)
        wb = -(kern.apply(prep, F) @ expo) / speed
        spectra.append({"omega": om, "wb": wb})
        T = sleeper_transfer(pk, pc, ms, bk, bc, om[:, None])
        vs = 1j * om[:, None] * T * wb
        out = (np.abs(vs) ** 2) * (bc / np.pi)[None, :]
        if uni:
            # the uniform track: every support sees -(1/v) sum_{m in class 0} (Theta_u F_u)_m
            wb_u = -_apply_class(*_uniform_class(prep, b0), F_u).sum(axis=1) / speed
            vs_u = 1j * om * sleeper_transfer(*ref, om) * wb_u
            out = np.concatenate([out, ((np.abs(vs_u) ** 2) * (ref[4] / np.pi))[:, None]], axis=1)
        return out

    energy, q2, ok2 = quad.adaptive(f_energy, q1.panels, fmap, rtol, per_component=True)
    energy = np.real(energy)
    e_uni = float(energy[N]) if uni else None
    wb_final = _select_prepared(spectra, q2.omega)["wb"]
    return _Pass(energy[:N], F, theta0, q1, q2, max(q1.error, q2.error), ok1 and ok2, nt, wb_final, e_uni)


#: Safety factor on the 1/Nt extrapolation of the harmonic truncation error. Measured on
#: the nominal track with r = 0.25 against nh = 8: the plain 1/Nt estimate of the nh = 2
#: error was 0.74x (100 km/h) to 1.6x (300 km/h) the true error; 2 keeps it conservative.
TRUNCATION_SAFETY = 2.0


def truncation_error(e_prev: np.ndarray, nt_prev: int, e: np.ndarray, nt: int) -> float:
    """Estimated relative harmonic-truncation error of ``e`` (computed with Nt = ``nt``) from
    the previous harmonic count: the error falls like ~1/Nt (MODEL_NOTES), so
    err(Nt) ~ |E(Nt) - E(Nt_prev)| Nt_prev / (Nt - Nt_prev), times TRUNCATION_SAFETY;
    the max over supports, relative to each support's energy."""
    rel = np.max(np.abs(e - e_prev) / np.maximum(np.abs(e), 1e-12 * np.max(np.abs(e))))
    return float(TRUNCATION_SAFETY * rel * nt_prev / (nt - nt_prev))


def _phasors(omega: np.ndarray, t: np.ndarray) -> np.ndarray:
    """exp(j omega_k t_l) (K, T) for an evenly spaced ``t``, as exp(j omega (t_0 + 16 i dt)) times
    exp(j omega j dt) with l = 16 i + j: 1/5 of the complex exponentials of the direct outer
    product. The phases omega t reach ~1e5 rad, so both forms carry that argument's rounding
    (~1e-11); they differ by ~4e-11 absolute."""
    n = t.size
    if n < 32:
        return np.exp(1j * np.outer(omega, t))
    dt = (t[-1] - t[0]) / (n - 1)
    block = 16
    coarse = np.exp(1j * np.outer(omega, t[0] + block * dt * np.arange(-(-n // block))))  # (K, I)
    fine = np.exp(1j * np.outer(omega, dt * np.arange(block)))  # (K, 16)
    return (coarse[:, :, None] * fine[:, None, :]).reshape(omega.size, -1)[:, :n]


def _histories(track: Track, speed: float, p: _Pass, n_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rail and sleeper displacement at every support vs time relative to the wheel passing
    it, w(t) = (1/pi) Re int_0^inf w(omega) exp(j omega t) d omega, on the energy rule
    (nodes above the response band are dropped: their oscillating phase would only alias)."""
    q = p.quad_energy
    keep = q.omega < 4.0 * (p.nt + 1) * 2.0 * np.pi * speed / track.period_length + 2.0 * np.pi * 3000.0
    om, w = q.omega[keep], q.weight[keep]
    wb = p.rail_spectrum[keep]  # (K, N)
    T = sleeper_transfer(*_support_arrays(track.supports), om[:, None])
    half = 0.5 * track.period_length / speed
    t = np.linspace(-half, half, n_points)
    ph = _phasors(om, t) * (w / np.pi)[:, None]  # (K, T)
    rail = np.real(wb.T @ ph)
    sleeper = np.real((wb * T).T @ ph)
    return t, rail, sleeper


def uniform_energy(track: Track, wheel: Wheel, speed: float, settings: SolverSettings | None = None) -> float:
    """E per support of the uniform track of ``track.reference`` [J] (one-support period,
    which a uniform N-support period equals exactly). Cached on its (frozen) inputs: sweeps,
    calibrations and hotspots on the same nominal track share it; ``uniform_energy.cache_clear``
    via :func:`clear_caches`."""
    settings = settings or SolverSettings()
    return _uniform_energy_cached(track.rail, track.sleeper_spacing, track.reference, wheel, speed, settings)


@functools.lru_cache(maxsize=4096)
def _uniform_energy_cached(
    rail: Rail, spacing: float, support: Support, wheel: Wheel, speed: float, settings: SolverSettings
) -> float:
    base = Track(rail, spacing, (support,), support)
    return float(solve(base, wheel, speed, settings, _with_uniform=False).energy[0])


def _uniform_settings(settings: SolverSettings, nh: int) -> SolverSettings:
    """The settings of the uniform-track reference solve that goes with ``settings`` at nh."""
    return SolverSettings(
        tolerance=settings.tolerance,
        harmonics=nh,
        quadrature_tolerance=settings.quadrature_tolerance,
        method=settings.method,
        histories=False,
    )


def clear_caches() -> None:
    """Forget cached uniform-track energies and network section lengths (benchmarks measure
    cold solves)."""
    _uniform_energy_cached.cache_clear()
    _NETWORK_LENGTHS.clear()


def solve(
    track: Track,
    wheel: Wheel,
    speed: float,
    settings: SolverSettings | None = None,
    *,
    _with_uniform: bool = True,
) -> Result:
    """Energy dissipated in every ballast damper of one period per wheel passage.

    Parameters
    ----------
    track : Track
        One period of supports (x_i = i l_s); the wheel runs towards increasing i.
    wheel : Wheel
        Unsprung mass [kg], static load Q [N], contact stiffness k_H [N/m].
    speed : float
        v [m/s], 0 < v < the track's critical speed.
    settings : SolverSettings

    Returns
    -------
    Result
        E_i [J] and the indicators of §3.3 in [1]; ``converged`` False (and a
        :class:`ConvergenceWarning`) when the error estimate exceeds the tolerance.

    Notes
    -----
    Implements Eqs. 8-42 of [1] with the corrections of MODEL_NOTES: the Dirac-comb phase
    exp(j 2 pi (m - n) i / N) in Eq. 25/27, exp(-j omega l*/v) in Eq. 9, the m in Eq. 8.
    The frequency integrals run over omega >= 0 using Theta(-omega) = P conj(Theta) P.
    """
    settings = settings or SolverSettings()
    _check_speed(track, speed)
    tol = settings.tolerance
    if settings.harmonics is not None:
        p = _solve_fixed(track, wheel, speed, settings.harmonics, settings, _with_uniform)
        trunc_err = float("nan")
    else:
        prev = _solve_fixed(track, wheel, speed, 1, settings)
        nh = 2
        while True:
            p = _solve_fixed(track, wheel, speed, nh, settings, _with_uniform)
            trunc_err = truncation_error(prev.energy, prev.nt, p.energy, p.nt)
            if trunc_err + p.quad_error <= tol or nh >= settings.max_harmonics:
                break
            prev, nh = p, nh + 1
    error = (trunc_err if math.isfinite(trunc_err) else 0.0) + p.quad_error
    converged = p.quad_converged and error <= tol
    problems = [] if converged else [f"error estimate {error:.2g} above tolerance {tol:g}"]
    energy = p.energy
    dd, mdd, idx, rms, rms_dd = indicators(energy)
    dd_deg = float(dd[max(track.degraded)]) if track.degraded and max(track.degraded) < dd.size else float("nan")

    n = np.arange(-p.nt, p.nt + 1)
    Omega = 2.0 * np.pi * speed / track.period_length
    tc = np.linspace(0.0, track.period_length / speed, settings.history_points, endpoint=False)
    force = np.real(np.exp(1j * np.outer(tc, n) * Omega) @ p.F)
    static_deflection = float(np.real(-(p.theta0[p.nt, :] @ p.F) / speed))
    if settings.histories:
        th, rail_h, sleeper_h = _histories(track, speed, p, settings.history_points)
    else:
        th, rail_h, sleeper_h = np.zeros(0), np.zeros((track.n_supports, 0)), np.zeros((track.n_supports, 0))
    if p.uniform_energy is not None:
        e_uni = p.uniform_energy
    elif _with_uniform:
        nh = int((p.nt - (track.n_supports - 1) // 2) // track.n_supports)
        e_uni = uniform_energy(track, wheel, speed, _uniform_settings(settings, nh))
    else:
        e_uni = float(np.mean(energy))
    # §3.2: in a hotspot period the ends must be back at the uniform-track level
    ends_nominal = track.supports[0] == track.reference and track.supports[-1] == track.reference
    end_dev = None
    if _with_uniform and ends_nominal and not track.is_uniform:
        end_dev = float(max(abs(energy[0] / e_uni - 1.0), abs(energy[-1] / e_uni - 1.0)))
        if end_dev > tol:
            converged = False
            problems.append(f"the period is too short: the end supports are {end_dev:.2%} off the uniform "
                            f"track (tolerance {tol:g}); lengthen N1/N3 (§3.2)")
    nh_used = (p.nt - (track.n_supports - 1) // 2) // track.n_supports
    info = {
        "method": settings.method,
        "sleeper_harmonics": int(nh_used),
        "harmonics_nt": int(p.nt),
        "tolerance": tol,
        "quadrature_tolerance": settings.quad_rtol,
        "quadrature_error": p.quad_error,
        "truncation_error": None if not math.isfinite(trunc_err) else trunc_err,
        "end_deviation": end_dev,
        "frequency_nodes_theta": int(p.quad_theta.omega.size),
        "frequency_nodes_energy": int(p.quad_energy.omega.size),
        "n1": int(min(track.degraded)) if track.degraded else None,
        "n2": len(track.degraded),
        "n3": int(track.n_supports - 1 - max(track.degraded)) if track.degraded else None,
        "n_supports": track.n_supports,
        "solver_version": SOLVER_VERSION,
    }
    if not converged:
        warnings.warn(
            f"solution at {speed * 3.6:.1f} km/h not converged: {'; '.join(problems)}; "
            "result flagged converged=False",
            ConvergenceWarning,
            stacklevel=2,
        )
    return Result(
        energy=energy,
        dd=dd,
        mdd=mdd,
        mdd_index=idx,
        rms=rms,
        rms_dd=rms_dd,
        dd_degraded=dd_deg,
        uniform_energy=e_uni,
        speed=speed,
        harmonics=n,
        contact_force_harmonics=p.F,
        contact_force_time=tc,
        contact_force=force,
        static_deflection=static_deflection,
        history_time=th,
        rail_displacement=rail_h,
        sleeper_displacement=sleeper_h,
        converged=converged,
        error_estimate=error,
        settings=info,
    )


# --------------------------------------------------------------------------------------
# Section lengths N1, N3 by the convergence criterion of §3.2
# --------------------------------------------------------------------------------------


def _initial_lengths(speed: float) -> tuple[int, int]:
    """A generous trial N1, N3 [-]: the wake behind a defect lengthens with speed."""
    kmh = round(speed * 3.6, 6)  # round: 300/3.6*3.6 is not 300
    return 10, 15 + int(math.ceil(kmh / 6.0))


#: Largest period the calibration will propose [supports].
MAX_CALIBRATED_SUPPORTS = 241


def calibrate_section_lengths(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
    settings: SolverSettings | None = None,
    max_iterations: int = 6,
) -> tuple[int, int]:
    """N1 and N3 [-] for a hotspot of degraded supports with stiffness ratios ``ratios``.

    The convergence criterion of §3.2 in [1]: the influence of the non-uniformity has
    vanished at both extremities of the period, i.e. E at the first and the last support is
    within ``tolerance`` of the uniform-track value. Here half of it (a margin for a final
    solve at more harmonics), and read off one long trial period: the influence extends
    upstream to the farthest support before the defect, and downstream to the farthest one
    after it, that is off the uniform value by more than that; N1 and N3 reach one support
    beyond (the wake oscillates, so it is its farthest excursion that counts, not the last
    support). The trial period (:func:`_initial_lengths`) grows x1.5 until its own ends are
    clean; the chosen lengths are then verified by a solve. Warns (ConvergenceWarning) and
    returns the best lengths found if ``max_iterations`` trials or MAX_CALIBRATED_SUPPORTS do
    not suffice.
    """
    settings = settings or SolverSettings(harmonics=1, tolerance=tolerance, histories=False)
    ratios = [float(r) for r in ratios]
    n2 = len(ratios)
    target = 0.5 * tolerance
    base = Track(rail, sleeper_spacing, (nominal,), nominal)
    e_uni = uniform_energy(base, wheel, speed, _uniform_settings(settings, settings.harmonics or 1))

    def deviation(n1: int, n3: int) -> np.ndarray:
        track = hotspot_track(rail, nominal, ratios, n1, n3, sleeper_spacing, damping_model)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            energy = solve(track, wheel, speed, settings, _with_uniform=False).energy
        return np.abs(energy - e_uni) / e_uni

    # 1. a trial period long enough that its own ends are clean
    t1, t3 = _initial_lengths(speed)
    for _ in range(max_iterations):
        dev = deviation(t1, t3)
        if dev[0] <= target and dev[-1] <= target:
            break
        if t1 + t3 + n2 >= MAX_CALIBRATED_SUPPORTS:
            warnings.warn(
                f"N1/N3 calibration did not converge at {speed * 3.6:.0f} km/h within "
                f"{MAX_CALIBRATED_SUPPORTS} supports; using N1={t1}, N3={t3}",
                ConvergenceWarning,
                stacklevel=2,
            )
            return t1, t3
        t1 = int(math.ceil(1.5 * t1))
        t3 = min(int(math.ceil(1.5 * t3)), MAX_CALIBRATED_SUPPORTS - n2 - t1)
    # 2. the influence's extents read off it: one clean support beyond the farthest excursion
    off_up = np.flatnonzero(dev[:t1] > target)
    off_down = np.flatnonzero(dev[t1 + n2 :] > target)
    n1 = max(2, t1 - int(off_up[0]) + 1) if off_up.size else 2
    n3 = max(3, int(off_down[-1]) + 2) if off_down.size else 3
    # 3. verified on the short period (the periodic images now overlap a little)
    for _ in range(8):
        if n1 >= t1 and n3 >= t3:
            break
        end = deviation(n1, n3)
        if end[0] <= target and end[-1] <= target:
            return n1, n3
        if end[-1] > target:
            n3 = min(int(math.ceil(1.2 * n3)) + 1, t3)
        if end[0] > target:
            n1 = min(n1 + 1 + n1 // 4, t1)
    return t1, t3


def _quantise_down(value: float, step: float) -> float:
    """``value`` rounded down to a relative (log-scale) grid of ratio 1 + step (a softer
    subgrade has the longer wake, so rounding down is the conservative side)."""
    return float(math.exp(math.floor(math.log(value) / math.log1p(step) + 1e-9) * math.log1p(step)))


#: Network section lengths already calibrated, by quantised key (:func:`network_lengths_key`).
_NETWORK_LENGTHS: dict[tuple, tuple[int, int]] = {}


def network_lengths_key(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
) -> tuple:
    """The quantised calibration key of :func:`network_section_lengths`: the nominal ballast
    stiffness rounded down on a 20 % grid, the hotspot as N2 supports all at its smallest r
    rounded down to 0.1 (the most severe support sets the longest wake), the speed rounded up to
    20 km/h, everything else to 3 significant digits (so float noise cannot defeat the cache)."""

    def sig3(x: float) -> float:
        return float(f"{x:.3g}")

    kb = _quantise_down(nominal.ballast_stiffness, 0.20) if nominal.ballast_stiffness > 0 else 0.0
    damping_ratio = nominal.ballast_damping / nominal.ballast_stiffness if nominal.ballast_stiffness > 0 else 0.0
    q_nominal = Support(sig3(nominal.pad_stiffness), sig3(nominal.pad_damping), sig3(nominal.sleeper_mass), kb,
                        kb * sig3(damping_ratio))
    r_min = min((float(r) for r in ratios), default=1.0)
    q_ratios = (max(0.0, math.floor(r_min / 0.1 + 1e-9) * 0.1),) * len(ratios)
    q_speed = math.ceil(round(speed * 3.6, 6) / 20.0) * 20.0 / 3.6
    return (rail, q_nominal, q_ratios, wheel, q_speed, sleeper_spacing, damping_model, tolerance)


def lengths_for_key(key: tuple) -> tuple[int, int]:
    """:func:`calibrate_section_lengths` of a :func:`network_lengths_key` (picklable, for pools)."""
    rail, nominal, ratios, wheel, speed, spacing, damping_model, tolerance = key
    return calibrate_section_lengths(rail, nominal, ratios, wheel, speed, sleeper_spacing=spacing,
                                     damping_model=damping_model, tolerance=tolerance)


def prime_network_lengths(keys: Sequence[tuple], mapper: Callable | None = None) -> int:
    """Calibrate the keys not yet known, with ``mapper(func, keys)`` (e.g. a process pool's or
    a Dask client's map; default the builtin), and remember them; returns how many were new."""
    missing = [k for k in dict.fromkeys(keys) if k not in _NETWORK_LENGTHS]
    results = (mapper or map)(lengths_for_key, missing)
    for k, v in zip(missing, results, strict=True):
        _NETWORK_LENGTHS[k] = (int(v[0]), int(v[1]))
    return len(missing)


def network_section_lengths(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
) -> tuple[int, int]:
    """:func:`calibrate_section_lengths` for the thousands of hotspots of a network, cached on
    the quantised :func:`network_lengths_key`. The lengths are then those of a slightly more
    severe hotspot at a slightly higher speed; :func:`solve`'s own end check verifies them when
    the section is evaluated (converged=False and a warning if they do not hold).
    :func:`prime_network_lengths` fills the cache in parallel beforehand."""
    key = network_lengths_key(rail, nominal, ratios, wheel, speed, sleeper_spacing=sleeper_spacing,
                              damping_model=damping_model, tolerance=tolerance)
    if key not in _NETWORK_LENGTHS:
        _NETWORK_LENGTHS[key] = lengths_for_key(key)
    return _NETWORK_LENGTHS[key]


def solve_hotspot(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    n1: int | None = None,
    n3: int | None = None,
    damping_model: DampingModel = "constant_ratio",
    settings: SolverSettings | None = None,
) -> Result:
    """Solve the period N1 nominal + degraded (``ratios``) + N3 nominal supports; N1/N3 left
    as ``None`` are chosen by :func:`calibrate_section_lengths`."""
    settings = settings or SolverSettings()
    if n1 is None or n3 is None:
        c1, c3 = calibrate_section_lengths(
            rail, nominal, ratios, wheel, speed,
            sleeper_spacing=sleeper_spacing, damping_model=damping_model, tolerance=settings.tolerance,
        )
        n1 = c1 if n1 is None else n1
        n3 = c3 if n3 is None else n3
    track = hotspot_track(rail, nominal, ratios, n1, n3, sleeper_spacing, damping_model)
    return solve(track, wheel, speed, settings)


# --------------------------------------------------------------------------------------
# Stationary receptance
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Receptance:
    """Stationary point receptance of the rail, alpha = w / F [m/N] (complex), of a periodic
    track, uniform or not.

    Attributes
    ----------
    frequency : ndarray
        f [Hz].
    receptance : ndarray
        alpha(f) [m/N], displacement (downward) per unit downward harmonic force at x0.
    position : float
        x0 [m] within the period (support i at i l_s).
    peaks_Hz : ndarray
        Frequencies of the local maxima of |alpha| [Hz], ascending.
    """

    frequency: np.ndarray
    receptance: np.ndarray
    position: float
    peaks_Hz: np.ndarray


def receptance(
    track: Track,
    frequencies: np.ndarray,
    *,
    support: int | None = None,
    midspan: bool = False,
    sleeper_harmonics: int = 8,
    rtol: float = 1e-4,
) -> Receptance:
    """Rail receptance at support ``support`` (default: the first degraded one, else 0), or
    halfway between it and the next with ``midspan``.

    A stationary harmonic point force F exp(j w t) at x0 on the l*-periodic track is written
    as a Bloch-wave integral over kappa in [-pi/l*, pi/l*]: for each kappa the rail solves
    CO(w, kappa) W = P (the matrix of Eq. 26 with omega/v replaced by kappa) with
    P_n = exp(-j 2 pi n x0 / l*) / l*, and alpha = (l*/2pi) int sum_n W_n exp(j 2 pi n x0/l*)
    d kappa. Harmonic truncation error falls like 1/Nt; nh = 8 keeps it below ~0.3 %.
    """
    from scipy.signal import find_peaks

    N = track.n_supports
    if support is None:
        support = min(track.degraded) if track.degraded else 0
    if not 0 <= support < N:
        raise ParameterError("support", f"must be in 0..{N - 1}, got {support}")
    freqs = np.asarray(frequencies, dtype=float)
    if np.any(~np.isfinite(freqs)) or np.any(freqs <= 0):
        raise ParameterError("frequency", "frequencies must be finite and > 0 Hz")
    lstar = track.period_length
    x0 = (support + (0.5 if midspan else 0.0)) * track.sleeper_spacing
    nt = harmonic_count(N, sleeper_harmonics)
    kern = _StructuredKernel(track, nt, None)
    n = kern.lay.n
    p = np.exp(-2j * np.pi * n * x0 / lstar) / lstar
    half = np.pi / lstar
    fmap = quad.FrequencyMap(2.0 * half)
    panels = np.stack([np.linspace(0, 1, 9)[:-1], np.linspace(0, 1, 9)[1:]], axis=1)
    out = np.empty(freqs.size, dtype=complex)
    for j, f in enumerate(freqs):
        w = 2.0 * np.pi * f

        def integrand(x: np.ndarray, w: float = w) -> np.ndarray:
            kappa = x - half
            u = kern.apply(kern.prepare(np.full(x.size, w), kappa), p)
            val = (u * np.conj(p)[None, :]).sum(axis=1) * lstar
            return np.stack([val.real, val.imag], axis=1)

        val, _, _ = quad.adaptive(integrand, panels, fmap, rtol, per_component=False)
        out[j] = (val[0] + 1j * val[1]) * lstar / (2.0 * np.pi)
    mag = np.abs(out)
    idx, _ = find_peaks(mag)
    return Receptance(freqs, out, x0, freqs[idx])
