"""The Prefect 3 flow ``rank-network``: thin tasks around :mod:`trackdeg.pipeline.steps`,
sequenced by the one orchestrator, :func:`trackdeg.pipeline.orchestrator.evaluate_network`.

The flow builds a :class:`~trackdeg.pipeline.orchestrator.Runner` whose steps are these tasks
(:func:`flow_runner`) and hands it to ``evaluate_network``, which checks the store and the output
folder first, times the steps, ranks the run once and builds the result; nothing is
re-sequenced here. Tasks, in the order it calls them:

1. ``ingest-and-map`` — :func:`trackdeg.pipeline.steps.load_and_map` (bad input fails here, before
   anything is written; the N1/N3 calibrations run where the solves run);
2. ``evaluate-batch`` — :func:`trackdeg.pipeline.steps.solve_batch` of a batch of section x
   traffic class jobs, at every network size (:func:`auto_batch_size`: a Prefect task run costs
   ~50-100 ms, more than a solve), cached on the jobs'
   :func:`trackdeg.pipeline.steps.evaluation_cache_key` (everything that reaches the stored
   rows: the whole section with its sleeper numbers and chainages, the traffic class, the
   solver version and settings) with persisted results, so a re-run after a crash reuses every
   finished batch and a re-surveyed line is solved again (``batch_size=1``: one ``evaluate``
   task per solve);
3. ``store`` — :func:`trackdeg.pipeline.steps.write_store` (one transaction, idempotent by run
   key), retried 3 times after 1, 2 and 4 s;
4. ``recordings`` — :func:`trackdeg.pipeline.steps.record_run`: MCAP and Rerun files, staged in a
   hidden folder inside ``out_dir`` and renamed into it at the end (written by the flow's
   process, streaming from the run's spill, :mod:`trackdeg.pipeline.spill`);
5. ``artifact`` — a markdown artifact ``hotspot-ranking`` with the top hotspots and the
   per-line summary.

The store URL never needs to be a flow parameter (those are stored in the Prefect database and
shown in its UI): see :func:`rank_network` for ``db_url`` / ``db_url_secret``.

Where the solves run: the flow's task runner (:data:`LOCAL_TASK_RUNNER`, each batch over the
local worker processes, see ``docs/DEPLOYMENT.md`` for the measured choice), or with
``dask_address`` a prefect-dask ``DaskTaskRunner(address=...)``. Dask workers need a Prefect API
to report to: run them against a Prefect server (``PREFECT_API_URL``); without one every worker
process starts its own temporary server (slow, but correct), and the flow logs a warning saying so.

Import this module only after the Prefect environment is set (``PREFECT_HOME``, telemetry
off): :func:`trackdeg.cli.run.configure_prefect_environment` does it for the CLI.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.context import TaskRunContext
from prefect.futures import PrefectFuture, as_completed
from prefect.settings import PREFECT_API_URL
from prefect.task_runners import ThreadPoolTaskRunner
from prefect.utilities.annotations import quote

from trackdeg.errors import FlowParameterError
from trackdeg.network.detection import DEFAULT_HALF_WINDOW, DEFAULT_MERGE_GAP, DEFAULT_THRESHOLD
from trackdeg.network.evaluation import Evaluation
from trackdeg.network.harmonic_groups import GroupHarmonics
from trackdeg.network.ranking import HotspotScore
from trackdeg.network.sections import Section
from trackdeg.network.types import TrafficClass
from trackdeg.pipeline import executors, steps
from trackdeg.pipeline.orchestrator import Runner, evaluate_network
from trackdeg.pipeline.results import Job, MappedNetwork, NetworkResult, RecordingPaths, StoreInputs

#: Concurrent batches of the default (local) runner, and local worker processes per batch.
#: Two on two cores: the batches' Prefect bookkeeping overlaps the other batch's solves.
LOCAL_WORKERS = 2

#: Automatic batches (:func:`auto_batch_size`): about this many evaluate tasks per local worker
#: process, each of MIN_BATCH_SIZE to MAX_BATCH_SIZE solves. Prefect's per-task overhead
#: (~50-100 ms measured) exceeds a solve (10-40 ms); each batch runs over all local workers, so
#: few batches balance well; a crash re-solves whole unfinished batches. Measured on the 20 km
#: network (181 solves, 2 workers, one process, quiet VM): batches of 12 / 23 / 46 / 91 took
#: 3.6-3.8 / 3.2-4.5 / 2.9-3.2 / 3.2-3.3 s, the plain pipeline's fork pool 2.7-3.2 s.
BATCH_TASKS_PER_WORKER = 2
MIN_BATCH_SIZE = 8
MAX_BATCH_SIZE = 200

#: The flow's default task runner.
LOCAL_TASK_RUNNER: ThreadPoolTaskRunner[Any] = ThreadPoolTaskRunner(max_workers=LOCAL_WORKERS)

#: Key of the markdown artifact.
ARTIFACT_KEY = "hotspot-ranking"

#: Store write retries and their delays [s].
STORE_RETRIES = 3
STORE_RETRY_DELAYS_S: list[float] = [1, 2, 4]


# --------------------------------------------------------------------------------------
# Progress hooks (the CLI's progress bar; called in the flow's process)
# --------------------------------------------------------------------------------------
_progress: dict[str, Callable[[int], None] | None] = {"total": None, "done": None}


def set_progress(on_total: Callable[[int], None] | None, on_done: Callable[[int], None] | None) -> None:
    """Install callbacks: ``on_total(n)`` once the number of solves is known, ``on_done(k)``
    after each finished (or cached) solve. ``None`` removes them."""
    _progress["total"], _progress["done"] = on_total, on_done


def _report(name: str, value: int) -> None:
    hook = _progress[name]
    if hook is not None:
        hook(value)


# --------------------------------------------------------------------------------------
# Tasks: each calls one pipeline step function
# --------------------------------------------------------------------------------------
def evaluation_task_cache_key(context: TaskRunContext | None, parameters: dict[str, Any]) -> str:
    """Prefect ``cache_key_fn`` of the evaluate task (see :func:`trackdeg.pipeline.steps.evaluation_cache_key`)."""
    return "evaluate-" + steps.evaluation_cache_key(parameters["section"], parameters["traffic"],
                                                    group=parameters.get("group"))


@task(name="ingest-and-map", cache_policy=NO_CACHE)
def ingest_task(profile: str, operations: str, mapping: dict[str, Any],
                dask_address: str | None = None) -> MappedNetwork:
    """Validate, ingest and map the network (raises InputError on bad files)."""
    logger = get_run_logger()
    # N1/N3 calibrations on the Dask cluster where the solves run, else over the local cores
    # (the flow process's shared pool)
    mapper = executors.dask_mapper(dask_address) if dask_address else executors.local_mapper(LOCAL_WORKERS)
    mapped = steps.load_and_map(profile, operations, mapper=mapper, **mapping)
    net = mapped.network
    logger.info("mapped %d track(s), %d profile rows, %d section(s) in %.2f s (+ %.2f s profiles)",
                len(net.summaries), net.n_rows, len(net.sections), mapped.timings["map_s"],
                mapped.timings["profiles_s"])
    for w in net.warnings[:20]:
        logger.warning("input warning: %s", w)
    return mapped


@task(name="evaluate", cache_key_fn=evaluation_task_cache_key, persist_result=True,
      task_run_name="evaluate {section.key} {traffic.name}")
def evaluate_task(section: Section, traffic: TrafficClass, group: GroupHarmonics | None = None) -> Evaluation:
    """One solve (cached on content; a cached result does not run this body); ``group``: the
    calibrated harmonics of its (track, class) group (:mod:`trackdeg.pipeline.harmonics`)."""
    out = steps.evaluate_section(section, traffic, group=group)
    get_run_logger().debug("solved %s %s in %.3f s", section.key, traffic.name, out.solve_s)
    return out


def evaluation_batch_cache_key(context: TaskRunContext | None, parameters: dict[str, Any]) -> str:
    """Prefect ``cache_key_fn`` of the batch task: a hash of its jobs' cache keys, in order."""
    keys = "".join(steps.evaluation_cache_key(s, t, group=g) for s, t, g in parameters["jobs"])
    return "evaluate-batch-" + hashlib.sha256(keys.encode("ascii")).hexdigest()


@task(name="evaluate-batch", cache_key_fn=evaluation_batch_cache_key, persist_result=True,
      task_run_name="evaluate-batch from {jobs[0][0].key}")
def evaluate_batch_task(jobs: list[Job], workers: int = 1) -> list[Evaluation]:
    """Several solves in one task run (the default at every size, :func:`auto_batch_size`: less
    Prefect overhead per solve; a crash then re-solves whole unfinished batches), over
    ``workers`` local processes (:func:`trackdeg.pipeline.steps.solve_batch`; 1 on Dask workers)."""
    return steps.solve_batch(jobs, workers)


@task(name="store", retries=STORE_RETRIES, retry_delay_seconds=STORE_RETRY_DELAYS_S, cache_policy=NO_CACHE)
def store_task(db_url: str | None, inputs: StoreInputs, ranking: Sequence[HotspotScore]) -> Any:
    """Write the run and its ranking to the store in one transaction (retried with back-off)."""
    from trackdeg.io.settings import mask_url, resolve_db_url

    t0 = time.perf_counter()
    outcome = steps.write_store(db_url, inputs, ranking)
    get_run_logger().info("%s run %d (%s...) in %s: %d hotspot(s), %d evaluation(s), %.2f s",
                          "wrote" if outcome.created else "found existing", outcome.run_id,
                          outcome.run_key[:12], mask_url(resolve_db_url(db_url)), len(inputs.hotspots),
                          len(inputs.evaluations), time.perf_counter() - t0)
    return outcome


@task(name="recordings", cache_policy=NO_CACHE)
def recordings_task(mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
                    ranking: Sequence[HotspotScore], outcome: Any, out_dir: str, db_url: str | None) -> RecordingPaths:
    """Write ``run-<id>-<key8>.mcap`` / ``.rrd`` into a staging folder inside ``out_dir``, then
    rename them into ``out_dir`` (:func:`trackdeg.pipeline.steps.record_run`, streaming from
    the run's spilled evaluations, in the flow's process)."""
    t0 = time.perf_counter()
    paths = steps.record_run(mapped, evaluations, inputs, ranking, outcome, out_dir, db_url)
    get_run_logger().info("recordings %s, %s (+%d part file(s)) in %.2f s", paths.mcap, paths.rrd, len(paths.rrd_parts),
                          time.perf_counter() - t0)
    return paths


def ranking_markdown(result: NetworkResult) -> str:
    """The artifact: run identity, timings, the top hotspots and the per-line summary."""
    lines = [f"# Hotspot ranking, run {result.run_id}", "",
             f"run key `{result.run_key[:16]}`, {result.n_sections} section(s), "
             f"{result.n_evaluations} evaluation(s)", "",
             "| rank | hotspot | line | track | chainage [m] | min r | worst traffic | MDD [J] | score [J/yr] |",
             "|---:|---|---|---|---:|---:|---|---:|---:|"]
    for r in result.ranking:
        lines.append(f"| {r['rank']} | `{r['hotspot']}` | {r['line_id']} | {r['track']} | {r['chainage_m']:.1f} "
                     f"| {r['min_r']:.3f} | {r['worst_traffic']} | {r['worst_mdd_J']:.3f} "
                     f"| {r['score_J_per_year']:.4g} |")
    lines += ["", "## Per line", "", "| line | tracks | length [km] | hotspots | summed score [J/yr] |",
              "|---|---:|---:|---:|---:|"]
    for s in result.line_summary:
        lines.append(f"| {s['line_id']} | {s['tracks']} | {s['length_km']:.2f} | {s['hotspots']} "
                     f"| {s['score_J_per_year']:.4g} |")
    lines += ["", "## Timings [s]", "", " ".join(f"{k}={v:.2f}" for k, v in result.timings.items())]
    return "\n".join(lines)


@task(name="artifact", cache_policy=NO_CACHE)
def artifact_task(result: NetworkResult) -> Any:
    """Publish :func:`ranking_markdown` as the ``hotspot-ranking`` markdown artifact."""
    return create_markdown_artifact(key=ARTIFACT_KEY, markdown=ranking_markdown(result),
                                    description=f"Top {len(result.ranking)} hotspots of run {result.run_id}")


# --------------------------------------------------------------------------------------
# The solves as tasks: one per job or per batch, on the flow's runner or on Dask
# --------------------------------------------------------------------------------------
def _collect(futures: Sequence[PrefectFuture[Any]], sizes: Sequence[int] | None = None) -> list[Any]:
    """The futures' results in order; reports ``sizes[i]`` solves done as future i finishes."""
    index = {id(f): i for i, f in enumerate(futures)}
    for done in as_completed(list(futures)):
        _report("done", sizes[index[id(done)]] if sizes is not None else 1)
    return [f.result() for f in futures]


def auto_batch_size(n_jobs: int, workers: int = LOCAL_WORKERS) -> int:
    """Solves per evaluate task for ``n_jobs`` solves on ``workers`` local processes:
    ``ceil(n_jobs / (BATCH_TASKS_PER_WORKER * workers))`` within MIN_BATCH_SIZE..MAX_BATCH_SIZE
    (20 km, 181 solves: 4 tasks of 46; 100 km, 965: 5 of 200; 1,000 km, 9,432: 48 of 200)."""
    per_task = -(-n_jobs // (BATCH_TASKS_PER_WORKER * max(1, workers)))  # ceil
    return max(MIN_BATCH_SIZE, min(MAX_BATCH_SIZE, per_task))


def evaluate_jobs(jobs: list[Job], dask_address: str | None = None, batch_size: int | None = None) -> list[Evaluation]:
    """Every job's evaluation, in order, as ``evaluate-batch`` tasks of ``batch_size`` jobs
    (default: :func:`auto_batch_size` locally, :func:`trackdeg.pipeline.executors.dask_batch_size`
    for the cluster's threads on Dask; 1: one ``evaluate`` task per job) on the flow's task
    runner or, with ``dask_address``, on a ``DaskTaskRunner`` there. Logs the solve rate."""
    t0 = time.perf_counter()
    evaluations = _evaluate(jobs, dask_address, batch_size)
    elapsed = time.perf_counter() - t0
    get_run_logger().info("evaluated %d section x traffic class(es) in %.2f s (%.1f per s)", len(evaluations),
                          elapsed, len(evaluations) / max(elapsed, 1e-9))
    return evaluations


def _evaluate(jobs: list[Job], dask_address: str | None, batch_size: int | None = None) -> list[Evaluation]:
    if not jobs:
        return []
    if batch_size is None:
        batch_size = (auto_batch_size(len(jobs)) if dask_address is None
                      else executors.dask_batch_size(len(jobs), executors.dask_threads(dask_address)))
    if batch_size > 1:
        batches = [jobs[i:i + batch_size] for i in range(0, len(jobs), batch_size)]
        if dask_address is None:
            futures = evaluate_batch_task.map([quote(b) for b in batches], workers=LOCAL_WORKERS)
            results = _collect(futures, [len(b) for b in batches])
        else:
            results = _on_dask(evaluate_batch_task, [{"jobs": b} for b in batches], dask_address,
                               [len(b) for b in batches])
        return [o for batch in results for o in batch]
    if dask_address is None:
        # quote(): no parameter introspection of the (deep) section dataclasses; it cost
        # ~50 ms per task run, more than the solve itself.
        return _collect(evaluate_task.map([quote(s) for s, _, _ in jobs], [quote(t) for _, t, _ in jobs],
                                          [quote(g) for _, _, g in jobs]))
    # plain parameters here: a runner's own submit() does not unwrap quote() before naming the run
    return _on_dask(evaluate_task, [{"section": s, "traffic": t, "group": g} for s, t, g in jobs], dask_address)


def _on_dask(the_task: Any, parameters: list[dict[str, Any]], dask_address: str,
             sizes: Sequence[int] | None = None) -> list[Any]:
    from prefect_dask.task_runners import DaskTaskRunner

    if PREFECT_API_URL.value() is None:
        get_run_logger().warning(
            "dask: no PREFECT_API_URL, so every Dask worker starts its own temporary Prefect server; "
            "run the workers against a Prefect server (docs/DEPLOYMENT.md)")
    with DaskTaskRunner(address=dask_address) as runner:
        futures = [runner.submit(the_task, p) for p in parameters]
        return _collect(futures, sizes)


# --------------------------------------------------------------------------------------
# The flow
# --------------------------------------------------------------------------------------
T = TypeVar("T")


def quoted(value: T) -> T:
    """``quote(value)``, typed as ``value``: Prefect hands the task the value itself, without
    introspecting it (deep pipeline objects: ~50 ms per task run otherwise)."""
    return cast(T, quote(value))


def flow_runner(dask_address: str | None = None, batch_size: int | None = None) -> Runner:
    """The :class:`~trackdeg.pipeline.orchestrator.Runner` of the flow: every step a task
    above (the deep pipeline objects ``quote``-d: no parameter introspection), the artifact as
    its report. Call inside the flow."""

    def map_step(profile: str | Path, operations: str | Path, mapping: Mapping[str, Any]) -> MappedNetwork:
        return ingest_task(str(profile), str(operations), dict(mapping), dask_address)

    def solve_step(jobs: list[Job]) -> list[Evaluation]:
        return evaluate_jobs(jobs, dask_address, batch_size)

    def store_step(db_url: str | None, inputs: StoreInputs, ranking: Sequence[HotspotScore]) -> Any:
        return store_task(quoted(db_url), quoted(inputs), quoted(ranking))

    def record_step(mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
                    ranking: Sequence[HotspotScore], outcome: Any, out_dir: str | Path,
                    db_url: str | None) -> RecordingPaths:
        return recordings_task(quoted(mapped), quoted(evaluations), quoted(inputs), quoted(ranking),
                               quoted(outcome), str(Path(out_dir)), quoted(db_url))

    def report_step(result: NetworkResult) -> Any:
        return artifact_task(quoted(result))

    return Runner(map=map_step, solve=solve_step, store=store_step, record=record_step, report=report_step)


def _report_total(n: int) -> None:
    _report("total", n)


def refuse_relative_sqlite(url: str | None) -> None:
    """:class:`~trackdeg.errors.FlowParameterError` if the store of a deployment's run
    (``url``, else ``TRACKDEG_DB_URL``, else the default ``sqlite:///trackdeg.db``) is a SQLite
    file given by a relative path: a process worker runs each flow run in a temporary folder,
    so the store would be written there and lost when the run ends."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    from trackdeg.io.settings import mask_url, resolve_db_url
    from trackdeg.store.engine import is_relative_sqlite_file

    effective = url or resolve_db_url(None)
    try:
        parsed = make_url(effective)
    except (ArgumentError, ValueError):
        return  # the store's own check names a bad URL
    if is_relative_sqlite_file(parsed):
        raise FlowParameterError(
            f"the store {mask_url(effective)} is a SQLite file by a relative path, and a deployment's run works in "
            "a temporary folder, where it would be lost: give an absolute path (sqlite:////srv/trackdeg/store.db) "
            "in `trackdeg deploy --db` or TRACKDEG_DB_URL of the worker")


def store_url(db_url: str | None = None, db_url_secret: str | None = None) -> str | None:
    """The store URL of a flow run from its parameters (see :func:`rank_network`): ``db_url``
    if given (refused with a password), else the value of the Prefect ``Secret`` block named
    ``db_url_secret``, else ``None`` (``TRACKDEG_DB_URL`` where the flow runs, else the default).

    Raises
    ------
    trackdeg.errors.FlowParameterError
        ``db_url`` carries a password, both are given, or the block cannot be loaded or holds no URL.
    """
    from trackdeg.io.settings import mask_url, url_has_password

    if db_url and db_url_secret:
        raise FlowParameterError("give the store as db_url or as db_url_secret (a Secret block's name), not both")
    if db_url:
        if url_has_password(db_url):
            raise FlowParameterError(
                f"db_url {mask_url(db_url)} carries a password, and flow parameters are stored in clear in the "
                "Prefect database and shown in its UI: save the URL in a Prefect Secret block and pass its name as "
                "db_url_secret, or set TRACKDEG_DB_URL where the flow runs")
        return db_url
    if not db_url_secret:
        return None
    from prefect.blocks.system import Secret

    try:
        block = cast(Secret[str], Secret.load(db_url_secret))  # sync call: the block, not a coroutine
        value = block.get()
    except (ValueError, RuntimeError) as err:  # no such block (ValueError), or no API
        raise FlowParameterError(f"cannot load the Prefect Secret block {db_url_secret!r} holding the store URL: "
                                 f"{err}") from None
    if not isinstance(value, str) or not value.strip():
        raise FlowParameterError(f"the Prefect Secret block {db_url_secret!r} holds no store URL "
                                 "(a string such as postgresql+psycopg://user:password@host:5432/trackdeg)")
    return value.strip()


#: Ids of the ``rank-network`` flow runs whose body ran in this process (what
#: :func:`trackdeg.cli.run.stop_temporary_server` waits for before it stops the server; a
#: run another process left unfinished, killed, would never settle).
FLOW_RUNS_OF_THIS_PROCESS: list[str] = []


@flow(name="rank-network", task_runner=LOCAL_TASK_RUNNER, log_prints=False)
def rank_network(profile: str, operations: str, db_url: str | None = None, out_dir: str = "out",
                 dask_address: str | None = None, mode: str = "idealised", recordings: bool = True,
                 label: str | None = None, batch_size: int | None = None,
                 db_url_secret: str | None = None, threshold: float = DEFAULT_THRESHOLD,
                 half_window: int = DEFAULT_HALF_WINDOW, merge_gap: int = DEFAULT_MERGE_GAP,
                 measured_on: str | None = None) -> NetworkResult:
    """Rank a network's hotspots: check the store and the output folder, ingest and map,
    evaluate every section x traffic class, store atomically, write the MCAP/Rerun recordings,
    publish the ranking artifact (:func:`trackdeg.pipeline.orchestrator.evaluate_network` with
    :func:`flow_runner`).

    The store, and its password: flow parameters are stored in clear in the Prefect database
    (``flow_run.parameters``) and shown by every Prefect UI, so a password must never be one.
    Give the store in exactly one of three ways:

    - ``db_url``: a URL **without** a password (a SQLite file, PostgreSQL with trust or
      ``.pgpass`` authentication); a ``db_url`` with a password is refused
      (:class:`~trackdeg.errors.FlowParameterError`, before any work);
    - ``db_url_secret``: the **name** of a Prefect ``Secret`` block
      (``prefect.blocks.system.Secret``) whose value is the full store URL, password included;
      the flow loads it when it runs (:func:`store_url`). ``trackdeg deploy`` saves a URL with a
      password into such a block and passes only its name;
    - neither: ``TRACKDEG_DB_URL`` of the process that runs the flow (a worker's environment, or
      ``trackdeg run``'s, which puts a URL with a password there for its in-process flow), else
      ``sqlite:///trackdeg.db``.

    Parameters
    ----------
    profile, operations : str
        Paths of the measurement files (``docs/INPUT.md``).
    db_url : str, optional
        Store URL without a password (see above).
    out_dir : str
        Folder for ``run-<id>-<key8>.mcap`` / ``.rrd`` (created if needed; may be its own file
        system: the files are staged in a hidden folder inside it and renamed into place).
    dask_address : str, optional
        Scheduler address (``tcp://host:8786``): run the solves through prefect-dask's
        ``DaskTaskRunner`` there; default ``TRACKDEG_DASK_ADDRESS``, else the local runner.
    mode : {"idealised", "measured"}
        Section model (:mod:`trackdeg.network.sections`).
    recordings : bool
        Write the recordings.
    label : str, optional
        Free text stored with the run.
    batch_size : int, optional
        Solves per evaluate task (the cache then holds batches): default :func:`auto_batch_size`
        (on Dask: :func:`trackdeg.pipeline.executors.dask_batch_size`); 1 maps one task per
        section x traffic class.
    db_url_secret : str, optional
        Name of a Prefect ``Secret`` block holding the store URL (see above).
    threshold, half_window, merge_gap : float, int, int
        The detection settings with ``mode``
        (:class:`trackdeg.network.detection.DetectionSettings`), stored with the run.
    measured_on : str, optional
        The campaign's measurement date, ``YYYY-MM-DD`` (else the profile's ``measured_on``).
    """
    from datetime import date

    from prefect.runtime import deployment, flow_run

    from trackdeg.errors import SectionError
    from trackdeg.io.settings import get_settings
    from trackdeg.network.detection import DetectionSettings

    FLOW_RUNS_OF_THIS_PROCESS.append(flow_run.id)
    try:
        detection = DetectionSettings(threshold=threshold, half_window=half_window, merge_gap=merge_gap, mode=mode)
        day = date.fromisoformat(measured_on) if measured_on is not None else None
    except (SectionError, ValueError, TypeError) as exc:
        raise FlowParameterError(f"rank-network parameters: {exc}") from None
    url = store_url(db_url, db_url_secret)
    if deployment.id is not None:
        refuse_relative_sqlite(url)
    dask_address = dask_address or get_settings().dask_address
    return evaluate_network(profile, operations, url, out_dir, recordings=recordings, label=label,
                            on_total=_report_total, runner=flow_runner(dask_address, batch_size),
                            detection=detection, measured_on=day)
