"""Closed loop: convergence for m = 1..5, all follower laws, exact leader tracking, fused = stage-wise."""

import numpy as np
import pytest

from swarm.planning.dynamics import Integrator, design_gains
from swarm.planning.formation import follower_matrix
from swarm.planning.maneuver import Keyframe, Schedule, rotation_from_rpy
from swarm.planning.planner import LAWS, Planner, PlannerConfig
from swarm.planning.targets import desired_positions, formation_error
from conftest import PAPER_NB, PAPER_R, PAPER_W


def _paper_gains(m, c2=20.0):
    """The paper's formation, an m-th order agent seeing its position, and the gains for them."""
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3], weights=PAPER_W)
    ag = Integrator.positions(m)
    return fm, ag, design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.5, c2=c2)


def _at_rest(m):
    """The paper's leaders holding their nominal shape (one keyframe), smooth to order m."""
    return Schedule([Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4])], [0, 0, 0], smoothness=m)


def _loop(m, law, seed, t_end=14.0, dt=1e-3, c2=20.0, leaders_on_reference=False, switching="implicit"):
    fm, ag, g = _paper_gains(m, c2)
    flat = np.array([[6, 0, -2], [0, 0, -2], [0, 6, -2], [0, -6, -2]], float)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4]),  # from rest
            Keyframe(4.0, 0.7, rotation_from_rpy(20, 0, 30), np.array([1.0, 0.5, 0]), flat),
            Keyframe(7.0, 0.7, rotation_from_rpy(20, 0, 30), np.zeros(3), flat)]  # comes to rest
    sch = Schedule(keys, [0, 0, 0], smoothness=m)
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=(7, 3 * m))
    x0[:, :3] += PAPER_R
    if leaders_on_reference:
        d = desired_positions(fm, sch, np.array([0.0]), m - 1)[:, 0, :4]  # (m, 4, 3)
        x0[:4] = np.moveaxis(d, 0, 1).reshape(4, 3 * m)
    pl = Planner(fm, ag, g, sch, x0, PlannerConfig(law=law, dt=dt, switching=switching), rng=rng)
    t, x, u = pl.simulate(t_end, log_every=50)[:3]
    err = np.linalg.norm(x[:, :, 0] - desired_positions(fm, sch, t, 0)[0], axis=-1)
    return fm, t, x, u, err


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
def test_converges_from_random_initial_states(m):
    # implicit switching (the default): no boundary layer at any order
    for seed in (0, 1):
        _, _, _, _, err = _loop(m, "follower1", seed)
        assert err[-1].max() < 1e-3, (m, seed, err[-1])
        assert err[0].max() > 0.3  # it really started away from the formation


@pytest.mark.parametrize("law", LAWS)
def test_every_follower_law_converges(law):
    fm, t, x, _, err = _loop(3, law, 5)
    assert err[-1].max() < 1e-3
    pos_resid = formation_error(fm, x[:, :, :1])  # eq. (obj2) on positions
    assert pos_resid[-1] < 1e-3


def test_leaders_track_to_integrator_accuracy():
    """On a smooth reference the leaders' error is at RK4 accuracy, not an O(dt) lag."""
    _, t, _, _, err = _loop(4, "follower1", 2, dt=2e-3, leaders_on_reference=True)
    # the whole maneuver: accelerating, rotating, scaling, reshaping, stopping
    assert err[:, :4].max() < 1e-6
    assert err[0, 4:].max() > 0.3  # followers started off: the leaders ignore them


@pytest.mark.parametrize("switching", ["implicit", "explicit"])
def test_same_seed_same_numbers(switching):
    a = _loop(3, "follower", 7, t_end=2.0, switching=switching)
    b = _loop(3, "follower", 7, t_end=2.0, switching=switching)
    np.testing.assert_array_equal(a[2], b[2])


def test_linear_cost_sparse_coupling():
    """Large lattices use sparse coupling and step without densifying: the stored nonzeros of the
    coupling W (CSR, as the compiled laws take it) and of the implicit step's sigma -> state (Lambda) and sigma -> v (Gamma) maps grow
    linearly in n (per agent about the same at 100 and 400 agents), so a step's cost does."""
    import scipy.sparse as sp
    from swarm.planning.lattice import lattice_formation
    per_agent = []
    for n in (100, 400):
        r, nb, leaders, w = lattice_formation(n, seed=0)
        fm = follower_matrix(r, nb, leaders, weights=w)
        assert fm.localizable and np.abs(fm.sigma_matrix).max() <= 1 + 1e-12
        ag = Integrator.positions(2)
        g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, c2=1.0, law="follower")
        keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), r[list(fm.leaders)])]
        pl = Planner(fm, ag, g, Schedule(keys, [0, 0, 0], 2), np.hstack([r, np.zeros_like(r)]),
                     PlannerConfig(law="follower", dt=1e-3))
        assert pl._fused is None
        resp = pl._response
        assert sp.issparse(resp.lam)
        nnz = [pl._loop.w_val.size, resp.lam.nnz, resp.gam.nnz if sp.issparse(resp.gam) else np.count_nonzero(resp.gam)]
        per_agent.append(np.array(nnz) / n)
        pl.simulate(0.02)[:3]
        assert np.isfinite(pl.X).all() and pl.relay_unconverged == 0
    ratio = per_agent[1] / per_agent[0]
    assert np.all(ratio < 1.3), ratio  # a dense map would grow 4x per agent from 100 to 400


@pytest.mark.parametrize("law", LAWS)
def test_sparse_sigma_response_is_the_one_follower_at_a_time_probe(law, monkeypatch):
    """The sparse path's Lam (sigma -> state after one RK4 step) and Gam (sigma -> v of that
    state) probe several followers at once, those whose four-hop coupling neighbourhoods are
    disjoint. On a 40-agent lattice (fewer probes than followers, so probes are shared) they
    equal the maps probed one follower and one axis at a time, with no colouring."""
    from swarm.planning.lattice import lattice_formation
    from swarm.planning.implicit import SigmaResponse as _SigmaResponse
    r, nb, leaders, w = lattice_formation(40, seed=1)
    fm = follower_matrix(r, nb, leaders, weights=w)
    ag = Integrator.positions(2)
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, c2=1.0, law=law)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), r[list(fm.leaders)])]
    pl = Planner(fm, ag, g, Schedule(keys, [0, 0, 0], 2), np.hstack([r, np.zeros_like(r)]),
                 PlannerConfig(law=law, dt=1e-3, fused=False))
    probes = []
    rk4 = Planner._rk4
    monkeypatch.setattr(Planner, "_rk4", lambda self, *a, **k: probes.append(1) or rk4(self, *a, **k))
    resp = _SigmaResponse(pl)
    monkeypatch.undo()
    N, nf = pl.s.size, pl.nf
    assert len(probes) < 3 * nf  # followers share probes
    lam, gam = np.zeros((N, 3 * nf)), np.zeros((3 * nf, 3 * nf))
    for col in range(3 * nf):
        sig = np.zeros(3 * nf)
        sig[col] = 1.0
        ds = pl._rk4(np.zeros(N), np.zeros((3, pl.nl, 3)), np.zeros((pl.n, 3)), sig.reshape(nf, 3))[0]
        lam[:, col], gam[:, col] = ds, pl._sliding(ds).ravel()
    np.testing.assert_allclose(resp.lam.toarray(), lam, rtol=1e-12, atol=1e-15 * np.abs(lam).max())
    np.testing.assert_allclose(resp.gam.toarray(), gam, rtol=1e-12, atol=1e-15 * np.abs(gam).max())
    np.testing.assert_array_equal(resp.diag, np.diag(gam))
    assert resp.lam.nnz == np.count_nonzero(lam) and resp.gam.nnz == np.count_nonzero(gam)  # no stored zeros


def _fused_then_stagewise(law, **config):
    """The paper's formation (m = 3) from a random state through a turn and a shrink for 1 s,
    noise on: the run of the fused dense path, then of the stage-wise one."""
    fm, ag, g = _paper_gains(3)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4]),
            Keyframe(2.0, 0.8, rotation_from_rpy(10, 0, 20), np.array([1.0, 0, 0]), PAPER_R[:4] * 0.9)]
    sch = Schedule(keys, [0, 0, 0], smoothness=3)
    x0 = np.random.default_rng(3).normal(size=(7, 9))
    out = []
    for fused in (True, False):
        cfg = PlannerConfig(law=law, dt=2e-3, noise_sigma=0.01, fused=fused, **config)
        pl = Planner(fm, ag, g, sch, x0, cfg, rng=np.random.default_rng(9))
        assert (pl._fused is not None) == fused
        out.append(pl.simulate(1.0, log_every=10))
    return out, pl


def _assert_same_run(a, b):
    np.testing.assert_allclose(a.states, b.states, atol=1e-9)
    np.testing.assert_allclose(a.inputs, b.inputs, atol=1e-7)
    np.testing.assert_allclose(a.switching, b.switching, atol=1e-7)


@pytest.mark.parametrize("switching", ["implicit", "explicit"])
@pytest.mark.parametrize("law", LAWS)
def test_fused_and_stagewise_rk4_agree(law, switching):
    """The dense fused step is the same RK4 arithmetic as the stage-wise (and large-n sparse) one,
    with the implicit relay problem or the exact stage-wise sgn, noise on.

    (With a thin boundary layer the sampled loop chatters chaotically inside it, so rounding-level
    differences grow; with the exact sgn both paths are piecewise linear and agree to rounding.)
    """
    out, _ = _fused_then_stagewise(law, switching=switching)
    _assert_same_run(*out)
    assert np.abs(out[0].switching).max() > 0  # the switching term was active


@pytest.mark.parametrize("law", ["follower1", "followerr"])
def test_where_gauss_seidel_gives_up_the_exact_pivoting_flies_the_same(law, monkeypatch):
    """relay_max_sweeps = 1: on the stage-wise path Gauss-Seidel gives up on the steps that need
    more sweeps and block principal pivoting solves the relay problem; the run is then the fused
    dense path's, which solves it exactly every step."""
    import scipy.sparse as sp
    import swarm.planning.implicit as implicit_mod
    solves = []  # the stage-wise path's (its Gamma is sparse; the fused path's is dense)
    exact = implicit_mod.relay_solve
    monkeypatch.setattr(implicit_mod, "relay_solve",
                        lambda gam, *a, **k: (sp.issparse(gam) and solves.append(1)) or exact(gam, *a, **k))
    (fused, stagewise), pl = _fused_then_stagewise(law, relay_max_sweeps=1)
    assert len(solves) > 0 and pl.relay_unconverged == 0  # the stage-wise path fell back to pivoting
    _assert_same_run(fused, stagewise)


def test_every_relay_solve_that_hits_its_cap_is_counted(monkeypatch):
    """``relay_unconverged`` (the tests' check that the implicit step was solved) counts each
    step whose pivoting returned -1, and ``relay_pivots_max`` keeps the most iterations."""
    import swarm.planning.fused as fused_mod
    exact, calls = fused_mod.relay_solve, []

    def capped(*args, **kwargs):
        calls.append(exact(*args, **kwargs))
        return -1 if len(calls) % 2 else calls[-1]
    monkeypatch.setattr(fused_mod, "relay_solve", capped)
    fm, ag, g = _paper_gains(3)
    sch = _at_rest(3)
    pl = Planner(fm, ag, g, sch, np.random.default_rng(3).normal(size=(7, 9)), PlannerConfig(dt=2e-3))
    pl.simulate(0.2)
    assert len(calls) > 2  # the fused path pivots where the unconstrained guess leaves the box
    assert pl.relay_unconverged == (len(calls) + 1) // 2
    assert pl.relay_pivots_max == max(calls[1::2])


@pytest.mark.parametrize("law", LAWS)
def test_fused_explicit_step_is_the_stagewise_rk4_written_out(law):
    """The fused explicit step's dense maps (its stage sgn arguments a2..a4 and the step itself)
    against the stage-wise RK4 through the planner's right-hand side, at a random state,
    references and noise of 1, with each stage's sigma an arbitrary value in [-1, 1] (the maps
    are affine in all of them). A coefficient slip such as h^3/5 for h^3/4 in a4's noise term
    moves a4 by about 1e-6 of itself here, and only near a switching in a flight."""
    fm, ag, g = _paper_gains(3)
    sch = _at_rest(3)
    rng = np.random.default_rng(5)
    h = 0.01
    pl = Planner(fm, ag, g, sch, rng.normal(size=(7, 9)), PlannerConfig(law=law, dt=h, switching="explicit"))
    fu, nl, nf, S = pl._fused, pl.nl, pl.nf, 3 * pl.nf
    s = rng.normal(size=pl.s.size)
    rho = rng.normal(size=(3, nl, 3))              # at t, t + h/2, t + h
    nu = rng.normal(size=(1, pl.n, ag.C.shape[0]))  # held over the step
    sig = rng.uniform(-1, 1, size=(4, nf, 3))
    fu.precompute(rho, nu)
    k1, _, a1 = pl._rhs(s, rho[0], nu[0], sig[0])
    k2, _, a2 = pl._rhs(s + h / 2 * k1, rho[1], nu[0], sig[1])
    k3, _, a3 = pl._rhs(s + h / 2 * k2, rho[1], nu[0], sig[2])
    k4, _, a4 = pl._rhs(s + h * k3, rho[2], nu[0], sig[3])
    s1 = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    # the fused maps: a_j = Tb_j s + x_j + sum_i C_ji sigma_i, s+ = [Phi | Lam] [s; sigma] + G_k
    Tb, sg = fu.Tb.reshape(4, S, -1), sig.reshape(4, S)
    fused = [Tb[0] @ s,
             Tb[1] @ s + fu.x2[0] + fu.C21 @ sg[0],
             Tb[2] @ s + fu.x3[0] + fu.C31 @ sg[0] + fu.C32 @ sg[1],
             Tb[3] @ s + fu.x4[0] + fu.C41 @ sg[0] + fu.C42 @ sg[1] + fu.C43 @ sg[2]]
    for a_f, a_s in zip(fused, (a1, a2, a3, a4)):
        np.testing.assert_allclose(a_f, a_s.ravel(), rtol=1e-10, atol=1e-10 * np.abs(a_s).max())
    np.testing.assert_allclose(fu.Big @ np.concatenate([s, sg.ravel()]) + fu.Gk[0], s1, rtol=1e-10,
                               atol=1e-10 * np.abs(s1).max())


def test_boundary_layer_saturates_v_over_phi():
    """switching = "boundary": sat(v / phi) in both paths; phi is refused with another scheme."""
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3], weights=PAPER_W)
    ag = Integrator.positions(2)
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.5, c2=20.0)
    sch = _at_rest(2)
    x0 = np.random.default_rng(3).normal(size=(7, 6))
    out = []
    for fused in (True, False):
        pl = Planner(fm, ag, g, sch, x0, PlannerConfig(law="follower", dt=2e-3, switching="boundary",
                                                      boundary_layer=0.5, fused=fused))
        out.append(pl.simulate(0.5, log_every=10))
    np.testing.assert_allclose(out[0].states, out[1].states, atol=1e-9)
    sw = out[1].switching / g.c2  # the stage-wise path's reported sat(v / phi): the fused path's
    np.testing.assert_allclose(out[0].switching / g.c2, sw, atol=1e-9)
    assert sw.min() == -1.0 and sw.max() == 1.0 and (np.abs(sw) < 1 - 1e-9).mean() > 0.5  # saturated both ways, and inside
    with pytest.raises(ValueError, match="boundary_layer"):
        Planner(fm, ag, g, sch, x0, PlannerConfig(boundary_layer=0.5))
    with pytest.raises(ValueError, match="needs boundary_layer"):
        Planner(fm, ag, g, sch, x0, PlannerConfig(switching="boundary"))
    with pytest.raises(ValueError, match="unknown switching"):
        Planner(fm, ag, g, sch, x0, PlannerConfig(switching="smooth"))


def test_planner_input_errors_name_the_choices_and_the_shape():
    """A Python caller's slips: an unknown law names the laws; a wrong x0 names the shape wanted."""
    fm, ag, g = _paper_gains(3)
    sch = _at_rest(3)
    x0 = np.zeros((7, 9))
    with pytest.raises(ValueError, match=r"unknown follower law 'follower2'; choose one of " + ", ".join(LAWS) + "$"):
        Planner(fm, ag, g, sch, x0, PlannerConfig(law="follower2"))
    with pytest.raises(ValueError, match=r"^x0 must have shape \(7, 9\), got \(7, 6\)$"):
        Planner(fm, ag, g, sch, x0[:, :6])
    with pytest.raises(ValueError, match=r"^communication faults apply to the laws follower, follower1 and rea \(followerr.s"):
        Planner(fm, ag, g, sch, x0, PlannerConfig(law="followerr", packet_loss=0.1))


def test_simulate_logs_the_start_every_kth_step_and_the_last():
    fm, ag, g = _paper_gains(2)
    sch = _at_rest(2)
    x0 = np.hstack([PAPER_R, np.zeros((7, 3))])
    cfg = PlannerConfig(law="follower", dt=1e-3)
    np.testing.assert_allclose(Planner(fm, ag, g, sch, x0, cfg).simulate(0.105, log_every=10).t,
                               np.r_[np.arange(0, 0.1001, 0.01), 0.105], rtol=0, atol=1e-12)
    every = Planner(fm, ag, g, sch, x0, cfg).simulate(0.02)[:3]  # log_every defaults to 1: each step
    np.testing.assert_allclose(every[0], np.arange(21) * 1e-3, rtol=0, atol=1e-12)
    assert every[1].shape == (21, 7, 2, 3) and every[2].shape == (21, 7, 3)
    np.testing.assert_array_equal(Planner(fm, ag, g, sch, x0, cfg).simulate(0.02).t, every[0])
    t, x, u = Planner(fm, ag, g, sch, x0, cfg).simulate(0.105, log_every=10)[:3]  # log_every and the last step
    assert len(t) == len(x) == len(u) == 12 and t[-1] == pytest.approx(0.105, abs=1e-12)


def test_noise_and_communication_faults_are_seeded_and_reach_every_step():
    """Without ``rng`` (``comm_rng``) the measurement noise (the packet losses) comes from a
    generator seeded 0: the run is the one with ``default_rng(0)`` passed, and the noise and
    the losses are really there (not the clean run)."""
    fm, ag, g = _paper_gains(2)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4]),
            Keyframe(0.3, 1.0, np.eye(3), np.array([1.0, 0, 0]), PAPER_R[:4])]  # the leaders move: a lost packet matters
    sch = Schedule(keys, [0, 0, 0], smoothness=2)
    x0 = np.hstack([PAPER_R, np.zeros((7, 3))])

    def run(rngs=None, **cfg):
        return Planner(fm, ag, g, sch, x0, PlannerConfig(law="follower", dt=2e-3, **cfg), **(rngs or {})).simulate(0.2)
    for cfg, key in (({"noise_sigma": 0.01}, "rng"), ({"packet_loss": 0.5}, "comm_rng")):
        default = run(**cfg)
        np.testing.assert_array_equal(default.states, run({key: np.random.default_rng(0)}, **cfg).states)
        assert np.abs(default.states - run({key: np.random.default_rng(1)}, **cfg).states).max() > 1e-9  # the generator given is used
        assert np.abs(default.states - run().states).max() > 1e-6
    assert np.abs(run(comm_delay=1).states - run().states).max() > 1e-6  # a delay alone: the channel is on
    for law, switching in (("follower", "explicit"), ("rea", "implicit")):  # the other stage-wise step, the x packets
        lossy = Planner(fm, ag, g, sch, x0, PlannerConfig(law=law, switching=switching, dt=2e-3, packet_loss=0.5))
        clean = Planner(fm, ag, g, sch, x0, PlannerConfig(law=law, switching=switching, dt=2e-3, fused=False))
        assert np.abs(lossy.simulate(0.2).states - clean.simulate(0.2).states).max() > 1e-6
    pl = Planner(fm, ag, g, sch, x0, PlannerConfig(law="follower", dt=2e-3, noise_sigma=0.01))
    pl.simulate(0.01)
    noise = pl._refs[1]  # the held noise of a chunk of steps (chunk, n, q): N(0, 0.01^2)
    assert noise.size > 20000 and noise.std() == pytest.approx(0.01, rel=0.03) and abs(noise.mean()) < 3e-4


@pytest.mark.parametrize("law", ["follower", "follower1", "rea"])
def test_a_channel_that_delivers_every_packet_at_once_is_no_channel(law):
    """The channel on (a loss probability of 1e-12: no packet is lost in 100 steps) but every
    packet fresh: what the followers receive (x, or eta and the measurement y = C x + noise) is
    what they would read live, so the run is bit for bit the one without the channel, noise and
    both switching schemes included."""
    fm, ag, g = _paper_gains(2)
    sch = _at_rest(2)
    x0 = np.hstack([PAPER_R, np.zeros((7, 3))])
    for switching in ("implicit", "explicit"):
        cfg = dict(law=law, switching=switching, dt=2e-3, noise_sigma=0.01)
        on = Planner(fm, ag, g, sch, x0, PlannerConfig(**cfg, packet_loss=1e-12))
        off = Planner(fm, ag, g, sch, x0, PlannerConfig(**cfg, fused=False))
        assert on.comm is not None and off.comm is None
        np.testing.assert_array_equal(on.simulate(0.2).states, off.simulate(0.2).states)


def test_follower1_holds_its_neighbours_innovations_too(monkeypatch):
    """Under follower1 the followers also couple their neighbours' innovations C eta_j - y_j, so a
    delayed packet delays those as well: the run with the channel's innovation corrections differs
    from the same run with them zeroed (with noise, the innovations change every step)."""
    fm, ag, g = _paper_gains(2)
    sch = _at_rest(2)
    x0 = np.hstack([PAPER_R, np.zeros((7, 3))])
    cfg = PlannerConfig(law="follower1", dt=2e-3, noise_sigma=0.01, comm_delay=2)
    held = Planner(fm, ag, g, sch, x0, cfg).simulate(0.2)
    received = Planner._received

    def without_innovations(self, s, noise):
        coupling, innovations = received(self, s, noise)  # one channel step
        return coupling, np.zeros_like(innovations)
    monkeypatch.setattr(Planner, "_received", without_innovations)
    live = Planner(fm, ag, g, sch, x0, cfg).simulate(0.2)
    assert np.abs(held.states - live.states).max() > 1e-6


def _second_order_paper_at_random_state(law, seed):
    """The paper's formation as second-order agents under ``law``, at a random flat state s
    (internal order), with random leader inputs rho, no noise and a held sigma = 0; the generator
    goes on from there."""
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
    ag = Integrator.positions(2)
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.0, c2=5.0, law=law)
    sch = Schedule([Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4])], np.zeros(3), smoothness=3)
    pl = Planner(fm, ag, g, sch, np.hstack([PAPER_R, np.zeros((7, 3))]), PlannerConfig(law=law, dt=1e-3))
    rng = np.random.default_rng(seed)
    s = pl.s + rng.normal(size=pl.s.shape)
    return pl, s, rng.normal(size=(4, 3)), np.zeros((7, 3)), np.zeros((3, 3)), rng


@pytest.mark.parametrize("law", LAWS)
def test_each_follower_law_reads_what_its_equation_says(law):
    """The followers' inputs u_f move with the observers' eta (eq. follower, follower1), with the
    true states x (eq. rea: relative states, no observer), or with the per-edge relative
    observers only (eq. followerr), and with nothing else; the leaders' u with their own eta."""
    pl, s, rho, noise, sigma, rng = _second_order_paper_at_random_state(law, seed=3)
    n3 = 7 * 6
    parts = {"x": slice(0, n3), "eta": slice(n3, 2 * n3), "rel": slice(2 * n3, s.size)}
    base = pl._rhs(s, rho, noise, sigma)[1]
    moved = {}
    for name, sl in parts.items():
        ds = np.zeros_like(s)
        ds[sl] = rng.normal(size=ds[sl].shape)
        moved[name] = np.abs(pl._rhs(s + ds, rho, noise, sigma)[1] - base).max(axis=1) > 1e-12
    reads = {"follower": "eta", "follower1": "eta", "rea": "x", "followerr": "rel"}[law]
    for name, hit in moved.items():  # internal order: leaders first
        assert hit[4:].all() == (name == reads) and (hit[4:].any() == (name == reads)), (law, name)
        assert hit[:4].all() == (name == "eta"), (law, name)


@pytest.mark.parametrize("law", LAWS)
def test_observer_laws_couple_the_neighbours_innovations(law):
    """eq. (follower)/(follower1): a follower's observer gets c1 L sum_j w_ij (C eta_j - y_j), so
    moving the leaders' true states (their outputs y_j) moves the followers' eta'; under rea and
    followerr a follower's own observer sees only its own output."""
    pl, s, rho, noise, sigma, rng = _second_order_paper_at_random_state(law, seed=4)
    ds = np.zeros_like(s)
    ds[:4 * 6] = rng.normal(size=4 * 6)  # the leaders' x (internal order: leaders first)
    n3 = 7 * 6
    deta = pl._rhs(s + ds, rho, noise, sigma)[0][n3:2 * n3] - pl._rhs(s, rho, noise, sigma)[0][n3:2 * n3]
    follower_rows = np.abs(deta.reshape(7, 6)[4:, :-3]).max(axis=1)  # not the last block: B u_i (rea's u moves)
    assert np.all(follower_rows > 1e-9) == (law in ("follower", "follower1")), law
    assert np.all(follower_rows < 1e-12) == (law not in ("follower", "follower1")), law


# ----------------------------------------------------------------------------- pieces, by hand
@pytest.mark.parametrize("m", [1, 3])
@pytest.mark.parametrize("law", ["follower", "follower1", "rea"])
def test_fastest_mode_bounds_the_followers_block_form(m, law):
    """fastest_mode works per eigenvalue mu of the followers' coupling block; the whole linear
    part it stands for, written out with Kronecker products (eq. tr2: I x A + c1 (W_ff x BK)
    for the states, I x A + (I + c1 W_ff) x LC for the observers of follower/follower1, I x A +
    I x LC for rea; W_ff = Omega_ff^T Omega_ff under follower1, I otherwise), has no eigenvalue
    beyond it, and one at it up to the leaders' own closed loop."""
    from swarm.planning.dynamics import leader_closed_loop
    from swarm.planning.planner import fastest_mode
    fm, ag, g = _paper_gains(m)
    A, B, C = ag.A, ag.B, ag.C
    nf = fm.omega_ff.shape[0]
    W = fm.omega_ff.T @ fm.omega_ff if law == "follower1" else np.eye(nf)
    I = np.eye(nf)
    states = np.kron(I, A) + g.c1 * np.kron(W, B @ g.K)
    obs = np.kron(I, A) + (np.kron(I + g.c1 * W, g.L @ C) if law != "rea" else np.kron(I, g.L @ C))
    radius = max(np.abs(np.linalg.eigvals(M)).max() for M in (states, obs))
    leaders = np.abs(np.linalg.eigvals(leader_closed_loop(g.beta, A, g.L, C))).max()
    rate = fastest_mode(fm, ag, g, law)
    assert radius <= rate * (1 + 1e-9)
    assert rate == pytest.approx(max(radius, leaders), rel=1e-9)
    if law == "follower1":
        assert np.linalg.eigvalsh(W).max() > 2  # the paper's formation: the coupling block matters


def test_greedy_colouring_is_proper_on_graphs_that_need_many_colours():
    """The sigma-response probes share a column only between nodes that do not conflict: the
    colouring must be proper, also for cliques (K5 needs 5 colours) and random graphs."""
    import scipy.sparse as sp
    from swarm.planning.implicit import greedy_colouring as _greedy_colouring
    rng = np.random.default_rng(3)
    graphs = [np.ones((5, 5), bool)] + [rng.random((12, 12)) < p for p in (0.2, 0.5, 0.8)]
    for g in graphs:
        g = g | g.T
        np.fill_diagonal(g, True)
        colour = _greedy_colouring(sp.csr_matrix(g))
        off = g & ~np.eye(len(g), dtype=bool)
        assert (colour >= 0).all()
        assert not (off & (colour[:, None] == colour[None, :])).any()
    assert len(set(_greedy_colouring(sp.csr_matrix(np.ones((5, 5), bool))).tolist())) == 5
    # and few: the colours are 0..k-1 with k at most the largest degree + 1 (the greedy bound; each
    # colour is three probes): a path alternates two, a graph with no edges has one
    for g in graphs:
        g = g | g.T
        colour = _greedy_colouring(sp.csr_matrix(g | np.eye(len(g), dtype=bool)))
        k = colour.max() + 1
        assert set(colour.tolist()) == set(range(k)) and k <= (g & ~np.eye(len(g), dtype=bool)).sum(1).max() + 1
    path = np.eye(6, dtype=bool) | np.eye(6, k=1, dtype=bool) | np.eye(6, k=-1, dtype=bool)
    assert _greedy_colouring(sp.csr_matrix(path)).tolist() == [0, 1, 0, 1, 0, 1]
    assert _greedy_colouring(sp.identity(4, format="csr")).tolist() == [0, 0, 0, 0]


def test_desired_positions_default_to_the_positions_alone():
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3], weights=PAPER_W)
    sch = _at_rest(2)
    t = np.array([0.0, 1.0])
    np.testing.assert_array_equal(desired_positions(fm, sch, t), desired_positions(fm, sch, t, 0))
    assert desired_positions(fm, sch, t).shape == (1, 2, 7, 3)


@pytest.mark.parametrize("law", LAWS)
def test_planner_refuses_a_step_its_own_laws_fastest_mode_cannot_resolve(law):
    """RK4 is stable for dt |lambda| <= 2.5; the limit is the fastest mode of the law chosen
    (follower1's is 4 to 11 times the Omega_bar laws' on the paper's formation): just above it
    the planner refuses with the numbers, just below it runs."""
    from swarm.planning.planner import fastest_mode
    fm, ag, g = _paper_gains(3)
    sch = _at_rest(3)
    x0 = np.zeros((7, 9))
    x0[:, :3] = PAPER_R
    limit = 2.5 / fastest_mode(fm, ag, g, law)
    with pytest.raises(ValueError, match=r"dt = .* is too long for this closed loop: its fastest mode is") as e:
        Planner(fm, ag, g, sch, x0, PlannerConfig(law=law, dt=1.02 * limit))
    assert f"RK4 needs dt <= {limit:.3g} s" in str(e.value)  # the step that would run
    Planner(fm, ag, g, sch, x0, PlannerConfig(law=law, dt=0.98 * limit))


def test_a_closed_loops_probes_are_kept_for_the_next_planner_of_the_same_loop():
    """A sweep builds a planner for each seed: the fused path's matrices are probed once for each
    closed loop (by what the right-hand side reads), another seed reuses them, other gains are
    probed afresh, and the kept matrices are the ones a fresh probe gives."""
    from swarm.planning import fused

    def planner(seed, c2=20.0):
        fm, ag, g = _paper_gains(4, c2)
        rng = np.random.default_rng(seed)
        x0 = rng.normal(size=(7, 12)) + np.hstack([PAPER_R, np.zeros((7, 9))])
        return Planner(fm, ag, g, _at_rest(4), x0, PlannerConfig(dt=1e-3), rng=rng)

    fused._PROBES.clear()
    a, b, other = planner(0), planner(1), planner(0, c2=15.0)
    assert len(fused._PROBES) == 2
    assert all(x is y for x, y in zip(fused._probed(a), fused._probed(b)))
    assert not np.array_equal(fused._probed(a)[6], fused._probed(other)[6])  # E: the switching input's map, c2
    fused._PROBES.clear()
    fresh = planner(1)
    for name in ("Phi", "Ks", "Lam", "Gam", "Ginv", "_exo", "Us", "Ur", "Ug"):
        np.testing.assert_array_equal(getattr(fresh._fused, name), getattr(b._fused, name), err_msg=name)
