"""Bad input anywhere: one line and exit status 2, never a traceback, never a nonsense run.

One test per group of the hostile-input campaign (issue 11), and a hypothesis campaign that
mutates paper.toml: every mutation loads, or is refused with the project's own one-line
``FILE: key: reason``, with no other exception and no warning.
"""

import copy
import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm
from swarm import scenario
from swarm.cli import main

ROOT = Path(__file__).resolve().parent.parent
PAPER_PATH = ROOT / "assets" / "scenarios" / "paper.toml"
PAPER = PAPER_PATH.read_text()
PAPER_TABLES = tomllib.loads(PAPER)
ONE_LINE = re.compile(r"^swarm( \w+)?: error: [^\n]+\n$")
# the project's message for a scenario file: FILE: key: reason, the key as the messages write it
FILE_KEY = re.compile(r"^\S+\.toml: \w+(?:\[\d+\])*(?:\.\w+(?:\[\d+\])*)*: \S")


def _cli(capsys, *argv) -> tuple[int, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.err


def _refused(capsys, *argv, match: str) -> str:
    rc, err = _cli(capsys, *argv)
    assert rc == 2, err
    assert ONE_LINE.match(err), repr(err)
    assert "Traceback" not in err and re.search(match, err), err
    return err


def _file(tmp_path, text, name="s.toml") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


# ----------------------------------------------------------------------------- tracebacks (six groups)
@pytest.mark.parametrize("edit, key", [
    (lambda s: s.replace("6 = [2, 3, 5] }", "6 = 3 }"), r"formation\.neighbors\.6: expected a non-empty list"),
    (lambda s: s.replace("leaders = [0, 1, 2, 3]", 'leaders = [0, 1, "two", 3]'), r"formation\.leaders: expected agent indices"),
    (lambda s: s[:s.index("[[world.corridor.wall]]")].replace("ceiling = true", "ceiling = true\nwall = [1, 2]")
     + s[s.index("[rates]"):], r"world\.corridor\.wall\[0\]: expected a table"),
    (lambda s: s.replace("[formation]\n", "formation = 3\n[formation2]\n"), r"formation: expected a table"),
    (lambda s: s.replace("[maneuver]\n", "[maneuver]\nkeyframe = 3\n").replace("[[maneuver.keyframe]]", "[[maneuver.keyframe2]]"),
     r"maneuver\.keyframe: expected a list"),
])
def test_entries_of_the_wrong_kind(tmp_path, capsys, edit, key):
    text = edit(PAPER)
    assert text != PAPER
    _refused(capsys, "check", _file(tmp_path, text), match=key)


@pytest.mark.parametrize("old, new, key", [
    ("duration = 27.0", "duration = inf", r"duration: must be a finite number"),
    ("t_start = -3.0", "t_start = nan", r"t_start: must be a finite number"),
    ("decay = 3.0 ", "decay = inf ", r"gains\.decay: must be a finite number"),
    ("altitude = 3.5 ", "altitude = nan ", r"world\.altitude: must be a finite number"),
    ("length_scale = 1.0", "length_scale = inf", r"world\.length_scale: must be a finite number"),
])
def test_non_finite_values(tmp_path, capsys, old, new, key):
    assert old in PAPER
    _refused(capsys, "run", "--planner-only", _file(tmp_path, PAPER.replace(old, new)), "--out", str(tmp_path / "o"),
             match=key)
    assert not (tmp_path / "o").exists()


def test_file_that_is_not_utf8(tmp_path, capsys):
    p = tmp_path / "latin1.toml"
    p.write_bytes(PAPER.replace('name = "paper"', 'name = "caf\xe9"').encode("latin-1"))
    _refused(capsys, "check", str(p), match=r"not a UTF-8 text file")


@pytest.mark.parametrize("argv, match", [
    (["run", "--order", "0"], r"--order: '0': must be a whole number between 1 and 8"),
    (["run", "--seed", "-1"], r"--seed: '-1': must be a whole number >= 0 \(below 2\*\*63\)"),
    (["render", "--duration", "-1"], r"--duration: '-1': must be a finite number > 0"),
    (["track", "--duration", "-1", "--out", "x"], r"--duration"),
    (["run", "--noise", "-1"], r"--noise: '-1': must be a number in \[0, 10000\] \(m\)"),
    (["run", "--noise", "nan"], r"--noise: 'nan'"),
    (["track", "--speed", "nan", "--out", "x"], r"--speed: 'nan'"),
    (["run", "--bogus"], r"unrecognized arguments: --bogus"),
    (["frobnicate"], r"invalid choice: 'frobnicate'"),
    (["check", "--order", "three"], r"'three' is not a whole number"),
])
def test_command_line_arguments(capsys, argv, match):
    _refused(capsys, *argv, match=match)


def test_seed_minus_one_in_the_file(tmp_path, capsys):
    _refused(capsys, "check", _file(tmp_path, PAPER.replace("seed = 0", "seed = -1")), match=r": seed: must be a whole number >= 0")


def test_output_paths(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    _refused(capsys, "run", "--planner-only", "--out", str(a_file), match=r"is a file, not a folder")
    _refused(capsys, "run", "--planner-only", "--out", str(a_file / "under"), match=r"is a file, not a folder")
    _refused(capsys, "run", "--planner-only", "--out", "", match=r"give a folder name")
    _refused(capsys, "scene", "--xml", str(tmp_path), match=r"is a folder")
    _refused(capsys, "scene", "--xml", str(a_file / "x.xml"), match=r"is a file, not a folder")
    _refused(capsys, "render", "-o", str(tmp_path), match=r"is a folder")
    _refused(capsys, "track", "--out", str(a_file), "--trajectory", "hover", match=r"is a file")
    assert a_file.read_text() == "x"


def test_plot_of_corrupt_run_files(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.npz").write_bytes(b"not a zip file")
    _refused(capsys, "plot", str(run), match=r"run files cannot be read")
    (run / "log.npz").unlink()
    np.savez(run / "trajectory.npz", t=np.zeros(3))  # a key is missing
    (run / "metrics.json").write_text("{ not json")
    _refused(capsys, "plot", str(run), match=r"run files cannot be read")
    _refused(capsys, "plot", str(tmp_path / "nowhere"), match=r"no log\.npz or trajectory\.npz")


def test_render_with_a_bad_drone_names_the_drone(tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    err = _refused(capsys, "render", "--drone", str(bad), "-o", str(tmp_path / "v.gif"), "--duration", "1",
                   match=re.escape(str(bad)))
    assert "cannot compile" in err
    assert not (tmp_path / "v.gif").exists()


# ----------------------------------------------------------------------------- nonsense that used to run
@pytest.mark.parametrize("overrides, key", [
    ({"world.altitude": -1.0}, r"below the floor"),
    ({"world.length_scale": 10.0}, r"(below the floor|past the corridor's end|beyond the .* side wall|above the ceiling)"),
    ({"maneuver.keyframe[1].shape": [[0, 0, -2]] * 4}, r"maneuver\.keyframe\[\d\]: agents \d and \d meet"),
    ({"maneuver.keyframe[0].t": -2.0}, r"maneuver\.keyframe\[0\]\.t: the first keyframe .* must not come after"),
    ({"maneuver.keyframe[0].t": -400.0}, r"corridor"),
    ({"world.start": "ground"}, r"world\.takeoff_time: must be positive"),
    ({"world.corridor.wall[0].x": -1.5}, r"world\.corridor\.wall\[0\]\.x: wall 'slit-wall' .* stands where drone"),
    ({"world.corridor.wall[1].x": 22.6}, r"world\.corridor\.wall\[1\]\.x: .* overlaps wall 'slit-wall'"),
    ({"maneuver.keyframe[3].t": 5.3}, r"maneuver\.keyframe\[\d\]: agent \d's reference asks for .* (g of thrust|tilt)"),
])
def test_impossible_scenarios_are_refused_before_flying(overrides, key):
    with pytest.raises(swarm.ScenarioError, match=key) as exc:
        sc = swarm.load_scenario("paper", overrides=overrides)
        swarm.api.check_flight(sc)
    assert "\n" not in str(exc.value) and str(exc.value).startswith(str(PAPER_PATH))


def test_scenario_name_never_writes_outside_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _file(tmp_path, PAPER.replace('name = "paper"', 'name = "../../escape"'))
    assert main(["run", path, "--planner-only", "--quiet"]) == 0
    assert (tmp_path / "runs" / "escape" / "metrics.json").is_file()
    assert not (tmp_path.parent.parent / "escape").exists()


def test_zero_frame_video_is_an_error_not_an_empty_file(tmp_path, capsys):
    out = tmp_path / "v.gif"
    _refused(capsys, "render", "-o", str(out), "--duration", "0.01", "--fps", "1", match=r"gives no frame")
    assert not out.exists()


# ----------------------------------------------------------------------------- verdicts
TWO_HOLES = """
name = "two-holes"
t_start = 0.0
duration = 12.0
[formation]
nominal = [[6, 0, 0], [0, 0, 6], [0, 6, 0], [0, -6, 0], [-6, 0, 6], [-6, 6, 0], [-6, -6, 0]]
leaders = [0, 1, 2, 3]
neighbors = { 4 = [0, 1, 2, 3], 5 = [0, 2, 3], 6 = [2, 3, 5] }
[dynamics]
order = 4
[gains]
decay = 3.0
[maneuver]
[[maneuver.keyframe]]
t = 0.0
velocity = [0, 0, 0]
[[maneuver.keyframe]]
t = 4.0
velocity = [4, 0, 0]
[[maneuver.keyframe]]
t = 7.0
[[maneuver.keyframe]]
t = 11.0
velocity = [0, 0, 0]
[world]
altitude = 3.5
[world.corridor]
width = 20.0
height = 11.5
x_min = -15.0
x_max = 60.0
[[world.corridor.wall]]
name = "two-hole-wall"
x = 18.0
[[world.corridor.wall.opening]]   # the lower five drones
name = "low-slit"
z = 3.5
width = 15.0
height = 1.6
[[world.corridor.wall.opening]]   # the two upper drones (agents 1 and 4, at y = 0, z = 9.5)
name = "high-window"
y = HIGH_Y
z = 9.5
width = 1.6
height = 1.6
"""


@pytest.mark.slow
def test_a_wall_with_two_openings_is_passed_through_either(tmp_path, capsys):
    path = _file(tmp_path, TWO_HOLES.replace("HIGH_Y", "0.0"))
    rc = main(["run", path, "--out", str(tmp_path / "o"), "--quiet"])
    res = swarm.fly(swarm.load_scenario(path))
    assert rc == 0 and res.success and res.contacts == ()
    low, high = res.passage("low-slit"), res.passage("high-window")
    assert low.passed and high.passed and low.blocked == () == high.blocked
    assert set(high.through) == {1, 4} and set(low.through) == {0, 2, 3, 5, 6}
    assert all(t is not None for t in low.crossing_times[:1]) and high.crossing_times[0] is None


@pytest.mark.slow
def test_a_drone_outside_both_openings_is_named(tmp_path):
    res = swarm.fly(swarm.load_scenario(_file(tmp_path, TWO_HOLES.replace("HIGH_Y", "4.0"))))
    assert not res.success
    assert set(res.passage("high-window").blocked) == {1, 4} and not res.passage("low-slit").passed
    assert res.passage("high-window").through == ()


def test_plot_draws_the_scenario_stored_with_the_run(tmp_path, capsys):
    """A user's file named like a built-in one: plot reads the run's own copy, not the name."""
    from swarm.media.plots import _run_scenario
    custom = PAPER.replace("x = 22.5", "x = 30.5").replace("x = 82.5", "x = 90.5")
    path = _file(tmp_path, custom, "my_paper.toml")
    out = tmp_path / "run"
    assert main(["run", path, "--planner-only", "--order", "3", "--seed", "4", "--out", str(out), "--quiet"]) == 0
    stored = _run_scenario(out)
    assert stored.name == "paper" and [w.x for w in stored.corridor.walls] == [30.5, 49.5, 90.5]
    assert stored.agent.m == 3 and stored.seed == 4  # as flown, not as written
    assert main(["plot", str(out)]) == 0
    assert (out / "figures" / "trajectories.png").stat().st_size > 10_000


# ----------------------------------------------------------------------------- messages
def test_argparse_errors_are_one_line():
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", "--order"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "usage:" not in r.stderr, r.stderr


@pytest.mark.parametrize("setting, key", [
    ("gains.decay=400", r"paper\.toml: gains\.decay: LMI .* infeasible"),
    ("dynamics.C=[[0,0,0,1,0,0,0,0,0,0,0,0],[0,0,0,0,1,0,0,0,0,0,0,0],[0,0,0,0,0,1,0,0,0,0,0,0]]",
     r"paper\.toml: dynamics\.C: \(A, C\) is not observable"),
])
def test_gain_and_lmi_errors_name_file_and_key(capsys, setting, key):
    _refused(capsys, "check", "--set", setting, match=key)


def test_library_warnings_never_reach_the_terminal(monkeypatch, capsys):
    """A numerical warning inside a command (overflow, invalid value) is bad input: one line, exit 2;
    any other library warning is dropped."""
    import swarm.cli as cli

    def overflow(args):
        np.exp(np.array([1e5]))  # numpy: RuntimeWarning overflow
        return 0

    def chatty(args):
        warnings.warn("Solution may be inaccurate.", UserWarning)  # what cvxpy says
        return 0

    monkeypatch.setitem(cli._COMMANDS, "scenarios", overflow)
    _refused(capsys, "scenarios", match=r"numerical failure \(overflow encountered in exp\)")
    monkeypatch.setitem(cli._COMMANDS, "scenarios", chatty)
    rc, err = _cli(capsys, "scenarios")
    assert rc == 0 and err == ""


def test_mujoco_parse_error_is_whole(tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body")
    err = _refused(capsys, "run", "--drone", str(bad), "--out", str(tmp_path / "o"), match=r"cannot compile")
    assert "XML_ERROR" in err or "Line number" in err  # MuJoCo's reason, not just "error 6:"


# ----------------------------------------------------------------------------- hypothesis campaign
def _paths(node, prefix=""):
    """Every key path of the TOML tree, as the messages write it."""
    if isinstance(node, dict):
        for k, v in node.items():
            p = f"{prefix}.{k}" if prefix else k
            yield p, v
            yield from _paths(v, p)
    elif isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
        for i, v in enumerate(node):
            yield from _paths(v, f"{prefix}[{i}]")


PATHS = [p for p, _ in _paths(PAPER_TABLES)]
WEIRD = st.one_of(st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")), st.just(-1), st.just(0),
                  st.just(-1e300), st.just(1e300), st.just(True), st.just("text"), st.just([]), st.just([1, "a"]),
                  st.just({}), st.just({"x": 1}), st.just([[1, 2], [3]]), st.integers(-10 ** 20, 10 ** 20),
                  st.floats(allow_nan=True, allow_infinity=True))


def _locate(tables, path):
    steps = []
    for part in path.split("."):
        m = re.match(r"(\w+)((?:\[\d+\])*)$", part)
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\d+", m.group(2))]
    node = tables
    for s in steps[:-1]:
        node = node[s]
    return node, steps[-1]


@st.composite
def mutations(draw):
    tables = copy.deepcopy(PAPER_TABLES)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        try:
            parent, key = _locate(tables, path)
            parent[key]
        except (KeyError, IndexError, TypeError):
            continue  # removed by an earlier mutation
        kind = draw(st.sampled_from(["value", "negate", "remove", "extra", "swap"]))
        if kind == "value":
            parent[key] = draw(WEIRD)
        elif kind == "negate" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = -parent[key]
        elif kind == "remove":
            del parent[key]
        elif kind == "extra" and isinstance(parent, dict):
            parent[f"{key}_extra"] = 1
        elif kind == "swap":
            other = draw(st.sampled_from(PATHS))
            try:
                op, ok = _locate(tables, other)
                parent[key] = copy.deepcopy(op[ok])
            except (KeyError, IndexError, TypeError):
                pass
    try:
        text = tomli_w.dumps(tables)
    except (TypeError, ValueError):  # e.g. a NaN inside an array that tomli_w won't write
        text = PAPER
    if draw(st.booleans()) and draw(st.integers(0, 9)) == 0:  # truncation
        text = text[: draw(st.integers(0, len(text)))]
    return text


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(text=mutations())
def test_mutated_paper_loads_or_is_refused_on_one_line(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("mut") / "m.toml"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            sc = scenario.load(path)
        except scenario.ScenarioError as exc:
            msg = str(exc)
            assert "\n" not in msg and msg.startswith(str(path)), msg
            assert FILE_KEY.match(msg) or "not valid TOML" in msg, msg
            return
    assert math.isfinite(sc.duration) and sc.duration > 0 and sc.formation.localizable


# ----------------------------------------------------------------------------- physical ranges and sizes
@pytest.mark.parametrize("setting, key, reason", [
    ("disturbance.motor.tau=1e20", "disturbance.motor.tau", r"at most 1 s"),
    ("disturbance.motor.tau=1e12", "disturbance.motor.tau", r"at most 1 s"),
    ("disturbance.comm.delay=1e6", "disturbance.comm.delay", r"at most 1 s"),
    ("disturbance.comm.delay=1e300", "disturbance.comm.delay", r"at most 1 s"),
    ("disturbance.wind.speed=1e6", "disturbance.wind.speed", r"at most 100 m/s"),
    ("disturbance.wind.velocity=[1e6,0,0]", "disturbance.wind.velocity", r"(must have a )?norm <= 100 m/s"),
    ("disturbance.wind.drag=[1e300,0,0]", "disturbance.wind.drag", r"at most 10 on every axis"),
    ("disturbance.wind.linear_drag=[0,0,50]", "disturbance.wind.linear_drag", r"at most 10 on every axis"),
    ("disturbance.wind.sigma=[0,0,1e4]", "disturbance.wind.sigma", r"at most 50 m/s on every axis"),
    ("disturbance.wind.airspeed=1e9", "disturbance.wind.airspeed", r"at most 100 m/s"),
    ("disturbance.motor_fault=[{drone=0,rotor=0,fraction=0.5,t=1e6}]", "disturbance.motor_fault[0].t",
     r"within the flight, -3 .. 24 s"),
    ("disturbance.motor_fault=[{drone=0,rotor=0,fraction=0.5,t=-5}]", "disturbance.motor_fault[0].t",
     r"within the flight"),
    ("duration=1e9", "duration", r"at most 3600 s"),
    ("t_start=1e300", "t_start", r"within \[-1e\+06, 1e\+06\]"),
    ("maneuver.smoothness=100", "maneuver.smoothness", r"between order 4 and 12"),
    ("noise=1e300", "noise", r"must be a number in \[0, 10000\] \(m\)"),
    ("gains.c1=1e300", "gains.c1", r"at most 1e\+06"),
    ("gains.decay=1e9", "gains.decay", r"at most 1e\+06 1/s"),
    ("maneuver.keyframe[1].velocity=[1e9,0,0]", "maneuver.keyframe[1].velocity", r"1e\+09 m/s in the world"),
    ("world.altitude=1e300", "world.altitude", r"within \[-10000, 10000\] m"),
    ("maneuver.start_translation=[1e300,0,0]", "maneuver.start_translation", r"entries must be within"),
])
def test_values_past_their_physical_bound_are_refused_naming_the_key(capsys, setting, key, reason):
    err = _refused(capsys, "run", "paper", "--set", setting, match=re.escape(key) + ": (must be )?" + reason)
    assert "Traceback" not in err


def test_counts_a_file_sets_are_bounded(tmp_path, capsys):
    """Sizes a file sets (physics steps, planner steps of a delay, agents, keyframes) past their bound,
    and a run shorter than one planner step (nothing to fly or log), in physics and planner-only."""
    _refused(capsys, "run", "paper", "--set", "rates.physics_dt=1e-5", "--set", "duration=3600",
             match=r"rates\.physics_dt: 3\.6e\+08 physics steps for the run: at most 5e\+06")
    for only in ((), ("--planner-only",)):
        _refused(capsys, "run", "paper", *only, "--set", "duration=0.0004",
                 match=r"duration: 0\.0004 s is shorter than one planner step \(rates\.planner_dt = 0\.004 s\)")
    _refused(capsys, "run", "paper", "--set", "rates.physics_dt=0.0005", "--set", "rates.planner_dt=0.0005",
             "--set", "rates.tracker_dt=0.0005", "--set", "disturbance.comm.delay=0.6",
             match=r"disturbance\.comm\.delay: must be at most 1000 planner steps")
    tables = copy.deepcopy(PAPER_TABLES)
    tables["maneuver"]["keyframe"] = [{"t": float(i)} for i in range(1001)]
    _refused(capsys, "run", _file(tmp_path, tomli_w.dumps(tables)),
             match=r"maneuver\.keyframe: 1001 tables: at most 1000")
    tables = copy.deepcopy(PAPER_TABLES)
    tables["formation"]["nominal"] = [[float(i), 0.0, 0.0] for i in range(1001)]
    _refused(capsys, "run", _file(tmp_path, tomli_w.dumps(tables)),
             match=r"formation\.nominal: 1001 agents: at most 1000")
