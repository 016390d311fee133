"""``swarm bench design``: ``swarm.design`` on the built-in designed scenarios."""

from __future__ import annotations

import time

from .. import scenario

__all__ = ["bench_design"]


def bench_design() -> None:
    """``swarm.design`` on the built-in designed scenarios: the whole call (drone model, LP/QP fits,
    timing, the tables validated and pre-flight checked), median of 5 after a warm-up that imports
    cvxpy."""
    from ..api import design  # loads MuJoCo (the drone model) and, when designing, cvxpy

    for name in ("paper_design", "swarm70_design"):
        sc = scenario.load(name)
        t0 = time.perf_counter()
        done = design(sc)
        first = time.perf_counter() - t0
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            design(sc)
            runs.append(time.perf_counter() - t0)
        runs.sort()
        walls = len(sc.corridor.walls) if sc.corridor is not None else 0
        print(
            f"design {name} ({sc.formation.n} agents, {walls} walls, {len(done.schedule.keyframes)} "
            f"keyframes): {runs[2]:.2f} s, median of 5 ({runs[0]:.2f}-{runs[-1]:.2f}); first call in the process "
            f"{first:.2f} s (cvxpy's import included)"
        )
