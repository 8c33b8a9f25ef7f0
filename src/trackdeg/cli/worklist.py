"""``trackdeg worklist``, ``trackdeg compare`` and ``trackdeg history``: from the ranking to
action, and what changed since the last campaign.

- ``worklist``: the physical hotspots of a run in rank order with where they are (line, track,
  sleepers, chainage, length), how bad (min r, worst traffic and direction, score), a priority
  band (``urgent`` / ``plan`` / ``monitor``, thresholds from ``--urgent`` / ``--plan`` or
  ``TRACKDEG_URGENT_J_PER_YEAR`` / ``TRACKDEG_PLAN_J_PER_YEAR``) and the trend against the
  previous campaign; CSV, JSON or GeoJSON, on stdout or written atomically to ``--out``.
- ``compare RUN_A RUN_B``: every hotspot of the two runs matched by line, track and overlapping
  sleepers, ``new`` / ``worse`` / ``better`` / ``unchanged`` / ``gone``.
- ``history``: the ``hotspot_history`` view.

Bad input (an unknown run, a bad geometry file, no coordinates for GeoJSON, a bad threshold)
exits with code 2 and one message; nothing is written.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from trackdeg.cli.app import app, fail
from trackdeg.cli.ingest import printable
from trackdeg.cli.store import DbOption, RunOption, records_json, table_text

BandOption = Annotated[
    float | None,
    typer.Option("--band", min=0.0, help="Relative score change within which a hotspot is unchanged [-]; "
                 "default TRACKDEG_UNCHANGED_BAND, else 0.10.", show_default=False),
]


def _band(band: float | None) -> float:
    from trackdeg.io.settings import get_settings

    return float(band) if band is not None else float(get_settings().unchanged_band)


@app.command("worklist")
def worklist_command(
    db: DbOption = None,
    run: RunOption = None,
    fmt: Annotated[str, typer.Option("--format", help="csv | json | geojson.")] = "csv",
    out: Annotated[Path | None, typer.Option("--out", help="Write to this file (atomically) instead of stdout.",
                                             show_default=False)] = None,
    urgent: Annotated[float | None, typer.Option("--urgent", help="Score from which a hotspot is urgent "
                                                 "[J/yr]; default TRACKDEG_URGENT_J_PER_YEAR, else 2e6.",
                                                 show_default=False)] = None,
    plan: Annotated[float | None, typer.Option("--plan", help="Score from which a hotspot is planned [J/yr]; "
                                               "default TRACKDEG_PLAN_J_PER_YEAR, else 1e6.",
                                               show_default=False)] = None,
    band: BandOption = None,
    geometry: Annotated[Path | None, typer.Option("--geometry", help="GeoJSON LineStrings per line and track, "
                                                  "measured in chainage (geojson format; docs/WORKLIST.md).",
                                                  show_default=False)] = None,
) -> None:
    """The work list of a run: physical hotspots in rank order, priority band and trend."""
    from trackdeg.errors import InputError, MissingCoordinatesError, ParameterError, StoreError
    from trackdeg.io.geometry import read_geometry
    from trackdeg.io.recordings.files import write_file_atomically
    from trackdeg.io.settings import get_settings, resolve_db_url
    from trackdeg.network.campaigns import PriorityThresholds
    from trackdeg.store import worklist as files
    from trackdeg.store.campaigns import worklist

    if fmt not in files.FORMATS:
        raise fail(f"--format {printable(fmt)}: valid are {', '.join(files.FORMATS)}")
    if geometry is not None and fmt != "geojson":
        raise fail("--geometry places hotspots on a map: it goes with --format geojson")
    settings = get_settings()
    url = resolve_db_url(db)
    try:
        thresholds = PriorityThresholds(urgent if urgent is not None else settings.urgent_j_per_year,
                                        plan if plan is not None else settings.plan_j_per_year)
        lines = read_geometry(geometry) if geometry is not None else None
        frame = worklist(url, run, thresholds, _band(band))
        if fmt == "csv":
            text = files.to_csv(frame)
        elif fmt == "json":
            text = files.to_json(frame)
        else:
            stored = files.stored_coordinates(url, [int(i) for i in frame["hotspot_id"]]) if lines is None else {}
            text = files.to_geojson(frame, files.hotspot_positions(frame, stored, lines))
    except (StoreError, InputError, MissingCoordinatesError, ParameterError) as err:
        raise fail(str(err)) from None
    if out is None:
        typer.echo(text, nl=False)
        return
    if not out.parent.is_dir():
        raise fail(f"cannot write {printable(out)}: its folder {printable(out.parent)} does not exist")
    try:
        write_file_atomically(out, text.encode("utf-8"))
    except OSError as err:
        raise fail(f"cannot write {printable(out)}: {err.strerror or err}") from None
    typer.echo(f"{printable(out)}: {len(frame)} hotspot(s)", err=True)


@app.command("compare")
def compare_command(
    run_a: Annotated[str, typer.Argument(help="The earlier run (id or run key prefix).")],
    run_b: Annotated[str, typer.Argument(help="The later run (id or run key prefix).")],
    db: DbOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON records.")] = False,
    band: BandOption = None,
) -> None:
    """What changed from RUN_A to RUN_B: each physical hotspot new, worse, better, unchanged or gone."""
    import pandas as pd

    from trackdeg.errors import ParameterError, StoreError
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store.campaigns import COMPARE_KEYS, change_records, compare_runs

    width = _band(band)
    try:
        a, b, changes = compare_runs(resolve_db_url(db), run_a, run_b, width)
    except (StoreError, ParameterError) as err:
        raise fail(str(err)) from None
    records = change_records(changes)
    if as_json:
        typer.echo(json.dumps(records, indent=2))
        return
    counts = {s: sum(1 for r in records if r["status"] == s) for s in ("new", "worse", "better", "unchanged", "gone")}
    typer.echo(f"run {a} -> run {b} (unchanged within {width:.0%}): "
               + ", ".join(f"{n} {s}" for s, n in counts.items()))
    if records:
        typer.echo(table_text(pd.DataFrame(records, columns=list(COMPARE_KEYS))))


@app.command("history")
def history_command(
    db: DbOption = None,
    line: Annotated[str | None, typer.Option("--line", help="Only this line id.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON records.")] = False,
) -> None:
    """Per hotspot as it stands, its score in every campaign of its track (view hotspot_history)."""
    from trackdeg.errors import StoreError
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store.campaigns import history

    try:
        frame = history(resolve_db_url(db), line=line)
    except StoreError as err:
        raise fail(str(err)) from None
    if as_json:
        typer.echo(records_json(frame))
    elif frame.empty:
        typer.echo("no history (the store holds no complete run, or none on that line)", err=True)
    else:
        typer.echo(table_text(frame))
