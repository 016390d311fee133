"""``[maneuver]``: the keyframed schedule of the leaders (or ``design = "auto"``), and the rules
that hold along the whole maneuver (it covers the start; no two agents meet)."""

from __future__ import annotations

import numpy as np

from ..nearby import close_pairs
from ..planning.formation import FollowerMatrix
from ..planning.maneuver import Keyframe, ManeuverError, Schedule, rotation_from_axis_angle, rotation_from_rpy
from ..planning.targets import desired_positions
from .checks import MAX_LENGTH, MAX_SMOOTHNESS, MAX_SPEED, MAX_TABLES, Check, up_to
from .model import ManeuverDesign
from .reader import Reader

__all__ = ["maneuver", "maneuver_covers_the_run", "no_collocated_agents"]

_AUTO = Check(
    '"auto"',
    lambda v: v == "auto",
    lambda v: f'must be "auto" (or leave it out and give [[maneuver.keyframe]] tables), got {v!r}',
)
_COORDS = Check(
    f"[-{MAX_LENGTH:g}, {MAX_LENGTH:g}] each",
    lambda a: bool(np.abs(a).max(initial=0) <= MAX_LENGTH),
    f"entries must be within [-{MAX_LENGTH:g}, {MAX_LENGTH:g}] (paper units)",
)
_AXIS = Check("axis nonzero", lambda a: bool(np.linalg.norm(a[:3]) >= 1e-12), "axis must be nonzero")


def maneuver(
    mv: Reader, fm: FollowerMatrix, nominal: np.ndarray, m: int, t_start: float
) -> tuple[Schedule, ManeuverDesign | None]:
    """The keyframed schedule, or (design = "auto") a placeholder at rest and what the design needs."""
    b0 = mv.array("start_translation", (3,), np.zeros(3), check=_COORDS, doc="paper units, b(t) at the first keyframe")
    # default: p* is C^m for the agents and C^3 for the drones (a continuous jerk feed-forward)
    smooth = mv.get(
        "smoothness",
        int,
        max(m, 3),
        default_text="max(order, 3)",
        check=Check(
            f">= dynamics.order, <= {MAX_SMOOTHNESS}",
            lambda v: m <= v <= MAX_SMOOTHNESS,
            f"must be between order {m} and {MAX_SMOOTHNESS}",
        ),
        doc="the schedule's continuity: p* is C^smoothness between keyframes",
    )
    if mv.has("design"):
        return _design_spec(mv, fm, nominal, b0, smooth, t_start)
    for key in ("speed", "margin", "max_speed", "max_accel"):
        if mv.has(key):
            raise mv.err(key, 'applies only to design = "auto" (the keyframes set the speed)')
    if not mv.has("keyframe"):
        raise mv.err("keyframe", "missing")
    keys: list[Keyframe] = []
    for kr in mv.tables(
        "keyframe", doc="the leaders' keyframes, in time order; omitted values carry over", most=MAX_TABLES
    ):
        keys.append(_keyframe(kr, keys[-1] if keys else None, nominal[list(fm.leaders)]))
    if not keys:
        raise mv.err("keyframe", "at least one keyframe is needed")
    try:
        schedule = Schedule(keys, b0, smoothness=smooth)
    except ManeuverError as exc:
        raise mv.err("keyframe", str(exc)) from None
    mv.finish()
    return schedule, None


def _design_spec(
    mv: Reader, fm: FollowerMatrix, nominal: np.ndarray, b0: np.ndarray, smooth: int, t_start: float
) -> tuple[Schedule, ManeuverDesign]:
    mv.get(
        "design",
        str,
        None,
        check=_AUTO,
        default_text="absent (give keyframes)",
        doc='"auto": keyframes, t_start and duration computed from the corridor (`swarm design`)',
    )
    if mv.has("keyframe"):
        raise mv.err("keyframe", 'give either keyframes or design = "auto", not both')
    speed_check = up_to(MAX_SPEED, "m/s", strict_low=True)
    spec = ManeuverDesign(
        speed=mv.get(
            "speed",
            float,
            check=speed_check,
            default_text='required with design = "auto"',
            doc="m/s, cruise speed of the design along the corridor",
        ),
        margin=mv.get(
            "margin",
            float,
            0.1,
            check=up_to(10.0, "m"),
            doc="m, the design's clearance beyond the drone's collision radius",
        ),
        max_speed=mv.get(
            "max_speed",
            float,
            float("inf"),
            check=speed_check,
            default_text="none",
            doc="m/s, the most any agent's reference may move (a lab's limit)",
        ),
        max_accel=mv.get(
            "max_accel",
            float,
            float("inf"),
            check=up_to(1000.0, "m/s^2", strict_low=True),
            default_text="none",
            doc="m/s^2, the most any agent's reference may accelerate (a lab's limit)",
        ),
    )
    mv.finish()
    rest = Keyframe(t=t_start, scale=1.0, rotation=np.eye(3), velocity=np.zeros(3), shape=nominal[list(fm.leaders)])
    return Schedule([rest], b0, smoothness=smooth), spec


def _keyframe(kr: Reader, prev: Keyframe | None, nominal_shape: np.ndarray) -> Keyframe:
    """One keyframe; omitted values carry over from ``prev`` (or the nominal, at rest)."""
    carried = "the previous keyframe's"
    t = kr.get(
        "t",
        float,
        doc="s, paper time of the keyframe",
        check=Check(
            "after the previous keyframe's t, within [-1e+06, 1e+06]",
            lambda v: (prev is None or v > prev.t) and abs(v) <= 1e6,
            lambda v: (
                "must be within [-1e+06, 1e+06] s"
                if abs(v) > 1e6
                else f"times out of order ({v} after {prev.t if prev else v})"
            ),
        ),
    )
    scale = kr.get(
        "scale",
        float,
        prev.scale if prev else 1.0,
        check=up_to(MAX_LENGTH, strict_low=True),
        default_text=f"{carried} (1 at the first)",
        doc="the formation's scale a(t)",
    )
    if kr.has("rpy_deg") and kr.has("axis_angle_deg"):
        raise kr.err("rpy_deg", "give either rpy_deg or axis_angle_deg, not both")
    rot_default = f"{carried} (none at the first)"
    rpy = kr.array(
        "rpy_deg",
        (3,),
        None,
        default_text=rot_default,
        doc="deg, the formation's attitude Q(t) as roll, pitch, yaw (or give axis_angle_deg)",
    )
    aa = kr.array(
        "axis_angle_deg",
        (4,),
        None,
        check=_AXIS,
        default_text=rot_default,
        doc="the formation's attitude Q(t) as an axis (x, y, z) and an angle in deg (or give rpy_deg)",
    )
    if rpy is not None:
        rot = rotation_from_rpy(*rpy)
    elif aa is not None:
        rot = rotation_from_axis_angle(aa[:3], np.radians(aa[3]))
    else:
        rot = prev.rotation if prev else np.eye(3)
    vel = kr.array(
        "velocity",
        (3,),
        prev.velocity if prev else np.zeros(3),
        default_text=f"{carried} ([0, 0, 0] at the first)",
        doc="paper units/s, the formation's velocity b'(t)",
    )
    raw = kr.raw(
        "shape",
        None,
        type_text='"nominal" or leaders×3 array of numbers',
        default_text=f"{carried} (the nominal at the first)",
        doc='the leaders\' shape (rows in the order of formation.leaders); "nominal": their nominal rows',
    )
    if raw == "nominal":
        shape = nominal_shape
    elif raw is None:
        shape = prev.shape if prev else nominal_shape
    else:
        shape = kr.parse_array("shape", nominal_shape.shape, _COORDS)
    kr.finish()
    return Keyframe(t=t, scale=scale, rotation=rot, velocity=vel, shape=shape)


def maneuver_covers_the_run(root: Reader, schedule: Schedule, t_start: float, duration: float) -> None:
    """The first keyframe comes no later than ``t_start``, and the run ends at a finite time."""
    first = schedule.keyframes[0].t
    if first > t_start + 1e-9:
        raise root.err(
            "maneuver.keyframe[0].t",
            f"the first keyframe (t = {first:g} s) must not come after "
            f"t_start = {t_start:g} s: the maneuver must cover the start",
        )
    if not np.isfinite(t_start + duration):
        raise root.err("duration", "t_start + duration must be finite")


def no_collocated_agents(root: Reader, fm: FollowerMatrix, schedule: Schedule, t_start: float, duration: float) -> None:
    """No two agents meet anywhere along the maneuver (a degenerate shape): sampled at each keyframe
    and 16 times in each interval between keyframes, plus the run's start and end."""
    t_end = t_start + duration
    keys = [k.t for k in schedule.keyframes]
    ts = [t_start, t_end] + [k for k in keys if t_start <= k <= t_end]
    for a, b in zip(keys[:-1], keys[1:]):
        ts += [t for t in np.linspace(a, b, 18)[1:-1] if t_start <= t <= t_end]
    ts_arr = np.unique(np.asarray(ts, dtype=float))
    pos = desired_positions(fm, schedule, ts_arr, 0)[0]  # (T, n, 3)
    extent = float(np.ptp(fm.nominal, axis=0).max()) or 1.0
    tol = 1e-3 * extent
    for t, p in zip(ts_arr, pos):
        if not np.all(np.isfinite(p)):
            raise root.err("maneuver", f"the agents' targets are not finite at t = {t:.3f} s")
        pairs = close_pairs(p, tol)
        if len(pairs):
            i, j = (int(v) for v in pairs[0])
            where = f"maneuver.keyframe[{int(np.argmin(np.abs(np.asarray(keys) - t)))}]"  # the nearest one
            raise root.err(
                where,
                f"agents {i} and {j} meet at t = {t:.2f} s (closer than {tol:.3g}): "
                f"a degenerate shape; give the leaders a shape that keeps every agent apart",
            )
