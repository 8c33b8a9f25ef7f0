"""Process-level settings for the solver: the C allocator's thresholds.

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
(``trackdeg.core.model``, ``trackdeg.pipeline.steps``, the flows) never changes the allocator. Dask
workers get the same values from their environment (:func:`malloc_environment`, set for the
``dask-worker`` service in ``docker-compose.yml``): without them the 100 km run's solves on a
one-worker ``LocalCluster`` took 31.8 s, with them 19.8 and 18.3 s (``benchmarks/bench_flow.py
--km 100 --dask-compare``, three runs of this session). Only glibc (Linux) has these knobs;
elsewhere :func:`tune_allocator` does nothing and returns False.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys
from typing import Any

#: glibc mallopt(3) parameter numbers.
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3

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
    params = {"mmap_threshold": _M_MMAP_THRESHOLD, "trim_threshold": _M_TRIM_THRESHOLD, "top_pad": _M_TOP_PAD}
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
