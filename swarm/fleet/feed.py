"""Exported polynomials as the physics loop's references: the round trip of an export.

:class:`PolynomialFeed` has the interface of ``swarm.world.feed.PlanFeed`` (``initial`` and
``next()``, one :class:`swarm.world.feed.Interval` per planner step) and gives each drone its
exported polynomial's p, p', p'', p''' at every physics step, instead of the planner's agent. The
interval's agent state ``x`` (n, m, 3) and input ``u`` are the polynomial's derivatives 0..m-1 and
m in paper units (world = length_scale * paper + altitude e_z), and ``after`` holds them one
planner step on, with a zero switching term, so the log has the shapes of a planner run. Before
its start and after its end a trajectory holds its first and last point at rest.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import UsageError
from ..world.feed import Interval
from .crazyswarm import read_crazyswarm
from .lab import CRAZYFLIE, DroneClass
from .polynomials import Trajectory

__all__ = ["PolynomialFeed", "START_TOL"]

START_TOL = 0.01  # m: a trajectory's first point and its drone's start in the scenario
DURATION_TOL = 0.05  # s: a trajectory's length and the scenario's duration


class PolynomialFeed:
    """The loop's references from exported trajectories.

    ``PolynomialFeed(sc, references)``: ``sc`` the scenario to fly (its drones, rates, clock,
    length scale and altitude); ``references`` a folder ``swarm.fleet.export_crazyswarm`` wrote
    (read and checked by :func:`swarm.fleet.read_crazyswarm`) or its result, ``{"cf1":
    Trajectory, ...}``. Trajectory time 0 is ``sc.t_start``. Raises ``UsageError`` (one line) when
    the trajectories do not fit the scenario: another number of drones, a first point away from its
    drone's start, another duration."""

    def __init__(self, sc, references: str | os.PathLike | dict[str, Trajectory], fleet: DroneClass = CRAZYFLIE):
        label = str(references) if not isinstance(references, dict) else "the trajectories"
        trajs = read_crazyswarm(references, fleet) if not isinstance(references, dict) else references
        n = sc.formation.nominal.shape[0]
        if len(trajs) != n:
            raise UsageError(f"{label}: {len(trajs)} trajectories for the {n} drones of {sc.name!r}")
        self.sc, self.n, self.m = sc, n, sc.agent.m
        self.dt = sc.rates.physics_dt
        self.k_plan = int(round(sc.rates.planner_dt / sc.rates.physics_dt))
        self.J = self.k_plan + 1
        self.nf = n - len(sc.formation.leaders)
        steps = int(round(sc.duration / self.dt)) + 2 * self.J
        tau = np.arange(steps) * self.dt
        orders = max(3, self.m)
        self._d = np.zeros((orders + 1, steps, n, 3))  # derivatives 0..orders at t_start + tau
        for i, tr in enumerate(trajs.values()):
            self._d[:, :, i] = tr.evaluate(tau, orders)[..., :3]
        self._check(trajs, label)
        self._k = 0
        self.initial = self._interval(0)

    def _check(self, trajs: dict[str, Trajectory], label: str) -> None:
        from ..planning.targets import desired_positions

        sc = self.sc
        start = sc.length_scale * desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), 0)[0, 0] + [
            0.0,
            0.0,
            sc.altitude,
        ]
        for i, (name, tr) in enumerate(trajs.items()):
            off = float(np.linalg.norm(self._d[0, 0, i] - start[i]))
            if off > START_TOL:
                raise UsageError(
                    f"{label}: {name} starts {off:.3f} m from drone {i}'s start in {sc.name!r} "
                    f"({', '.join(f'{v:.2f}' for v in start[i])}): exported from another scenario?"
                )
            if abs(tr.duration - sc.duration) > DURATION_TOL:
                raise UsageError(
                    f"{label}: {name} lasts {tr.duration:.2f} s, {sc.name!r} {sc.duration:.2f} s: "
                    "exported from another scenario?"
                )

    def _state(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Paper-unit agent states (n, m, 3) and inputs (n, 3) at physics step j from the start."""
        sc = self.sc
        j = min(j, self._d.shape[1] - 1)
        d = self._d[: self.m + 1, j].copy()
        d[0, :, 2] -= sc.altitude
        d /= sc.length_scale
        return d[: self.m].transpose(1, 0, 2), d[self.m]

    def _interval(self, k: int) -> Interval:
        base = k * self.k_plan
        idx = np.minimum(base + np.arange(self.J), self._d.shape[1] - 1)
        refs = self._d[:4, idx].transpose(1, 0, 2, 3).copy()  # (J, 4, n, 3)
        x, u = self._state(base)
        xa, ua = self._state(base + self.k_plan)
        t = self.sc.t_start + base * self.dt
        return Interval(t=t, refs=refs, x=x, u=u, after=(t + self.k_plan * self.dt, xa, ua, np.zeros((self.nf, 3))))

    def next(self) -> Interval:
        """The next planner step's interval (the first is at the scenario's t_start)."""
        out = self._interval(self._k)
        self._k += 1
        return out
