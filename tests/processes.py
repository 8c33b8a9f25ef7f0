"""Real processes for the end-to-end tests (``test_service``, ``test_dask_cluster``): each is
started in a session of its own with its output in a log file, and stopped by PID with every
descendant (SIGTERM, then SIGKILL), newest first, pass or fail."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest


def process_environment(prefect_home: Path) -> dict[str, str]:
    """This process's environment for a started process: no ``PREFECT_*``, ``TRACKDEG_*`` or
    ``DASK_*`` settings of the caller, telemetry off, one BLAS thread, unbuffered output and its
    own ``PREFECT_HOME``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "TRACKDEG_", "DASK_"))}
    env.update({"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1", "RERUN_ANALYTICS": "0",
                "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                "PYTHONUNBUFFERED": "1", "PREFECT_HOME": str(prefect_home)})
    return env


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def kill_tree(pid: int, sig: int = signal.SIGKILL) -> list[Any]:
    """Send ``sig`` to ``pid`` and every descendant (children of a Prefect worker run in their
    own session, so a process group is not enough); returns the ``psutil.Process`` es signalled."""
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []
    for p in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.send_signal(sig)
    return procs


@dataclass
class Started:
    """One started process and its log."""

    name: str
    proc: subprocess.Popen[bytes]
    log: Path


class Processes:
    """Every process a test starts; :meth:`stop_all` ends them by PID (SIGTERM, then SIGKILL),
    descendants included, newest first."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        logs.mkdir(parents=True, exist_ok=True)
        self.started: list[Started] = []

    def start(self, name: str, argv: list[str], env: Mapping[str, str], cwd: Path | None = None) -> Started:
        """Start ``argv`` in a new session, in ``cwd`` (default: the log folder), output to ``NAME.log``."""
        log = self.logs / f"{name}.log"
        with log.open("wb") as f:
            proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=dict(env), cwd=cwd or self.logs,
                                    start_new_session=True)
        started = Started(name, proc, log)
        self.started.append(started)
        return started

    def tail(self, name: str | None = None, lines: int = 40) -> str:
        """The last ``lines`` of the logs (of the process ``name`` only, if given)."""
        out = []
        for s in self.started:
            if name is None or s.name == name:
                text = s.log.read_text(errors="replace").splitlines()[-lines:]
                out.append(f"----- {s.name} (pid {s.proc.pid}, rc {s.proc.poll()}) -----\n" + "\n".join(text))
        return "\n".join(out)

    def kill(self, started: Started) -> None:
        """SIGKILL a process and its descendants now (a crash)."""
        kill_tree(started.proc.pid, signal.SIGKILL)
        started.proc.wait(timeout=30)

    def stop_all(self) -> None:
        """SIGTERM every process and its descendants, newest first; SIGKILL what is left after 10 s."""
        import psutil

        for s in reversed(self.started):
            family = kill_tree(s.proc.pid, signal.SIGTERM)
            _, alive = psutil.wait_procs(family, timeout=10)
            for p in alive:
                with contextlib.suppress(psutil.NoSuchProcess):
                    p.kill()
            psutil.wait_procs(alive, timeout=10)
            with contextlib.suppress(subprocess.TimeoutExpired):
                s.proc.wait(timeout=10)


def wait_for(what: str, check: Callable[[], Any], processes: Processes, timeout: float, *,
             interval: float = 0.25, vital: tuple[str, ...] | None = None) -> Any:
    """Poll ``check`` until it returns something truthy; fail with the logs after ``timeout`` [s],
    or as soon as a vital process exits (those whose name starts with a prefix of ``vital``;
    every process where ``vital`` is None)."""
    deadline = time.monotonic() + timeout
    last: Any = None
    while time.monotonic() < deadline:
        for s in processes.started:
            if s.proc.poll() is not None and (vital is None or s.name.startswith(vital)):
                pytest.fail(f"{s.name} exited while waiting for {what}:\n{processes.tail(s.name)}")
        try:
            last = check()
        except Exception as exc:  # not up yet
            last = exc
        else:
            if last:
                return last
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what} (last: {last!r})\n{processes.tail()}")
