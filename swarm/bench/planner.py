"""``swarm bench planner``: the planner alone, the paper and lattices of 70 and 700 agents."""

from __future__ import annotations

import time

import numpy as np

from .. import build, scenario
from ..planning.dynamics import Integrator, design_gains
from ..planning.formation import follower_matrix
from ..planning.lattice import lattice_formation
from ..planning.maneuver import Keyframe, Schedule
from ..planning.planner import Planner, PlannerConfig

__all__ = ["bench_planner", "lattice_planner"]


def lattice_planner(n: int, dt: float) -> Planner:
    """The planner of the n-agent tetrahedral lattice (m = 4, law follower, c2 = 50) flying at
    6 m/s along x, one step taken (the compiled kernels loaded)."""
    r, nb, leaders, w = lattice_formation(n)
    fm = follower_matrix(r, nb, leaders, weights=w)
    ag = Integrator.positions(4)
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=3.0, c2=50.0, law="follower")
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.array([6.0, 0, 0]), r[list(fm.leaders)])]
    x0 = np.hstack([r, np.zeros((n, 9))])
    p = Planner(fm, ag, g, Schedule(keys, [0, 0, 0], 4), x0, PlannerConfig(law="follower", dt=dt))
    p.step()  # warm-up
    return p


def bench_planner() -> None:
    sc = scenario.load("paper")
    for dt in (1e-3, 4e-3):
        pl = build.make_planner(sc, np.random.default_rng(0), dt=dt)
        pl.step()  # warm-up: loads the compiled kernels (a one-off per process)
        t0 = time.perf_counter()
        pl.simulate(pl.t + 20.0, log_every=1000)
        w = time.perf_counter() - t0
        print(f"planner paper (7 agents, m=4, 20 s at {dt * 1e3:.0f} ms): {w:.2f} s wall, {20 / w:.1f}x real time")
    for n in (70, 700):
        p = lattice_planner(n, 1e-3)
        t0 = time.perf_counter()
        p.simulate(2.0, log_every=1000)
        wall = time.perf_counter() - t0
        print(
            f"planner lattice ({n} agents, m=4, law follower, 2 s at 1 ms): {wall:.2f} s wall, "
            f"{2 / wall:.2f}x real time, {wall / 2000 / n * 1e6:.2f} us per agent-step"
        )
