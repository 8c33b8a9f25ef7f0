"""The work list as files: CSV, JSON records and GeoJSON (RFC 7946), from
:func:`trackdeg.store.campaigns.worklist`.

GeoJSON: a FeatureCollection with one Feature per physical hotspot, in rank order: a
LineString through its degraded sleepers (a Point for a one-sleeper hotspot), in WGS 84
longitude/latitude, the work list's fields as its properties. The positions come from the
store (the profile's ``longitude_deg`` / ``latitude_deg``, kept per hotspot) or, with a
geometry file, by linear referencing of the hotspot's chainage (:mod:`trackdeg.io.geometry`).
A hotspot with neither is an error that says what is needed (:class:`MissingCoordinatesError`).
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import pandas as pd
from sqlalchemy import select
from sqlalchemy.engine import URL

from trackdeg.errors import MissingCoordinatesError
from trackdeg.io.geometry import LineGeometry
from trackdeg.store.models import HotspotRow
from trackdeg.store.read import reading

#: The output formats of ``trackdeg worklist``.
FORMATS = ("csv", "json", "geojson")


def _value(v: Any) -> Any:
    """``v`` as a JSON value (NaN and missing -> null, numpy scalars -> Python)."""
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if v is None or isinstance(v, str | int | float | bool):
        return v
    if pd.isna(v):
        return None
    return str(v)


def records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """The work list's rows as JSON-ready dicts (column order kept)."""
    return [{k: _value(v) for k, v in row.items()} for row in frame.to_dict(orient="records")]


def to_csv(frame: pd.DataFrame) -> str:
    """The work list as CSV text (header, one row per hotspot)."""
    out = io.StringIO()
    frame.to_csv(out, index=False, lineterminator="\n")
    return out.getvalue()


def to_json(frame: pd.DataFrame) -> str:
    """The work list as a JSON list of records."""
    return json.dumps(records(frame), indent=2) + "\n"


def stored_coordinates(url: str | URL | None, hotspot_ids: list[int]) -> dict[int, list[list[float]] | None]:
    """hotspot id -> the stored ``[[lon, lat], ...]`` of its degraded sleepers (None: none)."""
    with reading(url) as connection:
        rows = connection.execute(select(HotspotRow.id, HotspotRow.coordinates)
                                  .where(HotspotRow.id.in_([int(i) for i in hotspot_ids]))).all()
    return {int(i): c for i, c in rows}


def hotspot_positions(frame: pd.DataFrame, stored: dict[int, list[list[float]] | None],
                      geometry: LineGeometry | None = None) -> list[list[tuple[float, float]]]:
    """The positions of each work-list row: from ``geometry`` where given (linear referencing
    of chainage_start_m .. chainage_end_m), else the stored ones. :class:`MissingCoordinatesError`
    naming the hotspots that have none."""
    out: list[list[tuple[float, float]]] = []
    missing: list[str] = []
    for row in frame.itertuples():
        where: list[tuple[float, float]] | None = None
        if geometry is not None:
            end = row.chainage_end_m if row.chainage_end_m is not None and not pd.isna(row.chainage_end_m) \
                else row.chainage_start_m
            where = geometry.locate(str(row.line_id), str(row.track), float(row.chainage_start_m), float(end))
        else:
            points = stored.get(int(row.hotspot_id))
            where = [(float(p[0]), float(p[1])) for p in points] if points else None
        if where is None:
            missing.append(f"{row.line_id}/{row.track} sleepers {row.first_sleeper}-{row.last_sleeper}")
        else:
            out.append(where)
    if missing:
        how = (f"the geometry file {geometry.file} has no LineString of their track covering their chainage"
               if geometry is not None else
               "the run's profile gave no longitude_deg/latitude_deg for their sleepers")
        raise MissingCoordinatesError(
            f"{len(missing)} hotspot(s) without coordinates ({'; '.join(missing[:5])}"
            f"{' ...' if len(missing) > 5 else ''}): {how}. A GeoJSON work list needs WGS 84 coordinates: "
            "add the columns longitude_deg and latitude_deg to the profile (docs/INPUT.md) and run again, or "
            "pass --geometry FILE (GeoJSON LineStrings per line and track with chainage_start_m/chainage_end_m, "
            "docs/WORKLIST.md)")
    return out


def to_geojson(frame: pd.DataFrame, positions: list[list[tuple[float, float]]]) -> str:
    """The work list as an RFC 7946 FeatureCollection (module docstring); ``positions`` from
    :func:`hotspot_positions`."""
    features = []
    for props, where in zip(records(frame), positions, strict=True):
        # RFC 7946: a LineString has >= 2 distinct positions; one sleeper (or one point) is a Point
        distinct = list(dict.fromkeys((round(x, 9), round(y, 9)) for x, y in where))
        geometry: dict[str, Any]
        if len(distinct) < 2:
            geometry = {"type": "Point", "coordinates": [distinct[0][0], distinct[0][1]]}
        else:
            geometry = {"type": "LineString", "coordinates": [[x, y] for x, y in distinct]}
        features.append({"type": "Feature", "geometry": geometry, "properties": props})
    return json.dumps({"type": "FeatureCollection", "features": features}, indent=1) + "\n"
