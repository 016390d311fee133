"""Neighbour sets and weights for any nominal point cloud and any leader set (Fang & Xie, Sec. II-A).

Pure numerics (numpy/scipy). Given a nominal formation r (n, d), d = 2 or 3, and its leaders,
:func:`formation_graph` picks each follower's neighbour set N_i and weights w_ij with
``sum_j w_ij (r_i - r_j) = 0`` (eq. root), then checks that the formation is localizable
(``Omega_ff`` nonsingular, eq. aef) and refuses with one :class:`FormationError` line when not.

Neighbours: the agents joined to i by an edge of the Delaunay triangulation of r (``"delaunay"``,
about 14 a follower in 3-D), or its k nearest agents (``"knn"``, cKDTree); where they leave r_i
outside their affine hull (a corner of the cloud with only d Delaunay neighbours), the nearest
other agents join them until it is inside. Neighbours whose weight comes out zero (a follower on
a grid line needs only its two neighbours on the line) are dropped: they would be edges that carry
nothing.

Weights, per follower, over the affine space ``{w : E_i w = 0, 1^T w = 1}`` (E_i = [e_ij ...],
d x k): the least-norm point ``w_mn`` (lstsq); where it has negative entries and r_i lies in the
convex hull of its neighbours, the midpoint between ``w_mn`` and the nearest point of the
segment from a non-negative solution ``w_+`` (NNLS) to ``w_mn`` where the weights turn
negative, so every weight stays >= 0 and as many as possible are > 0. A follower inside the
hull of its neighbours (every follower of a Delaunay graph that is not a vertex of the cloud's
own hull) therefore gets weights >= 0 summing to one: its row of ``Omega_ff`` is
``(1, -w_ij over the followers)``, a Z-matrix row with row sum ``sum_{j in leaders} w_ij >= 0``.
If every follower has such weights and reaches a follower with a leader neighbour along edges
of positive weight, ``Omega_ff`` is a weakly chained diagonally dominant M-matrix, hence
nonsingular: the Delaunay graph of a cloud whose hull vertices are all leaders is localizable.
A follower on the hull keeps the signed ``w_mn``, and localizability is then checked numerically.

The check is about linear in n for a sparse graph: a sparse LU of ``Omega_ff`` (SuperLU) and a
1-norm estimate of its inverse (Higham & Tisseur, ``onenormest``) give the condition number
``kappa_1(Omega_ff)`` (exact, dense, for small formations); a singular factor or ``kappa_1 > MAX_CONDITION`` is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import nnls
from scipy.sparse.linalg import LinearOperator, onenormest, splu
from scipy.spatial import Delaunay, QhullError, cKDTree

from .formation import FormationError

__all__ = ["FormationGraph", "formation_graph", "omega_ff_condition", "MAX_CONDITION", "METHODS"]

MAX_CONDITION = 1e10  # kappa_1(Omega_ff) above which a formation is refused as not localizable
METHODS = ("delaunay", "knn")
_TOL = 1e-9  # relative to the cloud's extent
_ZERO = 1e-12  # weights this small against a follower's largest are dropped with their edge
_DENSE_UP_TO = 200  # followers: kappa_1 computed exactly (dense) up to here, estimated above


@dataclass(frozen=True)
class FormationGraph:
    """A follower graph of a nominal formation with its weights and its follower matrix.

    ``neighbors``/``weights`` are keyed by follower index (the scenario's ``[formation]``
    tables); ``omega_f`` is the sparse follower matrix (n_f, n), rows in ``followers`` order,
    columns in agent order (eq. zer): row i holds ``sum_j w_ij`` at i and ``-w_ij`` at j.
    """

    nominal: np.ndarray  # (n, d) nominal positions r
    leaders: tuple[int, ...]  # increasing
    followers: tuple[int, ...]  # increasing
    neighbors: dict[int, tuple[int, ...]]  # follower -> N_i
    weights: dict[int, np.ndarray]  # follower -> w_ij over N_i, summing to one
    omega_f: sp.csr_matrix  # (n_f, n)
    condition: float  # kappa_1(Omega_ff), estimated
    nonnegative: int  # followers whose weights are all >= 0

    @property
    def omega_ff(self) -> sp.csr_matrix:
        """(n_f, n_f) the followers' block of Omega_f."""
        return self.omega_f[:, list(self.followers)].tocsr()

    @property
    def degree(self) -> tuple[float, int, int]:
        """(mean, min, max) number of neighbours per follower."""
        k = np.array([len(v) for v in self.neighbors.values()])
        return float(k.mean()), int(k.min()), int(k.max())

    def tables(self) -> tuple[dict[str, list[int]], dict[str, list[float]]]:
        """The ``[formation] neighbors`` and ``weights`` tables of a scenario file."""
        return (
            {str(i): [int(j) for j in nb] for i, nb in self.neighbors.items()},
            {str(i): [float(f"{x:.12g}") for x in self.weights[i]] for i in self.neighbors},
        )


def formation_graph(
    nominal: np.ndarray, leaders: Sequence[int], method: str = "delaunay", k: int | None = None
) -> FormationGraph:
    """Neighbour sets, weights and the localizability check of the nominal formation.

    Args:
        nominal: (n, d) nominal positions r (paper units), d = 2 or 3, n >= d + 2.
        leaders: at least d + 1 agent indices that affinely span R^d (Remark 2).
        method: ``"delaunay"`` (the Delaunay graph's edges) or ``"knn"`` (k nearest agents).
        k: neighbours per follower with ``"knn"`` (default 2 d + 2, at least d + 1).

    Raises:
        FormationError: one line naming the thing and the reason (shape, collocated agents,
            leaders too few or degenerate, a follower outside the affine hull of its
            neighbours, or an Omega_ff that is singular or worse conditioned than MAX_CONDITION).
    """
    r, lead = _checked(nominal, leaders)
    n, d = r.shape
    if method == "delaunay":
        nbrs = _delaunay_neighbors(r)
    elif method == "knn":
        nbrs = _knn_neighbors(r, 2 * d + 2 if k is None else k)
    else:
        raise FormationError(f"method: unknown graph {method!r}; choose one of {', '.join(METHODS)}")
    scale = max(1.0, float(np.ptp(r, axis=0).max()))
    is_leader = np.zeros(n, dtype=bool)
    is_leader[lead] = True
    follow = np.flatnonzero(~is_leader)
    neighbors, weights, rows, cols, vals = {}, {}, [], [], []
    nonneg = 0
    tree = cKDTree(r)
    for row, i in enumerate(follow):
        nb, w = _spanning(r, tree, int(i), nbrs[i], scale)
        nonneg += bool(w.min() >= 0)
        neighbors[int(i)] = tuple(int(j) for j in nb)
        weights[int(i)] = w
        rows += [row] * (len(nb) + 1)
        cols += [int(i), *nb]
        vals += [float(w.sum()), *(-w)]
    omega_f = sp.csr_matrix((vals, (rows, cols)), shape=(len(follow), n))
    cond = omega_ff_condition(omega_f[:, follow])
    if not cond <= MAX_CONDITION:
        raise FormationError(
            f"formation is not localizable: Omega_ff of the {method} graph is "
            f"{'singular' if not cond < 1e14 else f'ill-conditioned (kappa_1 {cond:.3g})'}; "
            f"make the followers on the cloud's hull leaders, or add leaders"
        )
    return FormationGraph(
        nominal=r,
        leaders=tuple(int(x) for x in lead),
        followers=tuple(int(x) for x in follow),
        neighbors=neighbors,
        weights=weights,
        omega_f=omega_f,
        condition=cond,
        nonnegative=nonneg,
    )


def _checked(nominal: np.ndarray, leaders: Sequence[int]) -> tuple[np.ndarray, list[int]]:
    """The cloud (n, d) and the sorted leaders, or FormationError naming what is wrong."""
    r = np.asarray(nominal, dtype=float)
    if r.ndim != 2 or r.shape[1] not in (2, 3) or r.shape[0] < r.shape[1] + 2:
        raise FormationError(f"nominal: expected an (n, 2) or (n, 3) array with n >= d + 2, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise FormationError("nominal: non-finite coordinates")
    n, d = r.shape
    scale = max(1.0, float(np.ptp(r, axis=0).max()))
    pairs = cKDTree(r).query_pairs(_TOL * scale, output_type="ndarray")
    if len(pairs):
        a, b = sorted(pairs[0])
        raise FormationError(f"nominal: agents {a} and {b} are collocated at {r[a].tolist()} (Assumption 1)")
    lead = sorted({int(k) for k in leaders})
    if len(lead) != len(list(leaders)) or any(not 0 <= k < n for k in lead):
        raise FormationError(f"leaders: expected distinct agent indices in 0..{n - 1}, got {list(leaders)}")
    if len(lead) < d + 1:
        raise FormationError(f"leaders: {len(lead)} leaders, but {d + 1} are needed in {d}-D (Remark 2); add leaders")
    if n - len(lead) < 1:
        raise FormationError("leaders: every agent is a leader; a formation needs at least one follower")
    span = np.linalg.matrix_rank(r[lead[1:]] - r[lead[0]], tol=_TOL * scale)
    if span < d:
        raise FormationError(
            f"leaders: {lead[:8]}{'...' if len(lead) > 8 else ''} do not affinely span R^{d} "
            f"({'colinear' if span <= 1 else 'coplanar'}); choose leaders that do"
        )
    return r, lead


def _delaunay_neighbors(r: np.ndarray) -> list[np.ndarray]:
    """Each agent's Delaunay neighbours (the vertices it shares a simplex with), increasing."""
    try:
        tri = Delaunay(r)
    except QhullError:  # pragma: no cover - _checked's spanning leaders make the cloud full-dimensional
        raise FormationError("nominal: the cloud has no Delaunay triangulation (it is degenerate)") from None
    indptr, idx = tri.vertex_neighbor_vertices
    return [np.sort(idx[indptr[i] : indptr[i + 1]]) for i in range(len(r))]


def _knn_neighbors(r: np.ndarray, k: int) -> list[np.ndarray]:
    n, d = r.shape
    if not d + 1 <= k < n:
        raise FormationError(f"k: {k} neighbours per follower; choose {d + 1} <= k < {n}")
    _, idx = cKDTree(r).query(r, k + 1)
    return [np.sort(row[row != i][:k]) for i, row in enumerate(idx)]


def _spanning(r: np.ndarray, tree: cKDTree, i: int, nb: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Follower i's neighbours and weights; where its neighbours leave r_i outside their affine
    hull (a hull vertex of the cloud with d Delaunay neighbours), its nearest other agents join
    them one at a time until weights exist."""
    n, d = r.shape
    _, near = tree.query(r[i], min(n, len(nb) + 2 * d + 3))
    extra = [int(j) for j in np.atleast_1d(near) if j != i and j not in set(nb.tolist())]
    while True:
        try:
            w = _weights(r, i, nb, scale)
            keep = np.abs(w) > _ZERO * np.abs(w).max()  # a zero weight is no edge: drop that neighbour
            return nb[keep], w[keep] / w[keep].sum()
        except FormationError:
            if not extra:
                raise
            nb = np.sort(np.append(nb, extra.pop(0)))


def _weights(r: np.ndarray, i: int, nb: np.ndarray, scale: float) -> np.ndarray:
    """w (k,) with E_i w = 0 and sum w = 1 (module doc): non-negative where r_i is in the
    neighbours' hull, else the least-norm solution; FormationError if there is none."""
    e = (r[i] - r[nb]).T / scale  # (d, k) columns e_ij
    a = np.vstack([e, np.ones(len(nb))])
    b = np.zeros(len(a))
    b[-1] = 1.0
    w_mn = np.linalg.lstsq(a, b, rcond=None)[0]
    if np.linalg.norm(a @ w_mn - b) > 1e-8:
        raise FormationError(
            f"neighbors: follower {i} is outside the affine hull of its neighbours "
            f"{nb.tolist()[:8]}: no weights satisfy eq. (root); give it neighbours around it"
        )
    if w_mn.min() >= 0:
        return w_mn
    w_pos, res = nnls(a, b)
    if res > 1e-10:  # r_i outside its neighbours' hull: signed weights
        return w_mn
    neg = w_mn < 0  # w_pos + s (w_mn - w_pos) >= 0 up to s_max < 1
    s_max = float(np.min(w_pos[neg] / (w_pos[neg] - w_mn[neg])))
    w = w_pos + 0.5 * s_max * (w_mn - w_pos)
    return np.clip(w, 0.0, None) / np.clip(w, 0.0, None).sum()


def omega_ff_condition(omega_ff: np.ndarray | sp.spmatrix) -> float:
    """kappa_1 = ||Omega_ff||_1 ||Omega_ff^-1||_1 of a follower block (n_f, n_f), dense or sparse;
    inf if singular. Exact (dense) up to
    ``_DENSE_UP_TO`` followers, above that the inverse's norm is estimated from the sparse LU
    (``onenormest``, t = 4: a lower bound, exact in most cases)."""
    omega_ff = sp.csc_matrix(omega_ff)
    m = omega_ff.shape[0]
    if m <= _DENSE_UP_TO:
        c = float(np.linalg.cond(omega_ff.toarray(), 1))
        return c if np.isfinite(c) else float("inf")
    try:
        lu = splu(omega_ff)
    except RuntimeError:  # "Factor is exactly singular"
        return float("inf")
    if np.abs(lu.U.diagonal()).min() == 0:
        return float("inf")
    inv = LinearOperator((m, m), matvec=lu.solve, rmatvec=lambda x: lu.solve(x, trans="T"), dtype=float)
    return float(abs(omega_ff).sum(axis=0).max() * onenormest(inv, t=4))
