"""Reading a scenario: a file (or its tables) -> a validated :class:`.model.Scenario`."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from . import motion, tables
from .checks import MAX_SPEED, MAX_STEPS, Check
from .model import Scenario
from .overrides import apply_override
from .paths import read_toml, resolve
from .reader import Reader

__all__ = ["load", "from_tables", "read"]


def load(name_or_path: str | os.PathLike | None = None, overrides: Mapping[str, object] | None = None) -> Scenario:
    """Load and validate a scenario by built-in name or path.

    ``overrides`` maps keys written as the validation messages write them (``"noise"``,
    ``"dynamics.order"``, ``"world.corridor.wall[0].opening[0].width"``) to values; they are
    applied to the file's tables before validation, so they pass the same checks.
    """
    path = resolve(name_or_path)
    data = read_toml(path)
    for key, value in (overrides or {}).items():
        apply_override(data, key, value, str(path))
    return from_tables(data, path)


def from_tables(data: dict, path: Path) -> Scenario:
    """Validate the TOML tables ``data`` of the scenario file ``path`` (messages and relative
    paths refer to it), as :func:`load` does after reading the file."""
    return read(Reader(str(path), data), path)


def _design_requested(data: dict) -> bool:
    mv = data.get("maneuver")
    return isinstance(mv, dict) and "design" in mv


def read(root: Reader, path: Path) -> Scenario:
    """The scenario in ``root``'s tables, table by table, then the rules across tables."""
    from . import disturbance_table, world_table  # the world's dataclasses: with the first read, not on import

    data = root.table
    head = tables.header(root, path, _design_requested(data))
    fm, nominal = tables.formation(root.sub("formation", required=True, doc="the nominal formation and its graph"))
    agent, law, initial_error = tables.dynamics(
        root.sub("dynamics", required=True, doc="the agents' dynamics and the followers' law")
    )
    gains = tables.gains(root.sub("gains", doc="the controller's gains"), agent.m)
    schedule, design = motion.maneuver(
        root.sub("maneuver", required=True, doc="the leaders' maneuver"), fm, nominal, agent.m, head["t_start"]
    )
    world = world_table.world(root.sub("world", doc="the physical world: scale, start, drone, corridor"), path)
    rates = tables.rates(root.sub("rates", doc="the simulation's time steps"))
    success = tables.success(root.sub("success", doc="what a passing run must meet"))
    disturbance = disturbance_table.disturbance(
        root.sub("disturbance", doc="disturbances in physics; the tracker never sees them"),
        fm.n,
        law,
        rates,
        world["altitude"],
    )
    root.finish()
    _within_bounds(root, head, world, rates, disturbance)
    _speeds_within_bounds(root, schedule, world["length_scale"])
    motion.maneuver_covers_the_run(root, schedule, head["t_start"], head["duration"])
    motion.no_collocated_agents(root, fm, schedule, head["t_start"], head["duration"])
    return Scenario(
        **head,
        formation=fm,
        agent=agent,
        law=law,
        gains=gains,
        schedule=schedule,
        initial_error=initial_error,
        **world,
        rates=rates,
        success=success,
        disturbance=disturbance,
        source=data,
        design=design,
    )


def _within_bounds(root: Reader, head: dict, world: dict, rates, disturbance) -> None:
    """The rules across tables: a run of at least one planner step and at most ``MAX_STEPS``
    physics steps, and every motor fault within the flight (from the take-off to the end)."""
    t0, t1 = head["t_start"] - world["takeoff_time"], head["t_start"] + head["duration"]
    if 0 < head["duration"] < rates.planner_dt:  # nothing to plan, fly or log (0: the design computes it)
        raise root.err(
            "duration",
            f"{head['duration']:g} s is shorter than one planner step (rates.planner_dt = {rates.planner_dt:g} s)",
        )
    steps = (head["duration"] + world["takeoff_time"]) / rates.physics_dt
    if steps > MAX_STEPS:
        raise root.err(
            "rates.physics_dt",
            f"{steps:.3g} physics steps for the run: at most {MAX_STEPS:.3g} (a longer step or a shorter duration)",
        )
    dr = root.sub("disturbance", doc="disturbances in physics; the tracker never sees them")
    for i, f in enumerate(disturbance.motor_faults):
        dr.require(
            f"motor_fault[{i}].t",
            f.t,
            Check(
                "within the flight",
                lambda v: t0 <= v <= t1,
                f"must be within the flight, {t0:g} .. {t1:g} s (t_start - takeoff_time .. t_start + duration)",
            ),
        )


def _speeds_within_bounds(root: Reader, schedule, length_scale: float) -> None:
    """Every keyframe's velocity, in the world (length_scale times paper units/s), at most ``MAX_SPEED``."""
    for i, k in enumerate(schedule.keyframes):
        speed = length_scale * float(np.linalg.norm(k.velocity))
        if speed > MAX_SPEED:
            raise root.err(
                f"maneuver.keyframe[{i}].velocity",
                f"{speed:.4g} m/s in the world (world.length_scale {length_scale:g} m per unit): at most "
                f"{MAX_SPEED:g} m/s",
            )
