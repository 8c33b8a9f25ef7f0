"""Names of the recordings: file names, and the safe path parts of topics and entity paths.

``line_id`` and ``track`` come from the input files. They appear unchanged inside messages, but
in MCAP topics, Rerun entity paths and file names only through :func:`safe_name`; distinct ids
that give one safe name in a run are told apart by :func:`unique_names`.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
import unicodedata
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from trackdeg.io.recordings.records import TrackRecord, evaluation_group

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation

#: Longest :func:`safe_name` result (longer names are cut and end in a hash of the original).
SAFE_NAME_MAX_LENGTH = 64

_UNSAFE_RUN = re.compile(r"[^\w.\-]+")  # anything but unicode letters, digits, _, ., -
_WINDOWS_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)), *(f"LPT{i}" for i in range(1, 10))}


def safe_name(text: object, max_length: int = SAFE_NAME_MAX_LENGTH) -> str:
    """A readable name that is safe as one file-name part, MCAP topic level and Rerun entity-path part.

    Path separators, control characters, whitespace and other punctuation become ``_`` (runs
    collapsed); ``..`` collapses to ``.``; leading/trailing ``._-`` are stripped; letters of any
    script are kept (NFC-normalised). Empty results become ``unnamed``; Windows device names get
    a trailing ``_``; names longer than ``max_length`` are cut and end in ``-`` + 8 hex digits of
    the original's SHA-1, so distinct long names stay distinct.

    Examples: ``"../../etc"`` -> ``"etc"``, ``"A/B"`` -> ``"A_B"``, ``"ü ñ"`` -> ``"ü_ñ"``,
    ``""`` -> ``"unnamed"``. Different inputs can give one name (``"A/B"``, ``"A B"``); the writers
    disambiguate such collisions within a run (:func:`unique_names`).
    """
    original = str(text)
    s = unicodedata.normalize("NFC", original)
    s = "".join(ch if ch.isprintable() else " " for ch in s)
    s = _UNSAFE_RUN.sub("_", s)
    s = re.sub(r"\.{2,}", ".", s)
    s = re.sub(r"_{2,}", "_", s).strip("._-")
    s = re.sub(r"_?\._?", ".", s) if "." in s else s
    if not s:
        s = "unnamed"
    if s.split(".")[0].upper() in _WINDOWS_RESERVED:
        s += "_"
    if len(s) > max_length:
        digest = hashlib.sha1(original.encode("utf-8")).hexdigest()[:8]
        s = s[: max(1, max_length - 9)].rstrip("._-") + "-" + digest
    return s


def unique_names(originals: Iterable[str]) -> dict[str, str]:
    """``original -> safe_name(original)``, with ``-<sha1[:6]>`` appended where distinct originals collide."""
    groups: dict[str, list[str]] = {}
    for original in dict.fromkeys(originals):
        groups.setdefault(safe_name(original), []).append(original)
    out: dict[str, str] = {}
    for name, members in groups.items():
        for original in members:
            suffix = hashlib.sha1(original.encode("utf-8")).hexdigest()[:6]
            out[original] = name if len(members) == 1 else f"{name}-{suffix}"
    return out


@dataclass(frozen=True)
class RecordingNames:
    """Safe path parts of a run's tracks and evaluations (one set for both files).

    Attributes
    ----------
    line : dict
        line_id -> its unique safe name.
    track : dict
        (line_id, track) -> the track's unique safe name within its line.

    The names of one hotspot's evaluations (``<group>_<speed>kmh``, unique within the hotspot)
    come from :meth:`hotspot_labels`, one hotspot at a time (a writer never holds a whole
    network's evaluations).
    """

    line: dict[str, str]
    track: dict[tuple[str, str], str]

    @classmethod
    def of(cls, tracks: Iterable[TrackRecord], evaluations: Iterable[Evaluation],
           hotspot_ids: Mapping[str, int] | None = None) -> RecordingNames:
        """The line and track names of ``tracks`` and ``evaluations`` (``hotspot_ids`` is not
        needed; kept for callers of 0.3)."""
        del hotspot_ids
        pairs = list(dict.fromkeys([*((t.line_id, t.track) for t in tracks),
                                    *((e.line_id, e.track) for e in evaluations)]))
        return cls.of_pairs(pairs)

    @classmethod
    def of_pairs(cls, pairs: Iterable[tuple[str, str]]) -> RecordingNames:
        """The names of the (line_id, track) ``pairs`` (in first-seen order)."""
        pairs = list(dict.fromkeys(pairs))
        line = unique_names(p[0] for p in pairs)
        track: dict[tuple[str, str], str] = {}
        for line_id in dict.fromkeys(p[0] for p in pairs):
            names = unique_names(p[1] for p in pairs if p[0] == line_id)
            track.update({(line_id, t): n for t, n in names.items()})
        return cls(line=line, track=track)

    @staticmethod
    def hotspot_labels(evaluations: Sequence[Evaluation]) -> list[tuple[str, str]]:
        """``(label, group)`` of each evaluation of one hotspot, in order: ``group`` =
        ``<direction>_<traffic>`` made unique within the hotspot, ``label`` =
        ``<group>_<speed>kmh`` (``-2``, ``-3``, ... on a repeat)."""
        groups = unique_names(evaluation_group(e) for e in evaluations)
        seen: dict[str, int] = {}
        out: list[tuple[str, str]] = []
        for e in evaluations:
            g = groups[evaluation_group(e)]
            base = f"{g}_{safe_name(f'{e.speed_kmh:g}')}kmh"
            seen[base] = seen.get(base, 0) + 1
            out.append((base if seen[base] == 1 else f"{base}-{seen[base]}", g))
        return out

    def track_path(self, line_id: str, track: str) -> str:
        """``<line>/<track>``: the safe path of a track in topics and entity paths."""
        return f"{self.line[line_id]}/{self.track[(line_id, track)]}"


#: Characters of the run key in the recordings' file names (:func:`recording_paths`).
RUN_KEY_CHARS = 8


def recording_paths(out_dir: str | os.PathLike[str], run_id: int,
                    run_key: str | None = None) -> tuple[Path, Path]:
    """``(out_dir/<stem>.mcap, out_dir/<stem>.rrd)``: the file names of a run's recordings.

    ``<stem>`` is ``run-<id>-<key8>`` with the first :data:`RUN_KEY_CHARS` characters of the
    run key (what the pipeline writes: two stores sharing one output folder, whose run ids
    overlap, do not overwrite each other's files), or ``run-<id>`` without ``run_key``.
    """
    out = Path(out_dir)
    stem = f"run-{int(run_id)}" if run_key is None else f"run-{int(run_id)}-{run_key[:RUN_KEY_CHARS]}"
    return out / f"{stem}.mcap", out / f"{stem}.rrd"


#: The part files of a Rerun recording in several files: ``<stem>.part-<NNN>.rrd``, NNN from 002.
RRD_PART_PATTERN = re.compile(r"\.part-(\d{3,})\.rrd$")


def rrd_part_path(rrd: str | os.PathLike[str], part: int) -> Path:
    """The file of part ``part`` (>= 2) of the Rerun recording ``rrd`` (``<stem>.rrd``, its
    part 1): ``<stem>.part-<part:03d>.rrd`` beside it."""
    if part < 2:
        raise ValueError(f"part files are numbered from 2 (part 1 is the .rrd itself), got {part}")
    path = Path(rrd)
    return path.with_name(f"{path.stem}.part-{int(part):03d}.rrd")


def rrd_parts_of(rrd: str | os.PathLike[str]) -> list[Path]:
    """The part files beside the Rerun recording ``rrd`` (``<stem>.part-NNN.rrd``), in part
    order; empty for a recording in one file."""
    path = Path(rrd)
    found = []
    for candidate in path.parent.glob(f"{glob.escape(path.stem)}.part-*.rrd"):
        m = RRD_PART_PATTERN.search(candidate.name)
        # only the canonical name of its number (part-002, not part-0002: one file per part)
        if m and int(m.group(1)) >= 2 and candidate.name == rrd_part_path(path, int(m.group(1))).name:
            found.append((int(m.group(1)), candidate))
    return [c for _, c in sorted(found)]
