"""``trackdeg db upgrade``, ``trackdeg hotspots``, ``trackdeg report`` and ``trackdeg runs``:
the hotspot store on the command line.

The database is ``--db URL``, else ``TRACKDEG_DB_URL``, else ``sqlite:///trackdeg.db``
(:func:`trackdeg.io.settings.resolve_db_url`). A bad URL or unsupported driver, an unreachable
database, a file that is no trackdeg store, or a store without schema exits with code 2 and one
message without password. The table views show ids and labels literally, control characters
escaped (:func:`trackdeg.cli.ingest.printable`); ``--json`` and ``--csv`` give the values as
stored.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from trackdeg.cli.app import app, fail
from trackdeg.cli.ingest import printable

T = TypeVar("T")

db_app = typer.Typer(help="The hotspot store's schema.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(db_app, name="db")

DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Store URL (sqlite:///file.db or postgresql+psycopg://user@host/db); "
        "default: TRACKDEG_DB_URL, else sqlite:///trackdeg.db.",
        show_default=False,
    ),
]
RunOption = Annotated[
    str | None,
    typer.Option("--run", help="Run id or run key prefix; default: the latest complete run."),
]

#: Columns of the ``trackdeg hotspots`` table view (``--json``/``--csv`` give all columns).
TABLE_COLUMNS = (
    "rank",
    "line_id",
    "track",
    "chainage_m",
    "first_sleeper",
    "last_sleeper",
    "n_degraded",
    "min_r",
    "worst_traffic",
    "mdd_J",
    "score_J_per_year",
    "trend",
)


def _store_call(func: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``func(*args, **kwargs)``, with the store's errors turned into exit code 2."""
    from trackdeg.errors import StoreError

    try:
        return func(*args, **kwargs)
    except StoreError as err:
        raise fail(str(err)) from None


def jsonable(value: Any) -> Any:
    """``value`` as a JSON value (NaN and missing become null, datetimes ISO 8601)."""
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):  # numpy scalars
        return jsonable(value.item())
    if value is None or isinstance(value, str | int | float | bool):
        return value
    try:
        import pandas as pd

        if pd.isna(value):
            return None
    except (TypeError, ValueError):
        pass
    return str(value)


def table_text(frame: Any) -> str:
    """``frame`` as the console table: text cells through :func:`printable` (one line per row)."""
    import pandas as pd

    shown = frame.copy()
    for column in shown.columns:
        if not (pd.api.types.is_object_dtype(shown[column]) or pd.api.types.is_string_dtype(shown[column])):
            continue
        shown[column] = shown[column].map(lambda v: printable(v) if isinstance(v, str) else v)
    return str(shown.to_string(index=False))


def records_json(frame: Any) -> str:
    records = [{k: jsonable(v) for k, v in row.items()} for row in frame.to_dict(orient="records")]
    return json.dumps(records, indent=2)


@db_app.command("upgrade")
def db_upgrade(db: DbOption = None) -> None:
    """Create or upgrade the store's schema to this version's newest revision."""
    from trackdeg.io.settings import mask_url, resolve_db_url
    from trackdeg.store.migrate import upgrade

    url = resolve_db_url(db)
    revision = _store_call(upgrade, url)
    typer.echo(f"{mask_url(url)}: schema at revision {revision}")


@app.command("hotspots")
def hotspots_command(
    db: DbOption = None,
    run: RunOption = None,
    top: Annotated[int | None, typer.Option("--top", min=1, help="Only the N highest ranked.")] = None,
    line: Annotated[str | None, typer.Option("--line", help="Only this line id.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON records.")] = False,
    as_csv: Annotated[bool, typer.Option("--csv", help="Print CSV.")] = False,
    network: Annotated[
        bool,
        typer.Option("--network", help="The network as it stands: every track from its latest run, ranked together."),
    ] = False,
) -> None:
    """The ranked hotspots of a run (by yearly differential dissipation, J/yr)."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store.read import hotspots, network_hotspots

    if as_json and as_csv:
        raise fail("--json and --csv exclude each other; choose one (or neither for a table)")
    if network and run is not None:
        raise fail("--network and --run exclude each other (--network spans the latest run of every track)")
    if network:
        frame = _store_call(network_hotspots, resolve_db_url(db), top=top, line=line)
    else:
        frame = _store_call(hotspots, resolve_db_url(db), run=run, top=top, line=line)
    # the view's columns, then the trend against the previous campaign (table, JSON and CSV)
    frame = _with_trend(frame, resolve_db_url(db))
    if as_json:
        typer.echo(records_json(frame))
    elif as_csv:
        typer.echo(frame.to_csv(index=False), nl=False)
    elif frame.empty:
        typer.echo("no hotspots (the store holds no complete run, or none on that line)", err=True)
    else:
        run_ids = sorted(set(frame["run_id"]))
        typer.echo(f"run(s) {', '.join(str(r) for r in run_ids)}: {len(frame)} hotspot(s)")
        columns = (["network_rank", "run_id"] if network else []) + list(TABLE_COLUMNS)
        shown = frame[columns].assign(trend=[t if isinstance(t, str) else "-" for t in frame["trend"]])
        typer.echo(table_text(shown))  # trend "-": the track's first campaign


def _with_trend(frame: Any, url: str) -> Any:
    """``frame`` (rows of ``hotspot_ranking``) plus ``trend``: against the previous campaign of
    each hotspot's track (``new``, ``worse``, ``better``, ``unchanged``; empty where the track
    has no earlier run), :func:`trackdeg.store.campaigns.ranked_with_trend`."""
    from trackdeg.io.settings import get_settings
    from trackdeg.store.campaigns import hotspots_with_trend

    trend: dict[int, Any] = {}
    band = get_settings().unchanged_band
    for run_id in sorted(set(frame["run_id"])) if len(frame) else []:
        ranked = _store_call(hotspots_with_trend, url, run=int(run_id), band=band)
        trend.update(zip(ranked["hotspot_id"].astype(int), ranked["trend"], strict=True))
    return frame.assign(trend=[trend.get(int(i)) for i in frame["hotspot_id"]])


@app.command("report")
def report_command(
    db: DbOption = None,
    run: RunOption = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder; default: TRACKDEG_OUT_DIR, else out."),
    ] = None,
    html: Annotated[bool, typer.Option("--html", help="Also write report.html: one self-contained page "
                                       "(work list, charts, map, changes since the previous campaign).")] = False,
    geometry: Annotated[Path | None, typer.Option("--geometry", help="GeoJSON LineStrings per line and track "
                                                  "(the HTML map where the profile had no coordinates).",
                                                  show_default=False)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the files written as JSON.")] = False,
    urgent: Annotated[float | None, typer.Option("--urgent", help="Score from which a hotspot is urgent "
                                                 "[J/yr] (the HTML work list); default "
                                                 "TRACKDEG_URGENT_J_PER_YEAR, else 2e6.",
                                                 show_default=False)] = None,
    plan: Annotated[float | None, typer.Option("--plan", help="Score from which a hotspot is planned [J/yr]; "
                                               "default TRACKDEG_PLAN_J_PER_YEAR, else 1e6.",
                                               show_default=False)] = None,
) -> None:
    """Per line and track: CSV summary and one PNG chart (stiffness and dissipation); with
    --html one self-contained report.html (its work list banded as ``trackdeg worklist``)."""
    from trackdeg.errors import InputError, ParameterError
    from trackdeg.io.settings import get_settings, resolve_db_url
    from trackdeg.network.campaigns import PriorityThresholds
    from trackdeg.store.report import write_report

    settings = get_settings()
    out_dir = out if out is not None else settings.out_dir
    try:
        lines = None
        if geometry is not None:
            from trackdeg.io.geometry import read_geometry

            lines = read_geometry(geometry)
        thresholds = PriorityThresholds(urgent if urgent is not None else settings.urgent_j_per_year,
                                        plan if plan is not None else settings.plan_j_per_year)
        written = _store_call(write_report, resolve_db_url(db), run=run, out_dir=out_dir, html=html,
                              geometry=lines, band=settings.unchanged_band, thresholds=thresholds)
    except (InputError, ParameterError) as err:
        raise fail(str(err)) from None
    except OSError as err:
        raise fail(f"cannot write the report into {printable(out_dir)}: {err.strerror or err}") from None
    if as_json:
        typer.echo(json.dumps({"files": [str(p) for p in written]}, indent=2))
        return
    for path in written:
        typer.echo(printable(path))


@app.command("runs")
def runs_command(
    db: DbOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON records.")] = False,
) -> None:
    """The complete runs in the store, newest first, with their timings."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store.read import runs

    frame = _store_call(runs, resolve_db_url(db))
    if as_json:
        typer.echo(records_json(frame))
        return
    if frame.empty:
        typer.echo("no runs in the store", err=True)
        return
    shown = frame.assign(run_key=frame["run_key"].str.slice(0, 12))
    columns = ["run_id", "run_key", "status", "label", "solver_version", "written_at"]
    columns += ["duration_s", "write_s", "n_tracks", "n_hotspots", "n_evaluations"]
    typer.echo(table_text(shown[columns]))
