"""The ranking pipeline: steps (map, solve, store, record), the one orchestrator
:func:`evaluate_network`, the executors (local processes, Dask) and the result types.

Names are loaded on first use, so ``import trackdeg.pipeline.executors`` (the solver CLI's
process pool) does not import the service stack.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "evaluate_network": "trackdeg.pipeline.steps",
    "load_and_map": "trackdeg.pipeline.steps",
    "evaluate_section": "trackdeg.pipeline.steps",
    "NetworkResult": "trackdeg.pipeline.steps",
    "EvaluationOutcome": "trackdeg.pipeline.steps",
    "MappedNetwork": "trackdeg.pipeline.steps",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
