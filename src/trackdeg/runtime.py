"""Process-level settings that make the solver fast: the C allocator's thresholds.

The solver's frequency-node batches are numpy temporaries of 0.1-20 MB. With glibc's default
thresholds many of them are a fresh ``mmap`` (or grow and trim the heap top), so the kernel
zero-fills and page-faults them on every use. On the development VM (page faults are dear in
a VM) single kernel steps ran 1.5-4x faster with the settings below, and whole solves 10-20 %
faster for the nominal hotspot (three alternating runs: 11.0-11.4 ms -> 8.9-10.7 ms) and
within noise for a 60-support measured period (``benchmarks/bench_solver.py --allocator
default`` against the default ``tuned``; see docs/PERFORMANCE.md). :func:`tune_allocator`
keeps such blocks on the heap and the heap's top pages mapped:

- ``M_MMAP_THRESHOLD`` = 32 MiB: blocks below it come from the heap (default 128 KiB,
  adapted up to 32 MiB only after a block of that size was freed);
- ``M_TOP_PAD`` = 64 MiB: extra heap obtained per ``brk`` and kept when trimming;
- ``M_TRIM_THRESHOLD`` = 128 MiB: free memory at the heap top before it is given back.

The cost is memory: a process keeps up to ~128 MiB of freed heap per malloc arena. It is a
process-wide setting, so the library never applies it on import: the ``trackdeg`` command,
the solver's worker processes and the benchmarks call it. Only glibc (Linux) has these
knobs; elsewhere :func:`tune_allocator` does nothing and says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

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


def tune_allocator(mmap_threshold: int = MMAP_THRESHOLD, top_pad: int = TOP_PAD,
                   trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Set glibc's malloc thresholds for this process (see the module docstring) [bytes].

    Returns True if they were set (Linux with glibc), False where the C library has no
    ``mallopt`` (macOS, Windows, musl): nothing changes there.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = all(mallopt(param, int(value)) == 1 for param, value in (
        (_M_MMAP_THRESHOLD, mmap_threshold), (_M_TRIM_THRESHOLD, trim_threshold), (_M_TOP_PAD, top_pad)))
    if ok:
        _applied.update(mmap_threshold=mmap_threshold, top_pad=top_pad, trim_threshold=trim_threshold)
    return ok


def allocator_settings() -> dict[str, int]:
    """What :func:`tune_allocator` set in this process (empty if it was not called or failed)."""
    return dict(_applied)
