"""Formation maneuvers p*(t) = a(t) (I_n (x) Q(t)) g(t) + 1_n (x) b(t)  (eq. ti).

The maneuver parameters are keyframed: scale ``a``, rotation ``Q`` (SO(3)), the leaders'
shape ``g_l`` and the translation velocity ``b'`` are given at key times; between two keys
each parameter moves along a polynomial smoothstep ``s`` whose first ``smoothness``
derivatives vanish at both ends, so p* is ``smoothness`` times continuously
differentiable. Rotations move along the SO(3) geodesic ``Q_k Exp(s(tau) theta u)``;
the translation is the exact integral of the blended velocity.

All derivatives are exact: every quantity is carried as a Taylor jet (the array of
``f^(j)(t) / j!`` for j = 0..K) and combined with jet arithmetic, vectorised over a time
array; no finite differences. ``derivatives = jet * j!``.

Information flow (Sec. III-A): the first leader owns the :class:`Schedule` and
:meth:`Schedule.broadcast` s its parameters; the other leaders compute their own targets
with :func:`leader_targets` (eq. ltra). Followers never receive either.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb, factorial

import numpy as np

from ..errors import SwarmError

__all__ = [
    "Keyframe",
    "Schedule",
    "Broadcast",
    "leader_targets",
    "smoothstep",
    "to_derivatives",
    "rotation_from_rpy",
    "rotation_from_axis_angle",
    "ManeuverError",
]


class ManeuverError(SwarmError):
    """A keyframe schedule is malformed (times out of order, bad shapes, bad rotations)."""


# ----------------------------------------------------------------------------- jets
def jet_sincos(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets of sin(u), cos(u) from the jet of u (recurrence of s' = c u', c' = -s u')."""
    s = np.zeros_like(u)
    c = np.zeros_like(u)
    s[0], c[0] = np.sin(u[0]), np.cos(u[0])
    for k in range(1, u.shape[0]):
        s[k] = sum(j * u[j] * c[k - j] for j in range(1, k + 1)) / k
        c[k] = -sum(j * u[j] * s[k - j] for j in range(1, k + 1)) / k
    return s, c


def to_derivatives(jet: np.ndarray) -> np.ndarray:
    """Jet (Taylor coefficients) -> derivatives f, f', ..., f^(K) along axis 0."""
    fac = np.array([factorial(j) for j in range(jet.shape[0])], dtype=float)
    return jet * fac.reshape((-1,) + (1,) * (jet.ndim - 1))


# ----------------------------------------------------------------------------- smoothstep
def smoothstep(smoothness: int) -> np.polynomial.Polynomial:
    """Polynomial s on [0, 1]: s(0)=0, s(1)=1, s^(j)(0)=s^(j)(1)=0 for j = 1..smoothness.

    ``s(x) = x^(N+1) sum_{k=0}^{N} C(N+k, k) C(2N+1, N-k) (-x)^k`` with N = smoothness
    (degree 2N + 1).
    """
    n = smoothness
    coef = np.zeros(2 * n + 2)
    for k in range(n + 1):
        coef[n + 1 + k] = comb(n + k, k) * comb(2 * n + 1, n - k) * (-1) ** k
    return np.polynomial.Polynomial(coef)


# ----------------------------------------------------------------------------- rotations
def _hat(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_from_axis_angle(axis, angle_rad: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    nrm = np.linalg.norm(axis)
    if nrm < 1e-12:
        if abs(angle_rad) > 0:
            raise ManeuverError("rotation axis must be nonzero")
        return np.eye(3)
    u = _hat(axis / nrm)
    return np.eye(3) + np.sin(angle_rad) * u + (1 - np.cos(angle_rad)) * u @ u


def rotation_from_rpy(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Q = Rz(yaw) Ry(pitch) Rx(roll), angles in degrees (aerospace convention)."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    rx = rotation_from_axis_angle([1, 0, 0], r)
    ry = rotation_from_axis_angle([0, 1, 0], p)
    rz = rotation_from_axis_angle([0, 0, 1], y)
    return rz @ ry @ rx


def _log_so3(rot: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis (unit) and angle in [0, pi] of a rotation matrix."""
    cos = np.clip((np.trace(rot) - 1) / 2, -1.0, 1.0)
    ang = float(np.arccos(cos))
    if ang < 1e-12:
        return np.array([0.0, 0.0, 1.0]), 0.0
    if np.pi - ang < 1e-6:
        w, v = np.linalg.eigh((rot + rot.T) / 2)
        return v[:, np.argmax(w)], ang
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    return axis / (2 * np.sin(ang)), ang


# ----------------------------------------------------------------------------- schedule
@dataclass(frozen=True)
class Keyframe:
    """Maneuver parameters at one key time (the value holds exactly at ``t``)."""

    t: float  # s
    scale: float  # a, dimensionless
    rotation: np.ndarray  # Q, (3, 3) in SO(3)
    velocity: np.ndarray  # b', (3,) m/s
    shape: np.ndarray  # g_l, (n_l, 3) leaders' shape, m


@dataclass(frozen=True)
class Broadcast:
    """What the first leader sends to the other leaders: jets of a, Q, b, g_l.

    Shapes (K+1 Taylor coefficients, T times): scale (K+1, T), rotation (K+1, T, 3, 3),
    translation (K+1, T, 3), shape (K+1, T, n_l, 3). The rotation also comes factored,
    Q = Q_k (I + sin(phi) U + (1 - cos(phi)) U^2): the segment's start ``q0`` (T, 3, 3), its
    unit axis ``axis`` (T, 3) and the jets ``sin``, ``cos`` of phi (K+1, T).
    """

    scale: np.ndarray
    translation: np.ndarray
    shape: np.ndarray
    q0: np.ndarray
    axis: np.ndarray
    sin: np.ndarray
    cos: np.ndarray

    @property
    def rotation(self) -> np.ndarray:
        """Jets of Q (K+1, T, 3, 3) = Q_k (I + sin(phi) U + (1 - cos(phi)) U^2)."""
        u = np.zeros(self.axis.shape[:1] + (3, 3))
        ax = self.axis
        u[:, 0, 1], u[:, 0, 2], u[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
        u -= u.transpose(0, 2, 1)
        one_minus_cos = -self.cos
        one_minus_cos[0] = 1.0 - self.cos[0]
        rel = self.sin[..., None, None] * u[None] + one_minus_cos[..., None, None] * (u @ u)[None]
        rel[0] += np.eye(3)
        return self.q0[None] @ rel


class Schedule:
    """Keyframed maneuver owned by the first leader.

    Args:
        keyframes: at least one, strictly increasing times.
        start_translation: b at the first key time (m).
        smoothness: every derivative up to this order is continuous.
    """

    def __init__(self, keyframes: list[Keyframe], start_translation, smoothness: int):
        if not keyframes:
            raise ManeuverError("a schedule needs at least one keyframe")
        times = [k.t for k in keyframes]
        for a, b in zip(times, times[1:]):
            if not b > a:
                raise ManeuverError(f"keyframe times must increase strictly, got {a} then {b}")
        n_l = keyframes[0].shape.shape[0]
        for k in keyframes:
            if k.shape.shape != (n_l, 3):
                raise ManeuverError(f"keyframe at t={k.t}: shape must be ({n_l}, 3), got {k.shape.shape}")
            rot = k.rotation
            if rot.shape != (3, 3) or np.linalg.norm(rot.T @ rot - np.eye(3)) > 1e-6 or np.linalg.det(rot) < 0:
                raise ManeuverError(f"keyframe at t={k.t}: rotation is not in SO(3)")
            if not k.scale > 0:
                raise ManeuverError(f"keyframe at t={k.t}: scale must be positive, got {k.scale}")
        self.keyframes = list(keyframes)
        self.start_translation = np.asarray(start_translation, dtype=float)
        self.smoothness = int(smoothness)
        self._s = smoothstep(self.smoothness)
        self._sint = self._s.integ()
        self._sder = [self._s.deriv(j) if j else self._s for j in range(self.smoothness + 3)]
        # translation at each key: exact integral of the blended velocity
        shifts = [np.asarray(start_translation, dtype=float)]
        for k0, k1 in zip(keyframes, keyframes[1:]):
            h = k1.t - k0.t
            shifts.append(shifts[-1] + h * k0.velocity + (k1.velocity - k0.velocity) * h * self._sint(1.0))
        self._b = np.array(shifts)
        # relative rotations between consecutive keys (axis, angle)
        self._rel = [_log_so3(k0.rotation.T @ k1.rotation) for k0, k1 in zip(keyframes, keyframes[1:])]

    def with_smoothness(self, smoothness: int) -> Schedule:
        return Schedule(self.keyframes, self.start_translation, smoothness)

    @property
    def t_start(self) -> float:
        return self.keyframes[0].t

    @property
    def t_end(self) -> float:
        return self.keyframes[-1].t

    def _blend(self, t: np.ndarray, order: int):
        """Segment index, segment length and smoothstep jet (order+1, T) at times t."""
        keys = np.array([k.t for k in self.keyframes])
        seg = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, max(len(keys) - 2, 0))
        if len(keys) == 1:
            h = np.ones_like(t)
            tau = np.zeros_like(t)
        else:
            h = keys[seg + 1] - keys[seg]
            tau = (t - keys[seg]) / h
        inside = (tau > 0) & (tau < 1)
        tau_c = np.clip(tau, 0.0, 1.0)
        jet = np.zeros((order + 2, t.size))
        jet[0] = self._s(tau_c)
        for j in range(1, order + 2):
            jet[j] = np.where(inside, self._sder[j](tau_c) / (h**j * factorial(j)), 0.0)
        sint = self._sint(tau_c) * h
        return seg, h, tau, jet, sint

    def broadcast(self, t, order: int) -> Broadcast:
        """Jets up to ``order`` of the maneuver parameters at times ``t`` (array or scalar)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k1 = order + 1
        seg, h, tau, s, sint = self._blend(t, order)
        kf = self.keyframes
        nxt = np.minimum(seg + 1, len(kf) - 1)
        a0 = np.array([k.scale for k in kf])
        g = np.array([k.shape for k in kf])
        v = np.array([k.velocity for k in kf])
        # scale and shape: value_k + delta * s
        scale = np.zeros((k1, t.size))
        scale[0] = a0[seg]
        scale += (a0[nxt] - a0[seg])[None, :] * s[:k1]
        shape = np.zeros((k1, t.size) + g.shape[1:])
        shape[0] = g[seg]
        shape += (g[nxt] - g[seg])[None] * s[:k1, :, None, None]
        # translation: b_k + v_k (t - t_k) + dv * h * S(tau), with S' = s
        tk = np.array([k.t for k in kf])[seg]
        dt = t - tk
        before = t < kf[0].t
        after = (t > kf[-1].t) | (len(kf) == 1)
        dv = v[nxt] - v[seg]
        trans = np.zeros((k1, t.size, 3))
        trans[0] = self._b[seg] + v[seg] * dt[:, None] + dv * np.where(before, 0.0, sint)[:, None]
        if after.any():  # past the last key: constant last velocity
            trans[0][after] = self._b[-1] + v[-1] * (t[after] - kf[-1].t)[:, None]
        if k1 > 1:
            trans[1] = v[seg] + dv * s[0][:, None]
            trans[1][after] = v[-1]
            for j in range(2, k1):  # b^(j)/j! = dv s^(j-1) / (h^(j-1) j!) = dv s_jet[j-1] / j
                trans[j] = dv * (s[j - 1] / j)[:, None]
                trans[j][after] = 0.0
        # rotation: Q_k (I + sin(phi) U + (1 - cos(phi)) U^2), phi = theta * s
        q0 = np.array([k.rotation for k in kf])[seg]
        axes = np.tile([0.0, 0.0, 1.0], (t.size, 1))
        sn, cs = np.zeros((k1, t.size)), np.zeros((k1, t.size))
        cs[0] = 1.0
        if len(kf) > 1:
            axes = np.array([ax for ax, _ in self._rel])[seg]
            theta = np.array([ang for _, ang in self._rel])[seg]
            sn, cs = jet_sincos(theta[None, :] * s[:k1])
        return Broadcast(scale=scale, translation=trans, shape=shape, q0=q0, axis=axes, sin=sn, cos=cs)

    def desired(self, t, order: int, shape_all: np.ndarray | None = None) -> np.ndarray:
        """Jets of p* (order+1, T, n_l, 3) for the leaders, or for the given full shape.

        ``shape_all`` (K+1, T, n, 3) replaces the leaders' shape jet (used by evaluation code
        that knows g_f; followers never call this).
        """
        return leader_targets(self.broadcast(t, order), shape_all)


def _toeplitz(a: np.ndarray, k1: int) -> np.ndarray:
    """(T, k1, k1) lower-triangular Toeplitz matrices of the scalar jets a (>= k1, T):
    [t, k, j] = a[k - j, t], so that a Cauchy product with a jet x is a batched product."""
    out = np.zeros((a.shape[1], k1, k1))
    for d in range(k1):
        idx = np.arange(k1 - d)
        out[:, idx + d, idx] = a[d][:, None]
    return out


def leader_targets(msg: Broadcast, shape: np.ndarray | None = None) -> np.ndarray:
    """Targets p*_i = a Q g_i + b of every leader from the broadcast (eq. ltra), as jets.

    Returns (K+1, T, n_l, 3) Taylor coefficients.
    """
    g = msg.shape if shape is None else shape
    k1, T, n = g.shape[0], g.shape[1], g.shape[2]
    # Q g = Q_k (g + sin(phi) u x g + (1 - cos(phi)) u x (u x g)): scalar jets times vector jets
    # (Cauchy products as batched Toeplitz products, time-major), then one rotation per order
    # (cheaper than the Cauchy product of the 3x3 rotation jet)
    gt = np.ascontiguousarray(np.moveaxis(g, 0, 1))  # (T, k1, n, 3)
    u = msg.axis[:, None, None, :]  # (T, 1, 1, 3)
    ug = np.empty_like(gt)
    ug[..., 0] = u[..., 1] * gt[..., 2] - u[..., 2] * gt[..., 1]
    ug[..., 1] = u[..., 2] * gt[..., 0] - u[..., 0] * gt[..., 2]
    ug[..., 2] = u[..., 0] * gt[..., 1] - u[..., 1] * gt[..., 0]
    ud = u[..., 0] * gt[..., 0] + u[..., 1] * gt[..., 1] + u[..., 2] * gt[..., 2]
    uug = u * ud[..., None] - gt
    one_minus_cos = -msg.cos
    one_minus_cos[0] = 1.0 - msg.cos[0]
    flat = (T, k1, 3 * n)
    inner = (
        gt.reshape(flat) + _toeplitz(msg.sin, k1) @ ug.reshape(flat) + _toeplitz(one_minus_cos, k1) @ uug.reshape(flat)
    )
    qg = inner.reshape(T, k1 * n, 3) @ np.swapaxes(msg.q0, 1, 2)  # rows Q_k g
    out = (_toeplitz(msg.scale, k1) @ qg.reshape(flat)).reshape(T, k1, n, 3)
    out += np.moveaxis(msg.translation[:k1], 0, 1)[:, :, None, :]
    return np.moveaxis(out, 1, 0)
