"""The studies by name: each one's compute function, key numbers, figures and title
(:data:`STUDIES`, in the order of :data:`trackdeg.studies.names.STUDY_NAMES`).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trackdeg.errors import ParameterError
from trackdeg.studies import plots
from trackdeg.studies.cases import Tables
from trackdeg.studies.chart import design_chart, key_design
from trackdeg.studies.figs_3_to_5 import (
    convergence,
    damping_benchmark,
    key_convergence,
    key_damping,
    key_ratio,
    stiffness_ratio,
)
from trackdeg.studies.figs_6_to_8 import (
    degraded_count,
    key_count,
    key_parameters,
    key_subgrade,
    parameters,
    subgrade,
)
from trackdeg.studies.names import STUDY_NAMES


@dataclass(frozen=True)
class Study:
    """One study: its compute function ``(resolution, jobs=, show_progress=) -> tables``, its
    key numbers ``tables -> dict``, its figures ``(tables, folder) -> [PNG paths]`` and a
    one-line title (the figure of [1] it reproduces)."""

    title: str
    compute: Callable[..., Tables]
    key_numbers: Callable[[Tables], dict[str, Any]]
    plot: Callable[[Tables, Path], list[Path]]


#: Every study of ``trackdeg study``, by name.
STUDIES: dict[str, Study] = {
    "convergence": Study("Fig. 3: model convergence (N1/N3, harmonics)", convergence, key_convergence,
                         plots.plot_convergence),
    "damping-benchmark": Study("Fig. 4: benchmark with constant ballast damping", damping_benchmark, key_damping,
                               plots.plot_damping),
    "stiffness-ratio": Study("Fig. 5: stiffness ratio r = 0.25 / 0.5 / 0.75", stiffness_ratio, key_ratio,
                             plots.plot_ratio),
    "degraded-count": Study("Fig. 6: number of adjacent degraded supports", degraded_count, key_count,
                            plots.plot_count),
    "subgrade": Study("Fig. 7: ballast/subgrade stiffness x stiffness ratio", subgrade, key_subgrade,
                      plots.plot_subgrade),
    "parameters": Study("Fig. 8: all parameters of Table 1", parameters, key_parameters, plots.plot_parameters),
    "design-chart": Study("Figs. 9-10: design chart (ballast x pad stiffness)", design_chart, key_design,
                          plots.plot_design_chart),
}


def study(name: str) -> Study:
    """The :class:`Study` named ``name``.

    Raises
    ------
    trackdeg.errors.ParameterError
        For an unknown name (the message lists the valid ones).
    """
    try:
        return STUDIES[name]
    except KeyError:
        raise ParameterError("study", f"unknown study {name!r}; valid: {', '.join(STUDY_NAMES)}, all") from None
