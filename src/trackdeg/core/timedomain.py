"""Time-domain finite-element model of one wheel passing over a discretely supported rail.

An independent solver of the problem of §2 in [1] (Eqs. 1-6), written to validate the
frequency-domain solver of :mod:`trackdeg.core.solver` by a different method: direct integration in
time of a finite-element discretisation instead of Fourier series in space and time.

Model (SI units, displacements positive **downward**, the wheel travels towards +x):

- Rail: Timoshenko beam (Eqs. 3-4 in [1]) of two-node elements with the exact static
  ("interdependent interpolation") shape functions of Friedman & Kosmatka [2], which solve the
  homogeneous static Timoshenko equations exactly; consistent mass with translational
  (rho*A) and rotary (rho*I) inertia. Nodal degrees of freedom: deflection w and rotation psi.
- Supports at x_i = i l_s (Eqs. 5-6 in [1]): railpad Kelvin-Voigt element (k_p, c_p) between the
  rail node and a rigid sleeper mass M_s; ballast Kelvin-Voigt element (k_b, c_b) from the sleeper
  to the ground. The track is the period of :class:`~trackdeg.core.params.Track` (N supports)
  repeated ``periods`` times; the rail runs one sleeper spacing beyond the first and the last
  support and is clamped there (w = psi = 0), far from the evaluated period.
- Wheel: unsprung mass m_w on a linear contact spring k_H moving at constant speed v,
  m_w dd(w_w)/dt^2 = F_c + Q (Eq. 1), F_c = k_H (w_b(vt, t) - w_w) (Eq. 2) is the force **on the
  wheel** (mean -Q, compression); the rail is loaded by -F_c at x = vt (Eq. 3). The spring
  takes tension as well (no loss of contact), as in the linear model of [1].
- Time integration: Newmark average acceleration (gamma = 1/2, beta = 1/4), unconditionally
  stable and free of numerical damping. The wheel starts ``RUN_IN_BAYS`` from the rail end in
  the static equilibrium of that position and runs at least ``DEFAULT_LEAD_LENGTH`` before it
  reaches the evaluated period (the middle one) and after it leaves it.

Accuracy (measured, nominal 54E1 track with one support at r = 0.25, N = 33, default settings):
4 vs 8 elements per bay differ by <= 2e-5 (100 km/h) and 1.7e-4 (300 km/h) on every E_i;
halving dt changes E_i by <= 1.4e-4; 5 instead of 3 periods by <= 1.6e-4 (300 km/h). A run
takes about 1.5 s at 300 km/h and 4 s at 100 km/h on one core. The validation data are made by
``validation/make_timedomain_reference.py``.

Layout: the Timoshenko element is :mod:`trackdeg.core.timoshenko_element` (its functions are
re-exported here), the assembly of the constant matrices :mod:`trackdeg.core.timedomain_assembly`;
this module holds the settings, the result type and the time stepping (:func:`simulate_passage`).

The trap, and its fix
---------------------
Interpolating the rail deflection at the contact point with the element shape functions misses
the kink of the deflection under a point load inside an element (for a Timoshenko beam even the
slope jumps, by F/(kappa A G)). The wheel then runs over a spurious roughness with the element
length as wavelength and the dissipated energy is inflated and depends on the mesh (measured
on uniform nominal track at 100 km/h: +5 % with 2, +8 % with 4 elements per bay, the
node-passing frequency v/h then sitting near the ~200 Hz contact resonance). Because the shape
functions are exact static solutions, the exact static deflection under a point load at
distance a from the left node of an element of length L is the interpolated nodal solution
(with consistent nodal loads) **plus** the deflection of a clamped-clamped beam of length L
loaded at a (:func:`interior_compliance`). That compliance is put in series with k_H: the
contact spring of the discrete model has the position-dependent stiffness 1 / (1/k_H + c(a)).
At the nodes c = 0; at mid-element of 0.15 m on 54E1 it is about 30 % of 1/k_H, so the
correction is far from small.

Efficiency
----------
All constant matrices (rail, supports, wheel mass) form the Newmark effective matrix
A = K + M/(beta dt^2) + gamma C/(beta dt), factorised once (``scipy.sparse.linalg.splu``). The
moving contact spring adds the rank-1 term k g g^T, g = [N_w(a) on the element's rail dofs; -1
on the wheel], handled by the Sherman-Morrison formula. A^{-1} applied to the four rail dofs of
the element under the wheel is computed once per element (the wheel dof decouples in A), so each
time step costs one sparse LU solve (two triangular solves) and a few vector operations.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution of a
   spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
.. [2] Z. Friedman, J. B. Kosmatka (1993). An improved two-node Timoshenko beam finite element.
   Computers & Structures 47(3), 473-481. https://doi.org/10.1016/0045-7949(93)90243-7
.. [3] N. M. Newmark (1959). A method of computation for structural dynamics. J. Eng. Mech.
   Div. ASCE 85(EM3), 67-94.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import splu, spsolve

from trackdeg.core.params import Track, Wheel
from trackdeg.core.timedomain_assembly import assemble_track_system
from trackdeg.core.timoshenko_element import element_mass, element_stiffness, interior_compliance, shape_functions
from trackdeg.errors import ParameterError

__all__ = [
    "DEFAULT_LEAD_LENGTH",
    "DEFAULT_STEPS_PER_ELEMENT",
    "MAX_RESOLVED_FREQUENCY",
    "RUN_IN_BAYS",
    "STEPS_PER_PERIOD",
    "TimeDomainResult",
    "default_periods",
    "default_time_step",
    "element_mass",
    "element_stiffness",
    "interior_compliance",
    "shape_functions",
    "simulate_passage",
]

#: Newmark average-acceleration parameters [-] ([3]; trapezoidal rule, no numerical damping).
NEWMARK_GAMMA = 0.5
NEWMARK_BETA = 0.25

#: Default time-step limits (see :func:`default_time_step`): time steps per element passing
#: time h/v [-], the highest frequency to resolve [Hz] (above the pinned-pinned resonance, about
#: 945 Hz for 54E1 on 0.6 m, and well above the ~200 Hz contact-force peak that carries the
#: energy) and time steps per period of that frequency [-].
DEFAULT_STEPS_PER_ELEMENT = 16
MAX_RESOLVED_FREQUENCY = 1000.0
STEPS_PER_PERIOD = 16

#: Sleeper bays [-] between a clamped rail end and the wheel's start (and stop) position. Near
#: the clamp the static deflection under the wheel is smaller (0.8 instead of 1.1 mm one bay
#: from it); a wheel starting there drops into the track and rings, which at 300 km/h still
#: disturbs E by 0.7 % 12 m later. Four bays (2.4 m) cut that start-up transient ten-fold
#: (measured: 3 and 6 bays give the same energies).
RUN_IN_BAYS = 4

#: Default length of track [m] the wheel runs from its start to the evaluated period, and from
#: it to the stop. The remaining start-up transient (static start of a moving wheel) decays with
#: distance; on uniform nominal track at 300 km/h it disturbs E by at most 5e-4 beyond 12 m
#: (measured at 12-24 m; < 1e-5 at 100 km/h). Checked in the tests with more periods.
DEFAULT_LEAD_LENGTH = 15.0


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeDomainResult:
    """Result of :func:`simulate_passage`.

    Attributes
    ----------
    energy : ndarray, shape (N,)
        E_i = c_b,i int v_s,i(t)^2 dt [J], the energy dissipated in the ballast damper of support
        i of the evaluated period during the whole passage (trapezoidal rule, consistent with
        the Newmark scheme); indexed like ``track.supports``.
    time : ndarray, shape (n_t,)
        Time [s], 0 at the start position.
    contact_position : ndarray, shape (n_t,)
        Wheel position x = x_0 + v t [m], measured from support 0 of the evaluated period.
    contact_force : ndarray, shape (n_t,)
        F_c [N], the force on the wheel (Eq. 2 in [1]); negative in compression, mean -Q.
    wheel_displacement : ndarray, shape (n_t,)
        w_w [m], positive downward.
    rail_displacement_at_supports : ndarray, shape (n_t, N)
        Rail deflection at the supports of the evaluated period [m], positive downward.
    sleeper_displacement : ndarray, shape (n_t, N)
        Sleeper displacement w_s,i of the evaluated period [m], positive downward.
    support_position : ndarray, shape (N,)
        x_i = i l_s of the evaluated supports [m], in the frame of ``contact_position``.
    dt : float
        Time step [s].
    elements_per_bay : int
        Rail elements per sleeper spacing [-].
    periods : int
        Number of track periods modelled [-].
    evaluated_period : int
        Index (0-based) of the evaluated period among the ``periods``.
    """

    energy: NDArray[np.float64]
    time: NDArray[np.float64]
    contact_position: NDArray[np.float64]
    contact_force: NDArray[np.float64]
    wheel_displacement: NDArray[np.float64]
    rail_displacement_at_supports: NDArray[np.float64]
    sleeper_displacement: NDArray[np.float64]
    support_position: NDArray[np.float64]
    dt: float
    elements_per_bay: int
    periods: int
    evaluated_period: int


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------
def default_time_step(track: Track, speed: float, elements_per_bay: int) -> float:
    """The default Newmark time step [s].

    dt = min(h / (v n_e), 1 / (n_p f_max)) with h = l_s / elements_per_bay the element length:

    - h / v is the element passing time; ``DEFAULT_STEPS_PER_ELEMENT`` = 16 steps per element
      resolve the position-dependent contact stiffness and the shape-function weights along the
      element (the contact "sees" the mesh at the node-passing frequency v/h);
    - f_max = ``MAX_RESOLVED_FREQUENCY`` = 1 kHz with ``STEPS_PER_PERIOD`` = 16 steps per
      period: the average-acceleration rule has a relative period error of (omega dt)^2 / 12,
      0.013 at 1 kHz and 5e-4 at the 200 Hz contact-force peak; the energy, carried by the
      quasi-static passage and the low-frequency response, converges faster (O(dt^2), shown in
      the tests by halving dt).
    """
    h = track.sleeper_spacing / elements_per_bay
    return min(h / (speed * DEFAULT_STEPS_PER_ELEMENT), 1.0 / (STEPS_PER_PERIOD * MAX_RESOLVED_FREQUENCY))


def default_periods(track: Track) -> int:
    """The default number of periods [-]: the evaluated one plus enough on each side that the
    wheel runs at least ``DEFAULT_LEAD_LENGTH`` from its start to the evaluated period and
    from there to its stop (the start is ``RUN_IN_BAYS`` into the first period)."""
    lead_length = DEFAULT_LEAD_LENGTH + RUN_IN_BAYS * track.sleeper_spacing
    lead = max(1, math.ceil(lead_length / track.period_length - 1e-12))
    return 2 * lead + 1


def _minimum_periods(track: Track) -> int:
    """The fewest periods [-] that keep the wheel's start and stop (``RUN_IN_BAYS`` from the
    rail ends) outside the evaluated period."""
    lead = max(1, math.ceil(RUN_IN_BAYS / track.n_supports - 1e-12))
    return 2 * lead + 1


def _check_settings(
    track: Track,
    wheel: Wheel,
    speed: float,
    elements_per_bay: int,
    periods: int | None,
    dt: float | None,
) -> None:
    if not isinstance(track, Track):
        raise ParameterError("track", f"must be a trackdeg.Track, got {type(track).__name__}")
    if not isinstance(wheel, Wheel):
        raise ParameterError("wheel", f"must be a trackdeg.Wheel, got {type(wheel).__name__}")
    if not (isinstance(speed, int | float) and math.isfinite(speed)) or speed <= 0.0:
        raise ParameterError("speed", f"must be a finite number > 0 [m/s], got {speed!r}")
    v_cr = track.critical_speed()
    if speed >= v_cr:
        raise ParameterError("speed", f"{speed:.4g} m/s is at or above the critical speed estimate {v_cr:.4g} m/s")
    if isinstance(elements_per_bay, bool) or not isinstance(elements_per_bay, int) or elements_per_bay < 1:
        raise ParameterError("elements_per_bay", f"must be an integer >= 1, got {elements_per_bay!r}")
    if periods is not None:
        p_min = _minimum_periods(track)
        ok = isinstance(periods, int) and not isinstance(periods, bool) and periods >= 3
        # the wheel starts and stops RUN_IN_BAYS from the rail ends, outside the evaluated period
        if ok and min(periods // 2, periods - periods // 2 - 1) * track.n_supports < RUN_IN_BAYS:
            ok = False
        if not ok:
            raise ParameterError(
                "periods",
                f"must be an integer >= {p_min} for a period of {track.n_supports} supports "
                f"(lead-in, evaluated, lead-out) or None, got {periods!r}",
            )
    if dt is not None:
        if not (isinstance(dt, int | float) and math.isfinite(dt)) or dt <= 0.0:
            raise ParameterError("dt", f"must be a finite number > 0 [s] or None, got {dt!r}")
        t_element = track.sleeper_spacing / elements_per_bay / speed
        if dt > 0.5 * t_element:
            raise ParameterError(
                "dt",
                f"{dt:.3g} s exceeds half the element passing time {t_element:.3g} s; "
                "the contact would skip through elements",
            )



def simulate_passage(
    track: Track,
    wheel: Wheel,
    speed: float,
    *,
    elements_per_bay: int = 4,
    periods: int | None = None,
    dt: float | None = None,
) -> TimeDomainResult:
    """Integrate in time one passage of the wheel over ``periods`` repetitions of ``track``.

    Parameters
    ----------
    track : Track
        One period: rail, sleeper spacing l_s [m] and the N supports, in the direction of travel.
    wheel : Wheel
        Unsprung mass m_w [kg], static load Q [N] and contact stiffness k_H [N/m].
    speed : float
        v [m/s], constant, 0 < v < the track's critical-speed estimate.
    elements_per_bay : int
        Rail elements per sleeper spacing [-]; h = l_s / elements_per_bay.
    periods : int or None
        Periods of the track modelled [-], >= 3 and enough that the wheel's start and stop
        (``RUN_IN_BAYS`` from the rail ends) lie outside the evaluated period, which is
        ``periods // 2``. ``None``: :func:`default_periods` (the wheel runs at least
        ``DEFAULT_LEAD_LENGTH`` m before and after the evaluated period).
    dt : float or None
        Time step [s]; ``None``: :func:`default_time_step`. At most half the element passing
        time.

    Returns
    -------
    TimeDomainResult
        Energies of the evaluated period and time histories; see its attributes.

    Raises
    ------
    ParameterError
        For a non-positive or supercritical speed, or invalid discretisation settings.

    Notes
    -----
    The wheel starts over support ``RUN_IN_BAYS`` of the first period, in the static
    equilibrium of that position, and stops as far before the last support of the last period.
    Equations of motion: Eq. (1)-(2) for the wheel, Eqs. (3)-(4) for the rail (FE discretised), Eqs. (5)-(6) for the
    supports in [1]. The contact spring has the stiffness 1/(1/k_H + c(a)) with c the element
    interior compliance of :func:`interior_compliance` (see the module docstring), so that the
    static contact deflection is exact for every load position, not only at the nodes.
    """
    _check_settings(track, wheel, speed, elements_per_bay, periods, dt)
    n_per = len(track.supports)
    n_periods = default_periods(track) if periods is None else periods
    step = default_time_step(track, speed, elements_per_bay) if dt is None else float(dt)
    evaluated = n_periods // 2
    l_s = track.sleeper_spacing
    rail = track.rail
    sys_ = assemble_track_system(track, wheel, n_periods, elements_per_bay)
    stiff, damp, mass, edofs = sys_.stiffness, sys_.damping, sys_.mass, sys_.element_dofs
    wheel_dof, n_dof = sys_.wheel_dof, sys_.n_dof
    n_sup, n_el, h = sys_.n_supports, len(edofs), sys_.element_length

    # ---- contact kinematics -------------------------------------------------------------
    k_h = wheel.contact_stiffness
    q = wheel.static_load
    x0 = RUN_IN_BAYS * l_s  # start over support RUN_IN_BAYS of the first period
    x_end = (n_sup - 1 - RUN_IN_BAYS) * l_s  # stop as far from the other end
    n_steps = math.ceil((x_end - x0) / (speed * step) - 1e-9)
    time = np.asarray(step * np.arange(n_steps + 1), dtype=np.float64)
    x_c = np.asarray(x0 + speed * time, dtype=np.float64)
    # element under the wheel and the local coordinate xi = a/h; a point on a node belongs to
    # the element on its right (c = 0 and the shape functions agree there anyway), except at
    # the end, which stays clear of the clamped last element
    rel = (x_c - sys_.x_left) / h
    elem = np.minimum(np.floor(rel + 1e-12).astype(np.int64), n_el - 2)
    xi = np.clip(rel - elem, 0.0, 1.0)
    n_w, _ = shape_functions(rail, h, xi)  # (n_t, 4)
    k_eff = 1.0 / (1.0 / k_h + interior_compliance(rail, h, xi * h))  # [N/m]

    # ---- static start (wheel at rest at x0) -----------------------------------------------
    force = np.zeros(n_dof)
    force[wheel_dof] = q  # gravity on the wheel, downward positive (Eq. 1 in [1])

    def contact_vector(n: int) -> NDArray[np.float64]:
        g = np.zeros(n_dof)
        g[edofs[elem[n]]] = n_w[n]
        g[wheel_dof] = -1.0
        return g

    g0 = contact_vector(0)
    g0_col = sp.csc_matrix(g0[:, None])
    u = spsolve(sp.csc_matrix(stiff + k_eff[0] * (g0_col @ g0_col.T)), force)
    vel = np.zeros(n_dof)
    acc = np.zeros(n_dof)  # static equilibrium: M a = f - K u - C v = 0

    # ---- Newmark effective matrix, factorised once ---------------------------------------
    a0 = 1.0 / (NEWMARK_BETA * step**2)
    a1 = NEWMARK_GAMMA / (NEWMARK_BETA * step)
    a2 = 1.0 / (NEWMARK_BETA * step)
    a3 = 1.0 / (2.0 * NEWMARK_BETA) - 1.0
    a4 = NEWMARK_GAMMA / NEWMARK_BETA - 1.0
    a5 = 0.5 * step * (NEWMARK_GAMMA / NEWMARK_BETA - 2.0)
    lu = splu(sp.csc_matrix(stiff + a0 * mass + a1 * damp))
    # A is diagonal in the wheel dof (the wheel couples only through the contact spring):
    inv_a_wheel = 1.0 / (a0 * wheel.unsprung_mass)

    # ---- outputs ------------------------------------------------------------------------
    ev = slice(evaluated * n_per, (evaluated + 1) * n_per)
    ev_rail = sys_.rail_dof[ev]
    ev_sleeper = sys_.sleeper_dof[ev]
    hist_rail = np.empty((n_steps + 1, n_per))
    hist_sleeper = np.empty((n_steps + 1, n_per))
    hist_vs = np.empty((n_steps + 1, n_per))
    hist_force = np.empty(n_steps + 1)
    hist_wheel = np.empty(n_steps + 1)

    def record(n: int, g_dofs: NDArray[np.int64], g_w: NDArray[np.float64], k_c: float) -> None:
        hist_rail[n] = u[ev_rail]
        hist_sleeper[n] = u[ev_sleeper]
        hist_vs[n] = vel[ev_sleeper]
        hist_wheel[n] = u[wheel_dof]
        hist_force[n] = k_c * (g_w @ u[g_dofs] - u[wheel_dof])  # Eq. (2), force on the wheel

    record(0, edofs[elem[0]], n_w[0], float(k_eff[0]))

    # ---- time stepping ------------------------------------------------------------------
    current_elem = -1
    z_rail = np.empty((n_dof, 4))
    for n in range(1, n_steps + 1):
        e = int(elem[n])
        dofs = edofs[e]
        if e != current_elem:
            # A^{-1} on the element's four rail dofs, once per element (Sherman-Morrison)
            unit = np.zeros((n_dof, 4))
            unit[dofs, np.arange(4)] = 1.0
            z_rail = lu.solve(unit)
            current_elem = e
        gw = n_w[n]
        kc = float(k_eff[n])
        rhs = force + mass @ (a0 * u + a2 * vel + a3 * acc) + damp @ (a1 * u + a4 * vel + a5 * acc)
        y = lu.solve(rhs)
        # z = A^{-1} g with g = [n_w on dofs; -1 on the wheel]
        z = z_rail @ gw
        z[wheel_dof] -= inv_a_wheel
        g_y = gw @ y[dofs] - y[wheel_dof]
        g_z = gw @ z[dofs] - z[wheel_dof]
        u_new = y - (kc * g_y / (1.0 + kc * g_z)) * z
        acc_new = a0 * (u_new - u) - a2 * vel - a3 * acc
        vel = vel + step * ((1.0 - NEWMARK_GAMMA) * acc + NEWMARK_GAMMA * acc_new)
        acc = acc_new
        u = u_new
        record(n, dofs, gw, kc)

    # ---- energy dissipated in the ballast dampers (trapezoidal rule) ---------------------
    vs2 = hist_vs**2
    energy = sys_.ballast_damping[ev] * step * (vs2.sum(axis=0) - 0.5 * (vs2[0] + vs2[-1]))
    x_ev0 = evaluated * n_per * l_s
    return TimeDomainResult(
        energy=energy,
        time=time,
        contact_position=x_c - x_ev0,
        contact_force=hist_force,
        wheel_displacement=hist_wheel,
        rail_displacement_at_supports=hist_rail,
        sleeper_displacement=hist_sleeper,
        support_position=np.asarray(np.arange(n_per) * l_s, dtype=np.float64),
        dt=step,
        elements_per_bay=elements_per_bay,
        periods=n_periods,
        evaluated_period=evaluated,
    )
