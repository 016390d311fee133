"""The implicit switching on the stage-wise path (large or faulted systems): sparse Lam and Gam.

See :mod:`swarm.planning.planner` for the scheme; here its one-step maps are probed once
with the planner's own RK4 step and kept sparse, so a step costs O(n) for sparse graphs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from . import laws
from .relay import relay_solve, require_negative_diagonal

if TYPE_CHECKING:
    from .planner import Planner

__all__ = ["SigmaResponse", "greedy_colouring"]


class SigmaResponse:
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
        colour = greedy_colouring((reach.T @ reach) > 0)
        # each follower's state indices: X, eta and (followerr) its edges' relative observers
        own = [
            np.concatenate(
                [
                    np.arange(m3) + (nl + a) * m3,
                    np.arange(m3) + pl.n * m3 + (nl + a) * m3,
                    *[2 * pl.n * m3 + e * m3 + np.arange(m3) for e in np.flatnonzero(pl.edges[:, 0] == nl + a)],
                ]
            )
            for a in range(nf)
        ]
        z_r, z_n = np.zeros((3, nl, 3)), np.zeros((pl.n, pl.agent.C.shape[0]))
        lam_r: list[np.ndarray] = []
        lam_c: list[np.ndarray] = []
        lam_v: list[np.ndarray] = []
        gam_r: list[np.ndarray] = []
        gam_c: list[np.ndarray] = []
        gam_v: list[np.ndarray] = []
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
                    hit = reach.indices[reach.indptr[a] : reach.indptr[a + 1]]
                    rows = np.concatenate([own[b] for b in hit])
                    vrows = (3 * hit[:, None] + np.arange(3)).ravel()
                    seen_s[rows], seen_v[vrows] = True, True
                    for r_, c_, v_, idx, vals in ((lam_r, lam_c, lam_v, rows, ds), (gam_r, gam_c, gam_v, vrows, dv)):
                        nz = idx[vals[idx] != 0]
                        r_.append(nz)
                        c_.append(np.full(nz.size, col))
                        v_.append(vals[nz])
                if np.any(ds[~seen_s]) or np.any(dv[~seen_v]):  # pragma: no cover - a structure bug
                    raise RuntimeError(
                        "implicit switching: a follower's sigma moved states outside its coupling neighbourhood"
                    )
        S = 3 * nf
        self.lam = sp.csr_matrix((_cat(lam_v), (_cat(lam_r).astype(int), _cat(lam_c).astype(int))), shape=(N, S))
        gam = sp.csr_matrix((_cat(gam_v), (_cat(gam_r).astype(int), _cat(gam_c).astype(int))), shape=(S, S))
        gam.sort_indices()
        self.gam = gam
        self.diag = gam.diagonal()
        require_negative_diagonal(self.diag)
        self.tol, self.max_sweeps = pl.config.relay_tol, pl.config.relay_max_sweeps

    def step(self, pl: Planner, rho, noise, comm):
        """The implicit step from ``pl.s``: s0+ (sigma = 0), a = v(s0+), sigma in Sgn(a + Gam sigma)
        from the warm start ``pl.sigma`` (Gauss-Seidel sweeps; block principal pivoting where they
        did not settle), s+ = s0+ + Lam sigma. One compiled call in the common case. Returns
        (s+, u (n, 3), sigma (nf, 3))."""
        g, lam = self.gam, self.lam
        out, u, a = np.empty(pl.s.size), np.empty((pl.n, 3)), np.empty(3 * pl.nf)
        sigma = pl.sigma.ravel().copy()
        if (
            laws.implicit_step_into(
                pl._loop,
                pl.s,
                rho,
                noise,
                self.zero,
                comm[0],
                comm[1],
                pl.config.dt,
                g.indptr,
                g.indices,
                g.data,
                self.diag,
                lam.indptr,
                lam.indices,
                lam.data,
                self.tol,
                self.max_sweeps,
                sigma,
                a,
                out,
                u,
            )
            > 0
        ):
            pl._count(0)
        else:
            pl._count(relay_solve(g, a, sigma))
            out += lam @ sigma
            u[pl.nl :] += pl.c2 * sigma.reshape(pl.nf, 3)
        return out, u, sigma.reshape(pl.nf, 3)


def greedy_colouring(conflict) -> np.ndarray:
    """Colours (n,) such that no two conflicting nodes share one (conflict: sparse boolean)."""
    conflict = sp.csr_matrix(conflict)
    n = conflict.shape[0]
    colour = np.full(n, -1)
    for a in range(n):
        nb = conflict.indices[conflict.indptr[a] : conflict.indptr[a + 1]]
        used = set(colour[nb][colour[nb] >= 0].tolist())
        c = 0
        while c in used:
            c += 1
        colour[a] = c
    return colour


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    """The parts end to end (none: an empty array)."""
    return np.concatenate(parts) if parts else np.zeros(0)
