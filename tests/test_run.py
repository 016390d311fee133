"""Passage traversal in physics, scenario validation, and the CLI's exit codes."""

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import swarm
from swarm import scenario
from swarm.cli import main
from swarm.build import make_sim
from swarm.world.loop import SwarmSim, simulate

ROOT = Path(__file__).resolve().parent.parent
PAPER = (ROOT / "assets" / "scenarios" / "paper.toml").read_text()
FLAT = "[[6, 0, -2], [0, 0, -2], [0, 6, -2], [0, -6, -2]]"
COLINEAR = "[[6, 0, -2], [3, 0, -2], [0, 0, -2], [-2, 0, -2]]"


def _scenario(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.slow
def test_paper_scenario_succeeds_with_zero_contacts(tmp_path):
    assert main(["run", "--out", str(tmp_path), "--quiet"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["success"] and m["wall_contacts"] == 0 and m["drone_contacts"] == 0
    assert [p["name"] for p in m["passages"]] == ["flat-slit", "single-file-window", "tilted-slot"]
    assert all(p["passed"] and None not in p["crossing_times_s"] for p in m["passages"])
    assert m["max_tracking_error_m"] < 0.3 and m["min_wall_clearance_m"] > 0
    log = np.load(tmp_path / "log.npz")
    assert log["pos"].shape[1:] == (7, 3) and log["plan_x"].shape[1:] == (7, 4, 3)


@pytest.mark.slow
def test_without_the_colinear_phase_the_window_blocks(tmp_path):
    text = PAPER.replace(f"shape = {COLINEAR}", f"shape = {FLAT}")
    assert text != PAPER
    rc = main(["run", _scenario(tmp_path, text), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 1
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert not m["success"]
    by = {p["name"]: p for p in m["passages"]}
    assert by["flat-slit"]["passed"] and not by["single-file-window"]["passed"]
    assert m["wall_contacts"] > 0
    hits = [c for c in m["contacts"] if c.get("wall") == "window-wall"]  # names the wall, its geom, the drone
    assert hits and all(c["geom"].startswith("wall:window-wall:") for c in hits)
    assert all(isinstance(c["drone"], int) for c in m["contacts"])


@pytest.mark.slow
def test_narrowed_slit_fails_and_is_named(tmp_path):
    text = PAPER.replace("width = 14.0", "width = 10.0")
    m_rc = main(["run", _scenario(tmp_path, text), "--out", str(tmp_path / "o"), "--quiet"])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m_rc == 1 and not {p["name"]: p for p in m["passages"]}["flat-slit"]["passed"]


def test_a_slit_too_low_for_anyone_blocks_all_and_records_each_drone_wall_pair_once():
    """A 10 cm slit, lower than a drone: the leaders in front (drone 0 first, 6 m ahead of the
    rest) hit the slit's wall and nobody crosses it. Each drone's first touch of that wall is one
    contact record, drone 0's included."""
    res = swarm.fly(swarm.load_scenario("paper", overrides={"world.corridor.wall[0].opening[0].height": 0.1,
                                                            "duration": 8.5}))
    slit = res.passage("flat-slit")
    assert not res.success and not slit.passed and slit.blocked == tuple(range(7))
    hits = [(c.drone, c.wall) for c in res.wall_contacts]
    assert len(hits) == len(set(hits)) >= 3 and {w for _, w in hits} == {"slit-wall"}
    assert hits[0] == (0, "slit-wall")  # the leader 6 m ahead touches first
    assert all(c.geom.startswith("wall:slit-wall:") for c in res.wall_contacts)


def test_a_finer_physics_step_flies_the_same_run():
    """rates.physics_dt = 1 ms (the trackers every 2 steps, the planner every 4): MuJoCo steps
    1 ms and the paper's first 2 s fly as at 2 ms (measured 0.8 mm max tracking error, 1.6 mm at
    2 ms; 1 cm is over six times that)."""
    sc = swarm.load_scenario("paper", overrides={"duration": 2.0, "rates.physics_dt": 0.001})
    sim = make_sim(sc, visual=False)
    assert sim.model.opt.timestep == 0.001
    res = simulate(sim)
    m = res.metrics
    assert m["max_tracking_error_m"] < 0.01 and m["wall_contacts"] == 0 and m["drone_contacts"] == 0


def test_contact_records_read_either_geom_order():
    """MuJoCo lists a contact's geoms by geom type, then id, so drone 0 may be either geom: each
    drone-drone pair is one record (lower index first) and each drone-wall pair one record,
    whichever side the drone is on; geoms of no drone and of no wall make none."""
    from types import SimpleNamespace
    geom_drone = np.array([-1, 0, 0, 1, 2, -1, -1])  # geoms 5 and 6: two pieces of wall "w"; 0: the floor
    names = ["floor", "d0a", "d0b", "d1", "d2", "wall:w:0", "wall:w:1"]
    contacts = [(3, 1), (1, 4), (5, 1), (2, 6), (0, 3), (4, 6), (6, 4), (1, 2), (4, 1)]
    sim = SimpleNamespace(
        data=SimpleNamespace(contact=SimpleNamespace(geom1=np.array([a for a, _ in contacts] + [9]),
                                                     geom2=np.array([b for _, b in contacts] + [9])),
                             ncon=len(contacts)),
        scene=SimpleNamespace(geom_drone=geom_drone, wall_of_geom={5: "w", 6: "w"}),
        model=SimpleNamespace(geom=lambda g: SimpleNamespace(name=names[g])),
        t=1.5, _contact_seen=set(), contacts=[], drone_contacts=[])
    SwarmSim._record_contacts(sim)
    assert sim.drone_contacts == [(1.5, 0, 1), (1.5, 0, 2)]  # (3, 1) has drone 0 second; (1, 2) is drone 0 alone
    assert sim.contacts == [(1.5, 0, "w", "wall:w:0"), (1.5, 2, "w", "wall:w:1")]  # (5, 1): drone 0 second


@pytest.mark.slow
def test_noise_1cm_still_succeeds(tmp_path):
    assert main(["run", "--noise", "0.01", "--out", str(tmp_path), "--quiet"]) == 0


@pytest.mark.slow
def test_second_drone_model_succeeds(tmp_path):
    q = ROOT / "tests" / "fixtures" / "quad550.xml"
    assert main(["run", "--drone", str(q), "--out", str(tmp_path), "--quiet"]) == 0


def test_same_seed_identical_logs():
    sc = scenario.load("paper")
    sc = replace(sc, duration=2.0, noise=0.01)
    a = simulate(make_sim(sc)).log
    b = simulate(make_sim(sc)).log
    for k in ("pos", "quat", "ref_pos", "plan_x", "ctrl"):
        np.testing.assert_array_equal(a[k], b[k])
    c = simulate(make_sim(replace(sc, seed=1))).log
    assert not np.array_equal(a["plan_x"], c["plan_x"])  # the seed drives the noise


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('seed = 0', 'seed = 0\ncolour = "red"'), r": colour: unknown key"),
    (lambda s: s.replace('order = 4 ', 'order = "four" '), r": dynamics.order: expected a whole number"),
    (lambda s: s.replace('leaders = [0, 1, 2, 3]', 'leaders = [0, 1, 2, 3]\nnominal2 = 1'), r": formation.nominal2: unknown key"),
    (lambda s: s.replace('nominal = [[6, 0, 0], ', 'nominal = [[6, 0], '), r": formation.nominal: expected an array|expected shape"),
    (lambda s: s.replace('t = 5.0', 't = 1.0'), r"maneuver.keyframe\[2\].t: times out of order"),
    (lambda s: s.replace('y = 0.5\n', 'y = 8.0\n'), r"opening\[0\].width: opening 'tilted-slot' reaches outside its wall"),
    (lambda s: s.replace('6 = [2, 3, 5] }\n', '6 = [4, 5] }\n').replace(', 6 = [1, -1, -1]', ''),
     r"formation.neighbors: .*follower 6"),
    (lambda s: s.replace('law = "follower1"', 'law = "pid"'), r"dynamics.law: unknown law 'pid'"),
])
def test_validation_errors_exit_2_with_file_key_reason(tmp_path, capsys, edit, match):
    text = edit(PAPER)
    assert text != PAPER
    path = _scenario(tmp_path, text)
    rc = main(["run", path, "--planner-only", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert path in err
    import re
    assert re.search(match, err), err
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_non_localizable_formation_is_refused(tmp_path, capsys):
    text = PAPER.replace("neighbors = { 4 = [0, 1, 2, 3], 5 = [0, 2, 3], 6 = [2, 3, 5] }",
                         "neighbors = { 4 = [0, 6], 5 = [0, 2, 3], 6 = [0, 4] }").replace(
        "weights = { 4 = [2, -2, -1, -1], 5 = [-2, 3, 1], 6 = [1, -1, -1] }", "")
    r = np.array([[6, 0, 0], [0, 0, 6], [0, 6, 0], [0, -6, 0], [-6, 0, 6], [-6, 6, 0], [-6, -6, 0]], float)
    del r
    rc = main(["check", _scenario(tmp_path, text)])
    err = capsys.readouterr().err
    assert rc == 2 and "formation.neighbors" in err


def test_check_json_keys(capsys):
    assert main(["check", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("omega_f", "omega_bar", "omega_hat", "localizable", "leaders", "gains"):
        assert k in d
    for k in ("beta", "L", "K", "c1", "c2"):
        assert k in d["gains"]
    np.testing.assert_allclose(d["omega_hat"], [[4, -4, -2, -2, 4, 0, 0], [4, 0, -7, -1, 0, 5, -1], [0, 0, 1, -1, 0, -1, 1]], atol=1e-12)


def test_planner_only_run_writes_metrics(tmp_path):
    assert main(["run", "--planner-only", "--out", str(tmp_path), "--quiet"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    for k in ("sim_time_s", "wall_time_s", "real_time_factor", "leader_error_final", "follower_error_final",
              "formation_error_final"):
        assert k in m
    assert m["leader_error_final"] < 1e-6
    assert (tmp_path / "trajectory.npz").is_file()


def test_unknown_scenario_and_scenarios_list(capsys):
    assert main(["check", "nope"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["scenarios"]) == 0
    assert "paper" in capsys.readouterr().out


def test_scene_xml_opens_in_mujoco(tmp_path):
    import mujoco
    out = tmp_path / "scene.xml"
    assert main(["scene", "--xml", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 28


@pytest.mark.slow
def test_70_drone_scenario_passes_its_window(tmp_path):
    assert main(["run", "swarm70", "--out", str(tmp_path), "--quiet"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["n_drones"] == 70 and m["wall_contacts"] == 0 and m["drone_contacts"] == 0
    assert m["passages"][0]["passed"]


@pytest.mark.slow
def test_the_nominal_shape_hits_the_flat_slit(tmp_path):
    # the first coplanar keyframe keeps the nominal 3-D shape instead; flown up to t = 5 s, before
    # the drop from 6 m into the colinear file, which would ask for more than free fall (refused)
    text = PAPER.replace(f"shape = {FLAT}", 'shape = "nominal"', 1).replace("duration = 27.0", "duration = 8.0")
    assert text != PAPER
    rc = main(["run", _scenario(tmp_path, text), "--out", str(tmp_path / "o"), "--quiet"])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    by = {p["name"]: p for p in m["passages"]}
    assert rc == 1 and not by["flat-slit"]["passed"]
    assert any(c.get("wall") == "slit-wall" for c in m["contacts"])


@pytest.mark.slow
def test_the_tilted_slot_needs_the_roll(tmp_path):
    text = PAPER.replace("rpy_deg = [30, 0, 0]", "rpy_deg = [0, 0, 0]")
    assert text != PAPER
    rc = main(["run", _scenario(tmp_path, text), "--out", str(tmp_path / "o"), "--quiet"])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    by = {p["name"]: p for p in m["passages"]}
    assert rc == 1 and by["single-file-window"]["passed"] and not by["tilted-slot"]["passed"]


def test_a_scenario_without_a_corridor_flies_in_open_space(monkeypatch):
    """[world.corridor] is optional: the drones fly over a floor and no passage is judged. The
    log holds every step when asked for one a physics step, and the progress bar reaches 100 %."""
    import tomllib
    import swarm.world.loop as loop
    data = tomllib.loads(PAPER)
    del data["world"]["corridor"]
    data["duration"] = 1.0
    sc = scenario.from_tables(data, ROOT / "assets" / "scenarios" / "paper.toml")
    assert sc.corridor is None
    shown = []
    monkeypatch.setattr(loop, "progress_bar", lambda frac, t0, label: shown.append((frac, t0, label)))
    before = time.perf_counter()
    res = simulate(make_sim(sc), log_dt=sc.rates.physics_dt, progress=True)
    elapsed = time.perf_counter() - before
    m = res.metrics
    assert m["sim_time_s"] == 1.0 and 0 < m["wall_time_s"] <= elapsed
    assert m["real_time_factor"] == pytest.approx(1.0 / m["wall_time_s"], rel=1e-12)
    assert m["success"] and m["passages"] == [] and m["min_wall_clearance_m"] is None and m["wall_contacts"] == 0
    assert res.log["t"].size == 500 and np.allclose(np.diff(res.log["t"]), 0.002)  # every 2 ms step of 1 s
    assert m["max_tracking_error_m"] < 0.05
    frac, t0, label = zip(*shown)  # the bar's share done, the clock its ETA counts from, its label
    assert len(frac) == 500 and frac[-1] == 1.0 and np.all(np.diff(frac) > 0)
    assert set(label) == {sc.name} and len(set(t0)) == 1 and before <= t0[0] <= time.perf_counter()


@pytest.mark.slow
def test_start_from_the_ground_with_takeoff(tmp_path):
    text = PAPER.replace('start = "hover"', 'start = "ground"\ntakeoff_time = 4.0')
    assert text != PAPER
    assert main(["run", _scenario(tmp_path, text), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    log = np.load(tmp_path / "o" / "log.npz")
    assert log["t"][0] < -3.0 - 3.9  # the clock started 4 s before the maneuver
    assert log["t"][-1] == pytest.approx(-3.0 + 27.0, abs=1e-9)  # and the takeoff did not shorten the maneuver
    before = log["t"] <= -3.0  # the ideal reference p* holds the maneuver's start until it begins
    np.testing.assert_allclose(log["ref_star"][before], np.broadcast_to(log["ref_star"][before][-1], log["ref_star"][before].shape))
    assert before.sum() > 100
    assert log["pos"][0, :, 2].max() < 0.2  # on the floor at first


def _script(*args: str, **kw):
    """``swarm ARGS`` through the console script's entry point, in a fresh interpreter."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", "from swarm.cli import entry; entry()", *args],
                          capture_output=True, text=True, timeout=120, **kw)


def test_the_console_script_keeps_each_exit_status_and_its_output():
    """entry() leaves through os._exit after main: the output is flushed and the status kept, from
    argparse's own exits too."""
    ok = _script("--version")
    assert ok.returncode == 0 and ok.stdout.startswith("swarm ")
    help_ = _script("scenarios", "--help")
    assert help_.returncode == 0 and "usage: swarm scenarios" in help_.stdout
    usage = _script("--bogus")
    assert usage.returncode == 2 and "error" in usage.stderr
    bad = _script("run", "nope")
    assert bad.returncode == 2 and bad.stderr.strip().endswith("or give a path to a .toml file")
    listing = _script("scenarios")
    assert listing.returncode == 0 and listing.stdout.count("\n") >= 4 and "swarm1000" in listing.stdout


def test_a_reader_that_leaves_the_pipe_gets_no_traceback():
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "from swarm.cli import entry; entry()", "scenarios"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # as `swarm scenarios | head -0` would
    err = p.stderr.read()
    assert p.wait(timeout=120) == 1 and "Traceback" not in err and err == ""


def test_ctrl_c_while_a_c_extension_initialises_is_an_interrupt_and_other_import_errors_are_not(monkeypatch, capsys):
    """A Ctrl-C during ``import mujoco`` reaches Python as MuJoCo's "ImportError: initialization
    failed" with the KeyboardInterrupt as its context: one line and 130, as any Ctrl-C. An import
    error of its own is a real fault and keeps its traceback."""
    import swarm.cli as cli

    def interrupted_import(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ImportError("initialization failed")  # its context: the KeyboardInterrupt

    def broken_import(args):
        raise ImportError("cannot import name 'x'")

    monkeypatch.setitem(cli._COMMANDS, "scenarios", interrupted_import)
    assert main(["scenarios"]) == 130
    assert capsys.readouterr().err == "swarm scenarios: interrupted\n"
    monkeypatch.setitem(cli._COMMANDS, "scenarios", broken_import)
    with pytest.raises(ImportError, match="cannot import name"):
        main(["scenarios"])
