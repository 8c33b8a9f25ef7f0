"""Peak memory of a command and all its descendants (worker processes, the temporary Prefect
server), sampled every 0.25 s with psutil: ``ru_maxrss`` of one process misses the workers.

    .venv/bin/python benchmarks/peak_tree_rss.py -- .venv/bin/python benchmarks/bench_flow.py --km 1000

Prints two peaks of the summed tree:

- RSS: every process's resident set, summed. Pages that several processes share (the
  Python binary, numpy's and scipy's libraries, the forkserver's pages its workers inherit)
  count once per process, so this overstates the machine's memory use;
- PSS (proportional set size, Linux): each shared page split between its sharers, so the sum
  is the memory the tree really occupies.

and the largest single process (its RSS) with its command line.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

import psutil


def sample(procs: list[psutil.Process]) -> tuple[int, int, int, str]:
    """Summed RSS, summed PSS (RSS where PSS is unavailable), largest RSS and its command."""
    rss = pss = top = 0
    top_cmd = ""
    for p in procs:
        with contextlib.suppress(psutil.Error):  # a worker may exit between the calls
            full = p.memory_full_info()
            rss += full.rss
            pss += getattr(full, "pss", full.rss)
            if full.rss > top:
                top, top_cmd = full.rss, " ".join(p.cmdline())[:100]
    return rss, pss, top, top_cmd


def main() -> None:
    cmd = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    proc = subprocess.Popen(cmd)
    root = psutil.Process(proc.pid)
    peak_rss = peak_pss = peak_one = 0
    peak_one_cmd = ""
    while proc.poll() is None:
        with contextlib.suppress(psutil.Error):
            rss, pss, one, one_cmd = sample([root, *root.children(recursive=True)])
            peak_rss, peak_pss = max(peak_rss, rss), max(peak_pss, pss)
            if one > peak_one:
                peak_one, peak_one_cmd = one, one_cmd
        time.sleep(0.25)
    print(f"peak of the process tree: RSS {peak_rss / 2**20:.0f} MiB, PSS {peak_pss / 2**20:.0f} MiB; "
          f"largest process {peak_one / 2**20:.0f} MiB ({peak_one_cmd}) (exit {proc.returncode})")
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
