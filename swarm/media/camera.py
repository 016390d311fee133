"""Where the video's cameras stand, frame after frame: pure geometry (numpy only, no MuJoCo).

Every view is a free camera given by a look-at point, a distance and MuJoCo's azimuth and
elevation (degrees; ``forward = (cos el cos az, cos el sin az, sin el)``, ``pos = lookat -
distance forward``). Its direction is fixed and its distance follows the formation's extent
(:func:`framing_distance`): the formation's bounding box fills the same share of the frame
whatever the number of drones or the shape. The render worker turns each :class:`Pose` into an
``mjvCamera`` and draws a wall see-through while it stands between the camera and a drone
(:class:`SeeThrough`); :func:`keep_out` keeps the camera out of every wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Box",
    "Director",
    "Opening3",
    "Pose",
    "Rig",
    "SeeThrough",
    "View",
    "VIEWS",
    "bbox_corners",
    "direction",
    "framing_distance",
    "inside_frame",
    "keep_out",
    "project",
    "segments_hit_box",
    "FOVY",
]

FOVY = 40.0  # deg, vertical field of view of every view (MuJoCo's free camera: vis.global.fovy)
PAD = 0.35  # m, the bounding box reaches this far beyond the drones' centres (half the F450's span)
MARGIN = 0.4  # m, the camera keeps this far from any wall face (beyond the 0.2 m near plane)


@dataclass(frozen=True)
class Pose:
    """A free camera: where it looks, from how far and from which direction (degrees)."""

    lookat: np.ndarray  # (3,) m
    distance: float  # m
    azimuth: float  # deg
    elevation: float  # deg, negative looks down
    pos: np.ndarray  # (3,) m, the camera (after keep_out)


@dataclass(frozen=True)
class Box:
    """An axis-aligned wall: corners lo, hi (3,) in m; ``axis`` is its thin direction, along which
    :func:`keep_out` moves a camera out of it."""

    name: str
    lo: np.ndarray
    hi: np.ndarray
    axis: int


@dataclass(frozen=True)
class Opening3:
    """A passage wall's openings for the opening view: the wall's x (m) and the openings' corners (k, 3)."""

    wall: str
    x: float
    corners: np.ndarray


def direction(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, up, right) unit vectors of a free camera, MuJoCo's convention."""
    az, el = np.radians(azimuth), np.radians(elevation)
    fwd = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
    return fwd, up, np.array([np.sin(az), -np.cos(az), 0.0])  # right = forward x up


def project(points: np.ndarray, pose: Pose, aspect: float, fovy: float = FOVY) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates (k, 2) in [-1, 1] across the frame (x right, y up) and depths (k,)
    of points (k, 3); ``aspect`` = width / height (MuJoCo widens the horizontal view with it)."""
    fwd, up, right = direction(pose.azimuth, pose.elevation)
    v = np.atleast_2d(points) - pose.pos
    depth = v @ fwd
    ty = np.tan(np.radians(fovy) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = np.stack([(v @ right) / (depth * ty * aspect), (v @ up) / (depth * ty)], axis=1)
    return xy, depth


def inside_frame(points: np.ndarray, pose: Pose, aspect: float, fovy: float = FOVY) -> bool:
    """Whether every point lies in front of the camera and inside the frame."""
    xy, depth = project(points, pose, aspect, fovy)
    return bool((depth > 0).all() and (np.abs(xy) <= 1.0).all())


def bbox_corners(points: np.ndarray, pad: float = PAD) -> np.ndarray:
    """The 8 corners (8, 3) of the axis-aligned box around points (k, 3), widened by ``pad``."""
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def framing_distance(
    points: np.ndarray,
    lookat: np.ndarray,
    azimuth: float,
    elevation: float,
    aspect: float,
    fill: float,
    z_min: float = 3.0,
    fovy: float = FOVY,
) -> float:
    """The least distance from ``lookat`` at which every point lies within the central ``fill``
    of the frame (|x|, |y| <= fill in :func:`project`'s coordinates) at least ``z_min`` in front.

    For a point at (a, b, c) from lookat along (right, up, forward), its depth d + c must be at
    least |a| / (fill tan(fovx/2)) and |b| / (fill tan(fovy/2)): the distance is the largest such bound.
    """
    fwd, up, right = direction(azimuth, elevation)
    v = np.atleast_2d(points) - lookat
    ty = np.tan(np.radians(fovy) / 2)
    need = np.maximum.reduce(
        [np.abs(v @ right) / (fill * ty * aspect), np.abs(v @ up) / (fill * ty), np.full(len(v), z_min)]
    )
    return float((need - v @ fwd).max())


def segments_hit_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(k,) whether each segment from a (3,) to b (k, 3) meets the box [lo, hi] (slab test)."""
    d = np.atleast_2d(b) - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - a) / d, (hi - a) / d
    flat = d == 0  # parallel to a slab: inside it for every t, or never
    inside = (a >= lo) & (a <= hi)
    t_in = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1))
    t_out = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1))
    return np.maximum(t_in.max(axis=1), 0.0) <= np.minimum(t_out.min(axis=1), 1.0)


def keep_out(pos: np.ndarray, boxes, margin: float = MARGIN) -> np.ndarray:
    """The camera position moved out of every box (grown by ``margin``) along the box's thin axis, to
    the nearer face. A camera that follows the swarm through a wall skips the wall's thickness
    plus twice the margin in one frame (about 1 m) instead of showing the inside of the wall."""
    pos = np.array(pos, dtype=float)
    for box in boxes:
        lo, hi = box.lo - margin, box.hi + margin
        if ((pos > lo) & (pos < hi)).all():
            k = box.axis
            pos[k] = lo[k] if pos[k] - lo[k] < hi[k] - pos[k] else hi[k]
    return pos


@dataclass(frozen=True)
class View:
    """A view's fixed direction and framing: the bounding box fills ``fill`` of the frame."""

    azimuth: float  # deg
    elevation: float  # deg
    fill: float  # share of the half-frame (0..1) that the bounding box reaches
    d_min: float = 6.0  # m, closest approach to the look-at point


# behind-left and above; from ahead-left looking back (the opening view); the side; the top
VIEWS = {
    "chase": View(30.0, -30.0, 0.8),
    "opening": View(145.0, -25.0, 0.8),
    "side": View(90.0, -4.0, 0.8),
    "top": View(90.0, -89.0, 0.7),
}


class Rig:
    """One view's camera over time: the look-at point is the bounding box's centre, the distance
    is the framing distance, zooming out at once (the box never leaves the frame) and in
    smoothly (time constant ``tau``), so the framing stays steady. ``bounds`` keep the camera
    beyond planes (axis, value) on its own side, e.g. outside the corridor for the side view."""

    def __init__(self, view: View, aspect: float, walls=(), bounds=(), tau: float = 1.0):
        self.view, self.aspect, self.walls, self.bounds, self.tau = view, aspect, tuple(walls), tuple(bounds), tau
        self.distance: float | None = None

    def target(self, points: np.ndarray, bounds=()) -> tuple[np.ndarray, float]:
        """The look-at point and the distance that frame ``points`` now (no smoothing)."""
        v = self.view
        corners = bbox_corners(points, 0.0)
        lookat = (corners[0] + corners[-1]) / 2
        d = max(v.d_min, framing_distance(points, lookat, v.azimuth, v.elevation, self.aspect, v.fill))
        fwd = direction(v.azimuth, v.elevation)[0]
        for axis, value in (*self.bounds, *bounds):  # pos[axis] = lookat[axis] - d fwd[axis] beyond value
            if abs(fwd[axis]) > 1e-9:
                d = max(d, (lookat[axis] - value) / fwd[axis])
        return lookat, d

    def update(self, points: np.ndarray, dt: float, bounds=()) -> Pose:
        lookat, d = self.target(points, bounds)
        if self.distance is not None and d < self.distance:  # zoom in smoothly
            d = d + (self.distance - d) * np.exp(-dt / self.tau)
        self.distance = d
        return self.pose(lookat, d)

    def pose(self, lookat: np.ndarray, d: float) -> Pose:
        v = self.view
        raw = lookat - d * direction(v.azimuth, v.elevation)[0]
        pos = keep_out(raw, self.walls)  # moved out of a wall: the whole camera shifts, its direction stays
        return Pose(lookat=lookat + (pos - raw), distance=d, azimuth=v.azimuth, elevation=v.elevation, pos=pos)


class Director:
    """The cameras of one video, advanced once per frame (drawn or not, so a clip that starts
    late frames exactly as the whole video does).

    ``chase``, ``side`` and ``top`` frame the drones' bounding box (widened by ``PAD``).
    ``opening``: while the formation crosses a wall (its front within ``max(4 m, 1 s of
    flight)`` before the wall, its rear not yet ``max(2 m, 0.5 s)`` beyond) the camera looks back
    from beyond the wall, at least ``ANCHOR`` past it, framing the drones and the wall's
    openings; between crossings it is the chase view (``between="chase"``) or the same
    direction framing the drones alone (``between="front"``, the grid's tile: chase is beside it).
    """

    ANCHOR = 2.0  # m, the opening view stands at least this far beyond the wall

    def __init__(self, views, aspect: float, walls, openings, corridor=None, between: str = "chase"):
        self.views, self.openings, self.between = tuple(views), tuple(openings), between
        out = MARGIN + 0.2  # beyond the corridor's side wall or ceiling (0.1 m thick)
        bounds = (
            {}
            if corridor is None
            else {"side": ((1, -corridor.width / 2 - out),), "top": ((2, corridor.height + out),)}
        )
        views = dict.fromkeys((*self.views, "chase"))  # chase always: the opening view's between crossings
        self.rigs = {v: Rig(VIEWS[v], aspect, walls, bounds.get(v, ())) for v in views}
        self.front = Rig(VIEWS["opening"], aspect, walls)

    def crossing(self, pos: np.ndarray, vel: np.ndarray) -> Opening3 | None:
        """The wall the formation is crossing, if any (the corridor is flown toward +x)."""
        vx = max(float(vel[:, 0].mean()), 0.0)
        front, rear = pos[:, 0].max(), pos[:, 0].min()
        for op in self.openings:
            if front >= op.x - max(4.0, vx) and rear <= op.x + max(2.0, 0.5 * vx):
                return op
        return None

    def update(self, pos: np.ndarray, vel: np.ndarray, dt: float) -> dict[str, tuple[Pose, str]]:
        """Each view's pose and label for drone positions and velocities (N, 3)."""
        box = bbox_corners(pos)
        out = {v: (rig.update(box, dt), v) for v, rig in self.rigs.items() if v != "opening"}
        if "opening" in self.views:
            op = self.crossing(pos, vel)
            front = self.front.update(box, dt)
            rig = self.rigs["opening"]
            if op is not None:
                out["opening"] = (
                    rig.update(np.vstack([box, op.corners]), dt, ((0, op.x + self.ANCHOR),)),
                    f"opening: {op.wall}",
                )
            else:
                rig.distance = None  # the next crossing frames afresh
                out["opening"] = out["chase"] if self.between == "chase" else (front, "front")
        return {v: out[v] for v in self.views}


class SeeThrough:
    """Per view and wall, whether the wall is drawn see-through: while it stands between the camera
    and a drone, or will within ``AHEAD`` s, and for ``HOLD`` s after (no flicker)."""

    AHEAD, HOLD = 0.4, 0.5  # s

    def __init__(self, walls, views):
        self.walls = tuple(walls)
        self.left = {v: np.zeros(len(self.walls)) for v in views}  # s of see-through left

    def update(self, view: str, cam: np.ndarray, pos: np.ndarray, vel: np.ndarray, dt: float) -> np.ndarray:
        """(walls,) bool for this frame of the view, from the camera (3,) and the drones (N, 3)."""
        left = self.left[view]
        soon = np.vstack([pos, pos + self.AHEAD * vel])
        for k, w in enumerate(self.walls):
            left[k] = self.HOLD if segments_hit_box(cam, soon, w.lo, w.hi).any() else max(0.0, left[k] - dt)
        return left > 0
