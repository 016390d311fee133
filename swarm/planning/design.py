"""Maneuver design: from a corridor to keyframes whose formation fits every opening (issue 12).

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
(:meth:`DroneLimits.envelope`), and where the gap is too short for that at cruise speed the
formation slows down. From rest the formation accelerates in the nominal shape and reshapes
before the first wall (or does both at once where the runway is short); after the last wall it
returns to the nominal shape while stopping. Where walls leave no room to reshape between them,
the shapes either side are first shortened along x (their length joins the objective), then the
walls share one shape when one fits both openings; otherwise the design is refused.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from .formation import FollowerMatrix
from .maneuver import Keyframe, Schedule, smoothstep
from .planner import desired_positions

__all__ = ["DroneLimits", "DesignError", "OpeningFit", "Design", "design_maneuver", "GRAVITY"]

GRAVITY = 9.81          # m/s^2
SETTLE_TIME = 0.25      # s at cruise speed: a fitted shape is reached this long before its wall's zone
SETTLE_END = 2.0        # s after the stop: the followers converge before the run ends
RESHAPE_SLACK = 1.25    # a reshape takes up to this times its shortest duration where there is room
SCP_ITERATIONS = 12
SHORTEN_WEIGHTS = (1.0, 10.0, 100.0)  # tried in turn on the shapes either side of a gap too short to reshape in
_TAU = np.linspace(0.0, 1.0, 129)


class DesignError(ValueError):
    """No maneuver fits; ``key`` names the scenario entry (``world.corridor.wall[1].x``)."""

    def __init__(self, key: str, reason: str):
        super().__init__(reason)
        self.key = key


@dataclass(frozen=True)
class DroneLimits:
    """What the drone can follow, as numbers from its model.

    The references keep ``headroom`` for attitude control: specific thrust at most
    g + (1 - headroom) (max_thrust_accel - g), vertical thrust at least headroom g (falling at
    most (1 - headroom) g), tilt at most (1 - headroom / 2) max_tilt_deg.
    """

    radius: float               # m, collision radius (horizontal half-extent): clearance to the walls
    max_thrust_accel: float     # m/s^2, largest collective thrust / mass
    max_tilt_deg: float         # deg, the tracker's tilt limit
    headroom: float = 0.5        # share kept for attitude control (see above)
    bounding_radius: float = 0.0  # m, sphere holding the collision geoms (drone to drone); 0: radius

    def min_distance(self, margin: float) -> float:
        """m, the distance kept between agents: two bounding radii plus the margin."""
        return 2 * max(self.bounding_radius, self.radius) + margin

    def envelope(self) -> tuple[float, float, float]:
        """(largest |f|, smallest f_z, tan of the largest tilt) for f = a + g e_z, m/s^2."""
        h = self.headroom
        return (GRAVITY + (1 - h) * max(self.max_thrust_accel - GRAVITY, 0.0), h * GRAVITY,
                float(np.tan(np.radians((1 - h / 2) * self.max_tilt_deg))))


@dataclass(frozen=True)
class OpeningFit:
    """The report of one wall: its opening, the fitted shape, its clearance and timing."""

    wall: str
    opening: str
    key: str                    # scenario key of the opening
    shape: np.ndarray           # M (3, 3): the affine map A of the nominal (g_l = A r_l + c)
    offset: np.ndarray          # c (3,), paper units
    scale: tuple[float, float, float]  # singular values of A
    roll_deg: float             # orientation of the shape's wide axis in the wall plane (from y)
    extent: tuple[float, float]  # m, the agents' spread along the opening's width and height axes
    clearance: float            # m, nearest agent to the opening's edge, beyond the drone's radius
    hold: tuple[float, float]   # s, the shape is held over this interval
    crossing: tuple[float, float]  # s, first agent reaches the wall .. last agent leaves it
    speed: float                # m/s, when the formation's reference point crosses the wall
    binding: str                # which constraint limits the fit, in words
    shared_with: tuple[str, ...] = ()  # other walls crossed in the same shape


@dataclass(frozen=True)
class Design:
    """The designed maneuver (paper units, like the scenario's keyframes) and its report."""

    keyframes: tuple[Keyframe, ...]
    comments: tuple[str, ...]   # one line per keyframe
    start_translation: np.ndarray
    t_start: float              # s
    duration: float             # s
    fits: tuple[OpeningFit, ...]
    notes: tuple[str, ...]      # the timing's decisions (where it slows down and why)
    speed: float                # m/s, cruise
    margin: float               # m
    min_distance: float         # m, the inter-agent distance kept along the maneuver
    schedule: Schedule = field(repr=False, default=None)

    def report(self) -> str:
        """The per-opening report, as ``swarm design`` prints it."""
        lines = [f"designed: {len(self.keyframes)} keyframes, duration {self.duration:.2f} s, cruise "
                 f"{self.speed:g} m/s, margin {self.margin:g} m, inter-agent distance >= {self.min_distance:.2f} m"]
        for f in self.fits:
            lines.append(f"  {f.opening} (wall {f.wall}): scale {', '.join(f'{v:.2f}' for v in f.scale)}, "
                         f"roll {f.roll_deg:.1f} deg, extent {f.extent[0]:.2f} x {f.extent[1]:.2f} m, clearance "
                         f"{f.clearance:.3f} m, held {f.hold[0]:.2f}-{f.hold[1]:.2f} s, crossing "
                         f"{f.crossing[0]:.2f}-{f.crossing[1]:.2f} s at {f.speed:.2f} m/s")
            lines.append(f"    {f.binding}")
        lines += [f"  {n}" for n in self.notes]
        return "\n".join(lines)


# ----------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class _Frame:
    """World-scaled nominal R (n, 3) = L r, the nominal's d0, and the unit conversions."""

    R: np.ndarray
    b0: np.ndarray              # (3,) paper units, the start translation
    d0: np.ndarray              # (3,) m, d of the nominal shape
    x0: float                   # m, X at the start (L b0_x)
    L: float
    pairs: np.ndarray           # (P, 2)
    E: np.ndarray               # (P, 3) R_i - R_j


@dataclass(frozen=True)
class _Opening:
    wall: int                   # index in the corridor's wall list
    index: int                  # index in the wall's opening list
    name: str
    y: float
    z: float
    half_w: float               # m, shrunk half-width (radius + margin + tolerance taken off)
    half_h: float
    cos: float
    sin: float
    raw: object


def _shrunk_openings(wall, wi: int, limits: DroneLimits, margin: float) -> list[_Opening]:
    out = []
    for oi, op in enumerate(wall.openings):
        s = limits.radius + margin
        a = np.radians(op.angle_deg)
        out.append(_Opening(wi, oi, op.name, op.y, op.z, op.width / 2 - s, op.height / 2 - s, float(np.cos(a)),
                            float(np.sin(a)), op))
    return out


def _opening_rows(fr: _Frame, op: _Opening, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows (4n, 12), bounds (4n,) of 'every agent inside ``op`` shrunk by t more', on z = (vec M, d)."""
    n = fr.R.shape[0]
    Y, Z = np.zeros((n, 12)), np.zeros((n, 12))
    Y[:, 3:6], Y[:, 10] = fr.R, 1.0
    Z[:, 6:9], Z[:, 11] = fr.R, 1.0
    U, V = op.cos * Y + op.sin * Z, -op.sin * Y + op.cos * Z
    u0, v0 = op.cos * op.y + op.sin * op.z, -op.sin * op.y + op.cos * op.z
    hw, hh = op.half_w - t, op.half_h - t
    rows = np.vstack([U, -U, V, -V])
    bounds = np.concatenate([np.full(n, hw + u0), np.full(n, hw - u0), np.full(n, hh + v0), np.full(n, hh - v0)])
    return rows, bounds


def _best_point(ops: list[_Opening]) -> tuple[float, np.ndarray]:
    """LP: the largest t and a point (y, z) inside every opening shrunk by t."""
    A, b = [], []
    for op in ops:
        u0, v0 = op.cos * op.y + op.sin * op.z, -op.sin * op.y + op.cos * op.z
        for row, c0, half in (((op.cos, op.sin), u0, op.half_w), ((-op.sin, op.cos), v0, op.half_h)):
            A += [[row[0], row[1], 1.0], [-row[0], -row[1], 1.0]]
            b += [half + c0, half - c0]
    res = linprog([0, 0, -1], A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
    if res.status != 0:
        return -np.inf, np.zeros(2)
    return float(res.x[2]), res.x[:2]


def _segment_gap(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each segment [a_p, b_p] (P, 3) to the origin and the unit direction to its nearest point."""
    ab = b - a
    s = np.clip(-np.einsum("pk,pk->p", a, ab) / np.maximum(np.einsum("pk,pk->p", ab, ab), 1e-300), 0.0, 1.0)
    p = a + s[:, None] * ab
    dist = np.linalg.norm(p, axis=1)
    return dist, p / np.maximum(dist, 1e-300)[:, None]


# ----------------------------------------------------------------------------- fit
@dataclass
class _Group:
    walls: list[int]                       # indices into the sorted wall list
    openings: list[_Opening]               # one per wall
    t_goal: float = 0.0
    t_best: float = 0.0
    point: np.ndarray = None
    M: np.ndarray = None
    d: np.ndarray = None
    shorten: float = 0.0                   # weight of its length along x in the fit (close walls)


def _choose_openings(group: _Group, walls_ops: list[list[_Opening]], cap: float) -> None:
    """One opening per wall of the group: the combination with the largest clearance."""
    best = None
    for combo in itertools.product(*(walls_ops[w] for w in group.walls)):
        t, q = _best_point(list(combo))
        if best is None or t > best[0] + 1e-9:
            best = (t, q, list(combo))
    group.t_best, group.point, group.openings = best
    goal = min(group.t_best, cap)
    group.t_goal = goal - min(1e-4, goal / 2)  # a little inside the best, for a strictly feasible QP


def _fit_shapes(fr: _Frame, groups: list[_Group], delta: float) -> None:
    """The QP of every group's shape, then the separation SCP; sets group.M, group.d. A group's
    ``shorten`` weight adds its length along x, (max - min of M R_i . e_x)^2 over the nominal's, to
    the objective (for walls too close to reshape between at the nominal length)."""
    import cvxpy as cp  # here, not at the top: importing cvxpy costs about a second

    rows = [_opening_rows(fr, op, g.t_goal) for g in groups for op in g.openings]
    owner = [k for k, g in enumerate(groups) for _ in g.openings]
    extent = max(float(np.ptp(fr.R, axis=0).max()), 1.0)
    cent = np.zeros((2, 12))
    cent[0, 3:6], cent[0, 10] = fr.R.mean(axis=0), 1.0
    cent[1, 6:9], cent[1, 11] = fr.R.mean(axis=0), 1.0
    K = len(groups)
    Z = cp.Variable((K, 12))
    eye = np.eye(3).ravel()
    base = [Z[owner[j]] @ r.T <= b for j, (r, b) in enumerate(rows)] + [Z[:, 9] == 0]
    # the centroid's pull: to the opening's centre (the LP's point for walls that share a shape)
    aim = [np.array([g.openings[0].y, g.openings[0].z]) if len(g.openings) == 1 else g.point for g in groups]
    obj = sum(cp.sum_squares(Z[k, :9] - eye) + 1e-4 / extent ** 2 * cp.sum_squares(cent @ Z[k] - aim[k])
              for k in range(len(groups)))
    short = [k for k, g in enumerate(groups) if g.shorten > 0]
    if short:
        ends = cp.Variable((K, 2))  # the shortened groups' least and largest x
        length = max(float(np.ptp(fr.R[:, 0])), 1.0)
        for k in short:
            base += [fr.R @ Z[k, 0:3] >= ends[k, 0], fr.R @ Z[k, 0:3] <= ends[k, 1]]
            obj += groups[k].shorten / length ** 2 * cp.square(ends[k, 1] - ends[k, 0])

    def solve(sep):
        prob = cp.Problem(cp.Minimize(obj), base + sep)
        prob.solve(solver=cp.CLARABEL)
        if Z.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise DesignError("maneuver.design", f"the shape QP failed ({prob.status})")
        return [Z.value[k, :9].reshape(3, 3) for k in range(K)], [Z.value[k, 9:] for k in range(K)]

    Ms, ds = solve([])
    Ms = _stretched_reference(fr, Ms, delta)
    for _ in range(SCP_ITERATIONS):
        chain = [np.eye(3)] + Ms + [np.eye(3)]
        sep = []
        for k in range(K):  # shape k+1 of the chain sits in blends k (from k) and k+1 (to k+2)
            for j in (k, k + 1):
                _, u = _segment_gap(fr.E @ chain[j].T, fr.E @ chain[j + 1].T)
                G = np.einsum("pr,pc->prc", u, fr.E).reshape(-1, 9)
                sep.append(Z[k, :9] @ G.T >= delta * (1 + 1e-6))
        new, ds = solve(sep)
        cost = [sum(float(np.sum((M - np.eye(3)) ** 2)) for M in shapes) for shapes in (Ms, new)]
        Ms = new
        if cost[0] - cost[1] <= 1e-3 * cost[1] + 1e-9:  # the iterates' objective no longer falls
            break
    for g, M, d in zip(groups, Ms, ds):
        g.M, g.d = M, d


def _directions(count: int = 96, half_angle_deg: float = 90.0) -> np.ndarray:
    """Unit vectors (count + 1, 3) spread over the cap around e_x (a Fibonacci spiral), e_x first."""
    k = np.arange(count)
    cos_t = 1 - (k + 0.5) / count * (1 - np.cos(np.radians(half_angle_deg)))
    phi = k * np.pi * (3 - np.sqrt(5))
    sin_t = np.sqrt(1 - cos_t ** 2)
    return np.vstack([[1.0, 0.0, 0.0], np.column_stack([cos_t, sin_t * np.cos(phi), sin_t * np.sin(phi)])])


def _stretched_reference(fr: _Frame, Ms: list[np.ndarray], delta: float) -> list[np.ndarray]:
    """The SCP's feasible start: shape by shape along the chain, the QP's shape with its x row
    stretched, M + kappa e_x g^T, by the least change ||M - I|| over directions g near e_x and the
    smallest kappa that keeps every pair ``delta`` apart in the blend from the previous shape, in the
    hold and (for the last shape) in the blend back to the nominal. Only pairs whose blends come
    within ``delta`` in the wall plane (y, z) can be at risk: the stretch moves x alone."""
    cand = _directions()
    ex = np.array([1.0, 0.0, 0.0])
    prev = fr.E                                            # the previous shape's E_ij (the nominal's first)
    out = []
    for k, M in enumerate(Ms):
        b0 = fr.E @ M.T
        last = k == len(Ms) - 1
        ends = [(prev, b0), (b0, b0)] + ([(b0, fr.E)] if last else [])
        risk = np.min([_segment_gap(a[:, 1:], c[:, 1:])[0] for a, c in ends], axis=0) < delta * (1 + 1e-4)
        if not risk.any():
            out.append(M)
            prev = b0
            continue
        ends = [(a[risk], c[risk]) for a, c in ends]
        gE = fr.E[risk] @ cand.T                           # (p, C)

        def feasible(kappa):                               # (C,) -> (C,) bool
            shift = kappa[:, None] * gE.T                  # (C, p): the stretch of each pair's x
            ok = np.ones(len(cand), dtype=bool)
            for (a, c), moves in zip(ends, [(False, True), (True, True), (True, False)]):
                ax = a[None, :, 0] + (shift if moves[0] else 0.0)
                cx = c[None, :, 0] + (shift if moves[1] else 0.0)
                ayz, cyz = a[None, :, 1:], c[None, :, 1:]
                dx, dyz = cx - ax, cyz - ayz
                t = np.clip(-(ax * dx + np.einsum("pk,pk->p", a[:, 1:], c[:, 1:] - a[:, 1:])[None])
                            / np.maximum(dx ** 2 + np.einsum("cpk,cpk->cp", dyz, dyz), 1e-300), 0, 1)
                d2 = (ax + t * dx) ** 2 + np.sum((ayz + t[..., None] * dyz) ** 2, axis=-1)
                ok &= d2.min(axis=1) >= (delta * (1 + 1e-5)) ** 2
            return ok

        hi = np.zeros(len(cand))
        ok = feasible(hi)
        step = delta / max(float(np.abs(gE).max()), 1e-9)
        for _ in range(40):
            if ok.all():
                break
            hi = np.where(ok, hi, step)
            ok = feasible(hi)
            step *= 2.0
        if not ok.any():
            raise DesignError("formation.nominal", "no ordering of the agents along the corridor keeps them "
                                                   f"{delta:.2f} m apart through the reshapes")
        lo = np.where(hi > 0, hi / 2, 0.0)
        for _ in range(10):
            mid = (lo + hi) / 2
            good = feasible(mid)
            lo, hi = np.where(good, lo, mid), np.where(good, mid, hi)
        stretched = M[None] + hi[:, None, None] * ex[None, :, None] * cand[:, None, :]
        cost = np.where(ok, np.sum((stretched - np.eye(3)) ** 2, axis=(1, 2)), np.inf)
        out.append(stretched[int(np.argmin(cost))])
        prev = fr.E @ out[-1].T
    return out


# ----------------------------------------------------------------------------- timing
def _min_duration(Pa: np.ndarray, Pb: np.ndarray, va: float, vb: float, env, deriv) -> tuple[float, str]:
    """Shortest h of a blend (Pa, va) -> (Pb, vb) whose accelerations stay in the envelope, and
    which limit binds there. Pa, Pb (n, 3) m; va, vb m/s along x."""
    dP, dv = Pb - Pa, vb - va
    if np.abs(dP).max() < 1e-12 and abs(dv) < 1e-12:
        return 0.0, ""
    s1, s2 = deriv

    def worst(h):
        acc = dP[None] * (s2 / h ** 2)[:, None, None]
        acc[..., 0] += (dv * s1 / h)[:, None]
        f = acc + [0.0, 0.0, GRAVITY]
        fh = np.linalg.norm(f[..., :2], axis=-1)
        excess = {"thrust": np.linalg.norm(f, axis=-1).max() / env[0] - 1,
                  "descent": 1 - f[..., 2].min() / env[1],
                  "tilt": (fh - env[2] * f[..., 2]).max() / GRAVITY}
        key = max(excess, key=excess.get)
        return excess[key], key

    hi = 0.05
    while worst(hi)[0] > 0:
        hi *= 2.0
    lo = hi / 2 if hi > 0.05 else 0.0
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if worst(mid)[0] <= 0 else (mid, hi)
    return hi, worst(hi * (1 - 1e-3))[1]


@dataclass
class _Event:
    """A keyframe in distance: X (m, the reference point along x), speed (m/s), shape index
    (0 nominal, k the k-th group), a comment and the part that owns its speed."""

    X: float
    v: float
    shape: int
    comment: str
    k: int                      # the part whose speed sets v (1 the start, K+1 the end)


class _Timing:
    """Distances and speeds of the keyframes, from the fitted shapes and the corridor."""

    def __init__(self, fr, groups, zones, corridor, limits, speed, margin, smooth):
        self.fr, self.groups, self.zones, self.speed = fr, groups, zones, speed
        self.env = limits.envelope()
        s = smoothstep(smooth)
        self.deriv = (s.deriv(1)(_TAU), s.deriv(2)(_TAU))
        self.P = [fr.R + fr.d0] + [fr.R @ g.M.T + g.d for g in groups]   # world offsets per shape
        self.X = [P[:, 0] for P in self.P]
        self.buf = SETTLE_TIME * speed
        self.x_stop = corridor.x_max - limits.radius - margin - self.X[0].max()
        self.notes: list[str] = []

    def h(self, a: int, b: int, va: float, vb: float) -> tuple[float, str]:
        return _min_duration(self.P[a], self.P[b], va, vb, self.env, self.deriv)

    def gaps(self) -> list[tuple[float, float]]:
        """[from, to] of X where shape k-1 may turn into shape k, k = 1..K+1 (K+1: back to nominal)."""
        K = len(self.groups)
        out = []
        for k in range(1, K + 2):
            a, b = k - 1, (k if k <= K else 0)
            lo = self.fr.x0 if k == 1 else self.zones[k - 2][1] + self.buf - min(self.X[a].min(), self.X[b].min())
            hi = self.x_stop if k == K + 1 else self.zones[k - 1][0] - self.buf - max(self.X[a].max(), self.X[b].max())
            out.append((lo, hi))
        return out

    def plan(self) -> list[_Event]:
        """The keyframes in distance; lowers speeds until every segment is within the envelope."""
        K = len(self.groups)
        caps = [self.speed] * (K + 2)
        for _ in range(80):
            self.notes = []
            gaps = self.gaps()
            events = self._start(gaps[0], caps[1])
            for k in range(2, K + 1):
                events += self._reshape(k, gaps[k - 1], caps[k])
            events += self._end(gaps[K], caps[K + 1])
            slow = self._too_steep(events)
            if slow is None:
                return events
            caps[slow] = 0.9 * min(caps[slow], max(e.v for e in events if e.k == slow))
        raise DesignError("maneuver.speed", "no speed profile keeps the accelerations within the drone's limits")

    def _too_steep(self, events: list[_Event]) -> int | None:
        """The reshape whose speed to lower when a segment between events is too steep, or None."""
        for a, b in zip(events, events[1:]):
            if b.X - a.X <= 1e-9:
                continue
            need, _ = self.h(a.shape, b.shape, a.v, b.v)
            if 2 * (b.X - a.X) / (a.v + b.v) < need * (1 - 1e-6):
                return a.k if a.v >= b.v else b.k
        return None

    def _name(self, k: int) -> str:
        return self.groups[k - 1].openings[0].name if k else "the nominal shape"

    def _start(self, gap: tuple[float, float], w: float) -> list[_Event]:
        """From rest: accelerate (nominal), then reshape for the first wall; or both at once."""
        lo, hi = gap
        room, first = hi - lo, self._name(1)
        start = _Event(lo, 0.0, 0, "start: the nominal shape at rest", 1)
        h_acc, _ = self.h(0, 0, 0.0, w)
        h_r, _ = self.h(0, 1, w, w)
        if h_acc * w / 2 + w * h_r <= room:
            run = h_acc * w / 2
            h_use = min(RESHAPE_SLACK * h_r, (room - run) / w)
            out = [start, _Event(lo + run, w, 0, f"at {w:g} m/s in the nominal shape", 1)]
            if hi - w * h_use > lo + run + 1e-6:
                out.append(_Event(hi - w * h_use, w, 0, f"reshaping for {first!r} begins", 1))
            return out + [_Event(hi, w, 1, f"shape for {first!r} reached; held until its wall is behind", 1)]
        w = self._fastest(lambda v: self.h(0, 1, 0.0, v)[0] * v / 2 <= room, w, "start")
        h_c, why = self.h(0, 1, 0.0, w)
        if w < self.speed:
            self.notes.append(f"starts at {w:.2f} m/s: {room:.1f} m from the start to the zone of {first!r} for "
                              f"accelerating while reshaping ({h_c:.2f} s, {why} limit)")
        return [start, _Event(lo + h_c * w / 2, w, 1, f"shape for {first!r} reached while accelerating to "
                                                      f"{w:.3g} m/s; held until its wall is behind", 1)]

    def _end(self, gap: tuple[float, float], w: float) -> list[_Event]:
        """After the last wall: back to the nominal shape while stopping (the quickest way to rest)."""
        K = len(self.groups)
        lo, hi = gap
        room, last = hi - lo, self._name(K)
        w = self._fastest(lambda v: self.h(K, 0, v, 0.0)[0] * v / 2 <= room, w, "end")
        h_c, why = self.h(K, 0, w, 0.0)
        if w < self.speed:
            self.notes.append(f"ends at {w:.2f} m/s: {room:.1f} m after the zone of {last!r} to return to the "
                              f"nominal shape while stopping ({h_c:.2f} s, {why} limit)")
        return [_Event(lo, w, K, f"every agent past the wall of {last!r}: back to the nominal shape while stopping",
                       K + 1),
                _Event(lo + h_c * w / 2, 0.0, 0, "at rest in the nominal shape", K + 1)]

    def _fastest(self, fits, w: float, where: str) -> float:
        """The largest speed <= w that ``fits`` (bisection), at least MIN_SPEED_SHARE of cruise."""
        floor = MIN_SPEED_SHARE * self.speed
        if fits(w):
            return w
        if not fits(floor):
            raise _NoRoom(where)
        lo, hi = floor, w
        for _ in range(30):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if fits(mid) else (lo, mid)
        return lo

    def _reshape(self, k: int, gap: tuple[float, float], w: float) -> list[_Event]:
        """Between the holds of groups k-1 and k: one reshape at constant speed, centred in the gap."""
        lo, hi = gap
        room = hi - lo
        h_r, why = self.h(k - 1, k, 0.0, 0.0)
        if h_r == 0.0:
            return []
        a, b = self._name(k - 1), self._name(k)
        if room < MIN_SPEED_SHARE * self.speed * h_r:
            Xa, Xb = self.X[k - 1], self.X[k]
            length = max(Xa.max(), Xb.max()) - min(Xa.min(), Xb.min())
            raise _NoRoom("gap", k, f"their zones are {self.zones[k - 1][0] - self.zones[k - 2][1]:.1f} m apart, "
                                    f"less than the formation's {length:.1f} m length in the shapes that fit their "
                                    f"openings, plus {2 * self.buf:.1f} m to settle and a {h_r:.2f} s reshape at "
                                    f"{MIN_SPEED_SHARE * self.speed:.2g} m/s")
        w = min(w, room / h_r)
        if w < self.speed * (1 - 1e-9):
            self.notes.append(f"slows to {w:.2f} m/s between {a!r} and {b!r}: {room:.1f} m between their zones "
                              f"for a {h_r:.2f} s reshape ({why} limit)")
        run = w * min(RESHAPE_SLACK * h_r, room / w)
        x0 = (lo + hi) / 2 - run / 2
        return [_Event(x0, w, k - 1, f"every agent past the wall of {a!r}: reshaping for {b!r}", k),
                _Event(x0 + run, w, k, f"shape for {b!r} reached; held until its wall is behind", k)]


MIN_SPEED_SHARE = 0.05  # "low speed": the slowest a reshape may fly, as a share of the cruise speed


class _NoRoom(Exception):
    """A part of the timing has no room at low speed: ``where`` is 'start', 'end' or 'gap' (before
    group k, ``detail`` saying why)."""

    def __init__(self, where: str, k: int = 0, detail: str = ""):
        super().__init__(where)
        self.where, self.k, self.detail = where, k, detail


# ----------------------------------------------------------------------------- the design
def design_maneuver(fm: FollowerMatrix, corridor, limits: DroneLimits, *, speed: float, margin: float,
                    start_translation, t_start: float = 0.0, length_scale: float = 1.0, altitude: float = 0.0,
                    smoothness: int = 4) -> Design:
    """Keyframes (a = 1, Q = I, g_l and b') that carry ``fm``'s formation through every wall of
    ``corridor`` within ``limits``, cruising at ``speed`` (m/s) with ``margin`` (m) beyond the drone's
    radius; raises :class:`DesignError` naming the wall or opening that makes it impossible."""
    fr = _frame(fm, np.asarray(start_translation, dtype=float), length_scale, altitude)
    delta = limits.min_distance(margin)
    _nominal_is_apart(fr, delta, length_scale)
    walls, ops = _walls(corridor, limits, margin)
    zone = [(w.x - w.thickness / 2 - limits.radius - margin, w.x + w.thickness / 2 + limits.radius + margin)
            for _, w in walls]
    members, merged_for = [[k] for k in range(len(walls))], None
    shorten = {}  # wall -> weight of the length of its group's shape
    while True:
        groups = [_Group(walls=m, openings=[], shorten=max(shorten.get(w, 0.0) for w in m)) for m in members]
        for g in groups:
            _choose_openings(g, ops, delta)
            if g.t_best < 0:
                raise _too_close(walls, *merged_for)
        _fit_shapes(fr, groups, delta)
        zones = [(zone[g.walls[0]][0], zone[g.walls[-1]][1]) for g in groups]
        timing = _Timing(fr, groups, zones, corridor, limits, speed, margin, smoothness)
        try:
            events = timing.plan()
            break
        except _NoRoom as exc:
            k = exc.k
            near = {"start": groups[0].walls, "end": groups[-1].walls}.get(exc.where) \
                or groups[k - 2].walls + groups[k - 1].walls
            now = max(shorten.get(w, 0.0) for w in near)
            if now < SHORTEN_WEIGHTS[-1]:  # first: shorter shapes either side of the gap
                shorten.update({w: min(v for v in SHORTEN_WEIGHTS if v > now) for w in near})
                continue
            _no_room(exc, walls, groups, fr, corridor)  # then: refused at the start or the end
            merged_for = (groups[k - 2].walls[-1], groups[k - 1].walls[0], exc.detail)  # merge groups k-1 and k (1-based) and fit again
            members = members[:k - 2] + [members[k - 2] + members[k - 1]] + members[k:]
    return _assemble(fm, fr, groups, walls, events, timing, limits, speed, margin, delta, t_start, smoothness)


def _frame(fm: FollowerMatrix, b0: np.ndarray, L: float, altitude: float) -> _Frame:
    R = L * np.asarray(fm.nominal, dtype=float)
    i, j = np.triu_indices(R.shape[0], 1)
    return _Frame(R=R, b0=b0, d0=np.array([0.0, L * b0[1], L * b0[2] + altitude]), x0=L * b0[0], L=L,
                  pairs=np.column_stack([i, j]), E=R[i] - R[j])


def _nominal_is_apart(fr: _Frame, delta: float, L: float) -> None:
    dist = np.linalg.norm(fr.E, axis=1)
    p = int(np.argmin(dist))
    if dist[p] < delta:
        i, j = fr.pairs[p]
        raise DesignError("formation.nominal", f"agents {i} and {j} are {dist[p]:.2f} m apart in the nominal shape "
                                               f"(length_scale {L:g}), closer than the drones' collision diameter "
                                               f"plus the margin ({delta:.2f} m): spread the nominal formation")


def _walls(corridor, limits: DroneLimits, margin: float):
    """The walls in corridor order (original index, wall) and each one's usable shrunk openings."""
    if corridor is None or not corridor.walls:
        raise DesignError("world.corridor", "has no walls with openings: nothing to design "
                                            "(give [[world.corridor.wall]] tables, or keyframes)")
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
            raise DesignError(f"world.corridor.wall[{wi}].opening[{o.index}]",
                              f"opening {o.name!r} ({o.raw.width:g} m x {o.raw.height:g} m) is too small for one "
                              f"drone: it needs at least {need:.2f} m each way (the drone's collision diameter "
                              f"{2 * limits.radius:.2f} m plus twice the margin {margin:g} m)")
        ops.append(usable)
    return walls, ops


def _too_close(walls, first: int, second: int, detail: str) -> DesignError:
    (_, a), (ib, b) = walls[first], walls[second]
    return DesignError(f"world.corridor.wall[{ib}].x",
                       f"walls {a.name!r} (x = {a.x:g} m) and {b.name!r} (x = {b.x:g} m) are too close for the "
                       f"formation to reshape between them even at low speed ({detail}), and no one shape fits "
                       "both openings")


def _no_room(exc: _NoRoom, walls, groups: list[_Group], fr: _Frame, corridor) -> None:
    """Refuse where merging walls cannot help: no room at the start or at the end."""
    if exc.where == "start":
        wi, w = walls[groups[0].walls[0]]
        raise DesignError(f"world.corridor.wall[{wi}].x",
                          f"wall {w.name!r} at x = {w.x:g} m is too close to the formation's start (its front agent "
                          f"starts at x = {fr.x0 + fr.R[:, 0].max():.2f} m) to reshape for {groups[0].openings[0].name!r}, "
                          "even at low speed: move the wall or maneuver.start_translation")
    if exc.where == "end":
        wi, w = walls[groups[-1].walls[-1]]
        raise DesignError("world.corridor.x_max",
                          f"the corridor ends at x = {corridor.x_max:g} m, too soon after wall {w.name!r} "
                          f"(x = {w.x:g} m) for the formation to return to its nominal shape and stop, even at low speed")


def _assemble(fm, fr, groups, walls, events, timing, limits, speed, margin, delta, t_start, smoothness) -> Design:
    """Keyframes from the events, the schedule, its checks and the report."""
    times = [t_start]
    for a, b in zip(events, events[1:]):
        times.append(times[-1] + 2 * (b.X - a.X) / (a.v + b.v))
    r_l = np.asarray(fm.nominal, dtype=float)[list(fm.leaders)]
    shapes = [(np.eye(3), np.zeros(3))] + [(g.M, (g.d - fr.d0) / fr.L) for g in groups]
    keys = tuple(Keyframe(t=t, scale=1.0, rotation=np.eye(3), velocity=np.array([e.v / fr.L, 0.0, 0.0]),
                          shape=r_l @ shapes[e.shape][0].T + shapes[e.shape][1]) for t, e in zip(times, events))
    schedule = Schedule(list(keys), fr.b0, smoothness)
    _verify(fm, schedule, fr, groups, walls, limits, margin, delta, timing)
    fits = tuple(f for k, g in enumerate(groups, 1) for f in _fits(k, g, walls, events, times, schedule, fr, limits, delta))
    return Design(keyframes=keys, comments=tuple(e.comment for e in events), start_translation=fr.b0,
                  t_start=t_start, duration=times[-1] - t_start + SETTLE_END, fits=fits, notes=tuple(timing.notes),
                  speed=speed, margin=margin, min_distance=delta, schedule=schedule)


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
    p, _, acc = _world(fm, schedule, fr, t, 2)
    fmax, fzmin, tan_tilt = timing.env
    f = acc + [0.0, 0.0, GRAVITY]
    bad = []
    if np.linalg.norm(f, axis=-1).max() > fmax * (1 + 1e-3) or f[..., 2].min() < fzmin * (1 - 1e-3) \
            or (np.linalg.norm(f[..., :2], axis=-1) - tan_tilt * f[..., 2]).max() > 1e-3 * GRAVITY:
        bad.append("the accelerations leave the drone's envelope")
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
        raise DesignError("maneuver.design", "the designed maneuver fails its own check (" + "; ".join(bad)
                          + "): a bug in swarm.planning.design, please report it with the scenario")


def _fits(k, g: _Group, walls, events, times, schedule, fr, limits, delta) -> list[OpeningFit]:
    """The report of group k's walls."""
    held = [t for t, e in zip(times, events) if e.shape == k]
    P = fr.R @ g.M.T + g.d
    tt = np.linspace(times[0], times[-1], int((times[-1] - times[0]) / 0.005) + 2)
    X = fr.L * schedule.broadcast(tt, 0).translation[0][:, 0]
    V = fr.L * schedule.broadcast(tt, 1).translation[1][:, 0]
    A = g.M
    c = (g.d - fr.d0) / fr.L
    out = []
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
        out.append(OpeningFit(
            wall=w.name, opening=op.name, key=f"world.corridor.wall[{wi}].opening[{op.index}]", shape=A.copy(),
            offset=c, scale=tuple(float(x) for x in np.linalg.svd(A, compute_uv=False)),
            roll_deg=_roll(P[:, 1:]), extent=(float(np.ptp(u)), float(np.ptp(v))), clearance=clearance,
            hold=(min(held), max(held)), crossing=(t0, t1), speed=float(np.interp(w.x - P[:, 0].mean(), X, V)),
            binding=_binding(g, op, A, delta, limits, others), shared_with=others))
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
            return (f"the nominal shape fits, with the clearance beyond the margin capped at the inter-drone distance "
                    f"{delta:.2f} m")
        return (f"the nominal shape does not fit with {delta:.2f} m more clearance than the margin: the nearest "
                f"affine image (||A - I|| = {dev:.2f})")
    if others:
        return f"shared with wall {', '.join(repr(o) for o in others)} (too close to reshape between): the openings' overlap binds"
    raw = op.raw
    if abs(op.half_w - op.half_h) < 1e-9:
        return (f"its width and height ({raw.width:g} m) bind: every agent on its centre, "
                "a single file along the corridor")
    if op.half_w < op.half_h:
        return f"its width ({raw.width:g} m) binds: every agent on its centre line along the height"
    return f"its height ({raw.height:g} m) binds: every agent on its centre line along the width"
