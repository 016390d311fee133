"""``swarm bench sweep``: a sweep of paper runs on 1, then 2 Dask workers."""

from __future__ import annotations

import tempfile
import time

__all__ = ["bench_sweep"]


def bench_sweep(runs: int = 16) -> None:
    """``swarm.sweep`` of ``runs`` whole ``paper`` flights on a LocalCluster of 1, then 2 workers:
    runs per minute of the whole call (the cluster's start and the workers' imports included) and in
    the steady state (the runs' own wall times, summed, over the workers)."""
    from ..sweeps import sweep

    rate = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res = sweep(
                "paper", vary={"noise": [0.0]}, seeds=runs, out=d, workers=workers, progress=False, figure=False
            )
            wall = time.perf_counter() - t0
        busy = sum(r["run_wall_s"] for r in res.rows) / workers
        rate[workers] = runs / wall * 60
        print(
            f"sweep paper, {runs} runs on {workers} worker(s): {wall:.1f} s, {rate[workers]:.1f} runs/min "
            f"(steady state {runs / busy * 60:.1f} runs/min; {len(res.errors)} errors)"
        )
    print(f"sweep speed-up, 2 workers over 1: {rate[2] / rate[1]:.2f}x")
