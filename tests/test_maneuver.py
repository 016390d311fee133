"""Maneuvers: exact derivatives, Lemma 1, SO(3) interpolation, information flow."""

import inspect

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from numpy.testing import assert_allclose

from swarm.planning import planner as planner_mod
from swarm.planning.formation import follower_matrix, follower_shape
from swarm.planning.maneuver import (Keyframe, Schedule, leader_targets, rotation_from_axis_angle,
                            rotation_from_rpy, smoothstep, to_derivatives)
from swarm.planning.targets import desired_positions
from conftest import PAPER_NB, PAPER_R


def _random_schedule(rng, n_keys=4, n_l=4, smooth=5):
    keys, t = [], 0.0
    for _ in range(n_keys):
        rot = rotation_from_axis_angle(rng.normal(size=3), rng.uniform(-2.5, 2.5))
        keys.append(Keyframe(t=t, scale=rng.uniform(0.3, 2), rotation=rot, velocity=rng.normal(size=3) * 3,
                             shape=rng.normal(size=(n_l, 3)) * 4))
        t += rng.uniform(0.5, 3)
    return Schedule(keys, rng.normal(size=3), smoothness=smooth)


def test_smoothstep_boundary_derivatives():
    for n in range(1, 7):
        s = smoothstep(n)
        assert s(0) == 0 and abs(s(1) - 1) < 1e-12
        for j in range(1, n + 1):
            assert abs(s.deriv(j)(0)) < 1e-9 and abs(s.deriv(j)(1)) < 1e-9


def test_derivatives_match_finite_differences_and_are_continuous():
    rng = np.random.default_rng(0)
    sch = _random_schedule(rng)
    t = np.linspace(-0.5, sch.t_end + 0.5, 20001)
    h = t[1] - t[0]
    d = to_derivatives(sch.desired(t, 5))
    for j in range(1, 6):
        fd = np.gradient(d[j - 1], h, axis=0)[2:-2]
        scale = np.abs(d[j]).max()
        assert np.abs(fd - d[j][2:-2]).max() < 2e-3 * scale, j
        # continuity: no jump between neighbouring samples beyond the local slope
        jumps = np.abs(np.diff(d[j], axis=0)).max()
        assert jumps < 0.05 * scale + 1e-9


def test_keys_are_hit_exactly():
    rng = np.random.default_rng(1)
    sch = _random_schedule(rng)
    for k in sch.keyframes:
        b = sch.broadcast(np.array([k.t]), 2)
        assert_allclose(b.scale[0, 0], k.scale, atol=1e-12)
        assert_allclose(b.rotation[0, 0], k.rotation, atol=1e-9)
        assert_allclose(b.shape[0, 0], k.shape, atol=1e-12)
        assert_allclose(b.translation[1, 0], k.velocity, atol=1e-12)


def test_rotation_stays_on_so3():
    rng = np.random.default_rng(2)
    sch = _random_schedule(rng)
    q = sch.broadcast(np.linspace(0, sch.t_end, 500), 0).rotation[0]
    assert_allclose(np.einsum("tji,tjk->tik", q, q), np.broadcast_to(np.eye(3), q.shape), atol=1e-12)
    assert_allclose(np.linalg.det(q), 1, atol=1e-12)


def test_rpy_convention():
    assert_allclose(rotation_from_rpy(0, 0, 90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert_allclose(rotation_from_rpy(90, 0, 0) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # all three at once fixes the order: Rz(yaw) Ry(pitch) Rx(roll) (scipy's check: test_golden)
    c = np.sqrt(0.5)
    rz, ry = np.array([[c, -c, 0], [c, c, 0], [0, 0, 1]]), np.array([[c, 0, c], [0, 1, 0], [-c, 0, c]])
    rx = np.array([[1, 0, 0], [0, c, -c], [0, c, c]])
    assert_allclose(rotation_from_rpy(45, 45, 45), rz @ ry @ rx, atol=1e-12)
    assert np.abs(rotation_from_rpy(45, 45, 45) - rx @ ry @ rz).max() > 0.1


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_lemma1_desired_formation_satisfies_constraints(seed):
    """(Omega_ff (x) I) p*_f + (Omega_fl (x) I) p*_l = 0 for random a, Q, b, g_l (Lemma 1)."""
    rng = np.random.default_rng(seed)
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
    sch = _random_schedule(rng)
    t = rng.uniform(-1, sch.t_end + 1, 50)
    p = desired_positions(fm, sch, t, 3)  # (4, T, n, 3): p* and three derivatives
    res = np.einsum("fl,ktld->ktfd", fm.omega_fl, p[:, :, :4]) + np.einsum("fg,ktgd->ktfd", fm.omega_ff, p[:, :, 4:])
    assert np.abs(res).max() < 1e-9 * max(1, np.abs(p).max())


def test_leaders_compute_targets_from_broadcast():
    rng = np.random.default_rng(4)
    sch = _random_schedule(rng)
    t = np.array([0.3, 1.7])
    msg = sch.broadcast(t, 0)
    p = leader_targets(msg)[0]
    for k in range(len(t)):
        expect = msg.scale[0, k] * msg.shape[0, k] @ msg.rotation[0, k].T + msg.translation[0, k]
        assert_allclose(p[k], expect, atol=1e-12)


def test_followers_inputs_do_not_depend_on_the_maneuver():
    """Behaviourally: with the states fixed, the followers' inputs are the same whatever the
    leaders' exogenous input (the maneuver, p*^(m) - beta^T x*): du_f / d rho = 0, while the
    leaders' inputs move with it."""
    from swarm.planning.dynamics import Integrator, design_gains
    from swarm.planning.formation import follower_matrix
    from swarm.planning.planner import LAWS, Planner, PlannerConfig
    from conftest import PAPER_NB, PAPER_R
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
    rng = np.random.default_rng(0)
    for law in LAWS:
        ag = Integrator.positions(3)
        g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.0, c2=5.0, law=law)
        sch = Schedule([Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4])], np.zeros(3), smoothness=3)
        pl = Planner(fm, ag, g, sch, np.hstack([PAPER_R, np.zeros((7, 6))]), PlannerConfig(law=law, dt=1e-3))
        s = pl.s + rng.normal(size=pl.s.shape)
        noise = np.zeros((7, 3))
        _, u1, _ = pl._rhs(s, rng.normal(size=(4, 3)), noise)
        _, u2, _ = pl._rhs(s, 100 * rng.normal(size=(4, 3)), noise)
        assert_allclose(u1[pl.nl:], u2[pl.nl:], atol=0, err_msg=law)   # internal order: followers last
        assert np.abs(u1[:pl.nl] - u2[:pl.nl]).min() > 1.0


def test_followers_never_see_the_maneuver():
    """The follower law's code reads no schedule: only _ensure_chunk (the leaders' exogenous input) touches it."""
    src = inspect.getsource(planner_mod.Planner._rhs)
    assert "_schedule" not in src and "broadcast" not in src
    users = [name for name, fn in inspect.getmembers(planner_mod.Planner, inspect.isfunction)
             if "_schedule" in inspect.getsource(fn)]
    assert set(users) <= {"__init__", "_ensure_chunk"}


# ---------------------------------------------------------------- schedule edges (mutation survivors)
def _key(t, rot=None, scale=1.0, vel=(0.0, 0.0, 0.0)):
    from conftest import PAPER_R
    return Keyframe(t, scale, np.eye(3) if rot is None else rot, np.array(vel, float), PAPER_R[:4])


@pytest.mark.parametrize("keys, match", [
    (lambda: [_key(0.0), _key(0.0)], "increase strictly"),
    (lambda: [_key(0.0), _key(1.0), _key(1.0)], "increase strictly"),
    (lambda: [_key(0.0, rot=np.diag([1.0, 1.0, -1.0]))], "not in SO\\(3\\)"),          # a reflection
    (lambda: [_key(0.0, rot=np.diag([1.0, 1.0, 1.01]))], "not in SO\\(3\\)"),          # not orthogonal
    (lambda: [_key(0.0, rot=np.eye(3)[:2])], "not in SO\\(3\\)"),
    (lambda: [_key(0.0, scale=0.0)], "scale must be positive"),
])
def test_schedule_refuses_bad_keyframes(keys, match):
    from swarm.planning.maneuver import ManeuverError
    with pytest.raises(ManeuverError, match=match):
        Schedule(keys(), np.zeros(3), smoothness=2)


def test_schedule_extrapolates_at_constant_velocity_outside_its_keys():
    """Before the first key the translation runs back at the first key's velocity; after the last
    it goes on at the last one's, the other parameters held."""
    sch = Schedule([_key(0.0, vel=(1.0, 0, 0)), _key(2.0, vel=(3.0, 0, 0), scale=0.5)], [5.0, 0, 0], smoothness=3)
    msg = sch.broadcast(np.array([-1.0, 3.0]), 1)
    assert_allclose(msg.translation[0, 0], [4.0, 0, 0], atol=1e-12)     # 5 - 1 * 1
    assert_allclose(msg.translation[1, 0], [1.0, 0, 0], atol=1e-12)     # velocity before the first key
    b2 = 5.0 + 2 * 1.0 + 2 * 2.0 * 0.5  # the integral of the blended velocity over [0, 2]
    assert_allclose(msg.translation[0, 1], [b2 + 3.0, 0, 0], atol=1e-9)
    assert_allclose(msg.translation[1, 1], [3.0, 0, 0], atol=1e-12)
    assert_allclose(msg.scale[0], [1.0, 0.5]) and assert_allclose(msg.scale[1], [0.0, 0.0])


def test_half_turn_follows_its_geodesic():
    """A 180 deg turn (the log map's special case): Q(t) stays a rotation about z throughout."""
    half = rotation_from_rpy(0, 0, 180)
    sch = Schedule([_key(0.0), _key(2.0, rot=half)], np.zeros(3), smoothness=2)
    q = sch.broadcast(np.linspace(0, 2, 11), 0).rotation[0]
    assert_allclose(q[:, 2], np.broadcast_to([0, 0, 1], (11, 3)), atol=1e-9)   # z axis fixed
    assert_allclose(q[-1], half, atol=1e-9)
    angles = np.degrees(np.unwrap(np.arctan2(q[:, 1, 0], q[:, 0, 0])))
    assert np.all(np.diff(np.abs(angles)) >= -1e-9) and abs(abs(angles[-1]) - 180) < 1e-6
