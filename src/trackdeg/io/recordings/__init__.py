"""Per-run recordings: an MCAP file for Foxglove-style tools and a Rerun ``.rrd`` for the Rerun viewer.

Pure writers and readers: nothing here touches the store, Prefect or the solver. The writers take
a :class:`RunSummary`, one :class:`TrackRecord` per track, the run's
:class:`~trackdeg.network.evaluation.Evaluation` objects and ``hotspot_ids`` (section key -> the
store's hotspot id); the ranking in ``RunSummary.top`` is the caller's (the run's one ranking).
``mcap`` and ``rerun`` are imported lazily inside the functions that need them, so importing this
package is cheap. The layout is documented in ``docs/RECORDINGS.md``.

Modules
-------
- :mod:`~trackdeg.io.recordings.records`: :class:`TrackRecord`, :class:`RunSummary`, the writers'
  checks of the evaluations, the profile decimation (:func:`decimate_indices`);
- :mod:`~trackdeg.io.recordings.naming`: :func:`safe_name`, unique names, :func:`recording_paths`;
- :mod:`~trackdeg.io.recordings.files`: atomic writes (no partial file is ever left);
- :mod:`~trackdeg.io.recordings.mcap`: ``run-<id>.mcap`` (channels, messages, log-time rule);
- :mod:`~trackdeg.io.recordings.rerun` (+ ``rerun_arrow``): ``run-<id>.rrd`` and its blueprint;
  :mod:`~trackdeg.io.recordings.rerun_read`: reading it back.

Units
-----
Every field name carries its unit (``_m``, ``_J``, ``_N``, ``_s``, ``_kmh``, ``_kN``, ``_kg``,
``_MN_per_m``); values are written as given, with no conversion, so a value read back from either
file equals the given value. ``dd_J`` is DD_i = E_{i+1} - E_i (Eq. (45) in [1]), N - 1 values.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

from trackdeg.errors import RecordingError
from trackdeg.io.recordings.files import atomic_file, write_file_atomically
from trackdeg.io.recordings.mcap import (
    LOG_TIME_NS_PER_M,
    LOG_TIME_RULE,
    RECORDINGS_VERSION,
    SCHEMA_NAMES,
    dissipation_message,
    log_time_ns,
    mcap_bytes,
    mcap_schemas,
    read_mcap,
    read_mcap_log_times,
    response_message,
    summary_message,
    write_mcap,
)
from trackdeg.io.recordings.naming import (
    SAFE_NAME_MAX_LENGTH,
    RecordingNames,
    recording_paths,
    rrd_part_path,
    rrd_parts_of,
    safe_name,
    unique_names,
)
from trackdeg.io.recordings.records import (
    MAX_PROFILE_POINTS,
    RunSummary,
    TrackRecord,
    check_evaluations,
    decimate_indices,
    evaluation_group,
    evaluation_label,
)
from trackdeg.io.recordings.rerun import (
    BLUEPRINT_MAX_HOTSPOTS,
    BLUEPRINT_MAX_TRACKS,
    CHAINAGE_MM_PER_M,
    RERUN_APP_ID,
    RRD_PART_EVALUATIONS,
    hotspot_order,
    write_rrd,
    write_rrd_parts,
)
from trackdeg.io.recordings.rerun_read import RrdContents, check_rrd, check_rrd_set, read_rrd

__all__ = [
    "BLUEPRINT_MAX_HOTSPOTS",
    "BLUEPRINT_MAX_TRACKS",
    "CHAINAGE_MM_PER_M",
    "LOG_TIME_NS_PER_M",
    "LOG_TIME_RULE",
    "MAX_PROFILE_POINTS",
    "RECORDINGS_VERSION",
    "RERUN_APP_ID",
    "RRD_PART_EVALUATIONS",
    "SAFE_NAME_MAX_LENGTH",
    "SCHEMA_NAMES",
    "RecordingError",
    "RecordingNames",
    "RrdContents",
    "RunSummary",
    "TrackRecord",
    "atomic_file",
    "check_evaluations",
    "check_rrd",
    "check_rrd_set",
    "decimate_indices",
    "dissipation_message",
    "evaluation_group",
    "evaluation_label",
    "hotspot_order",
    "log_time_ns",
    "mcap_bytes",
    "mcap_schemas",
    "read_mcap",
    "read_mcap_log_times",
    "read_rrd",
    "recording_paths",
    "response_message",
    "safe_name",
    "summary_message",
    "unique_names",
    "write_file_atomically",
    "write_mcap",
    "write_rrd",
    "write_rrd_parts",
    "rrd_part_path",
    "rrd_parts_of",
]
