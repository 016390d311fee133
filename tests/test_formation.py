"""Formation geometry against the paper's numbers, invariances, and bad input."""

from fractions import Fraction

import numpy as np
import scipy.linalg as sl
import pytest
from hypothesis import assume, given, settings, strategies as st
from numpy.testing import assert_allclose

from swarm.planning.formation import FormationError, follower_matrix, follower_shape
from conftest import PAPER_NB, PAPER_OFF, PAPER_OFL, PAPER_R, PAPER_W


def _same_up_to_row_scale(a, b):
    for ra, rb in zip(a, b):
        k = np.argmax(np.abs(rb))
        assert_allclose(ra * (rb[k] / ra[k]), rb, atol=1e-12)


def test_paper_omega_up_to_row_scale(paper_fm):
    _same_up_to_row_scale(paper_fm.omega_fl, PAPER_OFL)
    _same_up_to_row_scale(np.hstack([paper_fm.omega_fl, paper_fm.omega_ff]), np.hstack([PAPER_OFL, PAPER_OFF]))
    assert paper_fm.localizable


def test_paper_omega_bar_exact(paper_fm):
    paper_bar = np.linalg.solve(PAPER_OFF, np.hstack([PAPER_OFL, PAPER_OFF]))
    assert_allclose(paper_fm.omega_bar, paper_bar, atol=1e-12)


def test_paper_omega_hat_with_paper_weights():
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3], weights=PAPER_W)
    simf = np.array([[4, -4, -2, -2, 4, 0, 0], [4, 0, -7, -1, 0, 5, -1], [0, 0, 1, -1, 0, -1, 1]], float)
    assert_allclose(fm.omega_fl, PAPER_OFL, atol=0)
    assert_allclose(fm.omega_ff, PAPER_OFF, atol=0)
    assert_allclose(fm.omega_hat, simf, atol=1e-12)  # eq. (simf)


def test_paper_follower_shapes(paper_fm):
    g_l1 = np.array([6, 0, -2, 0, 0, -2, 0, 6, -2, 0, -6, -2], float).reshape(4, 3)  # eq. (po1)
    assert_allclose(follower_shape(paper_fm, g_l1).ravel(), [-6, 0, -2, -6, 6, -2, -6, -6, -2], atol=1e-12)  # eq. (po2)
    g_l2 = np.array([6, 0, -2, 3, 0, -2, 0, 0, -2, -2, 0, -2], float).reshape(4, 3)
    assert_allclose(follower_shape(paper_fm, g_l2).ravel(), [-4, 0, -2, -7, 0, -2, -9, 0, -2], atol=1e-12)
    assert_allclose(follower_shape(paper_fm, PAPER_R[:4]), PAPER_R[4:], atol=1e-12)  # r_f from r_l


def test_fig_lo_2d_example_fractions():
    # Fig. (lo): i, j, k leaders; h, m, g followers; eq. (o1)-(o4)
    r = np.array([[2, 0], [3, 0], [1, 2], [3, 3], [6, 1], [7, 3]], float)
    nb = {3: [0, 1, 2], 4: [0, 1, 3], 5: [1, 3, 4]}
    fm = follower_matrix(r, nb, [0, 1, 2])
    ofl = np.array([[-1, Fraction(5, 6), Fraction(1, 2)], [-1, Fraction(11, 9), 0], [0, -1, 0]], dtype=object).astype(float)
    off = np.array([[Fraction(-1, 3), 0, 0], [Fraction(1, 9), Fraction(-1, 3), 0],
                    [Fraction(5, 8), Fraction(3, 2), Fraction(-9, 8)]], dtype=object).astype(float)
    _same_up_to_row_scale(np.hstack([fm.omega_fl, fm.omega_ff]), np.hstack([ofl, off]))
    assert fm.localizable
    assert_allclose(fm.omega_bar, np.linalg.solve(off, np.hstack([ofl, off])), atol=1e-12)


# ---------------------------------------------------------------- properties
@st.composite
def formations(draw):
    """Random localizable formations: 4 leaders, followers with 4 generic, 3 coplanar or 2 colinear neighbours."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n_f = draw(st.integers(1, 6))
    pts = list(rng.normal(size=(4, 3)) * 3)
    nb = {}
    for i in range(4, 4 + n_f):
        kind = draw(st.sampled_from(["generic", "coplanar", "colinear", "extra"]))
        prev = list(range(len(pts)))
        if kind == "generic":
            js = list(rng.choice(prev, 4, replace=False))
            p = rng.normal(size=3) * 3
        elif kind == "coplanar":  # i in the plane of 3 neighbours
            js = list(rng.choice(prev, 3, replace=False))
            a, b = rng.normal(size=2)
            p = pts[js[0]] + a * (pts[js[1]] - pts[js[0]]) + b * (pts[js[2]] - pts[js[0]])
        elif kind == "colinear":  # i on the line through 2 neighbours
            js = list(rng.choice(prev, 2, replace=False))
            a = rng.uniform(-2, 3)
            while abs(a) < 0.1 or abs(a - 1) < 0.1:
                a = rng.uniform(-2, 3)
            p = pts[js[0]] + a * (pts[js[1]] - pts[js[0]])
        else:  # more neighbours than needed
            js = list(rng.choice(prev, min(len(prev), 5), replace=False))
            p = rng.normal(size=3) * 3
        pts.append(p)
        nb[i] = [int(j) for j in js]
    return np.array(pts), nb


@settings(max_examples=60, deadline=None)
@given(formations())
def test_rows_annihilate_nominal(f):
    r, nb = f
    fm = follower_matrix(r, nb, [0, 1, 2, 3])
    assert_allclose(fm.omega_f @ r, 0, atol=1e-9 * np.abs(r).max())
    # and every affine image of r (Lemma 1's premise): Omega_f (r A^T + 1 c^T) = 0
    rng = np.random.default_rng(len(nb))
    a, c = rng.normal(size=(3, 3)), rng.normal(size=3)
    assert_allclose(fm.omega_f @ (r @ a.T + c), 0, atol=1e-8 * (1 + np.abs(r).max()) * (1 + np.abs(a).max()))


@settings(max_examples=60, deadline=None)
@given(formations(), st.floats(0.1, 10), st.booleans())
def test_omega_bar_invariant_to_row_scale(f, scale, flip):
    r, nb = f
    fm = follower_matrix(r, nb, [0, 1, 2, 3])
    assume(fm.localizable)
    i = fm.followers[0]
    w = {i: fm.weights[i] * scale * (-1 if flip else 1)}
    fm2 = follower_matrix(r, nb, [0, 1, 2, 3], weights=w)
    assert_allclose(fm2.omega_bar, fm.omega_bar, atol=1e-8 * max(1, np.abs(fm.omega_bar).max()))


def test_omega_f_does_not_depend_on_the_order_of_neighbour_lists():
    """Over-determined followers (5..8 neighbours): reordering each list changes nothing."""
    rng = np.random.default_rng(3)
    r = rng.normal(size=(9, 3))
    nb = {i: list(range(i)) for i in range(4, 9)}
    a = follower_matrix(r, nb, [0, 1, 2, 3])
    shuffled = {i: list(rng.permutation(v)) for i, v in nb.items()}
    assert any(shuffled[i] != nb[i] for i in nb)
    b = follower_matrix(r, {i: [int(j) for j in v] for i, v in shuffled.items()}, [0, 1, 2, 3])
    assert_allclose(b.omega_f, a.omega_f, atol=1e-12)
    for i in a.followers:  # unit weights with a positive sum
        assert_allclose(np.linalg.norm(a.weights[i]), 1)
        assert a.weights[i].sum() > 0


@settings(max_examples=30, deadline=None)
@given(formations(), st.floats(-np.pi, np.pi), st.floats(0.2, 5.0))
def test_rigid_motion_and_scale_of_the_nominal_leave_omega_f_unchanged(f, angle, scale):
    """Weights depend only on the shape: a rotated, scaled, translated nominal gives the same Omega_f."""
    r, nb = f
    fm = follower_matrix(r, nb, [0, 1, 2, 3])
    c, s_ = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, s_], [0, -s_, c]])
    moved = follower_matrix(scale * r @ rot.T + [3.0, -2.0, 7.0], nb, [0, 1, 2, 3])
    # rows are unit weight vectors with a positive sum; a row whose weights sum to zero has its
    # sign by convention only, so compare each row up to its sign. A follower whose weights all
    # sum to zero in a null space of dimension > 1 (its neighbours colinear, it off their line:
    # the generator can make that) has no rule-given row: skip it
    for a_row, b_row, i in zip(moved.omega_f, fm.omega_f, fm.followers):
        js = list(nb[i])
        basis = sl.null_space((r[i][:, None] - r[js].T))
        if basis.shape[1] > 1 and np.linalg.norm(basis.T @ np.ones(len(js))) < 1e-6:
            continue
        sign = 1.0 if np.dot(a_row, b_row) >= 0 else -1.0
        assert_allclose(sign * a_row, b_row, atol=1e-7)
        assert sign > 0 or abs(b_row[i]) < 1e-6  # b_row[i] = sum of the weights
    if fm.localizable:
        assert_allclose(moved.omega_bar, fm.omega_bar, atol=1e-6 * max(1.0, np.abs(fm.omega_bar).max()))


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("nominal, nb, leaders, match", [
    (np.vstack([PAPER_R[:6], PAPER_R[0]]), PAPER_NB, [0, 1, 2, 3], r"agents 0 and 6 are collocated"),
    (PAPER_R, {4: [0, 1, 2], 5: [0, 2, 3], 6: [2, 3, 5]}, [0, 1, 2, 3], r"follower 4: neighbours \[0, 1, 2\] admit no nonzero weight"),
    (PAPER_R, {4: [0, 1, 2, 9], 5: [0, 2, 3], 6: [2, 3, 5]}, [0, 1, 2, 3], r"unknown agent index 9"),
    (PAPER_R, {4: [0, 1, 2, 3], 5: [0, 2, 3]}, [0, 1, 2, 3], r"follower 6 has no neighbours"),
    (PAPER_R, {3: [0, 1, 2], 4: [0, 1, 2, 3], 5: [0, 2, 3], 6: [2, 3, 5]}, [0, 1, 2], r"3 leaders \[0, 1, 2\], but 4 are needed"),
    (PAPER_R[:4], {}, [0, 1, 2, 3], r"every agent is a leader \(\[0, 1, 2, 3\]\); a formation needs at least one follower"),
    (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [0, 1, 0], [0, 0, 1]], float),
     {4: [0, 1, 2, 3], 5: [0, 1, 2, 3]}, [0, 1, 2, 3], r"leaders \[0, 1, 2, 3\] do not affinely span R\^3 \(they are colinear\)"),
])
def test_bad_input_names_the_cause(nominal, nb, leaders, match):
    with pytest.raises(FormationError, match=match):
        follower_matrix(nominal, nb, leaders)


def test_singular_omega_ff_names_undetermined_followers():
    # followers 4 and 5 only constrain each other (and leader 0) along a line
    r = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 2, 2], [4, 4, 4]], float)
    fm = follower_matrix(r, {4: [0, 5], 5: [0, 4]}, [0, 1, 2, 3])
    assert not fm.localizable
    with pytest.raises(FormationError, match=r"followers \[4, 5\] are left undetermined"):
        fm.require_localizable()
    # with a third follower tied to the four leaders, only the undetermined pair is named
    r6 = np.vstack([r, [0.3, 0.2, 0.4]])
    fm6 = follower_matrix(r6, {4: [0, 5], 5: [0, 4], 6: [0, 1, 2, 3]}, [0, 1, 2, 3])
    with pytest.raises(FormationError, match=r"followers \[4, 5\] are left undetermined"):
        fm6.require_localizable()
