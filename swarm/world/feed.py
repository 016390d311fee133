"""The planner's intervals for the physics loop, computed ahead of the physics.

The planner is a trajectory generator: the drones never feed back into it, so its run is known
before the physics uses it. :class:`PlanFeed` steps it and hands the loop one :class:`Interval`
per planner step: the agents' references at every physics step of the interval, the held input,
and what the planner's accessors return after the step (for the log). ``ahead=0`` computes each
interval when it is asked for, so ``feed.planner`` is exactly as far as the physics (the
renderer reads it); ``ahead=K`` computes K at a time, their references in one stacked product.
Both give the same numbers: the same planner calls in the same order, numpy's products.

(A background thread for the planner was tried: MuJoCo releases the GIL in ``mj_step``, but the
physics then waits for the GIL after every step, and ``paper`` flew at 23x real time instead of
45x, on an idle core too. A second process has no GIL to share: :mod:`swarm.world.planproc`.)

References: p^(i)(t_k + j dt) = sum_k p^(k)(t_k) (j dt)^(k-i) / (k-i)! for the chain under the held
input u (see ``swarm.world.loop``), as the product ``taylor (J*4, m+1) @ chain (m+1, 3n)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..planning.planner import Planner

__all__ = ["Interval", "Chunk", "Feed", "PlanFeed"]


@dataclass(frozen=True)
class Interval:
    """One planner step [t, t + planner_dt).

    ``refs`` (J, 4, n, 3): the agents' p, p', p'', p''' (world frame, the altitude added) at
    t + j physics_dt, j = 0..J-1; ``x`` (n, m, 3) the agents' states at t; ``u`` (n, 3) the held
    input; ``after``: the planner's ``(t, states(), inputs(), switching_input())`` once it has
    taken the step."""

    t: float
    refs: np.ndarray
    x: np.ndarray
    u: np.ndarray
    after: tuple


class Feed(Protocol):
    """Where the loop takes its references from: ``initial``, then ``next()`` once per planner step
    (:class:`PlanFeed`, or ``swarm.fleet.PolynomialFeed`` for exported trajectories)."""

    initial: Interval

    def next(self) -> Interval:
        """The next planner step's interval."""
        ...


@dataclass(frozen=True)
class Chunk:
    """k consecutive planner steps' intervals, stacked: ``t`` (k,), ``refs`` (k, J, 4, n, 3),
    ``x`` (k, n, m, 3), ``u`` (k, n, 3), and what the accessors returned after each step:
    ``after_t`` (k,), ``after_x`` (k, n, m, 3), ``after_u`` (k, n, 3), ``after_sigma`` (k, nf, 3)."""

    t: np.ndarray
    refs: np.ndarray
    x: np.ndarray
    u: np.ndarray
    after_t: np.ndarray
    after_x: np.ndarray
    after_u: np.ndarray
    after_sigma: np.ndarray

    def intervals(self) -> list[Interval]:
        """The k intervals (views of these arrays), in order."""
        return [
            Interval(
                t=float(self.t[i]),
                refs=self.refs[i],
                x=self.x[i],
                u=self.u[i],
                after=(float(self.after_t[i]), self.after_x[i], self.after_u[i], self.after_sigma[i]),
            )
            for i in range(len(self.t))
        ]


class PlanFeed:
    """Intervals of ``planner`` in order, ``ahead`` at a time (module docstring); ``count``: how
    many the run takes (none is computed beyond it unless asked for).

    ``taylor`` (J, 4, m+1): the propagation matrices times the length scale (rows > m zero);
    ``altitude``: m, added to the z of p."""

    def __init__(self, planner: Planner, taylor: np.ndarray, altitude: float, ahead: int = 0, count: int = 0):
        self.planner, self.altitude = planner, altitude
        self.taylor = np.ascontiguousarray(taylor.reshape(-1, taylor.shape[-1]))
        self.J = taylor.shape[0]
        self.ahead = max(1, ahead)
        self._x = planner.states()
        pl = planner
        x, u = self._x[None], pl.inputs()[None]
        self.initial = self._stack(
            np.array([pl.t]), x, u, np.array([pl.t]), x, u, pl.switching_input()[None]
        ).intervals()[0]
        self._chunk: list[Interval] = []
        self.count = count
        self._left = count  # intervals the run still takes

    def _stack(self, t, x, u, after_t, after_x, after_u, after_sigma) -> Chunk:
        """The chunk of these states (k, n, m, 3) and inputs (k, n, 3): their references in one product."""
        k, n, m, _ = x.shape
        chain = np.empty((k, m + 1, n, 3))  # rows p, p', ..., p^(m-1), u of every agent
        chain[:, :m] = x.transpose(0, 2, 1, 3)
        chain[:, m] = u
        refs = (self.taylor @ chain.reshape(k, m + 1, 3 * n)).reshape(k, self.J, 4, n, 3)
        refs[:, :, 0, :, 2] += self.altitude
        return Chunk(t, refs, x, u, after_t, after_x, after_u, after_sigma)

    def chunk(self) -> Chunk:
        """The planner's next steps: ``ahead`` of them, fewer at the run's end (``count``), one
        at a time where ``count`` is 0."""
        k = min(self.ahead, self._left) if self._left > 0 else 1
        pl = self.planner
        ts, xs, us, afters_t, afters_x, sigmas = [], [], [], [], [], []
        for _ in range(k):
            ts.append(pl.t)
            xs.append(self._x)
            pl.step()
            self._x = pl.states()
            us.append(pl.inputs())
            afters_t.append(pl.t)
            afters_x.append(self._x)
            sigmas.append(pl.switching_input())
        self._left -= k
        u = np.array(us)
        return self._stack(np.array(ts), np.array(xs), u, np.array(afters_t), np.array(afters_x), u, np.array(sigmas))

    def next(self) -> Interval:
        """The next planner step's interval."""
        if not self._chunk:
            self._chunk = self.chunk().intervals()[::-1]
        return self._chunk.pop()
