"""``swarm bench scale``: cost per drone-step against N = 7, 70, 300, 1,000, physics and planner alone.

Physics: the world a run flies (``build_scene(visual=False)``, the thrust mode a run of N drones
gets), N drones hovering on a grid 2 m apart, every step the state read, the trackers, the
thrusts and ``mj_step``, and every 10th step (the default log rate) the least inter-drone distance.
Planner: the tetrahedral lattice of N agents (:func:`swarm.planning.lattice.lattice_formation`),
m = 4, law ``follower``, at the scenarios' 4 ms step. Each figure is the median of three
repeats in one process; the figure of cost per drone-step against N goes to
``renders/figures/scale.png``.
"""

from __future__ import annotations

import time

import numpy as np

from ..io import atomic_path
from ..threads import single_blas_thread

__all__ = ["bench_scale", "SIZES", "FIGURE"]

SIZES = (7, 70, 300, 1000)
FIGURE = "renders/figures/scale.png"
REPEATS = 3
PHYSICS_DT, PLANNER_DT, LOG_EVERY = 0.002, 0.004, 10


def _median(run, repeats: int = REPEATS) -> float:
    return float(np.median([run() for _ in range(repeats)]))


def physics_step(n: int) -> tuple[float, str]:
    """(s per physics step, thrust mode) for n hovering drones: state, trackers, thrusts, mj_step."""
    import mujoco

    from ..nearby import nearest_distance
    from .physics import hover_rig

    side = int(np.ceil(np.cbrt(n)))
    idx = np.arange(n)
    pos = np.column_stack([2.0 * (idx % side), 2.0 * (idx // side % side), 3.0 + 2.0 * (idx // side**2)])
    scene, d, tr, st, ref = hover_rig(pos, PHYSICS_DT, visual=False)
    scene.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)  # as the loop does
    steps = max(100, 40000 // n)

    def run() -> float:
        t0 = time.perf_counter()
        for k in range(steps):
            p, v, r, w = st.read(d)
            scene.apply_thrusts(d, tr(p, v, r, w, ref))
            mujoco.mj_step(scene.model, d)
            if k % LOG_EVERY == 0:
                nearest_distance(d.qpos[st.qp[:, :3]])
        return (time.perf_counter() - t0) / steps

    return _median(run), scene.thrust_mode


def planner_step(n: int) -> float:
    """s per planner step of the n-agent lattice (m = 4, law follower, 4 ms)."""
    from .planner import lattice_planner

    p = lattice_planner(n, PLANNER_DT)
    steps = max(100, 100000 // n)

    def run() -> float:
        t0 = time.perf_counter()
        p.simulate(p.t + steps * PLANNER_DT, log_every=steps)
        return (time.perf_counter() - t0) / steps

    return _median(run)


def bench_scale() -> None:
    """Print the table of us per drone-step and real-time factors, and write the figure."""
    rows = []
    with single_blas_thread():
        for n in SIZES:
            phys, mode = physics_step(n)
            plan = planner_step(n)
            rows.append((n, mode, phys, plan))
    at70 = rows[[r[0] for r in rows].index(70)]
    base = {2: float(at70[2]) / 70, 3: float(at70[3]) / 70}
    print(f"scale (median of {REPEATS}; physics at {PHYSICS_DT * 1e3:g} ms, planner at {PLANNER_DT * 1e3:g} ms)")
    print(
        f"{'N':>5}  {'thrusts':8}  {'physics us/drone-step':>21}  {'vs N=70':>7}  {'real time':>9}  "
        f"{'planner us/agent-step':>21}  {'vs N=70':>7}  {'real time':>9}"
    )
    for n, mode, phys, plan in rows:
        print(
            f"{n:5d}  {mode:8}  {phys / n * 1e6:21.2f}  {phys / n / base[2]:7.2f}  {PHYSICS_DT / phys:8.1f}x  "
            f"{plan / n * 1e6:21.2f}  {plan / n / base[3]:7.2f}  {PLANNER_DT / plan:8.1f}x"
        )
    _figure(rows)
    print(f"wrote {FIGURE}")


def _figure(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r[0] for r in rows])
    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=100)
    ax.plot(n, [r[2] / r[0] * 1e6 for r in rows], "o-", label=f"physics (MuJoCo + trackers, {PHYSICS_DT * 1e3:g} ms)")
    ax.plot(n, [r[3] / r[0] * 1e6 for r in rows], "s-", label=f"planner alone (m = 4, {PLANNER_DT * 1e3:g} ms)")
    ax.set_xscale("log")
    ax.set_ylim(bottom=0)
    ax.set_xticks(n, [str(v) for v in n])
    ax.set_xlabel("drones N")
    ax.set_ylabel("us per drone-step")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(FIGURE) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
