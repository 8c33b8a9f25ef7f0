"""What the pipeline's steps hand each other, and the result of a run.

Small frozen dataclasses, in the order a run builds them: :class:`TrackProfileData` and
:class:`MappedNetwork` (step 1, mapping), the evaluations (step 2,
:class:`trackdeg.network.evaluation.Evaluation`), :class:`StoreInputs` (step 3),
:class:`RecordingPaths` (step 4) and :class:`NetworkResult` (the run).

Units: SI inside; the store's and recordings' field names carry their units (km/h, kN, MN/m).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trackdeg.core.params import NOMINAL_SLEEPER_SPACING
from trackdeg.network.evaluation import Evaluation
from trackdeg.network.harmonic_groups import GroupHarmonics, HarmonicsGroupKey
from trackdeg.network.sections import Section
from trackdeg.network.types import TrafficClass
from trackdeg.pipeline.mapping import NetworkMap

if TYPE_CHECKING:
    from trackdeg.io.profile_extras import ProfileExtras
    from trackdeg.store import HotspotInput, RunInput, TrackSummaryInput

#: One unit of solver work: a section under one traffic class of its track, with the sleeper
#: harmonics of its group (:func:`trackdeg.pipeline.harmonics.calibrate_harmonics`; None: automatic).
Job = tuple[Section, TrafficClass, GroupHarmonics | None]

#: Hotspots shown in the console, the Prefect artifact and the recordings' run summary.
TOP_N = 10


@dataclass(frozen=True)
class TrackProfileData:
    """The (decimated) measured profile of one track, for the store and the recordings.

    Attributes
    ----------
    line_id, track : str
    step : int
        Sleepers per kept point (1 = every sleeper); a block keeps its softest sleeper.
    sleeper : tuple of int
        Sleeper numbers as in the file.
    chainage_m : tuple of float
        [m].
    stiffness_MN_per_m : tuple of float
        Measured support stiffness [MN/m].
    baseline_MN_per_m : tuple of float
        Rolling-median baseline at the same sleepers [MN/m].
    r : tuple of float
        Stiffness ratio k / baseline [-].
    sleeper_spacing_m : float
        Design sleeper spacing of the track [m] (default: Table 1's nominal).
    """

    line_id: str
    track: str
    step: int
    sleeper: tuple[int, ...]
    chainage_m: tuple[float, ...]
    stiffness_MN_per_m: tuple[float, ...]
    baseline_MN_per_m: tuple[float, ...]
    r: tuple[float, ...]
    sleeper_spacing_m: float = NOMINAL_SLEEPER_SPACING


@dataclass(frozen=True)
class MappedNetwork:
    """What :func:`trackdeg.pipeline.steps.load_and_map` found: the network map, per-track
    profiles and provenance.

    Attributes
    ----------
    network : NetworkMap
    profiles : mapping
        (line_id, track) -> :class:`TrackProfileData` (a dict, or a
        :class:`~trackdeg.pipeline.spill.SpilledMapping` for a spilled run).
    input_hashes : dict
        SHA-256 (hex) of the files' bytes, ``{"profile": ..., "operations": ...}``.
    parameters : dict
        The mapping parameters that change the result (part of the run key).
    timings : dict
        ``map_s`` (validation, ingest and sections), ``profiles_s`` (the stored profiles,
        built during the mapping pass) and ``harmonics_s`` (the groups' harmonic counts) [s].
    harmonics : dict
        Group key (:func:`trackdeg.network.harmonic_groups.harmonics_group_key`) ->
        :class:`~trackdeg.network.harmonic_groups.GroupHarmonics`, calibrated on the group's
        most severe section (:func:`trackdeg.pipeline.harmonics.calibrate_harmonics`); a group
        missing here is solved with automatic harmonics.
    input_files : dict
        The files' names, ``{"profile": ..., "operations": ...}``.
    extras : trackdeg.io.profile_extras.ProfileExtras or None
        The profile's measurement date and sleeper coordinates, where it gives them.
    """

    network: NetworkMap
    profiles: Mapping[tuple[str, str], TrackProfileData]
    input_hashes: dict[str, str]
    parameters: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)
    harmonics: dict[HarmonicsGroupKey, GroupHarmonics] = field(default_factory=dict)
    input_files: dict[str, str] = field(default_factory=dict)
    extras: ProfileExtras | None = None

    @property
    def sections(self) -> Sequence[Section]:
        """The model sections (one per hotspot and direction of travel)."""
        return self.network.sections


@dataclass(frozen=True)
class StoreInputs:
    """The arguments of :func:`trackdeg.store.write_run` besides the URL and the ranking.

    Attributes
    ----------
    run : trackdeg.store.RunInput
    tracks : sequence of trackdeg.store.TrackSummaryInput
    hotspots : sequence of trackdeg.store.HotspotInput
    evaluations : sequence of Evaluation
        Lists, or :class:`~trackdeg.pipeline.spill.Spill` s for a spilled run (the consumers
        iterate them, never hold them whole).
    """

    run: RunInput
    tracks: Sequence[TrackSummaryInput]
    hotspots: Sequence[HotspotInput]
    evaluations: Sequence[Evaluation]


@dataclass(frozen=True)
class RecordingPaths:
    """Where a run's recordings are (after :func:`trackdeg.pipeline.steps.publish_recordings`).

    ``rrd_parts``: the Rerun recording's further files beside ``rrd`` (``<stem>.part-002.rrd``,
    ...), for a run of more than :data:`trackdeg.io.recordings.RRD_PART_EVALUATIONS`
    evaluations (:func:`trackdeg.io.recordings.write_rrd_parts`); empty where it is one file.
    """

    mcap: Path
    rrd: Path
    rrd_parts: tuple[Path, ...] = ()

    @property
    def rrd_files(self) -> tuple[Path, ...]:
        """Every file of the Rerun recording: ``rrd``, then its parts."""
        return (self.rrd, *self.rrd_parts)


@dataclass(frozen=True)
class NetworkResult:
    """The result of one run.

    Attributes
    ----------
    run_id : int
    run_key : str
    created : bool
        False if the store already held this run (same inputs, parameters, solver version).
    n_sections, n_evaluations : int
    ranking : list of dict
        The top hotspots (store ranking columns: rank, hotspot, line_id, track, score_J_per_year, ...).
    recordings : RecordingPaths or None
    timings : dict
        Seconds per step: ``check_s`` (store and output folder checks), ``map_s``, ``profiles_s``,
        ``solve_s``, ``store_s``, ``recordings_s``, ``total_s``.
    line_summary : list of dict
        Per line: tracks, length, hotspots, summed score [J/yr].
    """

    run_id: int
    run_key: str
    created: bool
    n_sections: int
    n_evaluations: int
    ranking: list[dict[str, Any]]
    recordings: RecordingPaths | None
    timings: dict[str, float]
    line_summary: list[dict[str, Any]] = field(default_factory=list)
