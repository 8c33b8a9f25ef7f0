"""From a measured support-stiffness profile to model sections (pure functions).

Steps, per track and per run of consecutively numbered sleepers (a gap in the numbering
splits the track; nothing spans a gap); 1-3 are in :mod:`trackdeg.network.detection`:

1. **Baseline**: a rolling median of the support stiffness over ``±W`` sleepers
   (:data:`DEFAULT_HALF_WINDOW` W = 25, i.e. a 51-sleeper, ~30 m window), truncated at the
   ends of a run. The median ignores up to W degraded supports in the window, so a
   hotspot does not pull its own baseline down, and it follows a step in the subgrade without
   smearing it.
2. **Ratio** ``r_i = k_i / baseline_i`` [-].
3. **Hotspots**: sleepers with ``r_i < threshold`` (:data:`DEFAULT_THRESHOLD` 0.75) are
   degraded; consecutive degraded sleepers form one hotspot, and two hotspots separated by at
   most ``merge_gap`` (:data:`DEFAULT_MERGE_GAP` 3) non-degraded sleepers merge into one:
   closer than that they would sit inside each other's N1/N3 and interact. A merged hotspot
   keeps the sleepers between its parts, each with its own measured r (N2 counts them).
4. **Sections** (:func:`build_sections`): the period N1 nominal / N2 degraded / N3 nominal of
   §3 in [1], as a :class:`trackdeg.core.params.Track` in the direction of travel:

   - ``idealised`` (as in [1]): N1 + N3 nominal supports at the hotspot's local baseline
     stiffness and the N2 supports at their measured stiffness;
   - ``measured`` (the "global variation" case [1] left for future work): every support of
     the period at the measured stiffness of the real sleeper, sleepers first-N1 .. last+N3;
     positions beyond the run (a gap or the track end) take the nominal support and are
     counted in ``n_filled``.

   Direction ``up`` = increasing chainage (the wheel meets the lower sleeper numbers first);
   ``down`` mirrors the period (upstream N1 then lies at the higher sleeper numbers);
   ``both`` gives both sections.

Support parameters per sleeper: pad stiffness and sleeper mass from the profile's optional
columns where given, else from the operations file's per-track design columns, else Table 1
of [1]; ballast damping from ``support_damping_kNs_per_m`` where given, else by the
constant-ratio model c_b = k_b * 55 kNs/m / 50 MN/m (§3.4 in [1],
:data:`~trackdeg.core.params.BALLAST_DAMPING_RATIO`).

Imports :mod:`trackdeg.core`, the other :mod:`trackdeg.network` modules, numpy and the standard
library only: no file, no pandas.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from trackdeg.core.params import (
    BALLAST_DAMPING_RATIO,
    NOMINAL_SLEEPER_SPACING,
    NOMINAL_SUPPORT,
    TABLE1,
    Rail,
    Support,
    Track,
    Wheel,
    rail_profile,
)
from trackdeg.errors import SectionError
from trackdeg.network.detection import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    detect_hotspots,
    rolling_median_baseline,
    stiffness_ratios,
)
from trackdeg.network.types import DEFAULT_RAIL_PROFILE, DIRECTIONS, TrackOperations, TrackProfile, TrafficClass
from trackdeg.units import KMH_PER_M_PER_S, N_PER_M_PER_MN_PER_M

__all__ = [
    "DEFAULT_HALF_WINDOW",
    "DEFAULT_MERGE_GAP",
    "DEFAULT_SPEED",
    "DEFAULT_THRESHOLD",
    "DIRECTIONS",
    "MAX_NOMINAL_SUPPORTS",
    "MODES",
    "Direction",
    "Hotspot",
    "LengthsFunction",
    "Mode",
    "Section",
    "TrackAnalysis",
    "TrackSummary",
    "analyse_track",
    "build_sections",
    "check_section_keys",
    "default_lengths",
    "detect_hotspots",
    "nominal_support",
    "key_part",
    "rolling_median_baseline",
    "section_key",
    "sleeper_support",
    "stiffness_ratios",
    "track_directions",
]

_TOP_SPEED = TABLE1["speed"].upper
assert _TOP_SPEED is not None  # Table 1 of [1] gives the top speed
#: Speed the N1/N3 are chosen for where a track has no traffic: the top speed of Table 1 in [1],
#: 300 km/h [m/s].
DEFAULT_SPEED: float = _TOP_SPEED

#: The most supports N1 or N3 a section may have [-]: the calibration (§3.2 in [1]) gives tens
#: to a few hundred; more would only exhaust memory.
MAX_NOMINAL_SUPPORTS = 5000

Mode = Literal["idealised", "measured"]
Direction = Literal["up", "down", "both"]
MODES: tuple[str, ...] = ("idealised", "measured")

#: ``lengths(ratios, speed_m_per_s, wheel, rail, nominal, sleeper_spacing) -> (n1, n3)``.
LengthsFunction = Callable[[list[float], float, Wheel, Rail, Support, float], tuple[int, int]]


# --------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Hotspot:
    """A run of degraded supports on one track.

    Attributes
    ----------
    line_id, track : str
    start, stop : int
        Index range in the :class:`~trackdeg.network.types.TrackProfile` arrays (stop exclusive).
    first_sleeper, last_sleeper : int
        Sleeper numbers as in the file (inclusive).
    r : tuple of float
        r_i of each sleeper, in sleeper order [-].
    stiffness : tuple of float
        Measured k_i of each sleeper [N/m].
    baseline : float
        Median of the local baseline over the hotspot [N/m]: the nominal support stiffness of
        its idealised section.
    chainage, chainage_end : float
        Chainage of the first and last degraded sleeper [m].
    rows : tuple of int
        Rows of the degraded sleepers in the profile file.
    """

    line_id: str
    track: str
    start: int
    stop: int
    first_sleeper: int
    last_sleeper: int
    r: tuple[float, ...]
    stiffness: tuple[float, ...]
    baseline: float
    chainage: float
    chainage_end: float
    rows: tuple[int, ...] = ()

    @property
    def n_degraded(self) -> int:
        """N2 [-]."""
        return len(self.r)

    @property
    def min_r(self) -> float:
        """The lowest r of the hotspot [-]."""
        return min(self.r)


@dataclass(frozen=True)
class TrackSummary:
    """Per-track statistics.

    Attributes
    ----------
    line_id, track : str
    length : float
        Chainage span [m].
    n_sleepers : int
    mean_stiffness : float
        Mean support stiffness [N/m].
    cov : float
        Coefficient of variation of the support stiffness [-].
    share_degraded : float
        Share of sleepers with r below the threshold [-].
    n_hotspots : int
    n_runs : int
        Runs of consecutively numbered sleepers (1 + number of numbering gaps).
    """

    line_id: str
    track: str
    length: float
    n_sleepers: int
    mean_stiffness: float
    cov: float
    share_degraded: float
    n_hotspots: int
    n_runs: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, in file units (MN/m); the keys of ``trackdeg.store``'s track summary."""
        return {"line_id": self.line_id, "track": self.track, "length_m": round(self.length, 3),
                "n_sleepers": self.n_sleepers,
                "stiffness_mean_MN_per_m": round(self.mean_stiffness / N_PER_M_PER_MN_PER_M, 4),
                "stiffness_cov": round(self.cov, 4),
                "share_degraded": round(self.share_degraded, 6),
                "n_hotspots": self.n_hotspots, "n_runs": self.n_runs}


@dataclass(frozen=True, eq=False)
class TrackAnalysis:
    """Baseline, ratios and hotspots of one track.

    Attributes
    ----------
    profile : TrackProfile
    baseline : ndarray
        Local baseline stiffness per sleeper [N/m].
    r : ndarray
        r_i [-].
    hotspots : tuple of Hotspot
    threshold : float
        The threshold used [-].
    """

    profile: TrackProfile
    baseline: np.ndarray
    r: np.ndarray
    hotspots: tuple[Hotspot, ...]
    threshold: float = DEFAULT_THRESHOLD

    def summary(self) -> TrackSummary:
        """Length, sleeper count, stiffness mean and CoV, share degraded."""
        k = self.profile.ballast_stiffness
        mean = float(k.mean())
        return TrackSummary(
            self.profile.line_id, self.profile.track, self.profile.length, self.profile.n_sleepers,
            mean, float(k.std(ddof=1) / mean) if k.size > 1 else 0.0,
            float(np.mean(self.r < self.threshold)), len(self.hotspots),
            len(self.profile.segments()),
        )


def analyse_track(profile: TrackProfile, *, half_window: int = DEFAULT_HALF_WINDOW,
                  threshold: float = DEFAULT_THRESHOLD,
                  merge_gap: int = DEFAULT_MERGE_GAP) -> TrackAnalysis:
    """Baseline, ratios and hotspots of one validated track (per run of consecutive sleepers).

    Parameters
    ----------
    profile : TrackProfile
    half_window : int
        W of the rolling median [sleepers].
    threshold : float
        Degraded below this r [-].
    merge_gap : int
        Hotspots at most this many sleepers apart merge [sleepers].
    """
    k = profile.ballast_stiffness
    baseline = np.empty_like(k)
    hotspots: list[Hotspot] = []
    for seg in profile.segments():
        baseline[seg] = rolling_median_baseline(k[seg], half_window)
    r = stiffness_ratios(k, baseline)
    for seg in profile.segments():
        for a, b in detect_hotspots(r[seg], threshold, merge_gap):
            i, j = seg.start + a, seg.start + b
            hotspots.append(Hotspot(
                line_id=profile.line_id, track=profile.track, start=i, stop=j,
                first_sleeper=int(profile.sleeper[i]), last_sleeper=int(profile.sleeper[j - 1]),
                r=tuple(float(x) for x in r[i:j]), stiffness=tuple(float(x) for x in k[i:j]),
                baseline=float(np.median(baseline[i:j])),
                chainage=float(profile.chainage[i]), chainage_end=float(profile.chainage[j - 1]),
                rows=tuple(int(x) for x in profile.row[i:j]),
            ))
    return TrackAnalysis(profile, baseline, r, tuple(hotspots), threshold)


@dataclass(frozen=True, eq=False)
class Section:
    """One model section (period) of a hotspot, in the direction of travel.

    Attributes
    ----------
    hotspot : Hotspot
    direction : {"up", "down"}
    mode : {"idealised", "measured"}
    n1, n3 : int
        Nominal/neighbouring supports upstream and downstream of the hotspot [-].
    track : trackdeg.core.params.Track
        The period N1 + N2 + N3; ``track.degraded`` = indices of the hotspot's supports.
    traffic : str or None
        Traffic class the lengths were chosen for.
    speed : float or None
        Its speed [m/s].
    n_filled : int
        ``measured`` mode: positions beyond the run that took the nominal support [-].
    """

    hotspot: Hotspot
    direction: str
    mode: str
    n1: int
    n3: int
    track: Track
    traffic: str | None = None
    speed: float | None = None
    n_filled: int = 0

    @property
    def key(self) -> str:
        """``line_id/track/first-last/direction``: unique per section of a network, for any
        ids (:func:`section_key`)."""
        h = self.hotspot
        return section_key(h.line_id, h.track, h.first_sleeper, h.last_sleeper, self.direction)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``trackdeg sections --json`` (file units: MN/m, km/h)."""
        h = self.hotspot
        return {
            "line_id": h.line_id, "track": h.track,
            "first_sleeper": h.first_sleeper, "last_sleeper": h.last_sleeper,
            "n_degraded": h.n_degraded,
            "r": [round(x, 4) for x in h.r],  # in sleeper order, whatever the direction
            "n1": self.n1, "n3": self.n3,
            "chainage_m": round(h.chainage, 3), "chainage_end_m": round(h.chainage_end, 3),
            "baseline_MN_per_m": round(h.baseline / N_PER_M_PER_MN_PER_M, 4),
            "stiffness_MN_per_m": [round(x / N_PER_M_PER_MN_PER_M, 4) for x in h.stiffness],
            "min_r": round(h.min_r, 4), "direction": self.direction, "mode": self.mode,
            "traffic": self.traffic,
            "speed_kmh": None if self.speed is None else round(self.speed * KMH_PER_M_PER_S, 3),
            "n_supports": self.track.n_supports, "n_filled": self.n_filled,
            "rows": list(h.rows), "key": self.key,
        }


# --------------------------------------------------------------------------------------
# Section keys
# --------------------------------------------------------------------------------------
#: Longest section key [characters]: the width of the store's ``hotspots.hotspot_key`` column.
SECTION_KEY_MAX_LENGTH = 200
#: Hex digits of the SHA-256 that end a key cut to :data:`SECTION_KEY_MAX_LENGTH`.
SECTION_KEY_DIGEST = 16


def key_part(text: str) -> str:
    """``text`` as one ``/``-separated part of a section key: ``%`` -> ``%25`` and ``/`` ->
    ``%2F`` (percent-encoding, as in URLs), everything else unchanged, so no id can fake the
    separator and ordinary ids read as they are (``"L001"`` -> ``"L001"``,
    ``"A/1"`` -> ``"A%2F1"``)."""
    return text.replace("%", "%25").replace("/", "%2F")


def section_key(line_id: str, track: str, first_sleeper: int, last_sleeper: int, direction: str) -> str:
    """The key of a section: ``line_id/track/first-last/direction`` with each id through
    :func:`key_part`, so distinct (line, track, sleepers, direction) give distinct keys
    (line ``"A/1"`` track ``"2"``: ``A%2F1/2/...``; line ``"A"`` track ``"1/2"``:
    ``A/1%2F2/...``). The key of ordinary ids (no ``/``, no ``%``) is the plain
    ``L001/1/3301-3303/up``. A key longer than :data:`SECTION_KEY_MAX_LENGTH` (the store's
    column) keeps its sleepers and direction and has its ids cut, ending in ``~`` and
    :data:`SECTION_KEY_DIGEST` hex digits of the SHA-256 of the whole key."""
    tail = f"/{first_sleeper}-{last_sleeper}/{direction}"
    head = f"{key_part(line_id)}/{key_part(track)}"
    key = head + tail
    if len(key) <= SECTION_KEY_MAX_LENGTH:
        return key
    digest = hashlib.sha256(key.encode("utf-8")).hexdigest()[:SECTION_KEY_DIGEST]
    keep = max(0, SECTION_KEY_MAX_LENGTH - len(tail) - len(digest) - 1)
    return f"{head[:keep]}~{digest}{tail}"


def check_section_keys(sections: Iterable[Section]) -> None:
    """:class:`~trackdeg.errors.SectionError` if two sections share a key (only possible for
    keys cut to :data:`SECTION_KEY_MAX_LENGTH` whose digests collide, or for sections built
    twice): the check before anything is solved, naming both sections' lines, tracks,
    sleepers and profile rows."""
    seen: dict[str, tuple[str, str, int, int, str, object]] = {}  # key -> where (not the section: memory)
    for sec in sections:
        h = sec.hotspot
        where = (h.line_id, h.track, h.first_sleeper, h.last_sleeper, sec.direction, h.rows[0] if h.rows else "?")
        other = seen.setdefault(sec.key, where)
        if other is where:
            continue
        raise SectionError(
            f"two sections have the key {sec.key!r}: line {other[0]!r} track {other[1]!r} sleepers "
            f"{other[2]}-{other[3]} ({other[4]}, profile row {other[5]}) "
            f"and line {where[0]!r} track {where[1]!r} sleepers {where[2]}-{where[3]} "
            f"({where[4]}, profile row {where[5]}); rename one of the tracks"
        )


# --------------------------------------------------------------------------------------
# Supports and sections
# --------------------------------------------------------------------------------------
def _design(ops: TrackOperations | None) -> tuple[float, float, float]:
    if ops is None:
        return NOMINAL_SUPPORT.pad_stiffness, NOMINAL_SUPPORT.pad_damping, NOMINAL_SUPPORT.sleeper_mass
    return ops.pad_stiffness, ops.pad_damping, ops.sleeper_mass


def sleeper_support(profile: TrackProfile, i: int, operations: TrackOperations | None = None,
                    ballast_stiffness: float | None = None) -> Support:
    """The support of sleeper index ``i``: per-sleeper values where the profile gives them,
    else the track's design values, else Table 1 of [1]; ballast stiffness [N/m] measured
    (or ``ballast_stiffness``), ballast damping measured or constant-ratio
    (c_b = k_b * :data:`~trackdeg.core.params.BALLAST_DAMPING_RATIO` [N s/m], §3.4 in [1])."""
    pad_k, pad_c, mass = _design(operations)
    if math.isfinite(profile.pad_stiffness[i]):
        pad_k = float(profile.pad_stiffness[i])
    if math.isfinite(profile.sleeper_mass[i]):
        mass = float(profile.sleeper_mass[i])
    k_b = float(profile.ballast_stiffness[i]) if ballast_stiffness is None else ballast_stiffness
    c_b = float(profile.ballast_damping[i])
    if not math.isfinite(c_b) or ballast_stiffness is not None:
        c_b = k_b * BALLAST_DAMPING_RATIO  # constant-ratio model, §3.4 in [1]
    return Support(pad_k, pad_c, mass, k_b, c_b)


def nominal_support(profile: TrackProfile, hotspot: Hotspot,
                    operations: TrackOperations | None = None,
                    window: int = DEFAULT_HALF_WINDOW) -> Support:
    """The nominal support of a hotspot's section: ballast stiffness = the hotspot's local
    baseline [N/m] (damping by the constant-ratio model); pad stiffness and sleeper mass the
    median of the per-sleeper values within ``±window`` sleepers where the profile gives them,
    else the track's design values, else Table 1."""
    pad_k, pad_c, mass = _design(operations)
    lo, hi = max(0, hotspot.start - window), min(profile.n_sleepers, hotspot.stop + window)
    pk = profile.pad_stiffness[lo:hi]
    sm = profile.sleeper_mass[lo:hi]
    if np.isfinite(pk).any():
        pad_k = float(np.nanmedian(pk))
    if np.isfinite(sm).any():
        mass = float(np.nanmedian(sm))
    k_b = hotspot.baseline
    return Support(pad_k, pad_c, mass, k_b, k_b * BALLAST_DAMPING_RATIO)


def default_lengths(ratios: list[float], speed_m_per_s: float, wheel: Wheel, rail: Rail,
                    nominal: Support, sleeper_spacing: float) -> tuple[int, int]:
    """N1, N3 [-] from the solver's convergence calibration, cached on a quantised key for
    networks (:func:`trackdeg.network.lengths.network_section_lengths`, imported lazily; §3.2 in [1])."""
    from trackdeg.network.lengths import network_section_lengths  # lazily: ingest alone needs no solver

    n1, n3 = network_section_lengths(rail, nominal, ratios, wheel, speed_m_per_s,
                                     sleeper_spacing=sleeper_spacing)
    return int(n1), int(n3)


def _segment_of(profile: TrackProfile, index: int) -> slice:
    for seg in profile.segments():
        if seg.start <= index < seg.stop:
            return seg
    raise SectionError(f"sleeper index {index} outside the track")


def build_sections(
    analysis: TrackAnalysis,
    hotspot: Hotspot,
    *,
    mode: str = "idealised",
    direction: str = "up",
    n1: int | None = None,
    n3: int | None = None,
    lengths: LengthsFunction | None = None,
    operations: TrackOperations | None = None,
    traffic: TrafficClass | None = None,
    damping_model: str = "constant_ratio",
) -> list[Section]:
    """The model section(s) of one hotspot.

    Parameters
    ----------
    analysis : TrackAnalysis
        From :func:`analyse_track`.
    hotspot : Hotspot
        One of ``analysis.hotspots``.
    mode : {"idealised", "measured"}
        See the module docstring.
    direction : {"up", "down", "both"}
        Direction of travel; ``both`` returns the ``up`` then the ``down`` section.
    n1, n3 : int, optional
        Supports before/after the hotspot in the direction of travel [-]; both given, or both
        ``None`` to take them from ``lengths``.
    lengths : callable, optional
        ``lengths(ratios, speed_m_per_s, wheel, rail, nominal, sleeper_spacing) -> (n1, n3)``
        with ``ratios`` in the direction of travel; default :func:`default_lengths`.
    operations : TrackOperations, optional
        Track design (rail, spacing, pads, sleeper mass); Table 1 of [1] where ``None``.
    traffic : TrafficClass, optional
        The traffic the lengths are chosen for; default the track's fastest class, else
        Table 1 wheel at 300 km/h.
    damping_model : {"constant_ratio", "constant"}
        Ballast damping of the degraded supports in ``idealised`` mode (measured damping,
        where the profile gives it, always wins).
    """
    if mode not in MODES:
        raise SectionError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    if direction not in DIRECTIONS:
        raise SectionError(f"unknown direction {direction!r}; valid: {', '.join(DIRECTIONS)}")
    if (n1 is None) != (n3 is None):
        raise SectionError("give both n1 and n3, or neither (to calibrate them)")
    if n1 is not None and n3 is not None and not (0 <= n1 <= MAX_NOMINAL_SUPPORTS and 0 <= n3 <= MAX_NOMINAL_SUPPORTS):
        raise SectionError(f"n1 and n3 must be >= 0 and at most {MAX_NOMINAL_SUPPORTS}, got n1={n1}, n3={n3}")
    if direction == "both":
        return [s for d in ("up", "down") for s in build_sections(
            analysis, hotspot, mode=mode, direction=d, n1=n1, n3=n3, lengths=lengths,
            operations=operations, traffic=traffic, damping_model=damping_model)]
    profile = analysis.profile
    rail = operations.rail if operations is not None else rail_profile(DEFAULT_RAIL_PROFILE)
    spacing = operations.sleeper_spacing if operations is not None else NOMINAL_SLEEPER_SPACING
    if traffic is None and operations is not None and operations.traffic:
        traffic = operations.fastest()
    speed = traffic.speed if traffic is not None else DEFAULT_SPEED
    wheel = traffic.wheel if traffic is not None else Wheel()
    nominal = nominal_support(profile, hotspot, operations)
    degraded_idx = list(range(hotspot.start, hotspot.stop))
    travel_idx = degraded_idx if direction == "up" else degraded_idx[::-1]
    if n1 is None or n3 is None:
        ratios = [float(analysis.r[i]) for i in travel_idx]
        n1, n3 = (lengths or default_lengths)(ratios, speed, wheel, rail, nominal, spacing)
    n2 = len(degraded_idx)
    n_filled = 0
    if mode == "idealised":
        degraded = []
        for i in travel_idx:
            s = sleeper_support(profile, i, operations)
            if not math.isfinite(profile.ballast_damping[i]):
                ratio = s.ballast_stiffness / nominal.ballast_stiffness
                s = Support(s.pad_stiffness, s.pad_damping, s.sleeper_mass, s.ballast_stiffness,
                            nominal.with_ballast_ratio(ratio, damping_model).ballast_damping)  # type: ignore[arg-type]
            degraded.append(s)
        supports = (nominal,) * n1 + tuple(degraded) + (nominal,) * n3
    else:
        seg = _segment_of(profile, hotspot.start)
        if direction == "up":
            idx = range(hotspot.start - n1, hotspot.stop + n3)
        else:
            idx = range(hotspot.stop - 1 + n1, hotspot.start - 1 - n3, -1)
        sup = []
        for i in idx:
            if seg.start <= i < seg.stop:
                sup.append(sleeper_support(profile, i, operations))
            else:
                sup.append(nominal)
                n_filled += 1
        supports = tuple(sup)
    track = Track(rail, spacing, supports, nominal, tuple(range(n1, n1 + n2)))
    return [Section(hotspot, direction, mode, int(n1), int(n3), track,
                    traffic.name if traffic is not None else None, speed, n_filled)]


def track_directions(operations: TrackOperations | None) -> list[str]:
    """The directions of travel to evaluate for a track: ``["up"]``, ``["down"]`` or both."""
    d = operations.direction if operations is not None else "both"
    return ["up", "down"] if d == "both" else [d]

