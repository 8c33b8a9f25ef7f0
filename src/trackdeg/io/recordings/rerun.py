"""The Rerun recording of a run (``run-<id>.rrd``): the writer and its default blueprint.

Timelines: ``chainage`` (integer millimetres, ``round(chainage_m * 1000)``), ``sleeper`` (sleeper
number), ``speed_kmh`` (integer km/h, ``round(speed_kmh)``) and ``time`` (duration, seconds; the
contact force against time over one period with the wheel at x = v t, the displacements against
time relative to the wheel passing the degraded support). Entities (``<line>``, ``<track>``
and ``<label>`` are :func:`~trackdeg.io.recordings.naming.safe_name` parts, ``<label>`` =
``<direction>_<traffic>_<speed>kmh``, ``<group>`` = ``<direction>_<traffic>``, ``<id>`` the store's
hotspot id):

- ``run/summary`` (static markdown), ``tracks/<line>/<track>/{stiffness,baseline,r}`` (on
  ``chainage`` and ``sleeper``),
- ``hotspots/<id>/info`` (static markdown), ``hotspots/<id>/energy/<label>`` and
  ``hotspots/<id>/dd/<label>`` (on ``chainage`` and ``sleeper``; DD_i = E_{i+1} - E_i, Eq. (45) in
  [1], at the mid chainage of supports i and i+1 and at sleeper i), ``hotspots/<id>/energy_by_speed/<group>``
  (bar chart of E_i on ``speed_kmh``), ``hotspots/<id>/indicators/{rms,mdd,rms_dd}/<group>`` (on
  ``speed_kmh``), ``hotspots/<id>/contact_force/<label>`` and
  ``hotspots/<id>/displacement/{rail,sleeper}/<label>`` (on ``time``).

A default blueprint opens on a run-summary tab, a tracks tab and one tab per hotspot (the first
:data:`BLUEPRINT_MAX_TRACKS` tracks and :data:`BLUEPRINT_MAX_HOTSPOTS` hotspots in ranking order).
``rerun`` is imported inside the functions that need it.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.io.recordings.files import temporary_name
from trackdeg.io.recordings.naming import RecordingNames, rrd_part_path, rrd_parts_of
from trackdeg.io.recordings.records import (
    EvaluationScan,
    RunSummary,
    TrackRecord,
    hotspot_groups,
    scan_evaluations,
)
from trackdeg.io.recordings.rerun_arrow import ArrowBatch, BarValues, ChunkWriter, scalars_column, series_name

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation

#: Rerun application id of every recording.
RERUN_APP_ID = "trackdeg"
#: Millimetres per metre: the ``chainage`` timeline of the ``.rrd`` is integer millimetres (a rule of the layout).
CHAINAGE_MM_PER_M = 1000
#: Tracks and hotspots given their own views in the default Rerun blueprint (the data holds all).
BLUEPRINT_MAX_TRACKS = 8
BLUEPRINT_MAX_HOTSPOTS = 12
#: Most evaluations per Rerun file [-] (:func:`write_rrd_parts`): a part's writer holds ~94 kB
#: of footer manifest per evaluation, ~94 MB at this size (``benchmarks/bench_recordings_memory.py``).
#: The 100 km benchmark network (965 evaluations) stays one file.
RRD_PART_EVALUATIONS = 1000


def chainage_mm(chainage_m: np.ndarray) -> np.ndarray:
    """The ``chainage`` timeline of ``chainage_m`` [m]: ``round(chainage_m * 1000)`` [integer mm]."""
    return np.round(np.asarray(chainage_m, dtype=np.float64) * CHAINAGE_MM_PER_M).astype(np.int64)


def hotspot_order(summary: RunSummary, evaluations: Iterable[Evaluation], hotspot_ids: Mapping[str, int],
                  scan: EvaluationScan | None = None) -> list[int]:
    """Hotspot ids in ranking order (``summary.top``), the rest by decreasing largest MDD
    (``scan``: the evaluations' :func:`~trackdeg.io.recordings.records.scan_evaluations`, if
    already made)."""
    scan = scan or scan_evaluations(evaluations, hotspot_ids)
    worst = scan.worst_mdd
    by_key: dict[tuple[str, str, Any, Any], int] = {}
    for hid, place in scan.place.items():
        by_key.setdefault(place, hid)
    ordered: list[int] = []
    for row in sorted(summary.top, key=lambda r: r.get("rank", math.inf)):
        ranked = row.get("hotspot_id")
        if ranked is None:
            key = (str(row.get("line_id")), str(row.get("track")), row.get("first_sleeper"), row.get("last_sleeper"))
            ranked = by_key.get(key)
        if ranked is not None and int(ranked) in worst and int(ranked) not in ordered:
            ordered.append(int(ranked))
    ordered += sorted((h for h in worst if h not in ordered), key=lambda h: -worst[h])
    return ordered


def _blueprint(summary: RunSummary, tracks: Sequence[TrackRecord], scan: EvaluationScan,
               hotspot_ids: Mapping[str, int], names: RecordingNames) -> Any:
    import rerun.blueprint as rrb

    track_views = [
        rrb.Vertical(
            rrb.TimeSeriesView(
                origin=f"tracks/{names.track_path(t.line_id, t.track)}",
                contents=["$origin/stiffness", "$origin/baseline"],
                name=f"{t.line_id} {t.track}: stiffness [MN/m]",
            ),
            rrb.TimeSeriesView(
                origin=f"tracks/{names.track_path(t.line_id, t.track)}",
                contents="$origin/r",
                name=f"{t.line_id} {t.track}: r [-]",
            ),
            name=f"{t.line_id} {t.track}",
        )
        for t in tracks[:BLUEPRINT_MAX_TRACKS]
    ]
    hotspot_tabs = []
    for hid in hotspot_order(summary, (), hotspot_ids, scan)[:BLUEPRINT_MAX_HOTSPOTS]:
        line_id, track, first_sleeper, last_sleeper = scan.place[hid]
        root = f"hotspots/{hid}"
        hotspot_tabs.append(
            rrb.Grid(
                rrb.TimeSeriesView(origin=f"{root}/energy", name="E_i along the track [J] (chainage/sleeper)"),
                rrb.TimeSeriesView(origin=f"{root}/dd", name="DD_i [J] (chainage/sleeper)"),
                rrb.BarChartView(origin=f"{root}/energy_by_speed", name="E_i per support [J] (speed_kmh)"),
                rrb.TimeSeriesView(origin=f"{root}/indicators", name="RMS, MDD, RMS_DD [J] (speed_kmh)"),
                rrb.TimeSeriesView(origin=f"{root}/contact_force", name="contact force [N] (time)"),
                rrb.TimeSeriesView(origin=f"{root}/displacement", name="displacement at degraded support [m] (time)"),
                rrb.TextDocumentView(origin=f"{root}/info", name="hotspot"),
                grid_columns=2,
                name=f"hotspot {hid}: {line_id} {track} {first_sleeper}-{last_sleeper}",
            )
        )
    tabs: list[Any] = [rrb.TextDocumentView(origin="run/summary", name=f"run {summary.run_id}")]
    if track_views:
        tabs.append(rrb.Tabs(*track_views, name="tracks"))
    tabs += hotspot_tabs
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline="chainage"), collapse_panels=False)


def _summary_markdown(summary: RunSummary) -> str:
    lines = [
        f"# trackdeg run {summary.run_id}",
        "",
        f"- run key: `{summary.run_key}`",
        f"- created: {summary.created_at.isoformat()}",
        f"- tracks: {summary.n_tracks}, hotspots: {summary.n_hotspots}, evaluations: {summary.n_evaluations}",
        "",
    ]
    if summary.top:
        lines += ["| rank | line | track | sleepers | score [J/year] |", "|---:|---|---|---|---:|"]
        for row in summary.top:
            score = row.get("score_J_per_year")
            score_text = f"{score:.4g}" if isinstance(score, int | float) else str(score)
            lines.append(
                f"| {row.get('rank')} | {row.get('line_id')} | {row.get('track')} | "
                f"{row.get('first_sleeper')}-{row.get('last_sleeper')} | {score_text} |"
            )
    if summary.timings:
        lines += ["", "| step | s |", "|---|---:|"]
        lines += [f"| {k} | {v:.3g} |" for k, v in summary.timings.items()]
    lines += ["", "Timelines: `chainage` [mm], `sleeper`, `speed_kmh` [km/h], `time` [s]."]
    return "\n".join(lines)


def _hotspot_markdown(hotspot_id: int, e: Evaluation, labels: list[str]) -> str:
    return "\n".join(
        [
            f"# hotspot {hotspot_id}",
            "",
            f"- line {e.line_id}, track {e.track}",
            f"- degraded sleepers {e.first_sleeper}-{e.last_sleeper}",
            f"- period: sleepers {int(e.sleepers[0])}-{int(e.sleepers[-1])} ({len(e.sleepers)} supports), "
            f"chainage {float(np.min(e.chainage_m)):.1f}-{float(np.max(e.chainage_m)):.1f} m",
            f"- evaluations: {', '.join(labels)}",
        ]
    )


def _log_along(out: ChunkWriter, entity: str, mm: np.ndarray, sleepers: np.ndarray, values: np.ndarray,
               name: str) -> None:
    """A series on the ``chainage`` [mm] and ``sleeper`` timelines, with its legend name (static)."""
    import rerun as rr

    out.static(entity, series_name(name))
    out.temporal(
        entity,
        [rr.TimeColumn("chainage", sequence=mm), rr.TimeColumn("sleeper", sequence=sleepers)],
        [scalars_column(values)],
    )


def _log_over_time(out: ChunkWriter, entity: str, time_s: np.ndarray, values: np.ndarray, name: str) -> None:
    """A series on the ``time`` timeline [s], with its legend name (static)."""
    import rerun as rr

    out.static(entity, series_name(name))
    out.temporal(entity, [rr.TimeColumn("time", duration=time_s)], [scalars_column(values)])


def _log_tracks(out: ChunkWriter, tracks: Sequence[TrackRecord], names: RecordingNames) -> None:
    for t in tracks:
        root = f"tracks/{names.track_path(t.line_id, t.track)}"
        mm = chainage_mm(t.chainage_m)
        _log_along(out, f"{root}/stiffness", mm, t.sleeper, t.stiffness_MN_per_m, "stiffness [MN/m]")
        _log_along(out, f"{root}/baseline", mm, t.sleeper, t.baseline_MN_per_m, "baseline [MN/m]")
        _log_along(out, f"{root}/r", mm, t.sleeper, t.r, "r [-]")


def _log_hotspot(out: ChunkWriter, hid: int, evals: Sequence[Evaluation], bars: BarValues) -> None:
    """Every ``hotspots/<id>/...`` entity of one hotspot ``hid`` and its ``evals``."""
    import rerun as rr

    root = f"hotspots/{hid}"
    named = RecordingNames.hotspot_labels(evals)
    labels = [label for label, _ in named]
    out.rec.log(f"{root}/info", rr.TextDocument(_hotspot_markdown(hid, evals[0], labels),
                                                media_type="text/markdown"), static=True)  # fmt: skip
    for e, label in zip(evals, labels, strict=True):
        mm = chainage_mm(e.chainage_m)
        _log_along(out, f"{root}/energy/{label}", mm, e.sleepers, e.energy_J, f"E_i {label} [J]")
        # DD_i lies between supports i and i+1: logged at their mid chainage and at sleeper i
        mid = chainage_mm(0.5 * (e.chainage_m[:-1] + e.chainage_m[1:]))
        _log_along(out, f"{root}/dd/{label}", mid, e.sleepers[:-1], e.dd_J, f"DD_i {label} [J]")
        _log_over_time(out, f"{root}/contact_force/{label}", e.contact_force_time_s, e.contact_force_N,
                       f"F_c {label} [N]")  # fmt: skip
        _log_over_time(out, f"{root}/displacement/rail/{label}", e.history_time_s, e.rail_displacement_m,
                       f"rail {label} [m]")  # fmt: skip
        _log_over_time(out, f"{root}/displacement/sleeper/{label}", e.history_time_s, e.sleeper_displacement_m,
                       f"sleeper {label} [m]")  # fmt: skip
    by_group: dict[str, list[Evaluation]] = {}
    for e, (_, group_name) in zip(evals, named, strict=True):
        by_group.setdefault(group_name, []).append(e)
    for group, same in by_group.items():
        speeds = np.array([round(e.speed_kmh) for e in same], dtype=np.int64)
        # one rr.BarChart(E_i) per speed, as one chunk
        bar_values = ArrowBatch(bars.rows([e.energy_J for e in same]))
        out.temporal(f"{root}/energy_by_speed/{group}", [rr.TimeColumn("speed_kmh", sequence=speeds)],
                     [rr.ComponentColumn(rr.BarChart.descriptor_values(), bar_values)])
        for metric, attr in (("rms", "rms_J"), ("mdd", "mdd_J"), ("rms_dd", "rms_dd_J")):
            entity = f"{root}/indicators/{metric}/{group}"
            out.static(entity, series_name(f"{metric} {group} [J]"))
            out.temporal(entity, [rr.TimeColumn("speed_kmh", sequence=speeds)],
                         [scalars_column(np.array([getattr(e, attr) for e in same], dtype=np.float64))])


def write_rrd(
    path: str | os.PathLike[str],
    summary: RunSummary,
    tracks: Sequence[TrackRecord],
    evaluations: Sequence[Evaluation],
    hotspot_ids: Mapping[str, int],
) -> Path:
    """Write the run's Rerun recording with its default blueprint (layout in the module
    docstring); its first file, ``path`` (:func:`write_rrd_parts`: a run of more than
    :data:`RRD_PART_EVALUATIONS` evaluations continues in part files beside it)."""
    return write_rrd_parts(path, summary, tracks, evaluations, hotspot_ids)[0]


def write_rrd_parts(
    path: str | os.PathLike[str],
    summary: RunSummary,
    tracks: Sequence[TrackRecord],
    evaluations: Sequence[Evaluation],
    hotspot_ids: Mapping[str, int],
    *,
    part_evaluations: int | None = None,
) -> list[Path]:
    """Write the run's Rerun recording with its default blueprint (layout in the module
    docstring), in files of at most ``part_evaluations`` evaluations each (default
    :data:`RRD_PART_EVALUATIONS`; whole hotspots per file, so one may hold more where a single
    hotspot has more).

    ``path`` holds the run summary, the blueprint, every track and the first hotspots; the
    rest follow in ``<stem>.part-002.rrd``, ``.part-003.rrd``, ...
    (:func:`~trackdeg.io.recordings.naming.rrd_part_path`). Every file is a complete Rerun
    recording with its own footer, and all carry the same application and recording id, so
    the viewer merges the files it is given into one recording (``rerun run-1.rrd
    run-1.part-*.rrd``; ``trackdeg replay`` passes them all). Why parts: the Rerun file sink
    keeps a manifest entry per chunk in memory until it writes the footer (~94 kB per
    evaluation), so one file's writer grows with the network; a part's is freed when it is
    closed (docs/PERFORMANCE.md, "Recordings").

    ``hotspot_ids`` maps each evaluation's ``section_key`` to the store's hotspot id (the
    ``<id>`` of ``hotspots/<id>/...``). Fully offline (``RecordingStream.save``); the recording
    id is derived from ``run_key``, so a re-run of the same inputs gives the same recording id
    and the same files. Every file is written under a temporary name beside its final one; when
    all are complete the parts are renamed into place, part files of an earlier recording of
    this name that this one does not have are removed, and the first file is renamed last. If
    any fails, only the temporary files are removed: an earlier recording of this name stays as
    it was. Raises
    :class:`~trackdeg.errors.RecordingError` for evaluations the layout cannot hold
    (:func:`~trackdeg.io.recordings.records.check_evaluations`).

    Returns
    -------
    list of Path
        ``path``, then the part files in order.
    """
    import rerun as rr

    limit = RRD_PART_EVALUATIONS if part_evaluations is None else int(part_evaluations)
    if limit < 1:
        raise ValueError(f"part_evaluations must be >= 1, got {part_evaluations!r}")
    scan = scan_evaluations(evaluations, hotspot_ids)  # the checks and the small tables, in one pass
    names = RecordingNames.of_pairs([*((t.line_id, t.track) for t in tracks), *scan.pairs])
    recording_id = uuid.uuid5(uuid.NAMESPACE_URL, f"trackdeg:{summary.run_key}")
    main = Path(path)
    groups = hotspot_groups(evaluations, scan, hotspot_ids)
    pending = next(groups, None)
    bars = BarValues()
    staged: list[tuple[Path, Path]] = []  # (temporary file, final name), in part order
    try:
        part = 1
        while part == 1 or pending is not None:
            target = main if part == 1 else rrd_part_path(main, part)
            tmp = temporary_name(target)
            staged.append((tmp, target))
            rec = rr.RecordingStream(RERUN_APP_ID, recording_id=recording_id)
            blueprint = _blueprint(summary, tracks, scan, hotspot_ids, names) if part == 1 else None
            rec.save(tmp, default_blueprint=blueprint)
            rec.set_log_time_enabled(False)  # no wall-clock timeline: the file depends on its inputs only
            rec.set_log_tick_enabled(False)
            rec.send_recording_name(f"trackdeg run {summary.run_id}")
            rec.send_recording_start_time_nanos(summary.t0_ns)
            out = ChunkWriter(rec)
            if part == 1:
                rec.log("run/summary", rr.TextDocument(_summary_markdown(summary), media_type="text/markdown"),
                        static=True)
                _log_tracks(out, tracks, names)
            count = 0
            while pending is not None and (count == 0 or count + len(pending[1]) <= limit):
                _log_hotspot(out, pending[0], pending[1], bars)
                count += len(pending[1])
                pending = next(groups, None)
            out.flush()
            rec.flush()
            rec.disconnect()
            del rec, out  # the part's sink and its manifest go now
            part += 1
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    # publish: the parts, then the stale parts of an earlier recording of this name go, the
    # first file last (a reader that finds the first file finds exactly its parts)
    for tmp, target in staged[1:]:
        tmp.replace(target)
    written = [target for _, target in staged]
    for stale in set(rrd_parts_of(main)) - set(written):
        stale.unlink(missing_ok=True)
    staged[0][0].replace(main)
    return written
