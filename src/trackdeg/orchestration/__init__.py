"""Prefect orchestration: a flow whose tasks wrap the steps of :mod:`trackdeg.pipeline`."""
