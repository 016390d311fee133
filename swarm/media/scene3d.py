"""The 3-D scene of a run in a viser server: the corridor, the drones and the overlays.

:class:`Stage` builds the static part once (the floor, the corridor's sides and ceiling, each
passage wall with its real holes from :func:`swarm.world.walls.wall_pieces`, each opening framed
in orange and labelled with its verdict, the drones' whole paths) and moves the rest frame by
frame (:meth:`Stage.show`): the drones as one instanced mesh built from the drone model's visual
geoms, each in a halo (leaders red, followers blue), the planner targets as green ghosts, the neighbour graph as
blue lines from each neighbour j to follower i, and each contact as a magenta marker from the
time it happened.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..world.walls import opening_polygon, wall_pieces
from .painter import halo_radii

__all__ = ["FOLLOWER", "GHOST", "LEADER", "Stage", "corridor_meshes", "drone_mesh"]

LEADER = (235, 64, 52)
FOLLOWER = (51, 128, 255)
GHOST = (51, 255, 102)
EDGE = (64, 158, 230)
FRAME = (255, 140, 0)
CONTACT = (255, 0, 200)
WALL = (150, 150, 160)


def drone_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) in m, body frame, and faces (F, 3) of a drone's visual geoms, simplified.

    Each visual geom (``contype`` and ``conaffinity`` 0; every geom when there is none) becomes a
    primitive: a box, a cylinder (cylinders and capsules, 12 sides), a low-poly sphere or
    ellipsoid, and a mesh its bounding box. Placed as in the drone's rest pose, relative to its
    free body.
    """
    import mujoco  # the media layer loads MuJoCo only where it draws a drone

    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = next(
        (
            b
            for b in range(model.nbody)
            if model.body_jntnum[b] and model.jnt_type[model.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE
        ),
        1,
    )
    world_from_body = np.eye(4)
    world_from_body[:3, :3], world_from_body[:3, 3] = data.xmat[body].reshape(3, 3), data.xpos[body]
    body_from_world = np.linalg.inv(world_from_body)
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    visual = [g for g in geoms if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0] or geoms
    parts = []
    for g in visual:
        part = _primitive(mujoco, model, g)
        if part is None:
            continue
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        part.apply_transform(body_from_world @ pose)
        parts.append(part)
    if not parts:
        parts = [trimesh.creation.box(extents=(0.3, 0.3, 0.05))]
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def _primitive(mujoco, model, g: int):
    kind, size = model.geom_type[g], model.geom_size[g]
    t = mujoco.mjtGeom
    if kind == t.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if kind == t.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=12)
    if kind == t.mjGEOM_CAPSULE:
        return trimesh.creation.cylinder(radius=size[0], height=2 * (size[1] + size[0]), sections=8)
    if kind in (t.mjGEOM_SPHERE, t.mjGEOM_ELLIPSOID):
        s = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        s.apply_scale(size if kind == t.mjGEOM_ELLIPSOID else size[0])
        return s
    if kind == t.mjGEOM_MESH:
        return trimesh.creation.box(extents=2 * model.geom_rbound[g] * np.array([0.7, 0.7, 0.2]))
    return None


def _prism(y_z: np.ndarray, x: float, thickness: float) -> trimesh.Trimesh:
    """A wall piece: the quadrilateral ``y_z`` (4, 2) of the wall plane, ``thickness`` m thick at ``x``."""
    front = np.column_stack([np.full(4, x - thickness / 2), y_z])
    back = front + [thickness, 0.0, 0.0]
    return trimesh.convex.convex_hull(np.vstack([front, back]))


def corridor_meshes(corridor) -> list[tuple[str, trimesh.Trimesh, tuple[int, int, int], float]]:
    """(name, mesh, rgb, opacity) of the floor, sides, ceiling and each passage wall (its holes cut)."""
    w, h = corridor.width, corridor.height
    length, cx = corridor.x_max - corridor.x_min, (corridor.x_max + corridor.x_min) / 2
    out = [("floor", _box((length, w, 0.05), (cx, 0.0, -0.025)), (90, 95, 100), 1.0)]
    for side, y in (("left", w / 2), ("right", -w / 2)):
        out.append((f"side-{side}", _box((length, 0.05, h), (cx, y, h / 2)), (120, 130, 140), 0.15))
    if corridor.ceiling:
        out.append(("ceiling", _box((length, w, 0.05), (cx, 0.0, h)), (120, 130, 140), 0.1))
    for wall in corridor.walls:
        pieces = [_prism(p.corners(), wall.x, wall.thickness) for p in wall_pieces(wall, -w / 2, w / 2, h)]
        if pieces:
            whole = trimesh.util.concatenate(pieces)
            assert isinstance(whole, trimesh.Trimesh)
            out.append((f"wall-{wall.name}", whole, WALL, 0.85))
    return out


def _box(extents, centre) -> trimesh.Trimesh:
    b = trimesh.creation.box(extents=extents)
    b.apply_translation(centre)
    return b


def _path_segments(pos: np.ndarray) -> np.ndarray:
    """(F, 3) path to (F - 1, 2, 3) segments."""
    return np.stack([pos[:-1], pos[1:]], axis=1)


class Stage:
    """The scene of one replay in a viser server: built once, posed frame by frame."""

    def __init__(self, server, replay):
        self.server, self.replay = server, replay
        scene = server.scene
        scene.set_up_direction("+z")
        scene.world_axes.visible = False  # the corridor shows the way
        scene.configure_default_lights(cast_shadow=False)  # shadows and the image-based light cost software
        scene.configure_environment_map(None)  # WebGL most of a frame, and wash out the colours
        n = replay.n
        self.colors = np.array([LEADER if i in replay.leaders else FOLLOWER for i in range(n)], np.uint8)
        if replay.corridor is not None:
            self._corridor(replay.corridor)
        if replay.pos is not None and len(replay.pos) > 1:
            self._paths(replay.pos)
        first = replay.pos[0] if replay.pos is not None else replay.targets[0]
        self.drones, (halo_r, ghost_r) = None, (0.45, 0.12)
        if replay.pos is not None:
            from ..world.drone import load_drone  # MuJoCo: only where a drone is drawn

            verts, faces = drone_mesh(replay.drone)
            halo_r, ghost_r = halo_radii(load_drone(replay.drone).radius)
            self.drones = scene.add_batched_meshes_simple(
                "/drones",
                verts,
                faces,
                batched_wxyzs=self._wxyz(0),
                batched_positions=first,
                batched_colors=self.colors,
                lod="off",
            )
            halo = trimesh.creation.icosphere(subdivisions=2, radius=halo_r)
            self.halos = scene.add_batched_meshes_simple(
                "/drones-halo",
                halo.vertices,
                halo.faces,
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
                batched_positions=first,
                batched_colors=self.colors,
                opacity=0.6,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
        self.ghosts = None
        if replay.targets is not None:
            ball = trimesh.creation.icosphere(subdivisions=1, radius=0.35 if replay.pos is None else ghost_r)
            ghost_colors = self.colors if replay.pos is None else np.tile(np.array(GHOST, np.uint8), (n, 1))
            self.ghosts = scene.add_batched_meshes_simple(
                "/targets",
                ball.vertices,
                ball.faces,
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
                batched_positions=replay.targets[0],
                batched_colors=ghost_colors,
                opacity=0.45 if replay.pos is not None else None,
                lod="off",
                cast_shadow=False,
            )
        self.graph = None
        if replay.edges:
            self.graph = scene.add_line_segments(
                "/graph", self._edges(first), colors=EDGE, thickness=2.0, thickness_units="screen"
            )
        self.shown_contacts = 0

    def _corridor(self, corridor) -> None:
        scene = self.server.scene
        for name, mesh, rgb, opacity in corridor_meshes(corridor):
            scene.add_mesh_simple(
                f"/corridor/{name}",
                mesh.vertices,
                mesh.faces,
                color=rgb,
                opacity=None if opacity >= 1 else opacity,
                side="double",
                cast_shadow=False,
            )
        verdict = {v.name: v for v in self.replay.verdicts}
        for wall in corridor.walls:
            for op in wall.openings:
                ring = np.column_stack([np.full(4, wall.x - wall.thickness / 2 - 0.02), opening_polygon(op)])
                scene.add_line_segments(
                    f"/openings/{op.name}/frame",
                    np.stack([ring, np.roll(ring, -1, 0)], 1),
                    colors=FRAME,
                    thickness=4.0,
                    thickness_units="screen",
                )
                v = verdict.get(op.name)
                text = (
                    op.name
                    if v is None
                    else f"{op.name}: {'passed' if v.passed else 'BLOCKED'} ({v.through}/{v.n} through)"
                )
                top = ring[np.argmax(ring[:, 2])] + [0.0, 0.0, 0.4]
                scene.add_label(f"/openings/{op.name}/label", text, position=top, anchor="bottom-center")

    def _paths(self, pos: np.ndarray) -> None:
        segs = np.concatenate([_path_segments(pos[:, i]) for i in range(pos.shape[1])])
        cols = np.concatenate([np.tile(self.colors[i], (len(pos) - 1, 2, 1)) for i in range(pos.shape[1])])
        self.server.scene.add_line_segments(
            "/trails", segs.astype(np.float32), colors=cols, thickness=1.0, thickness_units="screen"
        )

    def _wxyz(self, k: int) -> np.ndarray:
        q = self.replay.quat
        return np.tile([1.0, 0.0, 0.0, 0.0], (self.replay.n, 1)) if q is None else q[k]

    def _edges(self, pos: np.ndarray) -> np.ndarray:
        e = np.array(self.replay.edges, dtype=int).reshape(-1, 2)
        return np.stack([pos[e[:, 1]], pos[e[:, 0]]], axis=1).astype(np.float32)

    def show(self, k: int) -> None:
        """Pose frame ``k`` of the replay: drones, targets, graph, and the contacts up to its time."""
        r = self.replay
        self.pose(
            r.pos[k] if r.pos is not None else None, self._wxyz(k), r.targets[k] if r.targets is not None else None
        )
        while self.shown_contacts < len(r.contacts) and r.contacts[self.shown_contacts].t <= r.t[k] + 1e-9:
            self.contact(r.contacts[self.shown_contacts])

    def pose(self, pos: np.ndarray | None, wxyz: np.ndarray, targets: np.ndarray | None) -> None:
        """Move the drones to ``pos`` (N, 3) m with attitudes ``wxyz`` (N, 4), the ghosts to ``targets`` (N, 3)."""
        if self.drones is not None and pos is not None:
            self.drones.batched_positions = pos
            self.drones.batched_wxyzs = wxyz
            self.halos.batched_positions = pos
        if self.ghosts is not None and targets is not None:
            self.ghosts.batched_positions = targets
        shown = pos if pos is not None else targets
        if self.graph is not None and shown is not None:
            self.graph.points = self._edges(shown)

    def contact(self, c) -> None:
        """A contact's marker and label, from now on."""
        k = self.shown_contacts
        self.server.scene.add_icosphere(f"/contacts/{k}", radius=0.3, color=CONTACT, position=c.pos, opacity=0.7)
        self.server.scene.add_label(
            f"/contacts/{k}/label",
            f"t = {c.t:.2f} s: drone {c.drone} hit {c.what}",
            position=(0.0, 0.0, 0.4),
            anchor="bottom-center",
        )
        self.shown_contacts += 1
