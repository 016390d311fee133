"""What the physics loop records every ``log_dt``: the arrays of ``log.npz`` and the running metrics.

Arrays (T = logged steps, N drones, n agents, m the order): ``t`` (T,), ``pos``/``vel``/``ref_pos``/
``ref_vel`` (T, N, 3), ``quat`` (T, N, 4) (w, x, y, z), ``plan_t`` (T,), ``plan_x`` (T, n, m, 3),
``plan_u`` (T, n, 3), ``switching`` (T, n_f, 3), ``ctrl`` (T, N, 4); with wind ``wind`` (T, N, 3),
with the motor model ``ctrl_delivered`` (T, N, 4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..nearby import nearest_distance
from .passages import clearance_in_opening

if TYPE_CHECKING:
    from .loop import SwarmSim

__all__ = ["FlightLog"]


class FlightLog:
    """What the loop records every ``log_dt``: the arrays of log.npz and the running metrics."""

    KEYS = ("t", "pos", "vel", "quat", "ref_pos", "ref_vel", "plan_t", "plan_x", "plan_u", "switching", "ctrl")

    def __init__(self, sim: SwarmSim, walls):
        self.sim, self.walls = sim, walls
        st = sim.state
        self._pos, self._quat, self._vel = st.qp[:, :3].copy(), st.qp[:, 3:].copy(), st.qv[:, :3].copy()
        self._wall_x = np.array([w.x for w in walls], dtype=float)[:, None]
        self._reach = np.array([w.thickness / 2 + sim.drone.radius for w in walls], dtype=float)[:, None]
        self.rows: dict[str, list[Any]] = {k: [] for k in self.KEYS}  # per key its rows: floats or arrays
        self.extra: dict[str, list[np.ndarray]] = {k: [] for k in self._extra_keys()}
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
            self.err_sq += float((e**2).sum())
            self.cnt += n
            self.err_max = max(self.err_max, float(e.max()))
            np.maximum(self.err_drone, e, out=self.err_drone)
        if n > 1:  # a swarm's drones pair by pair, a large one's from a KD-tree (swarm.nearby)
            self.min_inter = nearest_distance(pos, self.min_inter)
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
        r["switching"].append(w_after.copy())  # c2 sigma (nf, 3); a copy: a view would keep its chunk
        r["ctrl"].append(sim.ctrl.copy())
        dist = sim.disturbance
        if dist.wind is not None:
            self.extra["wind"].append(dist.wind.w.copy())
        if dist.motors is not None:
            self.extra["ctrl_delivered"].append(dist.motors.out.copy())

    def arrays(self) -> dict:
        """The logged arrays, each stacked once; the rows are released as they go, so the log is
        held twice only one key at a time."""
        out = {}
        for rows in (self.rows, self.extra):
            for k in list(rows):
                out[k] = np.array(rows[k])
                rows[k] = []
        return out
