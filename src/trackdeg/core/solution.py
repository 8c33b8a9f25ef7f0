"""The input and output types of a solve: :class:`SolverSettings` and :class:`Result`.

:class:`SolverSettings` holds the numerical settings of :func:`trackdeg.core.solver.solve`
(tolerance, harmonics nh of Eq. (11) in [1], quadrature tolerance, method); :class:`Result`
holds the solution of one wheel passage over one period: the energies E_i of Eq. (42) in [1],
the indicators of §3.3 (Eqs. (43)-(46), :mod:`trackdeg.core.indicators`), the contact-force
harmonics of Eq. (8) and the displacement histories. :data:`SOLVER_VERSION` versions the
numbers a solve produces (stored with every evaluation).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackdeg.core.kernels import Method
from trackdeg.errors import ParameterError

__all__ = ["MIN_QUADRATURE_TOLERANCE", "MIN_TOLERANCE", "SOLVER_VERSION", "Result", "SolverSettings"]

#: Version of the solver's numbers; changes whenever a solve's output for the same input does.
#: 1.1: every result's error covers harmonic truncation and period length (issue 14).
SOLVER_VERSION = "1.1"
#: Smallest accepted ``tolerance`` [-]: below it the quadrature (at tolerance / 50) would ask
#: for less than ~1e-8 relative of double-precision sums over thousands of nodes.
MIN_TOLERANCE = 1e-6
#: Smallest accepted ``quadrature_tolerance`` [-].
MIN_QUADRATURE_TOLERANCE = 1e-10


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of :func:`solve`.

    Attributes
    ----------
    tolerance : float
        Target relative error on every E_i [-] (default 0.5 %): quadrature + truncation +
        period; in [:data:`MIN_TOLERANCE`, 0.5).
    harmonics : int or None
        Sleeper-spacing harmonics nh >= 1 kept (Nt = nh N + (N-1)//2). ``None`` (default)
        chooses nh automatically: the smallest nh (from ``max_harmonics``' range and the
        cost budget) whose full error estimate is within the tolerance. A pinned nh is
        checked just the same: its truncation estimate compares it with nh + 1 and the
        uniform-track proxy (docs/MODEL.md, "The error of a result").
    max_harmonics : int
        Upper bound of the automatic choice (the cost budget of :mod:`trackdeg.core.budget`
        may stop it lower).
    quadrature_tolerance : float or None
        Relative tolerance of the frequency integrals; default tolerance / 50. At least
        :data:`MIN_QUADRATURE_TOLERANCE`.
    method : {"structured", "dense"}
        How Theta(omega) is computed (same numbers; dense is for cross-checks).
    history_points : int
        Samples of the contact-force history over one period and of the support histories.
    histories : bool
        Compute the rail/sleeper displacement histories at the supports (for replay).
    """

    tolerance: float = 0.005
    harmonics: int | None = None
    max_harmonics: int = 24
    quadrature_tolerance: float | None = None
    method: Method = "structured"
    history_points: int = 128
    histories: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance) and MIN_TOLERANCE <= self.tolerance < 0.5):
            raise ParameterError("tolerance", f"must be in [{MIN_TOLERANCE:g}, 0.5), got {self.tolerance:g} (the "
                                 "frequency integrals run in double precision to tolerance / 50)")
        if self.harmonics is not None and self.harmonics < 1:
            raise ParameterError("harmonics", f"must be >= 1 (nh = 0 keeps no sleeper harmonic), got {self.harmonics}")
        if self.max_harmonics < 1:
            raise ParameterError("max_harmonics", f"must be >= 1, got {self.max_harmonics}")
        q = self.quadrature_tolerance
        if q is not None and not (math.isfinite(q) and MIN_QUADRATURE_TOLERANCE <= q < 0.5):
            raise ParameterError("quadrature_tolerance", f"must be in [{MIN_QUADRATURE_TOLERANCE:g}, 0.5), got {q:g}")
        if self.method not in ("structured", "dense"):
            raise ParameterError("method", f"unknown method {self.method!r}; valid: structured, dense")

    @property
    def quad_rtol(self) -> float:
        """The relative tolerance of the frequency integrals [-]: ``quadrature_tolerance``, or
        ``tolerance / 50`` when that is None."""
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
        Whether ``error_estimate`` (quadrature + truncation + period) is within the tolerance,
        the quadrature rules met theirs and the track has damping.
    error_estimate : float
        Estimated relative error on every E_i [-]: quadrature + harmonic truncation + period
        length (``settings["error_parts"]``), whatever the settings. The absolute error of DD_i,
        MDD and RMS(DD) is then at most 2 ``error_estimate`` max E_i [J].
    settings : dict
        The numerical settings used (method, nh, Nt, nodes, tolerances) and the error parts:
        ``quadrature_error``, ``truncation_error`` (with ``truncation_check``,
        ``truncation_pair``, ``truncation_proxy``), ``period_error`` (with ``period_check`` and,
        for hotspot periods, ``end_deviation``), and ``status``, the one-line message.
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
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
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

