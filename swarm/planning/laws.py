"""The closed loop's right-hand side, compiled: the leader law (eq. vi2) and the follower laws.

One definition of the controllers serves every path of :class:`swarm.planning.planner.Planner`:
the stage-wise RK4 step calls :func:`rk4_into`, the fused dense path and the implicit
scheme's sigma responses probe :func:`rhs_into` with unit vectors. The kernels run over the
agents with the coupling matrix W in CSR form, so a step costs O(n + nnz(W)) with no Python
per agent or per product (numpy's small products cost more in call overhead than in
arithmetic: 34 us of a 70-agent right-hand side was calls; the small dense products stay BLAS
calls, made from the kernel, and the sparse ones are loops).

Agents are in the planner's internal order (leaders first); the flat state s is
[X (n, 3m); eta (n, 3m); rel (E, 3m) (followerr only)], rows flattened (m, 3) blocks.
Per agent i, y_i = C x_i + nu_i and the innovation C eta_i - y_i; the laws:

* leaders (eq. vi2): u_i = (beta (x) I3)^T eta_i + rho_i;
* followers: u_i = c1 v_i + c2 sgn(v_i), v_i = K z_i with z_i = sum_j w_ij eta_j (follower,
  follower1), sum_j w_ij x_j (rea), or sum_e w_e eta_e over follower i's edges (followerr);
* observers: eta_i' = A eta_i + B u_i + L (C eta_i - y_i), plus c1 L sum_j w_ij (C eta_j - y_j)
  for the followers under follower and follower1; under followerr one observer per edge
  (i, j) of the relative state, driven by u_i - u_j and y_i - y_j.

A x + B u of the integrator chain is a shift of the (m, 3) blocks with u in the last one.
The operations are done in the order numpy's vectorised form did them (one product per
term, left to right), so probing with unit vectors gives the same matrices bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..compiled import compiled

__all__ = [
    "LAW_CODES",
    "HELD",
    "SIGN",
    "SATURATED",
    "Loop",
    "make_loop",
    "rhs_into",
    "rk4_into",
    "sliding_into",
    "implicit_step_into",
    "relay_gauss_seidel",
]

LAW_CODES = {"follower": 0, "follower1": 1, "followerr": 2, "rea": 3}
HELD, SIGN, SATURATED = 0, 1, 2  # the switching value: given (held over the step), sgn(v), sat(v / phi)


class Loop(NamedTuple):
    """The closed loop's data, as the kernels take it (one argument). Internal agent order."""

    n: int
    nl: int
    law: int  # LAW_CODES
    c1: float
    c2: float
    Ct: np.ndarray  # (3m, q) C^T
    Lt: np.ndarray  # (q, 3m) L^T
    Kt: np.ndarray  # (3m, 3) K^T
    Kbt: np.ndarray  # (3m, 3) (beta (x) I3)^T
    w_ptr: np.ndarray  # CSR of W (nf, n): the follower law's coupling matrix
    w_idx: np.ndarray
    w_val: np.ndarray
    e_i: np.ndarray  # (E,) followerr: edge e = (i, j), internal indices, sorted by i
    e_j: np.ndarray
    e_w: np.ndarray  # (E,) the edge's weight -w_ij
    e_ptr: np.ndarray  # (nf + 1,) follower a's edges are e_ptr[a]:e_ptr[a + 1]


def make_loop(law: str, n: int, nl: int, c1: float, c2: float, Ct, Lt, Kt, Kbt, W, edges, edge_w) -> Loop:
    """``W`` (nf, n) scipy CSR with sorted indices; ``edges`` (E, 2) sorted by follower."""
    c = np.ascontiguousarray
    nf = n - nl
    e_ptr = (
        np.searchsorted(edges[:, 0], nl + np.arange(nf + 1)).astype(np.int64)
        if len(edges)
        else np.zeros(nf + 1, dtype=np.int64)
    )
    return Loop(
        n,
        nl,
        LAW_CODES[law],
        float(c1),
        float(c2),
        c(Ct, dtype=float),
        c(Lt, dtype=float),
        c(Kt, dtype=float),
        c(Kbt, dtype=float),
        W.indptr.astype(np.int64),
        W.indices.astype(np.int64),
        c(W.data, dtype=float),
        c(edges[:, 0], dtype=np.int64),
        c(edges[:, 1], dtype=np.int64),
        c(edge_w, dtype=float),
        e_ptr,
    )


def _views(P, s):
    m3 = P.Ct.shape[0]
    n3 = P.n * m3
    X = s[:n3].reshape((P.n, m3))
    eta = s[n3 : 2 * n3].reshape((P.n, m3))
    rel = s[2 * n3 :].reshape((P.e_i.size if P.law == 2 else 0, m3))
    return X, eta, rel


def _couple(P, Z):
    """W Z (nf, cols) for agent rows Z (n, cols), W in CSR form (row order)."""
    nf = P.n - P.nl
    out = np.zeros((nf, Z.shape[1]))
    for a in range(nf):
        for p in range(P.w_ptr[a], P.w_ptr[a + 1]):
            j = P.w_idx[p]
            w = P.w_val[p]
            for k in range(Z.shape[1]):
                out[a, k] += w * Z[j, k]
    return out


def _sliding(P, X, eta, rel, comm0):
    """v (nf, 3), the argument of sgn; ``comm0`` (nf, 3m) or (0, 3m): corrections of what the
    followers received."""
    if P.law == 2:  # eq. (followerr): sum_e w_e eta_e
        nf = P.n - P.nl
        z = np.zeros((nf, rel.shape[1]))
        for a in range(nf):
            for e in range(P.e_ptr[a], P.e_ptr[a + 1]):
                for k in range(rel.shape[1]):
                    z[a, k] += P.e_w[e] * rel[e, k]
    else:  # eq. (follower), (follower1), (rea)
        z = _couple(P, X if P.law == 3 else eta)
        if comm0.shape[0]:
            _add_into(z, comm0, P.nl - P.nl, 1.0)
    return np.dot(z, P.Kt)


def sliding_into(P, s, comm0, v):
    """The followers' sliding variables v (nf, 3) of the flat state s."""
    X, eta, rel = _views(P, s)
    vf = _sliding(P, X, eta, rel, comm0)
    for a in range(vf.shape[0]):
        for k in range(3):
            v[a, k] = vf[a, k]


def _chain(Z, u, out):
    """out = Z A^T + u B^T for the integrator chain: rows of (m, 3) blocks shifted up one block,
    u in the last block."""
    m3 = Z.shape[1]
    for i in range(Z.shape[0]):
        for k in range(m3 - 3):
            out[i, k] = Z[i, k + 3]
        for k in range(3):
            out[i, m3 - 3 + k] = u[i, k]


def _add_into(dst, src, row0, f):
    """dst[row0:] += f src for (rows, cols) src, f = 1 or -1 (exact: x + (-y) is x - y).

    Loops, not array expressions or slice assignments: numba takes seconds to compile those,
    and the arithmetic per element is the same."""
    for i in range(src.shape[0]):
        for k in range(src.shape[1]):
            dst[row0 + i, k] += f * src[i, k]


def rhs_into(P, s, rho, noise, sigma, mode, phi, comm0, comm1, ds, u, v):
    """ds = s' of the closed loop, with u (n, 3) and v (nf, 3) of this state.

    ``rho`` (nl, 3): the leaders' exogenous input; ``noise`` (n, q); ``sigma`` (nf, 3): the
    switching value where ``mode`` is HELD (else sgn(v), or sat(v / phi) for SATURATED);
    ``comm0`` (nf, 3m), ``comm1`` (nf, q): the held corrections of what the followers received
    (empty without communication faults). The small dense products are BLAS calls, as numpy's."""
    nl = P.nl
    zero = nl - nl  # an int64, not the literal 0: one specialisation of _add_into
    X, eta, rel = _views(P, s)
    dX, deta, drel = _views(P, ds)
    y = np.dot(X, P.Ct)
    _add_into(y, noise, zero, 1.0)
    innov = np.dot(eta, P.Ct)
    _add_into(innov, y, zero, -1.0)
    ul = np.dot(eta[:nl], P.Kbt)  # eq. (vi2)
    _add_into(ul, rho, zero, 1.0)
    vf = _sliding(P, X, eta, rel, comm0)
    for i in range(nl):
        for k in range(3):
            u[i, k] = ul[i, k]
    for a in range(vf.shape[0]):
        for k in range(3):
            v[a, k] = vf[a, k]
            if mode == HELD:
                sg = sigma[a, k]
            elif mode == SIGN:
                sg = np.sign(v[a, k])
            else:
                sg = np.minimum(np.maximum(v[a, k] / phi, -1.0), 1.0)
            u[nl + a, k] = P.c1 * v[a, k] + P.c2 * sg
    _chain(X, u, dX)
    _chain(eta, u, deta)
    _add_into(deta, np.dot(innov, P.Lt), zero, 1.0)
    if P.law <= 1:  # the followers' observers: c1 L W (C eta - y)
        ci = _couple(P, innov)
        if comm1.shape[0]:
            _add_into(ci, comm1, zero, 1.0)
        for a in range(ci.shape[0]):
            for k in range(ci.shape[1]):
                ci[a, k] = P.c1 * ci[a, k]
        _add_into(deta, np.dot(ci, P.Lt), nl, 1.0)
    elif P.law == 2:  # one relative-state observer per edge
        du = np.empty((P.e_i.size, 3))
        dy = np.empty((P.e_i.size, y.shape[1]))
        for e in range(P.e_i.size):
            for k in range(3):
                du[e, k] = u[P.e_i[e], k] - u[P.e_j[e], k]
            for k in range(y.shape[1]):
                dy[e, k] = y[P.e_i[e], k] - y[P.e_j[e], k]
        _chain(rel, du, drel)
        ry = np.dot(rel, P.Ct)
        _add_into(ry, dy, zero, -1.0)
        _add_into(drel, np.dot(ry, P.Lt), zero, 1.0)
    # (under rea and followerr the followers' own observers are unused; leaders keep theirs)


def rk4_into(P, s, rho, noise, sigma, mode, phi, comm0, comm1, h, out, u, v):
    """One classical RK4 step of :func:`rhs_into` from s into ``out``; u and v of the first
    stage. ``rho`` (3, nl, 3): the exogenous input at t, t + h/2, t + h."""
    N = s.size
    k1, k2, k3, k4, x = np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    uu, vv = np.empty_like(u), np.empty_like(v)
    rhs_into(P, s, rho[0], noise, sigma, mode, phi, comm0, comm1, k1, u, v)
    for r in range(N):
        x[r] = s[r] + h / 2 * k1[r]
    rhs_into(P, x, rho[1], noise, sigma, mode, phi, comm0, comm1, k2, uu, vv)
    for r in range(N):
        x[r] = s[r] + h / 2 * k2[r]
    rhs_into(P, x, rho[1], noise, sigma, mode, phi, comm0, comm1, k3, uu, vv)
    for r in range(N):
        x[r] = s[r] + h * k3[r]
    rhs_into(P, x, rho[2], noise, sigma, mode, phi, comm0, comm1, k4, uu, vv)
    for r in range(N):
        out[r] = s[r] + h / 6 * (k1[r] + 2 * k2[r] + 2 * k3[r] + k4[r])


def implicit_step_into(
    P, s, rho, noise, zero, c0, c1, h, g_ptr, g_idx, g_val, diag, l_ptr, l_idx, l_val, tol, max_sweeps, sigma, a, out, u
):
    """One step of the implicit switching (``swarm.planning.planner``'s module docstring): out =
    s0+, the RK4 step with sigma = 0; a = v(s0+); sigma in Sgn(a + Gam sigma) by Gauss-Seidel from
    the warm start ``sigma``, Gam (S x S) in CSR form with its diagonal ``diag``; where that
    settles, out += Lam sigma (Lam (N x S) CSR) and the followers' u += c2 sigma. Returns the
    sweeps, or -1 (the caller finishes the step with block principal pivoting)."""
    nf = zero.shape[0]
    v = np.empty((nf, 3))
    held = np.int64(HELD)  # an int64 as from Python, not the literal: one specialisation of rk4_into
    rk4_into(P, s, rho, noise, zero, held, 0.0, c0, c1, h, out, u, v)
    sliding_into(P, out, c0, v)
    for k in range(3 * nf):
        a[k] = v[k // 3, k % 3]
    sweeps = relay_gauss_seidel(g_ptr, g_idx, g_val, diag, a, sigma, tol, max_sweeps)
    if sweeps > 0:
        for r in range(out.size):  # out + Lam sigma, Lam sigma summed first (as csr_matvec)
            acc = 0.0
            for p in range(l_ptr[r], l_ptr[r + 1]):
                acc += l_val[p] * sigma[l_idx[p]]
            out[r] = out[r] + acc
        for k in range(3 * nf):
            u[P.nl + k // 3, k % 3] += P.c2 * sigma[k]
    return sweeps


def relay_gauss_seidel(indptr, indices, data, diag, a, sigma, tol, max_sweeps):
    """Projected Gauss-Seidel for sigma in Sgn(a + Gam sigma), Gam in CSR form (its diagonal, < 0,
    also as ``diag``), in place from the warm start ``sigma``.

    Row k: sigma_k = clip(-(a_k + sum_{j != k} Gam_kj sigma_j) / Gam_kk, -1, 1), the value that
    zeroes v+_k, saturated. Returns the sweeps used, or -1 if the largest change of the last
    sweep was still above tol after max_sweeps.
    """
    S = a.size
    for sweep in range(max_sweeps):
        change = 0.0
        for k in range(S):
            r = a[k]
            for p in range(indptr[k], indptr[k + 1]):
                j = indices[p]
                if j != k:
                    r += data[p] * sigma[j]
            x = min(max(-r / diag[k], -1.0), 1.0)
            d = abs(x - sigma[k])
            if d > change:
                change = d
            sigma[k] = x
        if change <= tol:
            return sweep + 1
    return -1


(
    _views,
    _couple,
    _add_into,
    _sliding,
    sliding_into,
    _chain,
    rhs_into,
    rk4_into,
    implicit_step_into,
    relay_gauss_seidel,
) = compiled(
    _views,
    _couple,
    _add_into,
    _sliding,
    sliding_into,
    _chain,
    rhs_into,
    rk4_into,
    implicit_step_into,
    relay_gauss_seidel,
)
