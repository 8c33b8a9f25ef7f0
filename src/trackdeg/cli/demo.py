"""``make demo``: rank the hotspots of the sample network (``data/sample/``) with the
``rank-network`` Prefect flow into the store every other command reads by default
(``TRACKDEG_DB_URL``, else ``sqlite:///trackdeg.db`` in the working directory), so a plain
``trackdeg hotspots``, ``trackdeg worklist`` or ``trackdeg report --html`` afterwards shows the
run; print the top-10 hotspots, the store, the paths of the run's MCAP and Rerun recordings
(under ``out/``) and those next commands.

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
#: Where the demo writes its recordings (git-ignored); the store is the default one.
DEMO_OUT = Path("out")


def main() -> None:
    """Run the demo and print what it did."""
    t0 = time.perf_counter()
    configure_prefect_environment()
    DEMO_OUT.mkdir(parents=True, exist_ok=True)
    from trackdeg.io.settings import mask_url, resolve_db_url

    db_url = resolve_db_url(None)  # the store a plain `trackdeg hotspots` reads
    print(f"trackdeg demo: ranking the hotspots of {SAMPLE_DIR} into {mask_url(db_url)}")
    result = run_network(SAMPLE_DIR / "profile.csv", SAMPLE_DIR / "operations.csv", db=db_url,
                         out=DEMO_OUT, label="make demo")
    print_result(result)
    print(f"store: {mask_url(db_url)} (run {result.run_id}); next: trackdeg hotspots, trackdeg worklist, "
          f"trackdeg report --html --out {DEMO_OUT}")
    print(f"demo wall time {time.perf_counter() - t0:.1f} s; replay with: trackdeg replay {result.recordings.rrd}"
          if result.recordings is not None else f"demo wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
