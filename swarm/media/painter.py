"""One frame of a run's video: the cameras' views, the overlay geometry and the text.

:class:`Painter` draws what :mod:`.render`'s worker flies: each drone with a halo (leaders red,
followers blue) and a half-second trail, its planner target as a ghost sphere, the neighbour graph
as arrows (:func:`graph_segments`), the see-through walls, and a text line with time, maneuver phase
(:func:`maneuver_phase`) and formation error. It records what each view showed (:class:`Visibility`).
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..planning.planner import formation_error
from .camera import FOVY, Box, Director, Opening3, SeeThrough, bbox_corners, inside_frame
from .visibility import Visibility

LARGE_SWARM = 100  # drones: above this, each trail is drawn with 4 segments and the graph without heads

__all__ = ["Painter", "fast_quality", "graph_segments", "maneuver_phase"]


def graph_segments(
    pos: np.ndarray, edges, forward: np.ndarray, rim: float = 0.5, head: float = 0.7, wing: float = 0.3
) -> np.ndarray:
    """Line segments (M, 2, 3) that draw each edge (i, j) as an arrow from neighbour j to follower i.

    The head's tip sits ``rim`` short of agent i (outside its halo) and its two wings lie in the
    image plane (perpendicular to the camera's ``forward``), so the head reads from any view.
    Edges shorter than ``rim + head``, or seen end-on, get no head; ``head = 0``: lines alone.
    """
    edges = np.asarray(edges, dtype=int).reshape(-1, 2)
    pi, pj = pos[edges[:, 0]], pos[edges[:, 1]]
    u = pi - pj
    length = np.linalg.norm(u, axis=1)
    side = np.cross(u, forward)
    side_len = np.linalg.norm(side, axis=1)
    head_on = (head > 0) & (length >= rim + head) & (side_len >= 1e-6 * length)
    u = u / np.where(head_on, length, 1.0)[:, None]  # the headless rows are dropped below
    side = side / np.where(head_on, side_len, 1.0)[:, None]
    tip = pi - rim * u
    segs = np.stack(  # (E, 3, 2, 3): each edge's line, then its two wings
        [
            np.stack([pj, pi], axis=1),
            np.stack([tip, tip - head * u + wing * side], axis=1),
            np.stack([tip, tip - head * u - wing * side], axis=1),
        ],
        axis=1,
    )
    keep = np.column_stack([np.ones(len(edges), bool), head_on, head_on])
    return segs[keep].reshape(-1, 2, 3)


def maneuver_phase(sc, t: float) -> str:
    """The maneuver's phase at paper time ``t`` (s): take-off, hold shape, reshaping or final."""
    keys = sc.schedule.keyframes
    for k0, k1 in zip(keys, keys[1:]):
        if k0.t <= t < k1.t:
            same = np.allclose(k0.shape, k1.shape) and k0.scale == k1.scale and np.allclose(k0.rotation, k1.rotation)
            return "hold shape" if same else "reshaping"
    return "take-off" if t < keys[0].t else "final"


def halo_radii(drone_radius: float) -> tuple[float, float]:
    """Radii (m) of a drone's halo and of its target's ghost: 2.5 times and once the drone's
    horizontal radius (m), at most 0.45 m and 0.12 m. The halo shows a small drone in a long
    corridor; scaled with the drone, the halos of a small drone's close formation (the lab's
    Crazyflies 0.36 m apart) stay apart."""
    return min(0.45, 2.5 * drone_radius), min(0.12, drone_radius)


class Painter:
    """Draws one frame of the run: the cameras' views with the overlay geometry, then the text,
    and records what each view showed (camera, bounding box in frame, drone pixels)."""

    HALO_LEADER = np.array([0.95, 0.25, 0.2, 0.45], np.float32)
    HALO_FOLLOWER = np.array([0.2, 0.5, 1.0, 0.45], np.float32)
    GHOST = np.array([0.2, 1.0, 0.4, 0.35], np.float32)
    EDGE = np.array([0.25, 0.62, 0.9, 1.0], np.float32)
    PANE_ALPHA = 0.2  # a see-through wall's pane

    def __init__(self, sim, job):
        import mujoco  # in the worker only (see _render_frames)

        self.mj, self.sim, self.job = mujoco, sim, job
        self.model = model = sim.model
        if job.fast:
            fast_quality(model)
        model.vis.global_.offwidth, model.vis.global_.offheight = job.width, job.height
        model.vis.global_.fovy = FOVY  # the free cameras' field of view
        fm = sim.sc.formation
        self.fm, self.n = fm, fm.n
        self.edges = [(i, j) for i in fm.followers for j in fm.neighbors[i]]
        self.trail_len = max(2, job.fps // 2)  # half a second of each drone's path
        # a large swarm's overlay: about 12 geoms a drone (the arrowheads and the trails' 15 segments
        # would be 40, and a 1,000-drone frame three times slower), its drones drawn in full
        self.large = self.n > LARGE_SWARM
        if self.large:  # lines without heads: a pair that measures each other is one line
            self.edges = sorted({(max(i, j), min(i, j)) for i, j in self.edges})
        k = self.trail_len
        self.trail_points = np.unique(np.linspace(0, k - 1, 5 if self.large else k).round().astype(int))
        # every geom and site of the model, a pane per wall and the overlay: nothing left out
        self.overlay_geoms = self.n * (len(self.trail_points) + 1) + (1 if self.large else 3) * len(self.edges)
        walls = len(sim.sc.corridor.walls) if sim.sc.corridor else 0
        # a spatial tendon draws a geom per segment: at most one per wrap and one per tendon
        max_geom = model.ngeom + model.nsite + model.nwrap + model.ntendon + walls + self.overlay_geoms
        self.renderer = mujoco.Renderer(model, job.height, job.width, max_geom=max_geom)  # after the settings
        self.seg_renderer = self.renderer
        if model.vis.quality.offsamples and job.measure_every:
            # multisampling blends the segmentation's colour ids at every edge: a context without it
            samples, model.vis.quality.offsamples = model.vis.quality.offsamples, 0
            self.seg_renderer = mujoco.Renderer(model, job.height, job.width, max_geom=max_geom)
            model.vis.quality.offsamples = samples
        self.opt = mujoco.MjvOption()
        self.seg_opt = mujoco.MjvOption()
        self.seg_opt.sitegroup[:] = 0  # the drones' geoms alone: no rotor discs
        self.view = mujoco.MjData(model)  # what the frame shows, while the physics thread moves on
        self.halo = [self.HALO_LEADER if i in fm.leaders else self.HALO_FOLLOWER for i in range(fm.n)]
        self.halo_radius, self.ghost_radius = halo_radii(sim.drone.radius)
        self.font = _font(max(12, job.height // 30))
        self.small = _font(max(10, job.height // 22))
        self.legend = self._legend()
        pos0 = sim.data.qpos[sim.state.qp[:, :3]]
        self.trail = np.repeat(pos0[:, None, :], self.trail_len, axis=1)  # (n, K, 3), newest last
        self.vel = np.zeros_like(pos0)
        self._cameras(mujoco)
        self.rec: dict[str, tuple[list, list, list, list]] = {
            v: ([], [], [], []) for v in job.cams
        }  # camera, bbox inside, measured frame, pixels
        self.drawn = 0

    def _cameras(self, mujoco) -> None:
        """The views' director, the walls' boxes and geoms (drawn see-through or left out of the
        segmentation pass) and one free mjvCamera per view."""
        from ..world.walls import opening_polygon

        model, scene, job, corridor = self.model, self.sim.scene, self.job, self.sim.sc.corridor
        names = [w.name for w in corridor.walls] if corridor is not None else []
        geoms: dict[str, list[int]] = {}
        for g, name in scene.wall_of_geom.items():
            geoms.setdefault(name, []).append(g)
        boxes = []
        walls = {w.name: w for w in corridor.walls} if corridor is not None else {}
        for name, gs in geoms.items():
            if name in walls:  # a passage wall spans the corridor (its pieces may be prisms)
                w = walls[name]
                lo = np.array([w.x - w.thickness / 2, -corridor.width / 2, 0.0])
                hi = np.array([w.x + w.thickness / 2, corridor.width / 2, corridor.height])
            else:  # the corridor's sides and ceiling: boxes
                lo = (model.geom_pos[gs] - model.geom_size[gs]).min(axis=0)
                hi = (model.geom_pos[gs] + model.geom_size[gs]).max(axis=0)
            boxes.append(Box(name, lo, hi, int(np.argmin(hi - lo))))
        self.walls = [b for b in boxes if b.name in names]  # passage walls: see-through when in the way
        self.wall_geoms = [np.array(geoms[b.name]) for b in self.walls]
        self.clear_geoms = np.array([g for b in boxes if b.name not in names for g in geoms[b.name]], dtype=int)
        # a see-through wall: its pieces hidden, one pane over the whole wall (pieces drawn
        # translucent would stack a face wherever they meet)
        rgba = [
            model.mat_rgba[model.geom_matid[g[0]]] if model.geom_matid[g[0]] >= 0 else model.geom_rgba[g[0]]
            for g in self.wall_geoms
        ]
        self.pane = [np.array([*c[:3], self.PANE_ALPHA], np.float32) for c in rgba]
        self.groups = model.geom_group.copy()
        in_order = corridor.walls if corridor is not None else ()
        openings = [
            Opening3(w.name, w.x, np.array([[w.x, y, z] for op in w.openings for y, z in opening_polygon(op)]))
            for w in in_order
            if w.openings
        ]
        self.aspect = job.width / job.height
        self.director = Director(
            job.cams, self.aspect, boxes, openings, corridor, between="front" if len(job.cams) > 1 else "chase"
        )
        self.see = SeeThrough(self.walls, job.cams)
        self.cams = {v: mujoco.MjvCamera() for v in job.cams}
        for cam in self.cams.values():
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE

    def _legend(self) -> list[tuple[str, tuple[int, int, int]]]:
        fm = self.fm

        def rgb(c):
            return tuple(int(255 * v) for v in c[:3])

        who = f"{self.sim.sc.name}: {len(fm.leaders)} leaders (halo)"
        legend = [(who, rgb(self.HALO_LEADER))]
        legend += [(f"{len(fm.followers)} followers (halo)", rgb(self.HALO_FOLLOWER))] if fm.followers else []
        return legend + [
            ("sphere: planner target", rgb(self.GHOST)),
            ("lines: neighbour graph" if self.large else "arrows: neighbour graph, j -> i", rgb(self.EDGE)),
        ]

    def snapshot(self):
        """Copy what this frame shows before the physics thread moves on: (drone positions, targets,
        paper time, formation error)."""
        sim, data, view = self.sim, self.sim.data, self.view
        view.qpos[:], view.mocap_pos[:], view.mocap_quat[:] = data.qpos, data.mocap_pos, data.mocap_quat
        pos = data.qpos[sim.state.qp[:, :3]].copy()
        err = float(formation_error(self.fm, sim.planner.states()[None, :, :1])[0])
        return pos, sim.ref.pos.copy(), sim.t, err

    def track(self, pos: np.ndarray) -> dict:
        """Advance the trails, the cameras and the walls' opacity to this frame (drawn or not):
        {view: (Pose, label, (walls,) see-through)}."""
        dt = 1.0 / self.job.fps
        self.vel = (pos - self.trail[:, -1]) / dt
        self.trail = np.concatenate([self.trail[:, 1:], pos[:, None]], axis=1)
        shots = self.director.update(pos, self.vel, dt)
        return {v: (pose, label, self.see.update(v, pose.pos, pos, self.vel, dt)) for v, (pose, label) in shots.items()}

    def frame(
        self, shots: dict, pos: np.ndarray, targets: np.ndarray, t: float, err: float, measure: bool = False
    ) -> np.ndarray:
        mj, model, view, job = self.mj, self.model, self.view, self.job
        mj.mj_kinematics(model, view)
        mj.mj_camlight(model, view)
        tiles = [self._view(cam, shots[cam], pos, targets, measure) for cam in job.cams]
        self.drawn += 1
        frame = tiles[0] if len(tiles) == 1 else np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        head = f"t = {t:6.2f} s   {maneuver_phase(self.sim.sc, t)}   formation error {err:.3f} m"
        if len(tiles) == 1 and shots[job.cams[0]][1] != job.cams[0]:  # the opening view: which shot
            head += f"   [{shots[job.cams[0]][1]}]"
        draw.text((12, 8), head, fill=(255, 255, 255), font=self.font)
        if len(tiles) > 1:
            self._labels(draw, [shots[v][1] for v in job.cams])
        return np.asarray(img)

    def _labels(self, draw, labels: list[str]) -> None:
        """The grid: each tile's view at its foot, and the legend along the top tile's top edge."""
        w, h = self.job.width, self.job.height
        dy = max(11, h // 20)
        for k, label in enumerate(labels):
            x0, y0 = (k % 2) * w, (k // 2) * h
            draw.text((x0 + 8, y0 + h - dy - 4), label, fill=(255, 255, 230), font=self.small)
        x, y = w + 8, h + 4
        rows = max(1, int(0.15 * h) // dy)  # the top view frames its box in the middle 70 %
        for text, colour in self.legend:  # rows along the top tile's upper edge, above the framed box
            step = int(draw.textlength(text, font=self.small)) + 14
            if x + step > 2 * w and x > w + 8:
                x, y = w + 8, y + dy
                if y >= h + 4 + rows * dy:
                    break
            draw.text((x, y), text, fill=colour, font=self.small)
            x += step

    def _view(self, name: str, shot, pos: np.ndarray, targets: np.ndarray, measure: bool) -> np.ndarray:
        mj, r = self.mj, self.renderer
        pose, _, clear = shot
        cam = self.cams[name]
        cam.lookat[:], cam.distance = pose.lookat, pose.distance
        cam.azimuth, cam.elevation = pose.azimuth, pose.elevation
        with self._hidden(self._clear_geoms(clear, self.job.fast)):
            r.update_scene(self.view, camera=cam, scene_option=self.opt)
        scn = r.scene
        if self.job.fast:
            scn.flags[mj.mjtRndFlag.mjRND_SHADOW] = 0
            scn.flags[mj.mjtRndFlag.mjRND_REFLECTION] = 0
        for k in np.flatnonzero(clear):
            if scn.ngeom < scn.maxgeom:
                w = self.walls[k]
                scn.ngeom += 1
                mj.mjv_initGeom(
                    scn.geoms[scn.ngeom - 1],
                    mj.mjtGeom.mjGEOM_BOX,
                    (w.hi - w.lo) / 2,
                    (w.hi + w.lo) / 2,
                    np.eye(3).ravel(),
                    self.pane[k],
                )
        if scn.maxgeom - scn.ngeom >= self.overlay_geoms:  # sized for it: a scene never overflows
            self._overlay(scn, pos, targets)
        img = r.render()
        rec = self.rec[name]
        rec[0].append(pose.pos)
        rec[1].append(inside_frame(bbox_corners(pos), pose, self.aspect))
        if measure:
            rec[2].append(self.drawn)
            rec[3].append(self._drone_pixels(cam, clear))
        return img

    def _clear_geoms(self, clear: np.ndarray, sides: bool) -> np.ndarray:
        """Geoms to leave out: the see-through walls' boxes, and with ``sides`` the corridor's
        see-through side walls and ceiling."""
        parts = [self.clear_geoms] if sides else []
        walls = [g for k, g in enumerate(self.wall_geoms) if clear[k]]
        return np.concatenate([*parts, *walls, np.zeros(0)]).astype(int)

    @contextmanager
    def _hidden(self, geoms: np.ndarray):
        """Geoms moved to a group that no option shows, for one mjv_updateScene."""
        self.model.geom_group[geoms] = 5
        try:
            yield
        finally:
            self.model.geom_group[geoms] = self.groups[geoms]

    def _drone_pixels(self, cam, clear: np.ndarray) -> np.ndarray:
        """(n,) pixels of each drone's geoms in a segmentation render of this view, with the
        see-through walls and the corridor's see-through sides left out (they hide nothing) and
        no overlay or sites."""
        mj, r = self.mj, self.seg_renderer
        with self._hidden(self._clear_geoms(clear, True)):
            r.update_scene(self.view, camera=cam, scene_option=self.seg_opt)
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        ids = seg[..., 0][seg[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)]
        owner = self.sim.scene.geom_drone[ids]
        return np.bincount(owner[owner >= 0], minlength=self.n)

    def visibility(self) -> dict:
        """{view: Visibility} of the frames drawn so far."""
        return {
            v: Visibility(
                view=v,
                camera=np.array(c, dtype=float).reshape(-1, 3),
                bbox_inside=np.array(b, dtype=bool),
                measured=np.array(m, dtype=int),
                pixels=np.array(p, dtype=int).reshape(-1, self.n),
            )
            for v, (c, b, m, p) in self.rec.items()
        }

    def _overlay(self, scn, pos: np.ndarray, targets: np.ndarray) -> None:
        """Halos (leaders red, followers blue), planner targets as ghosts, trails and graph arrows."""
        mj, eye = self.mj, np.eye(3).ravel()

        def add():
            scn.ngeom += 1
            return scn.geoms[scn.ngeom - 1]

        halo, ghost = [self.halo_radius, 0, 0], [self.ghost_radius, 0, 0]
        for i, p in enumerate(pos):
            mj.mjv_initGeom(add(), mj.mjtGeom.mjGEOM_SPHERE, halo, p, eye, self.halo[i])
        for p in targets:
            mj.mjv_initGeom(add(), mj.mjtGeom.mjGEOM_SPHERE, ghost, p, eye, self.GHOST)
        trail, k_len, pts = self.trail, self.trail_len, self.trail_points
        # mjv_connector sets only the shape: mjv_initGeom first, or the geom keeps whatever material
        # and texture ids its slot held (MuJoCo then crashed in settexture, now and then)
        zero, rgba = np.zeros(3), np.ones(4, np.float32)
        for i in range(self.n):  # darker with age (opaque: blended lines cost llvmpipe twice)
            for k0, k1 in zip(pts[:-1], pts[1:]):
                rgba[:3] = self.halo[i][:3] * (0.3 + 0.7 * k1 / k_len)
                g = add()
                mj.mjv_initGeom(g, mj.mjtGeom.mjGEOM_LINE, zero, zero, eye, rgba)
                mj.mjv_connector(g, mj.mjtGeom.mjGEOM_LINE, 3.0, trail[i, k0], trail[i, k1])
        head = 0.0 if self.large else 0.7
        for a, b in graph_segments(pos, self.edges, np.array(scn.camera[0].forward), head=head):
            g = add()
            mj.mjv_initGeom(g, mj.mjtGeom.mjGEOM_LINE, zero, zero, eye, self.EDGE)
            mj.mjv_connector(g, mj.mjtGeom.mjGEOM_LINE, 2.0, a, b)


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # older Pillow: fixed-size bitmap font
        return None


def fast_quality(model) -> None:
    """Software GL spends most of a frame on shadows, reflections and multisampling, on the
    triangles of round geoms (rotors, frames, halos: tessellated coarser than the default
    28 x 16) and on blending the see-through side walls and ceiling over the frame (hidden)."""
    model.vis.quality.offsamples = 0
    model.vis.quality.shadowsize = 1
    model.vis.quality.numslices, model.vis.quality.numstacks = 16, 10
    see_through = [
        g for g in range(model.ngeom) if model.geom(g).name in ("corridor:left", "corridor:right", "corridor:ceiling")
    ]
    model.geom_group[see_through] = 5
