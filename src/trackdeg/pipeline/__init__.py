"""The ranking pipeline, one module per concern:

- :mod:`~trackdeg.pipeline.orchestrator`: the one orchestrator, :func:`evaluate_network`, and
  its :class:`Runner` (how each step runs);
- :mod:`~trackdeg.pipeline.steps`: the steps as plain functions (map, solve, store, record);
- :mod:`~trackdeg.pipeline.results`: what the steps hand each other and the run's result;
- :mod:`~trackdeg.pipeline.mapping`: files -> per-track summaries and model sections;
- :mod:`~trackdeg.pipeline.recording_inputs`: the recordings' records from the pipeline's objects;
- :mod:`~trackdeg.pipeline.executors`: where work runs (process pools, Dask, worker set-up);
- :mod:`~trackdeg.pipeline.outdir`: the output folder (checked, recordings staged inside it and
  published by rename, stale staging folders removed);
- :mod:`~trackdeg.pipeline.preflight`: the store and the output folder checked before any work;
- :mod:`~trackdeg.pipeline.sweep`: speed sweeps of one track (the solver-only ``trackdeg sweep``).

Names are loaded on first use, so ``import trackdeg.pipeline.sweep`` (the solver CLI) does not
import the service stack.
"""

from __future__ import annotations

from trackdeg._lazy import lazy_exports

_EXPORTS = {
    "evaluate_network": "trackdeg.pipeline.orchestrator",
    "local_runner": "trackdeg.pipeline.orchestrator",
    "Runner": "trackdeg.pipeline.orchestrator",
    "load_and_map": "trackdeg.pipeline.steps",
    "evaluate_section": "trackdeg.pipeline.steps",
    "evaluation_jobs": "trackdeg.pipeline.jobs",
    "NetworkResult": "trackdeg.pipeline.results",
    "MappedNetwork": "trackdeg.pipeline.results",
    "StoreInputs": "trackdeg.pipeline.results",
    "RecordingPaths": "trackdeg.pipeline.results",
    "Evaluation": "trackdeg.network.evaluation",
    "parallel_map": "trackdeg.pipeline.executors",
    "sweep": "trackdeg.pipeline.sweep",
    "parse_speeds": "trackdeg.pipeline.sweep",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
