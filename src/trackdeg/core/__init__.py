"""The physics core: the double-periodic wheel/track model of Sadri, Lu & Steenbergen (2019).

Pure functions and small frozen dataclasses in SI units. This layer imports numpy, scipy, the
standard library and :mod:`trackdeg.errors` / :mod:`trackdeg.units` only (a test checks the
import graph); nothing here reads files, touches a database or knows an orchestrator.

Modules, bottom up:

- :mod:`~trackdeg.core.params` the parameters (Table 1 of [1]): rail, support, wheel, track;
- :mod:`~trackdeg.core.quadrature` the vectorised adaptive Gauss-Kronrod rule;
- :mod:`~trackdeg.core.dynamics` the element functions: rail, support, sleeper (Eqs. 18-21, 41);
- :mod:`~trackdeg.core.kernels`, :mod:`~trackdeg.core.structured_kernel` Theta = CO^-1 (Eq. 29);
- :mod:`~trackdeg.core.indicators` DD, MDD, RMS, RMS(DD) (Eqs. 43-46) and the §3.2 end criterion;
- :mod:`~trackdeg.core.solution` :class:`SolverSettings` and :class:`Result`;
- :mod:`~trackdeg.core.passes` one solution at fixed harmonics (Eqs. 8-42), the raw numbers;
- :mod:`~trackdeg.core.budget` the cost of a pass, estimated before it runs, and its budget;
- :mod:`~trackdeg.core.harmonics` the harmonic truncation estimate (pair and uniform proxy);
- :mod:`~trackdeg.core.checks` the period check and the error parts' message;
- :mod:`~trackdeg.core.solver` :func:`solve` (checked results) and the uniform-track energy;
- :mod:`~trackdeg.core.calibration` N1/N3 of a hotspot period (§3.2), :func:`solve_hotspot`;
- :mod:`~trackdeg.core.receptance` the stationary rail receptance;
- :mod:`~trackdeg.core.timedomain` the independent time-domain check.

The names below are the core's public API (they are also what the deprecated flat module
``trackdeg.model`` of trackdeg 0.1 resolves to).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from trackdeg.core.calibration import (
    MAX_CALIBRATED_SUPPORTS,
    PERIOD_GROWTH,
    calibrate_section_lengths,
    lengthened,
    solve_hotspot,
    solve_with_clean_ends,
)
from trackdeg.core.dynamics import rail_dynamic_stiffness, sleeper_transfer, support_dynamic_stiffness
from trackdeg.core.harmonics import PAIR_SAFETY, PROXY_SAFETY, TRUNCATION_SAFETY, truncation_error
from trackdeg.core.indicators import degradation_differences, end_deviation, indicators
from trackdeg.core.kernels import Method, harmonic_count
from trackdeg.core.params import DampingModel, Rail, Support, Track, Wheel, hotspot_track
from trackdeg.core.passes import PANEL_RATIO, PANEL_STEP, Pass, solve_pass
from trackdeg.core.receptance import Receptance, receptance
from trackdeg.core.solution import SOLVER_VERSION, Result, SolverSettings
from trackdeg.core.solver import choose_harmonics, clear_caches, solve, uniform_energy

__all__ = [
    "MAX_CALIBRATED_SUPPORTS",
    "PAIR_SAFETY",
    "PANEL_RATIO",
    "PANEL_STEP",
    "PERIOD_GROWTH",
    "PROXY_SAFETY",
    "SOLVER_VERSION",
    "TRUNCATION_SAFETY",
    "DampingModel",
    "Method",
    "Pass",
    "Rail",
    "Receptance",
    "Result",
    "SolverSettings",
    "Support",
    "Track",
    "Wheel",
    "calibrate_section_lengths",
    "choose_harmonics",
    "clear_caches",
    "degradation_differences",
    "end_deviation",
    "harmonic_count",
    "hotspot_track",
    "indicators",
    "lengthened",
    "rail_dynamic_stiffness",
    "receptance",
    "sleeper_transfer",
    "solve",
    "solve_hotspot",
    "solve_pass",
    "solve_with_clean_ends",
    "support_dynamic_stiffness",
    "truncation_error",
    "uniform_energy",
]
