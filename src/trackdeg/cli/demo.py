"""``make demo``: rank the hotspots of the sample network (``data/sample/``) with the
``rank-network`` Prefect flow into a SQLite store under ``out/``, print the top-10 hotspots
and the paths of the run's MCAP and Rerun recordings.

Runs offline with a temporary local Prefect server (``PREFECT_HOME`` = ``.prefect/`` in the
working directory). A second ``make demo`` finds the run in the store (same inputs, same run
key) and reuses the cached solves.
"""

from __future__ import annotations

import time
from pathlib import Path

from trackdeg.cli.run import configure_prefect_environment, print_result, run_network

#: The sample network shipped with the repository.
SAMPLE_DIR = Path(__file__).resolve().parents[3] / "data" / "sample"
#: Where the demo writes its store and recordings (git-ignored).
DEMO_OUT = Path("out")
DEMO_DB_URL = f"sqlite:///{DEMO_OUT / 'demo.db'}"


def main() -> None:
    """Run the demo and print what it did."""
    t0 = time.perf_counter()
    configure_prefect_environment()
    DEMO_OUT.mkdir(parents=True, exist_ok=True)
    print(f"trackdeg demo: ranking the hotspots of {SAMPLE_DIR} into {DEMO_DB_URL}")
    result = run_network(SAMPLE_DIR / "profile.csv", SAMPLE_DIR / "operations.csv", db=DEMO_DB_URL,
                         out=DEMO_OUT, label="make demo")
    print_result(result)
    print(f"demo wall time {time.perf_counter() - t0:.1f} s; replay with: trackdeg replay {result.recordings.rrd}"
          if result.recordings is not None else f"demo wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
