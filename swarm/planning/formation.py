"""Formation geometry of Fang & Xie, Sec. II-A: displacement constraints and follower matrices.

Pure numerics (numpy/scipy). Notation follows the paper:

* ``e_ij = r_i - r_j`` and a follower's displacement constraint ``sum_j w_ij e_ij = 0``
  (eq. ``root``), its weights from the null space of ``[e_ij ...]`` (eq. ``element``);
* the follower matrix ``Omega_f`` (n_f x n, eq. ``zer``) and its blocks
  ``Omega_fl``/``Omega_ff`` (eq. ``aef``);
* ``Omega_bar = Omega_ff^-1 Omega_f`` (eq. ``zero1``) and
  ``Omega_hat = Omega_ff^T Omega_f`` (eq. ``zero2``).

Weight rule when a follower has more neighbours than it needs (null space of
dimension > 1): the weight vector is the orthogonal projection of the all-ones vector
onto the null space, normalised to unit norm. Among unit weight vectors this one has the
largest diagonal entry ``sum_j w_ij`` of ``Omega_ff``, which pushes the matrix towards
diagonal dominance (good conditioning), and it does not depend on the basis the SVD
returns, so the choice is deterministic. With an exactly one-dimensional null space it is
the unique weight vector up to scale. Every row is scaled to unit norm; its diagonal entry
``sum_j w_ij = ||P 1||`` (P the projector onto the null space) is then positive, unless every
weight vector sums to zero, where the row is the SVD's first null vector with its sign. No result
depends on a row's sign: with a diagonal D of signs (D^2 = I), ``Omega_bar``, ``Omega_hat``,
``Omega_ff^T Omega_ff`` (c1's bound, Theorem 3), ``sigma`` and the singular values of ``Omega_ff``
are unchanged; ``Omega_bar`` and ``sigma`` do not depend on a row's scale either.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import SwarmError

__all__ = ["FormationError", "FollowerMatrix", "follower_matrix", "displacement_weights", "follower_shape"]

_TOL = 1e-9


class FormationError(SwarmError):
    """A nominal formation, its graph or its leader set is unusable; the message says why."""


def _null_space(mat: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (k x r) of the null space of ``mat`` (d x k)."""
    _, s, vt = np.linalg.svd(mat)
    scale = max(s[0] if s.size else 0.0, 1.0)
    rank = int(np.sum(s > rtol * scale))
    return vt[rank:].T


def displacement_weights(nominal: np.ndarray, i: int, neighbors: Sequence[int]) -> np.ndarray:
    """Weights ``w_ij`` of follower ``i`` over ``neighbors`` with ``sum_j w_ij e_ij = 0``.

    Solves eq. (element): the weight vector lies in the null space of ``[e_ij e_ik ...]``
    (d x k). Covers the paper's cases (i)-(iii) (four non-coplanar, three coplanar or two
    colinear neighbours in 3-D) and larger neighbour sets with the rule in the module doc.
    Returns a unit vector; its sum, the follower's diagonal entry in Omega_ff, is ``||P 1|| > 0``
    (P the projector onto the null space) unless every weight vector sums to zero.
    """
    r = np.asarray(nominal, dtype=float)
    nb = list(neighbors)
    e = r[i][:, None] - r[nb].T  # (d, k): columns e_ij
    basis = _null_space(e)
    if basis.shape[1] == 0:
        raise FormationError(
            f"follower {i}: neighbours {nb} admit no nonzero weight vector (their displacements "
            f"e_ij are linearly independent); add a neighbour, or pick neighbours that are "
            f"coplanar/colinear with agent {i}"
        )
    ones = np.ones(len(nb))
    w = basis @ (basis.T @ ones)
    if np.linalg.norm(w) < 1e-9:  # every weight vector sums to zero: take the first basis vector
        w = basis[:, 0]
    return w / np.linalg.norm(w)


@dataclass(frozen=True)
class FollowerMatrix:
    """Follower matrix of a nominal formation and the matrices derived from it.

    Columns follow the agents' order in ``nominal``; rows follow the followers in increasing
    index. ``omega_fl`` has the leaders' columns (in ``leaders`` order, increasing),
    ``omega_ff`` the followers' columns.
    """

    nominal: np.ndarray  # (n, d) nominal configuration r
    leaders: tuple[int, ...]  # leader indices, increasing
    followers: tuple[int, ...]  # follower indices, increasing
    neighbors: Mapping[int, tuple[int, ...]]
    weights: Mapping[int, np.ndarray]  # follower -> w_ij over its neighbours
    omega_f: np.ndarray  # (n_f, n), eq. (zer)
    omega_fl: np.ndarray  # (n_f, n_l)
    omega_ff: np.ndarray  # (n_f, n_f)
    localizable: bool
    condition: float  # 2-norm condition number of omega_ff (inf if singular)
    omega_bar: np.ndarray | None = field(default=None)  # (n_f, n), eq. (zero1)
    omega_hat: np.ndarray | None = field(default=None)  # (n_f, n), eq. (zero2)

    @property
    def n(self) -> int:
        return self.nominal.shape[0]

    @property
    def dim(self) -> int:
        return self.nominal.shape[1]

    @cached_property
    def sigma_matrix(self) -> np.ndarray:
        """``Omega_ff^-1 Omega_fl`` (n_f x n_l); its entries are the paper's sigma_ij. Solved once
        (a dense n_f x n_f solve: 24 ms at 1,000 agents) and read-only."""
        sigma = np.linalg.solve(self.omega_ff, self.omega_fl)
        sigma.flags.writeable = False
        return sigma

    def require_localizable(self) -> None:
        """Raise FormationError naming the undetermined followers if Omega_ff is singular."""
        if self.localizable:
            return
        # not localizable: s_min <= 1e-12 s_max, so the null space at 1e-8 is never empty
        basis = _null_space(self.omega_ff, rtol=1e-8)
        bad = [self.followers[k] for k in np.flatnonzero(np.abs(basis).max(axis=1) > 1e-6)]
        raise FormationError(
            f"formation is not localizable: Omega_ff is singular (condition {self.condition:.3g}); "
            f"followers {bad} are left undetermined by the leaders; give them neighbours that "
            f"tie them to the leaders, or add leaders"
        )


def follower_matrix(
    nominal: np.ndarray,
    neighbors: Mapping[int, Sequence[int]],
    leaders: Sequence[int],
    weights: Mapping[int, Sequence[float]] | None = None,
) -> FollowerMatrix:
    """Build the follower matrix of the nominal formation ``(G, r)``.

    Args:
        nominal: (n, d) nominal positions r, d = 2 or 3.
        neighbors: follower index -> its neighbour indices N_i.
        leaders: the leader indices (at least d + 1, affinely spanning R^d).
        weights: optional follower -> w_ij (same order as its neighbours), e.g. the paper's;
            they are checked against eq. (root). Missing followers get computed weights.

    Raises:
        FormationError: collocated agents, unknown or repeated indices, a follower without
            neighbours or without a weight vector, too few or degenerate leaders. A singular
            ``Omega_ff`` is reported through ``localizable``; call ``require_localizable``.
    """
    r = _checked_nominal(nominal)
    lead = _checked_leaders(r, leaders)
    follow = [k for k in range(r.shape[0]) if k not in lead]
    if not follow:
        raise FormationError(f"leaders: every agent is a leader ({lead}); a formation needs at least one follower")
    nb_clean = _checked_neighbors(r.shape[0], neighbors, lead, follow)
    w_all, omega_f = _omega_f(r, nb_clean, follow, weights)
    omega_fl = omega_f[:, lead]
    omega_ff = omega_f[:, follow]
    localizable, cond, bar, hat = _derived(omega_f, omega_ff, follow)
    return FollowerMatrix(
        nominal=r,
        leaders=tuple(lead),
        followers=tuple(follow),
        neighbors=nb_clean,
        weights=w_all,
        omega_f=omega_f,
        omega_fl=omega_fl,
        omega_ff=omega_ff,
        localizable=localizable,
        condition=cond,
        omega_bar=bar,
        omega_hat=hat,
    )


def _derived(
    omega_f: np.ndarray, omega_ff: np.ndarray, follow: list[int]
) -> tuple[bool, float, np.ndarray | None, np.ndarray | None]:
    """Localizability, the condition number of ``Omega_ff`` (n_f, n_f), and, when localizable,
    ``Omega_bar`` (eq. zero1, its followers' block exactly the identity) and ``Omega_hat``
    (eq. zero2), both (n_f, n)."""
    s = np.linalg.svd(omega_ff, compute_uv=False)
    localizable = bool(s[-1] > 1e-12 * s[0])  # condition below 1e12 (s[0] = 0: not localizable)
    cond = float(s[0] / s[-1]) if localizable else np.inf
    bar = hat = None
    if localizable:
        bar = np.linalg.solve(omega_ff, omega_f)
        bar[:, follow] = np.eye(len(follow))  # exact identity block (eq. zero1)
        hat = omega_ff.T @ omega_f
    return localizable, cond, bar, hat


def _checked_nominal(nominal: np.ndarray) -> np.ndarray:
    """The nominal formation as an (n, d) float array, d = 2 or 3, finite, no two agents at one
    point (Assumption 1); FormationError otherwise."""
    r = np.asarray(nominal, dtype=float)
    if r.ndim != 2 or r.shape[1] not in (2, 3) or r.shape[0] < 2:
        raise FormationError(f"nominal formation must be an (n, 2) or (n, 3) array with n >= 2, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise FormationError("nominal formation has non-finite coordinates")
    n = r.shape[0]
    diff = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1)
    iu = np.triu_indices(n, 1)
    close = np.flatnonzero(diff[iu] < 1e-9 * max(1.0, float(np.abs(r).max())))
    if close.size:
        a, b = iu[0][close[0]], iu[1][close[0]]
        raise FormationError(f"agents {a} and {b} are collocated at {r[a].tolist()} (Assumption 1)")
    return r


def _agent_index(k, what: str, n: int) -> int:
    """``k`` as an agent index in 0..n-1; FormationError naming ``what`` otherwise."""
    if not isinstance(k, (int, np.integer)) or not 0 <= int(k) < n:
        raise FormationError(f"{what}: unknown agent index {k!r} (agents are 0..{n - 1})")
    return int(k)


def _checked_leaders(r: np.ndarray, leaders: Sequence[int]) -> list[int]:
    """The leader indices, increasing: known, distinct, at least d + 1 and affinely spanning R^d
    (Remark 2); FormationError otherwise."""
    n, d = r.shape
    lead = sorted({_agent_index(k, "leaders", n) for k in leaders})
    if len(lead) != len(list(leaders)):
        raise FormationError(f"leaders: repeated index in {list(leaders)}")
    if len(lead) < d + 1:
        raise FormationError(
            f"leaders: {len(lead)} leaders {lead}, but {d + 1} are needed in {d}-D (Remark 2); add leaders"
        )
    span = np.linalg.matrix_rank(r[lead[1:]] - r[lead[0]], tol=1e-9 * max(1.0, float(np.abs(r).max())))
    if span < d:
        raise FormationError(
            f"leaders {lead} do not affinely span R^{d} (they are "
            f"{'colinear' if span == 1 else 'coplanar'}); choose leaders that do"
        )
    return lead


def _checked_neighbors(
    n: int, neighbors: Mapping[int, Sequence[int]], lead: list[int], follow: list[int]
) -> dict[int, tuple[int, ...]]:
    """Each follower's neighbour indices N_i: known, distinct, not itself, at least one; only
    followers may have neighbours. FormationError otherwise."""
    nb_map = {_agent_index(k, "neighbors", n): v for k, v in neighbors.items()}
    for i in nb_map:
        if i in lead:
            raise FormationError(f"neighbors: agent {i} is a leader; only followers have displacement constraints")
    nb_clean: dict[int, tuple[int, ...]] = {}
    for i in follow:
        raw = list(nb_map.get(i, ()))
        if not raw:
            raise FormationError(f"follower {i} has no neighbours; give it at least 2")
        nb = [_agent_index(j, f"neighbors of follower {i}", n) for j in raw]
        if i in nb:
            raise FormationError(f"follower {i} lists itself as a neighbour")
        if len(set(nb)) != len(nb):
            raise FormationError(f"follower {i}: repeated neighbour in {nb}")
        nb_clean[i] = tuple(nb)
    return nb_clean


def _given_weights(r: np.ndarray, i: int, nbr: tuple[int, ...], given: Sequence[float]) -> np.ndarray:
    """Follower ``i``'s given weights over ``nbr`` (k,), checked against eq. (root): the right
    count, not all zero, ``sum_j w_ij e_ij = 0`` to a tolerance relative to the weights and the
    formation's size."""
    w = np.asarray(given, dtype=float)
    if w.shape != (len(nbr),):
        raise FormationError(f"weights of follower {i}: expected {len(nbr)} values, got {w.shape}")
    resid = np.linalg.norm((r[i][:, None] - r[list(nbr)].T) @ w)
    if not np.any(w != 0) or resid > 1e-6 * max(1.0, np.abs(w).sum() * np.abs(r).max()):
        raise FormationError(
            f"weights of follower {i} violate the displacement constraint sum_j w_ij e_ij = 0 (residual {resid:.3g})"
        )
    return w


def _omega_f(
    r: np.ndarray,
    nb_clean: Mapping[int, tuple[int, ...]],
    follow: list[int],
    weights: Mapping[int, Sequence[float]] | None,
) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """Each follower's weights (given, or from :func:`displacement_weights`) and the follower
    matrix ``Omega_f`` (n_f, n) of eq. (zer): row i has ``-w_ij`` at its neighbours and
    ``sum_j w_ij`` at i."""
    w_all: dict[int, np.ndarray] = {}
    omega_f = np.zeros((len(follow), r.shape[0]))
    for row, i in enumerate(follow):
        nbr = nb_clean[i]
        if weights is not None and i in weights:
            w = _given_weights(r, i, nbr, weights[i])
        else:
            w = displacement_weights(r, i, nbr)
        w_all[i] = w
        omega_f[row, list(nbr)] = -w
        omega_f[row, i] = w.sum()
    return w_all, omega_f


def follower_shape(fm: FollowerMatrix, g_l: np.ndarray) -> np.ndarray:
    """Followers' shape ``g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l`` (eq. vcon1), g_l: (..., n_l, d)."""
    return -np.einsum("fl,...ld->...fd", fm.sigma_matrix, g_l)
