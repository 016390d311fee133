"""Follower graphs for any point cloud: weights satisfy eq. (root), Omega_ff is checked, bad clouds refused."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from swarm.planning.formation import FormationError, follower_matrix
from swarm.planning.graph import MAX_CONDITION, formation_graph
from swarm.planning.lattice import grid_formation

seeds = st.integers(0, 2 ** 32 - 1)
sizes = st.integers(20, 80)


def cloud(seed: int, n: int, d: int = 3) -> np.ndarray:
    """n points in the unit cube, at least 0.02 apart (generic: no four coplanar in practice)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, (4 * n, d))
    keep = [pts[0]]
    for p in pts[1:]:
        if len(keep) == n:
            break
        if np.min(np.linalg.norm(np.array(keep) - p, axis=1)) > 0.02:
            keep.append(p)
    return np.array(keep)


@settings(max_examples=40, deadline=None)
@given(seeds, sizes, st.sampled_from(["delaunay", "knn"]))
def test_rows_of_the_follower_matrix_annihilate_the_nominal_formation(seed, n, method):
    r = cloud(seed, n)
    hull = ConvexHull(r).vertices.tolist()
    assume(len(hull) < len(r))
    g = formation_graph(r, hull, method=method)
    assert_allclose(g.omega_f @ r, 0.0, atol=1e-10)
    for i, w in g.weights.items():
        assert_allclose(w.sum(), 1.0, rtol=1e-12)
        assert len(g.neighbors[i]) == len(w) >= 4


@settings(max_examples=40, deadline=None)
@given(seeds, sizes)
def test_a_delaunay_graph_with_the_hull_as_leaders_has_nonnegative_weights_and_is_localizable(seed, n):
    r = cloud(seed, n)
    hull = ConvexHull(r).vertices.tolist()
    assume(len(hull) < len(r))
    g = formation_graph(r, hull)
    assert g.nonnegative == len(g.followers)  # every interior Delaunay vertex is in its star's hull
    nb = {i: list(v) for i, v in g.neighbors.items()}
    fm = follower_matrix(r, nb, hull, weights=g.weights)
    assert fm.localizable
    assert_allclose(fm.omega_ff, g.omega_ff.toarray(), atol=1e-15)
    assert_allclose(g.condition, np.linalg.cond(g.omega_ff.toarray(), 1), rtol=1e-6)
    # barycentric in the leaders: each follower's place is a convex combination of the leaders'
    sigma = -fm.sigma_matrix
    assert sigma.min() >= -1e-9
    assert_allclose(sigma.sum(axis=1), 1.0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seeds, st.integers(10, 60), st.integers(4, 9))
def test_any_leaders_give_a_checked_graph_or_a_refusal(seed, n, n_l):
    r = cloud(seed, n)
    leaders = list(range(n_l))
    try:
        g = formation_graph(r, leaders)
    except FormationError as exc:
        assert "\n" not in str(exc)
        assert "localizable" in str(exc) or "span" in str(exc)
        return
    dense = g.omega_ff.toarray()
    assert np.linalg.cond(dense, 1) <= 3 * MAX_CONDITION
    assert_allclose(g.condition, np.linalg.cond(dense, 1), rtol=1e-3)
    assert_allclose(g.omega_f @ r, 0.0, atol=1e-10)


@settings(max_examples=20, deadline=None)
@given(seeds, st.integers(20, 40), st.floats(0.1, 10.0))
def test_the_graph_is_unchanged_by_a_similarity_transform(seed, n, scale):
    r = cloud(seed, n)
    hull = ConvexHull(r).vertices.tolist()
    assume(len(hull) < len(r))
    q = Rotation.random(random_state=seed).as_matrix()
    g0 = formation_graph(r, hull)
    g1 = formation_graph(scale * r @ q.T + [3.0, -2.0, 7.0], hull)
    assert g0.neighbors == g1.neighbors
    for i in g0.weights:
        assert_allclose(g1.weights[i], g0.weights[i], atol=1e-8)


def test_a_grid_with_its_corners_as_leaders_is_barycentric_in_the_corners():
    r, leaders = grid_formation((8, 6, 6), spacing=2.0)
    g = formation_graph(r, leaders)
    assert g.nonnegative == len(g.followers) == 8 * 6 * 6 - 8
    exact = np.linalg.cond(g.omega_ff.toarray(), 1)
    assert 0.5 * exact <= g.condition <= exact * (1 + 1e-9)  # onenormest: a lower bound, close
    fm = follower_matrix(r, {i: list(v) for i, v in g.neighbors.items()}, leaders, weights=g.weights)
    sigma = -fm.sigma_matrix
    assert sigma.min() >= -1e-9
    assert_allclose(sigma @ r[list(fm.leaders)], r[list(fm.followers)], atol=1e-9)  # eq. (vcon1)


def test_a_coplanar_cloud_is_refused_in_three_dimensions():
    r = cloud(3, 30)
    r[:, 2] = 0.0
    with pytest.raises(FormationError, match="coplanar"):
        formation_graph(r, ConvexHull(r[:, :2]).vertices.tolist())


def test_too_few_leaders_are_refused():
    r = cloud(4, 20)
    with pytest.raises(FormationError, match="4 are needed in 3-D"):
        formation_graph(r, [0, 1, 2])


def test_collocated_agents_are_refused():
    r = cloud(5, 20)
    r[7] = r[3]
    with pytest.raises(FormationError, match="agents 3 and 7 are collocated"):
        formation_graph(r, [0, 1, 2, 4])


def test_a_cluster_with_no_path_to_the_leaders_is_not_localizable():
    a, b = cloud(6, 20), cloud(7, 20) + [50.0, 0, 0]  # the k nearest of b's agents are all in b
    r = np.vstack([a, b])
    with pytest.raises(FormationError, match="not localizable: Omega_ff of the knn graph is singular"):
        formation_graph(r, ConvexHull(a).vertices.tolist(), method="knn", k=6)


def test_a_two_dimensional_cloud_gets_a_planar_graph():
    r = cloud(8, 40, d=2)
    g = formation_graph(r, ConvexHull(r).vertices.tolist())
    assert_allclose(g.omega_f @ r, 0.0, atol=1e-10)
    assert g.nonnegative == len(g.followers)
