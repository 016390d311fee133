"""A large swarm's drones in MJCF: replicated in one ``MjSpec.attach``, one collision box each.

:func:`attach_replicas` makes the same names as one attach per drone at O(N) cost rather than
O(N^2); :func:`one_collision_box` gives MuJoCo's broad phase one primitive per drone.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

__all__ = ["attach_replicas", "one_collision_box"]


def attach_replicas(spec: mujoco.MjSpec, child: mujoco.MjSpec, positions: np.ndarray) -> None:
    """Attach N drones at ``positions`` (N, 3) in one ``attach``: the drone's body tree and sensors
    are written once to MJCF, cloned N times (each element's name prefixed ``{i}/``, the frame at
    the exact position), read back as one spec and attached with prefix ``d``, so every name is
    what N attaches would give (``d{i}/...``; the drone's classes and assets once, as ``d0/...``).
    ``MjSpec.attach`` costs time in proportion to the drones already attached: N attaches cost
    O(N^2) (67 s for 1,000 drones), this costs O(N) (about 1 s). MJCF keeps 6 significant digits of
    the drone file's own numbers (the test compares the compiled drones with the attach path's)."""
    one = mujoco.MjSpec()
    one.copy_during_attach = True
    for f in (a for a in dir(spec.option) if not a.startswith("_")):  # no attach conflict below
        setattr(one.option, f, getattr(spec.option, f))
    one.attach(child, frame=one.worldbody.add_frame(), prefix="0/")
    root = ET.fromstring(one.to_xml())
    wb = root.find("worldbody")
    body = None if wb is None else wb.find("body")
    assert wb is not None and body is not None  # MjSpec.to_xml writes the worldbody, the drone's body in it
    wb.remove(body)
    sensor = root.find("sensor")
    if sensor is None:  # a drone without sensors: an empty element, left out of the MJCF
        sensor = ET.Element("sensor")
    refs = list(sensor)  # site/objname references to the drone's elements
    for s in refs:
        sensor.remove(s)
    for i, p in enumerate(np.asarray(positions, dtype=float)):
        frame = ET.SubElement(wb, "frame", pos=" ".join(repr(float(v)) for v in p))
        frame.append(_renamed(copy.deepcopy(body), i))
        for s in refs:
            sensor.append(_renamed(copy.deepcopy(s), i))
    drones = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    spec.attach(drones, frame=spec.worldbody.add_frame(), prefix="d")


_NAME_REFS = ("name", "site", "objname", "refname", "body", "joint", "geom", "target")


def _renamed(el: ET.Element, i: int) -> ET.Element:
    """``el`` and its subtree with every ``0/`` name and name reference made ``{i}/``."""
    for e in el.iter():
        for key in _NAME_REFS:
            v = e.attrib.get(key)
            if v is not None and v.startswith("0/"):
                e.attrib[key] = f"{i}/{v[2:]}"
    return el


def one_collision_box(child: mujoco.MjSpec) -> None:
    """Replace a one-body drone's massless collision geoms by one box, their bounding box in the
    body frame, with the first one's contact parameters: one primitive per drone for MuJoCo's
    broad phase (box-box narrow phase against other drones and the walls). Left as it is where
    the drone has child bodies or a collision geom carries mass."""
    m = child.compile()
    cols = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    free = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
    if len(cols) < 2 or m.nbody != 2 or any(m.geom_bodyid[g] != free[0] for g in cols):
        return
    corners = []
    for g in cols:
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        box = c + h * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners.append(m.geom_pos[g] + box @ rot.reshape(3, 3).T)
    pts = np.vstack(corners)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    specs = [g for g in child.geoms if g.contype or g.conaffinity]
    if any(g.density != 0 or (np.isfinite(g.mass) and g.mass != 0) for g in specs):  # mass: nan when unset
        return
    keep = specs[0]
    keep.type = mujoco.mjtGeom.mjGEOM_BOX
    keep.size = ((hi - lo) / 2).tolist()
    keep.pos = ((hi + lo) / 2).tolist()
    keep.quat = [1.0, 0.0, 0.0, 0.0]
    keep.contype = int(np.bitwise_or.reduce([int(g.contype) for g in specs]))
    keep.conaffinity = int(np.bitwise_or.reduce([int(g.conaffinity) for g in specs]))
    for g in specs[1:]:
        child.delete(g)
