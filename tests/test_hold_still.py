"""A formation that holds still is a valid scenario: the planner runs it, physics flies it.

With one keyframe and no initial error the leaders' inputs are zero over the run, so the
measured c2 (``c2 = "auto"``: a margin times n_l sigma sup||u_l||) is zero and the followers'
switching term vanishes. The implicit scheme's relay problem is then empty (Gam = c2 ... = 0),
which the planner used to refuse as "K B < 0, got diagonal entries up to 0".
"""

import numpy as np
import pytest

import swarm
from swarm.cli import main
from swarm.planning.lattice import lattice_formation
from swarm.scenario import to_toml


def _hover_tables(nominal, leaders, neighbors, weights=None, order=2, duration=2.0, altitude=3.0):
    formation = {"nominal": np.asarray(nominal, float).tolist(), "leaders": list(leaders),
                 "neighbors": {str(k): [int(j) for j in v] for k, v in neighbors.items()}}
    if weights is not None:
        formation["weights"] = {str(k): [float(x) for x in v] for k, v in weights.items()}
    return {"name": "hover", "duration": duration, "formation": formation, "dynamics": {"order": order},
            "maneuver": {"keyframe": [{"t": 0.0}]}, "world": {"altitude": altitude}}


def _write(tmp_path, tables, name="hover.toml"):
    path = tmp_path / name
    path.write_text(to_toml(tables))
    return path


FIVE = _hover_tables([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 4], [1, 1, 1]], [0, 1, 2, 3], {4: [0, 1, 2, 3]})


def test_five_agents_holding_still_plan_with_no_switching_term(tmp_path):
    sc = swarm.load_scenario(_write(tmp_path, FIVE))
    res = swarm.plan(sc)
    assert res.metrics.c2 == 0.0 and res.success
    assert res.follower_error_final < 1e-12 and np.abs(res.switching).max() == 0.0
    assert np.abs(res.states[-1, :, 0] - sc.formation.nominal).max() < 1e-12  # nobody moved


@pytest.mark.parametrize("switching", ["implicit", "explicit", "boundary"])
def test_every_switching_scheme_holds_the_same_still_formation(tmp_path, switching):
    """With c2 = 0 the three discretisations of c2 sgn(v) give the same run, bit for bit: the term
    they discretise is zero."""
    sc = swarm.load_scenario(_write(tmp_path, FIVE))
    ref = swarm.plan(sc, switching="explicit")
    got = swarm.plan(sc, switching=switching) if switching != "boundary" else swarm.plan(
        swarm.load_scenario(_write(tmp_path, {**FIVE, "gains": {"boundary_layer": 0.1}}, "b.toml")))
    np.testing.assert_array_equal(got.states, ref.states)


def test_the_command_line_plans_and_flies_a_still_formation(tmp_path, capsys):
    path = _write(tmp_path, FIVE)
    assert main(["run", str(path), "--planner-only", "--quiet", "--out", str(tmp_path / "plan")]) == 0
    assert main(["run", str(path), "--quiet", "--out", str(tmp_path / "fly")]) == 0
    res = swarm.fly(swarm.load_scenario(path))
    assert res.success and not res.contacts and res.max_tracking_error < 0.01


def test_a_still_formation_with_no_room_for_its_drones_is_one_line_and_exit_2(tmp_path, capsys):
    """Agents 0.2 m apart: an F450 (radius 0.3 m) cannot hold them; refused before flying."""
    tight = _hover_tables(np.array(FIVE["formation"]["nominal"]) * 0.05, [0, 1, 2, 3], {4: [0, 1, 2, 3]})
    path = _write(tmp_path, tight)
    assert main(["run", str(path), "--quiet", "--out", str(tmp_path / "fly")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm run: error:") and "\n" not in err
    assert "world.length_scale: drones" in err and "start 0.2" in err  # the pair and their gap
    assert not (tmp_path / "fly").exists()


@pytest.mark.slow
def test_four_hundred_agents_holding_still_plan_on_the_sparse_path(tmp_path):
    """The 400-agent file of the same shape (a lattice with four neighbours per follower): the
    stage-wise sparse path, whose implicit step has the same empty relay problem."""
    r, nb, leaders, w = lattice_formation(400, seed=3)
    tables = _hover_tables(r, leaders, nb, w, duration=0.5, altitude=30.0)
    tables["dynamics"]["law"] = "follower"  # as swarm70: c1 > 1 suffices (follower1's c1 grows with n)
    path = _write(tmp_path, tables)
    assert main(["run", str(path), "--planner-only", "--quiet", "--out", str(tmp_path / "plan")]) == 0
    res = swarm.plan(swarm.load_scenario(path))
    assert res.metrics.c2 == 0.0 and res.success and res.follower_error_final < 1e-9


def test_the_log_keeps_one_row_per_rates_log_dt(tmp_path):
    """rates.log_dt sets the rows of log.npz (and what swarm plot, render and view read); the
    metrics' crossing checks still run every physics step."""
    tables = {**FIVE, "rates": {"log_dt": 0.1}}
    res = swarm.fly(swarm.load_scenario(_write(tmp_path, tables)))
    t = res.log["t"]
    assert np.allclose(np.diff(t[:-1]), 0.1) and t[-1] == pytest.approx(2.0) and len(t) == 21
