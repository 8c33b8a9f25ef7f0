"""``trackdeg run``: rank a network's hotspots (the ``rank-network`` Prefect flow) from the
command line, with a progress bar, the top-10 table and the recordings' paths.

Prefect runs with a temporary local server unless ``PREFECT_API_URL`` names one: Prefect's own
server application (:mod:`trackdeg.orchestration.temporary_server`), launched first so that it
boots while the command checks its targets and imports Prefect, and stopped at the end once it
has recorded the run. ``PREFECT_HOME`` defaults to ``.prefect/``
under the working directory (its task cache lets a re-run after a crash reuse every finished
batch of solves) and telemetry is off. Both are set before Prefect is imported
(:func:`configure_prefect_environment`).

Before any work the output folder and the store are checked
(:func:`trackdeg.pipeline.preflight.check_run_targets`). Expected errors — bad input files, an
unreachable store, an unusable ``--out`` — print one message and exit with code 2; the store and
the output folder are then exactly as they were. The console shows the progress bar and the
summary: Prefect's INFO lines (a "Finished in state" line per task run, the temporary server's
start) still go to the Prefect server's log, but to the console only with ``--verbose``; an
expected error's traceback goes to neither console nor message (:class:`ConsoleFilter`).

The store URL is a flow parameter only without a password: with one, it reaches the in-process
flow through ``TRACKDEG_DB_URL`` (:func:`store_url_parameter`), so it is never stored in the
Prefect database.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Annotated, Any

import typer

from trackdeg.cli.app import app, fail
from trackdeg.cli.options import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    MeasuredOnOpt,
    MergeGapOpt,
    ModeOpt,
    ThresholdOpt,
    WindowOpt,
    detection_settings,
    measured_date,
)

#: How long to wait for the temporary Prefect server to start [s]. Prefect's default, 20 s, is
#: too short here: a first start with an empty PREFECT_HOME took 15-17 s on an idle 2-core
#: machine and timed out on a busy one.
EPHEMERAL_STARTUP_TIMEOUT_S = 120

#: Seconds a temporary server was given to record its last events before it stopped (kept for
#: callers; nothing sleeps now: :func:`stop_temporary_server` drains the client first).
EPHEMERAL_DRAIN_S = 0.0

#: The temporary server's output (its own log), in ``PREFECT_HOME``; overwritten by each run.
TEMPORARY_SERVER_LOG = "trackdeg-temporary-server.log"

#: Rows of the console table.
TOP_ROWS = 10

#: Loggers whose records are Prefect's run bookkeeping (task and flow run states).
PREFECT_RUN_LOGGERS = ("prefect.flow_runs", "prefect.task_runs")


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


def expected_errors() -> tuple[type[BaseException], ...]:
    """The errors ``trackdeg run`` reports as one message with exit code 2."""
    from trackdeg.errors import FlowParameterError, InputError, OutputDirError, SectionError, StoreError

    return (InputError, SectionError, StoreError, OutputDirError, FlowParameterError)


class ConsoleFilter(logging.Filter):
    """What of Prefect's logging reaches the console during ``trackdeg run``.

    Always dropped: records carrying an expected error (:func:`expected_errors`; the command
    prints its message once) and, unless ``verbose``, everything below WARNING (a "Finished in
    state" line per task run, "Beginning flow run", the temporary server's start) and the final
    "Finished in state" lines of failed runs. Warnings (input warnings, a Dask cluster without
    an API) pass. The Prefect API handler is not filtered: the server's log keeps all of it.
    """

    def __init__(self, verbose: bool = False) -> None:
        super().__init__()
        self.verbose = verbose
        self.expected = expected_errors()

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None and isinstance(exc, self.expected):
            return False
        if self.verbose:
            return True
        if record.levelno < logging.WARNING:
            return False
        return not (record.name.startswith(PREFECT_RUN_LOGGERS) and record.getMessage().startswith("Finished in state"))


def _console_handlers() -> list[logging.Handler]:
    from prefect.logging.handlers import PrefectConsoleHandler

    loggers = [logging.getLogger(), *(v for v in logging.Logger.manager.loggerDict.values()
                                      if isinstance(v, logging.Logger))]
    found: dict[int, logging.Handler] = {}
    for lg in loggers:
        for h in lg.handlers:
            if isinstance(h, PrefectConsoleHandler):
                found[id(h)] = h
    return list(found.values())


@contextmanager
def quiet_prefect_console(verbose: bool = False) -> Iterator[None]:
    """Install :class:`ConsoleFilter` on Prefect's console handlers for the block (Prefect's
    logging must be set up: import ``prefect`` first)."""
    console_filter = ConsoleFilter(verbose)
    handlers = _console_handlers()
    for h in handlers:
        h.addFilter(console_filter)
    try:
        yield
    finally:
        for h in handlers:
            h.removeFilter(console_filter)


def _prefect_temporary_server_running() -> bool:
    """True if Prefect's own temporary server already runs in this process (a test session,
    ``make demo`` after a flow): ``trackdeg run`` then uses it instead of starting another."""
    module = sys.modules.get("prefect.server.api.server")
    instances = getattr(getattr(module, "SubprocessASGIServer", None), "_instances", {}) if module else {}
    return any(getattr(server, "running", False) for server in dict(instances).values())


def launch_temporary_server() -> Any:
    """Launch a :class:`~trackdeg.orchestration.temporary_server.TemporaryServer` (not waiting
    for it, and before Prefect is imported: it boots while the caller checks the store and
    imports Prefect and the flow) unless ``PREFECT_API_URL`` is set in the environment or
    Prefect's own temporary server runs in this process; else None. (A ``PREFECT_API_URL`` of a
    Prefect profile is seen only once Prefect is imported: :func:`run_network` then stops the
    server again, unused.)"""
    if os.environ.get("PREFECT_API_URL") or _prefect_temporary_server_running():
        return None
    from trackdeg.orchestration.temporary_server import TemporaryServer

    return TemporaryServer(Path(os.environ["PREFECT_HOME"]).expanduser() / TEMPORARY_SERVER_LOG).launch()


def stop_temporary_server() -> None:
    """Stop Prefect's own temporary server of this process (tests: after their flows), once it
    has recorded every task run's final state
    (:func:`trackdeg.orchestration.temporary_server.settle` says why)."""
    from prefect.server.api.server import SubprocessASGIServer

    from trackdeg.orchestration.flow import FLOW_RUNS_OF_THIS_PROCESS
    from trackdeg.orchestration.temporary_server import settle

    servers = [s for s in SubprocessASGIServer._instances.values() if s.running]
    if servers and FLOW_RUNS_OF_THIS_PROCESS:
        # this process's flow runs only: a run another process left unfinished never settles
        settle(list(FLOW_RUNS_OF_THIS_PROCESS))
    for server in servers:
        server.stop()


@contextmanager
def _environment(name: str, value: str | None) -> Iterator[None]:
    """``os.environ[name] = value`` for the block (nothing with ``value`` None)."""
    if value is None:
        yield
        return
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def store_url_parameter(db_url: str) -> tuple[str | None, str | None]:
    """``(db_url parameter, TRACKDEG_DB_URL for the in-process flow)``: a URL without a password
    goes as the flow's parameter, one with a password through the environment (flow parameters
    are stored in clear in the Prefect database)."""
    from trackdeg.io.settings import url_has_password

    return (None, db_url) if url_has_password(db_url) else (db_url, None)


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
                label: str | None = None, show_progress: bool = True, batch_size: int | None = None,
                verbose: bool = False,
                on_server_started: Callable[[float, float | None], None] | None = None,
                detection: Any = None, measured_on: Any = None) -> Any:
    """Run the ranking (the Prefect flow, or :func:`trackdeg.pipeline.orchestrator.evaluate_network`
    with ``use_prefect=False``) with a progress bar; returns the
    :class:`~trackdeg.pipeline.results.NetworkResult`.

    ``out`` and the store are checked first, before Prefect is imported and before any work
    (:func:`trackdeg.pipeline.preflight.check_run_targets`). Without ``PREFECT_API_URL`` a
    temporary Prefect server is launched before even that (:func:`launch_temporary_server`), so
    that it boots while the settings are read, the targets checked and Prefect and the flow
    imported, and is stopped at the end (at once if a check fails);
    ``on_server_started(waited_s, startup_s)`` is called once it is ready: how long the run
    waited for it, and its start-up from launch to ready [s]. ``verbose``: Prefect's INFO lines
    on the console too. ``detection``: the :class:`~trackdeg.network.detection.DetectionSettings`
    (default ones where None); ``measured_on``: the campaign's date (a :class:`datetime.date`).

    Raises :class:`~trackdeg.errors.InputError` for bad files, :class:`~trackdeg.errors.StoreError`
    or :class:`~trackdeg.errors.OutputDirError` for a bad store or output folder.
    """
    server = None
    if use_prefect:  # first: it boots while the settings are read, the targets checked, Prefect imported
        configure_prefect_environment()
        server = launch_temporary_server()
    try:
        return _run(profile, operations, db=db, out=out, dask=dask, jobs=jobs, use_prefect=use_prefect,
                    label=label, show_progress=show_progress, batch_size=batch_size, verbose=verbose,
                    on_server_started=on_server_started, server=server, detection=detection,
                    measured_on=measured_on)
    finally:
        if server is not None:
            server.stop(drain=False)  # (stopped already unless the run failed before its flow)


def _run(profile: Path, operations: Path, *, db: str | None, out: Path | None, dask: str | None, jobs: int | None,
         use_prefect: bool, label: str | None, show_progress: bool, batch_size: int | None, verbose: bool,
         on_server_started: Callable[[float, float | None], None] | None, server: Any,
         detection: Any = None, measured_on: Any = None) -> Any:
    from trackdeg.io.settings import get_settings, resolve_db_url
    from trackdeg.network.detection import DetectionSettings
    from trackdeg.pipeline.preflight import check_run_targets

    detection = detection if detection is not None else DetectionSettings()

    settings = get_settings()
    db_url = resolve_db_url(db)
    out_dir = out if out is not None else settings.out_dir
    dask = dask or settings.dask_address
    check_run_targets(db_url, out_dir)
    progress = _progress() if show_progress else None
    bar: dict[str, Any] = {}

    def on_total(n: int) -> None:
        if progress is not None:
            bar["id"] = progress.add_task("solve", total=n)

    def on_done(k: int) -> None:
        if progress is not None and "id" in bar:
            progress.advance(bar["id"], k)

    if not use_prefect:
        from trackdeg.pipeline.orchestrator import evaluate_network

        if progress is not None:
            progress.start()
        try:
            return evaluate_network(profile, operations, db_url, out_dir, jobs=jobs or 2, dask_address=dask,
                                    progress=on_done, on_total=on_total, label=label, detection=detection,
                                    measured_on=measured_on)
        finally:
            if progress is not None:
                progress.stop()
    from prefect.settings import PREFECT_API_URL

    from trackdeg.orchestration import flow as flows

    if server is not None and PREFECT_API_URL.value():  # a Prefect profile names a server
        server.stop(drain=False)
        server = None
    flow = flows.rank_network
    if jobs is not None:
        from prefect.task_runners import ThreadPoolTaskRunner

        flow = flow.with_options(task_runner=ThreadPoolTaskRunner(max_workers=jobs))
    parameter_url, environment_url = store_url_parameter(db_url)
    with quiet_prefect_console(verbose):
        flow_run_id = None
        try:
            if server is not None:
                waited = server.wait(float(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS",
                                                          EPHEMERAL_STARTUP_TIMEOUT_S)))
                if on_server_started is not None:
                    on_server_started(waited, server.startup_s)
            flows.set_progress(on_total, on_done)
            if progress is not None:
                progress.start()
            try:
                with (server.settings() if server is not None else nullcontext()), \
                        _environment("TRACKDEG_DB_URL", environment_url):
                    state = flow(str(profile), str(operations), db_url=parameter_url, out_dir=str(out_dir),
                                 dask_address=dask, label=label, batch_size=batch_size, return_state=True,
                                 **detection.as_mapping(),
                                 measured_on=None if measured_on is None else measured_on.isoformat())
                flow_run_id = state.state_details.flow_run_id
                return state.result()  # the flow's exception, for a failed run
            finally:
                if progress is not None:
                    progress.stop()
                flows.set_progress(None, None)
        finally:
            if server is not None:
                server.stop(flow_run_id=flow_run_id)


def print_result(result: Any, server: tuple[float, float | None] | None = None) -> None:
    """The top hotspots as a table, then the run id, the timings, the temporary Prefect server's
    start (``server``: seconds waited for it, its start-up from launch) and the recordings' paths.
    Every string from the input files (line ids, track names, traffic names) is printed
    literally (``rich.markup.escape``), so ``[bold]L1[/]`` is a line id, not markup."""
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
        table.add_row(str(r["rank"]), escape(str(r["line_id"])), escape(str(r["track"])), escape(str(r["direction"])),
                      f"{r['chainage_m']:.1f}", f"{r['first_sleeper']}-{r['last_sleeper']}", f"{r['min_r']:.3f}",
                      escape(str(r["worst_traffic"])), f"{r['worst_mdd_J']:.3f}", f"{r['score_J_per_year']:.4g}")
    if result.ranking:
        console.print(table)
    else:
        console.print(f"run {result.run_id}: no hotspots (no support below the degradation threshold)")
    t = result.timings
    rate = result.n_evaluations / t["solve_s"] if t.get("solve_s") else float("nan")
    console.print(escape(f"{result.n_sections} section(s), {result.n_evaluations} evaluation(s), {rate:.1f} per s; "
                         + ", ".join(f"{k} {v:.2f}" for k, v in t.items())), soft_wrap=True)  # one line
    if server is not None:
        waited, startup = server
        typer.echo(f"prefect: waited {waited:.2f} s for the temporary server"
                   + (f" (ready {startup:.2f} s after its launch)" if startup is not None else ""))
    if result.recordings is not None:
        typer.echo(f"mcap: {result.recordings.mcap}")
        typer.echo(f"rrd:  {result.recordings.rrd}")
        if result.recordings.rrd_parts:
            n = len(result.recordings.rrd_parts)
            typer.echo(f"rrd parts: {n} more file(s) of the same recording beside it, "
                       f"{result.recordings.rrd_parts[0].name} .. {result.recordings.rrd_parts[-1].name}"
                       " (trackdeg replay opens them all)")


def result_json(result: Any) -> str:
    """``trackdeg run --json``: the run's id, key, whether it was written now, its counts, the
    top hotspots (physical, by rank), the per-line summary, the timings [s] and the recordings."""
    import json

    from trackdeg.cli.store import jsonable

    payload = {
        "run_id": result.run_id, "run_key": result.run_key, "created": result.created,
        "n_sections": result.n_sections, "n_evaluations": result.n_evaluations,
        "top": [{k: jsonable(v) for k, v in row.items()} for row in result.ranking],
        "lines": [{k: jsonable(v) for k, v in row.items()} for row in result.line_summary],
        "timings_s": {k: jsonable(v) for k, v in result.timings.items()},
        "recordings": None if result.recordings is None else {
            "mcap": str(result.recordings.mcap), "rrd": str(result.recordings.rrd),
            "rrd_parts": [str(p) for p in result.recordings.rrd_parts]},
    }
    return json.dumps(payload, indent=2)


@app.command("run")
def run_command(
    profile: Annotated[Path, typer.Argument(help="Profile file (CSV or Parquet), docs/INPUT.md.")],
    operations: Annotated[Path, typer.Argument(help="Operations file (CSV), docs/INPUT.md.")],
    db: Annotated[str | None, typer.Option("--db", help="Store URL; default TRACKDEG_DB_URL, else "
                                           "sqlite:///trackdeg.db.", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Folder for the recordings (run-<id>-<key8>.mcap/.rrd); "
                                             "default TRACKDEG_OUT_DIR, else out.", show_default=False)] = None,
    dask: Annotated[str | None, typer.Option("--dask", help="Dask scheduler address (tcp://host:8786): "
                                             "solve there.", show_default=False)] = None,
    jobs: Annotated[int | None, typer.Option("--jobs", min=1, help="Concurrent local solves (Prefect: "
                                             "threads, default 2; --no-prefect: processes, default 2).",
                                             show_default=False)] = None,
    no_prefect: Annotated[bool, typer.Option("--no-prefect", help="Run the pipeline without Prefect.")] = False,
    label: Annotated[str | None, typer.Option("--label", help="Free text stored with the run.")] = None,
    batch: Annotated[int | None, typer.Option("--batch", min=1, help="Solves per Prefect evaluate task (default: "
                                              "about 2 tasks per local worker, 8 to 200 solves each; 1: a task "
                                              "per solve; a crash re-solves whole batches).",
                                              show_default=False)] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show Prefect's INFO log lines (a \"Finished "
                                          "in state\" line per task run) on the console.")] = False,
    threshold: ThresholdOpt = DEFAULT_THRESHOLD,
    window: WindowOpt = DEFAULT_HALF_WINDOW,
    merge_gap: MergeGapOpt = DEFAULT_MERGE_GAP,
    mode: ModeOpt = "idealised",
    measured_on: MeasuredOnOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON (no progress bar).")] = False,
) -> None:
    """Rank a network's hotspots: ingest, map, solve every section x traffic class, store,
    write the MCAP/Rerun recordings; prints the top-10 and the recordings' paths."""
    from trackdeg.cli.ingest import check_input_files
    from trackdeg.errors import TrackdegError

    check_input_files(profile, operations)
    detection = detection_settings(threshold, window, merge_gap, mode)
    day = measured_date(measured_on)
    server: list[tuple[float, float | None]] = []

    def on_server_started(waited: float, startup: float | None) -> None:
        server.append((waited, startup))

    try:
        result = run_network(profile, operations, db=db, out=out, dask=dask, jobs=jobs, use_prefect=not no_prefect,
                             label=label, batch_size=batch, verbose=verbose, on_server_started=on_server_started,
                             detection=detection, measured_on=day, show_progress=not as_json)
    except expected_errors() as exc:
        raise fail(str(exc)) from None
    except TrackdegError as exc:
        raise fail(str(exc), code=1) from None
    if as_json:
        typer.echo(result_json(result))
        return
    print_result(result, server[0] if server else None)
