"""``swarm bench run``: whole scenarios in physics, and ``mj_step`` alone on the same world."""

from __future__ import annotations

import time
from dataclasses import replace

from .. import build, scenario

__all__ = ["bench_run"]


def bench_run(reps: int = 3) -> None:
    """Whole scenarios in physics, median of ``reps``; MuJoCo's ``mj_step`` alone on the same
    world (no tracker, no planner) for comparison."""
    import mujoco

    from ..world.loop import simulate

    for name in ("paper", "swarm70"):
        sc = scenario.load(name)
        simulate(build.make_sim(replace(sc, duration=0.1), visual=False))  # warm-up: loads the compiled kernels
        rtf = []
        for _ in range(reps):
            res = simulate(build.make_sim(sc, visual=False))
            rtf.append(res.metrics["real_time_factor"])
        sim = build.make_sim(sc, visual=False)
        steps = int(round(sc.duration / sc.rates.physics_dt))
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(sim.model, sim.data)
        alone = sc.duration / (time.perf_counter() - t0)
        m, v = res.metrics, sorted(rtf)
        mid = v[len(v) // 2]
        print(
            f"run {name} in physics ({m['n_drones']} drones, no rendering): {sc.duration / mid:.2f} s "
            f"wall for {sc.duration:.0f} s, {mid:.1f}x real time (median of {reps}, {v[0]:.1f}-{v[-1]:.1f}), "
            f"success {m['success']}; mj_step alone on the same world {alone:.1f}x"
        )
