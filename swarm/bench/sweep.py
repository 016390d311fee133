"""``swarm bench sweep``: a sweep of paper runs on 1, then 2 Dask workers, each in a fresh process."""

from __future__ import annotations

import json
import subprocess
import sys

__all__ = ["bench_sweep"]

# one sweep in its own interpreter, as `swarm sweep` runs: the workers' server starts with it
_CHILD = """
import json, sys, tempfile, time
from swarm.sweeps import sweep
if __name__ == "__main__":
    runs, workers = int(sys.argv[1]), int(sys.argv[2])
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = sweep("paper", vary={"noise": [0.0]}, seeds=runs, out=d, workers=workers, progress=False, figure=False)
        wall = time.perf_counter() - t0
    print(json.dumps([wall, sum(r["run_wall_s"] for r in res.rows), len(res.errors)]))
"""


def bench_sweep(runs: int = 16) -> None:
    """``swarm.sweep`` of ``runs`` whole ``paper`` flights on a LocalCluster of 1, then 2 workers,
    each sweep in a fresh process: runs per minute of the whole call (the cluster's start and the
    workers' imports included) and in the steady state (the runs' own wall times, summed, over the
    workers)."""
    rate = {}
    for workers in (1, 2):
        done = subprocess.run(
            [sys.executable, "-c", _CHILD, str(runs), str(workers)], capture_output=True, text=True, check=True
        )
        wall, run_s, errors = json.loads(done.stdout.splitlines()[-1])
        busy = run_s / workers
        rate[workers] = runs / wall * 60
        print(
            f"sweep paper, {runs} runs on {workers} worker(s): {wall:.1f} s, {rate[workers]:.1f} runs/min "
            f"(steady state {runs / busy * 60:.1f} runs/min; {errors} errors)"
        )
    print(f"sweep speed-up, 2 workers over 1: {rate[2] / rate[1]:.2f}x")
