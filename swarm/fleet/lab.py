"""The fleet a maneuver is exported for: the drone class, the lab's limits, a design within them.

``CRAZYFLIE`` is the Crazyflie 2.x under Crazyswarm2 in a motion-capture arena: its mass range
(Bitcraze's 27 g bare, 34 g with a deck and markers, a little room either side), and the limits a
lab accepts for a formation of them: speed <= 1 m/s, acceleration <= 2 m/s^2, 0.15 m between
hulls and to any gate. :func:`design_for_fleet` is ``swarm.design`` with those limits on every
agent, a share ``DESIGN_SHARE`` of them, so that the planner's followers and the polynomial fit
keep inside the full limits.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

from .. import api
from .. import scenario as _scenario
from ..scenario import Scenario

__all__ = ["DroneClass", "CRAZYFLIE", "DESIGN_SHARE", "design_for_fleet", "fleet_toml"]

DESIGN_SHARE = 0.9  # of each limit, for the design; the rest is for the followers' transients and the fit


@dataclass(frozen=True)
class DroneClass:
    """A real fleet's drone and the limits its lab flies it within."""

    name: str
    mass: tuple[float, float]   # kg, the range a model of this class weighs
    max_speed: float            # m/s, every drone's reference
    max_accel: float            # m/s^2, every drone's reference (gravity not included)
    clearance: float            # m, between hulls and from a hull to any gate
    robot_type: str             # the robot type in Crazyswarm2's crazyflies.yaml


CRAZYFLIE = DroneClass(name="Crazyflie 2.x", mass=(0.025, 0.040), max_speed=1.0, max_accel=2.0, clearance=0.15,
                       robot_type="cf21")


def design_for_fleet(sc: Scenario, fleet: DroneClass = CRAZYFLIE, name: str | None = None) -> Scenario:
    """``swarm.design(sc)`` with the fleet's speed and acceleration limits on every agent.

    ``sc`` has ``[maneuver] design = "auto"``; its margin should be at least ``fleet.clearance``
    plus the tracking error. ``name`` renames the designed scenario (``lab_design`` -> ``lab``).
    Raises ``ScenarioError`` like ``swarm.design``."""
    from ..planning.design import (  # scipy.optimize, cvxpy
        DesignError,
        DroneLimits,
        design_maneuver,
    )
    from ..world.drone import load_drone
    from ..world.tracker import TrackerGains
    spec = sc.design
    if spec is None:
        raise _scenario.ScenarioError(f"{sc.path}: maneuver: has its keyframes: nothing to design "
                                      '(write design = "auto" and a speed instead of the keyframes)')
    drone = load_drone(sc.drone)
    limits = DroneLimits(radius=drone.radius, max_thrust_accel=drone.max_thrust / drone.mass,
                         max_tilt_deg=TrackerGains().max_tilt_deg, bounding_radius=drone.bounding_radius,
                         max_speed=DESIGN_SHARE * fleet.max_speed, max_accel=DESIGN_SHARE * fleet.max_accel)
    try:
        done = design_maneuver(sc.formation, sc.corridor, limits, speed=spec.speed, margin=spec.margin,
                               start_translation=sc.schedule.start_translation, t_start=sc.t_start,
                               length_scale=sc.length_scale, altitude=sc.altitude, smoothness=sc.schedule.smoothness)
    except DesignError as exc:
        raise _scenario.ScenarioError(f"{sc.path}: {exc.key}: {exc}") from None
    tables = copy.deepcopy(api._designed_tables(sc, done))
    if name is not None:
        tables["name"] = name
    out = replace(_scenario.from_tables(tables, sc.path), designed=done)
    api.check_flight(out)
    return out


def fleet_toml(sc: Scenario, fleet: DroneClass = CRAZYFLIE) -> str:
    """The scenario file of ``design_for_fleet``'s result: ``swarm.designed_toml`` with a line that
    says which limits the design kept."""
    head, _, rest = api.designed_toml(sc).partition("\n")
    head = head.replace("by `swarm design`", "by swarm.fleet.design_for_fleet")
    note = (f"# within the {fleet.name} lab's limits: every agent's speed <= {DESIGN_SHARE * fleet.max_speed:g} m/s "
            f"and acceleration <=\n# {DESIGN_SHARE * fleet.max_accel:g} m/s^2, {DESIGN_SHARE:.0%} of the lab's "
            f"{fleet.max_speed:g} m/s and {fleet.max_accel:g} m/s^2.")
    return f"{head}\n{note}\n{rest}"
