"""``report.html``: one self-contained page per run (``trackdeg report --html``).

Everything is inside the file: the charts as base64 PNG, the map as inline SVG, the table
sorting as a few lines of inline JavaScript; no font, script or image is fetched when it is
viewed (no network, no CDN). Sections:

1. the run: id, key, label, measurement date, when written, solver, the input files with their
   SHA-256, the detection settings and the parameters;
2. the work list (:func:`trackdeg.store.campaigns.worklist`): every physical hotspot with its
   priority band and trend, sortable by any column (click the header);
3. changes since the previous campaign (:func:`trackdeg.store.campaigns.changes_since_previous`);
4. per-line summaries (:func:`trackdeg.store.report.line_table`);
5. a map (SVG, equirectangular about the mean latitude) where the profile gave coordinates or a
   geometry file places the hotspots: tracks grey, hotspots coloured by priority band;
6. the per-track charts.

Every text from the store (line ids, labels, file names) is HTML-escaped.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy.engine import URL

from trackdeg.io.geometry import LineGeometry
from trackdeg.network.campaigns import DEFAULT_UNCHANGED_BAND, PriorityThresholds
from trackdeg.store.campaigns import changes_since_previous, worklist
from trackdeg.store.worklist import stored_coordinates

#: Colour of each priority band (map and table).
BAND_COLOURS = {"urgent": "#c0392b", "plan": "#e67e22", "monitor": "#2980b9"}
#: Size of the SVG map [px].
MAP_WIDTH, MAP_HEIGHT = 900, 520

SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var up = th.getAttribute('data-order') !== 'asc';
      table.querySelectorAll('th').forEach(function (h) { h.removeAttribute('data-order'); });
      th.setAttribute('data-order', up ? 'asc' : 'desc');
      rows.sort(function (a, b) {
        var x = a.cells[col].getAttribute('data-v'), y = b.cells[col].getAttribute('data-v');
        var nx = parseFloat(x), ny = parseFloat(y);
        var c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : String(x).localeCompare(String(y));
        return up ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
document.body.setAttribute('data-ready', 'yes');
"""

CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #eee; cursor: pointer; } td.t, th.t { text-align: left; }
.band { color: #fff; padding: 0 4px; border-radius: 3px; }
dl { display: grid; grid-template-columns: max-content auto; gap: 2px 12px; font-size: 0.9em; }
dt { font-weight: bold; } img { max-width: 100%; border: 1px solid #ddd; }
"""


def html_inputs(url: str | URL | None, run_id: int, *, geometry: LineGeometry | None = None,
                band: float = DEFAULT_UNCHANGED_BAND, thresholds: PriorityThresholds | None = None) -> dict[str, Any]:
    """What the page needs beyond :func:`trackdeg.store.read.report_data`: the work list, the
    changes since the previous campaign and each hotspot's map positions (None: none)."""
    frame = worklist(url, run_id, thresholds, band)
    changes = changes_since_previous(url, run_id, band)
    positions: list[list[tuple[float, float]] | None] = []
    stored = stored_coordinates(url, [int(i) for i in frame["hotspot_id"]]) if geometry is None else {}
    for row in frame.itertuples():
        if geometry is not None:
            end = row.chainage_end_m if pd.notna(row.chainage_end_m) else row.chainage_start_m
            positions.append(geometry.locate(str(row.line_id), str(row.track), float(row.chainage_start_m),
                                             float(end)))
        else:
            points = stored.get(int(row.hotspot_id))
            positions.append([(float(p[0]), float(p[1])) for p in points] if points else None)
    lines = []
    if geometry is not None:
        lines = [list(s.positions) for group in geometry.stretches.values() for s in group]
    return {"worklist": frame, "changes": changes, "positions": positions, "geometry_lines": lines,
            "band": band}


def _e(value: Any) -> str:
    return html.escape("" if value is None else str(value), quote=True)


def _num(value: Any, fmt: str) -> tuple[str, str]:
    """``(shown, sort value)`` of a number (``''`` for a missing one)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)) or pd.isna(value):
        return "", ""
    return format(float(value), fmt), repr(float(value))


def _table(headers: list[tuple[str, bool]], rows: list[list[tuple[str, str]]], css_id: str) -> str:
    """A sortable table: ``headers`` (label, is_text), ``rows`` of ``(shown html, sort value)``."""
    head = "".join(f'<th class="{"t" if t else ""}">{_e(h)}</th>' for h, t in headers)
    body = []
    for row in rows:
        cells = "".join(f'<td class="{"t" if headers[i][1] else ""}" data-v="{_e(v)}">{shown}</td>'
                        for i, (shown, v) in enumerate(row))
        body.append(f"<tr>{cells}</tr>")
    return (f'<table class="sortable" id="{css_id}"><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table>')


def _worklist_table(frame: pd.DataFrame) -> str:
    headers = [("rank", False), ("priority", True), ("line", True), ("track", True), ("sleepers", True),
               ("chainage start [m]", False), ("chainage end [m]", False), ("length [m]", False),
               ("min r [-]", False), ("worst traffic", True), ("worst direction", True), ("directions", False),
               ("score [J/yr]", False), ("trend", True), ("previous score [J/yr]", False)]
    rows = []
    for r in frame.itertuples():
        colour = BAND_COLOURS.get(str(r.priority), "#777")
        rows.append([
            (str(int(r.rank)), str(int(r.rank))),
            (f'<span class="band" style="background:{colour}">{_e(r.priority)}</span>',
             str(list(BAND_COLOURS).index(r.priority)) if r.priority in BAND_COLOURS else "9"),
            (_e(r.line_id), str(r.line_id)), (_e(r.track), str(r.track)),
            (f"{int(r.first_sleeper)}–{int(r.last_sleeper)}", f"{int(r.first_sleeper):012d}"),
            _num(r.chainage_start_m, ".1f"), _num(r.chainage_end_m, ".1f"), _num(r.length_m, ".2f"),
            _num(r.min_r, ".3f"), (_e(r.worst_traffic), str(r.worst_traffic)),
            (_e(r.worst_direction), str(r.worst_direction)), _num(r.direction_count, ".0f"),
            _num(r.score_J_per_year, ".4g"), (_e(r.trend or "–"), str(r.trend or "")),
            _num(r.previous_score_J_per_year, ".4g"),
        ])
    return _table(headers, rows, "worklist")


def _changes_table(changes: list[tuple[int, Any]]) -> str:
    if not changes:
        return "<p>No earlier campaign holds the tracks of this run.</p>"
    headers = [("previous run", False), ("line", True), ("track", True), ("sleepers", True), ("status", True),
               ("score before [J/yr]", False), ("score now [J/yr]", False)]
    rows = []
    for prev, c in changes:
        rows.append([(str(prev), str(prev)), (_e(c.line_id), c.line_id), (_e(c.track), c.track),
                     (f"{c.first_sleeper}–{c.last_sleeper}", f"{c.first_sleeper:012d}"), (_e(c.status), c.status),
                     _num(c.score_a_J_per_year, ".4g"), _num(c.score_b_J_per_year, ".4g")])
    counts = {s: sum(1 for _, c in changes if c.status == s) for s in ("new", "worse", "better", "unchanged", "gone")}
    summary = ", ".join(f"{n} {s}" for s, n in counts.items())
    return f"<p>{_e(summary)}</p>" + _table(headers, rows, "changes")


def _lines_table(lines: pd.DataFrame) -> str:
    headers = [("line", True), ("tracks", False), ("length [m]", False), ("hotspots", False),
               ("worst score [J/yr]", False), ("share degraded [-]", False), ("mean stiffness [MN/m]", False),
               ("CoV [-]", False)]
    rows = [[(_e(r.line_id), str(r.line_id)), _num(r.n_tracks, ".0f"), _num(r.length_m, ".0f"),
             _num(r.n_hotspots, ".0f"), _num(r.worst_score_J_per_year, ".4g"), _num(r.share_degraded, ".4f"),
             _num(r.stiffness_mean_MN_per_m, ".1f"), _num(r.stiffness_cov, ".3f")] for r in lines.itertuples()]
    return _table(headers, rows, "lines")


def svg_map(track_lines: list[list[tuple[float, float]]], hotspots: list[tuple[list[tuple[float, float]], str, str]],
            width: int = MAP_WIDTH, height: int = MAP_HEIGHT) -> str:
    """An inline SVG map: ``track_lines`` grey, each hotspot ``(positions, band, title)`` a
    coloured polyline and circle; equirectangular about the mean latitude, north up."""
    every = [p for line in track_lines for p in line] + [p for pts, _, _ in hotspots for p in pts]
    if not every:
        return ""
    lat0 = math.radians(sum(p[1] for p in every) / len(every))
    xs = [p[0] * math.cos(lat0) for p in every]
    ys = [p[1] for p in every]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    pad = 20
    scale = min((width - 2 * pad) / max(x1 - x0, 1e-9), (height - 2 * pad) / max(y1 - y0, 1e-9))

    def xy(p: tuple[float, float]) -> str:
        return f"{pad + (p[0] * math.cos(lat0) - x0) * scale:.1f},{height - pad - (p[1] - y0) * scale:.1f}"

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'viewBox="0 0 {width} {height}" role="img" aria-label="map of the hotspots">',
             f'<rect width="{width}" height="{height}" fill="#fafafa" stroke="#ccc"/>']
    for line in track_lines:
        if len(line) > 1:
            parts.append(f'<polyline fill="none" stroke="#999" stroke-width="2" points="{" ".join(map(xy, line))}"/>')
    for pts, band, title in hotspots:
        colour = BAND_COLOURS.get(band, "#555")
        if len(pts) > 1:
            parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="5" points="{" ".join(map(xy, pts))}">'
                         f"<title>{_e(title)}</title></polyline>")
        cx, cy = xy(pts[len(pts) // 2]).split(",")
        parts.append(f'<circle cx="{cx}" cy="{cy}" r="5" fill="{colour}" stroke="#fff"><title>{_e(title)}</title>'
                     "</circle>")
    legend_y = 16
    for band, colour in BAND_COLOURS.items():
        parts.append(f'<circle cx="{width - 90}" cy="{legend_y}" r="5" fill="{colour}"/>'
                     f'<text x="{width - 80}" y="{legend_y + 4}" font-size="12">{band}</text>')
        legend_y += 16
    parts.append("</svg>")
    return "".join(parts)


def _map_section(data: dict[str, Any]) -> str:
    extra = data["html"]
    frame: pd.DataFrame = extra["worklist"]
    hotspots = []
    for row, pts in zip(frame.itertuples(), extra["positions"], strict=True):
        if pts:
            title = (f"#{int(row.rank)} {row.line_id}/{row.track} sleepers {int(row.first_sleeper)}-"
                     f"{int(row.last_sleeper)}: {float(row.score_J_per_year):.4g} J/yr ({row.priority})")
            hotspots.append((pts, str(row.priority), title))
    lines = [[(float(p[0]), float(p[1])) for p in t["profile_coordinates"]] for t in data["tracks"]
             if t.get("profile_coordinates")] + extra["geometry_lines"]
    svg = svg_map(lines, hotspots)
    if not svg:
        return ("<p>No coordinates: add longitude_deg/latitude_deg to the profile, or pass "
                "<code>--geometry FILE</code>, for a map.</p>")
    missing = len(frame) - len(hotspots)
    note = f"<p>{missing} hotspot(s) without coordinates are not drawn.</p>" if missing else ""
    return svg + note


def render_html(data: dict[str, Any], per_track: pd.DataFrame, folder: Path) -> str:
    """The page (module docstring) of :func:`trackdeg.store.read.report_data` output with
    ``data["info"]`` (:func:`trackdeg.store.campaigns.run_info`) and ``data["html"]``
    (:func:`html_inputs`); the charts are read from ``folder`` and embedded."""
    from trackdeg.store.report import chart_names, line_table

    info, extra = data["info"], data["html"]
    frame: pd.DataFrame = extra["worklist"]
    files = info.get("input_files") or {n: {"name": None, "sha256": h} for n, h in info["input_hashes"].items()}
    facts = [("run", f"{info['id']} (key {info['run_key'][:12]})"), ("label", info.get("label") or "–"),
             ("measured on", info["measured_on"].isoformat() if info.get("measured_on") else "not given"),
             ("written at", info.get("written_at")), ("solver version", info.get("solver_version"))]
    for name, f in files.items():
        facts.append((f"{name} file", f"{f.get('name') or '?'} (SHA-256 {f.get('sha256')})"))
    detection = info.get("detection") or {}
    facts.append(("detection", ", ".join(f"{k} = {v}" for k, v in detection.items()) or "–"))
    facts.append(("parameters", ", ".join(f"{k} = {v}" for k, v in (info.get("parameters") or {}).items())))
    facts.append(("unchanged band", f"±{extra['band']:.0%} of the previous score"))
    dl = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in facts)
    counts = {b: int((frame["priority"] == b).sum()) for b in BAND_COLOURS} if len(frame) else {}
    top = frame.iloc[0] if len(frame) else None
    headline = (f"<p id='top'>Top hotspot: line {_e(top['line_id'])}, track {_e(top['track'])}, sleepers "
                f"{int(top['first_sleeper'])}–{int(top['last_sleeper'])}, {float(top['score_J_per_year']):.4g} J/yr "
                f"({_e(top['priority'])}). {', '.join(f'{n} {b}' for b, n in counts.items())}.</p>"
                if top is not None else "<p>No hotspots in this run.</p>")
    charts = []
    names = chart_names((t["line_id"], t["track"]) for t in data["tracks"])
    for t in data["tracks"]:
        png = folder / names[(t["line_id"], t["track"])]
        if png.is_file():
            b64 = base64.b64encode(png.read_bytes()).decode("ascii")
            charts.append(f"<h3>line {_e(t['line_id'])}, track {_e(t['track'])}</h3>"
                          f'<img alt="chart of line {_e(t["line_id"])} track {_e(t["track"])}" '
                          f'src="data:image/png;base64,{b64}">')
    return "".join([
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>trackdeg report, run {info['id']}</title><style>{CSS}</style></head><body>",
        f"<h1>Track support degradation: run {info['id']}</h1>", headline,
        f"<h2>Inputs and settings</h2><dl>{dl}</dl>",
        f"<h2>Work list ({len(frame)} hotspots)</h2>", _worklist_table(frame),
        "<h2>Changes since the previous campaign</h2>", _changes_table(extra["changes"]),
        "<h2>Lines</h2>", _lines_table(line_table(per_track)),
        "<h2>Map</h2>", _map_section(data),
        "<h2>Tracks</h2>", "".join(charts),
        f"<script>{SORT_JS}</script></body></html>",
    ])
