"""``swarm bench physics``: MuJoCo and the trackers alone, 7 to 700 drones."""

from __future__ import annotations

import time

import numpy as np

from .. import scenario
from ..threads import single_blas_thread

__all__ = ["bench_physics"]


def hover_rig(positions: np.ndarray, dt: float, visual: bool = True):
    """N F450s hovering at ``positions`` (N, 3) in an empty world: (scene, data, tracker, state,
    reference), the compiled tracker loaded."""
    import mujoco

    from ..world.drone import load_drone
    from ..world.scene import build_scene
    from ..world.state import DroneState
    from ..world.tracker import Reference, Tracker

    dm = load_drone(scenario.ASSETS / "quadrotor.xml")
    n = len(positions)
    scene = build_scene(None, dm.path, positions, dt, visual=visual)
    d = mujoco.MjData(scene.model)
    tr, st = Tracker(dm, n), DroneState(scene)
    z = np.zeros((n, 3))
    ref = Reference(pos=positions, vel=z, acc=z, jerk=z, yaw=np.zeros(n))
    tr(*st.read(d), ref)  # warm-up: loads the compiled tracker
    return scene, d, tr, st, ref


def bench_physics() -> None:
    import mujoco

    base = None
    for n in (7, 70, 700):
        side = int(np.ceil(np.sqrt(n)))
        pos = np.array([[2.0 * (i % side), 2.0 * (i // side), 2.0] for i in range(n)])
        scene, d, tr, st, ref = hover_rig(pos, 0.002)
        steps = max(200, 20000 // n)
        with single_blas_thread():
            t0 = time.perf_counter()
            for _ in range(steps):
                p, v, r, w = st.read(d)
                scene.apply_thrusts(d, tr(p, v, r, w, ref))
                mujoco.mj_step(scene.model, d)
            per = (time.perf_counter() - t0) / steps
        base = base or per / n
        print(
            f"physics+tracker N={n:4d}: {per * 1e3:.3f} ms/step, {per / n * 1e6:.2f} us per drone-step "
            f"({per / n / base:.2f}x of N=7), {0.002 / per:.1f}x real time at 2 ms"
        )
