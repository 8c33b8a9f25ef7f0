"""Where work runs: the one module that knows process pools, Dask and the worker set-up.

Everything here is generic (a function and its items, in order); nothing knows what a section
or a solve is. Three executors:

- :func:`parallel_map`: a short-lived ``fork`` pool of contiguous chunks, one set of caches
  warmed per process (the speed sweep of :mod:`trackdeg.pipeline.sweep`, the studies, and
  :func:`trackdeg.pipeline.orchestrator.evaluate_network` with ``jobs`` > 1);
- the shared ``forkserver`` pool of this process (:func:`local_pool`, :func:`local_mapper`,
  :func:`pool_map`): one per process, shared by the Prefect flow's task threads (forking a
  multi-threaded process is not safe), released after a run's solves
  (:func:`release_local_pool`);
- a Dask cluster (:func:`dask_mapper`, :func:`dask_map_batches`),
  given by address or as a ``distributed.Client``.

Every worker process runs :func:`init_worker`: one BLAS thread, and the allocator thresholds
of :func:`tune_allocator`.

Allocator thresholds
--------------------
The solver's frequency-node batches are numpy temporaries of 0.1-20 MB. With glibc's default
thresholds many of them are a fresh ``mmap`` (or grow and trim the heap top), which the kernel
zero-fills and page-faults on every use; page faults are dear in a VM. :func:`tune_allocator`
keeps such blocks on the heap and the heap's top pages mapped:

- ``M_MMAP_THRESHOLD`` = 32 MiB: blocks below it come from the heap (default 128 KiB,
  adapted up to 32 MiB only after a block of that size was freed);
- ``M_TOP_PAD`` = 64 MiB: extra heap obtained per ``brk`` and kept when trimming;
- ``M_TRIM_THRESHOLD`` = 128 MiB: free memory at the heap top before it is given back.

Measured effect on the development VM: single kernel steps (``prepare``, ``apply``) ran
1.5-4x faster in isolation; a single solve in a fresh process gained between nothing and
~20 %, inside the VM's run-to-run noise (``benchmarks/bench_solver.py`` against
``--allocator default``, see docs/PERFORMANCE.md); worker processes that solve for minutes
gained most (Dask, below).

The cost is memory: a process may keep up to the trim threshold of freed heap per malloc
arena (one per thread that allocates, up to 8 per core), and fragmentation below the top can
pin more. So this is applied only in processes trackdeg owns: the ``trackdeg`` command (when
``trackdeg.cli.app`` is imported) and the solver's own worker processes; importing the library
(``trackdeg.core``, ``trackdeg.pipeline.steps``, the flows) never changes the allocator. Dask
workers get the same values from their environment (:func:`malloc_environment`, set for the
``dask-worker`` service in ``docker-compose.yml``): without them the 100 km run's solves on a
one-worker ``LocalCluster`` took 31.8 s, with them 19.8 and 18.3 s (``benchmarks/bench_flow.py
--km 100 --dask-compare``, three runs). Only glibc (Linux) has these knobs; elsewhere
:func:`tune_allocator` does nothing and returns False.

Importing this module imports numpy and the standard library only (``distributed`` and
``threadpoolctl`` inside the functions that use them): the solver-only install runs
``trackdeg sweep`` through it.
"""

from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import functools
import multiprocessing
import os
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Any, TypeVar

import numpy as np

from trackdeg.errors import ParameterError

T = TypeVar("T")
R = TypeVar("R")


# --------------------------------------------------------------------------------------
# Allocator thresholds (see the module docstring)
# --------------------------------------------------------------------------------------
#: glibc mallopt(3) parameter numbers.
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3

MIB = 1 << 20

#: The values :func:`tune_allocator` sets [bytes].
MMAP_THRESHOLD = 32 * MIB
TOP_PAD = 64 * MIB
TRIM_THRESHOLD = 128 * MIB

_applied: dict[str, int] = {}


@functools.cache
def _mallopt() -> Any:
    """glibc's ``mallopt`` (looked up once: ``find_library`` runs ``ldconfig``), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt


def tune_allocator(mmap_threshold: int = MMAP_THRESHOLD, top_pad: int = TOP_PAD,
                   trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Set glibc's malloc thresholds for this process (see the module docstring) [bytes].

    Returns True if all three are set (Linux with glibc), False where the C library has no
    ``mallopt`` (macOS, Windows, musl) or refused one; :func:`allocator_settings` tells which
    were set. Calling it again with the same values does nothing.
    """
    wanted = {"mmap_threshold": mmap_threshold, "trim_threshold": trim_threshold, "top_pad": top_pad}
    if _applied == wanted:
        return True
    mallopt = _mallopt()
    if mallopt is None:
        return False
    params = {"mmap_threshold": M_MMAP_THRESHOLD, "trim_threshold": M_TRIM_THRESHOLD, "top_pad": M_TOP_PAD}
    ok = True
    for name, value in wanted.items():
        if mallopt(params[name], int(value)) == 1:
            _applied[name] = int(value)
        else:
            _applied.pop(name, None)
            ok = False
    return ok


def malloc_environment() -> dict[str, str]:
    """The same thresholds as glibc environment variables, for processes trackdeg does not
    start itself (Dask workers: ``docker-compose.yml`` sets them; glibc reads them at start)."""
    return {"MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD), "MALLOC_TOP_PAD_": str(TOP_PAD),
            "MALLOC_TRIM_THRESHOLD_": str(TRIM_THRESHOLD)}


def allocator_settings() -> dict[str, int]:
    """What :func:`tune_allocator` set in this process (empty if it was not called or failed)."""
    return dict(_applied)


def init_worker() -> None:
    """Worker-process set-up: one BLAS thread, the solver's allocator thresholds."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    tune_allocator()
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """One BLAS/OpenMP thread inside the block (``threadpoolctl``), restored after.

    The solver's results must not depend on where they ran: a LAPACK solve over two threads
    sums in another order than over one, and the error estimate (a difference of two nearly
    equal energies) carries that rounding to its 12th digit. Every path runs the solves on
    one thread: the worker processes (:func:`init_worker`), the serial paths and the Dask
    batches (this block). Without ``threadpoolctl`` (not installed) it does nothing."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with the service extra
        yield
        return
    with threadpool_limits(1):
        yield


def single_threaded(func: Callable[[T], R], item: T) -> R:
    """``func(item)`` inside :func:`single_blas_thread` (a picklable wrapper for Dask)."""
    with single_blas_thread():
        return func(item)


def apply_all(func: Callable[[T], R], items: Sequence[T]) -> list[R]:
    """``[func(x) for x in items]`` (one chunk or batch of work, in a worker)."""
    return [func(x) for x in items]


# --------------------------------------------------------------------------------------
# A short-lived fork pool
# --------------------------------------------------------------------------------------
def parallel_map(func: Callable[[T], R], items: Sequence[T], jobs: int = 1,
                 progress: Callable[[int], None] | None = None) -> list[R]:
    """``[func(x) for x in items]`` over ``jobs`` processes (fork), order kept.

    Work is split into contiguous chunks (4 per process), so each process warms its caches
    once. ``func`` must be picklable (a module-level function or a functools.partial of one).
    ``progress(n_done)`` is called after each finished item (serial) or chunk (parallel).
    """
    items = list(items)
    if jobs <= 1 or len(items) <= 1:
        out = []
        with single_blas_thread():
            for x in items:
                out.append(func(x))
                if progress:
                    progress(1)
        return out
    jobs = min(jobs, len(items))
    n_chunks = min(len(items), jobs * 4)
    bounds = np.linspace(0, len(items), n_chunks + 1).astype(int)
    chunks = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    ctx = multiprocessing.get_context("fork")
    results: list[list[R]] = [[] for _ in chunks]
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=init_worker) as pool:
        futures = {pool.submit(apply_all, func, c): i for i, c in enumerate(chunks)}
        for fut in as_completed(futures):
            i = futures[fut]
            results[i] = fut.result()
            if progress:
                progress(len(chunks[i]))
    return [r for chunk in results for r in chunk]


# --------------------------------------------------------------------------------------
# This process's shared forkserver pool
# --------------------------------------------------------------------------------------
#: Modules the forkserver imports once, so that every worker it forks has them loaded.
FORKSERVER_PRELOAD = ("trackdeg.pipeline.steps",)

_POOL: ProcessPoolExecutor | None = None
_POOL_WORKERS = 0
_POOL_LOCK = threading.Lock()


def local_pool(workers: int) -> ProcessPoolExecutor:
    """This process's pool of ``workers`` processes, shared by every caller (created under a
    lock: the flow's task threads ask for it concurrently; a different size replaces it).
    Workers come from a ``forkserver``: forking the flow's own multi-threaded process (Prefect
    runs threads) is not safe, spawning per batch is slow."""
    global _POOL, _POOL_WORKERS
    with _POOL_LOCK:
        if _POOL is None or workers != _POOL_WORKERS:
            if _POOL is not None:
                _POOL.shutdown()
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(list(FORKSERVER_PRELOAD))
            _POOL = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker)
            _POOL_WORKERS = workers
        return _POOL


def current_local_pool() -> ProcessPoolExecutor | None:
    """The shared pool if one is running, else None."""
    return _POOL


def release_local_pool() -> None:
    """Shut the shared pool's worker processes down (after a run's last solve: on a 1,000 km
    network they hold ~300 MB each); the next :func:`local_pool` call starts a new pool (~1 s)."""
    global _POOL, _POOL_WORKERS
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown()
            _POOL, _POOL_WORKERS = None, 0


atexit.register(release_local_pool)


def pool_map(func: Callable[[T], R], items: Sequence[T], n_jobs: int = 1) -> list[R]:
    """``[func(x) for x in items]``, in order, over ``n_jobs`` workers of the shared pool
    (serially in this process for ``n_jobs`` <= 1 or a single item)."""
    items = list(items)
    if n_jobs <= 1 or len(items) <= 1:
        with single_blas_thread():
            return [func(x) for x in items]
    chunk = max(1, len(items) // (4 * n_jobs))
    return list(local_pool(n_jobs).map(func, items, chunksize=chunk))


def local_mapper(n_jobs: int) -> Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]]:
    """``mapper(func, items)``: :func:`pool_map` over ``n_jobs`` workers of the shared pool."""
    return functools.partial(_pool_mapper, n_jobs=n_jobs)


def _pool_mapper(func: Callable[[Any], Any], items: Sequence[Any], *, n_jobs: int) -> list[Any]:
    return pool_map(func, items, n_jobs)


# --------------------------------------------------------------------------------------
# Dask
# --------------------------------------------------------------------------------------
@contextmanager
def dask_client(address: Any) -> Iterator[Any]:
    """A ``distributed.Client`` for ``address``: the one given (left open) or a new one (closed after)."""
    from distributed import Client

    if isinstance(address, Client):
        yield address
        return
    connect: Callable[[Any], Any] = Client
    client = connect(address)
    try:
        yield client
    finally:
        client.close()


#: Items per Dask task in :func:`dask_mapper` (N1/N3 calibrations: ~50 ms each; Dask's client
#: spends ~2-3 ms of CPU per task, which on a small machine competes with the workers).
DASK_MAP_BATCH_SIZE = 4


def dask_mapper(address: Any, batch_size: int = DASK_MAP_BATCH_SIZE,
                ) -> Callable[[Callable[[Any], Any], Sequence[Any]], list[Any]]:
    """``mapper(func, items)`` on a Dask cluster (an address or a ``distributed.Client``), in
    tasks of ``batch_size`` items; results in the items' order.

    Raises
    ------
    trackdeg.errors.ParameterError
        If ``batch_size`` < 1.
    """
    if batch_size < 1:
        raise ParameterError("batch_size", f"must be >= 1, got {batch_size}")

    def mapper(func: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        items = list(items)
        if not items:
            return []
        batches = [items[i:i + batch_size] for i in range(0, len(items), batch_size)]
        with dask_client(address) as client:
            futures = client.map(functools.partial(apply_all, func), batches, pure=False)
            try:
                results = client.gather(futures)
            finally:
                client.cancel(futures)
        return [r for batch in results for r in batch]

    return mapper


#: Items per Dask task in :func:`dask_map_batches`, at least: Dask's per-task cost
#: (scheduling, a round trip, the section's pickle: ~1-3 ms, and ~5 ms of the client's and
#: scheduler's CPU) is a tenth of a solve. Above that, tasks are sized to give each worker
#: DASK_TASKS_PER_WORKER of them (at most DASK_MAX_BATCH_SIZE items each): enough to balance,
#: few enough that the client and scheduler, which share the machine with the workers on a
#: LocalCluster, stay idle. Measured on the 100 km network (965 solves, 2 workers): batches of
#: 8 / 16 / 32 took 7.6 / 7.4 / 7.2 s with 0.80 / 0.65 / 0.50 s of client CPU.
DASK_BATCH_SIZE = 8
DASK_MAX_BATCH_SIZE = 64
DASK_TASKS_PER_WORKER = 16


def dask_batch_size(n_jobs: int, n_workers: int) -> int:
    """Items per Dask task for ``n_jobs`` items on ``n_workers`` worker threads."""
    per_task = -(-n_jobs // (DASK_TASKS_PER_WORKER * max(1, n_workers)))  # ceil
    return max(DASK_BATCH_SIZE, min(DASK_MAX_BATCH_SIZE, per_task))


def dask_threads(address: Any) -> int:
    """Worker threads of the Dask cluster at ``address`` (an address or a ``distributed.Client``),
    waiting for at least one worker (a cluster still starting up: sized for what is there)."""
    with dask_client(address) as client:
        client.wait_for_workers(1)
        return int(sum(client.nthreads().values()))


def dask_map_batches(batch_func: Callable[[list[T]], list[R]], items: Sequence[T], address: Any, *,
                     progress: Callable[[int], None] | None = None,
                     batch_size: int | None = None) -> list[R]:
    """``batch_func`` over batches of ``items`` on a Dask cluster, results in the items' order.

    ``batch_func(batch) -> list`` (one result per item) runs once per Dask task; the tasks are
    named after it. Batches hold ``batch_size`` items (default :func:`dask_batch_size` for the
    cluster's worker threads, waiting for at least one worker). ``progress(n)`` after each
    finished batch of ``n`` items. On an error the remaining tasks are cancelled.
    """
    from distributed import as_completed as dask_as_completed

    finished: Callable[[Sequence[Any]], Iterator[Any]] = dask_as_completed

    items = list(items)
    with dask_client(address) as client:
        if batch_size is None:
            client.wait_for_workers(1)  # a cluster still starting up: size the batches for what is there
            batch_size = dask_batch_size(len(items), sum(client.nthreads().values()))
        batches = [items[i:i + batch_size] for i in range(0, len(items), batch_size)]
        name = getattr(batch_func, "__name__", "batch")  # the tasks keep batch_func's name
        futures = client.map(functools.partial(single_threaded, batch_func), batches,
                             key=[f"{name}-{uuid.uuid4().hex}" for _ in batches])
        try:
            index = {f.key: i for i, f in enumerate(futures)}
            out: list[list[R] | None] = [None] * len(futures)
            for fut in finished(futures):
                i = index[fut.key]
                out[i] = fut.result()
                if progress:
                    progress(len(batches[i]))
        finally:
            client.cancel(futures)  # on an error, the rest of the run's work is not wanted either
    return [r for batch in out if batch is not None for r in batch]
