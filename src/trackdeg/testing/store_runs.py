"""Synthetic but physically plausible store inputs, for tests and benchmarks (no solver).

Each track is a run of sleepers at the nominal spacing of Table 1 in [1] (0.6 m) on the nominal
support (k_p = 200 MN/m in series with k_b = 50 MN/m: 40 MN/m) with a few percent of scatter; a
hotspot is N2 consecutive sleepers whose ballast stiffness is scaled by r < 1. The dissipation
profile of an evaluation rises on the degraded supports (more for smaller r) with its maximum at
the entry of the degraded zone, as in Fig. 9 of [1]; its level scales with speed, wheel load and
unsprung mass. The numbers are not solver output: they exercise the store with the right
shapes, magnitudes and relations: the evaluations are
:class:`~trackdeg.network.evaluation.Evaluation` objects whose indicators are those of §3.3 in
[1] computed from E_i by :func:`trackdeg.core.indicators.indicators` (DD_i = E_{i+1} - E_i,
Eq. (45); MDD = max |DD_i|, Eq. (44); RMS and RMS(DD), Eqs. (43), (46)). The store keeps no time
histories, so the evaluations carry none (empty arrays).

.. [1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np

from trackdeg.core.indicators import indicators
from trackdeg.core.params import NOMINAL_SLEEPER_SPACING, NOMINAL_SUPPORT, TABLE1
from trackdeg.network.evaluation import Evaluation
from trackdeg.store.inputs import HotspotInput, RunInput, TrackSummaryInput
from trackdeg.units import N_PER_KN, N_PER_M_PER_MN_PER_M

#: Sleeper spacing [m] and the nominal pad and ballast stiffness [MN/m] (Table 1 in [1]).
SLEEPER_SPACING_M = NOMINAL_SLEEPER_SPACING
PAD_STIFFNESS_MN_PER_M = NOMINAL_SUPPORT.pad_stiffness / N_PER_M_PER_MN_PER_M  # N/m -> MN/m
BALLAST_STIFFNESS_MN_PER_M = NOMINAL_SUPPORT.ballast_stiffness / N_PER_M_PER_MN_PER_M  # N/m -> MN/m


@dataclass(frozen=True)
class TrafficClass:
    """A traffic class: name, speed [km/h], unsprung mass [kg], wheel load [kN], axles/day."""

    name: str
    speed_kmh: float
    unsprung_mass_kg: float
    wheel_load_kN: float
    axles_per_day: float


#: A plausible mixed-traffic line.
DEFAULT_TRAFFIC = (
    TrafficClass("intercity", 160.0, 1000.0, 75.0, 2400.0),
    TrafficClass("regional", 120.0, 900.0, 65.0, 3200.0),
    TrafficClass("freight", 90.0, 1200.0, 110.0, 600.0),
)


@dataclass(frozen=True)
class SyntheticRun:
    """Inputs of one :func:`trackdeg.store.write_run` call."""

    run: RunInput
    tracks: list[TrackSummaryInput]
    hotspots: list[HotspotInput]
    evaluations: list[Evaluation]


def support_stiffness(ballast_ratio: np.ndarray | float) -> np.ndarray:
    """Series stiffness [MN/m] of the nominal pad and a ballast scaled by ``ballast_ratio``."""
    kb = BALLAST_STIFFNESS_MN_PER_M * np.asarray(ballast_ratio, dtype=float)
    return PAD_STIFFNESS_MN_PER_M * kb / (PAD_STIFFNESS_MN_PER_M + kb)


#: The synthetic uniform-track energy: ``UNIFORM_ENERGY_J`` per support and axle passage at
#: ``REFERENCE_SPEED_KMH`` with the nominal wheel of Table 1 in [1] (Q = 100 kN, 900 kg).
UNIFORM_ENERGY_J = 0.5
REFERENCE_SPEED_KMH = 100.0
_NOMINAL_WHEEL_LOAD_KN = TABLE1["static_load"].nominal / N_PER_KN  # N -> kN
_NOMINAL_UNSPRUNG_MASS_KG = TABLE1["unsprung_mass"].nominal


def _uniform_energy(traffic: TrafficClass) -> float:
    """Energy per support per axle passage on the uniform track [J] (plausible scaling:
    speed^1.5, load^2, mass^0.5)."""
    return float(
        UNIFORM_ENERGY_J
        * (traffic.speed_kmh / REFERENCE_SPEED_KMH) ** 1.5
        * (traffic.wheel_load_kN / _NOMINAL_WHEEL_LOAD_KN) ** 2
        * (traffic.unsprung_mass_kg / _NOMINAL_UNSPRUNG_MASS_KG) ** 0.5
    )


def synthetic_run(
    seed: int = 0,
    *,
    lines: int = 2,
    tracks_per_line: int = 2,
    hotspots_per_track: int = 3,
    sleepers_per_track: int = 1500,
    n1: int = 10,
    n3: int = 10,
    traffic: tuple[TrafficClass, ...] = DEFAULT_TRAFFIC,
    solver_version: str = "0.1.0",
) -> SyntheticRun:
    """A run over ``lines`` x ``tracks_per_line`` tracks with ``hotspots_per_track`` hotspots
    each, evaluated for every class of ``traffic``; ``seed`` decides the inputs (and so the run
    key): the same arguments give the same run."""
    rng = np.random.default_rng(seed)
    tracks: list[TrackSummaryInput] = []
    hotspots: list[HotspotInput] = []
    evaluations: list[Evaluation] = []
    nominal = float(support_stiffness(1.0))
    for li in range(lines):
        line_id = f"L{li + 1:03d}"
        for ti in range(tracks_per_line):
            track = f"T{ti + 1}"
            first_number = 1 + 10_000 * ti  # sleeper numbers as an input file might have them
            start_chainage = 1000.0 * li
            ratio = np.exp(rng.normal(0.0, 0.04, sleepers_per_track))
            degraded = np.zeros(sleepers_per_track, dtype=bool)
            slots = np.linspace(n1 + 5, sleepers_per_track - n3 - 20, hotspots_per_track + 2)[1:-1]
            for hi, slot in enumerate(slots.astype(int)):
                n2 = int(rng.integers(2, 7))
                r = rng.uniform(0.2, 0.7, n2)
                ratio[slot : slot + n2] = r
                degraded[slot : slot + n2] = True
                key = f"{line_id}/{track}/{hi + 1}"
                baseline = float(np.mean(support_stiffness(ratio[slot - n1 : slot])))
                numbers = first_number + np.arange(slot - n1, slot + n2 + n3)
                chainage = start_chainage + SLEEPER_SPACING_M * (numbers - first_number)
                hotspot = HotspotInput(
                    key=key,
                    line_id=line_id,
                    track=track,
                    first_sleeper=int(numbers[n1]),
                    last_sleeper=int(numbers[n1 + n2 - 1]),
                    chainage_m=float(chainage[n1]),
                    n1=n1,
                    n2=n2,
                    n3=n3,
                    r_values=r,
                    baseline_stiffness_MN_per_m=baseline,
                    direction="up" if ti % 2 == 0 else "down",
                )
                hotspots.append(hotspot)
                for cls in traffic:
                    evaluations.append(_evaluation(hotspot, cls, r, numbers, chainage, rng))
            chainage_all = start_chainage + SLEEPER_SPACING_M * np.arange(sleepers_per_track)
            tracks.append(
                TrackSummaryInput.from_profile(
                    line_id,
                    track,
                    chainage_all,
                    support_stiffness(ratio),
                    degraded,
                    SLEEPER_SPACING_M,
                )
            )
    digest = hashlib.sha256(f"synthetic network seed={seed} {lines}x{tracks_per_line}".encode()).hexdigest()
    started = datetime(2026, 12, 1, 2, 0, tzinfo=UTC) + timedelta(minutes=seed)
    run = RunInput(
        input_hashes={"network": digest, "traffic": hashlib.sha256(repr(traffic).encode()).hexdigest()},
        parameters={"n1": n1, "n3": n3, "harmonics": 64, "tolerance": 1e-4, "nominal_MN_per_m": nominal},
        solver_version=solver_version,
        started_at=started,
        finished_at=started + timedelta(seconds=42.0 + len(evaluations)),
        timings={"sections_s": 1.5, "solve_s": 40.0 + len(evaluations)},
        label=f"synthetic seed {seed}",
    )
    return SyntheticRun(run=run, tracks=tracks, hotspots=hotspots, evaluations=evaluations)


def _evaluation(
    hotspot: HotspotInput,
    cls: TrafficClass,
    r: np.ndarray,
    numbers: np.ndarray,
    chainage: np.ndarray,
    rng: np.random.Generator,
) -> Evaluation:
    """A plausible dissipation profile of one hotspot under one class, with the §3.3
    indicators of [1] computed from it."""
    n1, n2, n3 = hotspot.n1, hotspot.n2, hotspot.n3
    e_uniform = _uniform_energy(cls)
    excess = np.zeros(n1 + n2 + n3)
    excess[n1 : n1 + n2] = 0.8 * (1.0 / r - 1.0)  # softer supports dissipate more
    excess[n1] *= 1.5  # the entry of the degraded zone is the worst (Fig. 9 in [1])
    excess[n1 - 1] = -0.1  # the stiff support before it unloads a little
    excess[n1 + n2 : n1 + n2 + 3] = 0.1 * np.exp(-np.arange(3))  # decay behind the zone
    energy = e_uniform * (1.0 + excess + rng.normal(0.0, 0.002, excess.size))
    dd, mdd, mdd_index, rms, rms_dd = indicators(energy)
    empty = np.zeros(0)
    return Evaluation(
        section_key=hotspot.key,
        line_id=hotspot.line_id,
        track=hotspot.track,
        direction=hotspot.direction,
        first_sleeper=hotspot.first_sleeper,
        last_sleeper=hotspot.last_sleeper,
        traffic=cls.name,
        speed_kmh=cls.speed_kmh,
        unsprung_mass_kg=cls.unsprung_mass_kg,
        wheel_load_kN=cls.wheel_load_kN,
        axles_per_day=cls.axles_per_day,
        rms_J=rms,
        mdd_J=mdd,
        mdd_index=mdd_index,
        rms_dd_J=rms_dd,
        dd_degraded_J=float(dd[n1 + n2 - 1]),  # between the last degraded support and the next
        uniform_energy_J=e_uniform,
        converged=True,
        error_estimate=float(rng.uniform(1e-6, 5e-5)),
        sleepers=numbers,
        chainage_m=chainage,
        energy_J=energy,
        contact_force_time_s=empty,
        contact_force_N=empty,
        history_time_s=empty,
        rail_displacement_m=empty,
        sleeper_displacement_m=empty,
        degraded_index=n1 + int(np.argmin(r)),  # the softest degraded support
    )


def write_synthetic_run_in_step(url: str, seed: int, barrier: Any, results: Any, **kwargs: Any) -> None:
    """Process target for concurrency tests: wait at ``barrier`` (a multiprocessing Barrier)
    with the other writers, write :func:`synthetic_run` ``(seed, **kwargs)``, and put
    ``(seed, run_id, created)`` or ``(seed, "error", message)`` on ``results`` (a Queue)."""
    data = synthetic_run(seed, **kwargs)
    from trackdeg.store.write import write_run

    barrier.wait(timeout=60)
    try:
        outcome = write_run(url, data.run, data.tracks, data.hotspots, data.evaluations)
    except Exception as err:  # reported to the parent process
        results.put((seed, "error", repr(err)))
    else:
        results.put((seed, outcome.run_id, outcome.created))
