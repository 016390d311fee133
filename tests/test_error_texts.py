"""The refusals of the paper's math read as one line naming the thing, the reason and the numbers.

A scenario's error is printed as ``FILE: key: reason``; the reason is the exception's message.
These tests pin what a user reads to fix their input: the thing named first, the reason, and the
numbers in it (ranges, sizes, the offending values), not every word of the sentence.
"""

import numpy as np
import pytest
from conftest import PAPER_NB, PAPER_R

from swarm.planning.dynamics import GainError, Gains, Integrator, _solve_lmi, companion_beta, design_gains, gamma_u
from swarm.planning.formation import FormationError, follower_matrix
from swarm.planning.maneuver import Keyframe, ManeuverError, Schedule, rotation_from_axis_angle

LEADERS = [0, 1, 2, 3]


def _message(exc_type, fn, *args, **kwargs) -> str:
    """The message of the refusal, checked to be one non-empty line."""
    with pytest.raises(exc_type) as e:
        fn(*args, **kwargs)
    msg = str(e.value)
    assert msg and msg != "None" and "\n" not in msg, repr(msg)
    return msg


def _reads(msg: str, start: str, *parts: str) -> None:
    """The message starts with the thing named and holds each part, case and all."""
    assert msg.startswith(start), msg
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"


# ----------------------------------------------------------------------------- formation
def test_a_nominal_formation_of_the_wrong_shape_names_the_shapes_it_takes():
    msg = _message(FormationError, follower_matrix, np.zeros((3, 4)), {}, LEADERS)
    _reads(msg, "nominal formation must be an (n, 2) or (n, 3) array", "got shape (3, 4)")
    for bad in (np.zeros(6), np.zeros((1, 3)), np.zeros((0, 2))):  # one dimension; one agent; none
        _reads(_message(FormationError, follower_matrix, bad, {}, LEADERS), "nominal formation must be",
               "with n >= 2", f"got shape {bad.shape}")
    # two agents make an array of the right shape: what they lack is leaders and a follower
    _reads(_message(FormationError, follower_matrix, PAPER_R[:2], {}, [0, 1]),
           "leaders: 2 leaders [0, 1], but 4 are needed in 3-D")


def test_non_finite_coordinates_are_named():
    r = PAPER_R.copy()
    r[5, 1] = np.nan
    assert _message(FormationError, follower_matrix, r, PAPER_NB, LEADERS) == \
        "nominal formation has non-finite coordinates"


def test_collocated_agents_are_named_with_their_position_and_the_assumption():
    r = np.vstack([PAPER_R[:6], PAPER_R[2]])
    msg = _message(FormationError, follower_matrix, r, PAPER_NB, LEADERS)
    _reads(msg, "agents 2 and 6 are collocated", "at [0.0, 6.0, 0.0]", "(Assumption 1)")


@pytest.mark.parametrize("edit, start", [
    (dict(leaders=[0, 1, 2, 7]), "leaders: unknown agent index 7"),
    (dict(leaders=[0, 1, 2, -1]), "leaders: unknown agent index -1"),
    (dict(leaders=[0, 1, 2, 1.0]), "leaders: unknown agent index 1.0"),
    (dict(neighbors={**PAPER_NB, 7: [0, 1]}), "neighbors: unknown agent index 7"),
    (dict(neighbors={**PAPER_NB, 6: [2, 3, 7]}), "neighbors of follower 6: unknown agent index 7"),
])
def test_an_unknown_index_is_named_with_the_range_of_agents(edit, start):
    args = dict(nominal=PAPER_R, neighbors=PAPER_NB, leaders=LEADERS) | edit
    msg = _message(FormationError, follower_matrix, **args)
    _reads(msg, start, "(agents are 0..6)")


def test_leader_sets_are_refused_with_the_count_needed_and_the_reason():
    _reads(_message(FormationError, follower_matrix, PAPER_R, PAPER_NB, [0, 1, 2, 2, 3]),
           "leaders: repeated index in [0, 1, 2, 2, 3]")
    nb3 = {3: [0, 1, 2], **PAPER_NB}
    _reads(_message(FormationError, follower_matrix, PAPER_R, nb3, [0, 1, 2]),
           "leaders: 3 leaders [0, 1, 2], but 4 are needed in 3-D", "(Remark 2)", "add leaders")
    flat = PAPER_R[:, :2]  # in 2-D, three leaders suffice: two are too few
    _reads(_message(FormationError, follower_matrix, flat, {2: [0, 1]}, [0, 1]),
           "leaders: 2 leaders [0, 1], but 3 are needed in 2-D")
    _reads(_message(FormationError, follower_matrix, PAPER_R[:4], {}, LEADERS),
           "leaders: every agent is a leader ([0, 1, 2, 3])", "at least one follower")


@pytest.mark.parametrize("lead_pts, word, dim", [
    ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], "colinear", 3),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "coplanar", 3),
    ([[0, 0], [1, 0], [2, 0]], "colinear", 2),
])
def test_leaders_that_do_not_span_say_whether_they_are_colinear_or_coplanar(lead_pts, word, dim):
    lead = np.array(lead_pts, float)
    r = np.vstack([lead, np.full((1, dim), 0.3) + np.eye(dim)[-1]])
    k = len(lead)
    msg = _message(FormationError, follower_matrix, r, {k: list(range(k))}, list(range(k)))
    _reads(msg, f"leaders {list(range(k))} do not affinely span R^{dim}", f"(they are {word})",
           "choose leaders that do")


def test_neighbour_lists_are_refused_naming_the_follower():
    _reads(_message(FormationError, follower_matrix, PAPER_R, {**PAPER_NB, 0: [1, 2]}, LEADERS),
           "neighbors: agent 0 is a leader", "only followers")
    no_six = {4: PAPER_NB[4], 5: PAPER_NB[5]}
    _reads(_message(FormationError, follower_matrix, PAPER_R, no_six, LEADERS),
           "follower 6 has no neighbours", "at least 2")
    _reads(_message(FormationError, follower_matrix, PAPER_R, {**PAPER_NB, 6: []}, LEADERS),
           "follower 6 has no neighbours")
    _reads(_message(FormationError, follower_matrix, PAPER_R, {**PAPER_NB, 5: [0, 5, 3]}, LEADERS),
           "follower 5 lists itself as a neighbour")
    _reads(_message(FormationError, follower_matrix, PAPER_R, {**PAPER_NB, 5: [0, 2, 2, 3]}, LEADERS),
           "follower 5: repeated neighbour in [0, 2, 2, 3]")
    _reads(_message(FormationError, follower_matrix, PAPER_R, {**PAPER_NB, 4: [0, 1, 2]}, LEADERS),
           "follower 4: neighbours [0, 1, 2] admit no nonzero weight vector", "linearly independent",
           "coplanar/colinear with agent 4")


def test_given_weights_are_refused_with_the_count_or_the_residual():
    _reads(_message(FormationError, follower_matrix, PAPER_R, PAPER_NB, LEADERS, weights={5: [1.0, 2.0]}),
           "weights of follower 5: expected 3 values, got (2,)")
    _reads(_message(FormationError, follower_matrix, PAPER_R, PAPER_NB, LEADERS, weights={5: [-2.0, 3.0, 1.5]}),
           "weights of follower 5 violate the displacement constraint", "sum_j w_ij e_ij = 0",
           "(residual 6.71)")  # the paper's (-2, 3, 1) holds; 0.5 more on e_53 = (-6, 12, 0): 0.5 sqrt(180)
    msg = _message(FormationError, follower_matrix, PAPER_R, PAPER_NB, LEADERS, weights={5: [0.0, 0.0, 0.0]})
    _reads(msg, "weights of follower 5 violate", "(residual 0)")  # all zero: no constraint at all


def test_a_singular_omega_ff_names_the_undetermined_followers_and_the_condition():
    r = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 2, 2], [4, 4, 4]], float)
    fm = follower_matrix(r, {4: [0, 5], 5: [0, 4]}, LEADERS)
    msg = _message(FormationError, fm.require_localizable)
    _reads(msg, "formation is not localizable: Omega_ff is singular", f"(condition {fm.condition:.3g})",
           "followers [4, 5] are left undetermined", "or add leaders")


# ----------------------------------------------------------------------------- maneuver
def _key(t, shape=PAPER_R[:4], rot=None, scale=1.0):
    return Keyframe(t, scale, np.eye(3) if rot is None else rot, np.zeros(3), np.asarray(shape, float))


def test_a_zero_rotation_axis_is_refused_only_with_a_nonzero_angle():
    assert _message(ManeuverError, rotation_from_axis_angle, [0, 0, 0], 0.1) == "rotation axis must be nonzero"
    assert _message(ManeuverError, rotation_from_axis_angle, [0, 0, 0], -0.1) == "rotation axis must be nonzero"
    np.testing.assert_array_equal(rotation_from_axis_angle([0, 0, 0], 0.0), np.eye(3))


@pytest.mark.parametrize("keys, want", [
    ([], "a schedule needs at least one keyframe"),
    ([_key(1.0), _key(0.5)], "keyframe times must increase strictly, got 1.0 then 0.5"),
    ([_key(0.0), _key(1.0, shape=PAPER_R[:3])], "keyframe at t=1.0: shape must be (4, 3), got (3, 3)"),
    ([_key(0.0), _key(2.5, rot=np.diag([1.0, -1.0, 1.0]))], "keyframe at t=2.5: rotation is not in SO(3)"),
    ([_key(0.0), _key(2.0, scale=-0.5)], "keyframe at t=2.0: scale must be positive, got -0.5"),
])
def test_bad_keyframes_are_refused_naming_the_key_time_and_the_value(keys, want):
    assert _message(ManeuverError, Schedule, keys, np.zeros(3), smoothness=2) == want


# ----------------------------------------------------------------------------- dynamics and gains
def test_an_unobservable_output_names_the_fix_and_the_lmi_it_breaks():
    ag = Integrator(m=2, C=np.hstack([np.zeros((3, 3)), np.eye(3)]))  # velocities only
    with pytest.raises(GainError) as e:
        ag.check()
    msg = str(e.value)  # the reason, the fix with its formula, the LMI it breaks
    _reads(msg, "(A, C) is not observable", "the position of every axis (e.g. C = [1 0 ... 0] (x) I_3)",
           "the observer LMI A^T H + HA - 2C^T C < 0 is infeasible")
    assert msg.endswith("is infeasible")
    assert e.value.key == "dynamics.C"


def test_unstable_poles_are_named_with_their_values():
    with pytest.raises(GainError) as e:
        companion_beta([-1.0, 0.5])
    _reads(str(e.value), "poles must have negative real parts for W_1 to be Hurwitz", "got [-1. +0.j  0.5+0.j]")
    assert e.value.key == "gains.poles"


def test_an_infeasible_lmi_is_named_with_its_status_and_the_settings_to_change():
    with pytest.raises(GainError) as e:  # a X + X a + 2 alpha X < 0 with a = 0, alpha = 1, X > 0: none
        _solve_lmi(np.zeros((2, 2)), np.zeros((2, 2)), 1.0, "the test LMI", 1e-7)
    _reads(str(e.value), "LMI the test LMI is infeasible (status infeasible)", "(A, C) is observable",
           "lower the decay rate")
    assert e.value.key == "gains.decay"
    assert GainError("x").key == "gains"  # a GainError without a key points at the gains table


def test_an_uncertified_lmi_names_its_margin_and_the_one_required(paper_fm):
    ag = Integrator.positions(2)
    with pytest.raises(GainError) as e:
        design_gains(ag, paper_fm.omega_ff, paper_fm.sigma_matrix, c2=1.0, lmi_margin=1e3)
    _reads(str(e.value), "LMI A^T H + H A - 2 C^T C < 0 holds only with max eigenvalue",
           "(required < -1000)", "not certified", "lower the decay rate")
    assert e.value.key == "gains.decay"


@pytest.fixture(scope="module")
def gains():
    from swarm.planning.formation import follower_matrix as fmat
    fm = fmat(PAPER_R, PAPER_NB, LEADERS)
    return design_gains(Integrator.positions(2), fm.omega_ff, fm.sigma_matrix, c2=1.0)


def test_the_gains_report_names_every_lmi_and_every_bound(gains: Gains):
    """``swarm check --json`` reports the gains under these names."""
    assert set(gains.margins) == {"A^T H + H A - 2 C^T C", "A P + P A^T - 2 B B^T", "-H", "-P"}
    assert set(gains.details) == {"poles", "decay", "c1_bound", "c2_bound", "sigma", "zeta", "gamma_m",
                                  "lambda_min_OffT_Off", "observer_poles", "psi", "cond_M", "W_max_real_eig"}
    d = gains.as_dict()
    assert set(d) == {"beta", "L", "K", "H", "P", "c1", "c2", "gamma_u", "lmi_max_eig"} | set(gains.details)
    assert d["lmi_max_eig"] == gains.margins and d["c1"] == gains.c1 and d["gamma_u"] == gains.gamma_u
    assert d["beta"] == gains.beta.tolist() and d["K"] == gains.K.tolist()


def test_gamma_u_reports_psi_and_the_eigenvector_condition():
    ag = Integrator.positions(1)
    beta = companion_beta([-1.0])
    _, det = gamma_u(beta, ag.A, -2 * np.eye(3), ag.C, 1.0, 0.0)  # W's poles -1 and -2: distinct
    assert set(det) == {"psi", "cond_M", "W_max_real_eig"}
    assert det["psi"] == 1.0 and det["W_max_real_eig"] == pytest.approx(-1.0)


def test_a_solver_panic_is_a_gain_error_quoting_the_solvers_own_error_line(monkeypatch):
    """Clarabel's Rust core can panic (pyo3's PanicException, a BaseException): the refusal names
    the LMI, quotes the solver's error line from its stderr and names the settings to change;
    any other BaseException passes on untouched."""
    import os

    import cvxpy as cp

    class PanicException(BaseException):
        pass

    def panic(self, *args, **kwargs):
        os.write(2, b"thread '<unnamed>' panicked at src/solver.rs:12:\nError: matrix not quasidefinite\nnote: ...\n")
        raise PanicException("called `Result::unwrap()`")
    monkeypatch.setattr(cp.Problem, "solve", panic)
    with pytest.raises(GainError) as e:
        _solve_lmi(-np.eye(2), np.eye(2), 1.0, "the test LMI", 1e-7)
    _reads(str(e.value), "LMI the test LMI: the solver broke down numerically (Error: matrix not quasidefinite)",
           "lower the decay rate or the order")
    assert e.value.key == "gains.decay"

    def quiet_panic(self, *args, **kwargs):  # nothing on stderr: the exception's own words
        raise PanicException("  called `Result::unwrap()` on an `Err` value  ")
    monkeypatch.setattr(cp.Problem, "solve", quiet_panic)
    with pytest.raises(GainError, match=r"numerically \(called `Result::unwrap\(\)` on an `Err` value\);"):
        _solve_lmi(-np.eye(2), np.eye(2), 1.0, "the test LMI", 1e-7)

    class Other(BaseException):
        pass

    def other(self, *args, **kwargs):
        raise Other("not a panic")
    monkeypatch.setattr(cp.Problem, "solve", other)
    with pytest.raises(Other):
        _solve_lmi(-np.eye(2), np.eye(2), 1.0, "the test LMI", 1e-7)
