"""Synthetic measured networks with known hotspots, for tests, benchmarks and the sample.

A network has several lines of one or two tracks. Along each track:

- subgrade **zones** (200-1500 m) of class soft / medium / stiff / very stiff with baseline
  ballast stiffness drawn from :data:`ZONE_CLASSES` [MN/m];
- between zones a **transition**: a linear ramp over 10-40 m, or an abrupt step (a bridge
  abutment);
- a **spatially correlated log-normal spread** of the stiffness: an AR(1) process in log
  space with correlation length 60 m and a CoV drawn per zone in 10-20 %, times a small
  uncorrelated sleeper-to-sleeper scatter (CoV 4 %);
- **injected hotspots** of 1-5 consecutive degraded supports with known r = k / k_local
  (single and multi-sleeper), kept ``>= 3 W`` sleepers from each other, from track ends and
  from abrupt steps so that the truth is unambiguous.

Traffic: freight 80 km/h and intercity 140 km/h on every track, high-speed 300 km/h on some
lines. Double-track lines run ``up`` on track 1 and ``down`` on track 2; single-track lines
``both``.

:func:`synthesize_network` returns everything in memory; :func:`write_network` writes
``profile.csv`` (or ``profile.parquet``), ``operations.csv`` and ``truth.json`` track by track:
one track's rows are in memory at a time, whatever the network's size (17 M rows for
10,000 km).

Parquet layout
--------------
``profile.parquet`` (``write_network(..., profile_format="parquet")``, ``trackdeg synth --format
parquet``) holds the profile contract's columns with the types the reader
(:func:`trackdeg.io.readers.iter_profile`) expects: ``line_id`` and ``track`` strings,
``sleeper`` int64, ``chainage_m`` and ``support_stiffness_MN_per_m`` float64 (the same values as
the CSV). It is written by one :class:`pyarrow.parquet.ParquetWriter`, **one row group per
track** in file order (line_id, track, sleeper), a track longer than
:data:`PARQUET_ROW_GROUP_ROWS` rows split into row groups of at most that many rows; zstd
compressed. A reader that takes one row group at a time therefore holds at most one track.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from trackdeg.core.params import NOMINAL_SLEEPER_SPACING
from trackdeg.errors import ParameterError
from trackdeg.units import M_PER_KM

if TYPE_CHECKING:
    import pyarrow as pa

#: Subgrade classes: (name, lowest, highest baseline ballast stiffness [MN/m]).
ZONE_CLASSES: tuple[tuple[str, float, float], ...] = (
    ("soft", 20.0, 30.0),
    ("medium", 40.0, 60.0),
    ("stiff", 70.0, 100.0),
    ("very_stiff", 120.0, 180.0),
)
#: Correlation length of the spatially correlated spread [m].
CORRELATION_LENGTH_M = 60.0
#: Range of the CoV of the correlated spread per zone [-].
SPREAD_COV = (0.10, 0.20)
#: CoV of the uncorrelated sleeper-to-sleeper scatter [-].
SCATTER_COV = 0.04
#: Injected hotspots per km of track [1/km].
HOTSPOTS_PER_KM = 3.0
#: Minimum distance of a hotspot from another, a track end or a step, in sleepers [-].
HOTSPOT_CLEARANCE = 75

#: Lowest injected measured stiffness [MN/m] (the contract rejects < 1 MN/m).
MIN_STIFFNESS_MN_PER_M = 1.5

#: Traffic classes: name, speed [km/h], unsprung mass [kg], wheel load [kN], axles per day.
TRAFFIC = {
    "freight": (80.0, 1200.0, 110.0, 1200.0),
    "intercity": (140.0, 900.0, 85.0, 3000.0),
    "high_speed": (300.0, 900.0, 85.0, 2000.0),
}

#: The formats :func:`write_network` writes the profile in.
PROFILE_FORMATS = ("csv", "parquet")
#: The most rows of one Parquet row group [rows]: a track is one row group unless it is longer
#: (1 M rows: ~600 km of track at 0.6 m, ~40 MB in memory while it is written).
PARQUET_ROW_GROUP_ROWS = 1_000_000
#: The Parquet file's compression codec.
PARQUET_COMPRESSION = "zstd"
#: The profile columns written, in the contract's order (``docs/INPUT.md``).
PROFILE_COLUMNS = ("line_id", "track", "sleeper", "chainage_m", "support_stiffness_MN_per_m")


@dataclass(frozen=True)
class SyntheticNetwork:
    """A synthetic network: ``profile`` and ``operations`` as they would be in the files (file
    units and column names) and ``truth`` (the injected hotspots and zones, JSON-ready)."""

    profile: pd.DataFrame
    operations: pd.DataFrame
    truth: dict[str, Any]


def _lognormal_sigma(cov: float) -> float:
    return math.sqrt(math.log1p(cov**2))


def _layout(km: float, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Lines and tracks with their lengths [m] so that the track lengths sum to ``km``."""
    total = km * M_PER_KM  # km -> m
    n_lines = max(2, math.ceil(km / 40.0))
    double = [i == 0 or rng.random() < 0.6 for i in range(n_lines)]
    weights = rng.uniform(0.5, 1.5, n_lines) * np.where(double, 2.0, 1.0)
    per_track = total * weights / weights.sum() / np.where(double, 2.0, 1.0)
    tracks = []
    for i in range(n_lines):
        line = f"L{i + 1:03d}"
        spacing = NOMINAL_SLEEPER_SPACING if i % 3 != 2 else 0.65
        hs = i % 2 == 0
        start = float(rng.integers(0, 200)) * 100.0
        names = ["1", "2"] if double[i] else ["1"]
        for t in names:
            direction = "both" if not double[i] else ("up" if t == "1" else "down")
            tracks.append({"line_id": line, "track": t, "length_m": float(per_track[i]),
                           "spacing": spacing, "high_speed": hs, "direction": direction,
                           "chainage0": start, "rail": "60E1" if hs else "54E1",
                           "design": i % 2 == 0})
    return tracks


def _track(spec: dict[str, Any], rng: np.random.Generator) -> tuple[pd.DataFrame, dict[str, Any]]:
    """One track: its profile rows (file units) and its truth."""
    spacing = spec["spacing"]
    n = max(int(spec["length_m"] / spacing), 4 * HOTSPOT_CLEARANCE)
    sleeper0 = int(rng.integers(1, 5000))
    # zones and transitions
    base = np.empty(n)
    cov = np.empty(n)
    zones: list[dict[str, Any]] = []
    steps: list[int] = []
    i = 0
    prev_k: float | None = None
    while i < n:
        length = int(rng.uniform(200.0, 1500.0) / spacing)
        name, lo, hi = ZONE_CLASSES[int(rng.integers(len(ZONE_CLASSES)))]
        k = float(rng.uniform(lo, hi))
        c = float(rng.uniform(*SPREAD_COV))
        j = min(n, i + length)
        base[i:j] = k
        cov[i:j] = c
        if prev_k is not None:
            if rng.random() < 0.3:
                steps.append(i)
                kind = "step"
            else:
                ramp = min(int(rng.uniform(10.0, 40.0) / spacing), j - i)
                base[i:i + ramp] = np.linspace(prev_k, k, ramp + 2)[1:-1]
                kind = "ramp"
            zones[-1]["transition_to_next"] = kind
        zones.append({"class": name, "first_sleeper": sleeper0 + i, "last_sleeper": sleeper0 + j - 1,
                      "baseline_MN_per_m": round(k, 3), "cov": round(c, 4)})
        prev_k = k
        i = j
    # spatially correlated log-normal spread (AR(1) in log space) and sleeper scatter
    phi = math.exp(-spacing / CORRELATION_LENGTH_M)
    z = lfilter([math.sqrt(1.0 - phi**2)], [1.0, -phi], rng.standard_normal(n))
    sig = np.array([_lognormal_sigma(c) for c in cov])
    field = base * np.exp(sig * z - 0.5 * sig**2)
    s_sc = _lognormal_sigma(SCATTER_COV)
    local = field.copy()
    k_meas = field * np.exp(s_sc * rng.standard_normal(n) - 0.5 * s_sc**2)
    # hotspots
    hotspots = []
    n_hot = rng.poisson(HOTSPOTS_PER_KM * n * spacing / M_PER_KM)  # track length m -> km
    blocked = np.zeros(n, dtype=bool)
    blocked[:HOTSPOT_CLEARANCE] = True
    blocked[n - HOTSPOT_CLEARANCE:] = True
    for st in steps:
        blocked[max(0, st - HOTSPOT_CLEARANCE):st + HOTSPOT_CLEARANCE] = True
    for _ in range(int(n_hot)):
        n2 = int(rng.choice([1, 1, 2, 3, 4, 5]))
        for _try in range(20):
            a = int(rng.integers(0, n - n2))
            if not blocked[a:a + n2].any():
                break
        else:
            continue
        severity = float(rng.choice([rng.uniform(0.1, 0.5), rng.uniform(0.5, 0.7)], p=[0.75, 0.25]))
        shape = 1.0 + 0.3 * np.abs(np.linspace(-1.0, 1.0, n2)) if n2 > 1 else np.ones(1)
        # the measured stiffness stays >= MIN_STIFFNESS_MN_PER_M (the contract's plausible range)
        r = np.maximum(np.minimum(severity * shape, 0.7),
                       MIN_STIFFNESS_MN_PER_M / k_meas[a:a + n2])
        k_meas[a:a + n2] *= r
        blocked[max(0, a - HOTSPOT_CLEARANCE):a + n2 + HOTSPOT_CLEARANCE] = True
        hotspots.append({
            "line_id": spec["line_id"], "track": spec["track"],
            "first_sleeper": sleeper0 + a, "last_sleeper": sleeper0 + a + n2 - 1,
            "n_degraded": n2, "r": [round(float(x), 4) for x in r],
            "chainage_m": None,  # filled below
        })
    steps_jitter = spacing * (1.0 + rng.uniform(-0.02, 0.02, n))
    chainage = spec["chainage0"] + np.concatenate([[0.0], np.cumsum(steps_jitter[1:])])
    for h in hotspots:
        h["chainage_m"] = round(float(chainage[h["first_sleeper"] - sleeper0]), 3)
    profile = pd.DataFrame({
        "line_id": spec["line_id"], "track": spec["track"],
        "sleeper": np.arange(sleeper0, sleeper0 + n),
        "chainage_m": np.round(chainage, 3),
        "support_stiffness_MN_per_m": np.round(k_meas, 3),
    })
    truth = {"line_id": spec["line_id"], "track": spec["track"], "n_sleepers": n,
             "zones": zones, "hotspots": sorted(hotspots, key=lambda h: h["first_sleeper"]),
             "local_stiffness_MN_per_m_mean": round(float(local.mean()), 3)}
    return profile, truth


def _operations(tracks: list[dict[str, Any]]) -> pd.DataFrame:
    rows = []
    for spec in tracks:
        classes = ["freight", "intercity"] + (["high_speed"] if spec["high_speed"] else [])
        for name in classes:
            v, mw, q, axles = TRAFFIC[name]
            row: dict[str, Any] = {
                "line_id": spec["line_id"], "track": spec["track"], "traffic": name,
                "speed_kmh": v, "unsprung_mass_kg": mw, "wheel_load_kN": q,
                "axles_per_day": axles, "rail_profile": spec["rail"],
                "sleeper_spacing_m": spec["spacing"], "pad_stiffness_MN_per_m": None,
                "pad_damping_kNs_per_m": None, "sleeper_mass_kg": None,
                "direction": spec["direction"],
            }
            if spec["design"]:  # design values given on some tracks, Table 1 elsewhere
                row.update(pad_stiffness_MN_per_m=150.0 if spec["high_speed"] else 200.0,
                           pad_damping_kNs_per_m=30.0, sleeper_mass_kg=150.0)
            rows.append(row)
    return pd.DataFrame(rows)


def _generate(km: float, seed: int) -> tuple[list[dict[str, Any]], Iterator[tuple[pd.DataFrame, dict[str, Any]]]]:
    """The layout of the tracks, and an iterator over each track's (profile rows, truth) in
    layout order (generated lazily, one track at a time, from one random stream)."""
    if not (math.isfinite(km) and km > 0):
        raise ParameterError("km", f"must be a finite number > 0, got {km!r}")
    rng = np.random.default_rng(seed)
    tracks = _layout(km, rng)
    return tracks, (_track(spec, rng) for spec in tracks)


def _truth(km: float, seed: int, truths: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "generator": "trackdeg.testing.synthetic v1", "km": km, "seed": seed,
        "correlation_length_m": CORRELATION_LENGTH_M, "scatter_cov": SCATTER_COV,
        "r_definition": "measured stiffness / local (undegraded) stiffness of the same sleeper",
        "hotspots": [h for t in truths for h in t["hotspots"]],
        "tracks": [{k: v for k, v in t.items() if k != "hotspots"} for t in truths],
    }


def synthesize_network(km: float, seed: int = 0) -> SyntheticNetwork:
    """A synthetic network of ``km`` track-kilometres [km] (sum over all tracks), from
    ``seed``; ~1 667 rows per km at 0.6 m sleeper spacing."""
    tracks, per_track = _generate(km, seed)
    profiles, truths = [], []
    for prof, truth in per_track:
        profiles.append(prof)
        truths.append(truth)
    return SyntheticNetwork(pd.concat(profiles, ignore_index=True), _operations(tracks),
                            _truth(km, seed, truths))


def profile_schema(km: float | None = None, seed: int | None = None) -> pa.Schema:
    """The Arrow schema of ``profile.parquet``: :data:`PROFILE_COLUMNS` as string, string, int64,
    float64 [m], float64 [MN/m], none nullable; with ``km`` [km] and ``seed``, the file's
    key-value metadata names the generator and both (pyarrow is imported here, lazily)."""
    import pyarrow as pa

    fields = [pa.field("line_id", pa.string(), nullable=False), pa.field("track", pa.string(), nullable=False),
              pa.field("sleeper", pa.int64(), nullable=False),
              pa.field("chainage_m", pa.float64(), nullable=False),
              pa.field("support_stiffness_MN_per_m", pa.float64(), nullable=False)]
    metadata = None
    if km is not None and seed is not None:
        metadata = {"generator": "trackdeg.testing.synthetic v1", "km": repr(float(km)), "seed": str(int(seed))}
    return pa.schema(fields, metadata=metadata)


def _write_profile_csv(path: Path, per_track: Iterable[tuple[pd.DataFrame, dict[str, Any]]],
                       truths: list[dict[str, Any]]) -> None:
    """Append each track's rows to ``path`` (CSV, header once) as it is generated."""
    with path.open("w", encoding="utf-8", newline="") as f:
        for k, (prof, truth) in enumerate(per_track):
            prof.to_csv(f, index=False, header=k == 0, lineterminator="\n")
            truths.append(truth)


def _write_profile_parquet(path: Path, per_track: Iterable[tuple[pd.DataFrame, dict[str, Any]]],
                           truths: list[dict[str, Any]], schema: pa.Schema) -> None:
    """Write each track's rows to ``path`` as it is generated: one row group per track (at most
    :data:`PARQUET_ROW_GROUP_ROWS` rows each), through one ``ParquetWriter``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    with pq.ParquetWriter(path, schema, compression=PARQUET_COMPRESSION) as writer:
        for prof, truth in per_track:
            n = len(prof)
            table = pa.table({
                "line_id": pa.array(np.full(n, str(prof["line_id"].iloc[0]), dtype=object), pa.string()),
                "track": pa.array(np.full(n, str(prof["track"].iloc[0]), dtype=object), pa.string()),
                "sleeper": pa.array(prof["sleeper"].to_numpy(dtype=np.int64), pa.int64()),
                "chainage_m": pa.array(prof["chainage_m"].to_numpy(dtype=np.float64), pa.float64()),
                "support_stiffness_MN_per_m": pa.array(
                    prof["support_stiffness_MN_per_m"].to_numpy(dtype=np.float64), pa.float64()),
            }, schema=schema)
            writer.write_table(table, row_group_size=PARQUET_ROW_GROUP_ROWS)
            truths.append(truth)


def write_network(outdir: str | Path, km: float, seed: int = 0, *, profile_format: str = "csv") -> dict[str, Path]:
    """Write a synthetic network of ``km`` track-kilometres into ``outdir`` (created), one track
    at a time.

    Parameters
    ----------
    outdir : str or Path
        Folder for the files (created with its parents if missing; files of the same names in it
        are replaced).
    km : float
        Total track length [km] (sum over all tracks).
    seed : int
        Random seed: the same ``km`` and ``seed`` give the same network in either format.
    profile_format : {"csv", "parquet"}
        ``profile.csv`` or ``profile.parquet`` (the layout: the module docstring). Either way
        memory holds one track's rows at a time.

    Returns
    -------
    dict
        ``profile``, ``operations`` (``operations.csv``) and ``truth`` (``truth.json``) -> path.

    Raises
    ------
    trackdeg.errors.ParameterError
        For a ``km`` that is not a finite number > 0, or an unknown ``profile_format``.
    """
    if profile_format not in PROFILE_FORMATS:
        raise ParameterError("profile_format", f"must be one of {', '.join(PROFILE_FORMATS)}, got {profile_format!r}")
    tracks, per_track = _generate(km, seed)  # checks km before anything is created
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"profile": out / f"profile.{profile_format}", "operations": out / "operations.csv",
             "truth": out / "truth.json"}
    truths: list[dict[str, Any]] = []
    if profile_format == "parquet":
        _write_profile_parquet(paths["profile"], per_track, truths, profile_schema(km, seed))
    else:
        _write_profile_csv(paths["profile"], per_track, truths)
    _operations(tracks).to_csv(paths["operations"], index=False, lineterminator="\n")
    paths["truth"].write_text(json.dumps(_truth(km, seed, truths), indent=1) + "\n", encoding="utf-8")
    return paths
