"""One test per README claim that no other test pins; each names its claim.

The README's claims point here (or to the test named beside them)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm
from swarm.planning.dynamics import GainError, Integrator, design_gains
from swarm.planning.formation import follower_matrix
from swarm.planning.lattice import lattice_formation
from swarm.planning.maneuver import Keyframe, Schedule
from swarm.planning.planner import Planner, PlannerConfig
from swarm.planning.targets import desired_positions
from conftest import PAPER_NB, PAPER_R

ROOT = Path(__file__).resolve().parent.parent


def _swarm(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_claim_lmi_solutions_are_reverified_and_refused_without_margin(paper_fm):
    """README (gains): each LMI is re-verified with numpy and must hold with a margin."""
    ag = Integrator.positions(3)
    g = design_gains(ag, paper_fm.omega_ff, paper_fm.sigma_matrix, decay=1.0, c2=1.0)
    assert all(v < -1e-9 for v in g.margins.values())
    worst = max(g.margins.values())  # demand a margin the solution does not have
    with pytest.raises(GainError, match="not certified") as exc:
        design_gains(ag, paper_fm.omega_ff, paper_fm.sigma_matrix, decay=1.0, c2=1.0, lmi_margin=-worst * 2)
    assert exc.value.key == "gains.decay"  # a scenario's error names the setting to lower


def test_claim_any_observable_output_with_observers_from_the_first_measurement(paper_fm):
    """README (controllers): output y = Cx with any observable C; observers start at eta = C^+ y."""
    m = 3
    c1 = np.zeros((2, m))
    c1[0, 0], c1[1, 0], c1[1, 1] = 1.0, 0.5, 1.0  # position, and position + velocity mixed
    ag = Integrator(m=m, C=np.kron(c1, np.eye(3)))
    fm = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
    g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.5, c2=20.0)
    sch = Schedule([Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4])], np.zeros(3), smoothness=m)
    rng = np.random.default_rng(1)
    x0 = np.hstack([PAPER_R, np.zeros((7, 6))]) + rng.normal(size=(7, 9))
    pl = Planner(fm, ag, g, sch, x0, PlannerConfig(law="follower1", dt=2e-3))
    eta0 = pl.eta[pl.inverse]  # original order
    np.testing.assert_allclose(eta0, (x0 @ ag.C.T) @ np.linalg.pinv(ag.C).T, atol=1e-12)
    t, x, _ = pl.simulate(12.0, log_every=500)[:3]
    err = np.linalg.norm(x[-1, :, 0] - desired_positions(fm, sch, t[-1:], 0)[0, 0], axis=-1)
    assert err.max() < 1e-3 and np.abs(x0[:, :3] - PAPER_R).max() > 0.5


@pytest.mark.parametrize("n, cond_max", [(70, 20.0), (700, 100.0)])
def test_claim_lattice_formations_are_well_conditioned(n, cond_max):
    """README (lattice): barycentric weights, Omega_ff = I - N with N nilpotent, cond 16 at n = 70 and
    86 at n = 700, sigma <= 1."""
    r, nb, leaders, w = lattice_formation(n)
    fm = follower_matrix(r, nb, leaders, weights=w)
    assert fm.localizable and fm.condition < cond_max
    off = fm.omega_ff / np.diag(fm.omega_ff)[:, None]  # rows scaled to a unit diagonal
    nil = np.eye(len(off)) - off
    assert np.allclose(np.linalg.matrix_power(nil, len(off)), 0, atol=1e-9)  # N is nilpotent
    assert np.abs(fm.sigma_matrix).max() <= 1.0 + 1e-9
    assert np.all(np.array([wi.sum() for wi in fm.weights.values()]) > 0)


def test_claim_track_command_flies_and_writes(tmp_path):
    """README (commands): swarm track flies one drone on a test reference and writes its metrics."""
    r = _swarm("track", "--trajectory", "hover", "--duration", "1.5", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["trajectory"] == "hover" and m["max_error_m"] < 0.01 and (tmp_path / "log.npz").is_file()


def test_claim_order_and_seed_options_reach_the_run(tmp_path):
    """README (commands): --order M and --seed N change what is flown (planner-only here)."""
    r = _swarm("run", "--planner-only", "--order", "2", "--seed", "5", "--set", "dynamics.initial_error=0.3",
               "--out", str(tmp_path), "--quiet")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["order"] == 2
    tr = np.load(tmp_path / "trajectory.npz")
    assert tr["states"].shape[2] == 2  # (T, n, m, 3) at m = 2
    r2 = _swarm("run", "--planner-only", "--order", "2", "--seed", "6", "--set", "dynamics.initial_error=0.3",
                "--out", str(tmp_path / "b"), "--quiet")
    assert r2.returncode == 0
    assert not np.array_equal(np.load(tmp_path / "b" / "trajectory.npz")["states"][0], tr["states"][0])


@pytest.mark.slow
def test_claim_swarm70_full_size_cannot_pass_its_window():
    """README (swarm70): the full-size formation cannot pass the 12 m x 9 m window; at half scale it can."""
    sc = swarm.load_scenario("swarm70")
    scales = [k.scale for k in sc.schedule.keyframes]
    assert min(scales) == 0.5
    full = {f"maneuver.keyframe[{i}].scale": 1.0 for i in range(len(scales)) if "scale" in sc.source["maneuver"]["keyframe"][i]}
    # the lattice reaches its window between t = 6.5 and 12.5 s: the flight ends after it
    res = swarm.fly(swarm.load_scenario("swarm70", overrides={**full, "duration": 13.0 - sc.t_start}))
    assert not res.success and not res.passages[0].passed and res.wall_contacts


def test_claim_swarm70_is_the_lattice_its_file_says():
    """assets/scenarios/swarm70.toml: 'generated by lattice_formation(70, spacing=3.0, seed=0)'. The
    file's numbers (6 significant digits) pin the construction: grid, jitter, tetrahedron, neighbours."""
    import swarm.scenario as scen
    sc = scen.load("swarm70")
    r, nb, leaders, w = lattice_formation(70, spacing=3.0, seed=0)
    np.testing.assert_allclose(r, sc.formation.nominal, rtol=1e-5, atol=1e-4)
    assert leaders == list(sc.formation.leaders)
    assert {i: list(v) for i, v in nb.items()} == {i: list(v) for i, v in sc.formation.neighbors.items()}
    for i, wi in w.items():  # the barycentric weights are the file's weights from the null space
        np.testing.assert_allclose(wi / np.linalg.norm(wi), sc.formation.weights[i], atol=1e-4)
    with pytest.raises(ValueError, match="at least 5"):
        lattice_formation(4)
    assert lattice_formation(5)[0].shape == (5, 3)
