"""One solution of the wheel/track model at a fixed harmonic count: the building block of :func:`solve`.

At a fixed number of sleeper harmonics nh (Nt = nh N + (N - 1) // 2 rail harmonics, Eq. (11)
in [1]) a *pass* integrates theta(0) = (1/2pi) int Theta(omega) d omega (Eqs. (29)-(33)),
solves the contact-force harmonics (Eqs. (36)-(40)) and integrates the energy dissipated in
every ballast damper (Eqs. (41)-(42), by Parseval), both integrals by the adaptive
Gauss-Kronrod rule of :mod:`trackdeg.core.quadrature`. :func:`solve_pass` returns the raw
numbers with the quadrature's own error estimate and nothing else: no truncation estimate,
no period check. :func:`trackdeg.core.solver.solve` builds a checked
:class:`~trackdeg.core.solution.Result` from two or more passes; the §3.2 calibration's trial
periods and the uniform-track references use passes directly.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from trackdeg.core import quadrature as quad
from trackdeg.core.dynamics import sleeper_transfer
from trackdeg.core.kernels import DenseKernel, Kernel, Method, harmonic_count, select_prepared
from trackdeg.core.node_cache import NodeCache, nodes_per_chunk
from trackdeg.core.params import Track, Wheel
from trackdeg.core.solution import SolverSettings
from trackdeg.core.structured_kernel import StructuredKernel, ThetaIntegral, apply_reference_class, reference_class
from trackdeg.errors import ParameterError

__all__ = ["ITERATIVE_MIN_HARMONICS", "ITERATIVE_MIN_WORK", "PANEL_RATIO", "PANEL_STEP", "NodeCache", "Pass",
           "contact_diagonal", "contact_force", "contact_force_iterative", "cutoff_frequency", "initial_panels",
           "make_kernel", "nodes_per_chunk", "sleeper_harmonics_of", "solve_pass", "solves_iteratively"]


def make_kernel(track: Track, nt: int, speed: float | None, method: Method) -> Kernel:
    """The kernel of ``method`` for ``track`` with the harmonics -``nt``..``nt`` at speed
    ``speed`` [m/s] (None for the stationary receptance).

    Raises
    ------
    ParameterError
        ``method`` is neither ``"structured"`` nor ``"dense"``.
    """
    if method == "dense":
        return DenseKernel(track, nt, speed)
    if method == "structured":
        return StructuredKernel(track, nt, speed)
    raise ParameterError("method", f"unknown method {method!r}; valid: structured, dense")


def sleeper_harmonics_of(n_supports: int, nt: int) -> int:
    """nh of a rail expansion -``nt``..``nt`` over ``n_supports`` supports (the inverse of
    :func:`~trackdeg.core.kernels.harmonic_count`) [-]."""
    return (nt - (n_supports - 1) // 2) // n_supports


#: Initial panels of the frequency quadrature: the linear part's step in units of
#: max(Omega, v beta / 2) and the geometric ratio above it. Measured on the nominal hotspot
#: (10/100/300 km/h): the adaptive rule then meets its tolerance with ~350 nodes, and the
#: energies agree with a 1e-9 run to ~2e-9 (the GK error estimate is far more pessimistic).
PANEL_STEP = 6.0
PANEL_RATIO = 1.5


def cutoff_frequency(track: Track, speed: float, nt: int) -> float:
    """omega_c [rad/s] of the frequency map: max(3 (Nt + 1) Omega, 2 pi 2500 Hz), above which
    the integrands are smooth and decay algebraically (docs/MODEL.md, "Numerics")."""
    Omega = 2.0 * np.pi * speed / track.period_length
    return float(max(3.0 * (nt + 1) * Omega, 2.0 * np.pi * 2500.0))


def initial_panels(fmap: quad.FrequencyMap, speed: float, track: Track, nt: int) -> np.ndarray:
    """Initial panels in tau: fine where the moving-load harmonics live (omega <~ (Nt+1) Omega
    plus the quasi-static width), geometric above up to the cut-off, a few tail panels.

    Parameters
    ----------
    fmap : FrequencyMap
        The map tau -> omega (its ``omega_c`` from :func:`cutoff_frequency`).
    speed : float
        v [m/s].
    track : Track
        The period.
    nt : int
        Nt, the highest rail harmonic [-].

    Returns
    -------
    ndarray
        (P, 2) panel ends in tau.
    """
    omega_c = fmap.omega_c
    Omega = 2.0 * np.pi * speed / track.period_length
    k_s = track.reference.static_stiffness / track.sleeper_spacing
    beta = (max(k_s, 1e-30) / (4.0 * track.rail.bending_stiffness)) ** 0.25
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


def _reference_class_integral(parts: Iterable[tuple[np.ndarray, dict[str, np.ndarray]]], weight: np.ndarray,
                              b0: int) -> np.ndarray:
    """sum_k w_k Theta_u,k over residue class 0 (b0, b0) [m/N * rad/s]: the uniform track of the
    reference support, -w g D y_a y_c off the diagonal and w diag on it, part by part."""
    off = np.zeros((b0, b0), dtype=complex)
    on = np.zeros(b0, dtype=complex)
    for pos, prep in parts:
        y0, d0, gD0 = reference_class(prep, b0)
        w0 = weight[pos]
        off -= np.einsum("k,ka,kb->ab", w0 * gD0, y0, y0)
        on += w0 @ d0
    off[np.diag_indices(b0)] = on
    return off


@dataclass(frozen=True)
class Pass:
    """One solution at a fixed harmonic count: the raw numbers of :func:`solve_pass`.

    Attributes
    ----------
    energy : ndarray
        (N,) E_i [J] (Eq. 42).
    F : ndarray
        (M,) contact-force harmonics F_m [N] (Eq. 8), m = -Nt..Nt.
    theta0 : ndarray or None
        (M, M) theta(0) [m/N] (Eq. 33) where it was formed; None where the contact force was
        solved iteratively (:func:`contact_force_iterative`, the structured method from
        :data:`ITERATIVE_MIN_HARMONICS` harmonics), which never forms it.
    quad_theta, quad_energy : Quadrature
        The final rules of the theta(0) and the energy integrals.
    quad_error : float
        The larger of the two rules' relative error estimates [-].
    quad_converged : bool
        Whether both rules met the quadrature tolerance.
    nt : int
        Nt [-].
    rail_spectrum : ndarray
        (K, N) w_b(x_i, omega) at the energy rule's nodes, without exp(-j omega x_i / v) [m s].
    uniform_energy : float or None
        E of the reference support's uniform track on the same nodes [J], if computed.
    static_deflection : float
        The mean rail deflection under the wheel, Re(-(theta(0) F)_0 / v) [m] (positive
        downward).
    """

    energy: np.ndarray
    F: np.ndarray
    theta0: np.ndarray | None
    quad_theta: quad.Quadrature
    quad_energy: quad.Quadrature
    quad_error: float
    quad_converged: bool
    nt: int
    rail_spectrum: np.ndarray
    uniform_energy: float | None
    static_deflection: float

    @property
    def sleeper_harmonics(self) -> int:
        """nh of this pass [-]."""
        return sleeper_harmonics_of(int(self.energy.size), self.nt)


def contact_diagonal(m: np.ndarray, wheel: Wheel, Omega: float) -> np.ndarray:
    """The diagonal of the contact-force system H beside theta(0)/v (Eqs. 36-40), for the
    harmonics ``m`` != 0: 1/k_H - 1/(m_w (m Omega)^2) [m/N] (the Hertz spring's compliance, the
    wheel mass's inertia at m Omega)."""
    out: np.ndarray = 1.0 / wheel.contact_stiffness - 1.0 / (wheel.unsprung_mass * (m.astype(float) * Omega) ** 2)
    return out


def contact_force(theta0: np.ndarray, n: np.ndarray, wheel: Wheel, speed: float, Omega: float) -> np.ndarray:
    """Contact-force harmonics F_m [N] from theta(0) over the harmonics ``n`` (Eqs. 36-40):
    H f = (Q/v) theta*, h_mn = theta_mn(0)/v + delta_mn (1/k_H - 1/(m_w (m Omega)^2)), F_0 = -Q.

    Parameters
    ----------
    theta0 : ndarray
        (M, M) theta(0) over the harmonics ``n`` [m/N].
    n : ndarray
        (M,) harmonic numbers, including 0.
    wheel : Wheel
        The wheel.
    speed : float
        v [m/s].
    Omega : float
        2 pi v / l* [rad/s].

    Returns
    -------
    ndarray
        (M,) complex F_m [N].
    """
    Q = wheel.static_load
    nz = n != 0
    H = theta0[np.ix_(nz, nz)] / speed
    H[np.diag_indices_from(H)] += contact_diagonal(n[nz], wheel, Omega)
    F = np.empty(n.size, dtype=complex)
    zero = int(np.flatnonzero(~nz)[0])
    F[nz] = np.linalg.solve(H, (Q / speed) * theta0[nz, zero])
    F[~nz] = -Q
    return F


#: Structured passes with a low-rank Woodbury part (1 <= r <= ``LOW_RANK_MAX`` differing
#: supports) and at least this many rail harmonics M = 2 Nt + 1 [-], and M r >=
#: :data:`ITERATIVE_MIN_WORK`, solve the contact force iteratively
#: (:func:`contact_force_iterative`) instead of forming theta(0) (O(K M^2 r) work, BLAS-3) and
#: factorising H (O(M^3)). The iterations are memory-bound (O(K M) per iteration, 17-90 of
#: them, more with more differing supports), so the formed path stays cheaper below: measured
#: on hotspots of 1-10 sleepers, nh = 2-10 (``benchmarks/bench_iterative.py``), the
#: iterative pass takes 0.63-0.97 of the formed one's time above both thresholds and
#: 0.92-1.93x below them. The class-pair and class-space paths (many differing supports) need
#: 176-287 iterations with the reference track's preconditioner and keep the formed path.
ITERATIVE_MIN_HARMONICS = 400
#: See :data:`ITERATIVE_MIN_HARMONICS`: the least M r [-].
ITERATIVE_MIN_WORK = 1500
#: GMRES stops at this relative residual of the preconditioned system [-].
ITERATIVE_RTOL = 1e-13
#: The solution is accepted when the true residual |H f - b| / |b| is within this [-];
#: otherwise (or when GMRES stalls) the pass forms theta(0) and solves directly.
ITERATIVE_ACCEPT = 1e-10
#: Most GMRES iterations before the direct fallback [-] (11-30 were measured on the nominal
#: hotspot from 10 to 300 km/h, nh = 2-10).
ITERATIVE_MAX_ITERATIONS = 300


def solves_iteratively(kern: Kernel) -> bool:
    """Whether a pass with ``kern`` solves its contact force iteratively (the rule of
    :data:`ITERATIVE_MIN_HARMONICS`)."""
    if not isinstance(kern, StructuredKernel) or kern.class_space:
        return False
    r = int(kern.diff.size)
    return 1 <= r <= kern.LOW_RANK_MAX and kern.M >= ITERATIVE_MIN_HARMONICS and kern.M * r >= ITERATIVE_MIN_WORK


def _reference_preconditioner(op: ThetaIntegral, dg: np.ndarray, speed: float) -> np.ndarray:
    """(N, b, b) inverses, per residue class, of H_u = theta_u(0) / v + diag(dg) (the uniform
    track of the reference support, symmetrised like theta(0): theta_u(-omega) couples class
    q like theta_u(omega) couples class -q), with the n = 0 harmonic and the pads left out
    (identity rows)."""
    kern = op.kern
    lay = kern.lay
    N, b = lay.members.shape
    blocks = op.blocks
    sym = np.zeros((N, b, b), dtype=complex)
    for q in range(N):
        bq = int(lay.mask[q].sum())
        partner = (-q) % N
        sym[q, :bq, :bq] = blocks[q, :bq, :bq] + np.conj(blocks[partner, :bq, :bq][::-1, ::-1])
    sym /= 2.0 * np.pi * speed
    diag = np.zeros((N, b), dtype=complex)
    full_dg = np.zeros(kern.M, dtype=complex)
    nz = lay.n != 0
    full_dg[nz] = dg
    diag[lay.mask] = full_dg[lay.members[lay.mask]]
    ia = np.arange(b)
    sym[:, ia, ia] += diag
    pinned = ~lay.mask | (lay.members == lay.nt)  # pads and n = 0: identity rows and columns
    sym = np.where(pinned[:, :, None] | pinned[:, None, :], 0.0, sym)
    sym[:, ia, ia] = np.where(pinned, 1.0, sym[:, ia, ia])
    inverse: np.ndarray = np.linalg.inv(sym)  # LinAlgError where a block is singular: the caller solves directly
    return inverse


def contact_force_iterative(op: ThetaIntegral, n: np.ndarray, wheel: Wheel, speed: float,
                            Omega: float) -> tuple[np.ndarray, complex, int] | None:
    """Contact-force harmonics F_m [N] of Eqs. 36-40 without forming theta(0): GMRES on
    H f = (Q/v) theta*, h_mn = theta_mn(0)/v + delta_mn (1/k_H - 1/(m_w (m Omega)^2)), with
    theta(0) X = (A X + P conj(A conj(P X))) / 2 pi (Theta(-omega) = P conj(Theta) P, P flips
    m -> -m) applied through ``op`` and preconditioned by the exact inverse of the reference
    track's part (block-diagonal by residue class). The same system as :func:`contact_force`;
    the answers agree to ~1e-12.

    Parameters
    ----------
    op : ThetaIntegral
        A = sum_k w_k Theta(omega_k) over theta(0)'s final rule [m/N rad/s].
    n, wheel, speed, Omega
        As for :func:`contact_force`.

    Returns
    -------
    tuple or None
        (F (M,) [N], (theta(0) F)_0 [m], GMRES iterations [-]); None where GMRES did not reach
        :data:`ITERATIVE_ACCEPT` within :data:`ITERATIVE_MAX_ITERATIONS` (the caller solves
        directly).
    """
    import scipy.sparse.linalg as spla  # here, not at import: it loads charset_normalizer & co.

    M = n.size
    zero = int(np.flatnonzero(n == 0)[0])
    nz = n != 0
    Q = wheel.static_load
    dg = contact_diagonal(n[nz], wheel, Omega)

    def theta(X: np.ndarray) -> np.ndarray:
        P = X.shape[0]
        R = op.matvec(np.concatenate([X, np.conj(X[:, ::-1])]))
        out: np.ndarray = (R[:P] + np.conj(R[P:])[:, ::-1]) / (2.0 * np.pi)
        return out

    def embed(z: np.ndarray) -> np.ndarray:
        x = np.zeros((1, M), dtype=complex)
        x[0, nz] = z
        return x

    def h_matvec(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z).reshape(-1)
        out: np.ndarray = theta(embed(z))[0, nz] / speed + dg * z
        return out

    try:
        inverse = _reference_preconditioner(op, dg, speed)
    except np.linalg.LinAlgError:
        return None
    lay = op.kern.lay
    gather = np.maximum(lay.members, 0)

    def precondition(z: np.ndarray) -> np.ndarray:
        x = embed(np.asarray(z).reshape(-1))[0]
        xc = np.where(lay.mask, x[gather], 0.0)
        yc = np.einsum("qab,qb->qa", inverse, xc)
        out: np.ndarray = op.kern._to_harmonics(yc)[nz]
        return out

    unit = np.zeros((1, M), dtype=complex)
    unit[0, zero] = 1.0
    rhs = (Q / speed) * theta(unit)[0, nz]
    count = [0]

    def tick(_: object) -> None:
        count[0] += 1

    H = spla.LinearOperator((M - 1, M - 1), matvec=h_matvec, dtype=complex)
    pre = spla.LinearOperator((M - 1, M - 1), matvec=precondition, dtype=complex)
    f, info = spla.gmres(H, rhs, rtol=ITERATIVE_RTOL, atol=0.0, restart=min(M - 1, ITERATIVE_MAX_ITERATIONS),
                         maxiter=1, M=pre, callback=tick, callback_type="pr_norm")
    scale = float(np.linalg.norm(rhs))
    if not np.all(np.isfinite(f)) or float(np.linalg.norm(h_matvec(f) - rhs)) > ITERATIVE_ACCEPT * max(scale, 1e-300):
        return None
    F = np.empty(M, dtype=complex)
    F[nz] = f
    F[zero] = -Q
    return F, complex(theta(F[None])[0, zero]), count[0]


def solve_pass(
    track: Track,
    wheel: Wheel,
    speed: float,
    nh: int,
    settings: SolverSettings,
    *,
    with_uniform: bool = False,
    max_panels: int = 20000,
    panels: np.ndarray | None = None,
) -> Pass:
    """One solution at ``nh`` sleeper harmonics: theta(0), the contact force and every E_i.

    No truncation estimate and no period check: :func:`trackdeg.core.solver.solve` adds them.

    Parameters
    ----------
    track : Track
        One period; the wheel runs towards increasing support index.
    wheel : Wheel
        The wheel.
    speed : float
        v [m/s] (checked by the caller).
    nh : int
        Sleeper harmonics nh >= 1 [-] (Nt = nh N + (N - 1) // 2).
    settings : SolverSettings
        Method and quadrature tolerance (``settings.quad_rtol``).
    with_uniform : bool
        Also integrate the uniform track of the reference support on the same nodes (structured
        method, N > 1: only residue class 0 of the reference part carries it, at almost no cost).
    max_panels : int
        Largest number of quadrature panels per integral (the node budget) [-]; a rule that
        reaches it is returned with ``quad_converged`` False.
    panels : ndarray, optional
        (P, 2) initial panels in tau of the same frequency map (another pass's final rule, e.g.
        the pass at nh for its check at nh + 1: the refinement then starts where it ended);
        default :func:`initial_panels`.

    Returns
    -------
    Pass
        The raw numbers.
    """
    N = track.n_supports
    nt = harmonic_count(N, nh)
    kern = make_kernel(track, nt, speed, settings.method)
    M = kern.M
    Omega = 2.0 * np.pi * speed / track.period_length
    rtol = settings.quad_rtol
    fmap = quad.FrequencyMap(cutoff_frequency(track, speed, nt))
    if panels is None:
        panels = initial_panels(fmap, speed, track, nt)

    # --- pass 1: theta(0), driven by the static column of Theta and the per-harmonic diagonal
    n = kern.lay.n
    probe = np.zeros(M, dtype=complex)
    probe[nt] = 1.0
    cache = NodeCache()
    step = nodes_per_chunk(kern)

    Chunks = Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]

    def prepared(om: np.ndarray, for_integral: bool = True) -> Chunks:
        """(positions, Kernel.prepare of those nodes) over ``om`` in chunks of ``step`` nodes."""
        for lo in range(0, om.size, step):
            pos = np.arange(lo, min(om.size, lo + step))
            yield pos, kern.prepare(om[pos], om[pos] / speed, for_integral=for_integral)

    def f_probe(om: np.ndarray) -> np.ndarray:
        out = np.empty((om.size, 2 * M), dtype=complex)
        for pos, prep in prepared(om):  # the round's nodes in chunks, each kept as a part
            cache.add(prep)
            out[pos] = kern.monitor(prep, probe)
            del prep
        return out

    _, q1, ok1 = quad.adaptive(f_probe, panels, fmap, rtol, per_component=False, max_panels=max_panels,
                               discard=cache.discard)
    parts = cache.parts_of(q1.omega)  # the final rule's data, part by part (no gathered copy)
    # parts is None in a bounded pass (the cache overflowed): the final rule's data are then
    # prepared again, chunk by chunk, where they are needed
    uni = with_uniform and isinstance(kern, StructuredKernel) and N > 1
    lay = kern.lay
    b0 = int(lay.mask[0].sum())

    # --- contact force harmonics, Eqs. 36-40: iteratively where theta(0) is large, else formed
    solved = None
    theta0: np.ndarray | None = None
    A0: np.ndarray | None = None
    if parts is not None and isinstance(kern, StructuredKernel) and solves_iteratively(kern):
        op = ThetaIntegral(kern, [(prep, q1.weight[pos]) for pos, prep in parts])
        solved = contact_force_iterative(op, n, wheel, speed, Omega)
        del op  # it holds the parts' arrays: the energy pass frees them part by part
        if solved is not None and uni:
            A0 = _reference_class_integral(parts, q1.weight, b0)
    if solved is not None:
        F, theta0_F, _ = solved
    else:  # theta(0) formed, the reference class's integral in the same sweep over the nodes
        A = np.zeros((M, M), dtype=complex)
        A0 = np.zeros((b0, b0), dtype=complex) if uni else None
        for pos, prep in parts if parts is not None else prepared(q1.omega):
            A += kern.integral(prep, q1.weight[pos])
            if A0 is not None:
                A0 += _reference_class_integral([(pos, prep)], q1.weight, b0)
            del prep  # a bounded pass's recomputed chunk goes now
        # Theta(-omega) = P conj(Theta(omega)) P, P flips m -> -m  (real-signal symmetry)
        theta0 = (A + np.conj(A[::-1, ::-1])) / (2.0 * np.pi)
        del A
        F = contact_force(theta0, n, wheel, speed, Omega)
        theta0_F = complex(theta0[nt, :] @ F)
    static_deflection = float(np.real(-theta0_F / speed))
    if A0 is not None:  # uni
        pos0 = lay.members[0][:b0]  # harmonics n = 0 mod N, ascending
        theta_u = (A0 + np.conj(A0[::-1, ::-1])) / (2.0 * np.pi)
        F_u = contact_force(theta_u, n[pos0], wheel, speed, Omega)
        ref = kern.ref_arrays

    # --- pass 2: E_i = (c_b,i / pi) int_0^inf |v_s,i|^2 d omega  (Eq. 41-42, Parseval)
    pk, pc, ms, bk, bc = kern.arrays
    expo = np.exp(2j * np.pi * np.outer(n, np.arange(N)) / N)  # (M, N): sum_m exp(j 2 pi m i / N)
    spectra: list[dict[str, np.ndarray]] = []

    def rail_at(prep: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        # w_b(x_i, omega) = -(1/v) sum_m exp(j 2 pi m i/N) (Theta F)_m, without exp(-j omega x_i/v)
        wb = -(kern.apply(prep, F) @ expo) / speed
        # the uniform track: every support sees -(1/v) sum_{m in class 0} (Theta_u F_u)_m
        wb_u = -apply_reference_class(*reference_class(prep, b0), F_u).sum(axis=1) / speed if uni else None
        return wb, wb_u

    def rails(chunks: Chunks, size: int) -> tuple[np.ndarray, np.ndarray | None]:
        wb = np.empty((size, N), dtype=complex)
        wb_u = np.empty(size, dtype=complex) if uni else None
        for pos, prep in chunks:
            wb[pos], u = rail_at(prep)
            if wb_u is not None:
                wb_u[pos] = u
            del prep
        return wb, wb_u

    def popped(kept: list[tuple[np.ndarray, dict[str, np.ndarray]]]) -> Chunks:
        while kept:  # each part freed once used: no later round is at these nodes
            yield kept.pop()

    first_round = [True]

    def f_energy(om: np.ndarray) -> np.ndarray:
        if first_round[0] and np.array_equal(om, q1.omega):  # the first round: theta(0)'s nodes, part by part
            first_round[0] = False
            wb, wb_u = rails(popped(parts) if parts is not None else prepared(om, for_integral=False), om.size)
        else:
            wb, wb_u = rails(prepared(om, for_integral=False), om.size)
        spectra.append({"omega": om, "wb": wb})
        T = sleeper_transfer(pk, pc, ms, bk, bc, om[:, None])
        vs = 1j * om[:, None] * T * wb
        out = (np.abs(vs) ** 2) * (bc / np.pi)[None, :]
        if wb_u is not None:
            vs_u = 1j * om * sleeper_transfer(*ref, om) * wb_u
            out = np.concatenate([out, ((np.abs(vs_u) ** 2) * (ref[4] / np.pi))[:, None]], axis=1)
        energy_density: np.ndarray = out
        return energy_density

    energy, q2, ok2 = quad.adaptive(f_energy, q1.panels, fmap, rtol, per_component=True, max_panels=max_panels)
    energy = np.real(energy)
    e_uni = float(energy[N]) if uni else None
    wb_final = select_prepared(spectra, q2.omega)["wb"]
    return Pass(energy[:N], F, theta0, q1, q2, max(q1.error, q2.error), ok1 and ok2, nt, wb_final, e_uni,
                static_deflection)
