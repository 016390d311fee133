"""The fleet a maneuver is exported for: the drone class, the lab's limits, a design within them.

``CRAZYFLIE`` is the Crazyflie 2.x under Crazyswarm2 in a motion-capture arena: its mass range
(Bitcraze's 27 g bare, 34 g with a deck and markers, a little room either side), and the limits a
lab accepts for a formation of them: speed <= 1 m/s, acceleration <= 2 m/s^2, 0.15 m between
hulls and to any gate. A lab scenario designs within a share ``DESIGN_SHARE`` of the speed and
acceleration limits (``[maneuver] max_speed``, ``max_accel``), so that the planner's followers and
the polynomial fit keep inside the full limits.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DroneClass", "CRAZYFLIE", "DESIGN_SHARE"]

DESIGN_SHARE = 0.9  # of each limit, for the design; the rest is for the followers' transients and the fit


@dataclass(frozen=True)
class DroneClass:
    """A real fleet's drone and the limits its lab flies it within."""

    name: str
    mass: tuple[float, float]  # kg, the range a model of this class weighs
    max_speed: float  # m/s, every drone's reference
    max_accel: float  # m/s^2, every drone's reference (gravity not included)
    clearance: float  # m, between hulls and from a hull to any gate
    robot_type: str  # the robot type in Crazyswarm2's crazyflies.yaml


CRAZYFLIE = DroneClass(
    name="Crazyflie 2.x", mass=(0.025, 0.040), max_speed=1.0, max_accel=2.0, clearance=0.15, robot_type="cf21"
)
