"""The timing: keyframes in distance and speed, each blend within the drone's envelope."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maneuver import smoothstep
from .records import GRAVITY, SETTLE_TIME, DesignError

RESHAPE_SLACK = 1.25  # a reshape takes up to this times its shortest duration where there is room
_TAU = np.linspace(0.0, 1.0, 129)


def _min_duration(
    Pa: np.ndarray,
    Pb: np.ndarray,
    va: float,
    vb: float,
    env,
    deriv,
    caps: tuple[float, float, np.ndarray] | None = None,
) -> tuple[float, str]:
    """Shortest h of a blend (Pa, va) -> (Pb, vb) whose accelerations stay in the envelope, and
    which limit binds there. Pa, Pb (n, 3) m; va, vb m/s along x; ``deriv`` (s', s'') on the blend's
    grid of tau. ``caps`` (max_speed, max_accel, s): also every agent's speed
    |dP s' / h + (va + dv s) e_x| and acceleration |dP s'' / h^2 + dv s' / h e_x| within the caps
    (inf when a speed along x beyond max_speed leaves no h)."""
    dP, dv = Pb - Pa, vb - va
    if np.abs(dP).max() < 1e-12 and abs(dv) < 1e-12:
        return 0.0, ""
    s1, s2 = deriv
    if caps is not None and max(va, vb) > caps[0] * (1 + 1e-9):
        return np.inf, "speed"

    def worst(h):
        acc = dP[None] * (s2 / h**2)[:, None, None]
        acc[..., 0] += (dv * s1 / h)[:, None]
        f = acc + [0.0, 0.0, GRAVITY]
        fh = np.linalg.norm(f[..., :2], axis=-1)
        excess = {
            "thrust": np.linalg.norm(f, axis=-1).max() / env[0] - 1,
            "descent": 1 - f[..., 2].min() / env[1],
            "tilt": (fh - env[2] * f[..., 2]).max() / GRAVITY,
        }
        if caps is not None:
            vel = dP[None] * (s1 / h)[:, None, None]
            vel[..., 0] += (va + dv * caps[2])[:, None]
            excess["speed"] = np.linalg.norm(vel, axis=-1).max() / caps[0] - 1
            excess["acceleration"] = np.linalg.norm(acc, axis=-1).max() / caps[1] - 1
        key = max(excess, key=excess.__getitem__)
        return excess[key], key

    hi = 0.05
    while worst(hi)[0] > 0:
        hi *= 2.0
        if hi > 1e4:  # a speed at the cap along x with any sideways motion: no duration does
            return np.inf, "speed"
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
    k: int  # the part whose speed sets v (1 the start, K+1 the end)


class _Timing:
    """Distances and speeds of the keyframes, from the fitted shapes and the corridor."""

    def __init__(self, fr, groups, zones, corridor, limits, speed, margin, smooth):
        self.fr, self.groups, self.zones, self.speed = fr, groups, zones, speed
        self.env = limits.envelope()
        s = smoothstep(smooth)
        self.deriv = (s.deriv(1)(_TAU), s.deriv(2)(_TAU))
        self.caps = (
            None
            if not np.isfinite([limits.max_speed, limits.max_accel]).any()
            else (limits.max_speed, limits.max_accel, s(_TAU))
        )
        self.P = [fr.R + fr.d0] + [fr.R @ g.M.T + g.d for g in groups]  # world offsets per shape
        self.X = [P[:, 0] for P in self.P]
        self.buf = SETTLE_TIME * speed
        self.x_stop = corridor.x_max - limits.radius - margin - self.X[0].max()
        self.notes: list[str] = []

    def h(self, a: int, b: int, va: float, vb: float) -> tuple[float, str]:
        return _min_duration(self.P[a], self.P[b], va, vb, self.env, self.deriv, self.caps)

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
            self.notes.append(
                f"starts at {w:.2f} m/s: {room:.1f} m from the start to the zone of {first!r} for "
                f"accelerating while reshaping ({h_c:.2f} s, {why} limit)"
            )
        return [
            start,
            _Event(
                lo + h_c * w / 2,
                w,
                1,
                f"shape for {first!r} reached while accelerating to {w:.3g} m/s; held until its wall is behind",
                1,
            ),
        ]

    def _end(self, gap: tuple[float, float], w: float) -> list[_Event]:
        """After the last wall: back to the nominal shape while stopping (the quickest way to rest)."""
        K = len(self.groups)
        lo, hi = gap
        room, last = hi - lo, self._name(K)
        w = self._fastest(lambda v: self.h(K, 0, v, 0.0)[0] * v / 2 <= room, w, "end")
        h_c, why = self.h(K, 0, w, 0.0)
        if w < self.speed:
            self.notes.append(
                f"ends at {w:.2f} m/s: {room:.1f} m after the zone of {last!r} to return to the "
                f"nominal shape while stopping ({h_c:.2f} s, {why} limit)"
            )
        return [
            _Event(lo, w, K, f"every agent past the wall of {last!r}: back to the nominal shape while stopping", K + 1),
            _Event(lo + h_c * w / 2, 0.0, 0, "at rest in the nominal shape", K + 1),
        ]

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
            raise _NoRoom(
                "gap",
                k,
                f"their zones are {self.zones[k - 1][0] - self.zones[k - 2][1]:.1f} m apart, "
                f"less than the formation's {length:.1f} m length in the shapes that fit their "
                f"openings, plus {2 * self.buf:.1f} m to settle and a {h_r:.2f} s reshape at "
                f"{MIN_SPEED_SHARE * self.speed:.2g} m/s",
            )
        w = min(w, room / h_r)
        if w < self.speed * (1 - 1e-9):
            self.notes.append(
                f"slows to {w:.2f} m/s between {a!r} and {b!r}: {room:.1f} m between their zones "
                f"for a {h_r:.2f} s reshape ({why} limit)"
            )
        run = w * min(RESHAPE_SLACK * h_r, room / w)
        x0 = (lo + hi) / 2 - run / 2
        return [
            _Event(x0, w, k - 1, f"every agent past the wall of {a!r}: reshaping for {b!r}", k),
            _Event(x0 + run, w, k, f"shape for {b!r} reached; held until its wall is behind", k),
        ]


MIN_SPEED_SHARE = 0.05  # "low speed": the slowest a reshape may fly, as a share of the cruise speed


class _NoRoom(Exception):
    """A part of the timing has no room at low speed: ``where`` is 'start', 'end' or 'gap' (before
    group k, ``detail`` saying why)."""

    def __init__(self, where: str, k: int = 0, detail: str = ""):
        super().__init__(where)
        self.where, self.k, self.detail = where, k, detail
