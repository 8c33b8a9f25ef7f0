"""Profile + operations files -> per-track summaries and model sections, for a whole network.

:func:`map_network` streams the profile track by track (:func:`trackdeg.io.readers.iter_profile`),
analyses each track and builds its sections (:mod:`trackdeg.network.sections`), collecting every input
problem on the way. Only if both files are clean does it return; otherwise it raises one
:class:`~trackdeg.io.problems.InputError` and nothing computed is handed on (so nothing can be
written). Peak memory: one chunk + one track + the sections found.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trackdeg.errors import InputError, Problem
from trackdeg.io.problems import ProblemLog
from trackdeg.io.readers import DEFAULT_CHUNK_ROWS, iter_profile, parse_operations
from trackdeg.network.sections import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    LengthsFunction,
    Section,
    TrackAnalysis,
    TrackSummary,
    analyse_track,
    build_sections,
    check_section_keys,
    track_directions,
)
from trackdeg.network.types import TrackOperations, TrackProfile
from trackdeg.pipeline.spill import Spill


@dataclass(frozen=True)
class NetworkMap:
    """What :func:`map_network` found.

    Attributes
    ----------
    summaries : list of TrackSummary
    sections : sequence of Section
        One per hotspot and direction of travel, for the track's fastest traffic class (a
        list, or a :class:`~trackdeg.pipeline.spill.Spill` for a spilled run).
    operations : dict
        (line_id, track) -> TrackOperations.
    warnings : list of Problem
        Suspect but usable values of both files.
    n_rows : int
        Data rows read from the profile.
    """

    summaries: list[TrackSummary]
    sections: Sequence[Section]
    operations: dict[tuple[str, str], TrackOperations]
    warnings: list[Problem] = field(default_factory=list)
    n_rows: int = 0


class SectionBuilder:
    """The sections of every hotspot and direction of travel of analysed tracks, as
    :func:`map_network` builds them (one builder per network: N1/N3 are calibrated once per
    ratio profile rounded to 1e-3, they do not move below that).

    Parameters
    ----------
    mode, n1, n3, lengths
        As in :func:`map_network`.
    """

    def __init__(self, *, mode: str = "idealised", n1: int | None = None, n3: int | None = None,
                 lengths: LengthsFunction | None = None) -> None:
        self.mode, self.n1, self.n3, self.lengths = mode, n1, n3, lengths
        self._cache: dict[Any, tuple[int, int]] = {}

    def _cached_lengths(self, *args: Any) -> tuple[int, int]:
        key = (tuple(round(r, 3) for r in args[0]), *args[1:])
        if key not in self._cache:
            from trackdeg.network.sections import default_lengths

            self._cache[key] = (self.lengths or default_lengths)(*args)
        return self._cache[key]

    def sections(self, analysis: TrackAnalysis, ops: TrackOperations | None) -> list[Section]:
        """The sections of one track's hotspots (``ops``: its operations, if any)."""
        out: list[Section] = []
        for hotspot in analysis.hotspots:
            for direction in track_directions(ops):
                out.extend(build_sections(
                    analysis, hotspot, mode=self.mode, direction=direction, n1=self.n1, n3=self.n3,
                    lengths=None if self.n1 is not None else self._cached_lengths, operations=ops))
        return out


def map_network(
    profile_path: str | Path,
    operations_path: str | Path,
    *,
    mode: str = "idealised",
    half_window: int = DEFAULT_HALF_WINDOW,
    threshold: float = DEFAULT_THRESHOLD,
    merge_gap: int = DEFAULT_MERGE_GAP,
    n1: int | None = None,
    n3: int | None = None,
    lengths: LengthsFunction | None = None,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    on_track: Callable[[TrackProfile, TrackAnalysis, TrackOperations | None], None] | None = None,
    spill_dir: str | Path | None = None,
) -> NetworkMap:
    """Validate both files and map every track's hotspots to sections.

    N1/N3 are ``n1``/``n3`` if given, else ``lengths(...)`` (default: the solver's
    calibration) for the fastest traffic class of each track. ``on_track(track, analysis,
    operations)`` is called for every track of clean files, as it streams past (what a caller
    wants kept of the whole profile, without a second pass). With ``spill_dir`` the sections
    go into a :class:`~trackdeg.pipeline.spill.Spill` there as they are built (memory flat in
    the network's size), else into a list. Raises
    :class:`~trackdeg.io.problems.InputError` with the problems of both files.
    """
    ops_path = Path(operations_path)
    with ops_path.open("rb") as f:
        buf = io.BytesIO(f.read())
    _, ops_meta, ops_log = parse_operations(buf, str(ops_path))
    operations: dict[tuple[str, str], TrackOperations] = ops_meta["tracks"]
    prof_log = ProblemLog(str(profile_path))
    meta: dict[str, Any] = {}
    summaries: list[TrackSummary] = []
    sections: list[Section] | Spill[Section] = [] if spill_dir is None else Spill(spill_dir, "sections")
    cross = operations if ops_log.ok else None
    builder = SectionBuilder(mode=mode, n1=n1, n3=n3, lengths=lengths)
    for track in iter_profile(profile_path, cross, log=prof_log, chunk_rows=chunk_rows, meta=meta):
        analysis = analyse_track(track, half_window=half_window, threshold=threshold,
                                 merge_gap=merge_gap)
        summaries.append(analysis.summary())
        if not (ops_log.ok and prof_log.ok):
            continue  # the results are discarded anyway: keep validating only
        ops = operations.get(track.key)
        if on_track is not None:
            on_track(track, analysis, ops)
        sections.extend(builder.sections(analysis, ops))
    if not (ops_log.ok and prof_log.ok):
        raise InputError.from_logs(ops_log, prof_log)
    check_section_keys(sections)  # before anything is solved
    return NetworkMap(summaries, sections, operations, [*ops_log.warnings, *prof_log.warnings],
                      int(meta.get("n_rows", 0)))
