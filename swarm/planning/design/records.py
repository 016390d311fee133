"""The design's records: the drone's limits, the per-opening report, the designed maneuver."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..maneuver import Keyframe, Schedule

__all__ = ["DroneLimits", "DesignError", "OpeningFit", "Design", "GRAVITY", "SETTLE_TIME", "SETTLE_END"]

GRAVITY = 9.81  # m/s^2
SETTLE_TIME = 0.25  # s at cruise speed: a fitted shape is reached this long before its wall's zone
SETTLE_END = 2.0  # s after the stop: the followers converge before the run ends


class DesignError(ValueError):
    """No maneuver fits; ``key`` names the scenario entry (``world.corridor.wall[1].x``)."""

    def __init__(self, key: str, reason: str):
        super().__init__(reason)
        self.key = key


@dataclass(frozen=True)
class DroneLimits:
    """What the drone can follow, as numbers from its model.

    The references keep ``headroom`` for attitude control: specific thrust at most
    g + (1 - headroom) (max_thrust_accel - g), vertical thrust at least headroom g (falling at
    most (1 - headroom) g), tilt at most (1 - headroom / 2) max_tilt_deg. ``max_speed`` and
    ``max_accel`` bound every agent's speed and acceleration (the norms of p' and p'' of its target)
    where a lab asks for less than the drone can do; the cruise speed is capped at ``max_speed``.
    """

    radius: float  # m, collision radius (horizontal half-extent): clearance to the walls
    max_thrust_accel: float  # m/s^2, largest collective thrust / mass
    max_tilt_deg: float  # deg, the tracker's tilt limit
    headroom: float = 0.5  # share kept for attitude control (see above)
    bounding_radius: float = 0.0  # m, sphere holding the collision geoms (drone to drone); 0: radius
    max_speed: float = np.inf  # m/s, every agent's speed
    max_accel: float = np.inf  # m/s^2, every agent's acceleration (gravity not included)

    def min_distance(self, margin: float) -> float:
        """m, the distance kept between agents: two bounding radii plus the margin."""
        return 2 * max(self.bounding_radius, self.radius) + margin

    def envelope(self) -> tuple[float, float, float]:
        """(largest |f|, smallest f_z, tan of the largest tilt) for f = a + g e_z, m/s^2."""
        h = self.headroom
        return (
            GRAVITY + (1 - h) * max(self.max_thrust_accel - GRAVITY, 0.0),
            h * GRAVITY,
            float(np.tan(np.radians((1 - h / 2) * self.max_tilt_deg))),
        )


@dataclass(frozen=True)
class OpeningFit:
    """The report of one wall: its opening, the fitted shape, its clearance and timing."""

    wall: str
    opening: str
    key: str  # scenario key of the opening
    shape: np.ndarray  # M (3, 3): the affine map A of the nominal (g_l = A r_l + c)
    offset: np.ndarray  # c (3,), paper units
    scale: tuple[float, float, float]  # singular values of A
    roll_deg: float  # orientation of the shape's wide axis in the wall plane (from y)
    extent: tuple[float, float]  # m, the agents' spread along the opening's width and height axes
    clearance: float  # m, nearest agent to the opening's edge, beyond the drone's radius
    hold: tuple[float, float]  # s, the shape is held over this interval
    crossing: tuple[float, float]  # s, first agent reaches the wall .. last agent leaves it
    speed: float  # m/s, when the formation's reference point crosses the wall
    binding: str  # which constraint limits the fit, in words
    shared_with: tuple[str, ...] = ()  # other walls crossed in the same shape


@dataclass(frozen=True)
class Design:
    """The designed maneuver (paper units, like the scenario's keyframes) and its report."""

    keyframes: tuple[Keyframe, ...]
    comments: tuple[str, ...]  # one line per keyframe
    start_translation: np.ndarray
    t_start: float  # s
    duration: float  # s
    fits: tuple[OpeningFit, ...]
    notes: tuple[str, ...]  # the timing's decisions (where it slows down and why)
    speed: float  # m/s, cruise
    margin: float  # m
    min_distance: float  # m, the inter-agent distance kept along the maneuver
    schedule: Schedule | None = field(repr=False, default=None)

    def report(self) -> str:
        """The per-opening report, as ``swarm design`` prints it."""
        lines = [
            f"designed: {len(self.keyframes)} keyframes, duration {self.duration:.2f} s, cruise "
            f"{self.speed:g} m/s, margin {self.margin:g} m, inter-agent distance >= {self.min_distance:.2f} m"
        ]
        for f in self.fits:
            lines.append(
                f"  {f.opening} (wall {f.wall}): scale {', '.join(f'{v:.2f}' for v in f.scale)}, "
                f"roll {f.roll_deg:.1f} deg, extent {f.extent[0]:.2f} x {f.extent[1]:.2f} m, clearance "
                f"{f.clearance:.3f} m, held {f.hold[0]:.2f}-{f.hold[1]:.2f} s, crossing "
                f"{f.crossing[0]:.2f}-{f.crossing[1]:.2f} s at {f.speed:.2f} m/s"
            )
            lines.append(f"    {f.binding}")
        lines += [f"  {n}" for n in self.notes]
        return "\n".join(lines)
