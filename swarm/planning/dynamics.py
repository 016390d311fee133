"""m-th order integrator agents and the gains of Theorems 1-3 (Sec. II-B, III, Appendix).

Agent i: ``p_i^(m) = u_i`` in R^3, state ``x_i = (p_i, p_i', ..., p_i^(m-1))`` flattened
as an (m, 3) row-major vector of length 3m, so ``A = A_1 (x) I_3`` and ``B = B_1 (x) I_3``
(eq. ab1), output ``y_i = C x_i`` (eq. 61).

Gains:
* ``beta`` by pole placement so W_1 (eq. weig) is Hurwitz (eq. asv);
* ``H > 0`` with ``A^T H + H A - 2 C^T C + 2 alpha H < 0`` (eq. thu, with an optional decay
  rate alpha >= 0), ``L = -H^-1 C^T``;
* ``P > 0`` with ``A P + P A^T - 2 B B^T + 2 alpha P < 0`` (eq. tee1), ``K = -B^T P^-1``;
* ``c1 > 1`` for the laws built on Omega_bar (Theorem 2), ``c1 > 1/lambda_min(Omega_ff^T
  Omega_ff)`` as well for eq. (follower1) with Omega_hat (Theorem 3), ``gamma_u`` from the
  Appendix and ``c2 >= n_l sigma gamma_u``.
* ``c2`` measured (:func:`c2_measured`): the Appendix's gamma_u bounds ||exp(W t)|| by
  psi ||M|| ||M^-1|| and is very conservative (about 7e8 for the paper at m = 4). The
  quantity the proof needs is sup ||u_l||, and the leaders do not depend on the followers,
  so it can be measured before the run: the maneuver's sup ||p*_l^(m)|| plus the sup of the
  leaders' transient (beta (x) I3)^T (e_i + e_eta_i)(t), [e; e_eta](t) = exp(W t)[e; e_eta](0)
  from the run's initial errors (:func:`leader_transient_sup`); then
  ``c2 = C2_MARGIN n_l sigma sup||u_l||``.

The LMIs are solved with cvxpy (strict inequalities as ``<= -eps I``) and then verified with
numpy eigenvalues: a solution is accepted only if each LMI holds with the stated margin.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from math import e as _E

import numpy as np
from scipy.linalg import expm

from ..errors import SwarmError

__all__ = [
    "Integrator",
    "Gains",
    "GainError",
    "design_gains",
    "companion_beta",
    "gamma_u",
    "leader_closed_loop",
    "leader_transient_sup",
    "c2_measured",
    "C2_MARGIN",
]

C2_MARGIN = 1.5  # c2 = C2_MARGIN n_l sigma sup||u_l|| (measured); the proof needs a factor >= 1


class GainError(SwarmError):
    """The gains cannot be synthesised (infeasible LMI, unobservable output, bad poles).

    ``key`` names the scenario setting the reason is about (``"gains.poles"``, ``"dynamics.C"``,
    ``"gains.decay"``), so a scenario's error reads ``FILE: key: reason``.
    """

    def __init__(self, message: str, key: str = "gains"):
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class Integrator:
    """m-th order integrator agent in 3-D with output matrix C (q x 3m)."""

    m: int
    C: np.ndarray

    @staticmethod
    def positions(m: int) -> Integrator:
        """Default output: positions only, C = [1 0 ... 0] (x) I_3."""
        c1 = np.zeros((1, m))
        c1[0, 0] = 1.0
        return Integrator(m=m, C=np.kron(c1, np.eye(3)))

    @property
    def A(self) -> np.ndarray:
        return np.kron(np.eye(self.m, k=1), np.eye(3))

    @property
    def B(self) -> np.ndarray:
        b1 = np.zeros((self.m, 1))
        b1[-1, 0] = 1.0
        return np.kron(b1, np.eye(3))

    def check(self) -> None:
        if self.m < 1:
            raise GainError(f"dynamics order m must be >= 1, got {self.m}", "dynamics.order")
        if self.C.ndim != 2 or self.C.shape[1] != 3 * self.m:
            raise GainError(
                f"output matrix C must have 3m = {3 * self.m} columns, got shape {self.C.shape}", "dynamics.C"
            )
        obs = np.vstack([self.C @ np.linalg.matrix_power(self.A, k) for k in range(self.m)])
        if np.linalg.matrix_rank(obs) < 3 * self.m:
            raise GainError(
                "(A, C) is not observable: the output must see the position of every axis "
                "(e.g. C = [1 0 ... 0] (x) I_3); the observer LMI A^T H + HA - 2C^T C < 0 "
                "is infeasible",
                "dynamics.C",
            )


def companion_beta(poles) -> np.ndarray:
    """beta = (beta_0..beta_{m-1}) so W_1 (eq. weig) has the given (stable) poles (eq. asv)."""
    poles = np.asarray(poles, dtype=complex)
    if np.any(poles.real >= 0):
        raise GainError(f"poles must have negative real parts for W_1 to be Hurwitz, got {poles}", "gains.poles")
    c = np.real_if_close(np.poly(poles)).real  # lambda^m + c1 lambda^(m-1) + ... + cm
    m = len(poles)
    return np.array([-c[m - j] for j in range(m)])


def companion(beta: np.ndarray) -> np.ndarray:
    m = len(beta)
    w1 = np.eye(m, k=1)
    w1[-1, :] = beta
    return w1


@dataclass(frozen=True)
class Gains:
    """Controller gains and their certificates."""

    beta: np.ndarray  # (m,)
    L: np.ndarray  # (3m, q)  observer gain, L = -H^-1 C^T
    K: np.ndarray  # (3, 3m)  coupling gain, K = -B^T P^-1
    H: np.ndarray  # (3m, 3m)
    P: np.ndarray  # (3m, 3m)
    c1: float
    c2: float
    gamma_u: float  # bound on the leaders' inputs (Appendix, eq. up)
    margins: dict = field(default_factory=dict)  # LMI name -> max eigenvalue (must be < 0)
    details: dict = field(default_factory=dict)  # psi, cond_M, zeta, gamma_m, sigma, ...

    def as_dict(self) -> dict:
        return {
            "beta": self.beta.tolist(),
            "L": self.L.tolist(),
            "K": self.K.tolist(),
            "H": self.H.tolist(),
            "P": self.P.tolist(),
            "c1": self.c1,
            "c2": self.c2,
            "gamma_u": self.gamma_u,
            "lmi_max_eig": dict(self.margins),
            **self.details,
        }


def _solve_lmi(a: np.ndarray, rhs: np.ndarray, alpha: float, name: str, eps: float) -> np.ndarray:
    """X > 0 with a^T X + X a - 2 rhs + 2 alpha X <= -eps I, maximising trace(X).

    The largest X gives the smallest gains (L = -H^-1 C^T, K = -B^T P^-1): the closed-loop
    poles approach -2 alpha, so ``alpha`` sets the convergence speed without high gain.
    """
    import cvxpy as cp  # local import: cvxpy is slow to import and only needed here

    nx = a.shape[0]
    x = cp.Variable((nx, nx), symmetric=True)
    lmi = a.T @ x + x @ a - 2 * rhs + 2 * alpha * x
    cons = [x >> eps * np.eye(nx), (lmi + lmi.T) / 2 << -eps * np.eye(nx)]
    prob = cp.Problem(cp.Maximize(cp.trace(x)), cons)
    try:
        with _solver_stderr() as said:
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:  # a numerical breakdown, not infeasibility (reported below)
        raise GainError(f"LMI {name}: solver failed ({exc})", "gains.decay") from None
    except BaseException as exc:
        # Clarabel's Rust core panics on some ill-conditioned cones: pyo3's PanicException, a
        # BaseException (so not Exception, and never KeyboardInterrupt, which passes on)
        if type(exc).__name__ != "PanicException":
            raise
        why = next((ln for ln in said[0].splitlines() if "rror" in ln), str(exc)).strip()
        raise GainError(
            f"LMI {name}: the solver broke down numerically ({why}); lower the decay rate or the order", "gains.decay"
        ) from None
    if prob.status not in ("optimal", "optimal_inaccurate") or x.value is None:
        raise GainError(
            f"LMI {name} is infeasible (status {prob.status}); check that (A, C) is "
            f"observable and lower the decay rate",
            "gains.decay",
        )
    xv = (x.value + x.value.T) / 2
    return xv


@contextmanager
def _solver_stderr():
    """The solver's own writes to file descriptor 2 (a Rust panic's message and backtrace) caught
    in a temporary file instead of the terminal; yields a list that holds them on exit."""
    sys.stderr.flush()
    saved, said = os.dup(2), [""]
    with tempfile.TemporaryFile(mode="w+b") as caught:
        os.dup2(caught.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            said[0] = caught.read().decode(errors="replace")


def leader_closed_loop(beta, A, L, C) -> np.ndarray:
    """W (6m x 6m, eq. ww1): [e_i; e_eta_i]' = W [e_i; e_eta_i] under eq. (vi2) (eq. clo2)."""
    m = len(beta)
    w1 = companion(beta)
    w2 = np.zeros((m, m))
    w2[-1, :] = beta
    top = np.hstack([np.kron(w1, np.eye(3)), np.kron(w2, np.eye(3))])
    bot = np.hstack([np.zeros((3 * m, 3 * m)), A + L @ C])
    return np.vstack([top, bot])


def leader_transient_sup(beta, A, L, C, e0: np.ndarray, e_eta0: np.ndarray, duration: float, dt: float = 0.01) -> float:
    """sup_t max_i ||(beta (x) I3)^T (e_i(t) + e_eta_i(t))||: the part of the leaders' inputs
    (eq. vi2) that is not p*^(m), from the initial errors e0, e_eta0 (n_l, 3m), sampled every
    ``dt`` over ``duration`` by the exact propagator exp(W dt) (eq. ww2)."""
    z = np.hstack([np.asarray(e0, float), np.asarray(e_eta0, float)])  # (n_l, 6m)
    if not np.any(z):
        return 0.0
    kb = np.kron(np.asarray(beta)[None, :], np.eye(3))  # (3, 3m)
    out = np.hstack([kb, kb])  # u - p*^(m) = out [e; e_eta]
    step = expm(leader_closed_loop(beta, A, L, C) * dt).T
    best = 0.0
    for _ in range(int(np.ceil(duration / dt)) + 1):
        best = max(best, float(np.linalg.norm(z @ out.T, axis=1).max()))
        z = z @ step
    return best


def c2_measured(n_l: int, sigma: float, u_sup: float, margin: float = C2_MARGIN) -> float:
    """c2 = margin n_l sigma sup||u_l|| (Theorem 2's condition with the measured sup)."""
    return float(margin * n_l * sigma * u_sup)


def gamma_u(beta, A, L, C, zeta: float, gamma_m: float) -> tuple[float, dict]:
    """Bound gamma_u = 4 psi zeta ||beta|| ||M|| ||M^-1|| + gamma_m on the leaders' inputs.

    W (eq. ww1) = M J M^-1. With distinct eigenvalues W is diagonalisable and psi = 1;
    otherwise psi is the Appendix formula on the Schur form.
    """
    m = len(beta)
    w = leader_closed_loop(beta, A, L, C)
    lam, vec = np.linalg.eig(w)
    cond_m = np.linalg.cond(vec)
    n6 = 6 * m
    if np.isfinite(cond_m) and cond_m < 1e8:
        psi, norms = 1.0, cond_m
    else:
        lmax = np.abs(np.max(lam.real))
        psi = np.sqrt(n6 + 3 * m * (n6 - 1) * ((n6 - 1) / (lmax * _E)) ** (n6 - 1))
        norms = 1.0  # Schur form: M unitary
    gu = 4 * psi * zeta * np.linalg.norm(beta) * norms + gamma_m
    return float(gu), {"psi": float(psi), "cond_M": float(norms), "W_max_real_eig": float(np.max(lam.real))}


def design_gains(
    agent: Integrator,
    omega_ff: np.ndarray,
    sigma: np.ndarray,
    *,
    poles=None,
    decay: float = 1.0,
    zeta: float = 1.0,
    gamma_m: float = 0.0,
    c1: float | None = None,
    c2: float | None = None,
    c1_margin: float = 1.2,
    lmi_margin: float = 1e-9,
    law: str = "follower1",
) -> Gains:
    """Synthesise beta, H, L, P, K, c1, c2 for the closed loop of Theorem 3.

    Args:
        agent: dynamics and output matrix.
        omega_ff: (n_f, n_f) block of the follower matrix.
        sigma: (n_f, n_l) = Omega_ff^-1 Omega_fl.
        poles: W_1 poles (default -1.5, -2, -2.5, ... rad/s: distinct, so psi = 1).
        decay: requested decay rate alpha of the observer and coupling LMIs (1/s; a scenario's default too).
        zeta: bound on the leaders' initial tracking/estimation errors (m).
        gamma_m: bound on ||p*^(m)|| over the maneuver (Assumption 2).
        c1, c2: override the coupling gains (they are still reported against their bounds).
        c1_margin: c1 = c1_margin * (its bound) by default.
        law: the follower law; only ``follower1`` (Omega_hat) needs c1 > 1/lambda_min(Off^T Off).
    """
    agent.check()
    m = agent.m
    A, B, C = agent.A, agent.B, agent.C
    if poles is None:
        poles = -1.5 - 0.5 * np.arange(m)
    beta = companion_beta(poles)
    if len(beta) != m:
        raise GainError(f"need {m} poles for order m = {m}, got {len(beta)}", "gains.poles")
    eps = 1e-7
    H = _solve_lmi(A, C.T @ C, decay, "A^T H + H A - 2 C^T C < 0", eps)
    P_ = _solve_lmi(A.T, B @ B.T, decay, "A P + P A^T - 2 B B^T < 0", eps)
    L = -np.linalg.solve(H, C.T)
    K = -B.T @ np.linalg.inv(P_)
    margins = {
        "A^T H + H A - 2 C^T C": float(np.max(np.linalg.eigvalsh(A.T @ H + H @ A - 2 * C.T @ C))),
        "A P + P A^T - 2 B B^T": float(np.max(np.linalg.eigvalsh(A @ P_ + P_ @ A.T - 2 * B @ B.T))),
        "-H": float(-np.min(np.linalg.eigvalsh(H))),
        "-P": float(-np.min(np.linalg.eigvalsh(P_))),
    }
    for name, val in margins.items():
        if not val < -lmi_margin:
            raise GainError(
                f"LMI {name} < 0 holds only with max eigenvalue {val:.3g} "
                f"(required < -{lmi_margin:g}); the solution is not certified; lower the decay rate",
                "gains.decay",
            )
    lam_min = float(np.min(np.linalg.eigvalsh(omega_ff.T @ omega_ff)))
    c1_bound = max(1.0, 1.0 / lam_min) if law == "follower1" else 1.0
    c1v = c1_margin * c1_bound if c1 is None else float(c1)
    gu, det = gamma_u(beta, A, L, C, zeta, gamma_m)
    n_l = sigma.shape[1]
    sig = float(np.abs(sigma).max(initial=0.0))
    c2_bound = n_l * sig * gu
    c2v = c2_bound if c2 is None else float(c2)
    details = {
        "poles": np.asarray(poles).real.tolist(),
        "decay": decay,
        "c1_bound": c1_bound,
        "c2_bound": c2_bound,
        "sigma": sig,
        "zeta": zeta,
        "gamma_m": gamma_m,
        "lambda_min_OffT_Off": lam_min,
        "observer_poles": sorted(np.linalg.eigvals(A + L @ C).real.tolist()),
        **det,
    }
    return Gains(beta=beta, L=L, K=K, H=H, P=P_, c1=c1v, c2=c2v, gamma_u=gu, margins=margins, details=details)
