"""Large localizable formations for scaling runs and benchmarks: a tetrahedral lattice and a box grid.

Four leaders span a tetrahedron; followers fill a box-shaped grid inside it. Each follower,
placed in turn, takes as neighbours the four vertices of the tetrahedron that contains it
in a tetrahedralisation of the agents placed before it (which it then splits 1-to-4). Its displacement weights are then its barycentric
coordinates (all positive, summing to one): the row of Omega_f is (1, -lambda_1..4), so
``Omega_ff = I - N`` with N strictly lower triangular and row sums <= 1. Hence Omega_ff is
nonsingular, ``||Omega_ff^-1||_inf`` is bounded by the depth of the construction, and
``Omega_ff^-1 Omega_fl`` holds barycentric coordinates in the leaders (sigma <= 1). Every
follower has exactly four neighbours: the graph is sparse and the planner's cost per step is
linear in n.
"""

from __future__ import annotations

import numpy as np

__all__ = ["lattice_formation", "grid_formation"]


def lattice_formation(n: int, spacing: float = 2.0, seed: int = 0):
    """(nominal (n, 3), neighbors, leaders, weights) for n >= 5 agents; leaders are 0..3."""
    if n < 5:
        raise ValueError("a lattice formation needs at least 5 agents")
    rng = np.random.default_rng(seed)
    nf = n - 4
    ny = nz = max(1, int(round(np.cbrt(nf / 4))))
    nx = int(np.ceil(nf / (ny * nz)))
    grid = np.array([(i, j, k) for i in range(nx) for j in range(ny) for k in range(nz)], float)[:nf]
    grid = (grid - (np.array([nx, ny, nz]) - 1) / 2) * spacing
    grid += rng.uniform(-0.1, 0.1, grid.shape) * spacing  # generic positions: no degenerate simplex
    half = np.abs(grid).max(axis=0) + spacing
    # a tetrahedron that contains the box [-half, half]
    c = 2.0 * half
    while True:
        leaders = np.array(
            [[c[0], 0.0, -c[2] / 3], [-c[0], c[1], -c[2] / 3], [-c[0], -c[1], -c[2] / 3], [0.0, 0.0, c[2]]]
        )
        if _barycentric(leaders, np.array([[0, 1, 2, 3]]), grid).min() > 0.02:
            break
        c = 1.2 * c
    order = np.argsort(np.linalg.norm(grid / half, axis=1))  # from the centre outwards
    pts = np.vstack([leaders, grid[order]])
    tets = np.array([[0, 1, 2, 3]])
    nb, w = {}, {}
    for i in range(4, n):
        lam = _barycentric(pts, tets, pts[i])
        inside = np.flatnonzero(lam.min(axis=1) > -1e-12)
        if inside.size == 0:  # pragma: no cover - the leaders' tetrahedron contains the grid
            raise ValueError(f"agent {i} lies outside the leaders' hull")
        k = int(inside[np.argmax(lam[inside].min(axis=1))])
        verts = tets[k]
        nb[i] = [int(v) for v in verts]
        w[i] = lam[k].tolist()  # sum_j w_ij (r_i - r_j) = 0 with w = lambda: r_i = sum_j lambda_j r_j
        a, b, c, d = verts
        tets = np.vstack([np.delete(tets, k, axis=0), [[i, b, c, d], [a, i, c, d], [a, b, i, d], [a, b, c, i]]])
    return pts, nb, [0, 1, 2, 3], w


def _barycentric(pts: np.ndarray, tets: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of p (3,) in each tetrahedron (T, 4), or of points p (P, 3) in one (P, 4)."""
    v = pts[tets]  # (T, 4, 3)
    m = (v[:, :3] - v[:, 3:4]).transpose(0, 2, 1)  # (T, 3, 3)
    if p.ndim == 2:
        b = np.linalg.solve(m[0], (p - v[0, 3]).T).T
    else:
        b = np.linalg.solve(m, (p - v[:, 3])[:, :, None])[:, :, 0]
    return np.hstack([b, 1 - b.sum(axis=1, keepdims=True)])


def grid_formation(shape: tuple[int, int, int], spacing: float = 2.0) -> tuple[np.ndarray, list[int]]:
    """A box grid of ``nx * ny * nz`` agents ``spacing`` apart, centred on the origin, and its eight
    corners as leaders: (nominal (n, 3), leaders). Every other agent lies in the hull of its
    Delaunay neighbours, so :func:`swarm.planning.graph.formation_graph` gives it non-negative
    weights and the formation is localizable with ``sigma`` barycentric in the corners."""
    nx, ny, nz = (int(s) for s in shape)
    if min(nx, ny, nz) < 2:
        raise ValueError(f"a grid formation needs at least 2 agents along each axis, got {shape}")
    idx = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    pts = (idx - (np.array([nx, ny, nz]) - 1) / 2) * spacing
    corner = np.all((idx == 0) | (idx == np.array([nx, ny, nz]) - 1), axis=1)
    return pts.astype(float), np.flatnonzero(corner).tolist()
