"""The physics loop: the planner's agents give each drone its reference, trackers fly them.

This module is glue and owns the clock: it is handed the planner, the scene and the drone model
(``swarm.build.make_sim`` builds them from a scenario) and wires them. Rates: the planner steps
every ``planner_dt``, the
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
  noise (:mod:`swarm.world.references`). The position (and at m = 2 the velocity) stays the agent's own, so the drones fly
  exactly where the planner's agents are.

Paper coordinates map to the world by ``world = length_scale * paper + (0, 0, altitude)``.

Speed: the planner never reads the drones, so it runs ahead of the physics
(:mod:`swarm.world.feed`, 64 planner steps at a time during :func:`simulate`, in a second process
on a second core: :mod:`swarm.world.planproc`) and hands over each interval's references for
every physics step at once. A physics step is then one compiled call (state,
tracker, ``data.ctrl``: ``Tracker.on_data``), ``mj_step`` and a compiled check for wall-plane
crossings; the products of the reference propagation stay numpy's own, so the logs are the
same numbers as a step-by-step loop's.

MuJoCo's warnings (an unstable simulation) are recorded, not printed and not logged to a file in
the working folder (:mod:`swarm.world.mjwarnings`): ``Flight.mujoco_warnings`` is their one line.

Disturbances (``[disturbance]``, :mod:`swarm.world.disturbance`) act between the tracker and
MuJoCo: the motor model on the ctrl, the wind's drag in ``xfrc_applied``; communication faults
live in the planner (:mod:`swarm.planning.comm`). Each is off unless the scenario turns it on,
and then the loop is the one above.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ..compiled import compiled
from ..planning.maneuver import smoothstep
from ..planning.planner import Planner
from ..planning.targets import desired_positions
from ..progress import progress_bar
from ..threads import single_blas_thread
from . import mjwarnings, warmup
from .disturbance import Disturbances
from .drone import DroneModel
from .feed import Feed, Interval, PlanFeed
from .flightlog import FlightLog
from .metrics import flight_metrics
from .passages import clearance_in_opening, passage_verdicts
from .planproc import ProcessFeed, use_process
from .records import FlightMetrics
from .references import DERIVATIVE_BANDWIDTH, InputDerivatives, taylor_matrices
from .scene import Scene
from .state import DroneState
from .tracker import Reference, Tracker, track_from_data

if TYPE_CHECKING:
    from ..scenario import Scenario

__all__ = ["SwarmSim", "simulate", "compile_ahead", "Flight", "Observer", "PLAN_AHEAD"]

mjwarnings.install()  # before any model steps: MuJoCo's warnings never reach the terminal or a file

PLAN_AHEAD = 64  # planner steps computed at once when the planner may run ahead (simulate)

Observer = Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]


@dataclass(frozen=True)
class Flight:
    """What :func:`simulate` returns: the metrics, the log's arrays (:mod:`swarm.world.flightlog`)
    and MuJoCo's warnings during the run as one line (None: none)."""

    metrics: FlightMetrics
    log: dict = field(default_factory=dict, repr=False)
    mujoco_warnings: str | None = None


class SwarmSim:
    """Planner + trackers + MuJoCo (+ disturbances) for one scenario. ``step()`` advances one physics step.

    The planner's intervals come from a :class:`swarm.world.feed.PlanFeed`: one at a time by
    default, so ``planner`` is exactly as far as the physics; :meth:`plan_ahead` (which
    :func:`simulate` calls) lets it run ahead, the same numbers. ``plan`` is the current planner
    interval, ``plan.after`` what the planner's accessors returned after its step (the log reads it).
    ``sc``: the scenario (its rates, clock, take-off, disturbances and thresholds); ``start`` (N, 3):
    the drones' positions in ``scene`` at the start; ``wind_rng``: the wind's random stream.
    """

    def __init__(
        self,
        sc: Scenario,
        drone: DroneModel,
        planner: Planner,
        scene: Scene,
        start: np.ndarray,
        wind_rng: np.random.Generator,
    ):
        self.sc = sc
        self.drone = drone
        self.planner = planner
        self.m = sc.agent.m
        pos0 = np.asarray(start, dtype=float)
        self.scene = scene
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
        self.t = sc.t_start - self.takeoff  # paper time
        self._t0, self._dt, self._t_plan = sc.t_start - self.takeoff, sc.rates.physics_dt, sc.t_start - 1e-9
        self.step_count = 0
        self._yaw = np.zeros(self.n)
        # m < 3: p^(m+1..3) from a tracking differentiator on u, started at the first planner step
        self._du = (
            InputDerivatives(5 - self.m, DERIVATIVE_BANDWIDTH, sc.rates.physics_dt, 3 * self.n) if self.m < 3 else None
        )
        self._du_on = False
        self.disturbance = Disturbances(
            sc.disturbance, self.scene, self.data, self.drone, self.ctrl, sc.rates.physics_dt, wind_rng
        )
        acts = (
            self.scene.actuators
            if self.scene.thrust_mode == "actuators" and not self.disturbance.motors
            else np.zeros((0, 4), dtype=int)
        )  # else the ctrl goes through apply_thrusts or the motor model
        # the ctrl goes to MuJoCo in Python: apply_thrusts in wrench mode (motors off; they write it themselves)
        self._apply_thrusts = len(acts) == 0 and not self.disturbance.motors
        self._disturbed = self.disturbance.on
        self._plain = self.takeoff == 0 and self._du is None  # references straight from the interval
        self._track = self.tracker.on_data(
            self.data.qpos,
            self.data.qvel,
            self.data.xmat,
            self.state.qp,
            self.state.qv,
            self.state.bodies,
            self.data.ctrl,
            acts,
        )
        self.feed: Feed = self._feed(0)
        self.plan: Interval = self.feed.initial
        self.contacts: list[tuple[float, int, str, str]] = []  # (t, drone, wall, wall geom): first touch of each pair
        self._contact_seen: set = set()
        self.drone_contacts: list[tuple[float, int, int]] = []
        self._stack, self._ref_yaw = self._reference_stack()

    def _feed(self, ahead: int) -> PlanFeed:
        sc = self.sc
        return PlanFeed(
            self.planner,
            taylor_matrices(self.m, sc.rates.physics_dt, self.k_plan + 1, sc.length_scale),
            sc.altitude,
            ahead=ahead,
            count=self._planner_steps(),
        )

    def plan_ahead(self, ahead: int = PLAN_AHEAD, process: bool | None = None) -> None:
        """Let the planner run ``ahead`` steps ahead of the physics (before the first step only;
        the same numbers). ``planner`` then no longer shows the physics' time. ``process``: step
        it in a second process (:mod:`swarm.world.planproc`; None: where that pays, on a machine
        with a second core); :meth:`close` ends that process."""
        if self.step_count == 0 and isinstance(self.feed, PlanFeed):  # another source's references stay
            feed = self._feed(ahead)
            self.feed = feed
            if process or (process is None and use_process(feed)):
                self.feed = ProcessFeed(feed)
                # while the planner's process compiles its kernels (a fresh install), this one
                # compiles the tracker's (or loads what warmup compiled), instead of waiting for
                # the first interval to start
                warmup.wait()
                self._track.prepare(self._stack, self._ref_yaw)  # type: ignore[attr-defined]
            self.plan = self.feed.initial

    def close(self) -> None:
        """End the planner's process, if :meth:`plan_ahead` started one."""
        if isinstance(self.feed, ProcessFeed):
            self.feed.close()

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
            return np.stack(
                [
                    self.ground + dz * s(tau),
                    dz * s.deriv(1)(tau) / self.takeoff,
                    dz * s.deriv(2)(tau) / self.takeoff**2,
                    dz * s.deriv(3)(tau) / self.takeoff**3,
                ]
            ), np.zeros(self.n)
        # derivatives 0..3 of the agent's position at plan_t + tau, exact for the integrator chain:
        # p^(j)(t + tau) = sum_k p^(k)(t) tau^(k-j) / (k-j)!  under the held input p^(m) = u
        out = self.plan.refs[int(round((self.t - self.plan.t) / self._dt))]
        if self._du is not None and self._du_on:  # m < 3: rows m+1..3 were zero
            out[m + 1 :] = sc.length_scale * self._du.zeta[1 : 4 - m].reshape(3 - m, self.n, 3)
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
        if self._du_on and self._du is not None:  # the input held on [t - dt, t)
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


def compile_ahead() -> None:
    """On a fresh install, compile the tracker's kernel and the crossing check in a second
    process while the run sets itself up (:mod:`swarm.world.warmup`); nothing where numba's
    cache holds them. :func:`simulate` waits for it before the first step."""
    f, i8, no = np.zeros, np.int64, np.zeros(1, dtype=np.bool_)
    qpos, track_args = f(7), (f(6), f((1, 9)), f(4), f((4, 1, 3)), f(1), f((1, 14), i8), f(44), f((1, 4)), no, True)
    warmup.start(  # the types of the loop's calls: qpos, qvel, xmat, ctrl, ref (4, N, 3), yaw, idx, prm, ...
        [
            (track_from_data, (qpos, *track_args)),
            (_crossed, (qpos, f(1, i8), f(1), f(1), f((1, 1), np.bool_), no, f(1, i8))),
        ]
    )


def simulate(
    sim: SwarmSim,
    log_dt: float | None = None,
    progress: bool = False,
    timeout: float | None = None,
    observer: Observer | None = None,
    planner_process: bool | None = None,
) -> Flight:
    """Run the whole scenario; collect logs, contacts, passages and metrics.

    ``log_dt``: s between the log's rows; the scenario's ``rates.log_dt`` unless given.
    The planner runs ``PLAN_AHEAD`` steps ahead (:meth:`SwarmSim.plan_ahead`; the same numbers),
    in a second process where the machine has a core for it (:mod:`swarm.world.planproc`;
    ``planner_process`` True or False decides instead).
    ``timeout``: s of wall time after which the run stops with ``TimeoutError``. ``observer``:
    called at every logged step with (t s, pos (N, 3), quat (N, 4) w x y z, references (N, 3)),
    e.g. a live view; it sees copies and cannot change the flight."""
    log_dt = sim.sc.rates.log_dt if log_dt is None else log_dt
    mjwarnings.reset()
    with single_blas_thread():  # before a planner process forks: it keeps the one thread
        try:
            sim.plan_ahead(process=planner_process)
            warmup.wait()  # the kernels compiled beside the set-up, if any: in numba's cache now
            return _simulate(sim, log_dt, progress, timeout, observer)
        finally:
            sim.close()


def _simulate(sim: SwarmSim, log_dt: float, progress: bool, timeout: float | None, observer: Observer | None) -> Flight:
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
    crossings: dict[str, list[float | None]] = {w.name: [None] * n for w in walls}  # s, or never
    inside: dict[str, list[tuple[float, str | None] | None]] = {w.name: [None] * n for w in walls}  # (m, opening)
    log = FlightLog(sim, walls)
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
            if observer is not None:
                r = log.rows
                observer(sim.t, r["pos"][-1].copy(), r["quat"][-1].copy(), r["ref_pos"][-1].copy())
            if progress:
                progress_bar((k + 1) / steps, t0, sc.name)
            if timeout is not None and time.perf_counter() - t0 > timeout:
                raise TimeoutError(
                    f"{sc.name}: the run exceeded its {timeout:g} s wall-time limit "
                    f"(at t = {sim.t:.2f} s of {sc.t_start + sc.duration:g} s)"
                )
    wall = time.perf_counter() - t0
    arrays = log.arrays()
    ts = arrays["t"]
    star = desired_positions(sc.formation, sc.schedule, np.clip(ts, sc.t_start, None), 0)[0]
    arrays["ref_star"] = sc.length_scale * star + [0, 0, sc.altitude]
    passages = passage_verdicts(
        walls, crossings, {w.name: [None if v is None else v[1] for v in inside[w.name]] for w in walls}, n
    )
    return Flight(
        metrics=flight_metrics(sim, log, arrays, passages, sat_steps, steps, total, wall),
        log=arrays,
        mujoco_warnings=mjwarnings.line(sim.data),
    )


_crossed = compiled(_crossed)
