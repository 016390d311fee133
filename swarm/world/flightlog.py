"""What the physics loop records every ``log_dt``: the arrays of ``log.npz``, and the metrics of its rows.

Arrays (T = logged steps, N drones, n agents, m the order): ``t`` (T,), ``pos``/``vel``/``ref_pos``/
``ref_vel`` (T, N, 3), ``quat`` (T, N, 4) (w, x, y, z), ``plan_t`` (T,), ``plan_x`` (T, n, m, 3),
``plan_u`` (T, n, 3), ``switching`` (T, n_f, 3), ``ctrl`` (T, N, 4); with wind ``wind`` (T, N, 3),
with the motor model ``ctrl_delivered`` (T, N, 4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..nearby import nearest_distances
from .passages import clearance_in_opening

if TYPE_CHECKING:
    from .loop import SwarmSim

__all__ = ["FlightLog"]


class FlightLog:
    """What the loop records every ``log_dt``: the arrays of log.npz, and from them, once at the
    end (:meth:`arrays`), the tracking error, the least inter-drone distance and wall clearance."""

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
        sim = self.sim
        qpos = sim.data.qpos
        pos = qpos[self._pos]
        ref = sim._reference()  # at the logged time (sim.ref is one physics step old)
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
        """The logged arrays, each stacked once (the rows are released as they go, so the log is
        held twice only one key at a time), and the metrics from them."""
        out = {}
        for rows in (self.rows, self.extra):
            for k in list(rows):
                out[k] = np.array(rows[k])
                rows[k] = []
        self._metrics(out["t"], out["pos"], out["ref_pos"])
        return out

    def _metrics(self, t: np.ndarray, pos: np.ndarray, ref: np.ndarray) -> None:
        """The tracking error from t_start on, the least inter-drone distance and wall clearance
        of the logged rows ``t`` (T,), ``pos`` and ``ref`` (T, N, 3): each row's numbers as a row
        at a time would give them (the squared errors summed row by row, in order)."""
        sim = self.sim
        n = sim.n
        on = t >= sim.sc.t_start
        e = np.linalg.norm(pos[on] - ref[on], axis=2)  # (T', N)
        err_sq = 0.0
        for row in (e**2).sum(axis=1):
            err_sq += float(row)
        self.err_sq, self.cnt = err_sq, n * len(e)
        if len(e):
            self.err_max = float(e.max())
            np.maximum(self.err_drone, e.max(axis=0), out=self.err_drone)
        if n > 1:  # a swarm's drones pair by pair, a large one's from a KD-tree (swarm.nearby)
            self.min_inter = nearest_distances(pos)
        if len(self.walls):
            # (T, W, N): drones within a wall's reach
            near = np.abs(pos[:, None, :, 0] - self._wall_x[None]) < self._reach[None]
            for k, wi, i in zip(*np.nonzero(near)):
                w = self.walls[wi]
                self.min_clear = min(self.min_clear, clearance_in_opening(w, pos[k, i, 1:], sim.drone.radius)[0])
