"""The validated scenario as frozen data: :class:`Scenario` and the parts that belong to no layer below.

The world's configuration (corridor, walls, openings, disturbances) lives with the world
(:mod:`swarm.world.corridor`, :mod:`swarm.world.disturbance`), which loads with the first scenario
read, not with ``import swarm``: the planning layer and the planner-only commands stay without it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ScenarioError
from ..planning.dynamics import Integrator
from ..planning.formation import FollowerMatrix
from ..planning.maneuver import Schedule

if TYPE_CHECKING:
    from ..planning.design import Design
    from ..world.corridor import Corridor
    from ..world.disturbance import Disturbance

__all__ = ["ScenarioError", "Rates", "Success", "GainSpec", "ManeuverDesign", "Scenario"]


def _calm() -> Disturbance:
    from ..world.disturbance import Disturbance

    return Disturbance()


@dataclass(frozen=True)
class Rates:
    physics_dt: float = 0.002  # s
    planner_dt: float = 0.004  # s
    tracker_dt: float = 0.002  # s
    log_dt: float = 0.02  # s, period of log.npz's rows (a whole multiple of physics_dt)


@dataclass(frozen=True)
class Success:
    max_tracking_error: float = 0.5  # m, drone versus its planner reference
    planner_error: float = 1e-3  # m, planner-only: final leader/follower error


@dataclass(frozen=True)
class GainSpec:
    poles: tuple[float, ...] | None  # None = default
    decay: float
    c1: float | None
    c2: float | None
    zeta: float
    boundary_layer: float  # phi of switching = "boundary" (0 otherwise)
    switching: str = "implicit"  # discretisation of c2 sgn(v): one of planner.SWITCHINGS


@dataclass(frozen=True)
class ManeuverDesign:
    """``[maneuver] design = "auto"``: the keyframes are computed from the corridor (``swarm.design``)."""

    speed: float  # m/s, cruise speed along the corridor (the design may fly slower)
    margin: float = 0.1  # m, clearance beyond the drone's collision radius
    max_speed: float = float("inf")  # m/s, every agent's reference speed (a lab's limit)
    max_accel: float = float("inf")  # m/s^2, every agent's reference acceleration (a lab's limit)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    path: Path
    seed: int
    t_start: float  # s, paper time at which the run starts
    duration: float  # s (0 while a design is pending)
    formation: FollowerMatrix
    agent: Integrator
    law: str
    gains: GainSpec
    schedule: Schedule
    initial_error: float  # m, random offset of the planner agents' initial positions
    length_scale: float  # m per paper unit
    altitude: float  # m, z offset of the paper's origin
    start: str  # "hover" or "ground"
    takeoff_time: float  # s before t_start spent climbing (ground start)
    drone: Path
    corridor: Corridor | None
    rates: Rates
    success: Success
    noise: float = 0.0
    disturbance: Disturbance = field(default_factory=_calm)
    source: dict = field(default_factory=dict, repr=False, compare=False)  # the effective TOML tables
    design: ManeuverDesign | None = None  # pending: the schedule is a placeholder until swarm.design
    designed: Design | None = field(default=None, repr=False, compare=False)  # after swarm.design
