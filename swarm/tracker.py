"""Cascaded quadrotor trackers, vectorised over drones.

Position/velocity PD with feed-forward acceleration -> desired thrust vector and attitude
(with a yaw reference) -> desired body rates from the reference jerk (Mellinger & Kumar,
ICRA 2011) -> attitude PD on SO(3) (Lee, Leok & McClamroch, CDC 2010) -> body torques ->
rotor thrusts through the inverse of the drone's allocation matrix -> clipped to the
actuator limits, keeping collective thrust and roll/pitch over yaw when saturated.

Gains scale with the model: the position loop is specified as a bandwidth (rad/s) and the
attitude loop as a bandwidth times the inertia, so a heavier or larger drone needs no
retuning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drone import DroneModel

__all__ = ["TrackerGains", "Tracker", "Reference"]

GRAVITY = 9.81


@dataclass(frozen=True)
class TrackerGains:
    pos_bandwidth: float = 3.0     # rad/s
    pos_damping: float = 1.0
    att_bandwidth: float = 30.0    # rad/s
    att_damping: float = 0.9
    max_tilt_deg: float = 70.0     # deg, limit on the commanded thrust direction


@dataclass
class Reference:
    """Per-drone reference, arrays (N, 3); yaw (N,) in rad."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    yaw: np.ndarray


class Tracker:
    def __init__(self, drone: DroneModel, n: int, gains: TrackerGains = TrackerGains()):
        self.drone, self.n, self.gains = drone, n, gains
        self.kp = gains.pos_bandwidth ** 2
        self.kd = 2 * gains.pos_damping * gains.pos_bandwidth
        self.kR = drone.inertia * gains.att_bandwidth ** 2
        self.kw = drone.inertia * 2 * gains.att_damping * gains.att_bandwidth
        self.alloc_inv = np.linalg.inv(drone.allocation)
        self.fmin, self.fmax = drone.thrust_min, drone.thrust_max
        self.saturated = np.zeros(n, dtype=bool)
        self.tan_tilt = np.tan(np.radians(gains.max_tilt_deg))
        self._rd = np.zeros((n, 3, 3))
        self._wd = np.zeros((n, 3))

    def __call__(self, pos, vel, rot, omega, ref: Reference) -> np.ndarray:
        """Rotor thrusts (N, 4) from the state: pos, vel (N, 3) world; rot (N, 3, 3); omega (N, 3) body."""
        dm = self.drone
        acc = ref.acc - self.kp * (pos - ref.pos) - self.kd * (vel - ref.vel)
        acc[:, 2] += GRAVITY
        # keep the thrust direction within the tilt limit and pointing up
        np.maximum(acc[:, 2], 0.1 * GRAVITY, out=acc[:, 2])
        horiz = np.sqrt(acc[:, 0] ** 2 + acc[:, 1] ** 2)
        lim = acc[:, 2] * self.tan_tilt
        acc[:, :2] *= np.minimum(1.0, lim / np.maximum(horiz, 1e-9))[:, None]
        force = dm.mass * acc
        fnorm = np.sqrt((force * force).sum(axis=1))
        zb = force / fnorm[:, None]
        # x_c = (cos yaw, sin yaw, 0); y_b = z_b x x_c / |.|; x_b = y_b x z_b
        cy, sy = np.cos(ref.yaw), np.sin(ref.yaw)
        rd = self._rd  # columns x_b, y_b, z_b
        yb = rd[:, :, 1]
        yb[:, 0], yb[:, 1], yb[:, 2] = -zb[:, 2] * sy, zb[:, 2] * cy, zb[:, 0] * sy - zb[:, 1] * cy
        yb /= np.sqrt((yb * yb).sum(axis=1))[:, None]
        rd[:, :, 2] = zb
        xb = rd[:, :, 0]
        xb[:] = _cross(yb, zb)
        thrust = (force * rot[:, :, 2]).sum(axis=1)
        # desired body rates from the jerk feed-forward: h = m/|F| (j - (z.j) z)
        h = (dm.mass / fnorm)[:, None] * (ref.jerk - (zb * ref.jerk).sum(axis=1)[:, None] * zb)
        wd = self._wd
        wd[:, 0], wd[:, 1] = -(h * yb).sum(axis=1), (h * xb).sum(axis=1)
        # attitude error on SO(3): e_R = vee(R_d^T R - R^T R_d) / 2
        m1 = rd.transpose(0, 2, 1) @ rot
        e = m1 - m1.transpose(0, 2, 1)
        eR = 0.5 * e.reshape(-1, 9)[:, [7, 2, 3]]  # vee: (e21, e02, e10)
        wd_b = (m1.transpose(0, 2, 1) @ wd[:, :, None])[:, :, 0]  # R^T R_d w_d
        torque = -self.kR * eR - self.kw * (omega - wd_b) + _cross(omega, dm.inertia * omega)
        return self._allocate(thrust, torque)

    def _allocate(self, thrust, torque) -> np.ndarray:
        """Rotor thrusts with priority: collective thrust, then roll/pitch, then yaw."""
        ai = self.alloc_inv
        f_t = thrust[:, None] * ai[:, 0][None, :]
        f_rp = torque[:, :2] @ ai[:, 1:3].T
        f_y = torque[:, 2:3] * ai[:, 3][None, :]
        lo, hi = self.fmin[None, :], self.fmax[None, :]
        f_t = np.clip(f_t, lo, hi)
        s_rp = self._max_scale(f_t, f_rp, lo, hi)
        base = f_t + s_rp[:, None] * f_rp
        s_y = self._max_scale(base, f_y, lo, hi)
        f = np.clip(base + s_y[:, None] * f_y, lo, hi)
        self.saturated = (s_rp < 1) | (s_y < 1)
        return f

    @staticmethod
    def _max_scale(base, delta, lo, hi):
        """Largest s in [0, 1] with lo <= base + s delta <= hi for every rotor."""
        room = np.where(delta > 0, hi - base, lo - base)  # signed room in the direction of delta
        mag = np.abs(delta)
        s = np.where(mag > 1e-12, np.abs(room) / np.maximum(mag, 1e-12), np.inf)
        s = np.where(room * delta >= 0, s, 0.0)  # already outside in that direction
        return np.clip(s.min(axis=1), 0.0, 1.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays."""
    return a[:, [1, 2, 0]] * b[:, [2, 0, 1]] - a[:, [2, 0, 1]] * b[:, [1, 2, 0]]


# ----------------------------------------------------------------------------- swarm track
def test_reference(kind: str, t: np.ndarray, speed: float, start: np.ndarray):
    """(pos, vel, acc, jerk) arrays (T, 3) of the single-drone test references."""
    z = np.zeros((len(t), 3))
    pos, vel, acc, jerk = z + start, z.copy(), z.copy(), z.copy()
    if kind == "step":
        pos[t >= 1.0, 0] += 1.0
    elif kind in ("circle", "figure8"):
        radius = 2.0
        w = speed / radius
        # phase: a 2 s spin-up of the rate (ph = w t^2 / 4), then constant rate w
        ph = np.where(t < 2, w * t ** 2 / 4.0, w * (t - 1.0))
        dph = np.where(t < 2, w * t / 2.0, w)
        ddph = np.where(t < 2, w / 2.0, 0.0)
        if kind == "circle":
            c, s = np.cos(ph), np.sin(ph)
            pos[:, 0] += radius * (c - 1)
            pos[:, 1] += radius * s
            vel[:, 0], vel[:, 1] = -radius * s * dph, radius * c * dph
            acc[:, 0] = -radius * (c * dph ** 2 + s * ddph)
            acc[:, 1] = radius * (-s * dph ** 2 + c * ddph)
            jerk[:, 0] = radius * s * dph ** 3
            jerk[:, 1] = -radius * c * dph ** 3
        else:  # Gerono lemniscate x = R sin(ph), y = R/2 sin(2 ph); peak speed ~ R w
            s1, c1 = np.sin(ph), np.cos(ph)
            s2, c2 = np.sin(2 * ph), np.cos(2 * ph)
            pos[:, 0] += radius * s1
            pos[:, 1] += radius / 2 * s2
            vel[:, 0], vel[:, 1] = radius * c1 * dph, radius * c2 * dph
            acc[:, 0] = radius * (-s1 * dph ** 2 + c1 * ddph)
            acc[:, 1] = radius * (-2 * s2 * dph ** 2 + c2 * ddph)
            jerk[:, 0] = -radius * c1 * dph ** 3
            jerk[:, 1] = -4 * radius * c2 * dph ** 3
    elif kind != "hover":
        raise ValueError(f"unknown trajectory {kind!r}")
    return pos, vel, acc, jerk


def cli_track(args) -> int:
    from .sim import fly_single
    from .scenario import ASSETS
    from .io import write_json, write_npz
    drone = args.drone or str(ASSETS / "quadrotor.xml")
    duration = args.duration or {"hover": 5.0, "step": 4.0}.get(args.trajectory, 12.0)
    metrics, log = fly_single(drone, args.trajectory, args.speed, duration)
    write_npz(f"{args.out}/log.npz", **log)
    write_json(f"{args.out}/metrics.json", metrics)
    print(f"{args.trajectory}: rms {metrics['rms_error_m'] * 100:.2f} cm, max {metrics['max_error_m'] * 100:.2f} cm, "
          f"max tilt {metrics['max_tilt_deg']:.1f} deg, saturated {100 * metrics['saturation_fraction']:.1f} %, "
          f"{metrics['real_time_factor']:.0f}x real time; wrote {args.out}/")
    return 0
