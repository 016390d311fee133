"""The closed loop of Sec. III: leader controller (eq. vi2) and follower controllers.

Follower laws, selectable by the paper's equation label:

* ``follower``  - output feedback with Omega_bar (eq. follower);
* ``follower1`` - output feedback with Omega_hat (eq. follower1), as in the paper's Sec. V;
* ``followerr`` - relative outputs only, one relative-state observer per edge (eq. followerr);
* ``rea``       - relative states, no observer (eq. rea).

Integration: classical RK4 at a fixed step ``dt``. The sgn term is evaluated exactly at each
stage (no smoothing), which is how a sampled sliding-mode controller behaves; adaptive
solvers stall on the discontinuity. For low orders (m = 1, 2) the chattering of the sampled
sgn reaches the position or velocity; ``boundary_layer = phi > 0`` replaces sgn(v) by
sat(v / phi). The leaders' targets and feed-forward are exact jets of the maneuver at every
RK4 stage, so on a smooth reference the leaders' error decays to the RK4 accuracy
(O(dt^4)), not to an O(dt) lag. Observers start from the first measurement
(eta_i(0) = C^+ y_i(0)).

State layout: agents are stored leaders first, then followers (``order``); ``X`` and
``eta`` are (n, 3m) arrays whose rows are flattened (m, 3) blocks (p, p', ..., p^(m-1)).
Everything is vectorised over agents; coupling matrices are sparse for large n, so the
cost of a step is linear in n for sparse graphs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .dynamics import Gains, Integrator
from .formation import FollowerMatrix
from .maneuver import Schedule

__all__ = ["PlannerConfig", "Planner", "LAWS", "formation_error", "desired_positions"]

LAWS = ("follower", "follower1", "followerr", "rea")
_SPARSE_ABOVE = 48  # agents


@dataclass(frozen=True)
class PlannerConfig:
    law: str = "follower1"        # one of LAWS
    dt: float = 1e-3              # s, fixed RK4 step
    boundary_layer: float = 0.0   # phi; 0 = exact sgn
    noise_sigma: float = 0.0      # std of the measurement noise on y_i (m)
    chunk: int = 2000             # steps of leader references computed at once


class Planner:
    """m-th order integrator agents under the paper's controllers.

    Args:
        fm: follower matrix of the nominal formation (must be localizable).
        agent: dynamics order and output matrix.
        gains: from :func:`swarm.dynamics.design_gains`.
        schedule: the first leader's maneuver (followers never read it).
        x0: (n, 3m) initial states in the agents' original order.
        config: law, step, boundary layer, noise.
        rng: generator for the measurement noise.
    """

    def __init__(self, fm: FollowerMatrix, agent: Integrator, gains: Gains, schedule: Schedule,
                 x0: np.ndarray, config: PlannerConfig = PlannerConfig(),
                 rng: np.random.Generator | None = None, t0: float | None = None):
        if config.law not in LAWS:
            raise ValueError(f"unknown follower law {config.law!r}; choose one of {', '.join(LAWS)}")
        fm.require_localizable()
        self.fm, self.agent, self.gains, self.config = fm, agent, gains, config
        self._schedule = schedule  # the first leader's; used only by _leader_refs
        m = agent.m
        self.m, self.n, self.nl = m, fm.n, len(fm.leaders)
        self.order = np.array(fm.leaders + fm.followers)
        self.inverse = np.argsort(self.order)
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n, 3 * m):
            raise ValueError(f"x0 must have shape ({self.n}, {3 * m}), got {x0.shape}")
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t = schedule.t_start if t0 is None else float(t0)
        self.X = x0[self.order].copy()
        A, B, C = agent.A, agent.B, agent.C
        self.At, self.Bt, self.Ct, self.Lt, self.Kt = A.T, B.T, C.T, gains.L.T, gains.K.T
        self.Kbt = np.kron(gains.beta[None, :], np.eye(3)).T  # (3m, 3): (beta (x) I3)^T
        self.c1, self.c2 = gains.c1, gains.c2
        self.Cpinv = np.linalg.pinv(C)
        # coupling matrix in internal column order
        W = (fm.omega_hat if config.law == "follower1" else fm.omega_bar)[:, self.order]
        self.W = sp.csr_matrix(W) if self.n > _SPARSE_ABOVE else W
        self.noise = np.zeros((self.n, C.shape[0]))
        y0 = self.X @ self.Ct
        self.eta = y0 @ self.Cpinv.T  # observers start from the first measurement
        if config.law == "followerr":
            rows, cols = np.nonzero(W[:, :] * (1 - np.eye(W.shape[0], W.shape[1], k=self.nl)))
            ii = rows + self.nl
            self.edges = np.stack([ii, cols], axis=1)           # (E, 2) internal indices
            wts = -W[rows, cols]
            self.S = sp.csr_matrix((wts, (rows, np.arange(len(rows)))), shape=(self.n - self.nl, len(rows)))
            self.eta_rel = (y0[ii] - y0[cols]) @ self.Cpinv.T
        self._t_base, self._k = self.t, 0  # t = t_base + k dt (no drift over long runs)
        self._refs, self._ref_k0 = None, 0
        self.u = np.zeros((self.n, 3))

    # ------------------------------------------------------------------ references
    def _leader_refs(self, k: int):
        """Leaders' x* (3 stages, nl, 3m) and p*^(m) (3 stages, nl, 3) for step k of the chunk."""
        cfg = self.config
        if self._refs is None or not (0 <= k - self._ref_k0 < cfg.chunk):
            self._ref_k0 = k
            ts = self._t_base + (k + np.arange(2 * cfg.chunk + 1) / 2.0) * cfg.dt
            from .maneuver import to_derivatives
            der = to_derivatives(self._schedule.desired(ts, self.m))  # (m+1, T, nl, 3)
            xs = np.moveaxis(der[: self.m], 0, 2).reshape(len(ts), self.nl, 3 * self.m)
            self._refs = (xs, der[self.m])
        j = 2 * (k - self._ref_k0)
        xs, ff = self._refs
        return xs[j: j + 3], ff[j: j + 3]

    # ------------------------------------------------------------------ dynamics
    def _sgn(self, v: np.ndarray) -> np.ndarray:
        phi = self.config.boundary_layer
        return np.clip(v / phi, -1.0, 1.0) if phi > 0 else np.sign(v)

    def _rhs(self, X, eta, eta_rel, xs, ff):
        nl = self.nl
        y = X @ self.Ct + self.noise
        innov = eta @ self.Ct - y
        u = np.empty((self.n, 3))
        u[:nl] = (eta[:nl] - xs) @ self.Kbt + ff
        law = self.config.law
        deta_extra = None
        drel = None
        if law in ("follower", "follower1"):
            v = (self.W @ eta) @ self.Kt
            u[nl:] = self.c1 * v + self.c2 * self._sgn(v)
            deta_extra = self.c1 * (self.W @ innov) @ self.Lt
        elif law == "rea":
            v = (self.W @ X) @ self.Kt
            u[nl:] = self.c1 * v + self.c2 * self._sgn(v)
        else:  # followerr
            v = (self.S @ eta_rel) @ self.Kt
            u[nl:] = self.c1 * v + self.c2 * self._sgn(v)
            i, j = self.edges[:, 0], self.edges[:, 1]
            drel = (eta_rel @ self.At + (u[i] - u[j]) @ self.Bt
                    + (eta_rel @ self.Ct - (y[i] - y[j])) @ self.Lt)
        ub = u @ self.Bt
        dX = X @ self.At + ub
        if law in ("follower", "follower1"):
            deta = eta @ self.At + ub + innov @ self.Lt
            deta[nl:] += deta_extra
        else:  # leaders keep their observer; followers under rea/followerr use none
            deta = eta @ self.At + ub + innov @ self.Lt
        return dX, deta, drel, u

    def step(self) -> None:
        """Advance one RK4 step of length dt."""
        cfg = self.config
        h = cfg.dt
        xs, ff = self._leader_refs(self._k)
        if cfg.noise_sigma > 0:
            self.noise = cfg.noise_sigma * self.rng.standard_normal(self.noise.shape)
        X, eta = self.X, self.eta
        rel = self.eta_rel if cfg.law == "followerr" else None
        k1 = self._rhs(X, eta, rel, xs[0], ff[0])
        self.u = k1[3]
        k2 = self._rhs(X + h / 2 * k1[0], eta + h / 2 * k1[1],
                       None if rel is None else rel + h / 2 * k1[2], xs[1], ff[1])
        k3 = self._rhs(X + h / 2 * k2[0], eta + h / 2 * k2[1],
                       None if rel is None else rel + h / 2 * k2[2], xs[1], ff[1])
        k4 = self._rhs(X + h * k3[0], eta + h * k3[1],
                       None if rel is None else rel + h * k3[2], xs[2], ff[2])
        self.X = X + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.eta = eta + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if rel is not None:
            self.eta_rel = rel + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self._k += 1
        self.t = self._t_base + self._k * h

    # ------------------------------------------------------------------ outputs
    def states(self) -> np.ndarray:
        """Agent states (n, m, 3) in the original agent order."""
        return self.X[self.inverse].reshape(self.n, self.m, 3)

    def inputs(self) -> np.ndarray:
        """Inputs u (n, 3) of the last step's first stage, original order."""
        return self.u[self.inverse]

    def run(self, t_end: float, log_every: int = 1):
        """Step to ``t_end``; returns (times (T,), states (T, n, m, 3), inputs (T, n, 3))."""
        steps = int(round((t_end - self.t) / self.config.dt))
        times, xs, us = [self.t], [self.states()], [self.inputs()]
        for k in range(steps):
            self.step()
            if (k + 1) % log_every == 0 or k == steps - 1:
                times.append(self.t)
                xs.append(self.states())
                us.append(self.inputs())
        return np.array(times), np.array(xs), np.array(us)


def formation_error(fm: FollowerMatrix, states: np.ndarray) -> np.ndarray:
    """Residual of eq. (obj2): ||x_f + (Omega_ff^-1 Omega_fl (x) I_3m) x_l|| per time.

    ``states``: (..., n, m, 3) in the original agent order.
    """
    xl = states[..., list(fm.leaders), :, :]
    xf = states[..., list(fm.followers), :, :]
    res = xf + np.einsum("fl,...lmd->...fmd", fm.sigma_matrix, xl)
    return np.sqrt(np.sum(res ** 2, axis=(-3, -2, -1)))


def desired_positions(fm: FollowerMatrix, schedule: Schedule, t: np.ndarray, order: int = 0) -> np.ndarray:
    """p* of every agent (order+1, T, n, 3) as derivatives, original order (evaluation only).

    The followers' part uses g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l; this is the ground truth
    the followers converge to, never an input of their controllers.
    """
    from .maneuver import leader_targets, to_derivatives
    msg = schedule.broadcast(t, order)
    g_f = -np.einsum("fl,ktld->ktfd", fm.sigma_matrix, msg.shape)
    g = np.zeros(msg.shape.shape[:2] + (fm.n, 3))
    g[:, :, list(fm.leaders)] = msg.shape
    g[:, :, list(fm.followers)] = g_f
    return to_derivatives(leader_targets(msg, g))
