"""The MuJoCo world: a corridor with passage walls, generated from data with ``mujoco.MjSpec``.

Names (the only place they are made): drone i is attached with prefix ``d{i}/`` (its own
elements may be unnamed: the world finds them by id); wall geoms are ``wall:{wall}:{k}``;
the corridor's own geoms ``corridor:{part}``; the cameras ``chase``, ``side``, ``top`` ride
on the mocap body ``centroid`` that the simulation keeps at the swarm's centre.

A passage wall is its solid part cut into convex pieces (:mod:`swarm.world.walls`): boxes, and
prisms (convex meshes) where an opening is rotated, so the physical hole is the declared
opening. A visual-only frame outlines each opening.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..compiled import compiled
from .corridor import Corridor, Wall
from .drone import load_drone
from .replicas import attach_replicas, one_collision_box, one_mesh_per_colour
from .walls import opening_polygon, wall_pieces

__all__ = ["Scene", "build_scene", "drone_prefix", "opening_polygon", "WRENCH_ABOVE", "REPLICATE_ABOVE"]

WRENCH_ABOVE = 32  # drones: above this, rotor thrusts are applied as body wrenches (see Scene)
# drones: above this the drones are replicated in MJCF and get one collision box each (swarm.world.replicas)
REPLICATE_ABOVE = 100
# m, the floor plane's render grid (its third size): the lights are directional, so a coarse grid
# looks the same as a fine one, and a 0.1 m grid cost software GL half of each frame
FLOOR_GRID = 2.0


def drone_prefix(i: int) -> str:
    return f"d{i}/"


@dataclass(frozen=True)
class Scene:
    """A compiled swarm world.

    Actuator ctrl reaches MuJoCo in one of two equivalent ways (``thrust_mode``):
    ``"actuators"`` writes the MJCF's own motor actuators (``data.ctrl``); ``"wrench"`` applies
    each drone's wrench R (W ctrl) through ``xfrc_applied``, with W the drone's 6x4 body-frame
    wrench per unit ctrl computed from the same sites and gears (``DroneModel.body_wrench``:
    rotor thrusts with their reaction torques, or a thrust and three moments). MuJoCo's site
    transmission costs O(n_actuators x n_dof) per step, so a large swarm is compiled without
    the actuators and driven by wrenches, which keeps the step linear in the number of
    drones; a test checks that both give the same flight.

    Drones, their bodies and actuators are found by id (free joints, the body tree and the
    actuators' sites), so unnamed elements work. ``notes`` holds at most one line saying
    where the world's options differ from the drone file's (for the CLI to print once).
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    n_drones: int
    drone_bodies: np.ndarray  # (N,) body ids
    drone_qpos: np.ndarray  # (N,) qpos address of each free joint
    drone_qvel: np.ndarray  # (N,) dof address
    actuators: np.ndarray  # (N, 4) actuator ids
    wall_of_geom: dict  # geom id -> wall name
    geom_drone: np.ndarray  # (ngeom,) drone index of a geom or -1
    centroid_mocap: int
    thrust_mode: str  # "actuators" or "wrench"
    wrench: np.ndarray  # (6, 4) body-frame wrench per unit ctrl, torque about the body's COM
    notes: tuple[str, ...] = ()  # one line where the world differs from the drone file (for the CLI)

    def apply_thrusts(self, data: mujoco.MjData, f: np.ndarray) -> None:
        """Actuator ctrl f (N, 4) (rotor thrusts in newtons for per-rotor drones), clipped by the
        caller to the ctrl ranges."""
        if self.thrust_mode == "actuators":
            data.ctrl[self.actuators] = f
            return
        # the rotation from qpos: the configuration this mj_step will use (xmat is one step old)
        _wrench_into(
            data.qpos,
            self.drone_qpos,
            self.drone_bodies,
            np.ascontiguousarray(f, dtype=float),
            self.wrench,
            data.xfrc_applied,
        )


def _wrench_into(qpos, qadr, bodies, f, wrench, xfrc):
    """xfrc[bodies[i]] = (R_i F_i, R_i T_i) with (F_i, T_i) = W f_i the body-frame wrench (6, 4)
    of drone i's ctrl f_i and R_i the rotation of its unit quaternion qpos[qadr[i] + 3:7] =
    (w, x, y, z). Compiled: numpy's version cost 40 us a step at 70 drones, in calls."""
    wb = np.empty(6)
    r = np.empty((3, 3))
    for i in range(f.shape[0]):
        a = qadr[i] + 3
        w, x, y, z = qpos[a], qpos[a + 1], qpos[a + 2], qpos[a + 3]
        xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
        r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
        r[1, 0], r[1, 1], r[1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
        r[2, 0], r[2, 1], r[2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
        for k in range(6):
            acc = 0.0
            for j in range(4):
                acc += wrench[k, j] * f[i, j]
            wb[k] = acc
        b = bodies[i]
        for part in range(2):
            for row in range(3):
                xfrc[b, 3 * part + row] = (
                    r[row, 0] * wb[3 * part] + r[row, 1] * wb[3 * part + 1] + r[row, 2] * wb[3 * part + 2]
                )


def _materials(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="skybox",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.1, 0.15, 0.25],
        width=512,
        height=512,
    )
    spec.add_texture(
        name="checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.22, 0.24, 0.28],
        rgb2=[0.32, 0.34, 0.38],
        width=512,
        height=512,
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=[0.5, 0.5, 0.55],
    )
    spec.add_material(name="floor", textures=["", "checker"], texrepeat=[1, 1], texuniform=True, reflectance=0.15)
    spec.add_material(name="wall", rgba=[0.78, 0.74, 0.68, 1])
    spec.add_material(name="side", rgba=[0.7, 0.72, 0.78, 0.12])
    spec.add_material(name="frame", rgba=[1.0, 0.55, 0.05, 1], emission=0.4)


def build_scene(
    corridor: Corridor | None,
    drone_path: str | Path,
    positions: np.ndarray,
    timestep: float = 0.002,
    thrust_mode: str = "auto",
    visual: bool = True,
) -> Scene:
    """Corridor + N drones (at ``positions`` (N, 3), level) compiled into a model.

    ``timestep``: s, the scenario's physics_dt. ``thrust_mode``: "actuators", "wrench", or
    "auto" (wrench above ``WRENCH_ABOVE`` drones). The drone file's air (density, viscosity,
    wind) is carried into the world; its other options give way to the world's (``Scene.notes``).
    ``visual=False`` (runs nobody renders) leaves out what only shows: the drones' geoms that
    can collide with nothing, carry no mass and no fluid shape (see :func:`_without_visuals`),
    and the openings' frames. The flight is the same; a 70-drone ``mj_step`` is 30 % cheaper.
    """
    drone = load_drone(drone_path)
    positions = np.asarray(positions, dtype=float)
    if thrust_mode == "auto":
        thrust_mode = "wrench" if len(positions) > WRENCH_ABOVE else "actuators"
    if thrust_mode not in ("actuators", "wrench"):
        raise ValueError(f"thrust_mode must be auto, actuators or wrench, got {thrust_mode!r}")
    spec = _world_spec(timestep)
    wall_names = _add_corridor(spec, corridor, frames=visual)
    _add_cameras(spec)
    child, notes = _swarm_drone(spec, drone_path, visual, thrust_mode)
    _attach_drones(spec, child, positions, visual)
    return _compiled_scene(spec, len(positions), wall_names, thrust_mode, drone.body_wrench, notes)


def _world_spec(timestep: float) -> mujoco.MjSpec:
    """An empty world: the physics timestep (s), the offscreen buffer and shadow map for renders,
    the materials."""
    spec = mujoco.MjSpec()
    spec.copy_during_attach = True  # by reference, a freed child spec would leave dangling pointers
    spec.modelname = "swarm"
    spec.option.timestep = timestep
    spec.visual.global_.offwidth = 1920
    spec.visual.global_.offheight = 1080
    spec.visual.quality.shadowsize = 4096
    spec.stat.extent = 20.0
    _materials(spec)
    return spec


def _add_cameras(spec: mujoco.MjSpec) -> None:
    """The mocap body ``centroid`` (kept at the swarm's centre) and the cameras riding on it."""
    centroid = spec.worldbody.add_body(name="centroid", mocap=True, pos=[0, 0, 2])
    centroid.add_camera(name="chase", pos=[-16, -9, 7], xyaxes=[0.49, -0.87, 0, 0.25, 0.14, 0.96], fovy=55)
    centroid.add_camera(name="side", pos=[0, -24, 1], xyaxes=[1, 0, 0, 0, 0.05, 1], fovy=50)
    centroid.add_camera(name="top", pos=[0, 0, 30], xyaxes=[1, 0, 0, 0, 1, 0], fovy=55)


def _swarm_drone(
    spec: mujoco.MjSpec, drone_path: str | Path, visual: bool, thrust_mode: str
) -> tuple[mujoco.MjSpec, tuple[str, ...]]:
    """The drone file as a spec to attach N times, and the note on the options it gives way to:
    without its visual-only geoms unless ``visual``, with the world's options, no keyframes, its
    root bodies at the attach frame, and no actuators in ``"wrench"`` mode."""
    child = mujoco.MjSpec.from_file(str(drone_path))
    if not visual:
        _without_visuals(child)
    notes = _adopt_options(spec, child, Path(drone_path).name)
    for key in list(child.keys):  # a single drone's keyframes do not fit the swarm model
        child.delete(key)
    for body in child.bodies:  # the attach frame alone places the drone
        if body.parent is not None and body.parent.name == "world":
            body.pos = [0.0, 0.0, 0.0]
    if thrust_mode == "wrench":
        for act in list(child.actuators):
            child.delete(act)
    return child, notes


def _attach_drones(spec: mujoco.MjSpec, child: mujoco.MjSpec, positions: np.ndarray, visual: bool) -> None:
    """Drone i at ``positions[i]`` (N, 3) with prefix ``d{i}/``: one attach each, or replicated in
    one attach above ``REPLICATE_ABOVE`` drones, with one collision box each and (``visual``)
    one visual mesh per colour (:mod:`.replicas`)."""
    if len(positions) > REPLICATE_ABOVE:
        one_collision_box(child)
        if visual:
            one_mesh_per_colour(child)
        attach_replicas(spec, child, positions)
    else:
        for i, p in enumerate(positions):
            frame = spec.worldbody.add_frame(pos=p.tolist())
            spec.attach(child, frame=frame, prefix=drone_prefix(i))


def _compiled_scene(
    spec: mujoco.MjSpec,
    n: int,
    wall_names: dict[str, str],
    thrust_mode: str,
    body_wrench: np.ndarray,
    notes: tuple[str, ...],
) -> Scene:
    """Compile the world and find its parts by id: the n drones' free joints and bodies, their
    actuators (``"actuators"`` mode), each geom's drone and each wall geom's wall."""
    model = spec.compile()
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    bodies = np.array([model.jnt_bodyid[j] for j in free])
    body_drone = _body_drone(model, bodies)
    geom_drone = body_drone[model.geom_bodyid]
    acts = np.zeros((n, 4), dtype=int)
    if thrust_mode == "actuators":
        acts = _drone_actuators(model, body_drone, n)
    wall_of_geom = {}
    for g in range(model.ngeom):
        nm = model.geom(g).name
        if nm in wall_names:
            wall_of_geom[g] = wall_names[nm]
    return Scene(
        spec=spec,
        model=model,
        n_drones=n,
        drone_bodies=bodies,
        drone_qpos=np.array([model.jnt_qposadr[j] for j in free]),
        drone_qvel=np.array([model.jnt_dofadr[j] for j in free]),
        actuators=acts,
        wall_of_geom=wall_of_geom,
        geom_drone=geom_drone,
        centroid_mocap=int(model.body_mocapid[model.body("centroid").id]),
        thrust_mode=thrust_mode,
        wrench=np.ascontiguousarray(body_wrench, dtype=float),
        notes=notes,
    )


def _add_corridor(spec: mujoco.MjSpec, corridor: Corridor | None, frames: bool) -> dict[str, str]:
    """The lights, the floor, the corridor's sides and ceiling and its passage walls; returns the
    wall name of each collision geom (geom name -> wall)."""
    wb = spec.worldbody
    sun = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    wb.add_light(name="sun", type=sun, pos=[0, 0, 30], dir=[0.3, 0.2, -1], diffuse=[0.8, 0.8, 0.8], castshadow=True)
    wb.add_light(name="fill", type=sun, pos=[0, 0, 30], dir=[-0.3, -0.2, -1], diffuse=[0.3, 0.3, 0.3], castshadow=False)
    plane, box = mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_BOX
    wall_names: dict[str, str] = {}
    if corridor is None:
        wb.add_geom(name="corridor:floor", type=plane, size=[50, 50, FLOOR_GRID], material="floor")
        return wall_names
    cx = (corridor.x_min + corridor.x_max) / 2
    lx = (corridor.x_max - corridor.x_min) / 2
    wb.add_geom(
        name="corridor:floor",
        type=plane,
        size=[lx + 20, corridor.width / 2 + 20, FLOOR_GRID],
        pos=[cx, 0, 0],
        material="floor",
    )
    for sgn, part in ((1, "left"), (-1, "right")):
        nm = f"corridor:{part}"
        wb.add_geom(
            name=nm,
            type=box,
            size=[lx, 0.05, corridor.height / 2],
            pos=[cx, sgn * (corridor.width / 2 + 0.05), corridor.height / 2],
            material="side",
        )
        wall_names[nm] = part + "-wall"
    if corridor.ceiling:
        wb.add_geom(
            name="corridor:ceiling",
            type=box,
            size=[lx, corridor.width / 2, 0.05],
            pos=[cx, 0, corridor.height + 0.05],
            material="side",
        )
        wall_names["corridor:ceiling"] = "ceiling"
    for wall in corridor.walls:
        for nm in _add_wall(spec, corridor, wall, frames=frames):
            wall_names[nm] = wall.name
    return wall_names


def _without_visuals(child: mujoco.MjSpec) -> None:
    """Delete the drone's visual-only geoms (contype = conaffinity = 0, no fluid ellipsoid) if
    the bodies' masses and inertias stay exactly what they were; else keep every geom (a file
    whose visual geoms carry mass would otherwise fly differently)."""

    def inertia(sp: mujoco.MjSpec):
        m = sp.compile()
        return [getattr(m, f).copy() for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat")]

    def visual_only(sp: mujoco.MjSpec) -> list:
        return [g for g in sp.geoms if g.contype == 0 and g.conaffinity == 0 and g.fluid_ellipsoid == 0]

    gone = visual_only(child)
    if not gone:
        return
    trial = child.copy()
    before = inertia(trial)
    for g in visual_only(trial):
        trial.delete(g)
    try:
        after = inertia(trial)
    except ValueError:  # without them a body has no mass left to compile
        return
    if all(np.array_equal(a, b) for a, b in zip(before, after)):
        for g in gone:
            child.delete(g)


def _body_drone(model: mujoco.MjModel, bodies: np.ndarray) -> np.ndarray:
    """(nbody,) drone index of each body (-1 outside the drones): a drone's parts may sit in
    child bodies of its free body, so walk up the tree; ids only, names may be empty."""
    out = -np.ones(model.nbody, dtype=int)
    out[bodies] = np.arange(len(bodies))
    for b in range(1, model.nbody):  # parents come before their children
        if out[b] < 0:
            out[b] = out[model.body_parentid[b]]
    return out


def _drone_actuators(model: mujoco.MjModel, body_drone: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) actuator ids of each drone, in the drone file's order (attach keeps it)."""
    owner = body_drone[model.site_bodyid[model.actuator_trnid[:, 0]]]
    acts = [np.flatnonzero(owner == i) for i in range(n)]
    if any(len(a) != 4 for a in acts) or (owner < 0).any():
        raise ValueError(f"expected four actuators on each drone's sites, found {[len(a) for a in acts]}")
    return np.array(acts, dtype=int)


# the air: the drone file's own <option> values, carried into the world (attach would drop them)
FLUID_OPTIONS = ("density", "viscosity", "wind")
# MJCF keywords of the enumerated options, by value
_OPTION_WORDS = {
    "integrator": ("Euler", "RK4", "implicit", "implicitfast"),
    "cone": ("pyramidal", "elliptic"),
    "solver": ("PGS", "CG", "Newton"),
    "jacobian": ("dense", "sparse", "auto"),
}


def _adopt_options(spec: mujoco.MjSpec, child: mujoco.MjSpec, drone: str) -> tuple[str, ...]:
    """Carry the drone file's air into the world; keep the world's other options and say so.

    MjSpec.attach keeps the parent's <option> and has MuJoCo print an "Attach conflict"
    warning for every field that differs. The child is therefore given the world's values
    before it is attached, and each field where the drone file differed is listed in one note
    (e.g. the timestep, which the scenario's physics_dt sets)."""
    for f in FLUID_OPTIONS:
        setattr(spec.option, f, getattr(child.option, f))
    kept = []
    for f in sorted(a for a in dir(spec.option) if not a.startswith("_")):
        world, own = getattr(spec.option, f), getattr(child.option, f)
        if not np.array_equal(world, own):
            why = " (the scenario's physics_dt)" if f == "timestep" else ""
            kept.append(f"{f} {_option_text(f, world)}{why}, not the drone file's {_option_text(f, own)}")
            setattr(child.option, f, world)
    return (f"{drone}: the world keeps its own " + "; ".join(kept),) if kept else ()


def _option_text(field: str, value) -> str:
    if field in _OPTION_WORDS and 0 <= int(value) < len(_OPTION_WORDS[field]):
        return _OPTION_WORDS[field][int(value)]
    if field == "timestep":
        return f"{value:g} s"
    return " ".join(f"{v:g}" for v in np.atleast_1d(value))


def _add_wall(spec: mujoco.MjSpec, corridor: Corridor, wall: Wall, frames: bool = True) -> list[str]:
    """Add a passage wall (its convex pieces: boxes, and prisms beside rotated edges) and the
    openings' frames; return the wall's geom names."""
    wb = spec.worldbody
    names = []
    half_t = wall.thickness / 2
    for k, p in enumerate(wall_pieces(wall, -corridor.width / 2, corridor.width / 2, corridor.height)):
        nm = f"wall:{wall.name}:{k}"
        if p.flat:
            wb.add_geom(
                name=nm,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[half_t, (p.y1 - p.y0) / 2, (p.t0 - p.b0) / 2],
                pos=[wall.x, (p.y0 + p.y1) / 2, (p.b0 + p.t0) / 2],
                material="wall",
            )
        else:
            yz = p.corners()
            spec.add_mesh(
                name=nm,
                uservert=np.vstack([np.column_stack([np.full(len(yz), x), yz]) for x in (-half_t, half_t)])
                .ravel()
                .tolist(),
            )
            wb.add_geom(name=nm, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=nm, pos=[wall.x, 0, 0], material="wall")
        names.append(nm)
    for op in wall.openings if frames else ():  # visual frame on the exact opening outline
        poly = opening_polygon(op)
        for j in range(4):
            (ya, za), (yb, zb) = poly[j], poly[(j + 1) % 4]
            x = wall.x - half_t - 0.01
            wb.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[x, ya, za, x, yb, zb],
                size=[0.03, 0, 0],
                material="frame",
                contype=0,
                conaffinity=0,
                group=1,
            )
    return names


_wrench_into = compiled(_wrench_into)
