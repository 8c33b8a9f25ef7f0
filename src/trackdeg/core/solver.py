"""The frequency-domain solver of the double-periodic wheel/track model of Sadri, Lu & Steenbergen [1].

A Timoshenko rail on discrete pad-sleeper-ballast supports, one period of N = N1 + N2 + N3
supports repeated every l* = N l_s, and an unsprung wheel mass on a linearised Hertz spring
moving at constant speed v towards increasing support index. The contact force is l*/v
periodic, F_c(t) = sum_m F_m exp(j m Omega t) with Omega = 2 pi v / l* (Eq. (8) in [1]); the
rail response is expanded in the harmonics n = -Nt..Nt of the period (Eq. (11)) and the
coupling of harmonics through the supports (Eqs. (25)-(27), with the corrected sign of
docs/MODEL.md) gives, at each frequency omega, the matrix CO(omega) whose inverse Theta(omega)
relates rail harmonics to force harmonics (Eqs. (29)-(30); :mod:`trackdeg.core.kernels`,
:mod:`trackdeg.core.structured_kernel`). The force harmonics follow from
theta(0) = (1/2pi) int Theta (Eqs. (33)-(40)); the energy dissipated in ballast damper i per
wheel passage follows by Parseval from the sleeper velocity spectrum (Eqs. (41)-(42)).

This module holds :func:`solve`, the uniform-track reference energy (:func:`uniform_energy`,
cached), the harmonic truncation estimate (:func:`truncation_error`) and :func:`clear_caches`.

Conventions
-----------
- SI units everywhere; displacements positive **downward**.
- F_c = k_H (w_b(vt, t) - w_w(t)) is the force on the wheel (Eq. (2)); F_0 = -Q.
- Supports at x_i = i l_s, i = 0..N-1; the wheel is at x = v t.
- Fourier transform as Eq. (10): X(omega) = int x(t) exp(-j omega t) dt.
- E_i [J] is the energy dissipated in the ballast damper of support i during one passage.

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
from dataclasses import dataclass

import numpy as np

from trackdeg.core import quadrature as quad
from trackdeg.core.dynamics import sleeper_transfer, support_arrays
from trackdeg.core.indicators import end_deviation, indicators
from trackdeg.core.kernels import DenseKernel, Kernel, Method, harmonic_count, select_prepared
from trackdeg.core.params import Rail, Support, Track, Wheel
from trackdeg.core.solution import SOLVER_VERSION, Result, SolverSettings
from trackdeg.core.structured_kernel import StructuredKernel, apply_reference_class, reference_class
from trackdeg.errors import ConvergenceWarning, ParameterError
from trackdeg.units import KMH_PER_M_PER_S

__all__ = ["PANEL_RATIO", "PANEL_STEP", "TRUNCATION_SAFETY", "clear_caches", "make_kernel", "solve",
           "truncation_error", "uniform_energy", "uniform_settings"]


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


def _check_speed(track: Track, speed: float) -> None:
    if not math.isfinite(speed) or speed <= 0.0:
        raise ParameterError("speed", f"must be > 0, got {speed!r} m/s")
    vcr = track.critical_speed()
    if speed >= vcr:
        raise ParameterError(
            "speed",
            f"{speed * KMH_PER_M_PER_S:.1f} km/h is at or above the track's critical speed "
            f"(estimate {vcr * KMH_PER_M_PER_S:.0f} km/h); the model is not valid there",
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


def _solve_fixed(
    track: Track, wheel: Wheel, speed: float, nh: int, settings: SolverSettings, with_uniform: bool = False
) -> _Pass:
    """One solution at a fixed harmonic count nh.

    With ``with_uniform`` (structured method, N > 1) the uniform track of the reference
    support is solved on the same nodes at almost no cost: only residue class 0 of the
    reference part is excited by it, and that class is the one-support model."""
    N = track.n_supports
    nt = harmonic_count(N, nh)
    kern = make_kernel(track, nt, speed, settings.method)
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
    prep1 = select_prepared(cache, q1.omega)
    A = kern.integral(prep1, q1.weight)
    # Theta(-omega) = P conj(Theta(omega)) P, P flips m -> -m  (real-signal symmetry)
    theta0 = (A + np.conj(A[::-1, ::-1])) / (2.0 * np.pi)

    # --- contact force harmonics, Eqs. 36-40
    F = _contact_force(theta0, n, wheel, speed, Omega)
    uni = with_uniform and isinstance(kern, StructuredKernel) and N > 1
    if uni:
        lay = kern.lay
        b0 = int(lay.mask[0].sum())
        pos0 = lay.members[0][:b0]  # harmonics n = 0 mod N, ascending
        y0, d0, gD0 = reference_class(prep1, b0)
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
            wb_u = -apply_reference_class(*reference_class(prep, b0), F_u).sum(axis=1) / speed
            vs_u = 1j * om * sleeper_transfer(*ref, om) * wb_u
            out = np.concatenate([out, ((np.abs(vs_u) ** 2) * (ref[4] / np.pi))[:, None]], axis=1)
        energy_density: np.ndarray = out
        return energy_density

    energy, q2, ok2 = quad.adaptive(f_energy, q1.panels, fmap, rtol, per_component=True)
    energy = np.real(energy)
    e_uni = float(energy[N]) if uni else None
    wb_final = select_prepared(spectra, q2.omega)["wb"]
    return _Pass(energy[:N], F, theta0, q1, q2, max(q1.error, q2.error), ok1 and ok2, nt, wb_final, e_uni)


#: Safety factor on the 1/Nt extrapolation of the harmonic truncation error. Measured on
#: the nominal track with r = 0.25 against nh = 8: the plain 1/Nt estimate of the nh = 2
#: error was 0.74x (100 km/h) to 1.6x (300 km/h) the true error; 2 keeps it conservative.
TRUNCATION_SAFETY = 2.0


def truncation_error(e_prev: np.ndarray, nt_prev: int, e: np.ndarray, nt: int) -> float:
    """Estimated relative harmonic-truncation error of ``e`` (computed with Nt = ``nt``) from
    the previous harmonic count.

    The rail's Fourier coefficients decay algebraically (the shear force jumps at each
    support), so the error falls like ~1/Nt (docs/MODEL.md) and
    err(Nt) ~ |E(Nt) - E(Nt_prev)| Nt_prev / (Nt - Nt_prev), times :data:`TRUNCATION_SAFETY`.

    Parameters
    ----------
    e_prev, e : ndarray
        (N,) E_i at the previous and the current harmonic count [J].
    nt_prev, nt : int
        The two Nt, ``nt_prev < nt`` [-].

    Returns
    -------
    float
        The max over supports of the estimated error relative to each support's energy [-].
    """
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
    T = sleeper_transfer(*support_arrays(track.supports), om[:, None])
    half = 0.5 * track.period_length / speed
    t = np.linspace(-half, half, n_points)
    ph = _phasors(om, t) * (w / np.pi)[:, None]  # (K, T)
    rail = np.real(wb.T @ ph)
    sleeper = np.real((wb * T).T @ ph)
    return t, rail, sleeper


def uniform_energy(track: Track, wheel: Wheel, speed: float, settings: SolverSettings | None = None) -> float:
    """E per support of the uniform track of ``track.reference`` [J] (Eq. (42) in [1] on the
    one-support period, which a uniform N-support period equals exactly).

    Cached on its (frozen) inputs: sweeps, calibrations and hotspots on the same nominal track
    share it; :func:`clear_caches` forgets it.

    Parameters
    ----------
    track : Track
        Only its rail, sleeper spacing and reference support are used.
    wheel : Wheel
        The wheel.
    speed : float
        v [m/s].
    settings : SolverSettings, optional
        Numerical settings (default :class:`SolverSettings`).

    Returns
    -------
    float
        E_u [J].
    """
    settings = settings or SolverSettings()
    return _uniform_energy_cached(track.rail, track.sleeper_spacing, track.reference, wheel, speed, settings)


@functools.lru_cache(maxsize=4096)
def _uniform_energy_cached(
    rail: Rail, spacing: float, support: Support, wheel: Wheel, speed: float, settings: SolverSettings
) -> float:
    base = Track(rail, spacing, (support,), support)
    return float(solve(base, wheel, speed, settings, with_uniform=False).energy[0])


def uniform_settings(settings: SolverSettings, nh: int) -> SolverSettings:
    """The settings of the uniform-track reference solve that goes with ``settings`` at ``nh``
    sleeper harmonics: the same tolerances and method, nh pinned, no histories."""
    return SolverSettings(
        tolerance=settings.tolerance,
        harmonics=nh,
        quadrature_tolerance=settings.quadrature_tolerance,
        method=settings.method,
        histories=False,
    )


def clear_caches() -> None:
    """Forget the cached uniform-track energies of :func:`uniform_energy` (benchmarks measure
    cold solves). The network's section-length cache is cleared by
    ``trackdeg.network.lengths.clear_network_lengths``."""
    _uniform_energy_cached.cache_clear()


def solve(
    track: Track,
    wheel: Wheel,
    speed: float,
    settings: SolverSettings | None = None,
    *,
    with_uniform: bool = True,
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
    settings : SolverSettings, optional
        Numerical settings (default :class:`SolverSettings`).
    with_uniform : bool
        Also compute the uniform-track reference energy E_u (``Result.uniform_energy``) and
        the §3.2 end check of a hotspot period (default). False skips both (E_u is then the
        mean of the E_i and ``settings["end_deviation"]`` None): for reference solves and
        cross-checks that need the E_i only.

    Returns
    -------
    Result
        E_i [J] and the indicators of §3.3 in [1]; ``converged`` False (and a
        :class:`ConvergenceWarning`) when the error estimate exceeds the tolerance.

    Notes
    -----
    Implements Eqs. 8-42 of [1] with the corrections of docs/MODEL.md: the Dirac-comb phase
    exp(j 2 pi (m - n) i / N) in Eq. 25/27, exp(-j omega l*/v) in Eq. 9, the m in Eq. 8.
    The frequency integrals run over omega >= 0 using Theta(-omega) = P conj(Theta) P.
    """
    settings = settings or SolverSettings()
    _check_speed(track, speed)
    tol = settings.tolerance
    if settings.harmonics is not None:
        p = _solve_fixed(track, wheel, speed, settings.harmonics, settings, with_uniform)
        trunc_err = float("nan")
    else:
        prev = _solve_fixed(track, wheel, speed, 1, settings)
        nh = 2
        while True:
            p = _solve_fixed(track, wheel, speed, nh, settings, with_uniform)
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
    elif with_uniform:
        nh = int((p.nt - (track.n_supports - 1) // 2) // track.n_supports)
        e_uni = uniform_energy(track, wheel, speed, uniform_settings(settings, nh))
    else:
        e_uni = float(np.mean(energy))
    # §3.2: in a hotspot period the ends must be back at the uniform-track level
    ends_nominal = track.supports[0] == track.reference and track.supports[-1] == track.reference
    end_dev = None
    if with_uniform and ends_nominal and not track.is_uniform:
        end_dev = end_deviation(energy, e_uni)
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
            f"solution at {speed * KMH_PER_M_PER_S:.1f} km/h not converged: {'; '.join(problems)}; "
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

