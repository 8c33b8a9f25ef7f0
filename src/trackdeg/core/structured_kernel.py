"""The structured kernel: Theta(omega) = CO(omega)^-1 (Eq. (29) in [1]) by residue classes and Woodbury.

For the reference (nominal) support the coupling of the rail harmonics (Eqs. (25)-(27) in [1],
with the corrected sign of docs/MODEL.md) is block-diagonal by residue class n mod N with
rank-one blocks, inverted in closed form (Sherman-Morrison); the supports that differ from the
reference are a rank-|D| Woodbury update, CO = CO_u + B_D diag(G_D - G_ref) B_D^H / l*. Gives
the numbers of :class:`~trackdeg.core.kernels.DenseKernel` to rounding at a fraction of the cost.
Also holds the reference class's own Sherman-Morrison form (:func:`reference_class`,
:func:`apply_reference_class`), which the solver uses for the uniform-track energy.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import numpy as np

from trackdeg.core.dynamics import support_dynamic_stiffness
from trackdeg.core.kernels import Kernel
from trackdeg.core.params import Track

__all__ = ["StructuredKernel", "ThetaIntegral", "apply_reference_class", "reference_class"]


class StructuredKernel(Kernel):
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

    Attributes
    ----------
    diff : ndarray
        Indices d_i of the supports that differ from the reference [-].
    full_classes : bool
        Every residue class has the same number of members (odd N): no padding.
    class_space : bool
        The Woodbury core is solved in class space (N x N per node): most supports differ.
    core_by_dft : bool
        :meth:`class_core` forms the class-space core by a 2-D DFT (many differing supports)
        rather than by two thin products.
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
        self.full_classes = bool(lay.mask.all())
        # most supports differ (measured periods): the Woodbury core in class space (N x N)
        self.class_space = self.diff.size > self.LOW_RANK_MAX and 2 * self.diff.size >= self.N
        r = self.diff.size
        self.core_by_dft = r * (r + self.N) > 4.0 * self.N * max(np.log2(self.N), 1.0)  # see class_core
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
        full = self.full_classes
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
        pk, pc, ms, kb, cb = (a[None, :] for a in self.diff_arrays)
        Gd = support_dynamic_stiffness(pk, pc, ms, kb, cb, omega[:, None])
        Gref = support_dynamic_stiffness(*self.ref_arrays, omega)
        dG = Gd - Gref[:, None]  # (K, r)
        c = np.fft.ifft(Y, axis=-1) * self.N  # c_p = sum_q Y_q exp(j 2 pi q p / N)
        Kmat = c[:, self._diff_lag]  # (K, r, r)
        A = self.lstar * np.eye(r)[None] + dG[:, :, None] * Kmat
        core: np.ndarray = np.linalg.inv(A) * dG[:, None, :]  # (l* I + dG K)^-1 diag(dG)
        return core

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
        G = self.supports_G(omega)  # (K, N)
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
        if self.class_space:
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
        if not self.full_classes:
            f = np.where(lay.mask[None], f, 0.0)
        yf = np.einsum("knb,pnb->kpn", y, f)  # (K, P, N): y . f per class
        # per class the scalar multiplying y: g D (y . f), plus the Woodbury term
        # (U Z V f)_n = y_n (Phi Z Phi^H (y . f))[q_n]
        coef = gD[:, None, :] * yf
        if self.class_space and "Zhat" in prep:
            coef += np.matmul(yf, prep["Zhat"].transpose(0, 2, 1))
        elif self.class_space:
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
    #: About the largest working set of :meth:`integral`'s Woodbury part [complex words]: the
    #: nodes are taken in chunks so that one pass's memory does not grow with its node count
    #: times M r (4 Mi words = 64 MiB over the ~4 arrays of one chunk; a chunk of an M = 1,300,
    #: r = 6 pass still has ~800 columns for the BLAS product).
    INTEGRAL_CHUNK_WORDS = 2**22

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
        if not self.core_by_dft:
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
            # (over chunks of nodes, so that the core's transposed copy stays within
            # INTEGRAL_CHUNK_WORDS)
            full = np.zeros((N, b, N * b), dtype=complex)
            step = max(1, self.INTEGRAL_CHUNK_WORDS // (4 * N * N + 2 * N * b))  # core, its DFTs, copy
            keys = ("Zhat",) if "Zhat" in prep else ("Z", "PZ")
            for s in range(0, K, step):
                sl = slice(s, min(K, s + step))
                k = sl.stop - sl.start
                core = self.class_core({key: prep[key][sl] for key in keys})
                zt = np.ascontiguousarray(core.transpose(1, 0, 2))  # (q, k, p)
                del core
                wyt = np.ascontiguousarray(wy[sl].transpose(1, 2, 0))  # (q, a, k)
                ys = y[sl]
                for q in range(N):
                    full[q] += wyt[q] @ (zt[q][:, :, None] * ys).reshape(k, N * b)
            full = -full.reshape(N, b, N, b)
            iq = np.arange(N)
            full[iq, :, iq, :] += blocks
            integral: np.ndarray = full.reshape(N * b, N * b)[np.ix_(self._harmonic_slot, self._harmonic_slot)]
            return integral
        acc = np.zeros((self.M, self.M), dtype=complex)
        rows, cols, src = self._block_index
        acc[rows, cols] = blocks.reshape(-1)[src]
        if r:
            # few: sum_k w_k (U_k Z_k)(V_k) as (M x k r)(k r x M) products (BLAS-bound), over
            # chunks of k nodes whose two factors stay within INTEGRAL_CHUNK_WORDS
            step = max(1, self.INTEGRAL_CHUNK_WORDS // (4 * self.M * r))  # pz, its product, L, R
            conj_phi = self.phi.conj().T[None, :, :]  # (1, r, M)
            for s in range(0, K, step):
                sl = slice(s, min(K, s + step))
                k = sl.stop - sl.start
                yh = self._to_harmonics(y[sl])
                # U_k Z_k = y_n (Phi Z_k)[q_n, :]: the (N r) product per node, gathered by class
                pz = prep["PZ"][sl][:, self.lay.cls, :]  # (k, M, r)
                L = np.ascontiguousarray(((weight[sl, None] * yh)[:, :, None] * pz).transpose(1, 0, 2))  # (M, k, r)
                R = yh[:, None, :] * conj_phi  # (k, r, M)
                acc -= L.reshape(self.M, k * r) @ R.reshape(k * r, self.M)
        return acc




def reference_class(prep: dict[str, np.ndarray], b0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y, diagonal and g D of residue class 0 (the harmonics n = 0 mod N), which alone carry
    the uniform track of the reference support.

    Parameters
    ----------
    prep : dict
        Output of :meth:`StructuredKernel.prepare` at K nodes.
    b0 : int
        Members of class 0 [-].

    Returns
    -------
    tuple of ndarray
        y (K, b0) [m/N], the diagonal of Theta_u (K, b0) [m/N] and g D (K,) [N/m] of the
        Sherman-Morrison form of :class:`StructuredKernel`.
    """
    return prep["y"][:, 0, :b0], prep["diag"][:, 0, :b0], prep["gD"][:, 0]


def apply_reference_class(y: np.ndarray, diag: np.ndarray, gD: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Theta_u f within one residue class, in the Sherman-Morrison form of :class:`StructuredKernel`.

    Parameters
    ----------
    y, diag, gD : ndarray
        The class's factors, as returned by :func:`reference_class`: (K, b), (K, b), (K,).
    f : ndarray
        (b,) force harmonics of the class [N].

    Returns
    -------
    ndarray
        (K, b) rail harmonics Theta_u f at the K nodes [m].
    """
    yf = y @ f
    theta_f: np.ndarray = diag * f[None, :] - gD[:, None] * y * (yf[:, None] - y * f[None, :])
    return theta_f


class ThetaIntegral:
    """A = sum_k w_k Theta(omega_k) over the quadrature nodes as an operator, never formed:
    A X for a few right-hand sides in O(K M) per right-hand side instead of the O(K M^2 r)
    of :meth:`StructuredKernel.integral`, and the reference part of A (block-diagonal by
    residue class, (N, b, b)) for a preconditioner.

    Per node and class q (the Sherman-Morrison / Woodbury form of :class:`StructuredKernel`),
    (Theta_k x)[q] = dd_k[q] x[q] - y_k[q] c_k[q], c_k[q] = g D_k[q] (y_k[q] . x[q]) +
    (Phi Z_k Phi^H)(y_k . x)[q], so A x[q] = (sum_k w_k dd_k[q]) x[q] - sum_k y_k[q] w_k c_k[q]:
    two (N, K, b) products and the (N r) Woodbury core per node. Units: A [m/N rad/s]
    (Theta [m/N s] times the weights [rad/s]).

    Each part's y is re-laid out class-major ((N, K, b) in memory) for the BLAS products;
    the part's ``prep["y"]`` is replaced by a (K, N, b) view of that copy (the same numbers:
    :meth:`StructuredKernel.apply` and the energy pass read any strides), so no second copy
    lives on.
    """

    def __init__(self, kern: StructuredKernel, pieces: list[tuple[dict[str, np.ndarray], np.ndarray]]) -> None:
        """``pieces``: (prepared data of :meth:`StructuredKernel.prepare`, their weights (K,))."""
        self.kern = kern
        N, b = kern.lay.members.shape
        self.dsum = np.zeros((N, b), dtype=complex)
        self.blocks = np.zeros((N, b, b), dtype=complex)
        self._pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]] = []
        for prep, w in pieces:
            yT = np.ascontiguousarray(prep["y"].transpose(1, 0, 2))  # (N, K, b)
            prep["y"] = yT.transpose(1, 0, 2)
            gDT = np.ascontiguousarray(prep["gD"].T)  # (N, K)
            self.dsum += np.tensordot(w, prep["dd"], axes=(0, 0))
            wgD = w[None, :] * gDT  # (N, K)
            # the reference part: diag(sum w dd) - sum_k w g D y y^T per class
            self.blocks -= np.matmul(yT.transpose(0, 2, 1), wgD[:, :, None] * yT)
            self._pieces.append((yT, w, gDT, prep.get("PZ"), prep.get("Zhat")))
        ia = np.arange(b)
        self.blocks[:, ia, ia] += self.dsum

    def matvec(self, X: np.ndarray) -> np.ndarray:
        """A X for X (P, M) (force harmonics [N]) -> (P, M) [m rad/s]."""
        kern = self.kern
        lay = kern.lay
        xc = X[:, np.maximum(lay.members, 0)]  # (P, N, b)
        if not kern.full_classes:
            xc = np.where(lay.mask[None], xc, 0.0)
        xt = np.ascontiguousarray(xc.transpose(1, 2, 0))  # (N, b, P)
        out = self.dsum[:, :, None] * xt
        conj_phi = kern._phic.conj().T  # (r, N)
        for yT, w, gDT, PZ, Zhat in self._pieces:
            yf = np.matmul(yT, xt)  # (N, K, P): y . x per class and node
            coef = gDT[:, :, None] * yf
            if Zhat is not None:
                coef += np.matmul(Zhat, yf.transpose(1, 0, 2)).transpose(1, 0, 2)
            elif PZ is not None:
                N, K, P = yf.shape
                vf = (conj_phi @ yf.reshape(N, K * P)).reshape(-1, K, P).transpose(1, 0, 2)  # (K, r, P)
                coef += np.matmul(PZ, vf).transpose(1, 0, 2)
            out -= np.matmul(yT.transpose(0, 2, 1), w[None, :, None] * coef)  # (N, b, P)
        return kern._to_harmonics(out.transpose(2, 0, 1))
