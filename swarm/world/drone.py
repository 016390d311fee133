"""Quadrotor models: read mass, inertia, actuation and limits from a compiled MJCF.

Two MuJoCo Menagerie conventions are read by one rule, never by names:

- *per rotor* (Skydio X2): four ``motor`` actuators on rotor sites with
  ``gear = (0 0 1 0 0 +-k)``: thrust along the rotor axis plus the reaction torque;
- *thrust and moments* (Bitcraze Crazyflie 2): one site with a thrust motor
  ``gear = (0 0 1 0 0 0)`` and three pure-moment motors ``gear = (0 0 0 a b c)``, any signs.

The rule: actuator j applies, per unit of ctrl, the body-frame wrench column
``W[:, j] = (R_bs g_f, (p_s - c) x R_bs g_f + R_bs g_t) * gain`` (force 3, torque about the
centre of mass c 3), from its site's compiled position p_s and orientation R_bs and its gear
g = (g_f, g_t). The allocation is W's rows (f_z, tau_x, tau_y, tau_z):
``(T, tau_x, tau_y, tau_z) = allocation @ ctrl``. Actuators, sites and bodies are indexed
by id, so unnamed ones work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import SwarmError

__all__ = ["DroneModelError", "DroneModel", "load_drone", "drone_from_model", "subtree_of"]

GRAVITY = 9.81  # m/s^2, as in the tracker
LIFT_MARGIN = 1.2  # the actuators must hold this many times the weight, level
MAX_TILT_COS = 0.99  # a thrust axis within ~8 deg of body z counts as along it


class DroneModelError(SwarmError):
    """A drone MJCF does not fit a quadrotor convention; the message says what is wrong."""


@dataclass(frozen=True)
class DroneModel:
    path: Path
    body: str  # name of the drone's free body ("" when unnamed)
    body_id: int  # its id in the drone's own model
    mass: float  # kg, whole subtree
    inertia: np.ndarray  # (3,) kg m^2, diagonal of inertia_tensor
    inertia_tensor: np.ndarray  # (3, 3) kg m^2, subtree about its centre of mass, body axes
    wrench: np.ndarray  # (6, 4) body-frame force (3) and torque about the COM (3) per unit ctrl
    allocation: np.ndarray  # (4, 4): (T, tau_x, tau_y, tau_z) = allocation @ ctrl; rows 2..5 of wrench
    body_wrench: np.ndarray  # (6, 4) as wrench, torque about the free body's own COM (for xfrc_applied)
    ctrl_min: np.ndarray  # (4,) actuator ctrl lower limits (N for rotors, ctrl units otherwise)
    ctrl_max: np.ndarray  # (4,) upper limits
    hover_ctrl: np.ndarray  # (4,) ctrl that holds the drone level against gravity
    max_thrust: float  # N, the largest collective thrust with zero torques (hover_ctrl scaled up)
    arm_length: float  # m, mean horizontal distance of the actuator sites from the COM
    radius: float  # m, horizontal half-extent of the collision geoms
    actuators: tuple[str, ...]  # labels: the actuator's name, or "actuator <id>" when unnamed
    convention: str  # "per rotor", "thrust and moments" or "mixed"
    bounding_radius: float = 0.0  # m, sphere about the COM holding every collision geom (drone-to-drone distance)


def load_drone(path: str | Path) -> DroneModel:
    path = Path(path)
    if not path.is_file():
        raise DroneModelError(f"{path}: no such drone model")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise DroneModelError(f"{path}: MuJoCo cannot compile it: {' '.join(str(exc).split())}") from None
    return drone_from_model(model, path)


def subtree_of(model: mujoco.MjModel, root: int) -> np.ndarray:
    """(nbody,) bool: the bodies in the subtree of body ``root`` (ids only, no names)."""
    inside = np.zeros(model.nbody, dtype=bool)
    inside[root] = True
    for b in range(root + 1, model.nbody):  # parents always come before their children
        inside[b] = inside[model.body_parentid[b]]
    return inside


def _label(model: mujoco.MjModel, kind: str, i: int) -> str:
    name = getattr(model, kind)(i).name
    return f"{kind} {name!r}" if name else f"{kind} {i}"


def drone_from_model(model: mujoco.MjModel, path: Path) -> DroneModel:
    """Check the model against the conventions above and read the drone out of it."""
    body = _free_body(model, path)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    inside = subtree_of(model, body)
    com = data.subtree_com[body]
    rb = data.xmat[body].reshape(3, 3)
    wrench, lo, hi, labels = _actuator_wrenches(model, data, path, body, inside, com, rb)
    alloc = wrench[2:6].copy()
    _check_rank(alloc, lo, hi, path)
    mass = float(model.body_subtreemass[body])
    hover = np.linalg.solve(alloc, [mass * GRAVITY, 0.0, 0.0, 0.0])
    for s in (1.0, LIFT_MARGIN):
        if np.any(s * hover < lo - 1e-9) or np.any(s * hover > hi + 1e-9):
            raise DroneModelError(
                f"{path}: the actuators cannot lift {mass:.3f} kg with margin: holding {s:.1f} x the weight "
                f"level needs ctrl {np.round(s * hover, 6).tolist()}, outside the ctrlrange "
                f"{np.stack([lo, hi], 1).round(6).tolist()}"
            )
    up = np.where(hover > 1e-12, hi / np.where(hover > 1e-12, hover, 1), np.inf)
    down = np.where(hover < -1e-12, lo / np.where(hover < -1e-12, hover, 1), np.inf)
    max_thrust = float(min(up.min(), down.min()) * mass * GRAVITY)
    # the free body's own COM, where xfrc_applied acts (the subtree's COM for a one-body drone)
    body_wrench = wrench.copy()
    d = rb.T @ (data.xipos[body] - com)
    body_wrench[3:] -= np.cross(d, wrench[:3].T).T  # torque about x_b: tau - (x_b - c) x f
    sites = [int(model.actuator_trnid[a, 0]) for a in range(4)]
    arm = float(np.mean([np.linalg.norm((rb.T @ (data.site_xpos[s] - com))[:2]) for s in sites]))
    radius = bounding = 0.0
    for g in range(model.ngeom):
        if inside[model.geom_bodyid[g]] and (model.geom_contype[g] or model.geom_conaffinity[g]):
            radius = max(radius, float(np.linalg.norm(data.geom_xpos[g][:2] - com[:2]) + model.geom_rbound[g] * 0.75))
            bounding = max(bounding, float(np.linalg.norm(data.geom_xpos[g] - com) + model.geom_rbound[g]))
    tensor = _inertia_tensor(model, data, inside, com, rb)
    return DroneModel(
        path=path,
        body=model.body(body).name,
        body_id=body,
        mass=mass,
        inertia=np.diag(tensor).copy(),
        inertia_tensor=tensor,
        wrench=wrench,
        allocation=alloc,
        body_wrench=body_wrench,
        ctrl_min=lo,
        ctrl_max=hi,
        hover_ctrl=hover,
        max_thrust=max_thrust,
        arm_length=arm,
        radius=radius or arm,
        actuators=labels,
        convention=_convention(wrench),
        bounding_radius=bounding or radius or arm,
    )


def _free_body(model: mujoco.MjModel, path: Path) -> int:
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise DroneModelError(f"{path}: expected exactly one body with a free joint, found {len(free)}")
    body = int(model.jnt_bodyid[free[0]])
    on_sites = sum(model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE for a in range(model.nu))
    if model.nu != 4 or on_sites != 4:
        raise DroneModelError(
            f"{path}: expected four motor actuators on sites (four rotors, or one thrust and "
            f"three moments), found {model.nu} actuators ({on_sites} on sites)"
        )
    return body


def _actuator_wrenches(model, data, path, body, inside, com, rb):
    """Per actuator: body-frame wrench per unit ctrl (6, 4), ctrl limits (4,), (4,), labels."""
    wrench = np.zeros((6, 4))
    lo, hi = np.zeros(4), np.zeros(4)
    labels = []
    for a in range(4):
        name = _label(model, "actuator", a)
        labels.append(model.actuator(a).name or f"actuator {a}")
        gain = float(model.actuator_gainprm[a, 0])
        if (
            model.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE
            or model.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
            or model.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE
            or gain == 0
        ):
            raise DroneModelError(f"{path}: {name} is not a plain motor (force = gear * ctrl)")
        site = int(model.actuator_trnid[a, 0])
        if model.actuator_trnid[a, 1] >= 0:
            raise DroneModelError(f"{path}: {name} has a refsite; expected a motor on a site of the drone")
        if not inside[model.site_bodyid[site]]:
            raise DroneModelError(
                f"{path}: {name} acts on {_label(model, 'site', site)}, which is not on the drone's body"
            )
        gear = model.actuator_gear[a]
        rs = rb.T @ data.site_xmat[site].reshape(3, 3)  # site axes in the body frame
        force = gain * rs @ gear[:3]
        fn = np.linalg.norm(force)
        if fn > 1e-12 and abs(force[2]) < MAX_TILT_COS * fn:
            raise DroneModelError(
                f"{path}: {name} has gear {gear.tolist()} on {_label(model, 'site', site)}: it pushes "
                f"along body ({', '.join(f'{v:.2f}' for v in force / fn)}); expected (0 0 1 0 0 +-k) on a rotor "
                f"site along the body z axis (thrust plus yaw torque), or a pure moment (0 0 0 a b c)"
            )
        pos = rb.T @ (data.site_xpos[site] - com)
        wrench[:3, a] = force
        wrench[3:, a] = np.cross(pos, force) + gain * rs @ gear[3:]
        if not model.actuator_ctrllimited[a]:
            raise DroneModelError(f"{path}: {name} needs a finite ctrlrange (its limits)")
        lo[a], hi[a] = model.actuator_ctrlrange[a]
        if model.actuator_forcelimited[a]:  # force = gain * ctrl is clipped to forcerange
            flo, fhi = sorted(model.actuator_forcerange[a] / gain)
            lo[a], hi[a] = max(lo[a], flo), min(hi[a], fhi)
        if not (np.isfinite(lo[a]) and np.isfinite(hi[a]) and hi[a] > lo[a]):
            raise DroneModelError(f"{path}: {name} needs a finite, non-empty ctrlrange (its limits)")
    return wrench, lo, hi, tuple(labels)


def _check_rank(alloc: np.ndarray, lo: np.ndarray, hi: np.ndarray, path: Path) -> None:
    """Refuse an allocation that cannot produce thrust, roll, pitch and yaw independently.

    Judged on the wrench at full ctrl, each row scaled to its largest entry, so that tiny
    gears with large ctrl ranges (Menagerie's Crazyflie: gear 1, ctrl 1e-5) are not mistaken
    for missing axes."""
    full = alloc * np.maximum(np.abs(lo), np.abs(hi))[None, :]
    scale = np.abs(full).max(axis=1, keepdims=True)
    rank = np.linalg.matrix_rank(full / np.where(scale > 0, scale, 1.0), tol=1e-6)
    if rank < 4:
        raise DroneModelError(
            f"{path}: the actuators cannot produce independent thrust, roll, pitch and yaw "
            f"torques (rank {rank} < 4); check rotor positions and the signs of the yaw gears"
        )


def _inertia_tensor(model, data, inside, com, rb) -> np.ndarray:
    """Inertia (3, 3) of the drone's bodies about their common centre of mass, in body axes."""
    tensor = np.zeros((3, 3))
    for b in np.flatnonzero(inside):
        ri = rb.T @ data.ximat[b].reshape(3, 3)  # principal axes of body b in the drone's frame
        d = rb.T @ (data.xipos[b] - com)
        tensor += ri @ np.diag(model.body_inertia[b]) @ ri.T + model.body_mass[b] * (d @ d * np.eye(3) - np.outer(d, d))
    return tensor


def _convention(wrench: np.ndarray) -> str:
    thrusts = np.abs(wrench[2]) > 1e-12
    if thrusts.all():
        return "per rotor"
    if thrusts.sum() == 1 and np.abs(wrench[:3, ~thrusts]).max() <= 1e-12:
        return "thrust and moments"
    return "mixed"
