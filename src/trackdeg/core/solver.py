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

This module holds :func:`solve`: passes at fixed harmonics (:mod:`trackdeg.core.passes`)
checked for all three parts of their error (quadrature, harmonic truncation
(:mod:`trackdeg.core.harmonics`), period length (:mod:`trackdeg.core.checks`)) within a cost
budget (:mod:`trackdeg.core.budget`); :func:`choose_harmonics`, the uniform-track reference
energy (:func:`uniform_energy`, cached) and :func:`clear_caches`.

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

import math
import warnings
from dataclasses import replace

import numpy as np

from trackdeg.core import budget
from trackdeg.core.checks import ErrorParts, PeriodCheck, describe, period_check
from trackdeg.core.dynamics import sleeper_transfer, support_arrays
from trackdeg.core.harmonics import (
    TRUNCATION_SAFETY,
    clear_harmonic_caches,
    pair_error,
    proxy_error,
    proxy_reference_harmonics,
    truncation_error,
    uniform_limit,
    uniform_pass_energy,
)
from trackdeg.core.indicators import indicators
from trackdeg.core.params import Track, Wheel
from trackdeg.core.passes import PANEL_RATIO, PANEL_STEP, Pass, make_kernel, solve_pass
from trackdeg.core.solution import SOLVER_VERSION, Result, SolverSettings
from trackdeg.errors import ConvergenceWarning, ParameterError
from trackdeg.units import KMH_PER_M_PER_S

__all__ = ["PANEL_RATIO", "PANEL_STEP", "TRUNCATION_SAFETY", "choose_harmonics",
           "clear_caches", "make_kernel", "next_start_harmonics", "solve", "truncation_error", "uniform_energy",
           "uniform_settings"]


def _check_speed(track: Track, speed: float) -> None:
    if not math.isfinite(speed) or speed <= 0.0:
        raise ParameterError("speed", f"must be > 0, got {speed:.6g} m/s")
    vcr = track.critical_speed()
    if speed >= vcr:
        raise ParameterError(
            "speed",
            f"{speed * KMH_PER_M_PER_S:.6g} km/h is at or above the track's critical speed "
            f"(estimate {vcr * KMH_PER_M_PER_S:.0f} km/h); the model is not valid there",
        )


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


def _histories(track: Track, speed: float, p: Pass, n_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def uniform_energy(track: Track, wheel: Wheel, speed: float, settings: SolverSettings | None = None) -> float:
    """E per support of the uniform track of ``track.reference`` [J] (Eq. (42) in [1] on the
    one-support period, which a uniform N-support period equals exactly), at the settings'
    harmonics: ``settings.harmonics`` if pinned, else the smallest nh whose truncation error
    (against the converged one-support series, :func:`trackdeg.core.harmonics.uniform_limit`)
    plus the quadrature error is within the tolerance.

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
    args = (track.rail, track.sleeper_spacing, track.reference, wheel, speed)
    if settings.harmonics is not None:
        return uniform_pass_energy(*args, settings.harmonics, settings.quad_rtol, settings.method)[0]
    return uniform_pass_energy(*args, _uniform_choice(track.uniform(1), wheel, speed, settings)[0],
                               settings.quad_rtol, settings.method)[0]


def clear_caches() -> None:
    """Forget the cached uniform-track passes (:func:`uniform_energy`, the truncation proxy);
    benchmarks measure cold solves. The network's section-length cache is cleared by
    ``trackdeg.network.lengths.clear_network_lengths``."""
    clear_harmonic_caches()


# --------------------------------------------------------------------------------------
# The checked solve
# --------------------------------------------------------------------------------------


def _uniform_choice(one: Track, wheel: Wheel, speed: float, settings: SolverSettings,
                    cap: int | None = None) -> tuple[int, float, int]:
    """(nh, truncation error, nh of the reference) of a uniform track's automatic choice: the
    smallest nh whose error against the converged one-support series, plus the quadrature
    error, is within the tolerance (at most ``cap``, default ``settings.max_harmonics``)."""
    args = (one.rail, one.sleeper_spacing, one.reference, wheel, speed)
    cap = settings.max_harmonics if cap is None else cap
    nh, err, top = 1, math.inf, 1
    for nh in range(1, max(cap, 1) + 1):
        e_inf, top = uniform_limit(*args, settings, nh)
        e, q = uniform_pass_energy(*args, nh, settings.quad_rtol, settings.method)
        err = abs(e / e_inf - 1.0) if e_inf > 0 else 0.0
        if err + q <= settings.tolerance:
            break
    return nh, err, top


def _period(track: Track, wheel: Wheel, speed: float, settings: SolverSettings, p: Pass) -> tuple[PeriodCheck, float]:
    """The period check of pass ``p`` and E_u [J] at its harmonics."""
    nh = p.sleeper_harmonics
    if p.uniform_energy is not None:
        e_uni = p.uniform_energy
    else:
        e_uni = uniform_pass_energy(track.rail, track.sleeper_spacing, track.reference, wheel, speed, nh,
                                    settings.quad_rtol, settings.method)[0]
    if track.is_uniform:
        return period_check(track, p.energy, e_uni), float(np.mean(p.energy))
    ends = None
    first, last = track.supports[0], track.supports[-1]
    if first != track.reference or last != track.reference:
        ends = tuple(uniform_pass_energy(track.rail, track.sleeper_spacing, s, wheel, speed, nh,
                                         settings.quad_rtol, settings.method)[0] for s in (first, last))
    return period_check(track, p.energy, e_uni, ends), e_uni  # type: ignore[arg-type]


def _proxy_start(track: Track, wheel: Wheel, speed: float, settings: SolverSettings, nh: int, target: float,
                 cap: int) -> int:
    """The smallest nh' >= ``nh`` whose uniform-track proxy is within ``target`` (and whose pair
    nh', nh' + 1 fits ``cap`` and the budget)."""
    while (nh + 1 < cap and proxy_error(track, wheel, speed, settings, nh) > target
           and _fits(track, speed, settings, nh + 2)):
        nh += 1
    return nh


def _fits(track: Track, speed: float, settings: SolverSettings, nh: int) -> bool:
    return budget.pass_cost(track, nh, speed, settings.method).fits()


def _affordable(track: Track, speed: float, settings: SolverSettings, cap: int) -> int:
    """The largest nh <= ``cap`` whose pass fits the budget (at least 1)."""
    nh = 1
    while nh < cap and _fits(track, speed, settings, nh + 1):
        nh += 1
    return nh


def _undamped(track: Track) -> bool:
    return all(s.pad_damping == 0.0 and s.ballast_damping == 0.0 for s in track.supports)


def _check_budget(track: Track, speed: float, settings: SolverSettings, nh: int, checked: int) -> None:
    """Refuse the passes at ``nh`` (the result) and ``checked`` (its truncation check) above the
    budget, naming the setting that drives the cost."""
    method = settings.method
    driver = "harmonics" if settings.harmonics is not None and nh > 1 else "period"
    budget.check_pass(track, nh, speed, method, driver, f"a pass at nh = {nh}")
    if checked != nh:
        budget.check_pass(track, checked, speed, method, driver if nh > 1 else "period",
                          f"the truncation check of nh = {nh} (a pass at nh = {checked})")


def solve(
    track: Track,
    wheel: Wheel,
    speed: float,
    settings: SolverSettings | None = None,
    *,
    with_uniform: bool = True,
    start_harmonics: int | None = None,
    truncation_estimate: float | None = None,
) -> Result:
    """Energy dissipated in every ballast damper of one period per wheel passage, with its full error.

    Every result carries ``error_estimate`` = quadrature + harmonic truncation + period length
    and is ``converged`` exactly when that sum is within ``settings.tolerance`` (docs/MODEL.md,
    "The error of a result"):

    - quadrature: the adaptive Gauss-Kronrod rules' estimate;
    - truncation: the larger of the pass at nh against one at nh + 1 (:func:`~trackdeg.core.
      harmonics.pair_error`) and the uniform-track proxy (:func:`~trackdeg.core.harmonics.
      proxy_error`), whether nh is pinned or automatic; a uniform track against its own
      converged one-support series;
    - period: the §3.2 end criterion, its ring form (N1 = 0 or N3 = 0) or its seam form
      (measured periods) (:func:`trackdeg.core.checks.period_check`).

    Parameters
    ----------
    track : Track
        One period of supports (x_i = i l_s); the wheel runs towards increasing i.
    wheel : Wheel
        Unsprung mass [kg], static load Q [N], contact stiffness k_H [N/m].
    speed : float
        v [m/s], 0 < v < the track's critical speed.
    settings : SolverSettings, optional
        Numerical settings (default :class:`SolverSettings`: automatic harmonics).
    with_uniform : bool
        Kept for callers of 0.2; every solve now computes E_u and its period check.
    start_harmonics : int, optional
        Automatic harmonics: the nh to try first (a sweep passes the nh of the previous speed;
        the required nh changes slowly with speed). The choice never goes below it.
    truncation_estimate : float, optional
        A truncation estimate the caller measured for this nh on a comparable period (the
        pipeline: on the worst section of a group); replaces the pass at nh + 1. The uniform
        proxy still applies. Pinned harmonics only.

    Returns
    -------
    Result
        E_i [J] and the indicators of §3.3 in [1]; ``converged`` False (and a
        :class:`ConvergenceWarning` that names the failing part and its size) when the error
        estimate exceeds the tolerance.

    Raises
    ------
    ParameterError
        Non-physical speed; or the passes needed exceed the cost budget of
        :mod:`trackdeg.core.budget` (``harmonics`` when pinned nh drives the cost, ``period``
        when the period is too long for even nh = 1 and its check).

    Notes
    -----
    Implements Eqs. 8-42 of [1] with the corrections of docs/MODEL.md: the Dirac-comb phase
    exp(j 2 pi (m - n) i / N) in Eq. 25/27, exp(-j omega l*/v) in Eq. 9, the m in Eq. 8.
    The frequency integrals run over omega >= 0 using Theta(-omega) = P conj(Theta) P.
    """
    del with_uniform  # every solve computes E_u (class 0 of the same nodes) and checks its period
    settings = settings or SolverSettings()
    _check_speed(track, speed)
    tol = settings.tolerance
    uniform = track.is_uniform
    cap = settings.max_harmonics
    capped: str | None = None
    if truncation_estimate is not None and settings.harmonics is None:
        raise ParameterError("truncation_estimate", "applies to pinned harmonics only")
    if uniform:
        one = track.uniform(1)
        if settings.harmonics is not None:
            nh = settings.harmonics
            _check_budget(track, speed, settings, nh, nh)
            # its check: the one-support series up to the reference harmonics
            top = proxy_reference_harmonics(track.sleeper_spacing, speed, nh)
            budget.check_pass(one, top, speed, settings.method, "harmonics",
                              f"the truncation check of nh = {nh} (the uniform track's series to nh = {top})")
        else:
            _check_budget(track, speed, settings, 1, 1)
            nh = _uniform_choice(one, wheel, speed, settings, cap=_affordable(track, speed, settings, cap))[0]
        main = solve_pass(track, wheel, speed, nh, settings, with_uniform=True,
                          max_panels=budget.node_budget(track, nh, settings.method))
        e_inf, top = uniform_limit(one.rail, one.sleeper_spacing, one.reference, wheel, speed, settings, nh)
        trunc = abs(float(np.mean(main.energy)) / e_inf - 1.0) if e_inf > 0 else 0.0
        pair, proxy, check, ref_nh = None, None, "uniform-series", top
        if settings.harmonics is None and trunc + main.quad_error > tol and nh >= cap:
            capped = f"max_harmonics = {settings.max_harmonics}" if cap == settings.max_harmonics else "the work budget"
        per, e_uni = _period(track, wheel, speed, settings, main)
    else:
        if settings.harmonics is not None:
            nh = settings.harmonics
            _check_budget(track, speed, settings, nh, nh if truncation_estimate is not None else nh + 1)
        else:
            _check_budget(track, speed, settings, 1, 2)
            # start where the uniform-track proxy alone is within the tolerance (cheap one-support
            # solves): below it the result would fail anyway, and a pass of this period costs more
            nh = _proxy_start(track, wheel, speed, settings, max(1, min(start_harmonics or 1, cap - 1)), tol, cap)
        main = solve_pass(track, wheel, speed, nh, settings, with_uniform=True,
                          max_panels=budget.node_budget(track, nh, settings.method))
        spent = budget.pass_cost(track, nh, speed, settings.method).work
        while True:
            proxy = proxy_error(track, wheel, speed, settings, nh)
            if truncation_estimate is not None:
                pair, check, ref_nh, cmp = float(truncation_estimate), "supplied", None, None
            else:
                cmp = solve_pass(track, wheel, speed, nh + 1, settings, with_uniform=True,
                                 max_panels=budget.node_budget(track, nh + 1, settings.method))
                pair, check, ref_nh = pair_error(main.energy, main.nt, cmp.energy, cmp.nt), "pair", nh + 1
            trunc = max(pair, proxy)
            per, e_uni = _period(track, wheel, speed, settings, main)
            total = main.quad_error + trunc + per.error
            if settings.harmonics is not None or total <= tol or per.error + main.quad_error > tol:
                break
            spent += budget.pass_cost(track, nh + 1, speed, settings.method).work
            # failed: the pair falls with nh, so one more; a resonance still ahead (the proxy
            # failed) is jumped to: the smallest nh whose proxy is within what remains
            room = max(tol - per.error - main.quad_error, 0.0)
            nxt = nh + 1 if pair >= proxy else _proxy_start(track, wheel, speed, settings, nh + 1, room, cap)
            following = budget.pass_cost(track, nxt + 1, speed, settings.method)
            if nxt + 1 > cap or cmp is None or not following.fits() or spent + following.work > budget.MAX_SOLVE_WORK:
                capped = (f"max_harmonics = {settings.max_harmonics}" if nxt + 1 > settings.max_harmonics
                          else "the work budget (trackdeg.core.budget)")
                break
            if nxt == nh + 1:
                main = cmp
            else:
                main = solve_pass(track, wheel, speed, nxt, settings, with_uniform=True,
                                  max_panels=budget.node_budget(track, nxt, settings.method))
                spent += budget.pass_cost(track, nxt, speed, settings.method).work
            nh = nxt
    parts = ErrorParts(main.quad_error, trunc, per.error, tol, nh, check, pair, proxy, per.kind,
                       main.quad_converged, capped, _undamped(track))
    return _result(track, speed, settings, main, parts, per, e_uni, ref_nh, cap)


def _result(track: Track, speed: float, settings: SolverSettings, p: Pass, parts: ErrorParts, per: PeriodCheck,
            e_uni: float, ref_nh: int | None, cap: int) -> Result:
    """The :class:`Result` of the reported pass, with its error parts and the message."""
    energy = p.energy
    dd, mdd, idx, rms, rms_dd = indicators(energy)
    dd_deg = float(dd[max(track.degraded)]) if track.degraded and max(track.degraded) < dd.size else float("nan")
    n = np.arange(-p.nt, p.nt + 1)
    Omega = 2.0 * np.pi * speed / track.period_length
    tc = np.linspace(0.0, track.period_length / speed, settings.history_points, endpoint=False)
    force = np.real(np.exp(1j * np.outer(tc, n) * Omega) @ p.F)
    static_deflection = p.static_deflection
    if settings.histories:
        th, rail_h, sleeper_h = _histories(track, speed, p, settings.history_points)
    else:
        th, rail_h, sleeper_h = np.zeros(0), np.zeros((track.n_supports, 0)), np.zeros((track.n_supports, 0))
    message = describe(parts)
    info = {
        "method": settings.method,
        "sleeper_harmonics": int(parts.nh),
        "harmonics_nt": int(p.nt),
        "harmonics_requested": settings.harmonics,
        "harmonics_limit": int(cap),
        "tolerance": settings.tolerance,
        "quadrature_tolerance": settings.quad_rtol,
        "quadrature_error": p.quad_error,
        "truncation_error": parts.truncation,
        "truncation_check": parts.truncation_check,
        "truncation_pair": parts.truncation_pair,
        "truncation_proxy": parts.truncation_proxy,
        "truncation_reference_harmonics": ref_nh,
        "end_deviation": per.end_deviation,
        "period_error": per.error,
        "period_check": per.kind,
        "error_parts": {"quadrature": p.quad_error, "truncation": parts.truncation, "period": per.error},
        "status": message,
        "frequency_nodes_theta": int(p.quad_theta.omega.size),
        "frequency_nodes_energy": int(p.quad_energy.omega.size),
        "n1": int(min(track.degraded)) if track.degraded else None,
        "n2": len(track.degraded),
        "n3": int(track.n_supports - 1 - max(track.degraded)) if track.degraded else None,
        "n_supports": track.n_supports,
        "solver_version": SOLVER_VERSION,
    }
    if not parts.converged:
        warnings.warn(f"solution at {speed * KMH_PER_M_PER_S:.1f} km/h: {message}; result flagged converged=False",
                      ConvergenceWarning, stacklevel=3)
    return Result(
        energy=energy, dd=dd, mdd=mdd, mdd_index=idx, rms=rms, rms_dd=rms_dd, dd_degraded=dd_deg,
        uniform_energy=e_uni, speed=speed, harmonics=n, contact_force_harmonics=p.F, contact_force_time=tc,
        contact_force=force, static_deflection=static_deflection, history_time=th, rail_displacement=rail_h,
        sleeper_displacement=sleeper_h, converged=parts.converged, error_estimate=parts.total, settings=info,
    )


def next_start_harmonics(nh: int) -> int:
    """The ``start_harmonics`` of the next solve of a family (the speeds of a sweep, the pad
    stiffnesses of a design curve) after a solve that took ``nh`` sleeper harmonics: one below
    it, at least 1 [-]. The required nh changes slowly along a family; starting one below lets
    it fall as well as rise, and every solve is checked as a single one is."""
    return max(1, int(nh) - 1)


def choose_harmonics(track: Track, wheel: Wheel, speed: float, settings: SolverSettings | None = None, *,
                     start: int | None = None) -> tuple[int, float]:
    """The sleeper harmonics the automatic choice of :func:`solve` takes for this period and
    speed, and the truncation estimate it reached there [-].

    For callers that fix nh for a group of similar periods (the pipeline: one traffic class on
    one track) and then solve each with that nh (pinned, optionally with the group's estimate
    as ``truncation_estimate``).

    Parameters
    ----------
    track, wheel, speed, settings
        As for :func:`solve` (``settings.harmonics`` is ignored: the choice is automatic).
    start : int, optional
        The nh to try first (:func:`solve`'s ``start_harmonics``).

    Returns
    -------
    tuple
        (nh, truncation error estimate at that nh).
    """
    base = replace(settings or SolverSettings(), harmonics=None, histories=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = solve(track, wheel, speed, base, start_harmonics=start)
    return int(r.settings["sleeper_harmonics"]), float(r.settings["truncation_error"])
