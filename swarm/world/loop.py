"""The physics loop: the planner's agents give each drone its reference, trackers fly them.

This module is glue and owns the clock. Rates: the planner steps every ``planner_dt``, the
trackers every ``tracker_dt``, MuJoCo every ``physics_dt`` (whole multiples). Between planner
steps each drone's reference is the exact propagation of its planner agent over the
elapsed time tau under the held input u (the integrator chain's Taylor polynomial), so
references are consistent between planner steps. The trackers need position, velocity,
acceleration and jerk, p^(0..3):

* m >= 4: all four from the agent's chain (m = 4: jerk is its top state, snap its input);
* m = 3: p, p', p'' from the chain, jerk = u (held over the planner step);
* m = 1, 2: the derivatives the chain lacks, p^(m+1..3), are the derivatives of the agent's
  input u = p^(m), estimated by a tracking differentiator on u (:class:`InputDerivatives`,
  poles (s + omega)^d, omega = 40 rad/s, d = 5 - m: one state more than the derivatives it
  gives, so its error is driven only by u^(d) = p^(5)): a smooth input is followed with no
  lag, and the steps of the held input are smoothed. It integrates u
  exactly (u is constant between planner steps), takes no finite differences and adds no
  noise. The position (and at m = 2 the velocity) stays the agent's own, so the drones fly
  exactly where the planner's agents are.

Paper coordinates map to the world by ``world = length_scale * paper + (0, 0, altitude)``.

Speed: the planner never reads the drones, so it runs ahead of the physics
(:mod:`swarm.world.feed`, 64 planner steps at a time during :func:`simulate`) and hands over
each interval's references for every physics step at once. A physics step is then one compiled call (state,
tracker, ``data.ctrl``: ``Tracker.on_data``), ``mj_step`` and a compiled check for wall-plane
crossings; the products of the reference propagation stay numpy's own, so the logs are the
same numbers as a step-by-step loop's.

Disturbances (``[disturbance]``, :mod:`swarm.world.disturbance`) act between the tracker and
MuJoCo: the motor model on the ctrl, the wind's drag in ``xfrc_applied``; communication faults
live in the planner (:mod:`swarm.planning.comm`). Each is off unless the scenario turns it on,
and then the loop is the one above.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from math import comb, factorial
from pathlib import Path

import mujoco
import numpy as np
from numba import njit
from scipy.linalg import expm
from scipy.spatial.distance import pdist

from .. import build
from ..planning.maneuver import smoothstep
from ..planning.planner import desired_positions, formation_error_final
from ..progress import progress_bar
from ..scenario import Disturbance, Scenario
from ..threads import single_blas_thread
from .disturbance import Disturbances, Motors, WindField, drag_model
from .drone import DroneModel, load_drone
from .feed import Interval, PlanFeed
from .passages import clearance_in_opening, passage_verdicts
from .scene import Scene, build_scene
from .tracker import Reference, Tracker, TrackerGains, test_reference

__all__ = ["start_positions", "SwarmSim", "simulate", "fly_single", "RunResult", "InputDerivatives"]

DERIVATIVE_BANDWIDTH = 40.0  # rad/s, omega of InputDerivatives (m < 3)
PLAN_AHEAD = 64  # planner steps computed at once when the planner may run ahead (simulate)


def start_positions(sc: Scenario) -> np.ndarray:
    """World positions (N, 3) of the drones at the start (their first reference, or the floor)."""
    p = desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), 0)[0, 0]
    pos = sc.length_scale * p + [0, 0, sc.altitude]
    if sc.start == "ground":
        pos[:, 2] = 0.1
    return pos


class InputDerivatives:
    """Tracking differentiator: estimates of u, u', ..., u^(d-1) for ``channels`` signals u.

    zeta' = A zeta + l (u - zeta_0) with A the d-integrator chain and l_k = C(d, k+1) omega^(k+1),
    so the error of (u, u', ..) obeys e' = (A - l e_1^T) e - e_d u^(d): characteristic polynomial
    (s + omega)^d, no steady-state error while u^(d) = 0. ``advance`` propagates zeta exactly
    over ``dt`` with u held (the planner's input is constant between its steps). zeta: (d, C).
    """

    def __init__(self, d: int, omega: float, dt: float, channels: int):
        l = np.array([comb(d, k + 1) * omega ** (k + 1) for k in range(d)])
        joint = np.zeros((d + 1, d + 1))
        joint[:d, :d] = np.eye(d, k=1)
        joint[:d, 0] -= l
        joint[:d, d] = l
        step = expm(joint * dt)
        self.phi, self.gam = step[:d, :d], step[:d, d]
        self.zeta = np.zeros((d, channels))

    def reset(self, u: np.ndarray) -> None:
        """At rest on u: zeta = (u, 0, ..., 0)."""
        self.zeta[:] = 0.0
        self.zeta[0] = u

    def advance(self, u: np.ndarray) -> None:
        self.zeta = self.phi @ self.zeta + self.gam[:, None] * u[None, :]


class DroneState:
    """Views of the drones' states in MjData, gathered once per tracker step."""

    def __init__(self, scene: Scene):
        self.qp = scene.drone_qpos[:, None] + np.arange(7)[None, :]
        self.qv = scene.drone_qvel[:, None] + np.arange(6)[None, :]
        self.bodies = scene.drone_bodies

    def read(self, data):
        qpos = data.qpos[self.qp]
        qvel = data.qvel[self.qv]
        rot = data.xmat[self.bodies].reshape(-1, 3, 3)
        return qpos[:, :3], qvel[:, :3], rot, qvel[:, 3:]


@dataclass
class RunResult:
    metrics: dict
    log: dict = field(default_factory=dict)


def taylor_matrices(m: int, physics_dt: float, steps: int, length_scale: float) -> np.ndarray:
    """(steps, 4, m+1): T_j[i, k] = L tau^(k-i) / (k-i)! (k >= i; rows beyond m zero) at tau = j physics_dt."""
    out = np.zeros((steps, 4, m + 1))
    for j in range(steps):
        tau = j * physics_dt
        t = np.zeros((4, m + 1))
        for i in range(min(4, m + 1)):
            for k in range(i, m + 1):
                t[i, k] = tau ** (k - i) / factorial(k - i)
        out[j] = length_scale * t
    return out


class SwarmSim:
    """Planner + trackers + MuJoCo (+ disturbances) for one scenario. ``step()`` advances one physics step.

    The planner's intervals come from a :class:`swarm.world.feed.PlanFeed`: one at a time by
    default, so ``planner`` is exactly as far as the physics; :meth:`plan_ahead` (which
    :func:`simulate` calls) lets it run ahead, the same numbers. ``plan`` is the current planner
    interval, ``plan.after`` what the planner's accessors returned after its step (the log reads it).
    ``visual=False``: the world without what only shows (``build_scene``), for runs nobody renders.
    """

    def __init__(self, sc: Scenario, drone: str | Path | None = None, visual: bool = True):
        self.sc = sc
        self.rng = np.random.default_rng(sc.seed)
        self.drone: DroneModel = load_drone(drone or sc.drone)
        self.planner = build.make_planner(sc, self.rng)
        self.m = sc.agent.m
        pos0 = start_positions(sc)
        self.scene = build_scene(sc.corridor, self.drone.path, pos0, sc.rates.physics_dt, visual=visual)
        self.model = self.scene.model
        # the trackers read the state, not the IMU: the drone file's sensors are not evaluated (its
        # accelerometer needs mj_rnePostConstraint over every body: 11 % of a 70-drone step)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self.data = mujoco.MjData(self.model)
        self.n = self.scene.n_drones
        self.tracker = Tracker(self.drone, self.n)
        self.state = DroneState(self.scene)
        self.k_plan = int(round(sc.rates.planner_dt / sc.rates.physics_dt))
        self.k_track = int(round(sc.rates.tracker_dt / sc.rates.physics_dt))
        self.ctrl = self.tracker.ctrl  # the tracker's buffer: level hover (any actuator convention) until it runs
        self.ctrl[:] = self.drone.hover_ctrl
        self.scene.apply_thrusts(self.data, self.ctrl)
        mujoco.mj_forward(self.model, self.data)
        self.takeoff = sc.takeoff_time if sc.start == "ground" else 0.0
        self.ground = pos0.copy()
        self.t = sc.t_start - self.takeoff   # paper time
        self._t0, self._dt, self._t_plan = sc.t_start - self.takeoff, sc.rates.physics_dt, sc.t_start - 1e-9
        self.step_count = 0
        self._yaw = np.zeros(self.n)
        # m < 3: p^(m+1..3) from a tracking differentiator on u, started at the first planner step
        self._du = (InputDerivatives(5 - self.m, DERIVATIVE_BANDWIDTH, sc.rates.physics_dt, 3 * self.n)
                    if self.m < 3 else None)
        self._du_on = False
        self.disturbance = Disturbances(sc.disturbance, self.scene, self.data, self.drone, self.ctrl, sc.rates.physics_dt,
                                        build.stream(sc.seed, "wind"))
        acts = self.scene.actuators if self.scene.thrust_mode == "actuators" and not self.disturbance.motors \
            else np.zeros((0, 4), dtype=int)  # else the ctrl goes through apply_thrusts or the motor model
        # the ctrl goes to MuJoCo in Python: apply_thrusts in wrench mode (motors off; they write it themselves)
        self._apply_thrusts = len(acts) == 0 and not self.disturbance.motors
        self._disturbed = self.disturbance.on
        self._plain = self.takeoff == 0 and self._du is None  # references straight from the interval
        self._track = self.tracker.on_data(self.data.qpos, self.data.qvel, self.data.xmat, self.state.qp,
                                           self.state.qv, self.state.bodies, self.data.ctrl, acts)
        self.feed = self._feed(0)
        self.plan: Interval = self.feed.initial
        self.contacts: list[tuple[float, int, str, str]] = []  # (t, drone, wall, wall geom): first touch of each pair
        self._contact_seen: set = set()
        self.drone_contacts: list[tuple[float, int, int]] = []
        self._stack, self._ref_yaw = self._reference_stack()

    def _feed(self, ahead: int) -> PlanFeed:
        sc = self.sc
        return PlanFeed(self.planner, taylor_matrices(self.m, sc.rates.physics_dt, self.k_plan + 1, sc.length_scale),
                        sc.altitude, ahead=ahead, count=self._planner_steps())

    def plan_ahead(self, ahead: int = PLAN_AHEAD) -> None:
        """Let the planner run ``ahead`` steps ahead of the physics (before the first step only;
        the same numbers). ``planner`` then no longer shows the physics' time."""
        if self.step_count == 0:
            self.feed = self._feed(ahead)
            self.plan = self.feed.initial

    def _planner_steps(self) -> int:
        """Planner steps a whole run (duration plus take-off) takes: steps k with k % k_plan == 0 from t_start."""
        sc = self.sc
        steps = int(round((sc.duration + self.takeoff) / sc.rates.physics_dt))
        t0 = sc.t_start - self.takeoff
        return sum(1 for k in range(0, steps, self.k_plan) if t0 + k * sc.rates.physics_dt >= sc.t_start - 1e-9)

    # ------------------------------------------------------------------ references
    @property
    def ref(self) -> Reference:
        """The references the trackers flew last (world frame)."""
        st = self._stack
        return Reference(pos=st[0], vel=st[1], acc=st[2], jerk=st[3], yaw=self._ref_yaw)

    def _reference(self) -> Reference:
        """Drone references (world frame) at the current time."""
        st, yaw = self._reference_stack()
        return Reference(pos=st[0], vel=st[1], acc=st[2], jerk=st[3], yaw=yaw)

    def _reference_stack(self) -> tuple[np.ndarray, np.ndarray]:
        """(4, N, 3) the references' position and first three derivatives at the current time (a
        view of the interval's), and the yaw (N,)."""
        sc = self.sc
        m = self.m
        if self.t < sc.t_start - 1e-12:  # take-off: climb to the first reference (the planner waits)
            s = smoothstep(3)
            tau = np.clip((self.t - (sc.t_start - self.takeoff)) / self.takeoff, 0, 1)
            start = sc.length_scale * self.plan.x[:, 0] + [0, 0, sc.altitude]
            dz = start - self.ground
            return np.stack([self.ground + dz * s(tau), dz * s.deriv(1)(tau) / self.takeoff,
                             dz * s.deriv(2)(tau) / self.takeoff ** 2, dz * s.deriv(3)(tau) / self.takeoff ** 3]), \
                np.zeros(self.n)
        # derivatives 0..3 of the agent's position at plan_t + tau, exact for the integrator chain:
        # p^(j)(t + tau) = sum_k p^(k)(t) tau^(k-j) / (k-j)!  under the held input p^(m) = u
        out = self.plan.refs[int(round((self.t - self.plan.t) / self._dt))]
        if self._du is not None and self._du_on:  # m < 3: rows m+1..3 were zero
            out[m + 1:] = sc.length_scale * self._du.zeta[1:4 - m].reshape(3 - m, self.n, 3)
        return out, self._yaw

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        k = self.step_count
        if k % self.k_plan == 0 and self.t >= self._t_plan:
            # reference on [t_k, t_k+1): the agent's state at t_k under the input u(t_k)
            self.plan = self.feed.next()
            if self._du is not None and not self._du_on:
                self._du.reset(self.plan.u.ravel())
                self._du_on = True
        if k % self.k_track == 0:
            if self._plain:
                self._stack = st = self.plan.refs[int(round((self.t - self.plan.t) / self._dt))]
            else:
                self._stack, self._ref_yaw = st, _ = self._reference_stack()
            self._track(st, self._ref_yaw)  # compiled: state, tracker, data.ctrl (actuators mode) into self.ctrl
            if self._apply_thrusts:
                self.scene.apply_thrusts(self.data, self.ctrl)
                self.disturbance.thrust_applied()
        if self._disturbed:
            self.disturbance.before_step(self.t)
        mujoco.mj_step(self.model, self.data)
        self.step_count = k = k + 1
        self.t = self._t0 + k * self._dt
        if self._du_on:  # the input held on [t - dt, t)
            self._du.advance(self.plan.u.ravel())
        if self.data.ncon:
            self._record_contacts()

    def _record_contacts(self) -> None:
        con = self.data.contact
        g1, g2 = np.asarray(con.geom1)[: self.data.ncon], np.asarray(con.geom2)[: self.data.ncon]
        gd = self.scene.geom_drone
        for a, b in zip(g1, g2):
            da, db = gd[a], gd[b]
            if da >= 0 and db >= 0 and da != db:
                key = ("d", min(da, db), max(da, db))
                if key not in self._contact_seen:
                    self._contact_seen.add(key)
                    self.drone_contacts.append((self.t, int(min(da, db)), int(max(da, db))))
            for d_, g in ((da, b), (db, a)):
                if d_ >= 0 and g in self.scene.wall_of_geom:
                    wall = self.scene.wall_of_geom[g]
                    key = ("w", int(d_), wall)
                    if key not in self._contact_seen:
                        self._contact_seen.add(key)
                        self.contacts.append((self.t, int(d_), wall, self.model.geom(int(g)).name))


def _crossed(qpos, qpx, prev_x, wall_x, hit, saturated, sat_steps) -> bool:
    """Wall-plane crossings of this step: hit[w, i] = prev_x[i] < wall_x[w] <= x_i; prev_x = x.
    Also counts the drones whose tracker saturated (``sat_steps += saturated``)."""
    any_hit = False
    for i in range(qpx.shape[0]):
        sat_steps[i] += saturated[i]
        x = qpos[qpx[i]]
        for w in range(wall_x.shape[0]):
            hit[w, i] = prev_x[i] < wall_x[w] and x >= wall_x[w]
            any_hit = any_hit or hit[w, i]
        prev_x[i] = x
    return any_hit


def simulate(sim: SwarmSim, log_dt: float = 0.02, progress: bool = False, timeout: float | None = None) -> RunResult:
    """Run the whole scenario; collect logs, contacts, passages and metrics.

    The planner runs ``PLAN_AHEAD`` steps ahead (:meth:`SwarmSim.plan_ahead`; the same numbers).
    ``timeout``: s of wall time after which the run stops with ``TimeoutError``."""
    sim.plan_ahead()
    with single_blas_thread():
        return _simulate(sim, log_dt, progress, timeout)


class _Log:
    """What the loop records every ``log_dt``: the arrays of log.npz and the running metrics."""

    KEYS = ("t", "pos", "vel", "quat", "ref_pos", "ref_vel", "plan_t", "plan_x", "plan_u", "switching", "ctrl")

    def __init__(self, sim: SwarmSim, walls):
        self.sim, self.walls = sim, walls
        st = sim.state
        self._pos, self._quat, self._vel = st.qp[:, :3].copy(), st.qp[:, 3:].copy(), st.qv[:, :3].copy()
        self._wall_x = np.array([w.x for w in walls], dtype=float)[:, None]
        self._reach = np.array([w.thickness / 2 + sim.drone.radius for w in walls], dtype=float)[:, None]
        self.rows = {k: [] for k in self.KEYS}
        self.extra = {k: [] for k in self._extra_keys()}
        self.err_sq, self.err_max, self.cnt = 0.0, 0.0, 0
        self.err_drone = np.zeros(sim.n)
        self.min_clear, self.min_inter = np.inf, np.inf

    def _extra_keys(self):
        dist = self.sim.disturbance
        return (("wind",) if dist.wind is not None else ()) + (("ctrl_delivered",) if dist.motors else ())

    def record(self) -> None:
        sim, sc, n = self.sim, self.sim.sc, self.sim.n
        qpos = sim.data.qpos
        pos = qpos[self._pos]
        x = pos[:, 0]
        ref = sim._reference()  # at the logged time (sim.ref is one physics step old)
        e = np.linalg.norm(pos - ref.pos, axis=1)
        if sim.t >= sc.t_start:
            self.err_sq += float((e ** 2).sum())
            self.cnt += n
            self.err_max = max(self.err_max, float(e.max()))
            np.maximum(self.err_drone, e, out=self.err_drone)
        if n > 1:  # pdist: every pair once, compiled (the (n, n, 3) difference cost 0.1 ms at 70 drones)
            self.min_inter = min(self.min_inter, float(pdist(pos).min()))
        if len(self.walls):
            near = np.abs(x[None, :] - self._wall_x) < self._reach  # (W, N): drones within a wall's reach
            if near.any():
                for wi, i in zip(*np.nonzero(near)):
                    w = self.walls[wi]
                    self.min_clear = min(self.min_clear, clearance_in_opening(w, pos[i, 1:], sim.drone.radius)[0])
        t_after, x_after, u_after, w_after = sim.plan.after  # the planner runs up to one planner step ahead
        r = self.rows
        r["t"].append(sim.t)
        r["pos"].append(pos)
        r["vel"].append(sim.data.qvel[self._vel])
        r["quat"].append(qpos[self._quat])
        r["ref_pos"].append(ref.pos.copy())
        r["ref_vel"].append(ref.vel.copy())
        r["plan_t"].append(t_after)
        r["plan_x"].append(x_after.copy())
        r["plan_u"].append(u_after.copy())
        r["switching"].append(w_after)  # c2 sigma (nf, 3)
        r["ctrl"].append(sim.ctrl.copy())
        dist = sim.disturbance
        if dist.wind is not None:
            self.extra["wind"].append(dist.wind.w.copy())
        if dist.motors is not None:
            self.extra["ctrl_delivered"].append(dist.motors.out.copy())

    def arrays(self) -> dict:
        return {k: np.array(v) for k, v in {**self.rows, **self.extra}.items()}


def _simulate(sim: SwarmSim, log_dt: float, progress: bool, timeout: float | None) -> RunResult:
    sc = sim.sc
    total = sc.duration + sim.takeoff
    steps = int(round(total / sc.rates.physics_dt))
    k_log = max(1, int(round(log_dt / sc.rates.physics_dt)))
    walls = sc.corridor.walls if sc.corridor else ()
    n = sim.n
    # crossing detection: previous x of each drone
    qpx = np.ascontiguousarray(sim.state.qp[:, 0], dtype=np.int64)
    prev_x = sim.data.qpos[qpx].copy()
    wall_x = np.array([w.x for w in walls], dtype=float)
    hit = np.zeros((len(walls), n), dtype=np.bool_)
    sat_steps = np.zeros(n, dtype=np.int64)
    crossings = {w.name: [None] * n for w in walls}
    inside = {w.name: [None] * n for w in walls}
    log = _Log(sim, walls)
    qpos, saturated, step = sim.data.qpos, sim.tracker.saturated, sim.step
    t0 = time.perf_counter()
    for k in range(steps):
        step()
        if _crossed(qpos, qpx, prev_x, wall_x, hit, saturated, sat_steps):  # where in the wall plane
            pos = qpos[sim.state.qp[:, :3]]
            for wi, i in zip(*np.nonzero(hit)):
                w = walls[wi]
                if crossings[w.name][i] is None:
                    crossings[w.name][i] = sim.t
                    inside[w.name][i] = clearance_in_opening(w, pos[i, 1:], sim.drone.radius)
        if k % k_log == 0 or k == steps - 1:
            log.record()
            if progress:
                progress_bar((k + 1) / steps, t0, sc.name)
            if timeout is not None and time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"{sc.name}: the run exceeded its {timeout:g} s wall-time limit "
                                   f"(at t = {sim.t:.2f} s of {sc.t_start + sc.duration:g} s)")
    wall = time.perf_counter() - t0
    arrays = log.arrays()
    ts = arrays["t"]
    star = desired_positions(sc.formation, sc.schedule, np.clip(ts, sc.t_start, None), 0)[0]
    arrays["ref_star"] = sc.length_scale * star + [0, 0, sc.altitude]
    passages = passage_verdicts(walls, crossings, {w.name: [None if v is None else v[1] for v in inside[w.name]]
                                                   for w in walls}, n)
    metrics = _metrics(sim, log, arrays, passages, sat_steps, steps, total, wall)
    return RunResult(metrics=metrics, log=arrays)


def _metrics(sim: SwarmSim, log: _Log, arrays: dict, passages: list, sat_steps, steps: int, total: float,
             wall: float) -> dict:
    sc, n = sim.sc, sim.n
    wall_contacts = sim.contacts
    metrics = {
        "scenario": sc.name, "drone": str(sim.drone.path), "n_drones": n, "seed": sc.seed,
        "noise_m": sim.planner.config.noise_sigma,
        "wall_contacts": len(wall_contacts), "drone_contacts": len(sim.drone_contacts),
        "contacts": [{"t": round(t, 4), "drone": i, "wall": w, "geom": g} for t, i, w, g in wall_contacts]
                    + [{"t": round(t, 4), "drone": i, "other_drone": j} for t, i, j in sim.drone_contacts],
        "min_wall_clearance_m": None if not np.isfinite(log.min_clear) else float(log.min_clear),
        "min_interagent_distance_m": float(log.min_inter),
        "max_tracking_error_m": log.err_max, "rms_tracking_error_m": float(np.sqrt(log.err_sq / max(log.cnt, 1))),
        "max_tracking_error_per_drone_m": log.err_drone.tolist(),
        "formation_error_final": formation_error_final(sc.formation, arrays["plan_x"]),
        "passages": passages,
        "saturation_fraction": int(sat_steps.sum()) / max(1, steps * n),
        "sim_time_s": total, "wall_time_s": wall, "real_time_factor": total / wall,
    }
    ok = (metrics["wall_contacts"] == 0 and metrics["drone_contacts"] == 0 and all(p["passed"] for p in passages)
          and log.err_max < sc.success.max_tracking_error)
    metrics["success"] = bool(ok)
    comm = sim.planner.comm
    comm_report = None
    if comm is not None:
        dt = sim.planner.config.dt
        comm_report = {"enabled": True, "packet_loss": sc.disturbance.comm.packet_loss,
                       "delay_s": sc.disturbance.comm.delay, **comm.stats(),
                       "max_age_s": comm.stats()["max_age_steps"] * dt}
    metrics["disturbance"] = sim.disturbance.report(_fault_records(sim, arrays, metrics), comm_report)
    return metrics


def _fault_records(sim: SwarmSim, arrays: dict, metrics: dict) -> list[dict]:
    """Per motor fault: what it did to its drone after it struck (tracking error, contacts, the
    openings it missed) and whether the drone survived it (all three clean)."""
    out = []
    ts = arrays["t"]
    err = np.linalg.norm(arrays["pos"] - arrays["ref_pos"], axis=-1)  # the log has the last step at least
    for f in sim.sc.disturbance.motor_faults:
        after = ts >= f.t
        e = float(err[after, f.drone].max()) if after.any() else 0.0
        touched = [c for c in metrics["contacts"] if (c["drone"] == f.drone or c.get("other_drone") == f.drone)
                   and c["t"] >= f.t]
        missed = [p["name"] for p in metrics["passages"] if f.drone in p["missed_by"]]
        out.append({"drone": f.drone, "rotor": f.rotor, "fraction": f.fraction, "t_s": f.t,
                    "max_tracking_error_after_m": e, "contacts_after": len(touched), "missed_openings": missed,
                    "survived": bool(e < sim.sc.success.max_tracking_error and not touched and not missed)})
    return out


# ----------------------------------------------------------------------------- single drone
def fly_single(drone_path, kind: str, speed: float, duration: float, physics_dt: float = 0.002,
               gains: TrackerGains = TrackerGains(), start_ctrl: np.ndarray | None = None,
               thrust_mode: str = "actuators", disturbance: Disturbance = Disturbance(), seed: int = 0):
    """Fly one drone on a test reference; returns (metrics, log).

    ``disturbance``: wind and motors as in a scenario (motor faults name drone 0; time is the
    reference's, from 0); the log then also holds ``ctrl_delivered`` (what the motors applied)
    and ``drag`` (the wind's force, N)."""
    drone = load_drone(drone_path)
    start = np.array([0.0, 0.0, 2.0])
    scene = build_scene(None, drone.path, start[None], physics_dt, thrust_mode=thrust_mode)
    model, data = scene.model, mujoco.MjData(scene.model)
    tracker = Tracker(drone, 1, gains)
    st = DroneState(scene)
    mujoco.mj_forward(model, data)
    motors = (Motors(disturbance, 1, drone.hover_ctrl, physics_dt)
              if disturbance.motor_tau > 0 or disturbance.motor_faults else None)
    wind = (WindField(disturbance.wind, drag_model(drone, float(model.opt.density), float(model.opt.viscosity),
                                                   disturbance.wind), model, physics_dt, 1, build.stream(seed, "wind"))
            if disturbance.wind.enabled else None)
    qp, qv = st.qp.astype(np.int64), st.qv.astype(np.int64)
    bodies = scene.drone_bodies.astype(np.int64)
    steps = int(round(duration / physics_dt))
    t = np.arange(1, steps + 1) * physics_dt
    pos_r, vel_r, acc_r, jerk_r = test_reference(kind, t - physics_dt, speed, start)
    logs = {k: np.zeros((steps, 3)) for k in ("pos", "ref", "vel", "drag")}
    ctrl_log, delivered_log = np.zeros((steps, 4)), np.zeros((steps, 4))
    tilt = np.zeros(steps)
    sat = 0
    warn0 = sum(int(w.number) for w in data.warning)
    t0 = time.perf_counter()
    with single_blas_thread():
        for k in range(steps):
            pos, vel, rot, om = st.read(data)
            ref = Reference(pos=pos_r[k][None], vel=vel_r[k][None], acc=acc_r[k][None], jerk=jerk_r[k][None],
                            yaw=np.zeros(1))
            f = tracker(pos, vel, rot, om, ref)
            if start_ctrl is not None and k < 50:
                f = start_ctrl[None]
            applied = f if motors is None else motors.deliver(f, k * physics_dt)
            scene.apply_thrusts(data, applied)
            if wind is not None:
                wind.apply(data.qpos, data.qvel, qp, qv, data.xfrc_applied, bodies, scene.thrust_mode == "wrench")
                logs["drag"][k] = wind.force[0]
            delivered_log[k] = applied[0]
            mujoco.mj_step(model, data)
            sat += int(tracker.saturated[0])
            logs["pos"][k] = data.qpos[st.qp[0, :3]]
            logs["vel"][k] = data.qvel[st.qv[0, :3]]
            logs["ref"][k] = pos_r[k]
            ctrl_log[k] = f[0]
            tilt[k] = np.degrees(np.arccos(np.clip(data.xmat[scene.drone_bodies[0]][8], -1, 1)))
    wall = time.perf_counter() - t0
    err = np.linalg.norm(logs["pos"] - logs["ref"], axis=1)
    settle = t > 1.0 if kind != "hover" else t >= 0
    metrics = {"trajectory": kind, "drone": str(drone.path), "speed_m_s": speed, "duration_s": duration,
               "rms_error_m": float(np.sqrt(np.mean(err[settle] ** 2))), "max_error_m": float(err[settle].max()),
               "max_tilt_deg": float(tilt.max()), "saturation_fraction": sat / steps,
               "real_time_factor": duration / wall, "finite": bool(np.isfinite(logs["pos"]).all()),
               "mujoco_warnings": sum(int(w.number) for w in data.warning) - warn0}
    log = {"t": t, "pos": logs["pos"], "vel": logs["vel"], "ref": logs["ref"], "ctrl": ctrl_log, "tilt_deg": tilt}
    if motors is not None:
        log["ctrl_delivered"] = delivered_log
    if wind is not None:
        log["drag"] = logs["drag"]
    return metrics, log


# Compiled here, not by decorators: mutation testing (mutmut) leaves decorated functions alone,
# and runs these as Python under NUMBA_DISABLE_JIT=1 (docs/mutation.md).
_crossed = njit(cache=True)(_crossed)
