"""Benchmarks (commands, not tests): ``swarm bench planner|physics|run|render|design|sweep``.

Each benchmark imports its layer when it runs: ``bench render`` must choose the GL back-end
before anything imports MuJoCo, which the world layer does at import.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import build, scenario
from .planning.dynamics import Integrator, design_gains
from .planning.formation import follower_matrix
from .planning.lattice import lattice_formation
from .planning.maneuver import Keyframe, Schedule
from .planning.planner import Planner, PlannerConfig
from .threads import single_blas_thread

__all__ = ["cli_bench"]


def _machine() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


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
        r, nb, leaders, w = lattice_formation(n)
        fm = follower_matrix(r, nb, leaders, weights=w)
        ag = Integrator.positions(4)
        g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=3.0, c2=50.0, law="follower")
        keys = [Keyframe(0.0, 1.0, np.eye(3), np.array([6.0, 0, 0]), r[list(fm.leaders)])]
        x0 = np.hstack([r, np.zeros((n, 9))])
        p = Planner(fm, ag, g, Schedule(keys, [0, 0, 0], 4), x0, PlannerConfig(law="follower", dt=1e-3))
        p.step()  # warm-up
        t0 = time.perf_counter()
        p.simulate(2.0, log_every=1000)
        wall = time.perf_counter() - t0
        print(f"planner lattice ({n} agents, m=4, law follower, 2 s at 1 ms): {wall:.2f} s wall, "
              f"{2 / wall:.2f}x real time, {wall / 2000 / n * 1e6:.2f} us per agent-step")


def bench_physics() -> None:
    import mujoco
    from .world.drone import load_drone
    from .world.state import DroneState
    from .world.scene import build_scene
    from .world.tracker import Reference, Tracker
    dm = load_drone(scenario.ASSETS / "quadrotor.xml")
    base = None
    for n in (7, 70, 700):
        side = int(np.ceil(np.sqrt(n)))
        pos = np.array([[2.0 * (i % side), 2.0 * (i // side), 2.0] for i in range(n)])
        scene = build_scene(None, dm.path, pos, 0.002)
        d = mujoco.MjData(scene.model)
        tr, st = Tracker(dm, n), DroneState(scene)
        z = np.zeros((n, 3))
        ref = Reference(pos=pos, vel=z, acc=z, jerk=z, yaw=np.zeros(n))
        tr(*st.read(d), ref)  # warm-up: loads the compiled tracker
        steps = max(200, 20000 // n)
        with single_blas_thread():
            t0 = time.perf_counter()
            for _ in range(steps):
                p, v, r, w = st.read(d)
                scene.apply_thrusts(d, tr(p, v, r, w, ref))
                mujoco.mj_step(scene.model, d)
            per = (time.perf_counter() - t0) / steps
        base = base or per / n
        print(f"physics+tracker N={n:4d}: {per * 1e3:.3f} ms/step, {per / n * 1e6:.2f} us per drone-step "
              f"({per / n / base:.2f}x of N=7), {0.002 / per:.1f}x real time at 2 ms")


def bench_run(reps: int = 3) -> None:
    """Whole scenarios in physics, median of ``reps``; MuJoCo's ``mj_step`` alone on the same
    world (no tracker, no planner) for comparison."""
    import mujoco
    from .world.loop import simulate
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
        print(f"run {name} in physics ({m['n_drones']} drones, no rendering): {sc.duration / v[len(v) // 2]:.2f} s "
              f"wall for {sc.duration:.0f} s, {v[len(v) // 2]:.1f}x real time (median of {reps}, {v[0]:.1f}-{v[-1]:.1f}), "
              f"success {m['success']}; mj_step alone on the same world {alone:.1f}x")


def bench_sweep(runs: int = 16) -> None:
    """``swarm.sweep`` of ``runs`` whole ``paper`` flights on a LocalCluster of 1, then 2 workers:
    runs per minute of the whole call (the cluster's start and the workers' imports included) and in
    the steady state (the runs' own wall times, summed, over the workers)."""
    from .sweeps import sweep
    rate = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res = sweep("paper", vary={"noise": [0.0]}, seeds=runs, out=d, workers=workers, progress=False,
                        figure=False)
            wall = time.perf_counter() - t0
        busy = sum(r["run_wall_s"] for r in res.rows) / workers
        rate[workers] = runs / wall * 60
        print(f"sweep paper, {runs} runs on {workers} worker(s): {wall:.1f} s, {rate[workers]:.1f} runs/min "
              f"(steady state {runs / busy * 60:.1f} runs/min; {len(res.errors)} errors)")
    print(f"sweep speed-up, 2 workers over 1: {rate[2] / rate[1]:.2f}x")


def bench_render() -> None:
    from .media.gl import select_gl
    gl = select_gl("auto")
    from .media.render import render_scenario, visibility_lines  # after select_gl: it loads the world
    sc = scenario.load("paper")
    for w, h, quality in ((640, 360, "fast"), (1280, 720, "fast"), (640, 360, "high")):
        runs = []
        for _ in range(3):  # this VM is noisy: the median of three clips
            with tempfile.TemporaryDirectory() as d:
                runs.append(render_scenario(sc, Path(d) / "b.mp4", make_sim=build.make_sim, width=w, height=h, fps=30, quality=quality,
                                            duration=10.0, progress=False))
        steady = sorted(r["fps_steady"] for r in runs)
        mid = sorted(runs, key=lambda r: r["fps_steady"])[1]
        print(f"render {quality} {w}x{h} ({gl}), 10 s clip: {steady[1]:.1f} frames/s steady, median of 3 "
              f"({steady[0]:.1f}-{steady[2]:.1f}; {mid['fps_rendered']:.1f} with the {mid['startup_s']:.1f} s worker "
              f"start-up; physics, encoding and visibility measure included)")
    for camera in ("chase", "opening"):  # the whole demo: its time, and what each view showed
        with tempfile.TemporaryDirectory() as d:
            res = render_scenario(sc, Path(d) / "demo.mp4", make_sim=build.make_sim, camera=camera, width=1280, height=720, fps=30,
                                  progress=False)
        print(f"render whole paper demo, {camera}, 1280x720 30 fps ({res['frames']} frames): "
              f"{res['wall_time_s']:.1f} s wall")
        for line in visibility_lines(res["visibility"], res["measure_every"]):
            print(f"  {line}")


def bench_design() -> None:
    """``swarm.design`` on the built-in designed scenarios: the whole call (drone model, LP/QP fits,
    timing, the tables validated and pre-flight checked), median of 5 after a warm-up that imports
    cvxpy."""
    from .api import design  # loads MuJoCo (the drone model) and, when designing, cvxpy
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
        print(f"design {name} ({sc.formation.n} agents, {len(sc.corridor.walls)} walls, {len(done.schedule.keyframes)} "
              f"keyframes): {runs[2]:.2f} s, median of 5 ({runs[0]:.2f}-{runs[-1]:.2f}); first call in the process "
              f"{first:.2f} s (cvxpy's import included)")


def cli_bench(args) -> int:
    print(f"machine: {_machine()}")
    {"planner": bench_planner, "physics": bench_physics, "run": bench_run, "render": bench_render,
     "design": bench_design, "sweep": bench_sweep}[args.what]()
    return 0
