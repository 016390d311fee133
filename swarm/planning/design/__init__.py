"""Maneuver design: from a corridor to keyframes whose formation fits every opening.

Pure numerics (numpy, scipy, cvxpy); the drone enters as numbers (:class:`DroneLimits`), the
corridor as any objects with the fields of ``swarm.scenario.Corridor``/``Wall``/``Opening``.

**Affine images in g_l, a = 1, Q = I.** Displacement constraints are affine-invariant, so with
the leaders at g_l = A r_l + c every follower converges to g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l
= A r_f + c (eq. vcon1). The design keeps a(t) = 1 and Q(t) = I and puts the whole map into g_l:
agent i's world position is then p_i = M R_i + d + X(t) e_x with R_i = L r_i (L the length
scale), M = A and d = L (c + b_yz) + altitude e_z, linear in (M, d). A keyframe blend is a straight
line p_i = (1 - s) p_i^a + s p_i^b, and its acceleration (p_i^b - p_i^a) s''(tau) / h^2 +
(v^b - v^a) s'(tau) / h is linear in the keyframe differences. (Rolling with Q instead would
bend the blends off these lines and lose both properties.)

**Fit** (one shape per wall, or per group of walls too close to reshape between):
1. LP (scipy): the largest clearance t* at which one point lies in every opening of the group
   shrunk by the drone's radius + margin;
   the goal is t = min(t*, d_min), capped at the inter-drone distance d_min (two bounding radii
   plus the margin, :meth:`DroneLimits.min_distance`).
2. QP (cvxpy): every agent (y, z) inside the openings shrunk by radius + margin + t, as close to
   the nominal as that allows: minimise ||M - I||_F^2 (plus a tiny pull of the centroid to the
   opening's centre). The x row of M is free of the openings; it keeps the agents apart.
3. Separation, a convex inner approximation solved by sequential convex programming: for every
   pair (i, j) and every blend between consecutive shapes (nominal, fits..., nominal) the
   segment [M_a E_ij, M_b E_ij] (E_ij = R_i - R_j) must stay out of the ball of radius d_min.
   It does when it lies in a half-space u . x >= d_min; u is the direction to the segment's
   point nearest the origin in the previous iterate, so every iterate stays feasible and the
   objective never rises. The first iterate stretches the QP's x row, M + kappa e_x g^T, along
   the direction g (near e_x, or a pure shear) that keeps every pair apart with the least change
   (the file the shape becomes in a small window).

**Timing** (distances along x; a segment from speed v_a to v_b over a distance D lasts
2 D / (v_a + v_b)): each fitted shape is held from before its front agent reaches the wall's
zone (the wall's faces widened by radius + margin, plus ``SETTLE_TIME`` at cruise speed) until
its rear agent has left it. Reshapes fill the gaps between holds at constant speed; a reshape
lasts at least the shortest duration whose accelerations the drone can follow
(:meth:`DroneLimits.envelope`) and, where the limits give them, whose agents stay within a speed
and an acceleration (``max_speed``, ``max_accel``: a lab's limits, below what the drone can do);
where the gap is too short for that at cruise speed the formation slows down. From rest the formation accelerates in the nominal shape and reshapes
before the first wall (or does both at once where the runway is short); after the last wall it
returns to the nominal shape while stopping. Where walls leave no room to reshape between them,
the shapes either side are first shortened along x (their length joins the objective), then the
walls share one shape when one fits both openings; otherwise the design is refused.
"""

from __future__ import annotations

import numpy as np

from ..formation import FollowerMatrix
from .fit import _choose_openings, _fit_shapes, _Group
from .geometry import _Frame, _frame, _nominal_is_apart, _shrunk_openings
from .records import GRAVITY, SETTLE_END, SETTLE_TIME, Design, DesignError, DroneLimits, OpeningFit
from .report import _assemble
from .timing import _min_duration as _min_duration  # the tests check its closed form
from .timing import _NoRoom, _Timing

__all__ = [
    "DroneLimits",
    "DesignError",
    "OpeningFit",
    "Design",
    "design_maneuver",
    "GRAVITY",
    "SETTLE_END",
    "SETTLE_TIME",
    "MAX_MANEUVER",
]

SHORTEN_WEIGHTS = (1.0, 10.0, 100.0)
MAX_MANEUVER = 3600.0  # s, the longest maneuver a design may give (the scenario's bound on duration)  # tried in turn on the shapes either side of a gap too short to reshape in


def design_maneuver(
    fm: FollowerMatrix,
    corridor,
    limits: DroneLimits,
    *,
    speed: float,
    margin: float,
    start_translation,
    t_start: float = 0.0,
    length_scale: float = 1.0,
    altitude: float = 0.0,
    smoothness: int = 4,
) -> Design:
    """Keyframes (a = 1, Q = I, g_l and b') that carry ``fm``'s formation through every wall of
    ``corridor`` within ``limits``, cruising at ``speed`` (m/s, at most ``limits.max_speed``) with
    ``margin`` (m) beyond the drone's radius; raises :class:`DesignError` naming the wall or opening
    that makes it impossible."""
    asked, speed = speed, min(speed, limits.max_speed)
    fr = _frame(fm, np.asarray(start_translation, dtype=float), length_scale, altitude)
    delta = limits.min_distance(margin)
    _nominal_is_apart(fr, delta, length_scale)
    walls, ops = _walls(corridor, limits, margin)
    zone = [
        (w.x - w.thickness / 2 - limits.radius - margin, w.x + w.thickness / 2 + limits.radius + margin)
        for _, w in walls
    ]
    members, merged_for = [[k] for k in range(len(walls))], None
    shorten: dict[int, float] = {}  # wall -> weight of the length of its group's shape
    while True:
        groups = [_Group(walls=m, openings=[], shorten=max(shorten.get(w, 0.0) for w in m)) for m in members]
        for g in groups:
            _choose_openings(g, ops, delta)
            if g.t_best < 0:  # only a merged group: one wall's usable opening holds a point at t >= 0
                assert merged_for is not None
                raise _too_close(walls, *merged_for)
        _fit_shapes(fr, groups, delta)
        zones = [(zone[g.walls[0]][0], zone[g.walls[-1]][1]) for g in groups]
        timing = _Timing(fr, groups, zones, corridor, limits, speed, margin, smoothness)
        try:
            events = timing.plan()
            break
        except _NoRoom as exc:
            k = exc.k
            near = {"start": groups[0].walls, "end": groups[-1].walls}.get(exc.where) or groups[k - 2].walls + groups[
                k - 1
            ].walls
            now = max(shorten.get(w, 0.0) for w in near)
            if now < SHORTEN_WEIGHTS[-1]:  # first: shorter shapes either side of the gap
                shorten.update({w: min(v for v in SHORTEN_WEIGHTS if v > now) for w in near})
                continue
            _no_room(exc, walls, groups, fr, corridor)  # then: refused at the start or the end
            merged_for = (
                groups[k - 2].walls[-1],
                groups[k - 1].walls[0],
                exc.detail,
            )  # merge groups k-1 and k (1-based) and fit again
            members = members[: k - 2] + [members[k - 2] + members[k - 1]] + members[k:]
    _within_duration(events, asked)
    if speed < asked:
        timing.notes.insert(0, f"cruises at {speed:g} m/s, the agents' speed limit, not the {asked:g} m/s asked")
    return _assemble(fm, fr, groups, walls, events, timing, limits, speed, margin, delta, t_start, smoothness)


def _within_duration(events, speed: float) -> None:
    """Refuse a maneuver (from rest, through every wall, to rest) that lasts over ``MAX_MANEUVER``."""
    total = sum(2 * (b.X - a.X) / (a.v + b.v) for a, b in zip(events, events[1:])) + SETTLE_END
    if not total <= MAX_MANEUVER:
        raise DesignError(
            "maneuver.speed",
            f"{speed:g} m/s makes a maneuver of {total:.4g} s, over the "
            f"{MAX_MANEUVER:g} s a scenario may last: give a higher speed",
        )


def _walls(corridor, limits: DroneLimits, margin: float):
    """The walls in corridor order (original index, wall) and each one's usable shrunk openings."""
    if corridor is None or not corridor.walls:
        raise DesignError(
            "world.corridor",
            "has no walls with openings: nothing to design (give [[world.corridor.wall]] tables, or keyframes)",
        )
    walls = sorted(enumerate(corridor.walls), key=lambda iw: iw[1].x)
    ops = []
    for wi, w in walls:
        if not w.openings:
            raise DesignError(f"world.corridor.wall[{wi}]", f"wall {w.name!r} has no opening: no formation can pass it")
        shrunk = _shrunk_openings(w, wi, limits, margin)
        usable = [o for o in shrunk if min(o.half_w, o.half_h) >= 0]
        if not usable:
            o = max(shrunk, key=lambda o: min(o.half_w, o.half_h))
            need = 2 * (o.raw.width / 2 - o.half_w)
            raise DesignError(
                f"world.corridor.wall[{wi}].opening[{o.index}]",
                f"opening {o.name!r} ({o.raw.width:g} m x {o.raw.height:g} m) is too small for one "
                f"drone: it needs at least {need:.2f} m each way (the drone's collision diameter "
                f"{2 * limits.radius:.2f} m plus twice the margin {margin:g} m)",
            )
        ops.append(usable)
    return walls, ops


def _too_close(walls, first: int, second: int, detail: str) -> DesignError:
    (_, a), (ib, b) = walls[first], walls[second]
    return DesignError(
        f"world.corridor.wall[{ib}].x",
        f"walls {a.name!r} (x = {a.x:g} m) and {b.name!r} (x = {b.x:g} m) are too close for the "
        f"formation to reshape between them even at low speed ({detail}), and no one shape fits "
        "both openings",
    )


def _no_room(exc: _NoRoom, walls, groups: list[_Group], fr: _Frame, corridor) -> None:
    """Refuse where merging walls cannot help: no room at the start or at the end."""
    if exc.where == "start":
        wi, w = walls[groups[0].walls[0]]
        raise DesignError(
            f"world.corridor.wall[{wi}].x",
            f"wall {w.name!r} at x = {w.x:g} m is too close to the formation's start (its front agent "
            f"starts at x = {fr.x0 + fr.R[:, 0].max():.2f} m) to reshape for {groups[0].openings[0].name!r}, "
            "even at low speed: move the wall or maneuver.start_translation",
        )
    if exc.where == "end":
        wi, w = walls[groups[-1].walls[-1]]
        raise DesignError(
            "world.corridor.x_max",
            f"the corridor ends at x = {corridor.x_max:g} m, too soon after wall {w.name!r} "
            f"(x = {w.x:g} m) for the formation to return to its nominal shape and stop, even at low speed",
        )
