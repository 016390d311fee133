"""The drones' references between planner steps, from the agents' integrator chains.

Between planner steps each drone's reference is the exact propagation of its planner agent
under the held input u: p^(i)(t + tau) = sum_k p^(k)(t) tau^(k-i) / (k-i)! (the chain's Taylor
polynomial, :func:`taylor_matrices`). For m < 3 the derivatives the chain lacks, p^(m+1..3), are
the derivatives of the agent's input u = p^(m), estimated by :class:`InputDerivatives`.
"""

from __future__ import annotations

from math import comb, factorial

import numpy as np
from scipy.linalg import expm

__all__ = ["InputDerivatives", "taylor_matrices", "DERIVATIVE_BANDWIDTH"]

DERIVATIVE_BANDWIDTH = 40.0  # rad/s, omega of InputDerivatives (m < 3)


class InputDerivatives:
    """Tracking differentiator: estimates of u, u', ..., u^(d-1) for ``channels`` signals u.

    zeta' = A zeta + l (u - zeta_0) with A the d-integrator chain and l_k = C(d, k+1) omega^(k+1),
    so the error of (u, u', ..) obeys e' = (A - l e_1^T) e - e_d u^(d): characteristic polynomial
    (s + omega)^d, no steady-state error while u^(d) = 0. ``advance`` propagates zeta exactly
    over ``dt`` with u held (the planner's input is constant between its steps). zeta: (d, C).
    """

    def __init__(self, d: int, omega: float, dt: float, channels: int):
        l = np.array([comb(d, k + 1) * omega ** (k + 1) for k in range(d)])
        joint = np.zeros((d + 1, d + 1))
        joint[:d, :d] = np.eye(d, k=1)
        joint[:d, 0] -= l
        joint[:d, d] = l
        step = expm(joint * dt)
        self.phi, self.gam = step[:d, :d], step[:d, d]
        self.zeta = np.zeros((d, channels))

    def reset(self, u: np.ndarray) -> None:
        """At rest on u: zeta = (u, 0, ..., 0)."""
        self.zeta[:] = 0.0
        self.zeta[0] = u

    def advance(self, u: np.ndarray) -> None:
        self.zeta = self.phi @ self.zeta + self.gam[:, None] * u[None, :]


def taylor_matrices(m: int, physics_dt: float, steps: int, length_scale: float) -> np.ndarray:
    """(steps, 4, m+1): T_j[i, k] = L tau^(k-i) / (k-i)! (k >= i; rows beyond m zero) at tau = j physics_dt."""
    out = np.zeros((steps, 4, m + 1))
    for j in range(steps):
        tau = j * physics_dt
        t = np.zeros((4, m + 1))
        for i in range(min(4, m + 1)):
            for k in range(i, m + 1):
                t[i, k] = tau ** (k - i) / factorial(k - i)
        out[j] = length_scale * t
    return out
