"""The closed loop of Sec. III: leader controller (eq. vi2) and follower controllers.

Follower laws, selectable by the paper's equation label:

* ``follower``  - output feedback with Omega_bar (eq. follower);
* ``follower1`` - output feedback with Omega_hat (eq. follower1), as in the paper's Sec. V;
* ``followerr`` - relative outputs only, one relative-state observer per edge (eq. followerr);
* ``rea``       - relative states, no observer (eq. rea).

Integration: classical RK4 at a fixed step ``dt``. The followers' switching term c2 sgn(v_i)
(v_i = K sum_j w_ij (eta_i - eta_j), componentwise sign) is discretised in one of three ways
(``PlannerConfig.switching``):

* ``implicit`` (default) - the backward-Euler discretisation of the set-valued sign
  (Acary & Brogliato, Syst. Control Lett. 59, 2010; Acary, Brogliato & Orlov, IEEE TAC 57,
  2012). The switching value sigma (n_f, 3), components in [-1, 1], is held over the step.
  With sigma held the closed loop is linear, s' = M s + F rho + G nu + E sigma, so one RK4
  step is s+ = s0+ + Lam sigma, where s0+ is the step with sigma = 0 and Lam = (G1+G2+G3) E
  the RK4 polynomial acting on a constant input. The sliding variable has no direct
  exogenous term, so at the end of the step v+ = a + Gam sigma with a = v(s0+) and
  Gam = Ks Lam. sigma solves the relay problem sigma in Sgn(a + Gam sigma) componentwise:
  where |a| is small enough, the sigma that puts v+ exactly on zero, else +-1. Gam is
  "negative" (K B < 0: the switching pushes v to zero). Once sliding, v stays on zero at
  every step whatever c2 and dt: no numerical chattering, and c2 sigma is the (smooth)
  equivalent control. Under the Omega_bar laws (``follower``, ``followerr``, ``rea``) sigma_i
  only moves follower i's own states and Gam is block-diagonal, one 3x3 block per follower;
  under ``follower1`` the followers are coupled through Omega_ff^T Omega_ff. The relay
  problem (a box-constrained linear complementarity problem with the P-matrix -Gam) is
  solved exactly by :func:`relay_solve`: the fused path first tries the unconstrained
  sigma = -Gam^-1 a (the sliding case, in the compiled step), the sparse path first runs
  projected Gauss-Seidel sweeps (compiled, warm-started from the previous step's sigma;
  exact per follower after a sweep or two under Omega_bar); where that does not settle,
  block principal pivoting (Judice & Pires, Comput. Oper. Res. 21, 1994) with Murty's
  single-pivot safeguard finds the active set in a few linear solves.
* ``explicit`` - sgn evaluated exactly at each RK4 stage (a sampled sliding-mode controller;
  chatters at the sampling rate once sliding, with a jump of c2 dt in the top state);
* ``boundary`` - sgn(v) replaced by sat(v / phi), ``boundary_layer = phi > 0``, stage-wise.

The leaders' targets and feed-forward are exact jets of the maneuver at every RK4 stage, so
on a smooth reference the leaders' error decays to the RK4 accuracy (O(dt^4)), not to an
O(dt) lag. Observers start from the first measurement (eta_i(0) = C^+ y_i(0)).

State layout: agents are stored leaders first, then followers (``order``); ``X`` and
``eta`` are (n, 3m) arrays whose rows are flattened (m, 3) blocks (p, p', ..., p^(m-1)).
Everything is vectorised over agents; coupling matrices are sparse for large n, so the
cost of a step is linear in n for sparse graphs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from . import laws
from .comm import CommChannel
from .dynamics import Gains, Integrator, leader_closed_loop
from .formation import FollowerMatrix
from ..threads import single_blas_thread
from .maneuver import Schedule, leader_targets, to_derivatives

__all__ = ["PlannerConfig", "Planner", "Trajectory", "LAWS", "SWITCHINGS", "formation_error",
           "formation_error_final", "desired_positions", "fastest_mode", "relay_solve"]

LAWS = ("follower", "follower1", "followerr", "rea")
SWITCHINGS = ("implicit", "explicit", "boundary")
_FUSED_MAX = 800    # state size up to which the fused dense RK4 is used
_RK4_REACH = 2.5    # dt * |fastest closed-loop eigenvalue| allowed (RK4 is stable up to about 2.8)


@dataclass(frozen=True)
class PlannerConfig:
    law: str = "follower1"        # one of LAWS
    dt: float = 1e-3              # s, fixed RK4 step
    switching: str = "implicit"   # one of SWITCHINGS: discretisation of c2 sgn(v)
    boundary_layer: float = 0.0   # phi (switching = "boundary"): sgn(v) -> sat(v / phi)
    noise_sigma: float = 0.0      # std of the measurement noise on y_i (m)
    chunk: int = 2000             # steps of leader references computed at once
    fused: bool = True            # small systems: RK4 as a few dense products (same arithmetic)
    relay_tol: float = 1e-14      # implicit, sparse path: Gauss-Seidel stops when no sigma moves more
    relay_max_sweeps: int = 50    # implicit, sparse path: sweeps before block principal pivoting takes over
    packet_loss: float = 0.0      # communication faults (swarm.planning.comm): probability a link loses a packet
    comm_delay: int = 0           # steps: delay of every packet a follower receives


class Trajectory(NamedTuple):
    """A planner run, original agent order: times (T,), states (T, n, m, 3), inputs u (T, n, 3)
    and the followers' switching inputs c2 sigma (T, n_f, 3) (rows in ``fm.followers`` order)."""

    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    switching: np.ndarray


def _check_config(config: PlannerConfig) -> None:
    if config.law not in LAWS:
        raise ValueError(f"unknown follower law {config.law!r}; choose one of {', '.join(LAWS)}")
    if config.switching not in SWITCHINGS:
        raise ValueError(f"unknown switching {config.switching!r}; choose one of {', '.join(SWITCHINGS)}")
    if config.switching == "boundary" and not config.boundary_layer > 0:
        raise ValueError("switching = 'boundary' needs boundary_layer = phi > 0 (the layer's width)")
    if config.switching != "boundary" and config.boundary_layer != 0:
        raise ValueError(f"boundary_layer = {config.boundary_layer} applies only to switching = 'boundary' "
                         f"(got switching = {config.switching!r})")


def fastest_mode(fm: FollowerMatrix, agent: Integrator, gains: Gains, law: str) -> float:
    """Largest |eigenvalue| (1/s) of the linear part of the closed loop.

    Leaders: W (eq. ww1). Followers, per eigenvalue mu of the coupling block W_ff (Omega_ff^T
    Omega_ff for eq. follower1, I for the Omega_bar laws): A + c1 mu B K and the observer
    A + (1 + c1 mu) L C (follower, follower1) or A + L C (rea, followerr), the blocks of
    eq. (tr2). Under follower1 c1 > 1/lambda_min(Omega_ff^T Omega_ff) makes this large for
    ill-conditioned formations: the fixed step must resolve it.
    """
    A, B, C = agent.A, agent.B, agent.C
    mus = np.linalg.eigvalsh(fm.omega_ff.T @ fm.omega_ff) if law == "follower1" else np.ones(1)
    rate = float(np.abs(np.linalg.eigvals(leader_closed_loop(gains.beta, A, gains.L, C))).max())
    for mu in (mus.min(), mus.max()):  # the spectral radius grows with mu: the ends suffice
        obs = A + ((1 + gains.c1 * mu) if law in ("follower", "follower1") else 1.0) * gains.L @ C
        for mat in (A + gains.c1 * mu * B @ gains.K, obs):
            rate = max(rate, float(np.abs(np.linalg.eigvals(mat)).max()))
    return rate


class Planner:
    """m-th order integrator agents under the paper's controllers.

    Args:
        fm: follower matrix of the nominal formation (must be localizable).
        agent: dynamics order and output matrix.
        gains: from :func:`swarm.planning.dynamics.design_gains`.
        schedule: the first leader's maneuver (followers never read it).
        x0: (n, 3m) initial states in the agents' original order.
        config: law, step, switching discretisation, noise.
        rng: generator for the measurement noise (default: seeded 0).
        comm_rng: generator for the packet losses (``config.packet_loss > 0``; default: seeded 0).

    With communication faults (``config.packet_loss`` or ``comm_delay``), the followers' coupling
    gets the held errors of what they received (:class:`swarm.planning.comm.CommChannel`), and
    the step is the stage-wise one (the fused matrices know no such input).
    """

    def __init__(self, fm: FollowerMatrix, agent: Integrator, gains: Gains, schedule: Schedule,
                 x0: np.ndarray, config: PlannerConfig = PlannerConfig(),
                 rng: np.random.Generator | None = None,
                 comm_rng: np.random.Generator | None = None):
        _check_config(config)
        fm.require_localizable()
        rate = fastest_mode(fm, agent, gains, config.law)
        if config.dt * rate > _RK4_REACH:
            raise ValueError(f"dt = {config.dt:g} s is too long for this closed loop: its fastest mode is "
                             f"{rate:.4g} 1/s (c1 = {gains.c1:.4g}) and RK4 needs dt <= {_RK4_REACH / rate:.3g} s; "
                             f"lower dt (rates.planner_dt) or the decay rate")
        self.fm, self.agent, self.gains, self.config = fm, agent, gains, config
        self._schedule = schedule  # the first leader's; used only by _leader_refs
        m = agent.m
        self.m, self.n, self.nl = m, fm.n, len(fm.leaders)
        self.nf = self.n - self.nl
        self.order = np.array(fm.leaders + fm.followers)
        self.inverse = np.argsort(self.order)
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n, 3 * m):
            raise ValueError(f"x0 must have shape ({self.n}, {3 * m}), got {x0.shape}")
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t = schedule.t_start
        X0 = x0[self.order].copy()
        A, B, C = agent.A, agent.B, agent.C
        self.At, self.Bt, self.Ct, self.Lt, self.Kt = A.T, B.T, C.T, gains.L.T, gains.K.T
        self.Kbt = np.kron(gains.beta[None, :], np.eye(3)).T  # (3m, 3): (beta (x) I3)^T
        self.c1, self.c2 = gains.c1, gains.c2
        self.Cpinv = np.linalg.pinv(C)
        # coupling matrix in internal column order
        W = (fm.omega_hat if config.law == "follower1" else fm.omega_bar)[:, self.order]
        self._Wff = W[:, self.nl:]
        y0 = X0 @ self.Ct
        eta0 = y0 @ self.Cpinv.T  # observers start from the first measurement
        parts = [X0.ravel(), eta0.ravel()]
        self.edges, wts = np.zeros((0, 2), dtype=int), np.zeros(0)
        if config.law == "followerr":
            rows, cols = np.nonzero(W[:, :] * (1 - np.eye(W.shape[0], W.shape[1], k=self.nl)))
            ii = rows + self.nl
            self.edges = np.stack([ii, cols], axis=1)           # (E, 2) internal indices, by follower
            wts = -W[rows, cols]
            parts.append(((y0[ii] - y0[cols]) @ self.Cpinv.T).ravel())
        Wc = sp.csr_matrix(W)
        Wc.sort_indices()
        self._loop = laws.make_loop(config.law, self.n, self.nl, self.c1, self.c2, self.Ct, self.Lt, self.Kt,
                                    self.Kbt, Wc, self.edges, wts)
        q = agent.C.shape[0]
        self._no_sigma, self._no_comm = np.zeros((self.nf, 3)), (np.zeros((0, 3 * m)), np.zeros((0, q)))
        self.s = np.concatenate(parts)
        self._t_base, self._k = self.t, 0  # t = t_base + k dt (no drift over long runs)
        self._refs, self._ref_k0 = None, 0
        self.u = np.zeros((self.n, 3))
        self.sigma = np.zeros((self.nf, 3))  # switching value of the last step (c2 sigma is applied)
        self.relay_pivots_max = 0            # implicit: most pivoting iterations one step needed
        self.relay_unconverged = 0           # implicit: steps whose relay problem was not solved
        self.comm = None
        if config.packet_loss > 0 or config.comm_delay > 0:
            if config.law == "followerr":
                raise ValueError("communication faults apply to the laws follower, follower1 and rea")
            self.comm = CommChannel(W, self.nl, config.packet_loss, config.comm_delay,
                                    comm_rng if comm_rng is not None else np.random.default_rng(0),
                                    self._packets(X0, eta0, y0))
        self._fused = (_FusedRK4(self) if config.fused and self.s.size <= _FUSED_MAX and self.comm is None
                       else None)
        self._response = (_SigmaResponse(self) if self._fused is None and config.switching == "implicit"
                          else None)

    # ------------------------------------------------------------------ references
    def _exogenous(self, k: int):
        """Leaders' exogenous input rho = p*^(m) - (beta (x) I3)^T x* at the 3 RK4 stage times
        (3, nl, 3) and the held measurement noise (n, q) of step k."""
        self._ensure_chunk(k)
        j = k - self._ref_k0
        rho, noise = self._refs
        return rho[2 * j: 2 * j + 3], noise[j]

    def _ensure_chunk(self, k: int) -> None:
        """Compute the exogenous inputs of the chunk of steps that contains step k."""
        cfg = self.config
        if self._refs is None or not (0 <= k - self._ref_k0 < cfg.chunk):
            self._ref_k0 = k
            ts = self._t_base + (k + np.arange(2 * cfg.chunk + 1) / 2.0) * cfg.dt
            der = to_derivatives(self._schedule.desired(ts, self.m))  # (m+1, T, nl, 3)
            xs = np.moveaxis(der[: self.m], 0, 2).reshape(len(ts), self.nl, 3 * self.m)
            rho = der[self.m] - xs @ self.Kbt
            q = self.agent.C.shape[0]
            noise = (cfg.noise_sigma * self.rng.standard_normal((cfg.chunk, self.n, q)) if cfg.noise_sigma > 0
                     else np.zeros((cfg.chunk, self.n, q)))
            self._refs = (rho, noise)
            if self._fused is not None:
                self._fused.precompute(rho, noise)

    # ------------------------------------------------------------------ dynamics
    def _sgn(self, v: np.ndarray) -> np.ndarray:
        phi = self.config.boundary_layer
        return np.clip(v / phi, -1.0, 1.0) if self.config.switching == "boundary" else np.sign(v)

    def _split(self, s: np.ndarray):
        """The agents' states X and observers eta (internal order) in the state vector s."""
        n3 = self.n * 3 * self.m
        return s[:n3].reshape(self.n, 3 * self.m), s[n3:2 * n3].reshape(self.n, 3 * self.m)

    def _mode(self, sigma):
        """The kernels' switching mode and the sigma to hold (see :mod:`swarm.planning.laws`)."""
        if sigma is not None:
            return laws.HELD, np.ascontiguousarray(sigma, dtype=float)
        return (laws.SATURATED if self.config.switching == "boundary" else laws.SIGN), self._no_sigma

    def _comm(self, comm):
        return (self._no_comm if comm is None else
                (np.ascontiguousarray(comm[0]), self._no_comm[1] if comm[1] is None else np.ascontiguousarray(comm[1])))

    def _sliding(self, s: np.ndarray) -> np.ndarray:
        """The followers' sliding variables v (nf, 3) of the flat state s: the argument of sgn in
        the follower law (without communication faults: the sparse path's probes)."""
        v = np.empty((self.nf, 3))
        laws.sliding_into(self._loop, np.ascontiguousarray(s), self._no_comm[0], v)
        return v

    def _packets(self, X, eta, y) -> np.ndarray:
        """What every agent sends its followers (n, size): eta and y (observer laws), or x (rea)."""
        return X.copy() if self.config.law == "rea" else np.hstack([eta, y])

    def _received(self, s, noise):
        """Step the communication channel: the followers' held corrections (coupling of eta or x,
        and of the innovation C eta - y)."""
        X, eta = self._split(s)
        y = X @ self.Ct + noise
        d = self.comm.step(self._packets(X, eta, y))
        m3 = 3 * self.m
        if self.config.law == "rea":
            return d, None
        return d[:, :m3], d[:, :m3] @ self.Ct - d[:, m3:]

    def _rhs(self, s, rho, noise, sigma=None):
        """Closed-loop derivative of the flat state s (:func:`swarm.planning.laws.rhs_into`),
        without communication faults (the fused path's probes; the stage-wise steps integrate
        in the kernels).

        ``rho`` (nl, 3): the leaders' exogenous input; ``noise`` (n, q); ``sigma`` (nf, 3)
        replaces sgn(v) when given (the right-hand side is then linear in all its arguments).
        Returns (ds, u (n, 3), v (nf, 3)).
        """
        mode, sig = self._mode(sigma)
        c0, c1 = self._no_comm
        ds, u, v = np.empty(self.s.size), np.empty((self.n, 3)), np.empty((self.nf, 3))
        laws.rhs_into(self._loop, np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(rho, dtype=float),
                      np.ascontiguousarray(noise, dtype=float), sig, mode, self.config.boundary_layer, c0, c1, ds, u, v)
        return ds, u, v

    def _rk4(self, s, rho, noise, sigma=None, comm=None):
        """One classical RK4 step of the right-hand side; (s+, u and v of the first stage)."""
        mode, sig = self._mode(sigma)
        c0, c1 = self._comm(comm)
        out, u, v = np.empty(s.size), np.empty((self.n, 3)), np.empty((self.nf, 3))
        laws.rk4_into(self._loop, s, rho, noise, sig, mode, self.config.boundary_layer, c0, c1, self.config.dt,
                      out, u, v)
        return out, u, v

    def step(self) -> None:
        """Advance one RK4 step of length dt (switching term as ``config.switching`` says)."""
        h = self.config.dt
        if self._fused is not None:
            self._ensure_chunk(self._k)
            self.s = self._fused.step(self.s, self._k - self._ref_k0)
        else:
            rho, noise = self._exogenous(self._k)
            comm = self._received(self.s, noise) if self.comm is not None else None
            if self._response is None:                  # explicit / boundary: sgn at every stage
                self.s, self.u, v = self._rk4(self.s, rho, noise, comm=comm)
                self.sigma = self._sgn(v)
            else:                                       # implicit: sigma held over the step
                self.s, self.u, self.sigma = self._response.step(self, rho, noise, self._comm(comm))
        self._k += 1
        self.t = self._t_base + self._k * h

    def _count(self, pivots: int) -> None:
        """Book-keeping of one relay solve: pivoting iterations used (0: none needed; -1: failed)."""
        if pivots < 0:
            self.relay_unconverged += 1
        self.relay_pivots_max = max(self.relay_pivots_max, pivots)

    @property
    def X(self) -> np.ndarray:
        return self._split(self.s)[0]

    @property
    def eta(self) -> np.ndarray:
        return self._split(self.s)[1]

    # ------------------------------------------------------------------ outputs
    def states(self) -> np.ndarray:
        """Agent states (n, m, 3) in the original agent order."""
        return self.X[self.inverse].reshape(self.n, self.m, 3)

    def inputs(self) -> np.ndarray:
        """Inputs u (n, 3) at the start of the last step (first RK4 stage), original order."""
        u = self._fused.last_input() if self._fused is not None else self.u
        return u[self.inverse]

    def switching_input(self) -> np.ndarray:
        """The followers' switching input c2 sigma (nf, 3) of the last step (first stage for the
        stage-wise schemes), rows in ``fm.followers`` order."""
        sigma = self._fused.last_sigma() if self._fused is not None else self.sigma
        return self.c2 * sigma

    def simulate(self, t_end: float, log_every: int = 1) -> Trajectory:
        """Step to ``t_end``, logging every ``log_every`` steps and the last one."""
        steps = int(round((t_end - self.t) / self.config.dt))
        times, xs, us, ws = [self.t], [self.states()], [self.inputs()], [self.switching_input()]
        with single_blas_thread():
            for k in range(steps):
                self.step()
                if (k + 1) % log_every == 0 or k == steps - 1:
                    times.append(self.t)
                    xs.append(self.states())
                    us.append(self.inputs())
                    ws.append(self.switching_input())
        return Trajectory(np.array(times), np.array(xs), np.array(us), np.array(ws))

    def run(self, t_end: float, log_every: int = 1):
        """Step to ``t_end``; returns (times (T,), states (T, n, m, 3), inputs (T, n, 3))."""
        return tuple(self.simulate(t_end, log_every)[:3])


def formation_error(fm: FollowerMatrix, states: np.ndarray) -> np.ndarray:
    """Residual of eq. (obj2): ||x_f + (Omega_ff^-1 Omega_fl (x) I_3m) x_l|| per time.

    ``states``: (..., n, m, 3) in the original agent order (pass ``states[..., :1, :]`` for
    positions only).
    """
    xl = states[..., list(fm.leaders), :, :]
    xf = states[..., list(fm.followers), :, :]
    res = xf + np.einsum("fl,...lmd->...fmd", fm.sigma_matrix, xl)
    return np.sqrt(np.sum(res ** 2, axis=(-3, -2, -1)))


def formation_error_final(fm: FollowerMatrix, states: np.ndarray) -> float:
    """The metric ``formation_error_final``: eq. (obj2) on the agents' positions at the last
    sample, ||p_f + (Omega_ff^-1 Omega_fl (x) I_3) p_l|| (paper units). ``states`` (T, n, m, 3),
    the planner's agents; physics and planner-only runs both report this."""
    return float(formation_error(fm, np.asarray(states)[-1:, :, :1])[0])


def desired_positions(fm: FollowerMatrix, schedule: Schedule, t: np.ndarray, order: int = 0) -> np.ndarray:
    """p* of every agent (order+1, T, n, 3) as derivatives, original order (evaluation only).

    The followers' part uses g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l; this is the ground truth
    the followers converge to, never an input of their controllers.
    """
    msg = schedule.broadcast(t, order)
    g_f = -np.einsum("fl,ktld->ktfd", fm.sigma_matrix, msg.shape)
    g = np.zeros(msg.shape.shape[:2] + (fm.n, 3))
    g[:, :, list(fm.leaders)] = msg.shape
    g[:, :, list(fm.followers)] = g_f
    return to_derivatives(leader_targets(msg, g))


# ----------------------------------------------------------------------------- implicit switching
class _SigmaResponse:
    """Lam (N x S, sparse) and Gam (S x S, CSR) of the implicit scheme for the stage-wise path.

    Lam sigma is the RK4 step of the closed loop from s = 0 with no exogenous input and sigma
    held; Gam sigma is the sliding variable of that state. Both are probed with the planner's
    own RK4 step, several followers at once: follower a's sigma moves only the states of the
    followers it reaches through the coupling graph (Omega_ff-block pattern of W) in four hops
    (three in Lam, one more in v), so followers whose four-hop sets are disjoint share a probe
    (a greedy colouring). Under the Omega_bar laws that is every follower: three probes.
    """

    def __init__(self, pl: Planner):
        nf, nl, m3, N = pl.nf, pl.nl, 3 * pl.m, pl.s.size
        self.zero = np.zeros((nf, 3))
        hop = sp.csr_matrix((np.abs(pl._Wff) > 0) | np.eye(nf, dtype=bool), dtype=float)
        reach = sp.identity(nf, format="csr")
        for _ in range(4):
            reach = ((hop @ reach) > 0).astype(float)
        reach = reach.tocsc()  # column a: the followers that follower a's sigma reaches
        colour = _greedy_colouring((reach.T @ reach) > 0)
        # each follower's state indices: X, eta and (followerr) its edges' relative observers
        own = [np.concatenate([np.arange(m3) + (nl + a) * m3, np.arange(m3) + pl.n * m3 + (nl + a) * m3,
                               *[2 * pl.n * m3 + e * m3 + np.arange(m3)
                                 for e in np.flatnonzero(pl.edges[:, 0] == nl + a)]]) for a in range(nf)]
        z_r, z_n = np.zeros((3, nl, 3)), np.zeros((pl.n, pl.agent.C.shape[0]))
        lam_r, lam_c, lam_v, gam_r, gam_c, gam_v = [], [], [], [], [], []
        for c in range(colour.max() + 1 if nf else 0):
            members = np.flatnonzero(colour == c)
            for k in range(3):
                sig = np.zeros((nf, 3))
                sig[members, k] = 1.0
                ds = pl._rk4(np.zeros(N), z_r, z_n, sig)[0]
                dv = pl._sliding(ds).ravel()
                seen_s, seen_v = np.zeros(N, bool), np.zeros(3 * nf, bool)
                for a in members:
                    col = 3 * a + k
                    hit = reach.indices[reach.indptr[a]:reach.indptr[a + 1]]
                    rows = np.concatenate([own[b] for b in hit])
                    vrows = (3 * hit[:, None] + np.arange(3)).ravel()
                    seen_s[rows], seen_v[vrows] = True, True
                    for r_, c_, v_, idx, vals in ((lam_r, lam_c, lam_v, rows, ds), (gam_r, gam_c, gam_v, vrows, dv)):
                        nz = idx[vals[idx] != 0]
                        r_.append(nz), c_.append(np.full(nz.size, col)), v_.append(vals[nz])
                if np.any(ds[~seen_s]) or np.any(dv[~seen_v]):  # pragma: no cover - a structure bug
                    raise RuntimeError("implicit switching: a follower's sigma moved states outside its "
                                       "coupling neighbourhood")
        cat = (lambda x: np.concatenate(x) if x else np.zeros(0))
        S = 3 * nf
        self.lam = sp.csr_matrix((cat(lam_v), (cat(lam_r).astype(int), cat(lam_c).astype(int))), shape=(N, S))
        gam = sp.csr_matrix((cat(gam_v), (cat(gam_r).astype(int), cat(gam_c).astype(int))), shape=(S, S))
        gam.sort_indices()
        self.gam = gam
        self.diag = gam.diagonal()
        _require_negative_diagonal(self.diag)
        self.tol, self.max_sweeps = pl.config.relay_tol, pl.config.relay_max_sweeps

    def step(self, pl: Planner, rho, noise, comm):
        """The implicit step from ``pl.s``: s0+ (sigma = 0), a = v(s0+), sigma in Sgn(a + Gam sigma)
        from the warm start ``pl.sigma`` (Gauss-Seidel sweeps; block principal pivoting where they
        did not settle), s+ = s0+ + Lam sigma. One compiled call in the common case. Returns
        (s+, u (n, 3), sigma (nf, 3))."""
        g, lam = self.gam, self.lam
        out, u, a = np.empty(pl.s.size), np.empty((pl.n, 3)), np.empty(3 * pl.nf)
        sigma = pl.sigma.ravel().copy()
        if laws.implicit_step_into(pl._loop, pl.s, rho, noise, self.zero, comm[0], comm[1], pl.config.dt, g.indptr,
                               g.indices, g.data, self.diag, lam.indptr, lam.indices, lam.data, self.tol,
                               self.max_sweeps, sigma, a, out, u) > 0:
            pl._count(0)
        else:
            pl._count(relay_solve(g, a, sigma))
            out += lam @ sigma
            u[pl.nl:] += pl.c2 * sigma.reshape(pl.nf, 3)
        return out, u, sigma.reshape(pl.nf, 3)


def _greedy_colouring(conflict) -> np.ndarray:
    """Colours (n,) such that no two conflicting nodes share one (conflict: sparse boolean)."""
    conflict = sp.csr_matrix(conflict)
    n = conflict.shape[0]
    colour = np.full(n, -1)
    for a in range(n):
        nb = conflict.indices[conflict.indptr[a]:conflict.indptr[a + 1]]
        used = set(colour[nb][colour[nb] >= 0].tolist())
        c = 0
        while c in used:
            c += 1
        colour[a] = c
    return colour


def _require_negative_diagonal(diag: np.ndarray) -> None:
    if diag.size and not np.all(diag < 0):
        raise ValueError("implicit switching: the gain from sigma to the sliding variable over one step "
                         f"must be negative (K B < 0), got diagonal entries up to {diag.max():.3g}; "
                         "lower dt or check the gains")


def relay_solve(gam, a: np.ndarray, sigma: np.ndarray, x0: np.ndarray | None = None, max_iter: int = 200) -> int:
    """Solve sigma in Sgn(a + Gam sigma), sigma in [-1, 1]^S, in place; ``gam`` dense or sparse.

    Componentwise: |sigma_k| < 1 and w_k = 0, or sigma_k = 1 and w_k >= 0, or sigma_k = -1 and
    w_k <= 0, with w = a + Gam sigma (a box-constrained LCP; -Gam is a P-matrix, so the solution
    is unique). Block principal pivoting: guess which components sit at +1/-1 (where the
    unconstrained solution ``x0`` = -Gam^-1 a, computed if not given, lies outside the box),
    solve the free ones exactly, move every infeasible
    component to the other set; when the number of infeasible components stops decreasing,
    move only the last one (Murty's rule, which terminates). Returns the iterations, -1 if
    ``max_iter`` was reached (``sigma`` is then the last iterate, clipped).
    """
    S = a.size
    sparse = sp.issparse(gam)
    gam = gam.tocsr() if sparse else np.asarray(gam)

    def sub(rows, cols):
        m = gam[rows][:, cols]
        return m.tocsc() if sparse else m

    def solve(mat, rhs):
        return spla.spsolve(mat, rhs) if sparse else np.linalg.solve(mat, rhs)

    if x0 is None:
        x0 = solve(gam.tocsc() if sparse else gam, -a)
    state = np.where(np.abs(x0) > 1, np.sign(x0), 0).astype(int)
    tol_w = 1e-12 * max(float(np.abs(a).max()), float(np.abs(gam.diagonal()).max()))
    best, stall = S + 1, 0
    x = np.zeros(S)
    for it in range(1, max_iter + 1):
        free = np.flatnonzero(state == 0)
        bound = np.flatnonzero(state != 0)
        x[:] = state
        if free.size:
            rhs = -a[free] - (sub(free, bound) @ x[bound] if bound.size else 0.0)
            x[free] = solve(sub(free, free), rhs)
        w = a + gam @ x
        hi = (state == 0) & (x > 1 + 1e-12)
        lo = (state == 0) & (x < -1 - 1e-12)
        off = ((state == 1) & (w < -tol_w)) | ((state == -1) & (w > tol_w))
        bad = hi | lo | off
        nbad = int(bad.sum())
        if nbad == 0:
            sigma[:] = np.clip(x, -1.0, 1.0)
            return it
        if nbad < best:
            best, stall = nbad, 0
        else:
            stall += 1
        if stall >= 3:  # Murty: one pivot, the last infeasible index
            k = np.flatnonzero(bad)[-1]
            bad[:] = False
            bad[k] = True
        state[bad & hi] = 1
        state[bad & lo] = -1
        state[bad & off] = 0
    sigma[:] = np.clip(x, -1.0, 1.0)
    return -1


# ----------------------------------------------------------------------------- fused dense RK4
class _FusedRK4:
    """The RK4 step of the linear-plus-switching closed loop as dense products.

    Between switchings the closed loop is linear: s' = M s + F rho + G nu + E sigma. The
    matrices are obtained by probing the planner's own right-hand side with unit vectors, so
    both paths share one definition of the controllers. With g_i = F rho_i + G nu:

    * implicit: sigma held over the step, s+ = y + Lam sigma with y = Phi s + G_k,
      G_k = Gam_1 g_1 + Gam_2 g_2 + Gam_3 g_3, Lam = (Gam_1 + Gam_2 + Gam_3) E; the relay
      problem sigma in Sgn(Ks y + (Ks Lam) sigma) is solved in the compiled kernel.
    * explicit / boundary: the exact stage-wise RK4, s+ = Phi s + G_k + sum_j Lam_j sigma_j,
      where each stage's sgn argument a_j is an affine function of s, the exogenous inputs and
      the earlier sigmas.

    The exogenous parts are computed for a whole chunk of steps at once; a step costs a few
    matrix-vector products.
    """

    def __init__(self, pl: "Planner"):
        self.pl = pl
        N = pl.s.size
        nl, nf, q = pl.nl, pl.nf, pl.agent.C.shape[0]
        S = 3 * nf
        z_s, z_r, z_n, z_g = np.zeros(N), np.zeros((nl, 3)), np.zeros((pl.n, q)), np.zeros((nf, 3))

        def probe(kind, size, shape):
            d, uu, vv = [], [], []
            for j in range(size):
                e = np.zeros(size)
                e[j] = 1.0
                args = [z_s, z_r, z_n, z_g]
                args[kind] = e.reshape(shape)
                ds, u, v = pl._rhs(*args)
                d.append(ds), uu.append(u.ravel()), vv.append(v.ravel())
            return np.array(d).T, np.array(uu).T, np.array(vv).T

        M, Us, Ks = probe(0, N, (N,))
        F, Ur, _ = probe(1, 3 * nl, (nl, 3))
        G, _, _ = probe(2, pl.n * q, (pl.n, q))
        E, Ug, _ = probe(3, S, (nf, 3))
        h = pl.config.dt
        I = np.eye(N)
        M2 = M @ M
        M3 = M2 @ M
        self.Phi = np.ascontiguousarray(I + h * M + h ** 2 / 2 * M2 + h ** 3 / 6 * M3 + h ** 4 / 24 * M3 @ M)
        G1 = h / 6 * (I + h * M + h ** 2 / 2 * M2 + h ** 3 / 4 * M3)
        G2 = h / 6 * (4 * I + 2 * h * M + h ** 2 / 2 * M2)
        G3 = h / 6 * I
        gk = np.hstack([G1 @ F, G2 @ F, G3 @ F, (G1 + G2 + G3) @ G])  # [rho_1 rho_2 rho_3 nu] -> G_k
        self.implicit = pl.config.switching == "implicit"
        if self.implicit:
            self.Ks = np.ascontiguousarray(Ks)
            self.Lam = np.ascontiguousarray((G1 + G2 + G3) @ E)
            self.Gam = np.ascontiguousarray(Ks @ self.Lam)
            _require_negative_diagonal(np.diag(self.Gam))
            self.Ginv = np.ascontiguousarray(np.linalg.inv(self.Gam))
            self._exo = np.ascontiguousarray(gk.T)
        else:
            self._init_explicit(M, M2, Ks, E, F, G, gk, G1, I, h)
        self.Us, self.Ur, self.Ug = Us, Ur, Ug
        self.N, self.S = N, S
        self._last = None
        self._z = np.zeros(N + 4 * S)           # explicit: [s; sigma_1..4]
        self._sigma = np.zeros(S)               # implicit: the held sigma (warm start of the next step)
        self._y, self._a = np.zeros(N), np.zeros(S)
        self._buf = (np.zeros(N), np.zeros(N))

    def _init_explicit(self, M, M2, Ks, E, F, G, gk, G1, I, h):
        lam = np.hstack([G1 @ E, h / 6 * (2 * I + h * M + h ** 2 / 2 * M2) @ E, h / 6 * (2 * I + h * M) @ E,
                         h / 6 * E])
        # s+ = [Phi | Lam] [s; sigma_1..4] + exogenous
        self.Big = np.ascontiguousarray(np.hstack([self.Phi, lam]))
        KM, KM2 = Ks @ M, Ks @ M2
        self.Tb = np.ascontiguousarray(np.vstack([Ks, Ks + h / 2 * KM, Ks + h / 2 * KM + h ** 2 / 4 * KM2,
                                                  Ks + h * KM + h ** 2 / 2 * KM2 + h ** 3 / 4 * KM2 @ M]))
        KE, KME, KM2E = Ks @ E, KM @ E, KM2 @ E
        self.C21 = h / 2 * KE
        self.C31, self.C32 = h ** 2 / 4 * KME, h / 2 * KE
        self.C41, self.C42, self.C43 = h ** 3 / 4 * KM2E, h ** 2 / 2 * KME, h * KE
        # the chunk's exogenous inputs [rho_1 rho_2 rho_3 nu] map to [G_k | x2 | x3 | x4] by one
        # matrix: x2..x4 are the exogenous parts of the stage sgn arguments a2 = .. + h/2 K g1,
        # a3 = .. + h^2/4 KM g1 + h/2 K g2, a4 = .. + h^3/4 KM^2 g1 + (h^2/2 KM + h K) g2
        S = Ks.shape[0]
        zF = np.zeros((S, F.shape[1]))
        x2 = np.hstack([h / 2 * Ks @ F, zF, zF, h / 2 * Ks @ G])
        x3 = np.hstack([h ** 2 / 4 * KM @ F, h / 2 * Ks @ F, zF, h ** 2 / 4 * KM @ G + h / 2 * Ks @ G])
        a4g2 = h ** 2 / 2 * KM + h * Ks
        x4 = np.hstack([h ** 3 / 4 * KM2 @ F, a4g2 @ F, zF, h ** 3 / 4 * KM2 @ G + a4g2 @ G])
        self._exo = np.ascontiguousarray(np.vstack([gk, x2, x3, x4]).T)

    def precompute(self, rho: np.ndarray, noise: np.ndarray) -> None:
        """Exogenous contributions for a chunk: rho (2c+1, nl, 3) at half steps, noise (c, n, q)."""
        c = noise.shape[0]
        r = rho.reshape(rho.shape[0], -1)
        inputs = np.hstack([r[0:2 * c:2], r[1:2 * c:2], r[2:2 * c + 1:2], noise.reshape(c, -1)])
        out = inputs @ self._exo  # one product: rows contiguous
        N, S = self.N, self.S
        self.Gk = out[:, :N]
        if not self.implicit:
            self.x2, self.x3, self.x4 = out[:, N:N + S], out[:, N + S:N + 2 * S], out[:, N + 2 * S:]
        self.r1 = r[0:2 * c:2]

    def step(self, s: np.ndarray, j: int) -> np.ndarray:
        out = self._buf[0] if s is not self._buf[0] else self._buf[1]  # ping-pong: s stays valid
        if self.implicit:
            if not _implicit_step(s, self.Phi, self.Gk[j], self.Ks, self.Ginv, self.Lam, self._sigma, self._y,
                                  self._a, out):  # some sigma saturates: the exact active set, then the step
                self.pl._count(relay_solve(self.Gam, self._a, self._sigma, x0=self._sigma.copy()))
                np.add(self._y, self.Lam @ self._sigma, out=out)
        else:
            cfg = self.pl.config
            phi = cfg.boundary_layer if cfg.switching == "boundary" else 0.0
            _fused_step(s, self.Tb, self.x2[j], self.x3[j], self.x4[j], self.C21, self.C31, self.C32, self.C41,
                        self.C42, self.C43, self.Big, self.Gk[j], phi, self._z, out)
        self._last = (s, j)  # the step's sigma stays in self._sigma / self._z until the next step
        return out

    def last_sigma(self) -> np.ndarray:
        """The last step's switching value (nf, 3): the held sigma, or the first stage's sgn."""
        if self._last is None:
            return np.zeros((self.pl.nf, 3))
        s = self._sigma if self.implicit else self._z[self.N:self.N + self.S]
        return s.reshape(self.pl.nf, 3).copy()

    def last_input(self) -> np.ndarray:
        if self._last is None:
            return np.zeros((self.pl.n, 3))
        s, j = self._last
        sigma = self._sigma if self.implicit else self._z[self.N:self.N + self.S]
        return _input(self.Us, s, self.Ur, self.r1[j], self.Ug, sigma).reshape(self.pl.n, 3)


def _input(Us, s, Ur, r1, Ug, sigma):
    """u = Us s + Ur rho_1 + Ug sigma: the first stage's input (one compiled call, numpy's sums)."""
    return np.dot(Us, s) + np.dot(Ur, r1) + np.dot(Ug, sigma)


def _implicit_step(s, Phi, Gk, Ks, Ginv, Lam, sigma, y, a, out):
    """One fused RK4 step with the implicit switching (see _FusedRK4): y = Phi s + G_k,
    a = Ks y, sigma = -Gam^-1 a. If that sigma is inside the box (sliding) the step is finished,
    out = y + Lam sigma, and True is returned; otherwise sigma holds the unconstrained solution
    and False (the caller solves the relay problem)."""
    y[:] = np.dot(Phi, s) + Gk
    a[:] = np.dot(Ks, y)
    sigma[:] = -np.dot(Ginv, a)
    if np.max(np.abs(sigma)) > 1.0:
        return False
    out[:] = y + np.dot(Lam, sigma)
    return True


def _sgn_into(x, phi, out):
    for k in range(x.size):
        out[k] = min(max(x[k] / phi, -1.0), 1.0) if phi > 0 else np.sign(x[k])


def _fused_step(s, Tb, x2, x3, x4, C21, C31, C32, C41, C42, C43, Big, Gk, phi, z, out):
    """One fused stage-wise RK4 step (see _FusedRK4); z holds [s; sigma_1..4] on return."""
    n = s.size
    S = C21.shape[0]
    z[:n] = s
    b = np.dot(Tb, s)
    s1 = z[n:n + S]
    s2 = z[n + S:n + 2 * S]
    s3 = z[n + 2 * S:n + 3 * S]
    s4 = z[n + 3 * S:n + 4 * S]
    _sgn_into(b[:S], phi, s1)
    _sgn_into(b[S:2 * S] + x2 + np.dot(C21, s1), phi, s2)
    _sgn_into(b[2 * S:3 * S] + x3 + np.dot(C31, s1) + np.dot(C32, s2), phi, s3)
    _sgn_into(b[3 * S:] + x4 + np.dot(C41, s1) + np.dot(C42, s2) + np.dot(C43, s3), phi, s4)
    out[:] = np.dot(Big, z) + Gk


# Compiled here, not by decorators: mutation testing (mutmut) leaves decorated functions alone,
# and runs these as Python under NUMBA_DISABLE_JIT=1 (docs/mutation.md).
_input = njit(cache=True)(_input)
_implicit_step = njit(cache=True)(_implicit_step)
_sgn_into = njit(cache=True)(_sgn_into)
_fused_step = njit(cache=True)(_fused_step)
