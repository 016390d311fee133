"""One drone on a test reference (``swarm track``): the tracker and the drone model alone.

The rig flies a hover, a step or a figure eight (:func:`swarm.world.tracker.test_reference`)
in an empty world, with the scenario's disturbances if given, and measures the tracking.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from ..seeds import stream
from ..threads import single_blas_thread
from . import mjwarnings
from .disturbance import Disturbance, Motors, WindField, drag_model
from .drone import load_drone
from .scene import build_scene
from .state import DroneState
from .tracker import Reference, Tracker, TrackerGains, test_reference

__all__ = ["fly_single"]


def fly_single(
    drone_path,
    kind: str,
    speed: float,
    duration: float,
    physics_dt: float = 0.002,
    gains: TrackerGains | None = None,
    start_ctrl: np.ndarray | None = None,
    thrust_mode: str = "actuators",
    disturbance: Disturbance | None = None,
    seed: int = 0,
) -> tuple[dict, dict]:
    """Fly one drone on a test reference; returns (metrics, log).

    ``disturbance``: wind and motors as in a scenario (motor faults name drone 0; time is the
    reference's, from 0); the log then also holds ``ctrl_delivered`` (what the motors applied)
    and ``drag`` (the wind's force, N)."""
    gains = TrackerGains() if gains is None else gains
    disturbance = Disturbance() if disturbance is None else disturbance
    drone = load_drone(drone_path)
    start = np.array([0.0, 0.0, 2.0])
    scene = build_scene(None, drone.path, start[None], physics_dt, thrust_mode=thrust_mode)
    model, data = scene.model, mujoco.MjData(scene.model)
    tracker = Tracker(drone, 1, gains)
    st = DroneState(scene)
    mujoco.mj_forward(model, data)
    motors, wind = _disturbances(disturbance, drone, model, physics_dt, seed)
    steps = int(round(duration / physics_dt))
    t = np.arange(1, steps + 1) * physics_dt
    refs = test_reference(kind, t - physics_dt, speed, start)
    mjwarnings.reset()  # MuJoCo's warnings are counted here, not printed or logged to a file
    warn0 = sum(int(w.number) for w in data.warning)
    t0 = time.perf_counter()
    logs, sat = _fly(scene, data, st, tracker, refs, physics_dt, start_ctrl, motors, wind)
    wall = time.perf_counter() - t0
    err = np.linalg.norm(logs["pos"] - logs["ref"], axis=1)
    settle = t > 1.0 if kind != "hover" else t >= 0
    metrics = {
        "trajectory": kind,
        "drone": str(drone.path),
        "speed_m_s": speed,
        "duration_s": duration,
        "rms_error_m": float(np.sqrt(np.mean(err[settle] ** 2))),
        "max_error_m": float(err[settle].max()),
        "max_tilt_deg": float(logs["tilt"].max()),
        "saturation_fraction": sat / steps,
        "real_time_factor": duration / wall,
        "finite": bool(np.isfinite(logs["pos"]).all()),
        "mujoco_warnings": sum(int(w.number) for w in data.warning) - warn0,
    }
    log = {
        "t": t,
        "pos": logs["pos"],
        "vel": logs["vel"],
        "ref": logs["ref"],
        "ctrl": logs["ctrl"],
        "tilt_deg": logs["tilt"],
    }
    if motors is not None:
        log["ctrl_delivered"] = logs["delivered"]
    if wind is not None:
        log["drag"] = logs["drag"]
    return metrics, log


def _disturbances(
    disturbance: Disturbance, drone, model: mujoco.MjModel, physics_dt: float, seed: int
) -> tuple[Motors | None, WindField | None]:
    """The motor model (only with a motor lag or faults) and the wind field (only when the wind
    is on, its gusts from the seed's ``wind`` stream) of the one drone; None where there is none."""
    motors = (
        Motors(disturbance, 1, drone.hover_ctrl, physics_dt)
        if disturbance.motor_tau > 0 or disturbance.motor_faults
        else None
    )
    wind = (
        WindField(
            disturbance.wind,
            drag_model(drone, float(model.opt.density), float(model.opt.viscosity), disturbance.wind),
            model,
            physics_dt,
            1,
            stream(seed, "wind"),
        )
        if disturbance.wind.enabled
        else None
    )
    return motors, wind


def _fly(
    scene,
    data,
    st: DroneState,
    tracker: Tracker,
    refs,
    physics_dt: float,
    start_ctrl: np.ndarray | None,
    motors: Motors | None,
    wind: WindField | None,
) -> tuple[dict[str, np.ndarray], int]:
    """Step the drone through the reference ``refs`` (pos, vel, acc, jerk, each (steps, 3)), one
    physics step of ``physics_dt`` s per sample; the first 50 steps apply ``start_ctrl`` (4,) instead of the tracker's
    thrusts when it is given. Returns the log arrays by name (``pos``, ``vel``, ``ref``, ``drag``
    (steps, 3) in m, m/s and N; ``ctrl``, ``delivered`` (steps, 4); ``tilt`` (steps,) in degrees)
    and the number of steps the tracker saturated."""
    model = scene.model
    pos_r, vel_r, acc_r, jerk_r = refs
    steps = len(pos_r)
    logs: dict[str, np.ndarray] = {k: np.zeros((steps, 3)) for k in ("pos", "ref", "vel", "drag")}
    logs.update(ctrl=np.zeros((steps, 4)), delivered=np.zeros((steps, 4)), tilt=np.zeros(steps))
    qp, qv = st.qp.astype(np.int64), st.qv.astype(np.int64)
    bodies = scene.drone_bodies.astype(np.int64)
    sat = 0
    with single_blas_thread():
        for k in range(steps):
            pos, vel, rot, om = st.read(data)
            ref = Reference(
                pos=pos_r[k][None], vel=vel_r[k][None], acc=acc_r[k][None], jerk=jerk_r[k][None], yaw=np.zeros(1)
            )
            f = tracker(pos, vel, rot, om, ref)
            if start_ctrl is not None and k < 50:
                f = start_ctrl[None]
            applied = f if motors is None else motors.deliver(f, k * physics_dt)
            scene.apply_thrusts(data, applied)
            if wind is not None:
                wind.apply(data.qpos, data.qvel, qp, qv, data.xfrc_applied, bodies, scene.thrust_mode == "wrench")
                logs["drag"][k] = wind.force[0]
            logs["delivered"][k] = applied[0]
            mujoco.mj_step(model, data)
            sat += int(tracker.saturated[0])
            logs["pos"][k] = data.qpos[st.qp[0, :3]]
            logs["vel"][k] = data.qvel[st.qv[0, :3]]
            logs["ref"][k] = pos_r[k]
            logs["ctrl"][k] = f[0]
            logs["tilt"][k] = np.degrees(np.arccos(np.clip(data.xmat[scene.drone_bodies[0]][8], -1, 1)))
    return logs, sat
