"""One run of a sweep on a worker process, and what the worker keeps between the runs of a sweep.

A worker process lives for the whole sweep, so its compiled kernels load once. Between runs it
also keeps, keyed by their content (never by position in the grid):

* the validated scenario of each cell's tables (the cell's runs differ only by their seed);
* the gains, keyed by the tables they depend on (formation, dynamics, gains, maneuver, t_start,
  duration; and the seed where ``c2 = "auto"`` measures the initial errors' transient);
* the drone model, keyed by its file and the file's modification time;
* the compiled MuJoCo scene, keyed by the corridor, the drone, the start positions and the physics
  step: each run flies a copy of its model (``mj_copyModel``), so a run that changes the
  model's options (the wind on a drone file with its own air) never reaches the next;
* the fused planner's probed matrices, keyed by the closed loop they probe (``swarm.planning.fused``
  keeps them in any process: a new seed's planner has the same closed loop).

A run whose overrides touch one of these rebuilds that one only. Each cache holds the last
``KEEP`` entries. Reuse gives the same numbers as building afresh (the test suite compares a
sweep's rows with single :func:`swarm.fly` runs).
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from .scenario import Scenario
    from .world.loop import SwarmSim

__all__ = ["fly_row", "flatten", "dask_setup", "dask_loggers", "KEEP"]

KEEP = 8  # entries per cache
_CACHES: dict[str, OrderedDict] = {}
_GAIN_TABLES = ("formation", "dynamics", "gains", "maneuver", "t_start", "duration")
_T = TypeVar("_T")


def _kept(kind: str, key: str, make: Callable[[], _T]) -> _T:
    """The cached ``kind`` entry ``key``, made (and the oldest dropped) when missing."""
    cache = _CACHES.setdefault(kind, OrderedDict())
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = make()
    cache[key] = value
    while len(cache) > KEEP:
        cache.popitem(last=False)
    return value


def _digest(obj: object) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()


def flatten(metrics: Mapping, prefix: str = "") -> dict:
    """The scalar metrics (numbers, booleans, strings, None), nested dicts as dotted names; lists dropped."""
    out = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v
    return out


def _scenario(tables: dict, path: str) -> Scenario:
    """The validated scenario of ``tables``; one that asks to be designed (``design = "auto"``) is."""
    from . import scenario as _sc

    def make():
        from .api import design

        sc = _sc.from_tables(copy.deepcopy(tables), Path(path))
        return design(sc) if sc.design is not None else sc

    return _kept("scenario", _digest([path, tables]), make)


def _gains(sc: Scenario, tables: dict):
    from . import build

    key = [tables.get(k) for k in _GAIN_TABLES]
    if sc.initial_error > 0 and sc.gains.c2 is None:  # c2 = "auto" measures the seed's initial errors
        key.append(sc.seed)
    return _kept("gains", _digest([str(sc.path), key]), lambda: build.make_gains(sc))


def _sim(sc: Scenario, tables: dict) -> SwarmSim:
    """The physics loop of ``sc`` (``build.make_sim(sc, visual=False)``) from the kept parts: the
    drone model, the gains and a copy of the compiled scene."""
    from . import build
    from .world.drone import load_drone
    from .world.scene import build_scene

    drone_file = Path(sc.drone)
    drone = _kept("drone", _digest([str(drone_file), drone_file.stat().st_mtime_ns]), lambda: load_drone(sc.drone))
    start = build.start_positions(sc)
    key = _digest(
        [repr(sc.corridor), str(drone.path), drone_file.stat().st_mtime_ns, start.tolist(), sc.rates.physics_dt]
    )
    scene = _kept("scene", key, lambda: build_scene(sc.corridor, drone.path, start, sc.rates.physics_dt, visual=False))
    scene = replace(scene, model=copy.copy(scene.model))  # the run's own model: its options may change
    return build.make_sim(sc, visual=False, gains=_gains(sc, tables), drone=drone, scene=scene)


def fly_row(tables: dict, path: str, seed: int, timeout: float | None) -> dict:
    """One run on a worker: the scenario from ``tables`` (validated, designed if it was), flown with
    ``seed``; its flattened metrics, ``error`` (the exception's type and first line, or "") and
    ``warnings`` (MuJoCo's, one line, or ""). Never raises for a failing run."""
    t0 = time.perf_counter()
    try:
        from .api import flight_of

        sc = replace(_scenario(tables, path), seed=seed)
        result = flight_of(sc, _sim(sc, tables), timeout=timeout)
        row = flatten(result.metrics)
        row["warnings"] = "; ".join(n for n in result.notes if n.startswith("MuJoCo warnings"))
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 - every failure of a run becomes its row
        text = " ".join(str(exc).split())
        row = {"error": f"{type(exc).__name__}: {text}" if text else type(exc).__name__}
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def dask_loggers() -> list:
    """Dask distributed's loggers of this process: its root ``distributed`` (which the loggers
    made later inherit from) and those that exist now, some with levels of their own."""
    import logging

    names = ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]
    return [logging.getLogger(n) for n in names]


def dask_setup(worker) -> None:
    """Dask calls this in each local worker at its start (the cluster preloads this module).

    * A worker ignores Ctrl-C, which a terminal sends its whole process group: the client's own
      interrupt closes the cluster (each worker printed a traceback before).
    * A worker's Dask loggers show their critical messages only. What a run or a worker's death
      has to say comes back as the run's row (``fly_row`` catches a run's errors; a worker that
      dies is a ``KilledWorker`` after its retries), and the errors a local worker logs besides
      are its connections closing under it: the caller's process holds the scheduler and closes
      it a moment before its workers, at the end of a sweep and at a Ctrl-C. On a busy machine
      each could print a traceback after the sweep's last line (a heartbeat that finds the
      scheduler gone, a result the client no longer takes)."""
    import logging
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for logger in dask_loggers():
        logger.setLevel(logging.CRITICAL)
