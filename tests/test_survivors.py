"""Boundaries and conventions that mutation testing asks about, settled by their outcome.

Each test checks a behaviour at the boundary a mutant moves: the sign of a follower's row, the
weight rule's fallback, the index range, the collocation threshold's scale, the dtype of what a
FollowerMatrix holds, the verdicts' edges. Mutants that no input can tell apart are argued in
docs/development.md ("Equivalent mutants").
"""

import numpy as np
import pytest
from conftest import PAPER_NB, PAPER_R, PAPER_W
from numpy.testing import assert_allclose

from swarm.planning.dynamics import Integrator, design_gains
from swarm.planning.formation import FormationError, displacement_weights, follower_matrix, follower_shape

LEADERS = [0, 1, 2, 3]


# ----------------------------------------------------------------------------- a row's sign
@pytest.mark.parametrize("flip", [(4,), (5, 6), (4, 5, 6)])
def test_no_result_depends_on_the_sign_of_a_followers_row(flip):
    """A row of Omega_f times -1 is still an annihilator of the nominal formation (eq. zer). With
    D the diagonal of signs (D^2 = I): Omega_bar = (D Off)^-1 D Of, Omega_hat = Off^T D D Of,
    Off^T D D Off (c1's bound), sigma and the singular values of Off are all unchanged."""
    fm = follower_matrix(PAPER_R, PAPER_NB, LEADERS)
    neg = follower_matrix(PAPER_R, PAPER_NB, LEADERS, weights={i: -fm.weights[i] for i in flip})
    rows = [fm.followers.index(i) for i in flip]
    assert_allclose(neg.omega_f[rows], -fm.omega_f[rows], atol=0)  # the rows did flip
    assert np.all(np.diag(neg.omega_ff)[rows] < 0)
    assert_allclose(neg.omega_bar, fm.omega_bar, atol=1e-12)
    assert_allclose(neg.omega_hat, fm.omega_hat, atol=1e-12)
    assert_allclose(neg.sigma_matrix, fm.sigma_matrix, atol=1e-12)
    assert neg.condition == pytest.approx(fm.condition, rel=1e-12)
    assert neg.localizable and fm.localizable
    ag = Integrator.positions(2)
    g, g_neg = (design_gains(ag, f.omega_ff, f.sigma_matrix, c2=1.0) for f in (fm, neg))
    assert g_neg.details["c1_bound"] == pytest.approx(g.details["c1_bound"], rel=1e-12)
    assert g_neg.c1 == pytest.approx(g.c1, rel=1e-12)
    g_l = PAPER_R[:4] * 0.5
    assert_allclose(follower_shape(neg, g_l), follower_shape(fm, g_l), atol=1e-12)


def test_the_papers_own_weights_with_a_negative_diagonal_give_the_same_shape():
    """The paper's follower 5 (index 4 here) has weights summing to -2: a negative diagonal in
    Omega_ff. The planner's Omega_bar and the followers' shape are those of the computed weights."""
    paper = follower_matrix(PAPER_R, PAPER_NB, LEADERS, weights=PAPER_W)
    ours = follower_matrix(PAPER_R, PAPER_NB, LEADERS)
    assert paper.omega_ff[0, 0] == -2.0 and ours.omega_ff[0, 0] > 0
    assert_allclose(paper.omega_bar, ours.omega_bar, atol=1e-12)
    assert_allclose(follower_shape(paper, PAPER_R[:4]), PAPER_R[4:], atol=1e-12)


def test_computed_weights_sum_to_the_norm_of_the_projected_ones():
    """sum_j w_ij = ||P 1|| > 0 (P the projector onto the null space): the diagonal of Omega_ff is
    positive without a sign rule."""
    fm = follower_matrix(PAPER_R, PAPER_NB, LEADERS)
    for i in fm.followers:
        nb = list(fm.neighbors[i])
        e = PAPER_R[i][:, None] - PAPER_R[nb].T
        _, s, vt = np.linalg.svd(e)
        basis = vt[int(np.sum(s > 1e-9 * max(s[0], 1))):].T
        assert fm.weights[i].sum() == pytest.approx(np.linalg.norm(basis.T @ np.ones(len(nb))), rel=1e-12)
        assert fm.weights[i].sum() > 0


# ----------------------------------------------------------------------------- the weight rule's fallback
def _zero_sum_formation():
    """Follower 4 off the line of its neighbours 0, 1 and 5, with 1 their midpoint: its only weight
    vector is (1, -2, 1) up to scale, which sums to zero (the projection of 1 is 0)."""
    r = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 3, 3], [2, 0, 0]], float)
    return r, {4: [0, 1, 5], 5: [0, 1]}


def test_a_follower_whose_weights_all_sum_to_zero_gets_its_one_weight_vector():
    r, nb = _zero_sum_formation()
    w = displacement_weights(r, 4, nb[4])
    assert np.linalg.norm(w) == pytest.approx(1.0, rel=1e-12)
    assert_allclose(abs(w), np.array([1, 2, 1]) / np.sqrt(6), atol=1e-12)
    assert_allclose((r[4][:, None] - r[nb[4]].T) @ w, 0, atol=1e-12)  # eq. (root)
    fm = follower_matrix(r, nb, LEADERS)
    assert fm.omega_f[0, 4] == pytest.approx(0.0, abs=1e-12)  # its diagonal entry: the sum, zero
    assert not fm.localizable  # nothing ties agent 4 itself to the others


def test_singular_values_below_a_billionth_of_a_metre_count_as_zero():
    """The null space's rank cut is 1e-9 of the largest singular value, at least of 1 m: e_ij
    columns (1, 0, 0) m and (0, 1.5e-9, 0) m are independent (no weight vector), with 0.5e-9
    they are not, and a follower without neighbours has no weight vector."""
    r = np.zeros((3, 3))
    r[1] = [-1.0, 0, 0]
    r[2] = [0, -1.5e-9, 0]
    with pytest.raises(FormationError, match=r"follower 0: neighbours \[1, 2\] admit no nonzero weight"):
        displacement_weights(r, 0, [1, 2])
    r[2] = [0, -0.5e-9, 0]
    assert_allclose(abs(displacement_weights(r, 0, [1, 2])), [0.0, 1.0], atol=1e-12)
    with pytest.raises(FormationError, match=r"follower 0: neighbours \[\] admit no nonzero weight"):
        displacement_weights(r, 0, [])


@pytest.mark.parametrize("scale", [1.0, 1e3])
def test_given_weights_may_be_off_by_a_millionth_of_the_formations_size_times_their_own(scale):
    """The residual of given weights is judged against 1e-6 sum|w| max|r|: the paper's weights
    read back with six digits are accepted at any scale; 1e-4 off is refused."""
    r = PAPER_R * scale
    ok = follower_matrix(r, PAPER_NB, LEADERS, weights={5: [-2.0, 3.0, 1.0 + 1e-6]})
    assert_allclose(ok.weights[5], [-2.0, 3.0, 1.0 + 1e-6])
    with pytest.raises(FormationError, match="weights of follower 5 violate"):
        follower_matrix(r, PAPER_NB, LEADERS, weights={5: [-2.0, 3.0, 1.0 + 1e-4]})


def test_in_a_formation_under_a_metre_given_weights_may_be_off_by_a_millionth_of_a_metre():
    r = PAPER_R * 0.01  # |r| <= 6 cm, sum|w| = 6: the bound is its floor, 1e-6 m
    follower_matrix(r, PAPER_NB, LEADERS, weights={5: [-2.0, 3.0, 1.0 + 5e-6]})  # residual 6.7e-7 m
    with pytest.raises(FormationError, match=r"violate .* \(residual 1\.61e-06\)"):
        follower_matrix(r, PAPER_NB, LEADERS, weights={5: [-2.0, 3.0, 1.0 + 1.2e-5]})


@pytest.mark.parametrize("off, spans", [(1e-9, False), (1e-6, True)])
def test_leaders_within_a_billionth_of_the_formations_size_of_a_plane_are_coplanar(off, spans):
    """The leaders' affine rank is cut at 1e-9 of the formation's extent (at least 1 m), not at
    numpy's default (1e-15 of the largest singular value)."""
    r = PAPER_R.copy()
    r[:4] = [[0, 0, 0], [6, 0, 0], [0, 6, 0], [6, 6, off]]  # the fourth leader 'off' above the others' plane
    nb = {4: [0, 1, 2, 3], 5: [0, 1, 2, 3], 6: [0, 1, 2, 3]}
    if spans:
        assert follower_matrix(r, nb, LEADERS).leaders == (0, 1, 2, 3)
    else:
        with pytest.raises(FormationError, match=r"do not affinely span R\^3 \(they are coplanar\)"):
            follower_matrix(r, nb, LEADERS)


# ----------------------------------------------------------------------------- indices and scale
def test_the_last_agent_index_is_accepted_and_the_next_one_refused():
    fm = follower_matrix(PAPER_R, PAPER_NB, LEADERS)
    assert fm.followers[-1] == 6 and fm.neighbors[6] == (2, 3, 5)
    with pytest.raises(FormationError, match=r"unknown agent index 7 \(agents are 0\.\.6\)"):
        follower_matrix(PAPER_R, {**PAPER_NB, 6: [2, 3, 7]}, LEADERS)
    with pytest.raises(FormationError, match=r"unknown agent index np\.int64\(7\)|unknown agent index 7"):
        follower_matrix(PAPER_R, {**PAPER_NB, 6: [2, 3, np.int64(7)]}, LEADERS)
    assert follower_matrix(PAPER_R, {k: [np.int64(j) for j in v] for k, v in PAPER_NB.items()},
                           [np.int64(k) for k in LEADERS]).neighbors == fm.neighbors


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e6])
def test_collocation_is_judged_relative_to_the_formations_size(scale):
    """Agents closer than 1e-9 of the formation's extent (at least 1 m) are collocated."""
    r = PAPER_R * scale
    near = r.copy()
    near[6] = near[5] + [1e-7 * max(1.0, scale * 6), 0, 0]  # 1e-7 of the extent: two agents
    with pytest.raises(FormationError, match="collocated"):
        follower_matrix(np.vstack([r[:6], r[5] + [1e-10 * max(1.0, scale * 6), 0, 0]]), PAPER_NB, LEADERS)
    assert follower_matrix(near, {4: [0, 1, 2, 3], 5: [0, 2, 3], 6: [0, 1, 2, 3]}, LEADERS).n == 7


def test_a_follower_matrix_holds_floats_whatever_the_input_dtype():
    fm = follower_matrix(PAPER_R.astype(int), PAPER_NB, LEADERS,
                         weights={k: [int(x) for x in v] for k, v in PAPER_W.items()})
    assert fm.nominal.dtype == np.float64
    assert all(w.dtype == np.float64 for w in fm.weights.values())
    assert fm.weights[4].tolist() == [2.0, -2.0, -1.0, -1.0]
    assert_allclose(fm.omega_bar, follower_matrix(PAPER_R, PAPER_NB, LEADERS).omega_bar, atol=1e-12)


# ----------------------------------------------------------------------------- the loop's verdicts
def test_contact_records_list_wall_touches_then_drone_touches_at_a_tenth_of_a_millisecond():
    from types import SimpleNamespace

    from swarm.world.metrics import contact_records
    from swarm.world.records import Contact
    sim = SimpleNamespace(contacts=[(1.234567, 2, "slit", "wall:slit:3"), (0.5, 0, "slot", "wall:slot:0")],
                          drone_contacts=[(0.123456, 1, 4)])
    assert contact_records(sim) == (Contact(t=1.2346, drone=2, wall="slit", geom="wall:slit:3"),
                                    Contact(t=0.5, drone=0, wall="slot", geom="wall:slot:0"),
                                    Contact(t=0.1235, drone=1, other_drone=4))
    assert contact_records(SimpleNamespace(contacts=[], drone_contacts=[])) == ()


def test_a_fault_at_a_sample_counts_that_sample_and_a_contact_at_its_instant():
    """``ts >= f.t`` and ``c.t >= f.t``: what happens at the fault's own instant is after it."""
    from swarm.world.disturbance import MotorFault
    from swarm.world.metrics import fault_records
    from swarm.world.records import Contact
    ts = np.array([0.0, 1.0, 2.0])
    ref = np.zeros((3, 2, 3)) + [4.0, -1.0, 2.0]  # the error is pos - ref, wherever ref is
    pos = ref.copy()
    pos[1, 0, 2] += 0.2  # drone 0: 0.2 m off at t = 1 only
    arrays = {"t": ts, "pos": pos, "ref_pos": ref}
    touch = (Contact(1.0, 1, other_drone=0),)
    rec, = fault_records((MotorFault(0, 2, 0.25, 1.0),), 0.3, arrays, touch, ())
    assert rec["max_tracking_error_after_m"] == pytest.approx(0.2) and rec["contacts_after"] == 1
    assert rec["survived"] is False and rec["missed_openings"] == []
    assert (rec["drone"], rec["rotor"], rec["fraction"], rec["t_s"]) == (0, 2, 0.25, 1.0)
    late, = fault_records((MotorFault(0, 2, 0.25, 1.5),), 0.3, arrays, touch, ())
    assert late["max_tracking_error_after_m"] == 0.0 and late["contacts_after"] == 0 and late["survived"] is True
    edge, = fault_records((MotorFault(0, 2, 0.25, 1.0),), 0.2, arrays, (), ())
    assert edge["survived"] is False  # an error equal to the bound is not below it


def test_a_wall_with_several_openings_gives_each_its_own_drones_times():
    from swarm.world.corridor import Opening, Wall
    from swarm.world.passages import passage_verdicts
    two = Wall("two", x=0.0, thickness=0.2, openings=(Opening("a", 0, 1, 4, 1, 0), Opening("b", 3, 5, 1, 1, 0)))
    a, b = passage_verdicts([two], {"two": [1.0, 2.0]}, {"two": ["b", "a"]}, 2)
    assert (a.name, a.wall, a.through, a.crossing_times) == ("a", "two", (1,), (None, 2.0))
    assert (b.name, b.through, b.crossing_times) == ("b", (0,), (1.0, None))
    assert a.passed and b.passed and a.blocked == b.blocked == ()


# ----------------------------------------------------------------------------- the maneuver's edges
def test_a_one_keyframe_schedule_holds_its_shape_and_moves_at_its_velocity():
    from swarm.planning.maneuver import Keyframe, Schedule
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees about z
    key = Keyframe(1.0, 2.0, rot, np.array([1.0, 0.0, -0.5]), PAPER_R[:4])
    sch = Schedule([key], [3.0, 4.0, 5.0], smoothness=2)
    t = np.array([0.0, 1.0, 2.5])
    p = sch.desired(t, 1)  # (2, T, 4, 3): position and velocity jets
    b = np.array([3.0, 4.0, 5.0]) + np.outer(t - 1.0, [1.0, 0.0, -0.5])
    assert_allclose(p[0], 2.0 * PAPER_R[:4] @ rot.T + b[:, None, :], atol=1e-12)
    assert_allclose(p[1], np.broadcast_to([1.0, 0.0, -0.5], p[1].shape), atol=1e-12)


def test_a_schedule_at_another_smoothness_keeps_its_keys():
    from swarm.planning.maneuver import Keyframe, Schedule
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4]),
            Keyframe(2.0, 0.5, np.eye(3), np.array([1.0, 0.0, 0.0]), PAPER_R[:4])]
    sch = Schedule(keys, [0.0, 0.0, 5.0], smoothness=2)
    smoother = sch.with_smoothness(4)
    assert smoother.smoothness == 4 and smoother.keyframes == sch.keyframes
    t = np.array([0.0, 1.0, 2.0])
    assert_allclose(smoother.desired(t[[0, 2]], 0), sch.desired(t[[0, 2]], 0), atol=1e-12)  # the keys hold
    assert not np.allclose(smoother.desired(t, 3)[3], sch.desired(t, 3)[3])  # the blend between differs
