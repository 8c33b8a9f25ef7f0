"""Physical hotspots: one stretch of one track, whatever the directions it is evaluated in.

:mod:`trackdeg.network.sections` builds one model section per hotspot *and direction of
travel* (a track run both ways gives two sections with the same sleepers). The work on the
track is done once per stretch, so the ranking (:mod:`trackdeg.network.ranking`), the store's
``hotspot_ranking`` view and the work list hold one row per *physical* hotspot: the line, the
track and the first..last degraded sleeper, keyed by :func:`physical_key`.

Pure functions, the standard library only.
"""

from __future__ import annotations

from trackdeg.network.sections import key_part


def physical_key(line_id: str, track: str, first_sleeper: int, last_sleeper: int) -> str:
    """``line_id/track/first-last``: the key of a physical hotspot (each id through
    :func:`~trackdeg.network.sections.key_part`, as the section keys; a section's key is this
    key plus ``/direction`` where the ids are short)."""
    return f"{key_part(line_id)}/{key_part(track)}/{int(first_sleeper)}-{int(last_sleeper)}"


def hotspot_length_m(chainage_m: float, chainage_end_m: float, sleeper_spacing_m: float) -> float:
    """Length of track a hotspot occupies [m]: from half a sleeper spacing before its first
    degraded sleeper to half a spacing after its last, ``|end - start| + spacing`` (a
    one-sleeper hotspot is one spacing long: the ballast under that sleeper), rounded to 1 mm."""
    return round(abs(float(chainage_end_m) - float(chainage_m)) + float(sleeper_spacing_m), 3)
