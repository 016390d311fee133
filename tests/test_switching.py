"""The switching term c2 sgn(.) without chattering (issue 10): implicit discretisation, c2 = "auto",
every order m = 1..5 and every follower law, in the planner alone and in physics.

The planner-only runs are shared by the tests through a module cache: one run per (law, order,
switching) of the ``paper`` scenario at its own step (4 ms).
"""

import json
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings, strategies as st

from swarm import build, scenario
from swarm.cli import main
from swarm.planning.dynamics import Integrator, c2_measured, design_gains, leader_transient_sup
from swarm.planning.formation import FormationError, follower_matrix
from swarm.planning.maneuver import Keyframe, Schedule, rotation_from_rpy, to_derivatives
from swarm.planning.laws import relay_gauss_seidel
from swarm.planning.planner import LAWS, Planner, PlannerConfig, fastest_mode
from swarm.planning.relay import relay_solve
from swarm.planning.targets import desired_positions, formation_error, formation_error_final
from conftest import PAPER_NB, PAPER_R, PAPER_W

ORDERS = (1, 2, 3, 4, 5)
REST = 0.5  # s: the paper's formation is at rest over the last 2 s; the chattering tests look at the last 0.5 s


@lru_cache(maxsize=None)
def _paper(law: str, m: int):
    sc = build.with_order(replace(scenario.load("paper"), law=law), m)
    return sc, build.make_gains(sc)


@lru_cache(maxsize=None)
def _run(law: str, m: int, switching: str):
    """The paper scenario in the planner alone: errors over the whole run (logged every 5 steps)
    and every step of the last REST seconds."""
    sc, gains = _paper(law, m)
    pl = build.make_planner(sc, np.random.default_rng(sc.seed), gains=gains, switching=switching)
    t_end = sc.t_start + sc.duration
    coarse = pl.simulate(t_end - REST, log_every=5)
    fine = pl.simulate(t_end, log_every=1)
    t = np.concatenate([coarse.t, fine.t[1:]])
    states = np.concatenate([coarse.states, fine.states[1:]])
    err = np.linalg.norm(states[:, :, 0] - desired_positions(sc.formation, sc.schedule, t, 0)[0], axis=-1)
    return {"sc": sc, "c2": pl.c2, "err": err, "states": states, "fine": fine, "planner": pl}


def _rest_levels(run) -> tuple[float, float]:
    """Over the last REST s: max |u_i| / c2 over the followers and max |top derivative| of their
    state, p^(m-1) (m = 1: the position's rate, the velocity)."""
    sc, fine = run["sc"], run["fine"]
    fol, m = list(sc.formation.followers), sc.agent.m
    u = np.abs(fine.inputs[1:, fol]).max() / run["c2"]
    if m > 1:
        top = np.abs(fine.states[1:, fol, m - 1]).max()
    else:
        top = np.abs(np.diff(fine.states[:, fol, 0], axis=0) / np.diff(fine.t)[:, None, None]).max()
    return float(u), float(top)


@pytest.mark.parametrize("m", ORDERS)
@pytest.mark.parametrize("law", LAWS)
def test_planner_only_paper_converges_at_every_order_and_law(law, m):
    run = _run(law, m, "implicit")
    sc, err = run["sc"], run["err"]
    lead, fol = list(sc.formation.leaders), list(sc.formation.followers)
    assert max(err[-1, lead].max(), err[-1, fol].max()) < sc.success.planner_error  # the run's success
    assert err[-1, fol].max() < 1e-3
    assert formation_error_final(sc.formation, run["states"]) < 1e-2
    assert err[:, fol].max() < 1e-3  # and throughout the maneuver (explicit: several cm)
    assert run["planner"].relay_unconverged == 0


@pytest.mark.parametrize("switching", ["implicit", "explicit"])
@pytest.mark.parametrize("m", ORDERS)
@pytest.mark.parametrize("law", LAWS)
def test_no_chattering_at_rest_with_implicit_switching(law, m, switching):
    """At rest, |u_i| < 1e-2 c2 and |p_i^(m-1)| < 1e-2 with the implicit scheme; the explicit one
    fails the same test (its sampled sgn flips every step: |u_i| ~ c2)."""
    u, top = _rest_levels(_run(law, m, switching))
    if switching == "implicit":
        assert u < 1e-2 and top < 1e-2, (u, top)
    else:  # the same test fails: the input chatters at about c2 (at m = 1 RK4 averages it out of the position)
        assert not (u < 1e-2 and top < 1e-2) and u > 0.5, (u, top)


# ----------------------------------------------------------------------------- relay solver
def _pgs_solution_holds(gam, a, sigma, tol=1e-9):
    """sigma in Sgn(a + Gam sigma): interior components zero v+, saturated ones push the right way."""
    w = a + gam @ sigma
    scale = tol * np.abs(np.diag(gam)).max()
    inner = np.abs(sigma) < 1 - 1e-12
    assert np.all(np.abs(sigma) <= 1)
    assert np.all(np.abs(w[inner]) <= scale)
    assert np.all(w[sigma >= 1 - 1e-12] >= -scale) and np.all(w[sigma <= -1 + 1e-12] <= scale)


def test_relay_solver_is_exact_on_the_coupled_follower1_problem():
    """Under follower1 the followers are coupled through Omega_ff^T Omega_ff: Gam is not block-
    diagonal. Block principal pivoting solves the relay problem exactly for small (sliding) and
    large (saturated, reaching) predictions, dense or sparse; Gauss-Seidel agrees where it settles."""
    sc, gains = _paper("follower1", 4)
    pl = build.make_planner(sc, np.random.default_rng(0), gains=gains)
    gam = pl._fused.Gam
    S = gam.shape[0]
    blocks = np.kron(np.eye(S // 3), np.ones((3, 3))) > 0
    assert np.abs(gam[~blocks]).max() > 0.1 * np.abs(np.diag(gam)).min()  # really coupled
    d = np.abs(np.diag(gam))
    rng = np.random.default_rng(1)
    csr = sp.csr_matrix(gam)
    for scale in (1e-6, 1e-2, 0.3, 1.0, 10.0, 1e3):
        for _ in range(20):
            a = scale * d * rng.normal(size=S)
            sigma = np.zeros(S)
            assert 0 < relay_solve(gam, a, sigma) < 20
            _pgs_solution_holds(gam, a, sigma)
            s_sparse = np.zeros(S)
            assert relay_solve(csr, a, s_sparse) > 0
            np.testing.assert_allclose(s_sparse, sigma, atol=1e-12)
            s_gs = np.zeros(S)
            if relay_gauss_seidel(csr.indptr, csr.indices, csr.data, np.diag(gam).copy(), a, s_gs, 1e-14, 2000) > 0:
                np.testing.assert_allclose(s_gs, sigma, atol=1e-10)


def test_relay_solver_on_an_ill_conditioned_coupling():
    """Gauss-Seidel needs about cond(Omega_ff^T Omega_ff) sweeps; pivoting does not care."""
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    gam = -(q * np.logspace(0, -5, 8)) @ q.T  # symmetric negative definite, cond 1e5
    for _ in range(50):
        a = rng.normal(size=8) * 10 ** rng.uniform(-6, 0)
        sigma = np.zeros(8)
        assert relay_solve(gam, a, sigma) > 0
        _pgs_solution_holds(gam, a, sigma)


def test_relay_is_one_block_per_follower_under_omega_bar():
    sc, gains = _paper("follower", 4)
    pl = build.make_planner(sc, np.random.default_rng(0), gains=gains)
    gam = pl._fused.Gam
    blocks = np.kron(np.eye(gam.shape[0] // 3), np.ones((3, 3))) > 0
    assert np.abs(gam[~blocks]).max() == 0.0


# ----------------------------------------------------------------------------- c2
def test_check_json_reports_the_c2_in_use_for_each_order(capsys):
    seen = []
    for m in ORDERS:
        assert main(["check", "--order", str(m), "--json"]) == 0
        g = json.loads(capsys.readouterr().out)["gains"]
        sc, gains = _paper("follower1", m)
        pl = build.make_planner(sc, np.random.default_rng(0))
        assert g["c2"] == pytest.approx(pl.c2, rel=1e-9) and g["c2_method"] == "auto"
        # c2 = 1.5 n_l sigma sup||u_l||; the paper starts on its reference: no leaders' transient
        assert g["c2"] == pytest.approx(1.5 * 4 * 1.5 * g["u_l_maneuver"], rel=1e-9)
        assert g["u_l_transient"] == 0.0 and g["c2_bound"] > g["c2"]  # the Appendix bound beside it
        seen.append(g["c2"])
    assert len(set(np.round(seen, 6))) == len(ORDERS)  # sized for the order


def test_check_text_shows_c2_beside_the_appendix_bound(capsys):
    assert main(["check", "--order", "2"]) == 0
    out = capsys.readouterr().out
    assert "c2 = 133.4  (auto: 1.5 n_l sigma sup||u_l||" in out and "Appendix bound" in out


def test_measured_sup_covers_the_leaders_inputs_with_initial_errors():
    """With initial errors the leaders' transient enters sup||u_l||, and it bounds the inputs the
    leaders really use in the run (and is not far above them)."""
    sc = replace(_paper("follower1", 2)[0], initial_error=0.5, duration=8.0)
    gains = build.make_gains(sc)
    d = gains.details
    assert d["u_l_transient"] > 0
    pl = build.make_planner(sc, np.random.default_rng(sc.seed), gains=gains)
    u = pl.simulate(sc.t_start + sc.duration, log_every=1).inputs[1:, list(sc.formation.leaders)]
    used = np.linalg.norm(u, axis=-1).max()
    assert used <= d["u_l_sup"] and used > 0.5 * d["u_l_sup"]


# ----------------------------------------------------------------------------- hypothesis
@lru_cache(maxsize=None)
def _lmi_gains(m: int):
    return design_gains(Integrator.positions(m), np.eye(1), np.ones((1, 4)) / 4, decay=2.0, c2=1.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), m=st.integers(1, 4), law=st.sampled_from(LAWS), nf=st.integers(1, 4))
def test_random_localizable_formations_converge_with_implicit_switching(seed, m, law, nf):
    rng = np.random.default_rng(seed)
    n = 4 + nf
    r = rng.uniform(-5, 5, size=(n, 3))
    nb = {i: rng.choice([j for j in range(n) if j != i], size=4, replace=False).tolist() for i in range(4, n)}
    try:
        fm = follower_matrix(r, nb, [0, 1, 2, 3])
    except FormationError:
        assume(False)
    assume(fm.localizable and fm.condition < 1e3)
    base = _lmi_gains(m)
    lam = float(np.linalg.eigvalsh(fm.omega_ff.T @ fm.omega_ff).min())
    c1 = 1.2 * (max(1.0, 1 / lam) if law == "follower1" else 1.0)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), r[:4]),
            Keyframe(3.0, 0.8, rotation_from_rpy(*rng.uniform(-30, 30, 3)), rng.uniform(-1, 1, 3), r[:4]),
            Keyframe(6.0, 0.8, rotation_from_rpy(0, 0, 20), np.zeros(3), r[:4])]
    sch = Schedule(keys, [0, 0, 0], smoothness=m)
    x0 = np.zeros((n, 3 * m))
    x0[:, :3] = r + 0.5 * rng.normal(size=(n, 3))
    # c2 measured as build.make_gains does: the maneuver's sup ||p*^(m)|| plus the leaders' transient
    t = np.arange(0.0, 14.0, 0.01)
    gm = np.linalg.norm(to_derivatives(sch.desired(t, m))[m], axis=-1).max()
    xs = np.moveaxis(desired_positions(fm, sch, np.zeros(1), m - 1)[:, 0, :4], 0, 1).reshape(4, 3 * m)
    ag = Integrator.positions(m)  # observers start from C^+ y = x0 (x0 holds positions only): e_eta(0) = 0
    tr = leader_transient_sup(base.beta, ag.A, base.L, ag.C, x0[:4] - xs, np.zeros((4, 3 * m)), 14.0)
    sig = np.abs(fm.sigma_matrix).max()
    gains = replace(base, c1=c1, c2=c2_measured(4, sig, gm + tr))
    # the fixed step resolves the closed loop (follower1's c1 ~ 1/lambda_min makes it stiff)
    dt = min(4e-3, 2.0 / fastest_mode(fm, ag, gains, law))
    assume(dt >= 5e-4)  # (stiffer ones need a step too short for a test)
    pl = Planner(fm, ag, gains, sch, x0, PlannerConfig(law=law, dt=dt))
    out = pl.simulate(14.0, log_every=int(2.0 / dt))
    err = np.linalg.norm(out.states[:, :, 0] - desired_positions(fm, sch, out.t, 0)[0], axis=-1)
    assert pl.relay_unconverged == 0
    assert err[-1].max() < 1e-3, (err[0].max(), err[-1].max())


# ----------------------------------------------------------------------------- logs and metrics
def test_planner_only_run_logs_the_switching_input_and_obj2_on_positions(tmp_path):
    assert main(["run", "--planner-only", "--order", "2", "--out", str(tmp_path), "--quiet"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    tr = np.load(tmp_path / "trajectory.npz")
    sc = scenario.load("paper")
    assert tr["switching"].shape == (tr["t"].size, 3, 3)
    assert m["switching"] == "implicit" and m["c2"] == pytest.approx(_paper("follower1", 2)[1].c2)
    assert m["formation_error_final"] == pytest.approx(formation_error_final(sc.formation, tr["states"]))
    assert m["formation_error_final"] < 1e-2
    from swarm.media.plots import plot_run
    assert (tmp_path / "f" / "switching.png") in plot_run(tmp_path, tmp_path / "f")


@pytest.mark.parametrize("text, match", [
    ('switching = "smooth"', r"gains.switching: unknown switching 'smooth'"),
    ('switching = "boundary"', r"gains.boundary_layer: switching = \"boundary\" needs"),
    ('switching = "explicit"\nboundary_layer = 0.1', r"gains.boundary_layer: applies only to switching"),
])
def test_switching_key_is_validated(tmp_path, text, match):
    from swarm.scenario import ScenarioError
    src = (scenario.SCENARIO_DIR / "paper.toml").read_text()
    old = 'switching = "implicit"'
    assert old in src
    p = tmp_path / "s.toml"
    p.write_text(src.replace(old, text, 1))
    with pytest.raises(ScenarioError, match=match):
        scenario.load(str(p))


def test_boundary_layer_alone_still_means_the_boundary_scheme(tmp_path):
    src = (scenario.SCENARIO_DIR / "paper.toml").read_text().replace('switching = "implicit"', "boundary_layer = 0.2")
    p = tmp_path / "s.toml"
    p.write_text(src)
    g = scenario.load(str(p)).gains
    assert g.switching == "boundary" and g.boundary_layer == 0.2


# ----------------------------------------------------------------------------- physics
PHYSICS = [("follower1", m) for m in ORDERS] + [(law, m) for law in ("follower", "followerr", "rea") for m in (2, 4)]


@pytest.mark.slow
@pytest.mark.parametrize("law, m", PHYSICS)
def test_paper_corridor_flies_at_every_order_and_law(law, m):
    """As a scenario file says it: [dynamics] order = m and law, nothing else changed."""
    import swarm
    res = swarm.fly(swarm.load_scenario("paper", overrides={"dynamics.order": m, "dynamics.law": law}))
    mt = res.metrics
    assert mt["success"] and mt["wall_contacts"] == 0 and mt["drone_contacts"] == 0
    assert mt["max_tracking_error_m"] < 0.10
    assert res.log["switching"].shape[1:] == (3, 3) and np.isfinite(res.log["switching"]).all()
    assert mt["formation_error_final"] < 1e-2


def test_gauss_seidel_settles_the_relay_problem_on_the_sparse_path():
    """Under Omega_bar each follower's Gamma block is its own 3 x 3, so projected Gauss-Seidel
    solves the relay problem every step and block principal pivoting is never needed (a
    70-agent lattice leaving its nominal shape: sigma saturates and then slides)."""
    from swarm.planning.lattice import lattice_formation
    r, nb, leaders, w = lattice_formation(70)
    fm = follower_matrix(r, nb, leaders, weights=w)
    ag = Integrator.positions(4)
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=3.0, c2=50.0, law="follower")
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.array([6.0, 0, 0]), r[list(fm.leaders)]),
            Keyframe(1.0, 0.5, np.eye(3), np.array([6.0, 0, 0]), r[list(fm.leaders)])]
    x0 = np.hstack([r, np.zeros((70, 9))])
    x0[:, :3] += np.random.default_rng(0).normal(scale=0.5, size=(70, 3))  # off the formation
    pl = Planner(fm, ag, g, Schedule(keys, [0, 0, 0], 4), x0, PlannerConfig(law="follower", dt=1e-3))
    assert pl._fused is None and pl._response is not None   # the stage-wise path
    t, states, _ = pl.simulate(1.5, log_every=100)[:3]
    assert pl.relay_pivots_max == 0 and pl.relay_unconverged == 0
    sw = np.abs(pl.simulate(1.6, log_every=1).switching) / pl.c2
    assert (sw > 1 - 1e-12).any() or np.abs(sw).max() > 0.1  # the switching is at work, not idle


def test_relay_solver_iterations_and_its_cap():
    """An unconstrained solution inside the box is the answer at the first iteration; a problem
    that needs three pivoting rounds, capped at two, returns -1 with the last iterate clipped
    to the box; the cap reached exactly (three) still solves it."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(4, 4))
    M = M @ M.T + 0.5 * np.eye(4)
    inside, s_star = np.zeros(4), np.array([0.5, -0.2, 0.1, 0.9])
    assert relay_solve(-M, M @ s_star, inside) == 1  # w = a - M sigma = 0 at s_star, inside the box
    np.testing.assert_allclose(inside, s_star, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(5):  # the fifth problem drawn from this generator needs 3 rounds
        M = rng.normal(size=(4, 4))
        M = M @ M.T + 0.5 * np.eye(4)
        a = 3 * rng.normal(size=4)
    full = np.zeros(4)
    assert relay_solve(-M, a, full) == 3
    capped = np.full(4, 7.0)
    assert relay_solve(-M, a, capped, max_iter=2) == -1
    assert np.all(np.abs(capped) <= 1) and not np.allclose(capped, full)
    exact = np.zeros(4)
    assert relay_solve(-M, a, exact, max_iter=3) == 3
    np.testing.assert_array_equal(exact, full)
    # one round only: sigma is the first iterate clipped to the box. The first guess puts the
    # components where x0 = -Gam^-1 a is outside the box at their bound and solves the others exactly
    rng = np.random.default_rng(2)
    for _ in range(55):  # the 55th problem's first iterate has a free component above 1, another inside
        M = rng.normal(size=(4, 4))
        M = M @ M.T + 0.5 * np.eye(4)
        a = 3 * rng.normal(size=4)
    x0 = np.linalg.solve(M, a)
    first = np.where(np.abs(x0) > 1, np.sign(x0), 0.0)
    free = first == 0
    first[free] = np.linalg.solve(M[np.ix_(free, free)], a[free] - M[np.ix_(free, ~free)] @ first[~free])
    assert first[free].max() > 1.2 and np.abs(first).min() < 0.9
    one = np.zeros(4)
    assert relay_solve(-M, a, one, max_iter=1) == -1
    np.testing.assert_allclose(one, np.clip(first, -1, 1), rtol=0, atol=1e-12)


def test_formation_error_on_one_snapshot_and_on_positions_only():
    """eq. (obj2) is zero for followers placed at -Omega_ff^-1 Omega_fl times the leaders' states;
    formation_error takes one snapshot (n, m, 3) as well as a time series, and
    formation_error_final looks at the positions only (the followers' velocities are off)."""
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3], weights=PAPER_W)
    rng = np.random.default_rng(4)
    x = np.zeros((7, 2, 3))
    x[list(fm.leaders)] = rng.normal(size=(4, 2, 3))
    x[list(fm.followers)] = -np.einsum("fl,lmd->fmd", fm.sigma_matrix, x[list(fm.leaders)])
    assert formation_error(fm, x) == pytest.approx(0.0, abs=1e-12)
    x[list(fm.followers), 1] += 0.5  # velocities off the formation, positions on it
    assert formation_error(fm, x) == pytest.approx(formation_error(fm, x[None])[0], rel=1e-12)
    assert formation_error(fm, x) == pytest.approx(0.5 * np.sqrt(3 * 3), rel=1e-12)
    off = x.copy()
    off[list(fm.followers), 0] += 1.0  # positions off the formation (a translation would not be)
    assert formation_error_final(fm, np.stack([off, off, x])) == pytest.approx(0.0, abs=1e-12)  # the last sample
    assert formation_error_final(fm, np.stack([x, x, off])) == pytest.approx(np.sqrt(3 * 3), rel=1e-12)


def test_implicit_switching_refuses_a_step_whose_sigma_gain_is_not_negative():
    from swarm.planning.relay import require_negative_diagonal as _require_negative_diagonal
    _require_negative_diagonal(np.array([-2.0, -1e-3]))
    with pytest.raises(ValueError, match=r"must be negative \(K B < 0\).*up to 0\.5.*lower dt"):
        _require_negative_diagonal(np.array([-1.0, 0.5]))
    with pytest.raises(ValueError, match=r"up to 0;"):  # a zero gain cannot move v either
        _require_negative_diagonal(np.array([-1.0, 0.0]))
