"""Gains: the LMIs hold, the poles are where the decay rate puts them, infeasible input is refused."""

import numpy as np
import pytest

from swarm.planning.dynamics import (GainError, Integrator, companion, companion_beta, design_gains, gamma_u,
                                     leader_closed_loop)
from conftest import PAPER_OFF, PAPER_OFL


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
def test_lmis_hold_and_closed_loops_are_hurwitz(m):
    ag = Integrator.positions(m)
    g = design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), decay=1.0)
    A, B, C = ag.A, ag.B, ag.C
    assert np.linalg.eigvalsh(A.T @ g.H + g.H @ A - 2 * C.T @ C).max() < 0  # eq. (thu)
    assert np.linalg.eigvalsh(A @ g.P + g.P @ A.T - 2 * B @ B.T).max() < 0  # eq. (tee1)
    assert np.linalg.eigvalsh(g.H).min() > 0 and np.linalg.eigvalsh(g.P).min() > 0
    # (L and K against an independent solution: tests/test_golden.py, the Lyapunov equations)
    # decay 1: the observer and the coupling are at least e^{-t} stable
    assert np.linalg.eigvals(A + g.L @ C).real.max() < -0.99
    assert np.linalg.eigvals(A + B @ g.K).real.max() < -0.99
    assert np.linalg.eigvals(companion(g.beta)).real.max() < 0
    lam = np.linalg.eigvalsh(PAPER_OFF.T @ PAPER_OFF).min()
    assert g.c1 > max(1, 1 / lam)  # default law follower1 (Omega_hat)
    assert g.c2 >= 4 * 1.5 * g.gamma_u * (1 - 1e-12)  # c2 >= n_l sigma gamma_u


def test_pole_placement():
    beta = companion_beta([-1, -2, -3])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(companion(beta)).real), [-3, -2, -1], atol=1e-9)


def test_unobservable_output_is_refused():
    ag = Integrator(m=2, C=np.kron(np.array([[0.0, 1.0]]), np.eye(3)))  # velocities only
    with pytest.raises(GainError, match="not observable"):
        design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL))


def test_defaults_are_the_documented_ones_and_a_scenarios(tmp_path):
    """design_gains without options: W_1's poles -1.5, -2, -2.5 rad/s, decay 1 /s, zeta 1,
    gamma_m 0, c1 1.2 times its bound; the same gains as with each passed explicitly. A scenario
    without ``gains.decay`` gets the same decay (H and P depend on A, B, C and the decay only)."""
    from swarm.api import load_scenario
    from swarm.build import make_gains
    from swarm.scenario import ASSETS
    ag = Integrator.positions(3)
    sigma = np.linalg.solve(PAPER_OFF, PAPER_OFL)
    g = design_gains(ag, PAPER_OFF, sigma)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(companion(g.beta)).real), [-2.5, -2.0, -1.5], atol=1e-9)
    assert g.details["poles"] == [-1.5, -2.0, -2.5]
    assert (g.details["decay"], g.details["zeta"], g.details["gamma_m"]) == (1.0, 1.0, 0.0)
    assert g.c1 == pytest.approx(1.2 * g.details["c1_bound"], rel=1e-12)
    explicit = design_gains(ag, PAPER_OFF, sigma, poles=[-1.5, -2.0, -2.5], decay=1.0, zeta=1.0, gamma_m=0.0,
                            c1=1.2 * g.details["c1_bound"])
    for a, b in ((g.H, explicit.H), (g.P, explicit.P), (g.beta, explicit.beta)):
        np.testing.assert_allclose(a, b, rtol=1e-9)
    assert (g.c2, g.gamma_u) == (explicit.c2, explicit.gamma_u)
    text = (ASSETS / "scenarios" / "paper.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("decay =")]
    assert len(lines) == len(text.splitlines()) - 1
    (tmp_path / "no_decay.toml").write_text("\n".join(lines))
    sc = load_scenario(tmp_path / "no_decay.toml", overrides={"dynamics": {"order": 3}})
    assert sc.agent.m == 3 and sc.gains.decay == 1.0
    np.testing.assert_allclose(make_gains(sc).H, g.H, rtol=1e-9)


def test_a_solver_failure_names_the_lmi_and_the_setting(monkeypatch):
    """Clarabel failing (not infeasibility: a numerical breakdown) is a GainError that names the
    LMI and the scenario key to change, like every gain error, not cvxpy's traceback."""
    import cvxpy as cp

    def fail(self, *args, **kwargs):
        raise cp.error.SolverError("numerical trouble")
    monkeypatch.setattr(cp.Problem, "solve", fail)
    with pytest.raises(GainError, match=r"^LMI A\^T H \+ H A - 2 C\^T C < 0: solver failed \(numerical trouble\)$") as exc:
        design_gains(Integrator.positions(2), PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL))
    assert exc.value.key == "gains.decay"


def test_overrides_are_reported_against_bounds():
    g = design_gains(Integrator.positions(2), PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), c1=3.0, c2=10.0)
    assert g.c1 == 3.0 and g.c2 == 10.0 and g.details["c2_bound"] > 0


def test_c1_bound_depends_on_the_law():
    sig = np.linalg.solve(PAPER_OFF, PAPER_OFL)
    lam = np.linalg.eigvalsh(PAPER_OFF.T @ PAPER_OFF).min()
    hat = design_gains(Integrator.positions(2), PAPER_OFF, sig, law="follower1")
    bar = design_gains(Integrator.positions(2), PAPER_OFF, sig, law="follower")
    assert hat.details["c1_bound"] == pytest.approx(max(1, 1 / lam)) and bar.details["c1_bound"] == 1.0


def test_leader_transient_first_order_closed_form():
    """m = 1, observer error 0: e(t) = e0 exp(beta_0 t), so the transient input beta_0 e(t) peaks
    at t = 0 with |beta_0| ||e0||."""
    from swarm.planning.dynamics import leader_transient_sup
    ag = Integrator.positions(1)
    g = design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), decay=1.0)
    e0 = np.array([[0.3, -0.4, 0.0], [0.0, 0.1, 0.0]])
    sup = leader_transient_sup(g.beta, ag.A, g.L, ag.C, e0, np.zeros_like(e0), duration=5.0)
    assert sup == pytest.approx(abs(g.beta[0]) * 0.5, rel=1e-12)
    assert leader_transient_sup(g.beta, ag.A, g.L, ag.C, 0 * e0, 0 * e0, duration=5.0) == 0.0


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_measured_transient_is_below_the_appendix_bound(m):
    """The Appendix bounds the same transient by 4 psi zeta ||beta|| ||M|| ||M^-1|| (eq. up with
    gamma_m = 0); the measured sup from errors of size <= zeta stays below it."""
    from swarm.planning.dynamics import c2_measured, leader_transient_sup
    ag = Integrator.positions(m)
    g = design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), decay=1.0, zeta=1.0)
    rng = np.random.default_rng(m)
    e0, eta0 = rng.normal(size=(4, 3 * m)), rng.normal(size=(4, 3 * m))
    e0 /= np.linalg.norm(e0, axis=1, keepdims=True)
    eta0 /= np.linalg.norm(eta0, axis=1, keepdims=True)
    sup = leader_transient_sup(g.beta, ag.A, g.L, ag.C, e0, eta0, duration=10.0)
    assert 0 < sup <= g.gamma_u
    assert c2_measured(4, 1.5, sup) == pytest.approx(1.5 * 4 * 1.5 * sup)


def test_leader_transient_peaking_late_matches_the_closed_form():
    """m = 2, errors chosen so the transient input starts at 0 (p0 = 1, v0 = -beta_0/beta_1): it
    peaks after t = 0, so the time grid matters. By hand: e'' = beta_0 e + beta_1 e', so
    e(t) = c1 exp(l1 t) + c2 exp(l2 t) with l1, l2 the roots of s^2 - beta_1 s - beta_0, and the
    input is e''(t). Over a long window the sampled sup is the closed form's (to the sampling);
    over a window that ends while the input still grows it is the value at the window's end."""
    from swarm.planning.dynamics import leader_transient_sup
    ag = Integrator.positions(2)
    g = design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), decay=1.0)
    b0, b1 = g.beta
    p0, v0 = 1.0, -b0 / b1
    l1, l2 = np.roots([1.0, -b1, -b0]).astype(complex)
    c1 = (v0 - l2 * p0) / (l1 - l2)
    c2 = p0 - c1

    def u(t):
        return np.abs((c1 * l1 ** 2 * np.exp(l1 * t) + c2 * l2 ** 2 * np.exp(l2 * t)).real)

    e0 = np.array([[p0, 0.0, 0.0, v0, 0.0, 0.0]])
    fine = np.linspace(0.0, 10.0, 200001)
    assert u(0.0) < 1e-12 and fine[np.argmax(u(fine))] > 0.1  # the premise: it peaks late
    sup = leader_transient_sup(g.beta, ag.A, g.L, ag.C, e0, np.zeros_like(e0), duration=10.0)
    assert sup == pytest.approx(u(fine).max(), rel=1e-3)
    short = 0.25  # u still grows here: the sup over [0, 0.25] is u(0.25), the last sample
    assert np.all(np.diff(u(np.linspace(0.0, 0.35, 100))) > 0)
    got = leader_transient_sup(g.beta, ag.A, g.L, ag.C, e0, np.zeros_like(e0), duration=short, dt=0.0625)
    assert got == pytest.approx(u(short), rel=1e-9)


# ----------------------------------------------------------------------------- the agent model's checks
def test_default_output_is_the_position():
    """Integrator.positions(m): y = C x is the agent's position p (x = (p, p', ..., p^(m-1)))."""
    for m in (1, 2, 4):
        x = np.arange(3.0 * m) + 1.0
        np.testing.assert_array_equal(Integrator.positions(m).C @ x, x[:3])


@pytest.mark.parametrize("agent, key, reason", [
    (Integrator(m=0, C=np.zeros((3, 0))), "dynamics.order", r"m must be >= 1, got 0"),
    (Integrator(m=2, C=np.eye(3, 5)), "dynamics.C", r"3m = 6 columns, got shape \(3, 5\)"),
    (Integrator(m=2, C=np.ones(6)), "dynamics.C", r"3m = 6 columns, got shape \(6,\)"),
    (Integrator(m=2, C=np.hstack([np.zeros((3, 3)), np.eye(3)])), "dynamics.C", r"not observable"),
])
def test_unfit_agent_models_name_their_key_and_reason(agent, key, reason):
    with pytest.raises(GainError, match=reason) as e:
        agent.check()
    assert e.value.key == key


@pytest.mark.parametrize("poles", [[-1.0, 0.0], [-2.0, 0.5], [1j, -1j]])
def test_poles_on_or_right_of_the_imaginary_axis_are_refused(poles):
    """W_1 must be Hurwitz (eq. asv): a pole at 0 or on the imaginary axis is not stable."""
    with pytest.raises(GainError, match="negative real parts") as e:
        companion_beta(poles)
    assert e.value.key == "gains.poles"


def test_as_many_poles_as_the_order_are_needed():
    with pytest.raises(GainError, match=r"^need 3 poles for order m = 3, got 2$") as e:
        design_gains(Integrator.positions(3), PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), poles=[-1.0, -2.0])
    assert e.value.key == "gains.poles"


# ----------------------------------------------------------------------------- the Appendix, as printed
@pytest.mark.parametrize("poles", [[-1.0, -2.0], [-1.5, -1.5]])
def test_gamma_u_and_c2_are_the_appendix_formulas(poles):
    """gamma_u = 4 psi zeta ||beta|| ||M|| ||M^-1|| + gamma_m (Appendix, eq. up), W = M J M^-1:
    distinct eigenvalues give psi = 1 and M the eigenvectors; a repeated pole (a Jordan block)
    gives the Schur form (||M|| ||M^-1|| = 1) and psi = sqrt(6m + 3m (6m-1) ((6m-1) /
    (|lambda_max(W)| e))^(6m-1)). Theorem 3's c2 >= n_l sigma gamma_u, sigma the largest
    |sigma_ij| of Omega_ff^-1 Omega_fl, is the default c2. Typed from the paper."""
    ag = Integrator.positions(2)
    sigma = np.linalg.solve(PAPER_OFF, PAPER_OFL)
    g = design_gains(ag, PAPER_OFF, sigma, poles=poles, decay=1.0, zeta=0.7, gamma_m=0.3)
    lam, vec = np.linalg.eig(leader_closed_loop(g.beta, ag.A, g.L, ag.C))
    if poles[0] != poles[1]:
        psi, norms = 1.0, np.linalg.norm(vec, 2) * np.linalg.norm(np.linalg.inv(vec), 2)
    else:
        m = 2
        psi = np.sqrt(6 * m + 3 * m * (6 * m - 1) * ((6 * m - 1) / (abs(lam.real.max()) * np.e)) ** (6 * m - 1))
        norms = 1.0
    expected = 4 * psi * 0.7 * np.linalg.norm(g.beta) * norms + 0.3
    assert g.gamma_u == pytest.approx(expected, rel=1e-6)
    assert g.c2 == pytest.approx(4 * np.abs(sigma).max() * expected, rel=1e-6)
    assert gamma_u(g.beta, ag.A, g.L, ag.C, 0.7, 0.0)[0] == pytest.approx(expected - 0.3, rel=1e-6)
    default = design_gains(ag, PAPER_OFF, sigma, poles=poles, decay=1.0, zeta=0.7)
    assert default.gamma_u == pytest.approx(expected - 0.3, rel=1e-6)  # gamma_m defaults to 0


def test_reported_margins_and_observer_poles_are_the_papers_lmis_at_the_returned_gains():
    """The certificate printed by `swarm check`: the LMIs A^T H + H A - 2 C^T C < 0 and
    A P + P A^T - 2 B B^T < 0 evaluated at the returned H and P, and the observer's poles
    eig(A + L C), L = -H^-1 C^T, all in the left half-plane."""
    ag = Integrator.positions(3)
    A, B, C = ag.A, ag.B, ag.C
    g = design_gains(ag, PAPER_OFF, np.linalg.solve(PAPER_OFF, PAPER_OFL), decay=1.0)
    assert g.margins["A^T H + H A - 2 C^T C"] == pytest.approx(np.linalg.eigvalsh(A.T @ g.H + g.H @ A - 2 * C.T @ C).max(), rel=1e-9)
    assert g.margins["A P + P A^T - 2 B B^T"] == pytest.approx(np.linalg.eigvalsh(A @ g.P + g.P @ A.T - 2 * B @ B.T).max(), rel=1e-9)
    np.testing.assert_allclose(g.L, -np.linalg.solve(g.H, C.T))
    poles = np.array(g.details["observer_poles"])
    np.testing.assert_allclose(poles, np.sort(np.linalg.eigvals(A - np.linalg.solve(g.H, C.T) @ C).real), atol=1e-9)
    assert poles.max() < 0
