"""``swarm bench startup``: where the time of one ``swarm run`` goes, from the command to the saved run.

Each measurement is a fresh process (imports and numba's cache loads happen once a process).
A child process flies ``paper`` and ``swarm70`` the way ``swarm.fly`` does and times each phase:
import, scenario, pre-flight checks, gains, planner build, scene build, compile/cache load (the
time inside numba's compile events: compiling a kernel or loading it from its cache, taken out
of the phase it fell in), the loop, and saving the run. The whole ``swarm run`` process is timed
too, wall clock and CPU (user + sys, which other processes on a shared machine disturb less).

Cold: an empty numba cache and gains cache in a temporary folder for each process
(``NUMBA_CACHE_DIR``, ``SWARM_CACHE_DIR``), the first run after an install. Warm: one such folder,
filled by a first run. Figures are medians over the processes.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["bench_startup", "phase_times", "PHASES"]

PHASES = ("import", "scenario", "preflight", "gains", "planner", "scene", "compile", "loop", "save")
_WARM_REPS, _COLD_REPS = 5, 3
_CHILD = "import sys; from swarm.bench.startup import _child; _child(sys.argv[1], sys.argv[2])"
_RUN = "from swarm.cli import entry; entry()"  # the console script's own entry point


def phase_times(name: str, out: str) -> dict:
    """Fly scenario ``name`` as ``swarm run`` does and save it under ``out``; the seconds of each
    of :data:`PHASES` (this process's first flight: call it in a fresh process)."""
    t0 = time.perf_counter()
    from numba.core import caching, event

    spent = {"compile": 0.0, "depth": 0, "start": 0.0}

    def enter() -> None:
        if spent["depth"] == 0:
            spent["start"] = time.perf_counter()
        spent["depth"] += 1

    def leave() -> None:
        spent["depth"] -= 1
        if spent["depth"] == 0:
            spent["compile"] += time.perf_counter() - spent["start"]

    class _Compiles(event.Listener):  # numba's compile events (a cache load raises none)
        def on_start(self, ev):
            enter()

        def on_end(self, ev):
            leave()

    event.register("numba:compile", _Compiles())
    load = caching.Cache.load_overload

    def timed_load(self, sig, target_context):  # the instrument: loading a kernel from numba's cache
        enter()
        try:
            return load(self, sig, target_context)
        finally:
            leave()

    caching.Cache.load_overload = timed_load  # type: ignore[method-assign]  # the instrument, in this process only
    import numpy as np

    from .. import build, scenario
    from ..api import check_flight
    from ..results import FlightResult
    from ..seeds import stream
    from ..world.drone import load_drone
    from ..world.loop import SwarmSim, simulate
    from ..world.scene import build_scene

    times: dict[str, float] = {}
    mark = [time.perf_counter(), 0.0]

    def done(phase: str) -> None:
        now, inside = time.perf_counter(), spent["compile"] - mark[1]
        times[phase] = now - mark[0] - inside
        mark[0], mark[1] = now, spent["compile"]

    times["import"] = time.perf_counter() - t0
    mark[0] = time.perf_counter()
    sc = scenario.load(name)
    done("scenario")
    check_flight(sc)
    done("preflight")
    gains = build.make_gains(sc)
    done("gains")
    planner = build.make_planner(sc, np.random.default_rng(sc.seed), gains=gains)  # as build.make_sim
    done("planner")
    drone = load_drone(sc.drone)
    start = build.start_positions(sc)
    scene = build_scene(sc.corridor, drone.path, start, sc.rates.physics_dt, visual=False)
    sim = SwarmSim(sc, drone, planner, scene, start, stream(sc.seed, "wind"))
    done("scene")
    flight = simulate(sim)
    done("loop")
    FlightResult(scenario=sc, metrics=flight.metrics, log=flight.log, notes=tuple(sim.scene.notes)).save(out)
    done("save")
    times["compile"] = spent["compile"]
    return times


def _child(name: str, out: str) -> None:
    print(json.dumps(phase_times(name, out)))


def _process(code: str, args: list[str], env: dict) -> tuple[float, float, str]:
    """(wall s, CPU s, stdout) of one Python process running ``code`` with ``args``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise RuntimeError(f"bench startup: {' '.join(args)} failed: {res.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, res.stdout


def _median(values) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2


def _caches(root: Path) -> dict:
    return {**os.environ, "NUMBA_CACHE_DIR": str(root / "numba"), "SWARM_CACHE_DIR": str(root / "swarm")}


def _measure(name: str, cold: bool, reps: int, work: Path) -> tuple[dict, list, list]:
    """Median phases, and the whole processes' (wall, CPU) of ``reps`` runs of ``name``."""
    phases, whole = [], []
    warm_env = _caches(work / "warm")
    if not cold:
        _process(_RUN, ["run", name, "--quiet", "--out", str(work / "out")], warm_env)  # fill the caches
    for r in range(reps):
        env = _caches(work / f"cold-{name}-{r}-phases") if cold else warm_env
        _, _, text = _process(_CHILD, [name, str(work / "out")], env)
        phases.append(json.loads(text.strip().splitlines()[-1]))
        env = _caches(work / f"cold-{name}-{r}-whole") if cold else warm_env
        wall, cpu, _ = _process(_RUN, ["run", name, "--quiet", "--out", str(work / "out")], env)
        whole.append((wall, cpu))
    return {k: _median(p[k] for p in phases) for k in PHASES}, [w for w, _ in whole], [c for _, c in whole]


def bench_startup() -> None:
    """Print the phases of ``swarm run`` (paper, swarm70), cold and warm, and ``import swarm``."""
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        env = _caches(work / "warm")
        imp = [
            float(
                _process("import time; t = time.perf_counter(); import swarm; print(time.perf_counter() - t)", [], env)[
                    2
                ]
            )
            for _ in range(_WARM_REPS)
        ]
        whole_imp = [_process("import swarm", [], env)[0] for _ in range(_WARM_REPS)]
        print(
            f"import swarm: {_median(imp) * 1e3:.0f} ms in the process, {_median(whole_imp):.2f} s the whole "
            f"process (median of {_WARM_REPS})"
        )
        for name in ("paper", "swarm70"):
            for cold in (False, True):
                reps = _COLD_REPS if cold else _WARM_REPS
                med, walls, cpus = _measure(name, cold, reps, work)
                label = "cold (empty numba and gains caches)" if cold else "warm"
                print(
                    f"swarm run {name}, {label}, median of {reps}: whole process {_median(walls):.2f} s wall "
                    f"({min(walls):.2f}-{max(walls):.2f}), {_median(cpus):.2f} s CPU"
                )
                print("  " + ", ".join(f"{k} {med[k]:.2f}" for k in PHASES) + f"; sum {sum(med.values()):.2f} s")
