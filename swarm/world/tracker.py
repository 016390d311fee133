"""Cascaded quadrotor trackers, vectorised over drones.

Position/velocity PD with feed-forward acceleration -> desired thrust vector and attitude
(with a yaw reference) -> desired body rates from the reference jerk (Mellinger & Kumar,
ICRA 2011) -> attitude PD on SO(3) (Lee, Leok & McClamroch, CDC 2010) -> collective thrust
T along body z and body torques tau -> actuator ctrl through the inverse of the drone's
allocation, ``ctrl = A^-1 (T, tau)`` with A the rows (f_z, tau_x, tau_y, tau_z) of the
model's wrench matrix -> clipped to the ctrl ranges, keeping collective thrust, then
roll/pitch, then yaw when saturated. One code path for every convention: four rotors
(A mixes thrusts into torques) or one thrust and three moment motors (A is diagonal, any
gear signs).

Gains scale with the model: the position loop is specified as a bandwidth (rad/s) and the
attitude loop as a bandwidth times the inertia, so a heavier, larger or 27 g drone needs no
retuning. The commanded thrust acceleration is kept within the tilt limit and within what
the actuators can push, ``DroneModel.max_thrust / mass``, with the vertical part first: a
drone with little thrust margin (the Crazyflie's 1.3) holds its height in a hard manoeuvre
instead of tilting further than it can lift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import compile_for, compiled
from .drone import DroneModel

__all__ = ["TrackerGains", "Tracker", "Reference", "track_from_data"]

GRAVITY = 9.81


@dataclass(frozen=True)
class TrackerGains:
    pos_bandwidth: float = 3.0  # rad/s
    pos_damping: float = 1.0
    att_bandwidth: float = 30.0  # rad/s
    att_damping: float = 0.9
    max_tilt_deg: float = 70.0  # deg, limit on the commanded thrust direction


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
        self.kp = gains.pos_bandwidth**2
        self.kd = 2 * gains.pos_damping * gains.pos_bandwidth
        self.kR = drone.inertia * gains.att_bandwidth**2
        self.kw = drone.inertia * 2 * gains.att_damping * gains.att_bandwidth
        self.alloc_inv = np.linalg.inv(drone.allocation)
        self.fmin, self.fmax = drone.ctrl_min.astype(float), drone.ctrl_max.astype(float)
        self.J = np.ascontiguousarray(drone.inertia_tensor, dtype=float)
        self.saturated = np.zeros(n, dtype=bool)
        self.tan_tilt = np.tan(np.radians(gains.max_tilt_deg))
        self.acc_max = drone.max_thrust / drone.mass  # m/s^2, the largest thrust acceleration
        self._f = np.zeros((n, 4))

    def __call__(self, pos, vel, rot, omega, ref: Reference) -> np.ndarray:
        """Actuator ctrl (N, 4) from the state: pos, vel (N, 3) world; rot (N, 3, 3); omega (N, 3) body.

        Per-rotor models: rotor thrusts in newtons; other models: ctrl in the actuators' units."""
        dm = self.drone
        _track(
            np.ascontiguousarray(pos, dtype=float),
            np.ascontiguousarray(vel, dtype=float),
            np.ascontiguousarray(rot, dtype=float),
            np.ascontiguousarray(omega, dtype=float),
            np.ascontiguousarray(ref.pos, dtype=float),
            np.ascontiguousarray(ref.vel, dtype=float),
            np.ascontiguousarray(ref.acc, dtype=float),
            np.ascontiguousarray(ref.jerk, dtype=float),
            np.ascontiguousarray(ref.yaw, dtype=float),
            float(dm.mass),
            self.J,
            float(self.kp),
            float(self.kd),
            self.kR,
            self.kw,
            float(self.tan_tilt),
            float(self.acc_max),
            self.alloc_inv,
            self.fmin,
            self.fmax,
            self._f,
            self.saturated,
        )
        return self._f.copy()

    def on_data(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray,
        xmat: np.ndarray,
        qp: np.ndarray,
        qv: np.ndarray,
        bodies: np.ndarray,
        ctrl: np.ndarray,
        actuators: np.ndarray,
    ):
        """A function ``f(ref, yaw)`` that runs the cascade on MjData's arrays in one compiled call.

        ``qpos``, ``qvel``, ``xmat``, ``ctrl``: MjData's own arrays (views, kept); ``qp`` (N, 3+)
        and ``qv`` (N, 6) the drones' qpos and qvel indices, ``bodies`` (N,) their body ids;
        ``actuators`` (N, 4) the actuator ids whose ``ctrl`` it writes ((0, 4): none, the caller
        applies ``self.ctrl`` itself). ``ref``: (4, N, 3) position and its first three
        derivatives (world frame); ``yaw`` (N,). Same numbers as ``__call__`` on the gathered
        state; the result is in ``self.ctrl`` and ``self.saturated``."""
        dm, n = self.drone, self.n
        acts = np.asarray(actuators, dtype=np.int64).reshape(-1, 4)
        idx = np.zeros((n, 14), dtype=np.int64)  # qp (3), qv (6), body (1), actuators (4)
        idx[:, 0:3], idx[:, 3:9], idx[:, 9] = np.asarray(qp)[:, :3], qv, bodies
        if len(acts):
            idx[:, 10:14] = acts
        prm = np.concatenate(
            [
                [dm.mass, self.kp, self.kd, self.tan_tilt, self.acc_max],
                self.J.ravel(),
                self.kR,
                self.kw,
                self.alloc_inv.ravel(),
                self.fmin,
                self.fmax,
            ]
        ).astype(float)
        out, sat, write = self._f, self.saturated, len(acts) > 0

        def run(ref: np.ndarray, yaw: np.ndarray) -> None:
            track_from_data(qpos, qvel, xmat, ctrl, ref, yaw, idx, prm, out, sat, write)

        def prepare(ref: np.ndarray, yaw: np.ndarray) -> None:  # compile for these arguments, run nothing
            compile_for(track_from_data, qpos, qvel, xmat, ctrl, ref, yaw, idx, prm, out, sat, write)

        run.prepare = prepare  # type: ignore[attr-defined]

        return run

    @property
    def ctrl(self) -> np.ndarray:
        """(N, 4) the last ctrl computed (a buffer the next call overwrites)."""
        return self._f


def track_from_data(qpos, qvel, xmat, ctrl, ref, yaw, idx, prm, out, saturated, write):
    """Gather the drones' states from MjData's arrays, run the cascade (``_track``), write ``ctrl``.

    ``idx`` (N, 14): qpos indices of the position, qvel indices of the velocity and body rates,
    the body id, the actuator ids; ``prm``: mass, kp, kd, tan_tilt, acc_max, then J (9), kR, kw,
    the inverse allocation (16), ctrl min and max (4 each); ``ref`` (4, N, 3). The gathered state
    is what ``DroneState.read`` gives, so the numbers are those of ``Tracker.__call__``. Here,
    beside ``_track``, so that numba's cache of it is refreshed whenever ``_track`` changes."""
    n = idx.shape[0]
    pos, vel, omega, rot = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(n):
        for a in range(3):
            pos[i, a] = qpos[idx[i, a]]
            vel[i, a] = qvel[idx[i, 3 + a]]
            omega[i, a] = qvel[idx[i, 6 + a]]
        for a in range(9):
            rot[i, a // 3, a % 3] = xmat[idx[i, 9], a]
    _track(
        pos,
        vel,
        rot,
        omega,
        ref[0],
        ref[1],
        ref[2],
        ref[3],
        yaw,
        prm[0],
        prm[5:14].reshape((3, 3)),
        prm[1],
        prm[2],
        prm[14:17],
        prm[17:20],
        prm[3],
        prm[4],
        prm[20:36].reshape((4, 4)),
        prm[36:40],
        prm[40:44],
        out,
        saturated,
    )
    if write:
        for i in range(n):
            for a in range(4):
                ctrl[idx[i, 10 + a]] = out[i, a]


def _max_scale(base, delta, lo, hi):
    """Largest s in [0, 1] with lo <= base + s delta <= hi for every actuator."""
    s = 1.0
    for k in range(4):
        d = delta[k]
        if d > 1e-12:
            room = hi[k] - base[k]
            s = min(s, max(room, 0.0) / d)
        elif d < -1e-12:
            room = lo[k] - base[k]
            s = min(s, max(-room, 0.0) / -d)
    return max(s, 0.0)


def _track(
    pos,
    vel,
    rot,
    omega,
    rpos,
    rvel,
    racc,
    rjerk,
    yaw,
    mass,
    inertia,
    kp,
    kd,
    kR,
    kw,
    tan_tilt,
    acc_max,
    ai,
    fmin,
    fmax,
    out,
    saturated,
):
    """The cascade for each drone (compiled: the loop over drones costs ~0.1 us a drone)."""
    acc = np.empty(3)
    zb = np.empty(3)
    yb = np.empty(3)
    xb = np.empty(3)
    h = np.empty(3)
    wd = np.empty(3)
    rd = np.empty((3, 3))
    m1 = np.empty((3, 3))
    eR = np.empty(3)
    wdb = np.empty(3)
    tq = np.empty(3)
    ft = np.empty(4)
    frp = np.empty(4)
    fy = np.empty(4)
    base = np.empty(4)
    for i in range(pos.shape[0]):
        fn = _thrust_vector(pos, vel, rpos, rvel, racc, i, mass, kp, kd, tan_tilt, acc_max, acc, zb)
        _desired_attitude(zb, yaw[i], xb, yb, rd)
        thrust = fn * (zb[0] * rot[i, 0, 2] + zb[1] * rot[i, 1, 2] + zb[2] * rot[i, 2, 2])
        _desired_rates(zb, xb, yb, rjerk, i, mass, fn, h, wd)
        _attitude_error(rd, rot, i, wd, m1, eR, wdb)
        _torque(omega, i, inertia, kR, kw, eR, wdb, tq)
        saturated[i] = _mix(thrust, tq, ai, fmin, fmax, ft, frp, fy, base, out, i)


def _thrust_vector(pos, vel, rpos, rvel, racc, i, mass, kp, kd, tan_tilt, acc_max, acc, zb):
    """Drone i's commanded thrust: its magnitude |F| (N, returned) and direction ``zb`` (3,).

    Position/velocity PD with acceleration feed-forward, plus gravity, into ``acc`` (3,) (m/s^2);
    the horizontal part is cut to the tilt limit and to what the actuators can push while holding
    the vertical acceleration (height first)."""
    for a in range(3):
        acc[a] = racc[i, a] - kp * (pos[i, a] - rpos[i, a]) - kd * (vel[i, a] - rvel[i, a])
    acc[2] = max(acc[2] + GRAVITY, 0.1 * GRAVITY)
    horiz = np.sqrt(acc[0] ** 2 + acc[1] ** 2)
    lim = min(acc[2] * tan_tilt, np.sqrt(max(acc_max * acc_max - acc[2] * acc[2], 0.0)))
    if horiz > lim:
        acc[0] *= lim / horiz
        acc[1] *= lim / horiz
    fn = mass * np.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    for a in range(3):
        zb[a] = mass * acc[a] / fn
    return fn


def _desired_attitude(zb, yaw, xb, yb, rd):
    """Desired attitude ``rd`` (3, 3) = [x_b y_b z_b]: z_b along the thrust, x_b towards the yaw
    reference ``yaw`` (rad); fills ``xb``, ``yb`` (3,)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    yb[0], yb[1], yb[2] = -zb[2] * sy, zb[2] * cy, zb[0] * sy - zb[1] * cy
    nrm = np.sqrt(yb[0] ** 2 + yb[1] ** 2 + yb[2] ** 2)
    for a in range(3):
        yb[a] /= nrm
    xb[0] = yb[1] * zb[2] - yb[2] * zb[1]
    xb[1] = yb[2] * zb[0] - yb[0] * zb[2]
    xb[2] = yb[0] * zb[1] - yb[1] * zb[0]
    for a in range(3):
        rd[a, 0], rd[a, 1], rd[a, 2] = xb[a], yb[a], zb[a]


def _desired_rates(zb, xb, yb, rjerk, i, mass, fn, h, wd):
    """Desired body rates ``wd`` (3,) (rad/s) from drone i's reference jerk (Mellinger & Kumar):
    h = m/|F| (j - (z.j) z) into ``h`` (3,), w_d = (-h.y_b, h.x_b, 0)."""
    zj = zb[0] * rjerk[i, 0] + zb[1] * rjerk[i, 1] + zb[2] * rjerk[i, 2]
    for a in range(3):
        h[a] = mass / fn * (rjerk[i, a] - zj * zb[a])
    wd[0] = -(h[0] * yb[0] + h[1] * yb[1] + h[2] * yb[2])
    wd[1] = h[0] * xb[0] + h[1] * xb[1] + h[2] * xb[2]
    wd[2] = 0.0


def _attitude_error(rd, rot, i, wd, m1, eR, wdb):
    """Attitude error on SO(3) (Lee, Leok & McClamroch) of drone i: ``m1`` = R_d^T R (3, 3),
    e_R = vee(R_d^T R - R^T R_d) / 2 into ``eR`` (3,), and ``wdb`` = R^T R_d w_d (3,), the desired
    rates in the body frame (e_w = w - wdb)."""
    for a in range(3):
        for b in range(3):
            m1[a, b] = rd[0, a] * rot[i, 0, b] + rd[1, a] * rot[i, 1, b] + rd[2, a] * rot[i, 2, b]
    eR[0] = 0.5 * (m1[2, 1] - m1[1, 2])
    eR[1] = 0.5 * (m1[0, 2] - m1[2, 0])
    eR[2] = 0.5 * (m1[1, 0] - m1[0, 1])
    for a in range(3):
        wdb[a] = m1[0, a] * wd[0] + m1[1, a] * wd[1] + m1[2, a] * wd[2]


def _torque(omega, i, inertia, kR, kw, eR, wdb, tq):
    """Body torques ``tq`` (3,) (N m) of drone i: attitude PD, -kR e_R - kw e_w, plus the
    gyroscopic term w x J w."""
    w0, w1, w2 = omega[i, 0], omega[i, 1], omega[i, 2]
    j0 = inertia[0, 0] * w0 + inertia[0, 1] * w1 + inertia[0, 2] * w2  # J w, for the gyroscopic term
    j1 = inertia[1, 0] * w0 + inertia[1, 1] * w1 + inertia[1, 2] * w2
    j2 = inertia[2, 0] * w0 + inertia[2, 1] * w1 + inertia[2, 2] * w2
    tq[0] = -kR[0] * eR[0] - kw[0] * (w0 - wdb[0]) + (w1 * j2 - w2 * j1)
    tq[1] = -kR[1] * eR[1] - kw[1] * (w1 - wdb[1]) + (w2 * j0 - w0 * j2)
    tq[2] = -kR[2] * eR[2] - kw[2] * (w2 - wdb[2]) + (w0 * j1 - w1 * j0)


def _mix(thrust, tq, ai, fmin, fmax, ft, frp, fy, base, out, i):
    """Drone i's ctrl ``out[i]`` (4,) = A^-1 (T, tau) within [fmin, fmax]: the collective thrust
    first, then as much of the roll/pitch torque as fits, then of the yaw torque (``ft``, ``frp``,
    ``fy``, ``base`` (4,) scratch). Returns whether a torque was cut (saturated)."""
    for k in range(4):
        ft[k] = min(max(thrust * ai[k, 0], fmin[k]), fmax[k])
        frp[k] = ai[k, 1] * tq[0] + ai[k, 2] * tq[1]
        fy[k] = ai[k, 3] * tq[2]
    s_rp = _max_scale(ft, frp, fmin, fmax)
    for k in range(4):
        base[k] = ft[k] + s_rp * frp[k]
    s_y = _max_scale(base, fy, fmin, fmax)
    for k in range(4):
        out[i, k] = min(max(base[k] + s_y * fy[k], fmin[k]), fmax[k])
    return s_rp < 1.0 or s_y < 1.0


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
        ph = np.where(t < 2, w * t**2 / 4.0, w * (t - 1.0))
        dph = np.where(t < 2, w * t / 2.0, w)
        ddph = np.where(t < 2, w / 2.0, 0.0)
        if kind == "circle":
            c, s = np.cos(ph), np.sin(ph)
            pos[:, 0] += radius * (c - 1)
            pos[:, 1] += radius * s
            vel[:, 0], vel[:, 1] = -radius * s * dph, radius * c * dph
            acc[:, 0] = -radius * (c * dph**2 + s * ddph)
            acc[:, 1] = radius * (-s * dph**2 + c * ddph)
            jerk[:, 0] = radius * s * dph**3
            jerk[:, 1] = -radius * c * dph**3
        else:  # Gerono lemniscate x = R sin(ph), y = R/2 sin(2 ph); peak speed ~ R w
            s1, c1 = np.sin(ph), np.cos(ph)
            s2, c2 = np.sin(2 * ph), np.cos(2 * ph)
            pos[:, 0] += radius * s1
            pos[:, 1] += radius / 2 * s2
            vel[:, 0], vel[:, 1] = radius * c1 * dph, radius * c2 * dph
            acc[:, 0] = radius * (-s1 * dph**2 + c1 * ddph)
            acc[:, 1] = radius * (-2 * s2 * dph**2 + c2 * ddph)
            jerk[:, 0] = -radius * c1 * dph**3
            jerk[:, 1] = -4 * radius * c2 * dph**3
    elif kind != "hover":
        raise ValueError(f"unknown trajectory {kind!r}")
    return pos, vel, acc, jerk


track_from_data, _max_scale, _mix, _track = compiled(track_from_data, _max_scale, _mix, _track)
_thrust_vector, _desired_attitude, _desired_rates = compiled(_thrust_vector, _desired_attitude, _desired_rates)
_attitude_error, _torque = compiled(_attitude_error, _torque)
