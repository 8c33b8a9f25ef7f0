"""The paper's parametric studies (§3 of Sadri, Lu & Steenbergen 2019) and the design chart.

Modules, bottom up:

- :mod:`~trackdeg.studies.names` the study names (no numerics; the CLI's help);
- :mod:`~trackdeg.studies.cases` the grids (:class:`Resolution`), one solve (:class:`Case`,
  :func:`solve_case`), a family carrying its harmonics (:func:`solve_chain`) and many in
  parallel (:func:`run_cases`); every solve with the solver's automatic, checked harmonics;
- :mod:`~trackdeg.studies.analysis` resonances, peaks and look-ups on the tables;
- :mod:`~trackdeg.studies.figs_3_to_5` (Figs. 3-5), :mod:`~trackdeg.studies.figs_6_to_8`
  (Figs. 6-8), :mod:`~trackdeg.studies.chart` (Figs. 9-10 and ``trackdeg design``): each
  study and its key numbers;
- :mod:`~trackdeg.studies.plots` the figures (matplotlib, imported on first use);
- :mod:`~trackdeg.studies.registry` the studies by name; :mod:`~trackdeg.studies.files`
  what a study writes (:func:`run_study`).

The names below are loaded on first use, so ``import trackdeg.studies`` imports no pandas or
matplotlib.
"""

from __future__ import annotations

from trackdeg._lazy import lazy_exports

_EXPORTS = {
    "STUDY_NAMES": "trackdeg.studies.names",
    "END_TOLERANCE": "trackdeg.studies.cases",
    "HARMONICS": "trackdeg.studies.cases",
    "MAX_EXTENSIONS": "trackdeg.studies.cases",
    "N1": "trackdeg.studies.cases",
    "N3": "trackdeg.studies.cases",
    "RESOLUTIONS": "trackdeg.studies.cases",
    "Case": "trackdeg.studies.cases",
    "Resolution": "trackdeg.studies.cases",
    "Tables": "trackdeg.studies.cases",
    "resolution": "trackdeg.studies.cases",
    "run_cases": "trackdeg.studies.cases",
    "solve_case": "trackdeg.studies.cases",
    "solve_chain": "trackdeg.studies.cases",
    "speed_cases": "trackdeg.studies.cases",
    "not_converged": "trackdeg.studies.cases",
    "STUDY_MAX_HARMONICS": "trackdeg.studies.cases",
    "convergence_summary": "trackdeg.studies.files",
    "first_peak": "trackdeg.studies.analysis",
    "nearest": "trackdeg.studies.analysis",
    "value_at": "trackdeg.studies.analysis",
    "wheel_track_resonance": "trackdeg.studies.analysis",
    "convergence": "trackdeg.studies.figs_3_to_5",
    "damping_benchmark": "trackdeg.studies.figs_3_to_5",
    "stiffness_ratio": "trackdeg.studies.figs_3_to_5",
    "degraded_count": "trackdeg.studies.figs_6_to_8",
    "parameters": "trackdeg.studies.figs_6_to_8",
    "saturation_count": "trackdeg.studies.figs_6_to_8",
    "subgrade": "trackdeg.studies.figs_6_to_8",
    "DesignResult": "trackdeg.studies.chart",
    "design": "trackdeg.studies.chart",
    "design_chart": "trackdeg.studies.chart",
    "log_parabola_minimum": "trackdeg.studies.chart",
    "plot_design": "trackdeg.studies.chart",
    "STUDIES": "trackdeg.studies.registry",
    "Study": "trackdeg.studies.registry",
    "study": "trackdeg.studies.registry",
    "key_numbers": "trackdeg.studies.files",
    "plot": "trackdeg.studies.files",
    "run_study": "trackdeg.studies.files",
    "write_study": "trackdeg.studies.files",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
