"""``trackdeg db upgrade``, ``trackdeg hotspots``, ``trackdeg report`` and ``trackdeg runs``:
the hotspot store on the command line.

The database is ``--db URL``, else ``TRACKDEG_DB_URL``, else ``sqlite:///trackdeg.db``
(:func:`trackdeg.io.settings.resolve_db_url`). A bad URL, an unreachable database or a store
without schema exits with code 2 and one message without password.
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

T = TypeVar("T")

db_app = typer.Typer(help="The hotspot store's schema.", no_args_is_help=True)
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
)


def _store_call(func: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``func(*args, **kwargs)``, with the store's errors turned into exit code 2."""
    from trackdeg.errors import StoreError

    try:
        return func(*args, **kwargs)
    except StoreError as err:
        raise fail(str(err)) from None


def _jsonable(value: Any) -> Any:
    """``value`` as a JSON value (NaN and missing become null, datetimes ISO 8601)."""
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):  # numpy scalars
        return _jsonable(value.item())
    if value is None or isinstance(value, str | int | float | bool):
        return value
    try:
        import pandas as pd

        if pd.isna(value):
            return None
    except (TypeError, ValueError):
        pass
    return str(value)


def _records_json(frame: Any) -> str:
    records = [{k: _jsonable(v) for k, v in row.items()} for row in frame.to_dict(orient="records")]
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
    if as_json:
        typer.echo(_records_json(frame))
    elif as_csv:
        typer.echo(frame.to_csv(index=False), nl=False)
    elif frame.empty:
        typer.echo("no hotspots (the store holds no complete run, or none on that line)", err=True)
    else:
        run_ids = sorted(set(frame["run_id"]))
        typer.echo(f"run(s) {', '.join(str(r) for r in run_ids)}: {len(frame)} hotspot(s)")
        columns = (["network_rank", "run_id"] if network else []) + list(TABLE_COLUMNS)
        typer.echo(frame[columns].to_string(index=False))


@app.command("report")
def report_command(
    db: DbOption = None,
    run: RunOption = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder; default: TRACKDEG_OUT_DIR, else out."),
    ] = None,
) -> None:
    """Per line and track: CSV summary and one PNG chart (stiffness and dissipation)."""
    from trackdeg.io.settings import get_settings, resolve_db_url
    from trackdeg.store.report import write_report

    out_dir = out if out is not None else get_settings().out_dir
    try:
        written = _store_call(write_report, resolve_db_url(db), run=run, out_dir=out_dir)
    except OSError as err:
        raise fail(f"cannot write the report into {out_dir}: {err.strerror or err}") from None
    for path in written:
        typer.echo(str(path))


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
        typer.echo(_records_json(frame))
        return
    if frame.empty:
        typer.echo("no runs in the store", err=True)
        return
    shown = frame.assign(run_key=frame["run_key"].str.slice(0, 12))
    columns = ["run_id", "run_key", "status", "label", "solver_version", "written_at"]
    columns += ["duration_s", "write_s", "n_tracks", "n_hotspots", "n_evaluations"]
    typer.echo(shown[columns].to_string(index=False))
