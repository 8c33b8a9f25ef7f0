"""What the pipeline hands to :func:`trackdeg.store.write_run`: frozen, validated dataclasses
for the run, its tracks and hotspots; the evaluations are the one evaluation type,
:class:`trackdeg.network.evaluation.Evaluation`, checked by :func:`validate_evaluation`.

Units are in the field names (see :mod:`trackdeg.store.models`). Sequences (profiles, r
values) may be given as lists, tuples or numpy arrays; they are stored as tuples of Python
floats/ints. A non-finite number or an inconsistent length raises :class:`StoreInputError`
naming the field.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import date, datetime
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from trackdeg.errors import StoreInputError

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation

Direction = Literal["up", "down"]

#: A sequence of numbers: list, tuple or 1-D numpy array (stored as a tuple).
Floats = Sequence[float] | np.ndarray
Ints = Sequence[int] | np.ndarray
Flags = Sequence[bool] | np.ndarray


def _floats(owner: str, name: str, values: Floats) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise StoreInputError(f"{owner}: {name}[{i}] must be finite, got {v!r}")
    return out


def _finite(owner: str, name: str, value: float, *, minimum: float | None = None) -> None:
    if not math.isfinite(value):
        raise StoreInputError(f"{owner}: {name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise StoreInputError(f"{owner}: {name} must be >= {minimum}, got {value!r}")


def _coordinates(owner: str, name: str, points: Sequence[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """``points`` as ``((lon, lat), ...)`` of finite WGS 84 degrees (longitude -180..180,
    latitude -90..90), else :class:`StoreInputError` naming the point."""
    out = []
    for i, point in enumerate(points):
        lon, lat = (float(v) for v in point)
        if not (math.isfinite(lon) and math.isfinite(lat) and -180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            raise StoreInputError(f"{owner}: {name}[{i}] = ({lon!r}, {lat!r}) is no WGS 84 longitude/latitude")
        out.append((lon, lat))
    return tuple(out)


def canonical_json(value: Any) -> str:
    """``value`` as canonical JSON (sorted keys, no spaces, no NaN): the text that is hashed."""
    try:
        return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as err:
        raise StoreInputError(f"not JSON-serialisable (finite numbers, str, lists, dicts): {err}") from err


def compute_run_key(input_hashes: Mapping[str, str], parameters: Mapping[str, Any], solver_version: str,
                    measured_on: date | None = None) -> str:
    """The run key: SHA-256 (hex) of the canonical JSON of the inputs' content hashes, the
    parameters and the solver version (and the measurement date, where the run has one: the
    same files given another campaign date are another run; without a date the key is that of
    earlier versions). Equal inputs + parameters + solver version (+ date) give the same key,
    whatever the order of the mappings' keys."""
    payload: dict[str, Any] = {
        "input_hashes": dict(input_hashes),
        "parameters": dict(parameters),
        "solver_version": solver_version,
    }
    if measured_on is not None:
        payload["measured_on"] = measured_on.isoformat()
    return hashlib.sha256(canonical_json(payload).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class RunInput:
    """Identity and provenance of a run.

    Attributes
    ----------
    input_hashes : Mapping[str, str]
        Content hash (e.g. SHA-256 hex) of every input, by input name (``{"network": ...,
        "traffic": ...}``).
    parameters : Mapping[str, Any]
        Every parameter that changes the results (JSON-serialisable).
    solver_version : str
        Version of the solver that produced the results (``trackdeg.__version__``).
    started_at, finished_at : datetime or None
        When the pipeline run started and finished (timezone-aware, UTC preferred).
    timings : Mapping[str, float]
        Durations of the pipeline's stages [s], e.g. ``{"sections_s": 1.2, "solve_s": 340.0}``.
    label : str or None
        Free text for people; not part of the run key.
    measured_on : date or None
        The campaign's measurement date (``--measured-on``, or the profile's ``measured_on``).
    input_files : Mapping[str, str]
        File name of every input, by input name (``{"profile": "profile.csv", ...}``); not
        part of the run key (a renamed file is the same data).
    detection : Mapping[str, Any]
        The detection settings (:class:`trackdeg.network.detection.DetectionSettings`); they
        are also among ``parameters``.

    The run key (:attr:`run_key`) depends on ``input_hashes``, ``parameters``,
    ``solver_version`` and ``measured_on`` only.
    """

    input_hashes: Mapping[str, str]
    parameters: Mapping[str, Any]
    solver_version: str
    started_at: datetime | None = None
    finished_at: datetime | None = None
    timings: Mapping[str, float] = field(default_factory=dict)
    label: str | None = None
    measured_on: date | None = None
    input_files: Mapping[str, str] = field(default_factory=dict)
    detection: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.measured_on is not None and (isinstance(self.measured_on, datetime)
                                             or not isinstance(self.measured_on, date)):
            raise StoreInputError(f"run: measured_on must be a date, got {self.measured_on!r}")
        object.__setattr__(self, "input_files", {str(k): str(v) for k, v in self.input_files.items()})
        object.__setattr__(self, "detection", json.loads(canonical_json(dict(self.detection))))
        if not self.input_hashes:
            raise StoreInputError("run: input_hashes must name at least one input")
        if not self.solver_version:
            raise StoreInputError("run: solver_version must not be empty")
        object.__setattr__(self, "input_hashes", {str(k): str(v) for k, v in self.input_hashes.items()})
        object.__setattr__(self, "parameters", json.loads(canonical_json(dict(self.parameters))))
        timings = {str(k): float(v) for k, v in self.timings.items()}
        for k, v in timings.items():
            _finite("run", f"timings[{k!r}]", v, minimum=0.0)
        object.__setattr__(self, "timings", timings)

    @property
    def run_key(self) -> str:
        """See :func:`compute_run_key`."""
        return compute_run_key(self.input_hashes, self.parameters, self.solver_version, self.measured_on)


@dataclass(frozen=True)
class TrackSummaryInput:
    """One track of one line: summary and per-sleeper support stiffness profile.

    Attributes
    ----------
    line_id, track : str
        Line and track identifiers as in the input.
    length_m : float
        Length of the track section [m].
    n_sleepers : int
        Number of sleepers (supports) [-].
    stiffness_mean_MN_per_m : float
        Mean support stiffness [MN/m].
    stiffness_cov : float
        Coefficient of variation (std / mean) of the support stiffness [-].
    share_degraded : float
        Share of the length on degraded supports, 0..1 [-].
    profile_chainage_m, profile_stiffness_MN_per_m : sequences of float
        Chainage [m] and support stiffness [MN/m] of every sleeper (equal length); the store
        decimates long profiles (see :func:`trackdeg.store.write.decimate_profile`).
    profile_coordinates : sequence of (float, float), optional
        ``(longitude_deg, latitude_deg)`` (WGS 84) of every profile point, or empty.
    """

    line_id: str
    track: str
    length_m: float
    n_sleepers: int
    stiffness_mean_MN_per_m: float
    stiffness_cov: float
    share_degraded: float
    profile_chainage_m: Floats = ()
    profile_stiffness_MN_per_m: Floats = ()
    profile_coordinates: Sequence[tuple[float, float]] = ()

    def __post_init__(self) -> None:
        owner = f"track {self.line_id}/{self.track}"
        coordinates = _coordinates(owner, "profile_coordinates", self.profile_coordinates)
        if coordinates and len(coordinates) != len(self.profile_chainage_m):
            raise StoreInputError(f"{owner}: profile_coordinates has {len(coordinates)} points, "
                                  f"profile_chainage_m {len(self.profile_chainage_m)}")
        object.__setattr__(self, "profile_coordinates", coordinates)
        _finite(owner, "length_m", self.length_m, minimum=0.0)
        _finite(owner, "stiffness_mean_MN_per_m", self.stiffness_mean_MN_per_m, minimum=0.0)
        _finite(owner, "stiffness_cov", self.stiffness_cov, minimum=0.0)
        _finite(owner, "share_degraded", self.share_degraded, minimum=0.0)
        if self.share_degraded > 1.0:
            raise StoreInputError(f"{owner}: share_degraded must be <= 1, got {self.share_degraded!r}")
        if self.n_sleepers < 0:
            raise StoreInputError(f"{owner}: n_sleepers must be >= 0, got {self.n_sleepers!r}")
        chainage = _floats(owner, "profile_chainage_m", self.profile_chainage_m)
        stiffness = _floats(owner, "profile_stiffness_MN_per_m", self.profile_stiffness_MN_per_m)
        if len(chainage) != len(stiffness):
            raise StoreInputError(
                f"{owner}: profile_chainage_m has {len(chainage)} values, profile_stiffness_MN_per_m {len(stiffness)}"
            )
        object.__setattr__(self, "profile_chainage_m", chainage)
        object.__setattr__(self, "profile_stiffness_MN_per_m", stiffness)

    @classmethod
    def from_profile(
        cls,
        line_id: str,
        track: str,
        chainage_m: Floats,
        stiffness_MN_per_m: Floats,
        degraded: Flags,
        sleeper_spacing_m: float,
    ) -> TrackSummaryInput:
        """The summary of a per-sleeper profile: length = n sleepers x spacing, mean and CoV of
        the stiffness, share of sleepers flagged ``degraded`` (= share of the length, sleepers
        being equally spaced)."""
        k = _floats(f"track {line_id}/{track}", "stiffness_MN_per_m", stiffness_MN_per_m)
        flags = [bool(d) for d in degraded]
        if len(flags) != len(k) or not k:
            raise StoreInputError(
                f"track {line_id}/{track}: need equally long, non-empty stiffness and degraded "
                f"profiles, got {len(k)} and {len(flags)}"
            )
        mean = math.fsum(k) / len(k)
        std = math.sqrt(math.fsum((v - mean) ** 2 for v in k) / len(k))
        return cls(
            line_id=line_id,
            track=track,
            length_m=len(k) * sleeper_spacing_m,
            n_sleepers=len(k),
            stiffness_mean_MN_per_m=mean,
            stiffness_cov=std / mean if mean > 0.0 else 0.0,
            share_degraded=sum(flags) / len(flags),
            profile_chainage_m=chainage_m,
            profile_stiffness_MN_per_m=k,
        )


@dataclass(frozen=True)
class HotspotInput:
    """One hotspot section: N1 nominal, N2 degraded, N3 nominal supports.

    Attributes
    ----------
    key : str
        Identifier of the hotspot, unique within the run (evaluations refer to it).
    line_id, track : str
        The track it lies on (must have a :class:`TrackSummaryInput`).
    first_sleeper, last_sleeper : int
        The first and last degraded sleeper, numbered as in the input file.
    chainage_m : float
        Chainage of ``first_sleeper`` [m].
    n1, n2, n3 : int
        Supports before, in and after the degraded zone in the model's period [-].
    r_values : sequence of float
        Ballast stiffness ratio of each degraded support (length n2) [-].
    baseline_stiffness_MN_per_m : float
        Support stiffness of the surrounding (nominal) track [MN/m].
    direction : "up" or "down"
        Direction of travel of the section: ``up`` towards increasing chainage (sleeper
        index), ``down`` the other way (as in :mod:`trackdeg.network.sections`). A hotspot evaluated in
        both directions is two sections (two keys) with the same sleeper range: one physical
        hotspot, ranked once (:mod:`trackdeg.network.ranking`).
    chainage_end_m : float or None
        Chainage of ``last_sleeper`` [m]; None: taken from the section's evaluations
        (:func:`trackdeg.store.physical.section_end_chainage`).
    length_m : float or None
        Length of track the hotspot occupies [m]
        (:func:`trackdeg.network.physical.hotspot_length_m`); None: from the same.
    coordinates : sequence of (float, float), optional
        ``(longitude_deg, latitude_deg)`` (WGS 84) of each degraded sleeper, in sleeper order
        (n2 points), or empty.
    """

    key: str
    line_id: str
    track: str
    first_sleeper: int
    last_sleeper: int
    chainage_m: float
    n1: int
    n2: int
    n3: int
    r_values: Floats
    baseline_stiffness_MN_per_m: float
    direction: Direction = "up"
    chainage_end_m: float | None = None
    length_m: float | None = None
    coordinates: Sequence[tuple[float, float]] = ()

    def __post_init__(self) -> None:
        owner = f"hotspot {self.key!r}"
        coordinates = _coordinates(owner, "coordinates", self.coordinates)
        if coordinates and len(coordinates) != self.n2:
            raise StoreInputError(f"{owner}: coordinates has {len(coordinates)} points, n2 = {self.n2}")
        object.__setattr__(self, "coordinates", coordinates)
        for name in ("chainage_end_m", "length_m"):
            value = getattr(self, name)
            if value is not None:
                _finite(owner, name, float(value), minimum=0.0 if name == "length_m" else None)
        r = _floats(owner, "r_values", self.r_values)
        if self.n2 < 1 or self.n1 < 0 or self.n3 < 0:
            raise StoreInputError(f"{owner}: need n2 >= 1, n1 >= 0, n3 >= 0, got {self.n1}/{self.n2}/{self.n3}")
        if len(r) != self.n2:
            raise StoreInputError(f"{owner}: r_values has {len(r)} values, n2 = {self.n2}")
        if self.last_sleeper < self.first_sleeper:
            raise StoreInputError(f"{owner}: last_sleeper {self.last_sleeper} < first_sleeper {self.first_sleeper}")
        if self.direction not in ("up", "down"):
            raise StoreInputError(f"{owner}: direction {self.direction!r}; valid: up, down")
        _finite(owner, "chainage_m", self.chainage_m)
        _finite(owner, "baseline_stiffness_MN_per_m", self.baseline_stiffness_MN_per_m, minimum=0.0)
        object.__setattr__(self, "r_values", r)

    @property
    def min_r(self) -> float:
        """The smallest r of the degraded supports [-]."""
        return min(self.r_values)


def validate_evaluation(e: Evaluation) -> None:
    """The store's checks of one :class:`~trackdeg.network.evaluation.Evaluation`, beyond the
    evaluation's own (equal array lengths, indices inside the period).

    The traffic class is a name (the store keys evaluations by hotspot and class); the class's
    speed [km/h], unsprung mass [kg], wheel load [kN] and axles per day [1/d] are finite and
    >= 0; the indicators ``rms_J``, ``mdd_J``, ``rms_dd_J``, ``dd_degraded_J`` and
    ``uniform_energy_J`` [J] and the profiles ``chainage_m`` [m] and ``energy_J`` [J] are finite
    (so is DD_i = E_{i+1} - E_i, Eq. (45) in [1], stored as ``dd_J`` with N - 1 values); the
    achieved tolerance and the raw error estimate (NaN and inf allowed) are >= 0; the period
    has at least one support and ``mdd_index`` names one
    of them. Raises :class:`~trackdeg.errors.StoreInputError` naming the evaluation and field.
    """
    owner = f"evaluation {e.section_key!r}/{e.traffic!r}"
    if not isinstance(e.traffic, str) or not e.traffic:
        raise StoreInputError(f"{owner}: traffic must be a traffic class name, got {e.traffic!r}")
    for name in ("speed_kmh", "unsprung_mass_kg", "wheel_load_kN", "axles_per_day"):
        _finite(owner, name, float(getattr(e, name)), minimum=0.0)
    for name in ("rms_J", "mdd_J", "rms_dd_J", "dd_degraded_J", "uniform_energy_J"):
        _finite(owner, name, float(getattr(e, name)))
    _finite(owner, "achieved_tolerance", e.achieved_tolerance, minimum=0.0)
    if e.error_estimate < 0.0:  # NaN and inf are stored as they came (NULL / infinity)
        raise StoreInputError(f"{owner}: error_estimate must be >= 0 (or NaN / inf), got {e.error_estimate!r}")
    for name in ("chainage_m", "energy_J"):
        values = getattr(e, name)
        if not np.isfinite(values).all():
            _floats(owner, name, values)  # names the first non-finite entry
    n = len(e.sleepers)
    if n == 0:
        raise StoreInputError(f"{owner}: the profile lists must not be empty")
    if not 0 <= e.mdd_index < n:
        raise StoreInputError(f"{owner}: mdd_index {e.mdd_index} outside the {n} supports")


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`trackdeg.store.write_run` did.

    Attributes
    ----------
    run_id : int
        Id of the run in the store (new or existing).
    run_key : str
        The run key (see :func:`compute_run_key`).
    created : bool
        True if this call wrote the run; False if a complete run with the same key was there
        already (nothing was written).
    """

    run_id: int
    run_key: str
    created: bool
