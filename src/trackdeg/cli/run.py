"""``trackdeg run``: rank a network's hotspots (the ``rank-network`` Prefect flow) from the
command line, with a progress bar, the top-10 table and the recordings' paths.

Prefect runs with a temporary local server unless ``PREFECT_API_URL`` names one;
``PREFECT_HOME`` defaults to ``.prefect/`` under the working directory (its task cache lets a
re-run after a crash reuse every finished solve) and telemetry is off. Both are set before
Prefect is imported (:func:`configure_prefect_environment`).

Bad input files exit with code 2 listing every problem; the store and the output folder are
then exactly as they were.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from trackdeg.cli.app import app, fail

#: Seconds to let a temporary Prefect server record the last task-run events before it stops
#: (stopping it at once logged "Error flushing events" tracebacks from its recorder).
EPHEMERAL_DRAIN_S = 2.0

#: How long to wait for the temporary Prefect server to start [s]. Prefect's default, 20 s, is
#: too short here: a first start with an empty PREFECT_HOME took 15-17 s on an idle 2-core
#: machine and timed out on a busy one.
EPHEMERAL_STARTUP_TIMEOUT_S = 120

#: Rows of the console table.
TOP_ROWS = 10


def configure_prefect_environment(workdir: str | Path | None = None) -> None:
    """Defaults for running Prefect from the CLI: ``PREFECT_HOME`` under ``workdir``
    (default: the working directory) ``/.prefect`` unless set, telemetry and analytics off,
    :data:`EPHEMERAL_STARTUP_TIMEOUT_S` for the temporary server. Call before importing ``prefect``."""
    home = Path(workdir) if workdir is not None else Path.cwd()
    os.environ.setdefault("PREFECT_HOME", str(home / ".prefect"))
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", str(EPHEMERAL_STARTUP_TIMEOUT_S))


def _progress() -> Any:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class RateColumn(ProgressColumn):
        """Solves per second."""

        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            return Text("  -  /s" if speed is None else f"{speed:5.1f}/s")

    return Progress(TextColumn("solving"), BarColumn(), MofNCompleteColumn(), RateColumn(),
                    TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), transient=False)


def run_network(profile: Path, operations: Path, *, db: str | None = None, out: Path | None = None,
                dask: str | None = None, jobs: int | None = None, use_prefect: bool = True,
                label: str | None = None, show_progress: bool = True, batch_size: int | None = None) -> Any:
    """Run the ranking (the Prefect flow, or :func:`trackdeg.pipeline.orchestrator.evaluate_network`
    with ``use_prefect=False``) with a progress bar; returns the
    :class:`~trackdeg.pipeline.results.NetworkResult`. Raises :class:`~trackdeg.errors.InputError`
    for bad files."""
    from trackdeg.io.settings import get_settings, resolve_db_url

    settings = get_settings()
    db_url = resolve_db_url(db)
    out_dir = out if out is not None else settings.out_dir
    dask = dask or settings.dask_address
    progress = _progress() if show_progress else None
    bar: dict[str, Any] = {}

    def on_total(n: int) -> None:
        if progress is not None:
            bar["id"] = progress.add_task("solve", total=n)

    def on_done(k: int) -> None:
        if progress is not None and "id" in bar:
            progress.advance(bar["id"], k)

    if progress is not None:
        progress.start()
    try:
        if not use_prefect:
            from trackdeg.pipeline.orchestrator import evaluate_network

            return evaluate_network(profile, operations, db_url, out_dir, jobs=jobs or 2, dask_address=dask,
                                    progress=on_done, on_total=on_total, label=label)
        configure_prefect_environment()
        from trackdeg.orchestration import flow as flows
        flow = flows.rank_network
        if jobs is not None:
            from prefect.task_runners import ThreadPoolTaskRunner

            flow = flow.with_options(task_runner=ThreadPoolTaskRunner(max_workers=jobs))
        flows.set_progress(on_total, on_done)
        try:
            return flow(str(profile), str(operations), db_url=db_url, out_dir=str(out_dir), dask_address=dask,
                        label=label, batch_size=batch_size)
        finally:
            flows.set_progress(None, None)
            from prefect.settings import PREFECT_API_URL

            if PREFECT_API_URL.value() is None:
                time.sleep(EPHEMERAL_DRAIN_S)
    finally:
        if progress is not None:
            progress.stop()


def print_result(result: Any) -> None:
    """The top hotspots as a table, then the run id and the recordings' paths."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console()
    if not console.is_terminal:
        console = Console(width=160)  # a pipe or file: do not squeeze the table to 80 columns
    table = Table(title=f"Top {min(TOP_ROWS, len(result.ranking))} hotspots, run {result.run_id}"
                  f"{'' if result.created else ' (already in the store)'}")
    for name, justify in (("rank", "right"), ("line", "left"), ("track", "left"), ("dir", "left"),
                          ("chainage [m]", "right"), ("sleepers", "left"), ("min r", "right"),
                          ("worst traffic", "left"), ("MDD [J]", "right"), ("score [J/yr]", "right")):
        table.add_column(escape(name), justify=justify)  # type: ignore[arg-type]
    for r in result.ranking[:TOP_ROWS]:
        table.add_row(str(r["rank"]), r["line_id"], r["track"], r["direction"], f"{r['chainage_m']:.1f}",
                      f"{r['first_sleeper']}-{r['last_sleeper']}", f"{r['min_r']:.3f}", r["worst_traffic"],
                      f"{r['worst_mdd_J']:.3f}", f"{r['score_J_per_year']:.4g}")
    if result.ranking:
        console.print(table)
    else:
        console.print(f"run {result.run_id}: no hotspots (no support below the degradation threshold)")
    t = result.timings
    rate = result.n_evaluations / t["solve_s"] if t.get("solve_s") else float("nan")
    console.print(f"{result.n_sections} section(s), {result.n_evaluations} evaluation(s), {rate:.1f} per s; "
                  + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))
    if result.recordings is not None:
        typer.echo(f"mcap: {result.recordings.mcap}")
        typer.echo(f"rrd:  {result.recordings.rrd}")


@app.command("run")
def run_command(
    profile: Annotated[Path, typer.Argument(help="Profile file (CSV or Parquet), docs/INPUT.md.")],
    operations: Annotated[Path, typer.Argument(help="Operations file (CSV), docs/INPUT.md.")],
    db: Annotated[str | None, typer.Option("--db", help="Store URL; default TRACKDEG_DB_URL, else "
                                           "sqlite:///trackdeg.db.", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Folder for the recordings; default "
                                             "TRACKDEG_OUT_DIR, else out.", show_default=False)] = None,
    dask: Annotated[str | None, typer.Option("--dask", help="Dask scheduler address (tcp://host:8786): "
                                             "solve there.", show_default=False)] = None,
    jobs: Annotated[int | None, typer.Option("--jobs", min=1, help="Concurrent local solves (Prefect: "
                                             "threads, default 2; --no-prefect: processes, default 2).",
                                             show_default=False)] = None,
    no_prefect: Annotated[bool, typer.Option("--no-prefect", help="Run the pipeline without Prefect.")] = False,
    label: Annotated[str | None, typer.Option("--label", help="Free text stored with the run.")] = None,
    batch: Annotated[int | None, typer.Option("--batch", min=1, help="Solves per Prefect evaluate task (default: "
                                              "1 for small networks, 100 over the local cores above 400 solves; "
                                              "a crash then re-solves whole batches).")] = None,
) -> None:
    """Rank a network's hotspots: ingest, map, solve every section x traffic class, store,
    write the MCAP/Rerun recordings; prints the top-10 and the recordings' paths."""
    from trackdeg.errors import InputError, SectionError, StoreError, TrackdegError

    for path in (profile, operations):
        if not path.is_file():
            raise fail(f"{path}: no such file")
    try:
        result = run_network(profile, operations, db=db, out=out, dask=dask, jobs=jobs, use_prefect=not no_prefect,
                             label=label, batch_size=batch)
    except (InputError, SectionError) as exc:
        raise fail(str(exc)) from None
    except StoreError as exc:
        raise fail(str(exc)) from None
    except TrackdegError as exc:
        raise fail(str(exc), code=1) from None
    print_result(result)
