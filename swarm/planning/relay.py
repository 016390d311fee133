"""The relay problem of the implicit switching: sigma in Sgn(a + Gam sigma), sigma in [-1, 1]^S.

A box-constrained linear complementarity problem with the P-matrix -Gam (Acary & Brogliato,
Syst. Control Lett. 59, 2010), solved exactly by block principal pivoting (Judice & Pires,
Comput. Oper. Res. 21, 1994) with Murty's single-pivot safeguard. Written by hand: scipy has no LCP
solver, and a QP solver through cvxpy would cost a solver set-up per planner step where this
takes a few small linear solves.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import PlannerError

__all__ = ["relay_solve", "require_negative_diagonal"]


def require_negative_diagonal(diag: np.ndarray) -> None:
    if diag.size and not np.all(diag < 0):
        raise PlannerError(
            "implicit switching: the gain from sigma to the sliding variable over one step "
            f"must be negative (K B < 0), got diagonal entries up to {diag.max():.3g}; "
            "lower dt or check the gains"
        )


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
