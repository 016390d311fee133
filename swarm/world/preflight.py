"""Pre-flight checks of a scenario against its drone and corridor, before anything flies.

The scenario file is valid on its own (``swarm.scenario``); these rules need the drone model:
- no wall stands where a drone starts;
- every agent's target stays inside the corridor (above the floor, below the ceiling, between
  the side walls), a drone's radius away;
- the targets' accelerations stay within the drone's thrust, with headroom for attitude
  control, and within the tracker's tilt limit.
Each refusal is a :class:`ScenarioError` ``FILE: key: reason`` naming the wall or the keyframe
nearest to where the rule breaks. The followers' targets are their converged positions
g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l, which they reach while a shape is held.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ScenarioError
from ..nearby import close_pairs
from ..planning.targets import desired_positions
from .drone import DroneModel
from .tracker import TrackerGains

if TYPE_CHECKING:  # the scenario is handed down; only its refusal class is needed at run time
    from ..scenario import Scenario

__all__ = ["preflight", "THRUST_HEADROOM"]

GRAVITY = 9.81
THRUST_HEADROOM = 1.0  # share of the drone's collective thrust the references may ask for (all of it: the
# tracker clips with priority to the collective thrust)


def preflight(
    sc: Scenario, drone: DroneModel, start: np.ndarray, max_tilt_deg: float = TrackerGains().max_tilt_deg
) -> None:
    """Raise :class:`ScenarioError` when ``sc`` cannot be flown by ``drone``; ``start`` (N, 3) are
    the drones' start positions."""
    t, pos, acc = _targets(sc)
    _room_at_the_start(sc, drone, start)
    _walls_clear_of_start(sc, drone, start)
    _inside_corridor(sc, drone, t, pos)
    _within_thrust_and_tilt(sc, drone, t, acc, max_tilt_deg)


def _err(sc: Scenario, key: str, reason: str) -> ScenarioError:
    return ScenarioError(f"{sc.path}: {key}: {reason}")


def _keyframe_near(sc: Scenario, t: float) -> str:
    keys = np.array([k.t for k in sc.schedule.keyframes])
    return f"maneuver.keyframe[{int(np.argmin(np.abs(keys - t)))}]"


def _targets(sc: Scenario):
    """Sample times (T,), world positions and accelerations (T, n, 3) of every agent's target."""
    t = np.linspace(sc.t_start, sc.t_start + sc.duration, int(min(4000, max(200, sc.duration / 0.02))))
    d = desired_positions(sc.formation, sc.schedule, t, 2)
    pos = sc.length_scale * d[0] + [0.0, 0.0, sc.altitude]
    return t, pos, sc.length_scale * d[2]


def _room_at_the_start(sc: Scenario, drone: DroneModel, start: np.ndarray) -> None:
    """No two drones start closer than two of the drone's bounding spheres: they would start inside
    each other. (Later in the maneuver, drones that meet are a flight's contacts, not bad input.)"""
    reach = 2 * max(drone.bounding_radius, drone.radius)
    pairs = close_pairs(start, reach)
    if len(pairs):
        i, j = (int(v) for v in pairs[0])
        gap = float(np.linalg.norm(start[i] - start[j]))
        raise _err(
            sc,
            "world.length_scale",
            f"drones {i} and {j} start {gap:.2f} m apart, inside each other "
            f"(this drone needs {reach:.2f} m): scale the formation up or fly "
            f"a smaller drone",
        )


def _walls_clear_of_start(sc: Scenario, drone: DroneModel, start: np.ndarray) -> None:
    if sc.corridor is None:
        return
    for k, w in enumerate(sc.corridor.walls):
        inside = np.flatnonzero(np.abs(start[:, 0] - w.x) < w.thickness / 2 + drone.radius)
        if inside.size:
            i = int(inside[0])
            raise _err(
                sc,
                f"world.corridor.wall[{k}].x",
                f"wall {w.name!r} at x = {w.x:g} m stands where drone {i} "
                f"starts (x = {start[i, 0]:.2f} m); move the wall or the start",
            )


def _inside_corridor(sc: Scenario, drone: DroneModel, t: np.ndarray, pos: np.ndarray) -> None:
    r = drone.radius
    below = pos[..., 2] - r
    if below.min() < 0:
        k, i = np.unravel_index(np.argmin(below), below.shape)
        key = "world.altitude" if t[k] == t[0] else _keyframe_near(sc, t[k])
        raise _err(
            sc,
            key,
            f"agent {i}'s target is {pos[k, i, 2]:.2f} m high at t = {t[k]:.2f} s: below the "
            f"floor for a drone of radius {r:.2f} m; raise world.altitude or the shape",
        )
    c = sc.corridor
    if c is None:
        return
    limits = [
        (pos[..., 1] - (-c.width / 2 + r), f"beyond the right side wall (y = -{c.width / 2:g} m)"),
        ((c.width / 2 - r) - pos[..., 1], f"beyond the left side wall (y = {c.width / 2:g} m)"),
        (pos[..., 0] - (c.x_min + r), f"before the corridor's start (x = {c.x_min:g} m)"),
        ((c.x_max - r) - pos[..., 0], f"past the corridor's end (x = {c.x_max:g} m)"),
    ]
    if c.ceiling:
        limits.append(((c.height - r) - pos[..., 2], f"above the ceiling (z = {c.height:g} m)"))
    for margin, where in limits:
        if margin.min() < 0:
            k, i = np.unravel_index(np.argmin(margin), margin.shape)
            key = "world.altitude" if where.startswith("above") and t[k] == t[0] else _keyframe_near(sc, t[k])
            raise _err(
                sc,
                key,
                f"agent {i}'s target at t = {t[k]:.2f} s is {where}, at ({', '.join(f'{v:.2f}' for v in pos[k, i])}) m",
            )


def _within_thrust_and_tilt(
    sc: Scenario, drone: DroneModel, t: np.ndarray, acc: np.ndarray, max_tilt_deg: float
) -> None:
    f = acc + [0.0, 0.0, GRAVITY]  # specific thrust the references ask for
    need = np.linalg.norm(f, axis=-1)
    have = THRUST_HEADROOM * drone.max_thrust / drone.mass
    if need.max() > have:
        k, i = np.unravel_index(np.argmax(need), need.shape)
        raise _err(
            sc,
            _keyframe_near(sc, t[k]),
            f"agent {i}'s reference asks for {need[k, i] / GRAVITY:.2f} g of thrust at t = {t[k]:.2f} s; "
            f"the drone gives {have / GRAVITY:.2f} g ({100 * THRUST_HEADROOM:.0f} % of its "
            f"{drone.max_thrust / drone.mass / GRAVITY:.2f} g, the rest kept for attitude control): "
            f"lengthen the transition or fly slower",
        )
    tilt = np.degrees(np.arccos(np.clip(f[..., 2] / np.maximum(need, 1e-12), -1.0, 1.0)))
    if tilt.max() > max_tilt_deg:
        k, i = np.unravel_index(np.argmax(tilt), tilt.shape)
        raise _err(
            sc,
            _keyframe_near(sc, t[k]),
            f"agent {i}'s reference asks for a {tilt[k, i]:.0f} deg tilt at t = {t[k]:.2f} s; the tracker "
            f"tilts at most {max_tilt_deg:.0f} deg: lengthen the transition or fly slower",
        )
