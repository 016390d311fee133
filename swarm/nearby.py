"""Pairs of points close to each other: the drones' least distance (the log), drones that start
inside each other and agents that meet (the checks of a scenario).

A few points are measured pair by pair with numpy: up to ``ALL_PAIRS`` points (2,016 pairs) that
is quicker than building a KD-tree, and a run of a small swarm never imports ``scipy.spatial``
(0.06 to 0.14 s of its start). More points go to scipy's ``cKDTree``, which never measures all
pairs. Both give the same pairs, in the same order (i < j, sorted).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["ALL_PAIRS", "close_pairs", "nearest_distance", "nearest_distances"]

ALL_PAIRS = 64  # points up to which every pair is measured


@lru_cache(maxsize=8)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _distances(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    i, j = _pairs(len(points))
    return i, j, np.linalg.norm(points[i] - points[j], axis=1)


def close_pairs(points: np.ndarray, r: float) -> np.ndarray:
    """(P, 2) int64: the index pairs (i, j), i < j, of the points (N, 3) at most ``r`` apart,
    sorted by i, then j."""
    if len(points) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if len(points) <= ALL_PAIRS:
        i, j, d = _distances(points)
        keep = d <= r
        return np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(r, output_type="ndarray").astype(np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def nearest_distance(points: np.ndarray, below: float = np.inf) -> float:
    """min(below, the least distance (m) between two of the points (N, 3)), N >= 2.

    Many points: from a KD-tree, each point's nearest other point (``query``, k = 2), or, given a
    finite ``below`` (the running minimum), only the pairs closer than it (``query_pairs``: usually
    none, half the full query's cost at 1,000 drones)."""
    if len(points) <= ALL_PAIRS:
        return float(min(below, _distances(points)[2].min()))
    from scipy.spatial import cKDTree

    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)  # cheaper to build, as quick to query
    if not np.isfinite(below):
        d, _ = tree.query(points, k=2)
        return float(d[:, 1].min())
    pairs = tree.query_pairs(below, output_type="ndarray")
    if not len(pairs):
        return float(below)
    return float(min(below, np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1).min()))


def nearest_distances(frames: np.ndarray) -> float:
    """The least distance (m) between two points of one frame, over the frames (T, N, 3), N >= 2:
    a few points' pairs in all frames at once, many points' frame by frame (``nearest_distance``
    with the running minimum). Each pair's distance is computed as ``nearest_distance`` computes it."""
    least = np.inf
    if frames.shape[1] <= ALL_PAIRS:
        i, j = _pairs(frames.shape[1])
        block = max(1, 100_000 // len(i))  # frames at a time: a few MB, whatever the run's length
        for k in range(0, len(frames), block):
            f = frames[k : k + block]
            least = min(least, float(np.linalg.norm(f[:, i] - f[:, j], axis=2).min()))
        return least
    for points in frames:
        least = nearest_distance(points, least)
    return least
