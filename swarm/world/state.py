"""Where the drones' states sit in MuJoCo's arrays (free joints, bodies), read once per tracker step."""

from __future__ import annotations

import numpy as np

from .scene import Scene

__all__ = ["DroneState"]


class DroneState:
    """Index views of the drones' states in MjData: ``qp`` (N, 7) into qpos (position, quaternion
    w x y z), ``qv`` (N, 6) into qvel (linear, angular velocity), ``bodies`` (N,)."""

    def __init__(self, scene: Scene):
        self.qp = scene.drone_qpos[:, None] + np.arange(7)[None, :]
        self.qv = scene.drone_qvel[:, None] + np.arange(6)[None, :]
        self.bodies = scene.drone_bodies

    def read(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(pos (N, 3), vel (N, 3), rotation matrices (N, 3, 3), angular velocity (N, 3))."""
        qpos = data.qpos[self.qp]
        qvel = data.qvel[self.qv]
        rot = data.xmat[self.bodies].reshape(-1, 3, 3)
        return qpos[:, :3], qvel[:, :3], rot, qvel[:, 3:]
