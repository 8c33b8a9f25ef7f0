"""The store's side of physical hotspots: what :func:`trackdeg.store.write.write_run` and
revision 0004 (``migrations/versions/0004_physical_hotspots.py``) both compute, so a run
written today and a run migrated from an older store hold the same values.

- :func:`section_end_chainage`: the chainage of a section's last degraded sleeper where the
  input does not give it (older runs): read from the section's stored per-support chainage,
  which the pipeline lays out from the hotspot's ends at the design sleeper spacing
  (:func:`trackdeg.pipeline.steps.section_positions`): a ``down`` section starts its degraded
  supports at the measured last sleeper (exact), an ``up`` one reaches it after N2 - 1 design
  spacings.
- :func:`physical_loads`: the ranking's loads of the sections, grouped into physical hotspots.
- :func:`rounded_speed_kmh`: the stored speed (km/h from m/s is inexact in binary: 300 km/h
  / 3.6 * 3.6 = 300.00000000000006).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from trackdeg.network.physical import hotspot_length_m, physical_key
from trackdeg.network.ranking import TrafficLoad

#: Decimals of the stored speed [km/h]: 1e-6 km/h, far below any timetable's precision and far
#: above the ~1e-13 km/h of a m/s -> km/h round trip.
SPEED_DECIMALS = 6


def rounded_speed_kmh(speed_kmh: float) -> float:
    """``speed_kmh`` rounded to :data:`SPEED_DECIMALS` decimals [km/h]."""
    return round(float(speed_kmh), SPEED_DECIMALS)


def section_end_chainage(direction: str, n1: int, n2: int, chainage_m: Sequence[float]) -> tuple[float, float]:
    """``(chainage of the last degraded sleeper [m], sleeper spacing [m])`` of a section from
    its stored per-support chainage (in the direction of travel; see the module docstring)."""
    x = [float(v) for v in chainage_m]
    spacing = abs(x[1] - x[0]) if len(x) > 1 else 0.0
    if direction == "down":
        return x[n1], spacing
    return x[n1 + n2 - 1], spacing


def physical_loads(sections: Iterable[dict[str, Any]], evaluations: Iterable[dict[str, Any]]) -> list[TrafficLoad]:
    """The ranking's :class:`~trackdeg.network.ranking.TrafficLoad` of every evaluation, each
    with its section's direction and physical hotspot key.

    ``sections``: dicts with ``key``, ``line_id``, ``track``, ``first_sleeper``,
    ``last_sleeper``, ``direction``; ``evaluations``: dicts with ``section_key``, ``traffic``,
    ``mdd_J``, ``rms_dd_J``, ``axles_per_day``.
    """
    by_key = {s["key"]: s for s in sections}
    loads = []
    for e in evaluations:
        s = by_key[e["section_key"]]
        loads.append(TrafficLoad(
            hotspot=s["key"], line_id=s["line_id"], track=s["track"], traffic=str(e["traffic"]),
            mdd_J=float(e["mdd_J"]), rms_dd_J=float(e["rms_dd_J"]), axles_per_day=float(e["axles_per_day"]),
            direction=str(s["direction"]),
            physical=physical_key(s["line_id"], s["track"], s["first_sleeper"], s["last_sleeper"]),
        ))
    return loads


__all__ = ["SPEED_DECIMALS", "hotspot_length_m", "physical_loads", "rounded_speed_kmh", "section_end_chainage"]
