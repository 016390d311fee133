"""The corridor a scenario flies through: its size and its passage walls, each with its openings.

Plain frozen data (``[world.corridor]`` of a scenario file, read by :mod:`swarm.scenario`); the
scene (:mod:`swarm.world.scene`) and the wall cutter (:mod:`swarm.world.walls`) take it from there.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Corridor", "Wall", "Opening"]


@dataclass(frozen=True)
class Opening:
    """A rectangular hole in a wall, rotated by ``angle_deg`` in the wall plane."""

    name: str
    y: float  # m, centre in the wall plane (world frame, after altitude offset)
    z: float  # m
    width: float  # m, along the wall before rotation
    height: float  # m
    angle_deg: float  # rotation in the wall plane (about the corridor axis x)


@dataclass(frozen=True)
class Wall:
    """A passage wall across the corridor at ``x``, solid except for its openings."""

    name: str
    x: float  # m, wall plane position along the corridor
    thickness: float  # m
    openings: tuple[Opening, ...]


@dataclass(frozen=True)
class Corridor:
    """A box along x: floor at z = 0, side walls at y = +-width/2, an optional ceiling."""

    width: float  # m (y from -width/2 to width/2)
    height: float  # m
    x_min: float  # m
    x_max: float  # m
    ceiling: bool
    walls: tuple[Wall, ...]
