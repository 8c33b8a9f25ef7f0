"""Two campaigns of the sample network, run once per test session and shared by
``test_compare.py``, ``test_worklist.py`` and ``test_report_html.py``.

- campaign A (measured 2026-03-01): ``data/sample/profile.csv`` as it is, with the sample's
  operations except that track L001/1 is run in both directions (so its hotspots are
  evaluated twice: one physical hotspot, two sections);
- campaign B (measured 2026-09-01): the same profile with three changes and WGS 84 coordinates
  per sleeper: the hotspot L001/2 4868-4869 repaired (its stiffness set to its baseline), the
  hotspot L001/1 4211 made worse (stiffness x 0.6) and a new defect at L002/2 2500 (0.4 x the
  baseline); everything else unchanged.

Both runs go through the one orchestrator, ``evaluate_network`` (no Prefect, no recordings).
"""

from __future__ import annotations

import atexit
import csv
import functools
import json
import shutil
import tempfile
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "sample"
MEASURED_A = date(2026, 3, 1)
MEASURED_B = date(2026, 9, 1)
REPAIRED = ("L001", "2", 4868, 4869)
WORSE = ("L001", "1", 4211, 4211)
NEW_AT = ("L002", "2", 2500)
WORSE_FACTOR = 0.6
NEW_RATIO = 0.4


@dataclass(frozen=True)
class Campaigns:
    """Where the two runs are."""

    folder: Path
    url: str
    run_a: int
    run_b: int
    profile_a: Path
    profile_b: Path
    operations: Path
    geometry: Path


def lonlat(line_id: str, track: str, chainage_m: float) -> tuple[float, float]:
    """The synthetic WGS 84 position of a chainage: each line a gentle curve near Utrecht,
    track 2 about 4.5 m north of track 1."""
    lat0 = 52.05 if line_id == "L002" else 52.0
    lon = 5.0 + chainage_m / 68_600.0
    lat = lat0 + 2e-7 * chainage_m + 1.5e-12 * chainage_m**2 + (4e-5 if track == "2" else 0.0)
    return round(lon, 8), round(lat, 8)


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def _write(path: Path, fields: list[str], rows: list[dict[str, str]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def changed_profile(path: Path) -> None:
    """Campaign B's profile (module docstring) at ``path``."""
    from trackdeg.network.detection import rolling_median_baseline

    fields, rows = _read(SAMPLE / "profile.csv")
    by_track: dict[tuple[str, str], list[dict[str, str]]] = {}
    for r in rows:
        by_track.setdefault((r["line_id"], r["track"]), []).append(r)
    for (line_id, track), group in by_track.items():
        k = np.array([float(r["support_stiffness_MN_per_m"]) for r in group])
        base = rolling_median_baseline(k, 25)
        for i, r in enumerate(group):
            s = int(r["sleeper"])
            if (line_id, track) == REPAIRED[:2] and REPAIRED[2] <= s <= REPAIRED[3]:
                r["support_stiffness_MN_per_m"] = f"{base[i]:.3f}"
            elif (line_id, track) == WORSE[:2] and WORSE[2] <= s <= WORSE[3]:
                r["support_stiffness_MN_per_m"] = f"{k[i] * WORSE_FACTOR:.3f}"
            elif (line_id, track, s) == NEW_AT:
                r["support_stiffness_MN_per_m"] = f"{base[i] * NEW_RATIO:.3f}"
            lon, lat = lonlat(line_id, track, float(r["chainage_m"]))
            r["longitude_deg"], r["latitude_deg"] = f"{lon:.8f}", f"{lat:.8f}"
    _write(path, [*fields, "longitude_deg", "latitude_deg"], rows)


def both_ways_operations(path: Path) -> None:
    """The sample's operations with track L001/1 run in both directions."""
    fields, rows = _read(SAMPLE / "operations.csv")
    for r in rows:
        if (r["line_id"], r["track"]) == ("L001", "1"):
            r["direction"] = "both"
    _write(path, fields, rows)


def geometry_file(path: Path) -> None:
    """A geometry file (GeoJSON LineStrings per line and track, measured in chainage) of the
    sample's tracks, a position every 20 m of :func:`lonlat`."""
    _, rows = _read(SAMPLE / "profile.csv")
    spans: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        spans.setdefault((r["line_id"], r["track"]), []).append(float(r["chainage_m"]))
    features = []
    for (line_id, track), chainage in spans.items():
        start, end = min(chainage), max(chainage)
        at = [*np.arange(start, end, 20.0).tolist(), end]
        features.append({"type": "Feature", "properties": {"line_id": line_id, "track": track,
                                                          "chainage_start_m": start, "chainage_end_m": end},
                         "geometry": {"type": "LineString",
                                      "coordinates": [list(lonlat(line_id, track, c)) for c in at]}})
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}), encoding="utf-8")


@functools.cache
def campaigns() -> Campaigns:
    """Run both campaigns into one SQLite store (once per test session)."""
    from trackdeg.pipeline.orchestrator import evaluate_network

    folder = Path(tempfile.mkdtemp(prefix="trackdeg-campaigns-"))
    atexit.register(shutil.rmtree, folder, True)
    operations = folder / "operations.csv"
    both_ways_operations(operations)
    profile_b = folder / "profile_b.csv"
    changed_profile(profile_b)
    geometry = folder / "lines.geojson"
    geometry_file(geometry)
    url = f"sqlite:///{folder / 'campaigns.db'}"
    a = evaluate_network(SAMPLE / "profile.csv", operations, url, folder / "out", jobs=2, recordings=False,
                         measured_on=MEASURED_A, label="campaign A")
    b = evaluate_network(profile_b, operations, url, folder / "out", jobs=2, recordings=False,
                         measured_on=MEASURED_B, label="campaign B")
    return Campaigns(folder, url, a.run_id, b.run_id, SAMPLE / "profile.csv", profile_b, operations, geometry)
