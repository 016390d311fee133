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

from ..compiled import in_python
from ..errors import PlannerError
from ..threads import single_blas_thread
from . import laws
from .comm import CommChannel
from .dynamics import Gains, Integrator, leader_closed_loop
from .formation import FollowerMatrix
from .fused import FusedRK4
from .implicit import SigmaResponse
from .maneuver import Schedule, to_derivatives
from .targets import desired_positions, formation_error, formation_error_final  # noqa: F401  (moving callers)

__all__ = [
    "PlannerConfig",
    "Planner",
    "Trajectory",
    "LAWS",
    "SWITCHINGS",
    "check_config",
    "check_step",
    "boundary_layer_rule",
    "comm_rule",
    "fastest_mode",
]

LAWS = ("follower", "follower1", "followerr", "rea")
SWITCHINGS = ("implicit", "explicit", "boundary")
_FUSED_MAX = 800  # state size up to which the fused dense RK4 is used
_RK4_REACH = 2.5  # dt * |fastest closed-loop eigenvalue| allowed (RK4 is stable up to about 2.8)


@dataclass(frozen=True)
class PlannerConfig:
    law: str = "follower1"  # one of LAWS
    dt: float = 1e-3  # s, fixed RK4 step
    switching: str = "implicit"  # one of SWITCHINGS: discretisation of c2 sgn(v)
    boundary_layer: float = 0.0  # phi (switching = "boundary"): sgn(v) -> sat(v / phi)
    noise_sigma: float = 0.0  # std of the measurement noise on y_i (m)
    chunk: int = 2000  # steps of leader references computed at once
    fused: bool = True  # small systems: RK4 as a few dense products (same arithmetic)
    relay_tol: float = 1e-14  # implicit, sparse path: Gauss-Seidel stops when no sigma moves more
    relay_max_sweeps: int = 50  # implicit, sparse path: sweeps before block principal pivoting takes over
    packet_loss: float = 0.0  # communication faults (swarm.planning.comm): probability a link loses a packet
    comm_delay: int = 0  # steps: delay of every packet a follower receives


class Trajectory(NamedTuple):
    """A planner run, original agent order: times (T,), states (T, n, m, 3), inputs u (T, n, 3)
    and the followers' switching inputs c2 sigma (T, n_f, 3) (rows in ``fm.followers`` order)."""

    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    switching: np.ndarray


def boundary_layer_rule(switching: str, phi: float) -> str | None:
    """Why the boundary layer's width ``phi`` does not fit ``switching``, or None: a width is given
    with ``boundary`` and only then (the scenario loader and :func:`check_config` both ask this)."""
    if switching == "boundary" and not phi > 0:
        return 'switching = "boundary" needs boundary_layer > 0 (the layer\'s width phi)'
    if switching != "boundary" and phi != 0:
        return f'applies only to switching = "boundary" (switching is "{switching}")'
    return None


def comm_rule(law: str, faults: bool) -> str | None:
    """Why communication faults cannot apply to ``law``, or None: followerr's relative outputs are
    sensed, not received, so only the other laws have links to lose or delay."""
    if faults and law == "followerr":
        return (
            "communication faults apply to the laws follower, follower1 and rea (followerr's relative "
            "outputs are sensed, not received)"
        )
    return None


def check_config(config: PlannerConfig) -> None:
    """The rules of a planner configuration: a known law and switching, the boundary layer with
    ``boundary`` only (:func:`boundary_layer_rule`), communication faults where there are links
    (:func:`comm_rule`)."""
    if config.law not in LAWS:
        raise PlannerError(f"unknown follower law {config.law!r}; choose one of {', '.join(LAWS)}")
    if config.switching not in SWITCHINGS:
        raise PlannerError(f"unknown switching {config.switching!r}; choose one of {', '.join(SWITCHINGS)}")
    why = boundary_layer_rule(config.switching, config.boundary_layer)
    if why:
        raise PlannerError(f"boundary_layer {config.boundary_layer:g}: {why}")
    why = comm_rule(config.law, config.packet_loss > 0 or config.comm_delay > 0)
    if why:
        raise PlannerError(why)


def check_step(fm: FollowerMatrix, agent: Integrator, gains: Gains, law: str, dt: float) -> None:
    """RK4's reach: ``dt`` times the closed loop's fastest mode (:func:`fastest_mode`) at most
    2.5 (RK4 is stable up to about 2.8); :class:`PlannerError` names the longest step that works."""
    rate = fastest_mode(fm, agent, gains, law)
    if dt * rate > _RK4_REACH:
        raise PlannerError(
            f"dt = {dt:g} s is too long for this closed loop: its fastest mode is "
            f"{rate:.4g} 1/s (c1 = {gains.c1:.4g}) and RK4 needs dt <= {_RK4_REACH / rate:.3g} s; "
            f"lower dt (rates.planner_dt) or the decay rate"
        )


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

    def __init__(
        self,
        fm: FollowerMatrix,
        agent: Integrator,
        gains: Gains,
        schedule: Schedule,
        x0: np.ndarray,
        config: PlannerConfig = PlannerConfig(),
        rng: np.random.Generator | None = None,
        comm_rng: np.random.Generator | None = None,
    ):
        check_config(config)
        fm.require_localizable()
        check_step(fm, agent, gains, config.law, config.dt)
        self.fm, self.agent, self.gains, self.config = fm, agent, gains, config
        self._schedule = schedule  # the first leader's; used only by _leader_refs
        m = agent.m
        self.m, self.n, self.nl = m, fm.n, len(fm.leaders)
        self.nf = self.n - self.nl
        self.order = np.array(fm.leaders + fm.followers)
        self.inverse = np.argsort(self.order)
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n, 3 * m):
            raise PlannerError(f"x0 must have shape ({self.n}, {3 * m}), got {x0.shape}")
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t = schedule.t_start
        X0 = x0[self.order].copy()
        A, B, C = agent.A, agent.B, agent.C
        self.At, self.Bt, self.Ct, self.Lt, self.Kt = A.T, B.T, C.T, gains.L.T, gains.K.T
        self.Kbt = np.kron(gains.beta[None, :], np.eye(3)).T  # (3m, 3): (beta (x) I3)^T
        self.c1, self.c2 = gains.c1, gains.c2
        self.Cpinv = np.linalg.pinv(C)
        # coupling matrix in internal column order
        coupling = fm.omega_hat if config.law == "follower1" else fm.omega_bar
        if coupling is None:
            raise PlannerError(f"law {config.law}: the follower matrix has no coupling matrix for it")
        W = coupling[:, self.order]
        self._Wff = W[:, self.nl :]
        y0 = X0 @ self.Ct
        eta0 = y0 @ self.Cpinv.T  # observers start from the first measurement
        parts = [X0.ravel(), eta0.ravel()]
        self.edges, wts = np.zeros((0, 2), dtype=int), np.zeros(0)
        if config.law == "followerr":
            rows, cols = np.nonzero(W[:, :] * (1 - np.eye(W.shape[0], W.shape[1], k=self.nl)))
            ii = rows + self.nl
            self.edges = np.stack([ii, cols], axis=1)  # (E, 2) internal indices, by follower
            wts = -W[rows, cols]
            parts.append(((y0[ii] - y0[cols]) @ self.Cpinv.T).ravel())
        Wc = sp.csr_matrix(W)
        Wc.sort_indices()
        self._loop = laws.make_loop(
            config.law, self.n, self.nl, self.c1, self.c2, self.Ct, self.Lt, self.Kt, self.Kbt, Wc, self.edges, wts
        )
        q = agent.C.shape[0]
        self._no_sigma, self._no_comm = np.zeros((self.nf, 3)), (np.zeros((0, 3 * m)), np.zeros((0, q)))
        self.s = np.concatenate(parts)
        self._t_base, self._k = self.t, 0  # t = t_base + k dt (no drift over long runs)
        self._refs: tuple[np.ndarray, np.ndarray] | None = None
        self._ref_k0 = 0
        self.u = np.zeros((self.n, 3))
        self.sigma = np.zeros((self.nf, 3))  # switching value of the last step (c2 sigma is applied)
        self.relay_pivots_max = 0  # implicit: most pivoting iterations one step needed
        self.relay_unconverged = 0  # implicit: steps whose relay problem was not solved
        self.comm: CommChannel | None = None
        if config.packet_loss > 0 or config.comm_delay > 0:
            self.comm = CommChannel(
                W,
                self.nl,
                config.packet_loss,
                config.comm_delay,
                comm_rng if comm_rng is not None else np.random.default_rng(0),
                self._packets(X0, eta0, y0),
            )
        # c2 = 0 (a maneuver that asks nothing of the leaders: a hover): no switching term, so the
        # relay problem is empty; the stage-wise sgn multiplies zero and the run is the linear loop's
        self._implicit = config.switching == "implicit" and self.c2 > 0
        self._fused = FusedRK4(self) if config.fused and self.s.size <= _FUSED_MAX and self.comm is None else None
        self._response = SigmaResponse(self) if self._fused is None and self._implicit else None

    # ------------------------------------------------------------------ references
    def _exogenous(self, k: int):
        """Leaders' exogenous input rho = p*^(m) - (beta (x) I3)^T x* at the 3 RK4 stage times
        (3, nl, 3) and the held measurement noise (n, q) of step k."""
        self._ensure_chunk(k)
        j = k - self._ref_k0
        assert self._refs is not None  # computed by _ensure_chunk
        rho, noise = self._refs
        return rho[2 * j : 2 * j + 3], noise[j]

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
            noise = (
                cfg.noise_sigma * self.rng.standard_normal((cfg.chunk, self.n, q))
                if cfg.noise_sigma > 0
                else np.zeros((cfg.chunk, self.n, q))
            )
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
        return s[:n3].reshape(self.n, 3 * self.m), s[n3 : 2 * n3].reshape(self.n, 3 * self.m)

    def _mode(self, sigma):
        """The kernels' switching mode and the sigma to hold (see :mod:`swarm.planning.laws`)."""
        if sigma is not None:
            return laws.HELD, np.ascontiguousarray(sigma, dtype=float)
        return (laws.SATURATED if self.config.switching == "boundary" else laws.SIGN), self._no_sigma

    def _comm(self, comm):
        return (
            self._no_comm
            if comm is None
            else (np.ascontiguousarray(comm[0]), self._no_comm[1] if comm[1] is None else np.ascontiguousarray(comm[1]))
        )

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
        assert self.comm is not None  # called only with communication faults on
        d = self.comm.step(self._packets(X, eta, y))
        m3 = 3 * self.m
        if self.config.law == "rea":
            return d, None
        return d[:, :m3], d[:, :m3] @ self.Ct - d[:, m3:]

    def _rhs(self, s, rho, noise, sigma=None, compiled: bool = True):
        """Closed-loop derivative of the flat state s (:func:`swarm.planning.laws.rhs_into`),
        without communication faults (the fused path's probes; the stage-wise steps integrate
        in the kernels).

        ``rho`` (nl, 3): the leaders' exogenous input; ``noise`` (n, q); ``sigma`` (nf, 3)
        replaces sgn(v) when given (the right-hand side is then linear in all its arguments).
        ``compiled=False``: the kernel's and its helpers' Python code (:func:`swarm.compiled.in_python`),
        the same operations: nothing compiles on a fresh install for a few probes. Returns (ds,
        u (n, 3), v (nf, 3)).
        """
        mode, sig = self._mode(sigma)
        c0, c1 = self._no_comm
        ds, u, v = np.empty(self.s.size), np.empty((self.n, 3)), np.empty((self.nf, 3))
        kernel = laws.rhs_into if compiled else in_python(laws.rhs_into)
        kernel(
            self._loop,
            np.ascontiguousarray(s, dtype=float),
            np.ascontiguousarray(rho, dtype=float),
            np.ascontiguousarray(noise, dtype=float),
            sig,
            mode,
            self.config.boundary_layer,
            c0,
            c1,
            ds,
            u,
            v,
        )
        return ds, u, v

    def _rk4(self, s, rho, noise, sigma=None, comm=None):
        """One classical RK4 step of the right-hand side; (s+, u and v of the first stage)."""
        mode, sig = self._mode(sigma)
        c0, c1 = self._comm(comm)
        out, u, v = np.empty(s.size), np.empty((self.n, 3)), np.empty((self.nf, 3))
        laws.rk4_into(
            self._loop, s, rho, noise, sig, mode, self.config.boundary_layer, c0, c1, self.config.dt, out, u, v
        )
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
            if self._response is None:  # explicit / boundary: sgn at every stage
                self.s, self.u, v = self._rk4(self.s, rho, noise, comm=comm)
                self.sigma = self._sgn(v)
            else:  # implicit: sigma held over the step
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
