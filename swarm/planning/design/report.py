"""Keyframes from the timing, the schedule's own check and the per-opening report."""

from __future__ import annotations

import numpy as np

from ..maneuver import Keyframe, Schedule
from ..targets import desired_positions
from .fit import _Group
from .geometry import _Frame, _Opening
from .records import GRAVITY, SETTLE_END, Design, DesignError, OpeningFit

SAMPLES = 401  # samples of each keyframe interval where the report reads the crossing times and speeds


def _assemble(fm, fr, groups, walls, events, timing, limits, speed, margin, delta, t_start, smoothness) -> Design:
    """Keyframes from the events, the schedule, its checks and the report."""
    times = [t_start]
    for a, b in zip(events, events[1:]):
        times.append(times[-1] + 2 * (b.X - a.X) / (a.v + b.v))
    r_l = np.asarray(fm.nominal, dtype=float)[list(fm.leaders)]
    shapes = [(np.eye(3), np.zeros(3))] + [(g.M, (g.d - fr.d0) / fr.L) for g in groups]
    keys = tuple(
        Keyframe(
            t=t,
            scale=1.0,
            rotation=np.eye(3),
            velocity=np.array([e.v / fr.L, 0.0, 0.0]),
            shape=r_l @ shapes[e.shape][0].T + shapes[e.shape][1],
        )
        for t, e in zip(times, events)
    )
    schedule = Schedule(list(keys), fr.b0, smoothness)
    _verify(fm, schedule, fr, groups, walls, limits, margin, delta, timing)
    fits = tuple(
        f for k, g in enumerate(groups, 1) for f in _fits(k, g, walls, events, times, schedule, fr, limits, delta)
    )
    return Design(
        keyframes=keys,
        comments=tuple(e.comment for e in events),
        start_translation=fr.b0,
        t_start=t_start,
        duration=times[-1] - t_start + SETTLE_END,
        fits=fits,
        notes=tuple(timing.notes),
        speed=speed,
        margin=margin,
        min_distance=delta,
        schedule=schedule,
    )


def _world(fm, schedule: Schedule, fr: _Frame, t: np.ndarray, order: int = 0) -> np.ndarray:
    """World positions (order+1, T, n, 3) of every agent's target (followers converged)."""
    d = fr.L * desired_positions(fm, schedule, t, order)
    d[0] += [0.0, 0.0, fr.d0[2] - fr.L * fr.b0[2]]
    return d


def _verify(fm, schedule, fr, groups, walls, limits, margin, delta, timing) -> None:
    """The schedule as the planner will fly it: inside every opening in its wall's zone, within the
    envelope, agents apart. A failure here is a bug of the design, reported as such."""
    keys = np.array([k.t for k in schedule.keyframes])
    t = np.unique(np.concatenate([np.linspace(a, b, 41) for a, b in zip(keys, keys[1:])]))
    p, vel, acc = _world(fm, schedule, fr, t, 2)
    fmax, fzmin, tan_tilt = timing.env
    f = acc + [0.0, 0.0, GRAVITY]
    bad = []
    if (
        np.linalg.norm(f, axis=-1).max() > fmax * (1 + 1e-3)
        or f[..., 2].min() < fzmin * (1 - 1e-3)
        or (np.linalg.norm(f[..., :2], axis=-1) - tan_tilt * f[..., 2]).max() > 1e-3 * GRAVITY
    ):
        bad.append("the accelerations leave the drone's envelope")
    if np.linalg.norm(vel, axis=-1).max() > limits.max_speed * (1 + 1e-3):
        bad.append(f"an agent flies faster than {limits.max_speed:g} m/s")
    if np.linalg.norm(acc, axis=-1).max() > limits.max_accel * (1 + 1e-3):
        bad.append(f"an agent accelerates beyond {limits.max_accel:g} m/s^2")
    gaps = [np.linalg.norm(q[fr.pairs[:, 0]] - q[fr.pairs[:, 1]], axis=1).min() for q in p]
    if min(gaps) < delta * (1 - 1e-6):
        bad.append(f"agents come {min(gaps):.3f} m close")
    for g in groups:
        for wk, op in zip(g.walls, g.openings):
            w = walls[wk][1]
            near = np.abs(p[..., 0] - w.x) <= w.thickness / 2 + limits.radius
            d = p[..., 1:][near] - [op.y, op.z]
            u, v = op.cos * d[:, 0] + op.sin * d[:, 1], -op.sin * d[:, 0] + op.cos * d[:, 1]
            if d.size and (np.abs(u).max() > op.half_w + 1e-6 or np.abs(v).max() > op.half_h + 1e-6):
                bad.append(f"an agent misses {op.name!r}")
    if bad:
        raise DesignError(
            "maneuver.design",
            "the designed maneuver fails its own check ("
            + "; ".join(bad)
            + "): a bug in swarm.planning.design, please report it with the scenario",
        )


def _fits(k, g: _Group, walls, events, times, schedule, fr, limits, delta) -> list[OpeningFit]:
    """The report of group k's walls."""
    held = [t for t, e in zip(times, events) if e.shape == k]
    assert g.M is not None and g.d is not None  # _fit_shapes has fitted the group
    P = fr.R @ g.M.T + g.d
    # a fixed number of samples per keyframe interval: the cost does not grow with the duration
    tt = np.unique(np.concatenate([np.linspace(a, b, SAMPLES) for a, b in zip(times, times[1:])] or [times[:1]]))
    X = fr.L * schedule.broadcast(tt, 0).translation[0][:, 0]
    V = fr.L * schedule.broadcast(tt, 1).translation[1][:, 0]
    A = g.M
    c = (g.d - fr.d0) / fr.L
    out = []
    sv = np.linalg.svd(A, compute_uv=False)  # (3,), the shape's scales
    for wk, op in zip(g.walls, g.openings):
        wi, w = walls[wk]
        d = P[:, 1:] - [op.y, op.z]
        u, v = op.cos * d[:, 0] + op.sin * d[:, 1], -op.sin * d[:, 0] + op.cos * d[:, 1]
        raw = op.raw
        clearance = float(np.min(np.minimum(raw.width / 2 - np.abs(u), raw.height / 2 - np.abs(v)))) - limits.radius
        front = w.x - w.thickness / 2 - limits.radius
        back = w.x + w.thickness / 2 + limits.radius
        t0 = float(np.interp(front - P[:, 0].max(), X, tt))
        t1 = float(np.interp(back - P[:, 0].min(), X, tt))
        others = tuple(walls[j][1].name for j in g.walls if j != wk)
        out.append(
            OpeningFit(
                wall=w.name,
                opening=op.name,
                key=f"world.corridor.wall[{wi}].opening[{op.index}]",
                shape=A.copy(),
                offset=c,
                scale=(float(sv[0]), float(sv[1]), float(sv[2])),
                roll_deg=_roll(P[:, 1:]),
                extent=(float(np.ptp(u)), float(np.ptp(v))),
                clearance=clearance,
                hold=(min(held), max(held)),
                crossing=(t0, t1),
                speed=float(np.interp(w.x - P[:, 0].mean(), X, V)),
                binding=_binding(g, op, A, delta, limits, others),
                shared_with=others,
            )
        )
    return out


def _roll(yz: np.ndarray) -> float:
    """Angle (deg, in (-90, 90]) of the wide axis of the agents' positions in the wall plane, from y."""
    d = yz - yz.mean(axis=0)
    if np.abs(d).max() < 1e-3:
        return 0.0
    w, v = np.linalg.eigh(d.T @ d)
    ax = v[:, -1]
    ang = float(np.degrees(np.arctan2(ax[1], ax[0])))
    return ang - 180 if ang > 90 else ang + 180 if ang <= -90 else ang


def _binding(g: _Group, op: _Opening, A: np.ndarray, delta: float, limits, others) -> str:
    """Why the fit is what it is, in words."""
    dev = float(np.linalg.norm(A - np.eye(3)))
    if g.t_best >= delta:
        if dev < 1e-3:
            return (
                f"the nominal shape fits, with the clearance beyond the margin capped at the inter-drone distance "
                f"{delta:.2f} m"
            )
        return (
            f"the nominal shape does not fit with {delta:.2f} m more clearance than the margin: the nearest "
            f"affine image (||A - I|| = {dev:.2f})"
        )
    if others:
        return f"shared with wall {', '.join(repr(o) for o in others)} (too close to reshape between): the openings' overlap binds"
    raw = op.raw
    if abs(op.half_w - op.half_h) < 1e-9:
        return (
            f"its width and height ({raw.width:g} m) bind: every agent on its centre, a single file along the corridor"
        )
    if op.half_w < op.half_h:
        return f"its width ({raw.width:g} m) binds: every agent on its centre line along the height"
    return f"its height ({raw.height:g} m) binds: every agent on its centre line along the width"
