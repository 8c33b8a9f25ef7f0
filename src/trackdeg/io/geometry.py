"""Line geometry measured in chainage, and linear referencing of hotspots on it (shapely).

A geometry file (``trackdeg worklist --geometry FILE``, ``trackdeg report --geometry FILE``) is
a GeoJSON FeatureCollection (RFC 7946: WGS 84 longitude, latitude) of LineString features, each
one stretch of one track, with the properties

- ``line_id``, ``track``: the track, as in the profile file;
- ``chainage_start_m``, ``chainage_end_m``: the chainage [m] at the LineString's first and
  last position (start < end; the positions run in increasing chainage).

A track may have several features (stretches); where two overlap, the first in the file wins.
A chainage c inside a stretch lies at the fraction (c - start) / (end - start) of the
stretch's length, measured in a local equirectangular projection about the stretch's mean
latitude (x = longitude x cos(latitude_0), y = latitude; metres and degrees are proportional
in it to within 0.1 % over a few km), so a hotspot is the stretch's sub-line between its start
and end chainage (:func:`shapely.ops.substring`). Problems are reported by file, feature
(its index, 0 first) and field, all at once, as :class:`~trackdeg.errors.InputError`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trackdeg.errors import InputError
from trackdeg.io.problems import ProblemLog


@dataclass(frozen=True)
class Stretch:
    """One LineString of a geometry file: positions ``(lon, lat)`` from ``chainage_start_m`` to
    ``chainage_end_m``."""

    line_id: str
    track: str
    chainage_start_m: float
    chainage_end_m: float
    positions: tuple[tuple[float, float], ...]

    def covers(self, chainage_m: float) -> bool:
        """True if ``chainage_m`` lies on this stretch."""
        return self.chainage_start_m <= chainage_m <= self.chainage_end_m

    def substring(self, start_m: float, end_m: float) -> list[tuple[float, float]]:
        """The positions from chainage ``start_m`` to ``end_m`` (one position where they are
        equal), by linear referencing (module docstring)."""
        from shapely.geometry import LineString, Point
        from shapely.ops import substring

        lat0 = math.radians(sum(p[1] for p in self.positions) / len(self.positions))
        scale = math.cos(lat0)
        line = LineString([(lon * scale, lat) for lon, lat in self.positions])
        span = self.chainage_end_m - self.chainage_start_m

        def fraction(c: float) -> float:
            return min(1.0, max(0.0, (c - self.chainage_start_m) / span))

        f0, f1 = fraction(start_m), fraction(end_m)
        if f1 <= f0:
            point = line.interpolate(f0, normalized=True)
            assert isinstance(point, Point)
            return [(point.x / scale, point.y)]
        part = substring(line, f0, f1, normalized=True)
        return [(x / scale, y) for x, y in part.coords]


@dataclass(frozen=True)
class LineGeometry:
    """Every stretch of a geometry file, by (line_id, track)."""

    file: str
    stretches: dict[tuple[str, str], tuple[Stretch, ...]]

    def locate(self, line_id: str, track: str, start_m: float, end_m: float) -> list[tuple[float, float]] | None:
        """The positions of chainage ``start_m`` .. ``end_m`` of the track, or None where no
        stretch holds both ends."""
        for stretch in self.stretches.get((line_id, track), ()):
            if stretch.covers(start_m) and stretch.covers(end_m):
                return stretch.substring(start_m, end_m)
        return None


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def read_geometry(path: str | Path) -> LineGeometry:
    """The stretches of the geometry file ``path`` (module docstring); :class:`InputError`
    with every problem, located by feature and field."""
    path = Path(path)
    log = ProblemLog(str(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        log.add_error(None, None, f"cannot read the geometry file: {err.strerror or err}")
        raise InputError.from_logs(log) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        log.add_error(None, None, f"not a GeoJSON (JSON) file: {err}")
        raise InputError.from_logs(log) from None
    except RecursionError:
        log.add_error(None, None, "not a GeoJSON file: its JSON is nested too deeply to read")
        raise InputError.from_logs(log) from None
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection" or not isinstance(
            data.get("features"), list):
        log.add_error(None, "type", "expected a GeoJSON FeatureCollection with a list of features")
        raise InputError.from_logs(log)
    stretches: dict[tuple[str, str], list[Stretch]] = {}
    for i, feature in enumerate(data["features"]):
        where = f"feature {i}"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            log.add_error(None, "type", f"{where}: not a GeoJSON Feature")
            continue
        geometry = feature.get("geometry")
        props = feature.get("properties")
        if not isinstance(props, dict):
            log.add_error(None, "properties", f"{where}: needs properties line_id, track, chainage_start_m, "
                          "chainage_end_m")
            continue
        bad = False
        ids = []
        for name in ("line_id", "track"):
            value = props.get(name)
            if not isinstance(value, str | int) or isinstance(value, bool) or str(value) == "":
                log.add_error(None, name, f"{where}: properties.{name} must be a non-empty string")
                bad = True
            ids.append(str(value))
        start, end = _number(props.get("chainage_start_m")), _number(props.get("chainage_end_m"))
        for name, value in (("chainage_start_m", start), ("chainage_end_m", end)):
            if value is None:
                log.add_error(None, name, f"{where}: properties.{name} must be a finite number [m]")
                bad = True
        if start is not None and end is not None and not end > start:
            log.add_error(None, "chainage_end_m", f"{where}: chainage_end_m {end} must exceed chainage_start_m {start}")
            bad = True
        if not isinstance(geometry, dict) or geometry.get("type") != "LineString":
            log.add_error(None, "geometry", f"{where}: the geometry must be a LineString")
            continue
        coords = geometry.get("coordinates")
        positions = []
        if not isinstance(coords, list) or len(coords) < 2:
            log.add_error(None, "geometry", f"{where}: a LineString needs at least two positions")
            continue
        for j, p in enumerate(coords):
            lon = _number(p[0]) if isinstance(p, list) and len(p) >= 2 else None
            lat = _number(p[1]) if isinstance(p, list) and len(p) >= 2 else None
            if lon is None or lat is None or not (-180 <= lon <= 180 and -90 <= lat <= 90):
                log.add_error(None, "geometry", f"{where}: position {j} is no [longitude, latitude] in degrees")
                bad = True
                break
            positions.append((lon, lat))
        if bad or start is None or end is None:
            continue
        key = (ids[0], ids[1])
        stretches.setdefault(key, []).append(Stretch(key[0], key[1], start, end, tuple(positions)))
    if not log.ok:
        raise InputError.from_logs(log)
    return LineGeometry(str(path), {k: tuple(v) for k, v in stretches.items()})
