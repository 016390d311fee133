"""Large localizable formations for scaling runs and benchmarks.

Followers sit on a grid; each takes as neighbours the four nearest agents placed before it
whose displacements span R^3 (non-coplanar). Omega_ff is then lower triangular with a
nonzero diagonal (sum of weights != 0 for non-coplanar neighbours), so the formation is
localizable by construction, and every follower has exactly four neighbours: the graph is
sparse and the planner's cost per step is linear in n.
"""

from __future__ import annotations

import numpy as np

__all__ = ["lattice_formation"]


def lattice_formation(n: int, spacing: float = 2.0, seed: int = 0):
    """(nominal (n, 3), neighbors, leaders) for n >= 5 agents; 4 leaders first."""
    if n < 5:
        raise ValueError("a lattice formation needs at least 5 agents")
    rng = np.random.default_rng(seed)
    nf = n - 4
    side = int(np.ceil(np.cbrt(nf * 4)))  # long in x, the corridor axis
    ny = nz = max(1, int(np.ceil(np.sqrt(nf / side))))
    nx = int(np.ceil(nf / (ny * nz)))
    grid = np.array([(i, j, k) for i in range(nx) for j in range(ny) for k in range(nz)], float)[:nf]
    grid = (grid - grid.mean(axis=0)) * spacing
    grid += rng.uniform(-0.05, 0.05, grid.shape) * spacing  # break exact coplanarity of the grid
    ext = np.ptp(grid, axis=0) / 2 + spacing
    leaders = np.array([[ext[0], 0, 0], [-ext[0], ext[1], -ext[2]], [-ext[0], -ext[1], -ext[2]],
                        [-ext[0], 0, ext[2]]])
    pts = np.vstack([leaders, grid[np.argsort(np.linalg.norm(grid - leaders[0], axis=1))]])
    nb = {}
    for i in range(4, n):
        d = np.linalg.norm(pts[:i] - pts[i], axis=1)
        cand = list(np.argsort(d))
        chosen = cand[:3]
        for c in cand[3:]:
            e = pts[chosen + [c]] - pts[i]
            if np.linalg.matrix_rank(e[1:] - e[0], tol=1e-6 * spacing) == 3:
                chosen.append(c)
                break
        else:  # pragma: no cover - cannot happen with 4 non-coplanar leaders
            raise ValueError(f"agent {i}: no non-coplanar neighbour set")
        nb[i] = [int(c) for c in chosen]
    return pts, nb, [0, 1, 2, 3]
