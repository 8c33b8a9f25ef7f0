"""Peak resident memory of a command and all its descendants (worker processes included),
sampled every 0.2 s with psutil: ``ru_maxrss`` of one process misses the forkserver workers.

    .venv/bin/python benchmarks/peak_tree_rss.py -- .venv/bin/python benchmarks/bench_flow.py --km 1000
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

import psutil


def main() -> None:
    cmd = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    proc = subprocess.Popen(cmd)
    root = psutil.Process(proc.pid)
    peak = 0
    while proc.poll() is None:
        try:
            procs = [root, *root.children(recursive=True)]
            rss = 0
            for p in procs:
                with contextlib.suppress(psutil.Error):  # a worker may exit between the calls
                    rss += p.memory_info().rss
            peak = max(peak, rss)
        except psutil.Error:
            pass
        time.sleep(0.2)
    print(f"peak RSS of the process tree: {peak / 2**20:.0f} MiB (exit {proc.returncode})")
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
