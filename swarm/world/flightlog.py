"""What the physics loop records every ``log_dt``: the arrays of ``log.npz`` and the running metrics.

Arrays (T = logged steps, N drones, n agents, m the order): ``t`` (T,), ``pos``/``vel``/``ref_pos``/
``ref_vel`` (T, N, 3), ``quat`` (T, N, 4) (w, x, y, z), ``plan_t`` (T,), ``plan_x`` (T, n, m, 3),
``plan_u`` (T, n, 3), ``switching`` (T, n_f, 3), ``ctrl`` (T, N, 4); with wind ``wind`` (T, N, 3),
with the motor model ``ctrl_delivered`` (T, N, 4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from .passages import clearance_in_opening

if TYPE_CHECKING:
    from .loop import SwarmSim

__all__ = ["FlightLog", "nearest_distance"]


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
        if n > 1:  # each drone's nearest other drone from a KD-tree: O(N log N), never all pairs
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


def nearest_distance(pos: np.ndarray, below: float = np.inf) -> float:
    """min(below, the least distance (m) between two of the points ``pos`` (N, 3)), N >= 2, from a
    KD-tree, never all pairs: each point's nearest other point (``query``, k = 2), or, given a
    finite ``below`` (the running minimum), only the pairs closer than it (``query_pairs``:
    usually none: half the full query's cost at 1,000 drones, and below pdist's at 7)."""
    tree = cKDTree(pos, balanced_tree=False, compact_nodes=False)  # cheaper to build, as quick to query
    if not np.isfinite(below):
        d, _ = tree.query(pos, k=2)
        return float(d[:, 1].min())
    pairs = tree.query_pairs(below, output_type="ndarray")
    if not len(pairs):
        return float(below)
    return float(min(below, np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1).min()))
