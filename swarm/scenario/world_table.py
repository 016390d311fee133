"""``[world]``: the scale, altitude, start, drone model and ``[world.corridor]`` with its walls."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..world.corridor import Corridor, Opening, Wall
from .checks import MAX_LENGTH, MAX_TABLES, Check, one_of, up_to, within
from .paths import drone_file
from .reader import Reader

__all__ = ["world", "corridor"]

_SIZE = up_to(MAX_LENGTH, "m", strict_low=True)


def world(wd: Reader, path: Path) -> dict:
    """The ``[world]`` keys of :class:`.model.Scenario` (``drone`` resolved to a file)."""
    length_scale = wd.get("length_scale", float, 1.0, check=up_to(1000.0, strict_low=True), doc="m per paper unit")
    altitude = wd.get(
        "altitude",
        float,
        0.0,
        check=within(-MAX_LENGTH, MAX_LENGTH, unit="m"),
        doc="m, height of the paper's origin (z = 0) in the world",
    )
    start = wd.get(
        "start",
        str,
        "hover",
        check=one_of(("hover", "ground")),
        doc="the drones start hovering at their first reference, or on the ground",
    )
    takeoff = wd.get(
        "takeoff_time",
        float,
        0.0,
        check=up_to(600.0, "s"),
        doc='s before t_start spent climbing from the ground (start = "ground")',
    )
    wd.require(
        "takeoff_time",
        takeoff,
        Check(
            '> 0 with start = "ground"',
            lambda v: start != "ground" or v > 0,
            'must be positive with start = "ground" (the climb to the first reference)',
        ),
    )
    drone = wd.get(
        "drone",
        str,
        "quadrotor.xml",
        doc="the drone's MJCF file: a built-in model, or a path (absolute, or relative to the scenario file)",
    )
    drone_path = drone_file(drone, path)
    if drone_path is None:
        raise wd.err("drone", f"no such file {drone}")
    cr = wd.sub("corridor", doc="the corridor and its passage walls; absent: open space")
    corr = corridor(cr) if wd.has("corridor") else None
    wd.finish()
    return dict(
        length_scale=length_scale, altitude=altitude, start=start, takeoff_time=takeoff, drone=drone_path, corridor=corr
    )


def corridor(cr: Reader) -> Corridor:
    """``[world.corridor]``: a box along x with its walls (inside it, apart from each other)."""
    width = cr.get("width", float, check=_SIZE, doc="m, the corridor spans y in [-width/2, width/2]")
    height = cr.get("height", float, check=_SIZE, doc="m, from the floor at z = 0")
    x_min = cr.get(
        "x_min", float, check=within(-MAX_LENGTH, MAX_LENGTH, unit="m"), doc="m, where the corridor begins along x"
    )
    x_max = cr.get(
        "x_max",
        float,
        doc="m, where the corridor ends along x",
        check=Check(
            f"> x_min, <= {MAX_LENGTH:g}",
            lambda v: x_min < v <= MAX_LENGTH,
            f"must be greater than x_min and at most {MAX_LENGTH:g} (m)",
        ),
    )
    ceiling = cr.get("ceiling", bool, True, doc="whether the corridor has a ceiling at z = height")
    walls: list[Wall] = []
    names: set[str] = set()
    for wi, wr in enumerate(
        cr.tables("wall", most=MAX_TABLES, doc="passage walls across the corridor, each with its openings")
    ):
        wall = _wall(wr, wi, width, height, x_min, x_max, names)
        for other in walls:
            if abs(other.x - wall.x) < (other.thickness + wall.thickness) / 2:
                raise wr.err("x", f"wall {wall.name!r} at x={wall.x} overlaps wall {other.name!r} at x={other.x}")
            if other.name == wall.name:
                raise wr.err("name", f"duplicate wall name {wall.name!r}")
        walls.append(wall)
    cr.finish()
    return Corridor(width=width, height=height, x_min=x_min, x_max=x_max, ceiling=ceiling, walls=tuple(walls))


def _wall(wr: Reader, wi: int, width: float, height: float, x_min: float, x_max: float, names: set[str]) -> Wall:
    wname = wr.get(
        "name",
        str,
        f"wall{wi}",
        default_text='"wallI" (I: its index)',
        doc="the wall's name, in verdicts and contacts (unique)",
    )
    x = wr.get("x", float, doc="m, the wall plane's position along the corridor")
    th = wr.get("thickness", float, 0.2, check=_SIZE, doc="m")
    wr.require(
        "x",
        x,
        Check(
            "inside the corridor: x_min < x - thickness/2, x + thickness/2 < x_max",
            lambda v: x_min < v - th / 2 and v + th / 2 < x_max,
            f"wall at x={x} is outside the corridor [{x_min}, {x_max}]",
        ),
    )
    ops = []
    for oi, orr in enumerate(
        wr.tables("opening", most=MAX_TABLES, doc="the wall's openings (rectangles, possibly rotated)")
    ):
        op = _opening(orr, f"{wname}-opening{oi}")
        # every corner of the (rotated) opening must lie inside the wall
        c, s = np.cos(np.radians(op.angle_deg)), np.sin(np.radians(op.angle_deg))
        corners = [
            (op.y + c * dy - s * dz, op.z + s * dy + c * dz)
            for dy in (-op.width / 2, op.width / 2)
            for dz in (-op.height / 2, op.height / 2)
        ]
        for yy, zz in corners:
            if not (-width / 2 < yy < width / 2 and 0 < zz < height):
                raise orr.err(
                    "width",
                    f"opening {op.name!r} reaches outside its wall "
                    f"(corner at y={yy:.2f}, z={zz:.2f}; wall spans y in "
                    f"[{-width / 2}, {width / 2}], z in [0, {height}])",
                )
        if op.name in names:
            raise orr.err("name", f"duplicate opening name {op.name!r}")
        names.add(op.name)
        ops.append(op)
    wr.finish()
    return Wall(name=wname, x=x, thickness=th, openings=tuple(ops))


def _opening(orr: Reader, default_name: str) -> Opening:
    op = Opening(
        name=orr.get(
            "name",
            str,
            default_name,
            default_text='"WALL-openingI" (I: its index)',
            doc="the opening's name, in verdicts (unique across walls)",
        ),
        y=orr.get("y", float, 0.0, doc="m, the centre's y in the wall plane"),
        z=orr.get("z", float, doc="m, the centre's height above the floor (world frame)"),
        width=orr.get(
            "width", float, check=_SIZE, doc="m, along the wall before rotation; every corner lies inside the wall"
        ),
        height=orr.get("height", float, check=_SIZE, doc="m"),
        angle_deg=orr.get(
            "angle_deg",
            float,
            0.0,
            check=within(-180, 180, unit="deg"),
            doc="deg, rotation in the wall plane about the corridor axis x",
        ),
    )
    orr.finish()
    return op
