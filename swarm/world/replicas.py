"""A large swarm's drones in MJCF: replicated in one ``MjSpec.attach``, one collision box each
and, in a scene built to be drawn, one visual mesh per colour.

:func:`attach_replicas` makes the same names as one attach per drone at O(N) cost rather than
O(N^2); :func:`one_collision_box` gives MuJoCo's broad phase one primitive per drone;
:func:`one_mesh_per_colour` gives the renderer a few geoms per drone instead of a dozen.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["attach_replicas", "one_collision_box", "one_mesh_per_colour", "HIDDEN_GROUP"]


def attach_replicas(spec: mujoco.MjSpec, child: mujoco.MjSpec, positions: np.ndarray) -> None:
    """Attach N drones at ``positions`` (N, 3) in one ``attach``: the drone's body tree and sensors
    are written once to MJCF, cloned N times (each element's name prefixed ``{i}/``, the frame at
    the exact position), read back as one spec and attached with prefix ``d``, so every name is
    what N attaches would give (``d{i}/...``; the drone's classes and assets once, as ``d0/...``).
    ``MjSpec.attach`` costs time in proportion to the drones already attached: N attaches cost
    O(N^2) (67 s for 1,000 drones), this costs O(N) (about 1 s). MJCF keeps 6 significant digits of
    the drone file's own numbers (the test compares the compiled drones with the attach path's)."""
    _absolute_files(child)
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


def _absolute_files(child: mujoco.MjSpec) -> None:
    """The drone's mesh, texture and height-field files as absolute paths: its MJCF, read back from a
    string, has no folder of its own (``meshdir`` and ``texturedir`` relative to the drone file)."""
    base = Path(child.modelfiledir or ".")
    for elements, sub in (
        (child.meshes, child.meshdir),
        (child.hfields, child.meshdir),
        (child.textures, child.texturedir),
    ):
        for el in elements:
            if el.file and not Path(el.file).is_absolute():
                el.file = str((base / (sub or "") / el.file).resolve())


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


_T = mujoco.mjtGeom
_SHAPES = {
    int(k)
    for k in (
        _T.mjGEOM_BOX,
        _T.mjGEOM_SPHERE,
        _T.mjGEOM_ELLIPSOID,
        _T.mjGEOM_CYLINDER,
        _T.mjGEOM_CAPSULE,
        _T.mjGEOM_MESH,
    )
}
HIDDEN_GROUP = 5  # a group MuJoCo's default options do not show: the merged sites' own drawing


def one_mesh_per_colour(child: mujoco.MjSpec) -> None:
    """Replace a one-body drone's visual-only geoms and visible sites by one mesh geom per colour
    (material and rgba), their triangles in the body frame, so that a frame draws a few meshes
    per drone instead of a dozen primitives: software GL pays per geom drawn, and 1,000 drones
    draw in 0.15 s instead of 0.87 s at 1280 x 720. The drone looks the same (primitives tessellated as MuJoCo's fast
    quality draws them); its sites keep their place and role, drawn by the meshes. Left as it is
    where the drone has child bodies, a textured visual, or where the body's mass or inertia
    would change."""
    m = child.compile()
    if m.nbody != 2 or len(child.geoms) != m.ngeom or len(child.sites) != m.nsite:
        return
    if any(int(sg.type) != int(m.geom_type[g]) for g, sg in enumerate(child.geoms)):
        return  # the spec's geoms are not in the compiled order
    geoms = [g for g in range(m.ngeom) if _visual_geom(m, g)]
    sites = [
        s for s in range(m.nsite) if m.site_group[s] < 3 and m.site_rgba[s, 3] > 0 and int(m.site_type[s]) in _SHAPES
    ]
    groups: dict[tuple, list] = {}
    for g in geoms:
        mat = int(m.geom_matid[g])
        part = _part(m, int(m.geom_type[g]), m.geom_size[g], m.geom_pos[g], m.geom_quat[g], g)
        groups.setdefault((mat, *np.round(_drawn_rgba(m, mat, m.geom_rgba[g]), 6)), []).append(part)
    for s in sites:
        mat = int(m.site_matid[s])
        part = _part(m, int(m.site_type[s]), m.site_size[s], m.site_pos[s], m.site_quat[s], None)
        groups.setdefault((mat, *np.round(_drawn_rgba(m, mat, m.site_rgba[s]), 6)), []).append(part)
    if len(geoms) + len(sites) <= len(groups):
        return
    trial = child.copy()
    _merge(trial, geoms, sites, groups, m)
    fields = ("body_mass", "body_inertia", "body_ipos", "body_iquat")
    try:
        after = trial.compile()
    except ValueError:  # a merged mesh MuJoCo refuses: the drone stays as it is
        return
    if all(np.array_equal(getattr(m, f), getattr(after, f)) for f in fields):
        _merge(child, geoms, sites, groups, m)


def _merge(sp: mujoco.MjSpec, geoms: list[int], sites: list[int], groups: dict, m: mujoco.MjModel) -> None:
    """In ``sp`` (the spec ``m`` was compiled from): delete ``geoms``, hide ``sites`` and add one
    mesh geom per entry of ``groups`` ({(material id, *rgba): [(vertices, faces)]})."""
    body, spec_geoms, spec_sites = sp.bodies[1], list(sp.geoms), list(sp.sites)
    for g in geoms:
        sp.delete(spec_geoms[g])
    for s in sites:
        spec_sites[s].group = HIDDEN_GROUP
    for k, ((mat, *rgba), parts) in enumerate(groups.items()):
        verts = np.vstack([v for v, _ in parts])
        offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
        faces = np.vstack([f + o for (_, f), o in zip(parts, offsets)])
        mesh = sp.add_mesh(name=f"visual_mesh{k}")
        mesh.uservert, mesh.userface = verts.ravel().tolist(), faces.ravel().tolist()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, rgba=rgba, group=2)
        geom.contype = geom.conaffinity = 0
        geom.density = 0.0
        if mat >= 0:
            geom.material = m.material(mat).name


_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)


def _drawn_rgba(m: mujoco.MjModel, mat: int, rgba: np.ndarray) -> np.ndarray:
    """The colour MuJoCo draws: the element's own rgba unless it is the default and it has a
    material, whose rgba then shows."""
    return m.mat_rgba[mat] if mat >= 0 and np.array_equal(rgba, _DEFAULT_RGBA) else rgba


def _visual_geom(m: mujoco.MjModel, g: int) -> bool:
    """Shows and does nothing else: no contacts, no mass, no fluid shape, no texture, a shape
    with triangles (not a plane or height field)."""
    mat = int(m.geom_matid[g])
    return bool(
        m.geom_bodyid[g] == 1
        and m.geom_contype[g] == 0
        and m.geom_conaffinity[g] == 0
        and m.geom_group[g] < 3
        and m.geom_fluid[g, 0] == 0
        and (mat < 0 or (m.mat_texid[mat] < 0).all())
        and int(m.geom_type[g]) in _SHAPES
    )


def _part(m: mujoco.MjModel, kind: int, size: np.ndarray, pos: np.ndarray, quat: np.ndarray, g: int | None):
    """(vertices (V, 3), faces (F, 3)) of one geom or site in its body's frame: a primitive
    tessellated as MuJoCo's fast quality draws it (16 slices), a mesh geom's own triangles."""
    if kind == int(_T.mjGEOM_MESH) and g is not None:
        i = int(m.geom_dataid[g])
        va, vn, fa, fn = m.mesh_vertadr[i], m.mesh_vertnum[i], m.mesh_faceadr[i], m.mesh_facenum[i]
        verts, faces = m.mesh_vert[va : va + vn].astype(float), m.mesh_face[fa : fa + fn].astype(int)
    else:
        verts, faces = _primitive(kind, size)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, quat)
    return verts @ rot.reshape(3, 3).T + pos, faces


def _primitive(kind: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh  # the merged meshes only: a scene built to be drawn

    c = trimesh.creation
    if kind == int(_T.mjGEOM_BOX):
        mesh = c.box(extents=2 * size)
    elif kind == int(_T.mjGEOM_CYLINDER):
        mesh = c.cylinder(radius=size[0], height=2 * size[1], sections=16)
    elif kind == int(_T.mjGEOM_CAPSULE):
        mesh = c.capsule(height=2 * size[1], radius=size[0], count=[16, 8])
    else:  # a sphere or an ellipsoid
        mesh = c.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size if kind == int(_T.mjGEOM_ELLIPSOID) else size[0])
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, int)
