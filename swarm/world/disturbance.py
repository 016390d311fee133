"""Disturbances in physics: wind through aerodynamic drag, motor lag and motor faults.

The tracker never sees any of them; each is off unless the scenario's ``[disturbance]`` turns it on.

**Wind.** Drone i feels the wind w_i(t) = w_mean + g_i(t): the scenario's mean vector plus its own
Dryden gust g_i, one independent realisation per drone, seeded (``build.stream(seed, "wind")``).
The gust follows RotorPy's ``DrydenGust`` parametrisation: a standard deviation sigma per axis,
scale lengths from the altitude h (MIL-F-8785C low altitude, h in feet: L_z = h,
L_x = L_y = h / (0.177 + 0.000823 h)^1.2) and the filter of Dryden's lateral spectrum on every
axis, H(s) ~ (1 + 2 sqrt(3) T s) / (1 + 2 T s)^2 with T = L / V (V: ``airspeed``, RotorPy's
1 m/s). Driven by Gaussian white noise and propagated exactly between physics steps, from its
stationary distribution, so sigma is each axis's standard deviation at every step.

It acts through drag, MuJoCo's inertia-box fluid model (MuJoCo's own, when the drone file sets
density or viscosity): in the axes of the drone's equivalent inertia box (full sides
b_i = sqrt(6 (I_j + I_k - I_i) / m)), with v the drone's velocity relative to the air,

    f_i = -(1/2) rho A_i |v_i| v_i - 3 pi beta d v_i,   A_x = b_y b_z, ...,  d = (b_x + b_y + b_z) / 3,

that is ``drag`` (1/2 rho A, N s^2/m^2) and ``linear_drag`` (3 pi beta d, N s/m) per body axis.
rho and beta are the drone file's density and viscosity where it sets them, else standard air
(1.204 kg/m^3, 1.81e-5 Pa s); ``[disturbance.wind] drag`` / ``linear_drag`` replace the
coefficients. The still-air part D(v) is the drone file's business: MuJoCo applies it when the
file sets its air (and the mean wind then goes to MuJoCo itself, ``model.opt.wind``), and a file
without air, like ``quadrotor.xml``, flies without it. What this module adds, through
``xfrc_applied`` at each drone's centre of mass, is the rest of the drag in the wind:

    F_i = D(v_i - w_i) - D(v_i - w_base),   w_base = opt.wind (file's air) or 0 (no air),

so a hovering drone in a steady wind w feels D(-w), and a zero wind adds nothing.

**Motors.** Each actuator's ctrl lags the tracker's command c through 1 / (tau s + 1), integrated
exactly with c held over a physics step; the ctrl MuJoCo applies over the step is the lag's
mean over it, so tau -> 0 gives c itself. **Motor faults**: from time t a drone's actuator
delivers (1 - fraction) of that (a rotor's thrust and its reaction torque, for per-rotor drones).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import expm1, inf
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

from ..compiled import compiled

if TYPE_CHECKING:  # annotations only: the scenario reads these dataclasses without loading MuJoCo
    from .drone import DroneModel

__all__ = [
    "Disturbance",
    "Wind",
    "MotorFault",
    "Comm",
    "FEET",
    "dryden_sigma",
    "STANDARD_AIR",
    "DragModel",
    "drag_model",
    "dryden_lengths",
    "Gusts",
    "Motors",
    "WindField",
    "Disturbances",
]

# MIL-F-8785C low altitude: sigma_w = 0.1 W_20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 (h in ft)
FEET = 3.281  # ft per m


def dryden_sigma(speed: float, altitude: float) -> tuple[float, float, float]:
    """Gust standard deviations (x, y, z) in m/s for a mean wind ``speed`` (m/s) at ``altitude`` (m)."""
    sw = 0.1 * speed
    su = sw / (0.177 + 0.000823 * max(altitude, 0.0) * FEET) ** 0.4
    return (su, su, sw)


@dataclass(frozen=True)
class Wind:
    """Mean wind plus Dryden turbulence, acting on each drone through aerodynamic drag.

    Dryden as RotorPy's ``DrydenGust``: a standard deviation per axis, scale lengths from the
    altitude h (MIL-F-8785C low altitude, h in feet: L_z = h, L_x = L_y = h / (0.177 + 0.000823 h)^1.2),
    one independent gust per drone, seeded by the scenario's seed."""

    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, mean wind in the world frame
    sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, standard deviation of the gusts per world axis
    altitude: float = 0.0  # m, height that sets the Dryden scale lengths
    airspeed: float = 1.0  # m/s, V of the Dryden filters (RotorPy's value): time constants L / V
    drag: tuple[float, float, float] | None = None  # N s^2/m^2 per body axis; None: from the drone
    linear_drag: tuple[float, float, float] | None = None  # N s/m per body axis; None: from the drone

    @property
    def enabled(self) -> bool:
        return any(self.velocity) or any(self.sigma)


@dataclass(frozen=True)
class MotorFault:
    """From time ``t`` one actuator of one drone delivers only (1 - fraction) of its command."""

    drone: int  # the drone (agent index) whose actuator fails
    rotor: int  # actuator index 0..3, in the drone file's order (a rotor for per-rotor drones)
    fraction: float  # share of its thrust (ctrl) lost, 0..1
    t: float  # s, paper time from which it is lost


@dataclass(frozen=True)
class Comm:
    """Faults on the links a follower receives its neighbours' y_j, eta_j (or x_j) over."""

    packet_loss: float = 0.0  # probability that a link loses a planner step's packet
    delay: float = 0.0  # s, transport delay of every packet (a whole number of planner steps)

    @property
    def enabled(self) -> bool:
        return self.packet_loss > 0 or self.delay > 0


@dataclass(frozen=True)
class Disturbance:
    """``[disturbance]``: each part off by default; the tracker never sees any of them."""

    wind: Wind = Wind()
    motor_tau: float = 0.0  # s, first-order lag of every actuator's ctrl (0: none)
    motor_faults: tuple[MotorFault, ...] = ()
    comm: Comm = Comm()

    @property
    def enabled(self) -> bool:
        return self.wind.enabled or self.motor_tau > 0 or bool(self.motor_faults) or self.comm.enabled


STANDARD_AIR = (1.204, 1.81e-5)  # kg/m^3 and Pa s: air at 20 C, sea level


class DragModel:
    """Drag coefficients per axis of the drone's inertia box: ``quad`` (3,) N s^2/m^2, ``linear``
    (3,) N s/m, ``axes`` (3, 3) those axes in the body frame (columns); ``source`` says where
    they come from; ``mujoco_fluid``: MuJoCo applies the still-air drag (the file's air)."""

    def __init__(self, quad, linear, axes, source: str, mujoco_fluid: bool):
        self.quad = np.asarray(quad, dtype=float)
        self.linear = np.asarray(linear, dtype=float)
        self.axes = np.ascontiguousarray(axes, dtype=float)
        self.source, self.mujoco_fluid = source, mujoco_fluid

    def force_body(self, v_axes: np.ndarray) -> np.ndarray:
        """The drag (..., 3) for the drone's velocities relative to the air (..., 3), both in ``axes``."""
        return -self.quad * np.abs(v_axes) * v_axes - self.linear * v_axes


def drag_model(drone: DroneModel, density: float, viscosity: float, wind: Wind) -> DragModel:
    """The drone's drag: MuJoCo's inertia-box model at the file's air (``density``, ``viscosity``
    of the compiled world) or at standard air; ``wind.drag`` / ``wind.linear_drag`` replace it."""
    J = drone.inertia_tensor
    if np.abs(J - np.diag(np.diag(J))).max() <= 1e-12 * np.abs(J).max():  # the body axes, as MuJoCo's own frame
        vals, axes = np.diag(J).copy(), np.eye(3)
    else:
        vals, axes = np.linalg.eigh(J)
    box = np.sqrt(np.maximum(6.0 * (vals.sum() - 2.0 * vals) / drone.mass, 0.0))
    area = np.array([box[1] * box[2], box[0] * box[2], box[0] * box[1]])
    fluid = density > 0 or viscosity > 0
    rho, beta = (density, viscosity) if fluid else STANDARD_AIR
    quad, linear = 0.5 * rho * area, np.full(3, 3.0 * np.pi * beta * box.mean())
    source = (
        "the drone file's air (MuJoCo's inertia-box model)" if fluid else "MuJoCo's inertia-box model at standard air"
    )
    if wind.drag is not None or wind.linear_drag is not None:
        quad = quad if wind.drag is None else np.asarray(wind.drag, float)
        linear = linear if wind.linear_drag is None else np.asarray(wind.linear_drag, float)
        source = "given ([disturbance.wind] drag, linear_drag; body axes)"
        axes = np.eye(3)
    return DragModel(quad, linear, axes, source, fluid)


def dryden_lengths(altitude: float) -> np.ndarray:
    """Dryden scale lengths (x, y, z) in m at ``altitude`` (m), MIL-F-8785C low altitude as RotorPy."""
    h = max(altitude, 0.1) * FEET
    lxy = h / (0.177 + 0.000823 * h) ** 1.2
    return np.array([lxy, lxy, h]) / FEET


class Gusts:
    """Dryden gusts (n, 3), one realisation per drone: x' = A x + B xi per axis and drone, gust = c.x.

    Per axis a: A = [[0, 1], [-1/b^2, -2/b]], B = (0, 1), c = s (1/b^2, a'/b^2), b = 2 T, a' = 2 sqrt(3) T,
    T = L / V (the transfer function (1 + a' s) / (1 + b s)^2), s scaling the stationary standard
    deviation to sigma. Exact discrete steps: x_{k+1} = Phi x_k + w_k, w_k ~ N(0, P - Phi P Phi^T)."""

    def __init__(self, sigma, lengths, airspeed: float, dt: float, n: int, rng: np.random.Generator):
        self.sigma = np.asarray(sigma, dtype=float)
        self.n, self.rng = n, rng
        self.phi = np.zeros((3, 2, 2))
        self.chol = np.zeros((3, 2, 2))
        self.c = np.zeros((3, 2))
        x0 = np.zeros((3, 2, n))
        for a in range(3):
            if self.sigma[a] == 0:
                continue
            T = lengths[a] / airspeed
            b, ap = 2.0 * T, 2.0 * np.sqrt(3.0) * T
            A = np.array([[0.0, 1.0], [-1.0 / b**2, -2.0 / b]])
            BB = np.array([[0.0, 0.0], [0.0, 1.0]])
            P = solve_continuous_lyapunov(A, -BB)
            c = np.array([1.0 / b**2, ap / b**2])
            self.c[a] = c * self.sigma[a] / np.sqrt(c @ P @ c)
            # Van Loan: Phi and the step's noise covariance Q without the cancellation in P - Phi P Phi^T
            E = expm(np.block([[-A, BB], [np.zeros((2, 2)), A.T]]) * dt)
            self.phi[a] = E[2:, 2:].T
            self.chol[a] = _sqrt_psd(self.phi[a] @ E[:2, 2:])
            x0[a] = _sqrt_psd(P) @ rng.standard_normal((2, n))
        self.x = x0
        self._noise: np.ndarray | None = None
        self._k = 0

    def noise(self) -> np.ndarray:
        """The white noise (3, 2, n) of the next step (drawn 1024 steps at a time)."""
        if self._noise is None or self._k == len(self._noise):
            self._noise, self._k = self.rng.standard_normal((1024, 3, 2, self.n)), 0
        self._k += 1
        return self._noise[self._k - 1]

    def advance(self) -> np.ndarray:
        """One physics step; the gusts (n, 3) for it."""
        _dryden_step(self.x, self.phi, self.chol, self.noise())
        return (self.c[:, :, None] * self.x).sum(axis=1).T


def _sqrt_psd(Q: np.ndarray) -> np.ndarray:
    """S with S S^T = Q for a symmetric positive semi-definite Q."""
    vals, vecs = np.linalg.eigh((Q + Q.T) / 2)
    return vecs * np.sqrt(np.maximum(vals, 0.0))


def _dryden_step(x, phi, chol, xi):
    for a in range(3):
        for i in range(x.shape[2]):
            x0, x1 = x[a, 0, i], x[a, 1, i]
            w0 = chol[a, 0, 0] * xi[a, 0, i] + chol[a, 0, 1] * xi[a, 1, i]
            w1 = chol[a, 1, 0] * xi[a, 0, i] + chol[a, 1, 1] * xi[a, 1, i]
            x[a, 0, i] = phi[a, 0, 0] * x0 + phi[a, 0, 1] * x1 + w0
            x[a, 1, i] = phi[a, 1, 0] * x0 + phi[a, 1, 1] * x1 + w1


class WindField:
    """The wind on every drone and the drag it adds (module docstring). ``apply`` each physics step."""

    def __init__(self, wind: Wind, drag: DragModel, model, dt: float, n: int, rng: np.random.Generator):
        self.wind, self.drag, self.n = wind, drag, n
        self.mean = np.asarray(wind.velocity, dtype=float)
        self.lengths = dryden_lengths(wind.altitude)
        self.gusts = Gusts(wind.sigma, self.lengths, wind.airspeed, dt, n, rng) if any(wind.sigma) else None
        if drag.mujoco_fluid:  # MuJoCo's own fluid model takes the mean wind; the gusts come here
            model.opt.wind[:] = model.opt.wind + self.mean
            self.base = model.opt.wind.copy()
        else:
            self.base = np.zeros(3)
        self.w = np.tile(self.base if drag.mujoco_fluid else self.mean, (n, 1)) + 0.0  # the wind at each drone
        self._still = self.w.copy()
        self.force = np.zeros((n, 3))
        self.stats = np.zeros(6)  # sum of squared gusts (x, y, z), gust steps, largest gust, largest force
        g = self.gusts
        self._gust = (
            (g.x, g.phi, g.chol, g.c)
            if g is not None
            else (np.zeros((3, 2, 0)), np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), np.zeros((3, 2)))
        )
        self._none = np.zeros((3, 2, 0))

    @property
    def max_force(self) -> float:
        return float(self.stats[5])

    @property
    def max_gust(self) -> float:
        return float(self.stats[4])

    def apply(self, qpos, qvel, qp, qv, xfrc, bodies, add: bool) -> None:
        """Drag of this step into ``xfrc`` (rows ``bodies``; ``add``: onto the thrust wrench there)."""
        xi = self.gusts.noise() if self.gusts is not None else self._none
        _wind_step(
            qpos,
            qvel,
            qp,
            qv,
            self.drag.axes,
            self.drag.quad,
            self.drag.linear,
            *self._gust,
            xi,
            self._still,
            self.w,
            self.base,
            self.force,
            xfrc,
            bodies,
            add,
            self.stats,
        )

    def report(self) -> dict:
        rms = np.sqrt(self.stats[:3] / max(self.stats[3] * self.n, 1))
        return {
            "enabled": True,
            "mean_m_s": self.mean.tolist(),
            "sigma_m_s": list(self.wind.sigma),
            "scale_lengths_m": self.lengths.tolist(),
            "airspeed_m_s": self.wind.airspeed,
            "drag_N_s2_m2": self.drag.quad.tolist(),
            "linear_drag_N_s_m": self.drag.linear.tolist(),
            "drag_source": self.drag.source,
            "gust_rms_m_s": rms.tolist(),
            "max_gust_m_s": self.max_gust,
            "max_drag_component_N": self.max_force,
        }


def _quat_mat(q0, q1, q2, q3, r):
    r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)
    r[1, 0], r[1, 1], r[1, 2] = 2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)
    r[2, 0], r[2, 1], r[2, 2] = 2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)


def _drag(qpos, qvel, qp, qv, axes, quad, lin, w, base, out):
    """out[i] = R (f(R^T (v_i - w_i)) - f(R^T (v_i - base))), R = the box axes in the world frame."""
    rb = np.empty((3, 3))
    r = np.empty((3, 3))
    for i in range(qp.shape[0]):
        k = qp[i, 0]
        _quat_mat(qpos[k + 3], qpos[k + 4], qpos[k + 5], qpos[k + 6], rb)
        for a in range(3):
            for b in range(3):
                r[a, b] = rb[a, 0] * axes[0, b] + rb[a, 1] * axes[1, b] + rb[a, 2] * axes[2, b]
        for a in range(3):
            out[i, a] = 0.0
        for b in range(3):  # along box axis b
            vr = 0.0
            vs = 0.0
            for a in range(3):
                v = qvel[qv[i, 0] + a]
                vr += r[a, b] * (v - w[i, a])
                vs += r[a, b] * (v - base[a])
            f = -quad[b] * (abs(vr) * vr - abs(vs) * vs) - lin[b] * (vr - vs)
            for a in range(3):
                out[i, a] += r[a, b] * f


def _wind_step(
    qpos, qvel, qp, qv, axes, quad, lin, x, phi, chol, c, xi, still, w, base, force, xfrc, bodies, add, stats
):
    """One physics step of the wind: the gusts advance (x: (3, 2, n), or (3, 2, 0) without gusts),
    w = still + gusts, the drag into ``force`` and ``xfrc``, the statistics into ``stats``."""
    if x.shape[2]:
        _dryden_step(x, phi, chol, xi)
        stats[3] += 1.0
        for i in range(x.shape[2]):
            for a in range(3):
                g = c[a, 0] * x[a, 0, i] + c[a, 1] * x[a, 1, i]
                w[i, a] = still[i, a] + g
                stats[a] += g * g
                stats[4] = max(stats[4], abs(g))
    _drag(qpos, qvel, qp, qv, axes, quad, lin, w, base, force)
    for i in range(bodies.shape[0]):
        for a in range(3):
            stats[5] = max(stats[5], abs(force[i, a]))
            if add:
                xfrc[bodies[i], a] += force[i, a]
            else:
                xfrc[bodies[i], a] = force[i, a]


class Motors:
    """First-order lag of every actuator's ctrl (``tau`` s, 0: none) and the motor faults."""

    def __init__(self, dist: Disturbance, n: int, ctrl0: np.ndarray, dt: float):
        self.tau = dist.motor_tau
        h = dt / self.tau if self.tau > 0 else inf
        self.alpha = -expm1(-h) if self.tau > 0 else 1.0  # 1 - e^(-dt/tau) over a step, exact for a slow motor
        # the lag's mean over a step, relative to the command: 1 - (1 - e^(-h)) / h (its series for small h)
        self.beta = (
            ((h / 2 - h * h / 6 + h**3 / 24 - h**4 / 120) if h < 1e-3 else (h + expm1(-h)) / h) if self.tau > 0 else 1.0
        )
        self.state = np.array(ctrl0, dtype=float).reshape(n, 4).copy()
        self.gain = np.ones((n, 4))
        self.faults = sorted(dist.motor_faults, key=lambda f: f.t)
        self._next = 0
        self.out = self.state.copy()
        self.max_lag = 0.0

    def deliver(self, cmd: np.ndarray, t: float) -> np.ndarray:
        """The ctrl (n, 4) delivered over the physics step starting at paper time ``t``."""
        while self._next < len(self.faults) and t >= self.faults[self._next].t - 1e-12:
            f = self.faults[self._next]
            self.gain[f.drone, f.rotor] *= 1.0 - f.fraction
            self._next += 1
        if self.tau > 0:
            _lag(cmd, self.state, self.alpha, self.beta, self.gain, self.out)
            self.max_lag = max(self.max_lag, float(np.abs(self.out - cmd * self.gain).max()))
        else:
            np.multiply(cmd, self.gain, out=self.out)
        return self.out


def _lag(cmd, state, alpha, beta, gain, out):
    for i in range(cmd.shape[0]):
        for a in range(cmd.shape[1]):
            d = cmd[i, a] - state[i, a]
            out[i, a] = (state[i, a] + beta * d) * gain[i, a]
            state[i, a] += alpha * d


class Disturbances:
    """The scenario's physics disturbances on one world: motors (lag, faults) and wind.

    ``before_step(t)`` runs before each mj_step when any is on (``on``): the motor model turns the
    tracker's command ``ctrl`` (the tracker's buffer, read each step) into the delivered ctrl,
    written to MuJoCo every step, and the wind's drag goes into ``xfrc_applied`` (onto the thrust
    wrench in wrench mode, which ``thrust_applied`` records after each ``apply_thrusts``)."""

    def __init__(
        self, dist: Disturbance, scene, data, drone: DroneModel, ctrl: np.ndarray, dt: float, rng: np.random.Generator
    ):
        self.dist, self.scene, self.data, self.ctrl = dist, scene, data, ctrl
        n = scene.n_drones
        self.motors = Motors(dist, n, ctrl, dt) if dist.motor_tau > 0 or dist.motor_faults else None
        self.wind = None
        if dist.wind.enabled:
            opt = scene.model.opt
            self.wind = WindField(
                dist.wind,
                drag_model(drone, float(opt.density), float(opt.viscosity), dist.wind),
                scene.model,
                dt,
                n,
                rng,
            )
        self.on = self.motors is not None or self.wind is not None
        self._wrench = scene.thrust_mode == "wrench"
        self._thrust = np.zeros((n, 6))  # wrench mode: the thrust wrench last written
        self._qp = (scene.drone_qpos[:, None] + np.arange(7)[None, :]).astype(np.int64)
        self._qv = (scene.drone_qvel[:, None] + np.arange(6)[None, :]).astype(np.int64)
        self._bodies = np.ascontiguousarray(scene.drone_bodies, dtype=np.int64)

    def thrust_applied(self) -> None:
        if self.wind is not None and self._wrench:
            self._thrust[:] = self.data.xfrc_applied[self._bodies]

    def before_step(self, t: float) -> None:
        scene, data = self.scene, self.data
        if self.motors is not None:
            delivered = self.motors.deliver(self.ctrl, t)
            if self._wrench:
                scene.apply_thrusts(data, delivered)
                self.thrust_applied()
            else:
                data.ctrl[scene.actuators] = delivered
        if self.wind is not None:
            if self._wrench:
                data.xfrc_applied[self._bodies] = self._thrust
            self.wind.apply(data.qpos, data.qvel, self._qp, self._qv, data.xfrc_applied, self._bodies, self._wrench)

    def report(self, fault_records: list[dict], comm: dict | None) -> dict:
        """The ``disturbance`` entry of metrics.json: each part, on or off, and what it did."""
        d = self.dist
        wind = self.wind.report() if self.wind is not None else {"enabled": False}
        motor = {"enabled": d.motor_tau > 0, "tau_s": d.motor_tau}
        if self.motors is not None and d.motor_tau > 0:
            motor["max_lag_ctrl"] = self.motors.max_lag  # largest |delivered - command| (N for rotors)
        return {
            "enabled": d.enabled,
            "wind": wind,
            "motor": motor,
            "motor_faults": fault_records,
            "comm": comm if comm is not None else {"enabled": False},
        }


_dryden_step, _quat_mat, _drag, _wind_step, _lag = compiled(_dryden_step, _quat_mat, _drag, _wind_step, _lag)
