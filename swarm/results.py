"""What :func:`swarm.fly` and :func:`swarm.plan` return: typed results, and their files.

Computing and saving are apart: a result holds its metrics and arrays; ``save(directory)``
writes them (``metrics.json`` from the metrics records, the arrays as ``.npz``, the scenario as
flown as ``scenario.toml``).
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import report, rules
from .io import atomic_path, output_dir, write_json, write_npz
from .scenario import Scenario, to_toml
from .world.records import Contact, FlightMetrics, JsonRecord, Passage

__all__ = ["FlightResult", "PlanResult", "PlanMetrics", "save_scenario"]


@dataclass(frozen=True)
class FlightResult:
    """A physics run: the scenario as flown, its metrics (verdicts, contacts, clearances, tracking
    errors: :class:`FlightMetrics`, the keys of ``metrics.json``) and the log.

    ``log`` holds the arrays of ``log.npz`` (``t`` (T,), ``pos``/``vel``/``ref_pos`` (T, N, 3),
    ``plan_x`` (T, n, m, 3), ...: :mod:`swarm.world.flightlog`).
    """

    scenario: Scenario
    metrics: FlightMetrics
    log: dict = field(repr=False)
    notes: tuple[str, ...] = ()  # where the world differs from the drone file (e.g. its timestep)

    @property
    def success(self) -> bool:
        return self.metrics.success

    @property
    def passages(self) -> tuple[Passage, ...]:
        return self.metrics.passages

    @property
    def contacts(self) -> tuple[Contact, ...]:
        return self.metrics.contacts

    @property
    def min_wall_clearance(self) -> float | None:
        """m, drone hull to the nearest opening edge (None: no walls): ``min_wall_clearance_m``."""
        return self.metrics.min_wall_clearance_m

    @property
    def min_interagent_distance(self) -> float:
        """m, between drone centres: ``min_interagent_distance_m``."""
        return self.metrics.min_interagent_distance_m

    @property
    def max_tracking_error(self) -> float:
        """m, drone versus its reference: ``max_tracking_error_m``."""
        return self.metrics.max_tracking_error_m

    @property
    def rms_tracking_error(self) -> float:
        """m: ``rms_tracking_error_m``."""
        return self.metrics.rms_tracking_error_m

    @property
    def wall_contacts(self) -> tuple[Contact, ...]:
        return tuple(c for c in self.contacts if c.wall is not None)

    @property
    def drone_contacts(self) -> tuple[Contact, ...]:
        return tuple(c for c in self.contacts if c.other_drone is not None)

    def passage(self, name: str) -> Passage:
        """The verdict of the opening called ``name``."""
        for p in self.passages:
            if p.name == name:
                return p
        raise KeyError(f"no opening {name!r}; this corridor has {', '.join(p.name for p in self.passages) or 'none'}")

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``metrics.json``, ``log.npz`` and the scenario as flown (``scenario.toml``)."""
        out = output_dir(rules.path_arg(directory, "directory"))
        log = dict(self.log)
        log["contacts"] = np.array(
            [[c.t, c.drone, -1 if c.other_drone is None else c.other_drone] for c in self.contacts], dtype=float
        ).reshape(-1, 3)
        write_npz(out / "log.npz", **log)
        save_scenario(self.scenario, out / "scenario.toml")
        write_json(out / "metrics.json", self.metrics.as_json())
        return out

    def summary(self) -> str:
        """The lines ``swarm run`` prints."""
        return report.flight_summary(self)

    def view(self, path: str | os.PathLike) -> Path:
        """Write this flight's interactive 3-D replay as one HTML file that opens offline; its path."""
        out = rules.path_arg(path, "path")
        from .media.view import write_result_replay

        return write_result_replay(self, out)


def _doc(text: str):
    return field(metadata={"doc": text})


@dataclass(frozen=True)
class PlanMetrics(JsonRecord):
    """The metrics of a planner-only run: the keys of its ``metrics.json``, in its order (a mapping too)."""

    scenario: str = _doc("the scenario's name")
    mode: str = _doc('"planner-only"')
    order: int = _doc("the agents' order m")
    law: str = _doc("the follower law")
    switching: str = _doc("the discretisation of c2 sgn(v)")
    c2: float = _doc("the switching gain flown")
    dt: float = _doc("s, the planner's RK4 step")
    n: int = _doc("agents")
    sim_time_s: float = _doc("s, the maneuver's duration")
    wall_time_s: float = _doc("s, wall-clock time of the planner")
    real_time_factor: float = _doc("simulated over wall-clock time")
    leader_error_final: float = _doc("m, the leaders' largest error from p* at the end")
    follower_error_final: float = _doc("m, the followers' largest error from p* at the end")
    formation_error_final: float = _doc("eq. (obj2) on positions at the end")
    leader_error_max: float = _doc("m, the leaders' largest error over the run")
    follower_error_max: float = _doc("m, the followers' largest error over the run")
    success: bool = _doc("both final errors below success.planner_error")


@dataclass(frozen=True)
class PlanResult:
    """A planner-only run (no physics): the agents of the paper's closed loop.

    Arrays in the agents' order: ``t`` (T,), ``states`` (T, n, m, 3), ``inputs`` (T, n, 3),
    ``switching`` (T, n_f, 3) (the followers' c2 term), ``reference`` (T, n, 3) (p* of every
    agent, the followers' part from g_f, for evaluation only).
    """

    scenario: Scenario
    metrics: PlanMetrics
    t: np.ndarray = field(repr=False)
    states: np.ndarray = field(repr=False)
    inputs: np.ndarray = field(repr=False)
    switching: np.ndarray = field(repr=False)
    reference: np.ndarray = field(repr=False)

    @property
    def success(self) -> bool:
        return self.metrics.success

    @property
    def leader_error_final(self) -> float:
        return self.metrics.leader_error_final

    @property
    def follower_error_final(self) -> float:
        return self.metrics.follower_error_final

    @property
    def formation_error_final(self) -> float:
        return self.metrics.formation_error_final

    @property
    def leader_error_max(self) -> float:
        return self.metrics.leader_error_max

    @property
    def follower_error_max(self) -> float:
        return self.metrics.follower_error_max

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``metrics.json``, ``trajectory.npz`` and ``scenario.toml``."""
        out = output_dir(rules.path_arg(directory, "directory"))
        fm = self.scenario.formation
        write_npz(
            out / "trajectory.npz",
            t=self.t,
            states=self.states,
            inputs=self.inputs,
            switching=self.switching,
            reference=self.reference,
            leaders=np.array(fm.leaders),
            followers=np.array(fm.followers),
        )
        save_scenario(self.scenario, out / "scenario.toml")
        write_json(out / "metrics.json", self.metrics.as_json())
        return out

    def summary(self) -> str:
        return report.plan_summary(self)


def save_scenario(sc: Scenario, path: str | os.PathLike) -> None:
    """The scenario as flown (its file with the overrides applied), with the drone's path made
    absolute so the copy loads from anywhere."""
    tables = copy.deepcopy(sc.source)
    # the values a run may change after loading (--seed, --noise, --order, --drone) as flown
    tables.update(name=sc.name, seed=sc.seed, noise=sc.noise)
    dyn = tables.setdefault("dynamics", {})
    if dyn.get("order") != sc.agent.m:
        dyn["order"] = sc.agent.m
        dyn.pop("C", None)  # another order flies the positions-only output
    tables.setdefault("maneuver", {})["smoothness"] = sc.schedule.smoothness
    tables.setdefault("world", {})["drone"] = str(sc.drone)
    with atomic_path(path) as tmp:
        tmp.write_text(to_toml(tables, header=f"# scenario {sc.name!r} as flown, from {sc.path}"))
