"""The temporary local Prefect server of ``trackdeg run`` (no ``PREFECT_API_URL``), started early.

Prefect starts such a server itself when a flow runs without an API (its "ephemeral" mode):
the client imports the whole server application (FastAPI, every route and model: ~3.5 s on the
2-core development VM) only to run it in a subprocess, and starts it only once the flow is
called. :class:`TemporaryServer` runs the *same* server — the command line of Prefect's
``SubprocessASGIServer`` (``uvicorn --factory prefect.server.api.server:create_app`` with
``PREFECT__SERVER_EPHEMERAL=1``: the same app and the same reduced set of services, UI off,
on 127.0.0.1) — without importing it in the client, and ``trackdeg run`` launches it first, so
that the server boots while the command reads its settings, checks the store and the output
folder and imports Prefect and the flow; a thread sends the fresh server its first API request
meanwhile (which took ~1.2 s, later ones ~10 ms). The flow then runs against it as against any
server (``PREFECT_API_URL`` for the run, see :meth:`TemporaryServer.settings`).
:meth:`TemporaryServer.wait` returns how long the command *waited* for it, which ``trackdeg
run`` prints with the server's whole start-up.

At the end :meth:`TemporaryServer.stop` first sends the client's remaining events and log
lines (drains Prefect's event and log workers) and waits until the server has recorded the final
state of every task run of the flow run (:func:`settle`), then stops it with SIGTERM (uvicorn's
graceful shutdown; killed after :data:`STOP_TIMEOUT_S`). The cause of the "Error flushing 1
events (1 to retry, 0 dropped)" tracebacks at the end of a run: task-run states reach the server
as events, which its task-run recorder writes as they arrive; the client sends the last ones at
interpreter exit, and the server, stopped right after, cancels the write in progress (and the
state is lost). With Prefect 3.9.8 a 30-task flow on Prefect's own temporary server logged it in
5 runs of 5; drained and settled first, in none of 10 (5 on this server, 5 on Prefect's). The
event persister is told to write every :data:`EVENT_FLUSH_INTERVAL_S` (Prefect's default, 5 s,
left up to 5 s of events unwritten at the stop).

Nothing here imports Prefect before :meth:`TemporaryServer.launch` has started the process.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: Seconds the server gets to stop gracefully before it is killed.
STOP_TIMEOUT_S = 10.0

#: How long to wait for the client to send its last events and log lines [s].
DRAIN_TIMEOUT_S = 30.0

#: uvicorn's exit code when its port was taken meanwhile (then another port is tried).
PORT_IN_USE_EXIT = 3

#: How long to wait for the server to record every task run's final state before it is stopped [s].
SETTLE_TIMEOUT_S = 15.0

#: The temporary server's event persister writes what it received every this many seconds
#: (Prefect's default: 5 s; what it still holds at the stop is lost, with a logged error).
EVENT_FLUSH_INTERVAL_S = 0.1


def prefect_package_parent() -> Path:
    """The folder that holds the installed ``prefect`` package (found without importing it)."""
    spec = importlib.util.find_spec("prefect")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("prefect is not installed (pip install 'trackdeg[service]')")
    return Path(next(iter(spec.submodule_search_locations))).parent


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: the server gets SIGTERM when ``trackdeg run`` dies (even by SIGKILL)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class TemporaryServer:
    """A Prefect server in a child process, on 127.0.0.1, for one ``trackdeg run``."""

    def __init__(self, log_path: str | os.PathLike[str] | None = None) -> None:
        self.port: int | None = None
        self.process: subprocess.Popen[bytes] | None = None
        self.log_path = Path(log_path) if log_path is not None else None
        self._log: Any = None
        self._launched_at = 0.0
        self._ready_at = 0.0
        self._env: dict[str, str] = {}
        self._ready = threading.Event()
        self._stopping = threading.Event()

    @property
    def api_url(self) -> str:
        """``http://127.0.0.1:<port>/api``."""
        return f"http://127.0.0.1:{self.port}/api"

    def _command(self) -> list[str]:
        return [sys.executable, "-m", "uvicorn", "--app-dir", str(prefect_package_parent()), "--factory",
                "prefect.server.api.server:create_app", "--host", "127.0.0.1", "--port", str(self.port),
                "--log-level", "error", "--lifespan", "on"]

    def launch(self, environment: dict[str, str] | None = None) -> TemporaryServer:
        """Start the server process (do not wait for it). ``environment``: Prefect settings
        for it on top of this process's environment (what Prefect passes its own temporary
        server: ``get_current_settings().to_environment_variables(exclude_unset=True)``)."""
        env = {"PREFECT_SERVER_SERVICES_EVENT_PERSISTER_FLUSH_INTERVAL": str(EVENT_FLUSH_INTERVAL_S),
               **os.environ, **(environment or {}), "PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1",
               "PREFECT__SERVER_FINAL": "1"}
        env.pop("PREFECT_API_URL", None)
        self.port = free_port()
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = self.log_path.open("wb")
        self._env = env
        self.process = self._popen()
        self._launched_at = time.perf_counter()
        threading.Thread(target=self._probe, name="trackdeg-prefect-server-probe", daemon=True).start()
        return self

    def _probe(self) -> None:
        """In a thread, while the caller imports: poll ``/api/health``, then send one API
        request (``/api/hello``): a fresh server's first one took ~1.2 s (its API's lazy set-up),
        later ones ~10 ms. Sets ``_ready`` when both answered."""
        while not self._stopping.is_set():
            if self.healthy():
                try:
                    with urllib.request.urlopen(f"{self.api_url}/hello", timeout=60):  # noqa: S310 - 127.0.0.1
                        pass
                except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
                    continue
                self._ready_at = time.perf_counter()
                self._ready.set()
                return
            time.sleep(0.05)

    def _popen(self) -> subprocess.Popen[bytes]:
        out = self._log if self._log is not None else subprocess.DEVNULL
        return subprocess.Popen(self._command(), env=self._env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL,
                                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def healthy(self) -> bool:
        """True once ``/api/health`` answers 200."""
        try:
            with urllib.request.urlopen(f"{self.api_url}/health", timeout=2) as response:  # noqa: S310 - 127.0.0.1
                return bool(response.status == 200)
        except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
            return False

    @property
    def startup_s(self) -> float | None:
        """Seconds from the launch until it was healthy and had answered its first API request
        (None before)."""
        return self._ready_at - self._launched_at if self._ready_at else None

    def wait(self, timeout_s: float) -> float:
        """Block until the server is ready (healthy, first API request answered); returns the
        seconds this call waited (less than :attr:`startup_s` when the caller did other work
        meanwhile).

        Raises
        ------
        RuntimeError
            If it exits or is not healthy within ``timeout_s`` seconds of its launch.
        """
        if self.process is None:
            raise RuntimeError("the temporary Prefect server was not launched")
        t0 = time.perf_counter()
        while not self._ready.wait(0.05):
            code = self.process.poll()
            if code == PORT_IN_USE_EXIT:  # the port was taken meanwhile: another one
                self.port = free_port()
                self.process = self._popen()
                continue
            if code is not None:
                raise RuntimeError(f"the temporary Prefect server exited with code {code} before it was ready"
                                   + (f" (log: {self.log_path})" if self.log_path else ""))
            if time.perf_counter() - self._launched_at > timeout_s:
                self.stop(drain=False)
                raise RuntimeError(f"the temporary Prefect server was not ready within {timeout_s:.0f} s "
                                   "(PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS)")
        return time.perf_counter() - t0

    @contextlib.contextmanager
    def settings(self) -> Iterator[None]:
        """Prefect's settings point at this server (``PREFECT_API_URL``) inside the block."""
        from prefect.settings import PREFECT_API_URL, temporary_settings

        with temporary_settings(updates={PREFECT_API_URL: self.api_url}):
            yield

    def stop(self, *, drain: bool = True, flow_run_id: Any = None) -> None:
        """Stop the server: with ``drain``, first send the client's last events and log lines
        and wait until the server has recorded them (:func:`settle`, for the flow run
        ``flow_run_id`` if given); then SIGTERM, and SIGKILL after :data:`STOP_TIMEOUT_S`."""
        if drain and self.process is not None and self.process.poll() is None:
            with self.settings():
                settle(flow_run_id)
        self._stopping.set()
        proc, self.process = self.process, None
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None


def drain_client() -> None:
    """Send this process's queued Prefect events and log lines now (drain the event and log
    workers; later use starts new ones)."""
    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker

    EventsWorker.drain_all(timeout=DRAIN_TIMEOUT_S, at_exit=False)
    APILogWorker.drain_all(timeout=DRAIN_TIMEOUT_S, at_exit=False)


def settle(flow_run_id: Any = None, timeout_s: float = SETTLE_TIMEOUT_S) -> bool:
    """Before a server is stopped: :func:`drain_client`, then wait until the server has
    recorded the final state of every task run (of ``flow_run_id``, one id or a list, else of
    every run), then
    one more event-persister interval. Task-run states reach the server as events, which its
    task-run recorder writes one by one; stopping it while it writes cancels the write ("Error
    flushing 1 events" with a traceback, and the state is lost). Returns False on timeout."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (
        FlowRunFilter,
        FlowRunFilterId,
        TaskRunFilter,
        TaskRunFilterState,
        TaskRunFilterStateType,
    )
    from prefect.client.schemas.objects import StateType

    drain_client()
    t0 = time.perf_counter()
    unfinished = [StateType.PENDING, StateType.RUNNING, StateType.SCHEDULED, StateType.PAUSED]
    if flow_run_id is not None and not isinstance(flow_run_id, list | tuple):
        flow_run_id = [flow_run_id]
    flow_filter = FlowRunFilter(id=FlowRunFilterId(any_=list(flow_run_id))) if flow_run_id is not None else None
    settled = False
    with get_client(sync_client=True) as client:
        while time.perf_counter() - t0 < timeout_s:
            if flow_filter is not None:
                runs = client.read_task_runs(flow_run_filter=flow_filter)
                settled = all(r.state is not None and r.state.is_final() for r in runs)
            else:
                settled = not client.read_task_runs(
                    task_run_filter=TaskRunFilter(state=TaskRunFilterState(type=TaskRunFilterStateType(any_=unfinished))),
                    limit=1)
            if settled:
                break
            time.sleep(0.05)
    time.sleep(max(0.0, EVENT_FLUSH_INTERVAL_S + 0.05 - (time.perf_counter() - t0)))
    return settled
