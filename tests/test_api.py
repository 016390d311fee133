"""The public API: load_scenario with overrides, fly, typed results, save; the CLI's --set."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm
import swarm.io
import swarm.results
from swarm.cli import main

ROOT = Path(__file__).resolve().parent.parent
SLIT_WIDTH = "world.corridor.wall[0].opening[0].width"


@pytest.fixture(scope="module")
def narrow():
    return swarm.fly(swarm.load_scenario("paper", overrides={SLIT_WIDTH: 10.0}))


@pytest.mark.slow
def test_readme_api_example_runs_as_written(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "runs" / "api-example" / "metrics.json").is_file()


@pytest.mark.slow
def test_paper_flies_with_zero_contacts():
    res = swarm.fly(swarm.load_scenario("paper"))
    assert res.success and res.contacts == () and res.wall_contacts == ()
    assert [p.name for p in res.passages] == ["flat-slit", "single-file-window", "tilted-slot"]
    assert all(p.passed and p.blocked == () and None not in p.crossing_times for p in res.passages)
    assert res.min_wall_clearance > 0.2 and res.max_tracking_error < 0.1
    assert res.metrics["success"] is True and res.log["pos"].shape[1:] == (7, 3)


@pytest.mark.slow
def test_narrow_slit_override_fails_with_the_slit_named(narrow):
    slit = narrow.passage("flat-slit")
    assert not narrow.success and not slit.passed and len(slit.blocked) > 0
    assert narrow.scenario.corridor.walls[0].openings[0].width == 10.0
    assert any(c.wall == "slit-wall" for c in narrow.wall_contacts)
    # each contact's time is the physics step of its first touch (0.1 ms in the record), within the run
    ts = np.array([c.t for c in narrow.wall_contacts])
    sc = narrow.scenario
    assert (
        (ts > sc.t_start - sc.takeoff_time).all()
        and (ts <= sc.t_start + sc.duration).all()
        and (ts != np.round(ts)).any()
    )
    assert "flat-slit" in narrow.summary() and "blocked for drones" in narrow.summary()
    with pytest.raises(KeyError, match="no opening 'nope'"):
        narrow.passage("nope")


@pytest.mark.slow
def test_summary_of_a_large_swarm_gives_each_opening_one_line(narrow):
    """1,000 drones: each opening's crossing times are their range and count, the blocked drones
    the first twelve and how many more, so the summary stays a screen long."""
    from dataclasses import replace

    ts = tuple([None] * 40 + [6.0 + i / 1000 for i in range(960)])
    big = replace(narrow.passages[0], crossing_times=ts, passed=False, blocked=tuple(range(40)))
    res = replace(narrow, metrics=replace(narrow.metrics, passages=(big,)))
    lines = res.summary().splitlines()
    assert f"{big.name} " in lines[2] and lines[2].endswith("NO      6.00 to 6.96 (960 of 1000 drones)")
    assert lines[3].endswith("blocked for drones [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11] and 28 more")
    assert max(map(len, lines)) < 120
    # a small swarm keeps every drone's time, "-" for the drones that did not cross here
    assert narrow.summary().splitlines()[2].count(",") == len(narrow.passages[0].crossing_times) - 1


def test_a_formation_squeezed_onto_itself_reports_every_drone_pair_once():
    """The paper's shape at 1.2 % of its size (7 cm between the nearest drones): swarm.fly refuses
    it; flown anyway, every pair of the 7 drones touches at the first physics step. Each pair is one contact, lower index first, at
    that step's time; the flight fails and its summary counts them."""
    sc = swarm.load_scenario("paper", overrides={"world.length_scale": 0.012, "duration": 0.2})
    with pytest.raises(swarm.ScenarioError, match=r"world\.length_scale: drones \d and \d start 0\.\d+ m apart"):
        swarm.fly(sc)  # the pre-flight check refuses drones that start inside each other
    from swarm.build import make_sim  # the loop itself, past the pre-flight check, records them
    from swarm.results import FlightResult
    from swarm.world.loop import simulate

    sim = make_sim(sc, visual=False)
    flight = simulate(sim)
    res = FlightResult(scenario=sc, metrics=flight.metrics, log=flight.log)
    pairs = [(c.drone, c.other_drone) for c in res.drone_contacts]
    assert sorted(pairs) == [(i, j) for i in range(7) for j in range(i + 1, 7)]
    ts = {c.t for c in res.drone_contacts}
    assert len(ts) == 1 and ts.pop() == pytest.approx(sc.t_start - sc.takeoff_time + sc.rates.physics_dt, abs=1e-9)
    assert res.metrics["drone_contacts"] == 21 and not res.wall_contacts and not res.success
    assert "contacts: 0 wall, 21 drone" in res.summary()


@pytest.mark.slow
def test_cli_set_gives_the_api_result(narrow, tmp_path, capsys):
    rc = main(["run", "--set", f"{SLIT_WIDTH}=10.0", "--out", str(tmp_path)])
    assert rc == 1
    out = capsys.readouterr().out
    assert "flat-slit" in out and "blocked for drones" in out and "FAILED" in out
    m = json.loads((tmp_path / "metrics.json").read_text())
    timing = {"wall_time_s", "real_time_factor"}
    api = json.loads(json.dumps({k: v for k, v in narrow.metrics.items() if k not in timing}))
    assert {k: v for k, v in m.items() if k not in timing} == api
    log = np.load(tmp_path / "log.npz")
    np.testing.assert_array_equal(log["pos"], narrow.log["pos"])


def test_overrides_are_validated_like_the_file():
    sc = swarm.load_scenario("paper", overrides={"dynamics.order": 3, "noise": 0.02, "seed": 7})
    assert sc.agent.m == 3 and sc.noise == 0.02 and sc.seed == 7
    with pytest.raises(swarm.ScenarioError, match=r"dynamics\.order: must be between 1 and 8"):
        swarm.load_scenario("paper", overrides={"dynamics.order": 0})
    with pytest.raises(swarm.ScenarioError, match=r"world\.corridor\.wall\[0\]\.opening\[0\]\.width: must be positive"):
        swarm.load_scenario("paper", overrides={SLIT_WIDTH: -1.0})
    with pytest.raises(swarm.ScenarioError, match=r"noise: expected a number"):
        swarm.load_scenario("paper", overrides={"noise": "loud"})
    # numpy values are taken as the numbers they are
    assert (
        swarm.load_scenario("paper", overrides={SLIT_WIDTH: np.float64(12.5)}).corridor.walls[0].openings[0].width
        == 12.5
    )


@pytest.mark.parametrize("key", ["dynamics.ordr", "world.corridor.wall[9].x", "gains.c3", "wall..x", "noise[0]"])
def test_unknown_override_key_is_named(key):
    with pytest.raises(swarm.ScenarioError) as exc:
        swarm.load_scenario("paper", overrides={key: 1})
    assert key in str(exc.value) and "\n" not in str(exc.value)


def test_cli_unknown_set_key_exits_2_with_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "run", "--set", "dynamics.ordr=3", "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "dynamics.ordr: unknown key" in r.stderr


def test_cli_set_without_equals_exits_2(capsys):
    assert main(["check", "--set", "noise"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err


def test_check_takes_set(capsys):
    assert main(["check", "--json", "--set", "dynamics.order=2"]) == 0
    assert json.loads(capsys.readouterr().out)["order"] == 2


def test_saved_scenario_loads_back_the_same(tmp_path):
    sc = swarm.load_scenario("paper", overrides={SLIT_WIDTH: 11.0})
    swarm.results.save_scenario(sc, tmp_path / "scenario.toml")
    back = swarm.load_scenario(tmp_path / "scenario.toml")
    assert back.name == "paper" and back.corridor == sc.corridor and back.drone == sc.drone
    np.testing.assert_array_equal(back.formation.omega_f, sc.formation.omega_f)
    t = np.linspace(sc.t_start, sc.t_start + sc.duration, 50)
    np.testing.assert_array_equal(back.schedule.desired(t, 2), sc.schedule.desired(t, 2))


def test_fly_refuses_bad_arguments(tmp_path):
    sc = swarm.load_scenario("paper")
    with pytest.raises(swarm.UsageError, match="seed"):
        swarm.fly(sc, seed=-1)
    with pytest.raises(swarm.UsageError, match="noise"):
        swarm.fly(sc, noise=float("nan"))
    with pytest.raises(TypeError, match="Scenario"):
        swarm.fly("paper")
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(swarm.UsageError, match="is a file"):
        swarm.io.output_dir(f / "sub")


def test_default_run_dir_stays_under_runs():
    from swarm.cli import default_run_dir

    assert default_run_dir("../../x") == Path("runs") / "x"
    assert default_run_dir("paper") == Path("runs") / "paper"
    assert default_run_dir("/etc") == Path("runs") / "etc"


@pytest.mark.slow
def test_example_script_runs(tmp_path):
    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "passage_traversal.py"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "flat-slit" in r.stdout and "passed" in r.stdout
    assert (tmp_path / "scenario.toml").is_file()


def test_npz_is_stored_when_small_compressed_when_large_and_reads_back_exactly(tmp_path, monkeypatch):
    """log.npz: what np.load reads, bit for bit; a large log deflated (a 1,000-drone log to 2/5),
    a small one stored (compressing swarm70's floats saves a fifth and costs 0.6 s of its 3 s)."""
    import zipfile

    rng = np.random.default_rng(0)
    arrays = {"pos": rng.normal(size=(50, 7, 3)), "t": np.arange(50) * 0.02, "empty": np.zeros((0, 3))}
    for limit, method in ((1e9, zipfile.ZIP_STORED), (0.0, zipfile.ZIP_DEFLATED)):
        monkeypatch.setattr(swarm.io, "COMPRESS_ABOVE", limit)
        path = tmp_path / f"{method}.npz"
        swarm.io.write_npz(path, **arrays)
        with zipfile.ZipFile(path) as zf:
            assert {i.compress_type for i in zf.infolist()} == {method}
        back = np.load(path)
        assert sorted(back.files) == sorted(arrays)
        for k, v in arrays.items():
            assert back[k].dtype == v.dtype and np.array_equal(back[k], v)
    with pytest.raises(ValueError):  # an object array is refused, and no file is left under the name
        swarm.io.write_npz(tmp_path / "bad.npz", x=np.array([{"a": 1}], dtype=object))
    assert not (tmp_path / "bad.npz").exists() and len(list(tmp_path.iterdir())) == 2
