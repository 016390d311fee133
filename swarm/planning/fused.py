"""The planner's RK4 step as a few dense products, for systems up to a few hundred states.

Between switchings the closed loop is linear, so its RK4 step is a fixed affine map plus the
switching inputs; :class:`FusedRK4` probes the planner's own right-hand side once for its
matrices and steps with compiled kernels (the same arithmetic as the stage-wise path).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np

from ..compiled import compiled
from .relay import relay_solve, require_negative_diagonal

if TYPE_CHECKING:
    from .planner import Planner

__all__ = ["FusedRK4"]

_KEEP = 4  # closed loops whose probes a process keeps (a sweep's runs of one cell share theirs)
_PROBES: OrderedDict[bytes, tuple] = OrderedDict()

PROBES_IN_PYTHON = 6_000  # probes x agents up to which the probes run in Python (paper: 1,470, 90 ms; 6,000: ~0.4 s)


class FusedRK4:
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

    def __init__(self, pl: Planner):
        self.pl = pl
        N, nf = pl.s.size, pl.nf
        S = 3 * nf
        M, Us, Ks, F, Ur, G, E, Ug = _probed(pl)
        h = pl.config.dt
        I = np.eye(N)
        M2 = M @ M
        M3 = M2 @ M
        self.Phi = np.ascontiguousarray(I + h * M + h**2 / 2 * M2 + h**3 / 6 * M3 + h**4 / 24 * M3 @ M)
        G1 = h / 6 * (I + h * M + h**2 / 2 * M2 + h**3 / 4 * M3)
        G2 = h / 6 * (4 * I + 2 * h * M + h**2 / 2 * M2)
        G3 = h / 6 * I
        gk = np.hstack([G1 @ F, G2 @ F, G3 @ F, (G1 + G2 + G3) @ G])  # [rho_1 rho_2 rho_3 nu] -> G_k
        self.implicit = pl._implicit
        if self.implicit:
            self.Ks = np.ascontiguousarray(Ks)
            self.Lam = np.ascontiguousarray((G1 + G2 + G3) @ E)
            self.Gam = np.ascontiguousarray(Ks @ self.Lam)
            require_negative_diagonal(np.diag(self.Gam))
            self.Ginv = np.ascontiguousarray(np.linalg.inv(self.Gam))
            self._exo = np.ascontiguousarray(gk.T)
        else:
            self._init_explicit(M, M2, Ks, E, F, G, gk, G1, I, h)
        self.Us, self.Ur, self.Ug = Us, Ur, Ug
        self.N, self.S = N, S
        self._last: tuple[np.ndarray, int] | None = None
        self._z = np.zeros(N + 4 * S)  # explicit: [s; sigma_1..4]
        self._sigma = np.zeros(S)  # implicit: the held sigma (warm start of the next step)
        self._y, self._a = np.zeros(N), np.zeros(S)
        self._buf = (np.zeros(N), np.zeros(N))

    def _init_explicit(self, M, M2, Ks, E, F, G, gk, G1, I, h):
        lam = np.hstack([G1 @ E, h / 6 * (2 * I + h * M + h**2 / 2 * M2) @ E, h / 6 * (2 * I + h * M) @ E, h / 6 * E])
        # s+ = [Phi | Lam] [s; sigma_1..4] + exogenous
        self.Big = np.ascontiguousarray(np.hstack([self.Phi, lam]))
        KM, KM2 = Ks @ M, Ks @ M2
        self.Tb = np.ascontiguousarray(
            np.vstack(
                [
                    Ks,
                    Ks + h / 2 * KM,
                    Ks + h / 2 * KM + h**2 / 4 * KM2,
                    Ks + h * KM + h**2 / 2 * KM2 + h**3 / 4 * KM2 @ M,
                ]
            )
        )
        KE, KME, KM2E = Ks @ E, KM @ E, KM2 @ E
        self.C21 = h / 2 * KE
        self.C31, self.C32 = h**2 / 4 * KME, h / 2 * KE
        self.C41, self.C42, self.C43 = h**3 / 4 * KM2E, h**2 / 2 * KME, h * KE
        # the chunk's exogenous inputs [rho_1 rho_2 rho_3 nu] map to [G_k | x2 | x3 | x4] by one
        # matrix: x2..x4 are the exogenous parts of the stage sgn arguments a2 = .. + h/2 K g1,
        # a3 = .. + h^2/4 KM g1 + h/2 K g2, a4 = .. + h^3/4 KM^2 g1 + (h^2/2 KM + h K) g2
        S = Ks.shape[0]
        zF = np.zeros((S, F.shape[1]))
        x2 = np.hstack([h / 2 * Ks @ F, zF, zF, h / 2 * Ks @ G])
        x3 = np.hstack([h**2 / 4 * KM @ F, h / 2 * Ks @ F, zF, h**2 / 4 * KM @ G + h / 2 * Ks @ G])
        a4g2 = h**2 / 2 * KM + h * Ks
        x4 = np.hstack([h**3 / 4 * KM2 @ F, a4g2 @ F, zF, h**3 / 4 * KM2 @ G + a4g2 @ G])
        self._exo = np.ascontiguousarray(np.vstack([gk, x2, x3, x4]).T)

    def precompute(self, rho: np.ndarray, noise: np.ndarray) -> None:
        """Exogenous contributions for a chunk: rho (2c+1, nl, 3) at half steps, noise (c, n, q)."""
        c = noise.shape[0]
        r = rho.reshape(rho.shape[0], -1)
        inputs = np.hstack([r[0 : 2 * c : 2], r[1 : 2 * c : 2], r[2 : 2 * c + 1 : 2], noise.reshape(c, -1)])
        out = inputs @ self._exo  # one product: rows contiguous
        N, S = self.N, self.S
        self.Gk = out[:, :N]
        if not self.implicit:
            self.x2, self.x3, self.x4 = out[:, N : N + S], out[:, N + S : N + 2 * S], out[:, N + 2 * S :]
        self.r1 = r[0 : 2 * c : 2]

    def step(self, s: np.ndarray, j: int) -> np.ndarray:
        out = self._buf[0] if s is not self._buf[0] else self._buf[1]  # ping-pong: s stays valid
        if self.implicit:
            if not _implicit_step(
                s, self.Phi, self.Gk[j], self.Ks, self.Ginv, self.Lam, self._sigma, self._y, self._a, out
            ):  # some sigma saturates: the exact active set, then the step
                self.pl._count(relay_solve(self.Gam, self._a, self._sigma, x0=self._sigma.copy()))
                np.add(self._y, self.Lam @ self._sigma, out=out)
        else:
            cfg = self.pl.config
            phi = cfg.boundary_layer if cfg.switching == "boundary" else 0.0
            _fused_step(
                s,
                self.Tb,
                self.x2[j],
                self.x3[j],
                self.x4[j],
                self.C21,
                self.C31,
                self.C32,
                self.C41,
                self.C42,
                self.C43,
                self.Big,
                self.Gk[j],
                phi,
                self._z,
                out,
            )
        self._last = (s, j)  # the step's sigma stays in self._sigma / self._z until the next step
        return out

    def last_sigma(self) -> np.ndarray:
        """The last step's switching value (nf, 3): the held sigma, or the first stage's sgn."""
        if self._last is None:
            return np.zeros((self.pl.nf, 3))
        s = self._sigma if self.implicit else self._z[self.N : self.N + self.S]
        return s.reshape(self.pl.nf, 3).copy()

    def last_input(self) -> np.ndarray:
        if self._last is None:
            return np.zeros((self.pl.n, 3))
        s, j = self._last
        sigma = self._sigma if self.implicit else self._z[self.N : self.N + self.S]
        return _input(self.Us, s, self.Ur, self.r1[j], self.Ug, sigma).reshape(self.pl.n, 3)


def _input(Us, s, Ur, r1, Ug, sigma):
    """u = Us s + Ur rho_1 + Ug sigma: the first stage's input (one compiled call, numpy's sums)."""
    return np.dot(Us, s) + np.dot(Ur, r1) + np.dot(Ug, sigma)


def _implicit_step(s, Phi, Gk, Ks, Ginv, Lam, sigma, y, a, out):
    """One fused RK4 step with the implicit switching (see FusedRK4): y = Phi s + G_k,
    a = Ks y, sigma = -Gam^-1 a. If that sigma is inside the box (sliding) the step is finished,
    out = y + Lam sigma, and True is returned; otherwise sigma holds the unconstrained solution
    and False (the caller solves the relay problem)."""
    d = np.dot(Phi, s)
    for r in range(y.size):  # loops, not slice assignments: numba compiles those for seconds
        y[r] = d[r] + Gk[r]
    d = np.dot(Ks, y)
    for k in range(a.size):
        a[k] = d[k]
    d = np.dot(Ginv, a)
    inside = True
    for k in range(sigma.size):
        sigma[k] = -d[k]
        if abs(sigma[k]) > 1.0:
            inside = False
    if not inside:
        return False
    d = np.dot(Lam, sigma)
    for r in range(out.size):
        out[r] = y[r] + d[r]
    return True


def _sgn_into(x, phi, out):
    for k in range(x.size):
        out[k] = min(max(x[k] / phi, -1.0), 1.0) if phi > 0 else np.sign(x[k])


def _fused_step(s, Tb, x2, x3, x4, C21, C31, C32, C41, C42, C43, Big, Gk, phi, z, out):
    """One fused stage-wise RK4 step (see FusedRK4); z holds [s; sigma_1..4] on return."""
    n = s.size
    S = C21.shape[0]
    for r in range(n):
        z[r] = s[r]
    b = np.dot(Tb, s)
    s1 = z[n : n + S]
    s2 = z[n + S : n + 2 * S]
    s3 = z[n + 2 * S : n + 3 * S]
    s4 = z[n + 3 * S : n + 4 * S]
    _sgn_into(b[:S], phi, s1)
    _sgn_into(b[S : 2 * S] + x2 + np.dot(C21, s1), phi, s2)
    _sgn_into(b[2 * S : 3 * S] + x3 + np.dot(C31, s1) + np.dot(C32, s2), phi, s3)
    _sgn_into(b[3 * S :] + x4 + np.dot(C41, s1) + np.dot(C42, s2) + np.dot(C43, s3), phi, s4)
    d = np.dot(Big, z)
    for r in range(out.size):
        out[r] = d[r] + Gk[r]


_input, _implicit_step, _sgn_into, _fused_step = compiled(_input, _implicit_step, _sgn_into, _fused_step)


def _probed(pl: Planner) -> tuple:
    """(M, Us, Ks, F, Ur, G, E, Ug): the right-hand side's matrices, probed with unit vectors,
    kept for the last ``_KEEP`` closed loops of this process by their content: what the kernel
    reads (``pl._loop``, the boundary layer). A sweep's runs rebuild their planner for each seed;
    its closed loop, and so its probes, are the same."""
    h = hashlib.sha1(repr(pl.config.boundary_layer).encode())
    for v in pl._loop:
        h.update(repr((v.shape, v.dtype.str)).encode() + v.tobytes() if isinstance(v, np.ndarray) else repr(v).encode())
    key = h.digest()
    if key not in _PROBES:
        _PROBES[key] = _probe_all(pl)
        while len(_PROBES) > _KEEP:
            _PROBES.popitem(last=False)
    _PROBES.move_to_end(key)
    return _PROBES[key]


def _probe_all(pl: Planner) -> tuple:
    N, nl, nf, q = pl.s.size, pl.nl, pl.nf, pl.agent.C.shape[0]
    S = 3 * nf
    z_s, z_r, z_n, z_g = np.zeros(N), np.zeros((nl, 3)), np.zeros((pl.n, q)), np.zeros((nf, 3))

    # a small system's probes run the kernels' Python code (``in_python``): 90 ms for paper's
    # 210, where compiling rhs_into and its helpers on a fresh install takes 5.8 s, and loading
    # them from numba's cache 0.2 s (unit vectors: each entry one product, the same numbers)
    compiled = (N + 3 * nl + pl.n * q + S) * pl.n > PROBES_IN_PYTHON

    def probe(kind, size, shape):
        d, uu, vv = [], [], []
        for j in range(size):
            e = np.zeros(size)
            e[j] = 1.0
            args = [z_s, z_r, z_n, z_g]
            args[kind] = e.reshape(shape)
            ds, u, v = pl._rhs(args[0], args[1], args[2], args[3], compiled=compiled)
            d.append(ds)
            uu.append(u.ravel())
            vv.append(v.ravel())
        return np.array(d).T, np.array(uu).T, np.array(vv).T

    M, Us, Ks = probe(0, N, (N,))
    F, Ur, _ = probe(1, 3 * nl, (nl, 3))
    G, _, _ = probe(2, pl.n * q, (pl.n, q))
    E, Ug, _ = probe(3, S, (nf, 3))
    return M, Us, Ks, F, Ur, G, E, Ug
