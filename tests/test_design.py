"""swarm design (issue 12): from a corridor to a maneuver whose formation fits every opening.

Fast tests check the design's numbers (a closed-form shortest blend, the fitted shapes inside
their openings, separation, the written file); physics runs (``slow``) fly the designed
scenarios: the paper's corridor, the file round trip, random corridors and 70 drones.
"""

import copy
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm
from swarm.cli import main
from swarm.planning.design import GRAVITY, DroneLimits, _min_duration
from swarm.planning.maneuver import smoothstep
from swarm.planning.targets import desired_positions
from swarm.world.passages import clearance_in_opening

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "assets" / "scenarios"
PAPER_DESIGN = tomllib.loads((SCENARIOS / "paper_design.toml").read_text())
ONE_LINE = re.compile(r"^swarm design: error: [^\n]+\n$")
# metrics that depend on the machine's speed, not on the flight
TIMING = {"wall_time_s", "real_time_factor"}


@pytest.fixture(scope="module")
def paper():
    return swarm.design(swarm.load_scenario("paper_design"))


def _file(tmp_path, tables: dict, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(tables))
    return path


def _corridor(walls: list[dict], x_max: float = 200.0, width: float = 26.0, height: float = 22.0) -> dict:
    tables = copy.deepcopy(PAPER_DESIGN)
    tables["world"]["corridor"] = {"width": width, "height": height, "x_min": -20.0, "x_max": x_max,
                                   "ceiling": True, "wall": walls}
    return tables


def _wall(name: str, x: float, **opening) -> dict:
    return {"name": name, "x": x, "thickness": 0.3, "opening": [{"name": f"{name}-opening", **opening}]}


def _world(sc, t: np.ndarray) -> np.ndarray:
    """World positions (T, n, 3) of every agent's target."""
    return sc.length_scale * desired_positions(sc.formation, sc.schedule, t, 0)[0] + [0.0, 0.0, sc.altitude]


# ----------------------------------------------------------------------------- the numbers
def test_design_module_is_pure_numerics_and_imports_cvxpy_late():
    """planning.design loads neither MuJoCo nor the world or media layers, and cvxpy (about a second)
    only when it designs."""
    import subprocess
    import sys
    code = ("import sys, swarm.planning.design; "
            "bad = [m for m in sys.modules if m in ('mujoco', 'cvxpy') or m.startswith(('swarm.world', 'swarm.media'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_shortest_speed_change_matches_the_closed_form():
    """A pure speed change Delta v along x: the smoothstep's peak s' = 2.4609 (degree 9) over h must
    be the horizontal acceleration the envelope allows, min(g tan(tilt), sqrt(f_max^2 - g^2))."""
    lim = DroneLimits(radius=0.3, max_thrust_accel=3.0 * GRAVITY, max_tilt_deg=70.0)
    fmax, _, tan_tilt = lim.envelope()
    a_lim = min(GRAVITY * tan_tilt, np.sqrt(fmax ** 2 - GRAVITY ** 2))
    s = smoothstep(4)
    tau = np.linspace(0, 1, 129)
    deriv = (s.deriv(1)(tau), s.deriv(2)(tau))
    P = np.zeros((3, 3))
    h, why = _min_duration(P, P, 0.0, 6.0, lim.envelope(), deriv)
    np.testing.assert_allclose(h, 6.0 * 315 / 128 / a_lim, rtol=1e-6)  # s'(1/2) = 315/128 for degree 9
    assert why == "tilt"


def test_paper_design_fits_every_opening_with_a_1_and_Q_I(paper):
    """The leaders' shape carries the affine map: a = 1, Q = I at every keyframe; while an agent
    (follower or leader) is at a wall, its target lies inside the opening by radius + margin."""
    from swarm.world.drone import load_drone
    keys = paper.schedule.keyframes
    assert all(k.scale == 1.0 and np.array_equal(k.rotation, np.eye(3)) for k in keys)
    radius = load_drone(paper.drone).radius
    t = np.linspace(paper.t_start, paper.t_start + paper.duration, 6000)
    p = _world(paper, t)
    for w in paper.corridor.walls:
        near = np.abs(p[..., 0] - w.x) <= w.thickness / 2 + radius
        assert near.any(axis=0).all(), f"not every agent reaches {w.name}"
        clear = [clearance_in_opening(w, q, radius)[0] for q in p[near][:, 1:]]
        assert min(clear) >= 0.1 - 1e-6, (w.name, min(clear))
    fit = {f.opening: f for f in paper.designed.fits}
    assert fit["single-file-window"].extent == pytest.approx((0.0, 0.0), abs=1e-3)
    assert fit["flat-slit"].extent[1] == pytest.approx(0.0, abs=1e-3)
    assert fit["tilted-slot"].roll_deg == pytest.approx(30.0, abs=0.1)
    assert all(f.clearance == pytest.approx(0.6 - radius, abs=1e-3) for f in fit.values())  # on the centre line


def test_paper_design_keeps_the_agents_apart_and_stops(paper):
    t = np.linspace(paper.t_start, paper.t_start + paper.duration, 4000)
    p = _world(paper, t)
    i, j = np.triu_indices(p.shape[1], 1)
    assert np.linalg.norm(p[:, i] - p[:, j], axis=-1).min() >= paper.designed.min_distance - 1e-6
    end = paper.schedule.keyframes[-1]
    assert np.array_equal(end.velocity, np.zeros(3)) and paper.t_start + paper.duration > end.t
    assert paper.duration <= 27.0


def test_written_file_loads_to_the_same_tables(paper, tmp_path):
    text = swarm.designed_toml(paper)
    assert tomllib.loads(text) == paper.source
    assert text.count("[[maneuver.keyframe]]   # ") == len(paper.schedule.keyframes)
    assert "flat-slit" in text.splitlines()[5]  # the report heads the file
    out = tmp_path / "d.toml"
    out.write_text(text)
    again = swarm.load_scenario(out)
    assert again.design is None and again.duration == paper.duration
    for a, b in zip(again.schedule.keyframes, paper.schedule.keyframes):
        assert a.t == b.t and np.array_equal(a.shape, b.shape) and np.array_equal(a.velocity, b.velocity)


def test_design_is_deterministic(paper):
    again = swarm.design(swarm.load_scenario("paper_design"))
    assert again.source == paper.source


def test_scenario_keys_of_the_design(tmp_path):
    def refused(edit, match):
        tables = copy.deepcopy(PAPER_DESIGN)
        edit(tables)
        with pytest.raises(swarm.ScenarioError, match=match):
            swarm.load_scenario(_file(tmp_path, tables))
    refused(lambda t: t.update(duration=20.0), r"duration: computed by the design")
    refused(lambda t: t["maneuver"].pop("speed"), r"maneuver\.speed: missing")
    refused(lambda t: t["maneuver"].update(design="yes"), r"maneuver\.design: must be \"auto\"")
    refused(lambda t: t["maneuver"].update(keyframe=[{"t": 0.0}]), r"maneuver\.keyframe: give either")
    refused(lambda t: t["maneuver"].update(margin=-0.1), r"maneuver\.margin: must be >= 0")
    paper = tomllib.loads((SCENARIOS / "paper.toml").read_text())
    paper["maneuver"]["speed"] = 6.0
    with pytest.raises(swarm.ScenarioError, match=r"maneuver\.speed: applies only to design"):
        swarm.load_scenario(_file(tmp_path, paper))
    sc = swarm.load_scenario("paper_design")
    assert sc.design == swarm.scenario.ManeuverDesign(speed=6.0, margin=0.1) and sc.duration == 0.0
    with pytest.raises(swarm.ScenarioError, match="has its keyframes"):
        swarm.design(swarm.load_scenario("paper"))


# ----------------------------------------------------------------------------- refusals
REFUSALS = {
    "too small": (lambda: [_wall("pinhole-wall", 30.0, y=0.0, z=3.5, width=0.7, height=3.0)],
                  r"wall\[0\]\.opening\[0\]: opening 'pinhole-wall-opening' \(0\.7 m x 3 m\) is too small for one drone"),
    "too close": (lambda: [_wall("slit-wall", 30.0, y=0.0, z=1.5, width=14.0, height=1.2),
                           _wall("slot-wall", 33.0, y=0.0, z=6.0, width=1.2, height=8.0)],
                  r"wall\[1\]\.x: walls 'slit-wall' \(x = 30 m\) and 'slot-wall' \(x = 33 m\) are too close for "
                  r"the formation to reshape between them even at low speed .*no one shape fits both openings"),
    "outside the corridor": (lambda: [_wall("far-wall", 30.0, y=12.0, z=3.5, width=4.0, height=3.0)],
                             r"wall\[0\]\.opening\[0\]\.width: opening 'far-wall-opening' reaches outside its wall"),
    "no opening": (lambda: [{"name": "solid-wall", "x": 30.0, "thickness": 0.3}],
                   r"wall\[0\]: wall 'solid-wall' has no opening"),
    "at the start": (lambda: [_wall("near-wall", 6.5, y=0.0, z=1.5, width=14.0, height=1.2)],
                     r"wall\[0\]\.x: wall 'near-wall' at x = 6.5 m is too close to the formation's start"),
    "corridor too short": (lambda: [_wall("last-wall", 30.0, y=0.0, z=1.5, width=14.0, height=1.2)],
                           r"x_max: the corridor ends at x = 45 m, too soon after wall 'last-wall'"),
}


@pytest.mark.parametrize("case", REFUSALS)
def test_refusals_exit_2_with_one_line_naming_the_wall(case, tmp_path, capsys):
    walls, match = REFUSALS[case]
    path = _file(tmp_path, _corridor(walls(), x_max=45.0 if case == "corridor too short" else 200.0))
    assert main(["design", str(path)]) == 2
    err = capsys.readouterr().err
    assert ONE_LINE.match(err), err
    assert re.search(match, err), err


def test_walls_too_close_share_one_shape_when_one_fits(tmp_path):
    """Two slits 4 m apart at the same height: no room to reshape between them, but the flat shape
    fits both, so it is held through both walls."""
    walls = [_wall("a", 30.0, y=0.0, z=1.5, width=14.0, height=1.2), _wall("b", 34.0, y=0.5, z=1.6, width=14.0, height=1.5)]
    sc = swarm.design(swarm.load_scenario(_file(tmp_path, _corridor(walls))))
    a, b = sc.designed.fits
    assert a.shared_with == ("b",) and b.shared_with == ("a",) and a.hold == b.hold


# ----------------------------------------------------------------------------- physics
@pytest.mark.slow
def test_paper_corridor_designed_and_flown(paper):
    res = swarm.fly(paper)
    assert res.success and res.contacts == ()
    assert res.min_wall_clearance >= 0.29
    assert paper.duration <= 27.0  # the hand-made scenario's duration


@pytest.mark.slow
def test_designed_file_flies_to_the_same_metrics(tmp_path, capsys):
    out = tmp_path / "designed.toml"
    assert main(["design", "paper_design", "-o", str(out)]) == 0
    assert main(["run", "paper_design", "--out", str(tmp_path / "auto"), "--quiet"]) == 0
    assert main(["run", str(out), "--out", str(tmp_path / "file"), "--quiet"]) == 0
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("auto", "file"))
    assert {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}
    assert main(["plot", str(tmp_path / "auto")]) == 0  # the run stored the designed scenario
    assert (tmp_path / "auto" / "figures" / "trajectories.png").stat().st_size > 10_000


@st.composite
def corridors(draw):
    """2-4 walls, each with one opening of random size, rotation and place in its wall."""
    walls, x = [], draw(st.floats(20.0, 30.0))
    for k in range(draw(st.integers(2, 4))):
        w, h, ang = draw(st.floats(1.0, 16.0)), draw(st.floats(1.0, 10.0)), draw(st.floats(-60.0, 60.0))
        c, s = abs(np.cos(np.radians(ang))), abs(np.sin(np.radians(ang)))
        ey, ez = (w * c + h * s) / 2 + 0.01, (w * s + h * c) / 2 + 0.01
        y = -13.0 + ey + draw(st.floats(0.0, 1.0)) * (26.0 - 2 * ey)
        z = ez + draw(st.floats(0.0, 1.0)) * (22.0 - 2 * ez)
        walls.append(_wall(f"w{k}", round(x, 3), y=y, z=z, width=w, height=h, angle_deg=ang))
        x += draw(st.floats(12.0, 45.0))
    return _corridor(walls, x_max=x + 60.0)


# the one reason a corridor of such openings may have no maneuver: two walls so close that the
# formation cannot change between the shapes their openings need, and no one shape fits both
# (every opening of at least 1 m passes a drone of radius 0.30 m with the 0.1 m margin)
ALLOWED_REFUSAL = re.compile(r"walls '\w+' \(x = [\d.]+ m\) and '\w+' \(x = [\d.]+ m\) are too close for the "
                             r"formation to reshape between them even at low speed")


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(tables=corridors())
def test_random_corridors_fly_without_contact_or_are_refused_with_the_reason(tables, tmp_path_factory):
    path = _file(tmp_path_factory.mktemp("corridor"), tables)
    try:
        sc = swarm.design(swarm.load_scenario(path))
    except swarm.ScenarioError as exc:
        assert ALLOWED_REFUSAL.search(str(exc)), str(exc)
        return
    res = swarm.fly(sc)
    assert res.contacts == () and res.success, res.summary()


@pytest.mark.slow
def test_70_drones_fly_a_designed_corridor_with_two_openings():
    sc = swarm.design(swarm.load_scenario("swarm70_design"))
    assert len(sc.designed.fits) == 2
    res = swarm.fly(sc)
    assert res.success and res.contacts == ()


@pytest.mark.render
def test_render_designs_the_maneuver_first(tmp_path, monkeypatch):
    """`swarm render` on a scenario with design = "auto" draws the designed flight."""
    import os

    from swarm.media.gl import _probe
    if not (_probe("egl") or _probe("osmesa")):
        pytest.skip("no off-screen GL back-end on this machine")
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):  # the back-end's choice sets them here: put back after
        monkeypatch.setenv(var, os.environ.get(var, ""))
    out = tmp_path / "designed.gif"
    assert main(["render", "paper_design", "-o", str(out), "--width", "160", "--height", "90", "--fps", "4",
                 "--duration", "2"]) == 0
    import imageio.v3 as iio
    frames = iio.imread(out)
    assert frames.shape[0] == 8 and frames.std() > 5.0


# ----------------------------------------------------------------------------- speed bounds, cost, own file
def test_speeds_outside_their_bounds_name_the_speed(capsys):
    """A speed past the physical bound is refused by the loader; a speed so slow that the
    maneuver would outlast the scenario's bound on duration is refused by the design; both name
    maneuver.speed in one line, and the slow one is refused quickly (the cost does not grow with
    the maneuver's length)."""
    import time
    for speed, reason in ((1e300, r"must be at most 100 m/s"),
                          (1e-3, r"0.001 m/s makes a maneuver of .* over the 3600 s")):
        t0 = time.perf_counter()
        assert main(["design", "paper_design", "--set", f"maneuver.speed={speed}"]) == 2
        err = capsys.readouterr().err
        assert re.search(r"maneuver\.speed: " + reason, err) and err.count("\n") == 1, err
        assert time.perf_counter() - t0 < 20


def test_the_reports_sampling_does_not_grow_with_the_duration(monkeypatch):
    """The report samples each keyframe interval a fixed number of times: a maneuver 20 times
    longer (a 20 times slower cruise) asks for as many samples, and its crossing times scale."""
    from swarm.planning.design import report
    sizes = []
    real = report.np.linspace

    def counting(a, b, num=50, *args, **kw):
        sizes.append(int(num))
        return real(a, b, num, *args, **kw)
    monkeypatch.setattr(report.np, "linspace", counting)
    fast = swarm.design(swarm.load_scenario("paper_design", overrides={"maneuver.speed": 1.0}))
    n_fast, sizes[:] = sum(sizes), []
    slow = swarm.design(swarm.load_scenario("paper_design", overrides={"maneuver.speed": 0.05}))
    assert slow.duration > 15 * fast.duration
    assert sum(sizes) <= 2 * n_fast
    assert len(slow.designed.fits) == len(fast.designed.fits)


def test_design_refuses_to_write_over_its_own_file(tmp_path, capsys):
    src = tmp_path / "d.toml"
    src.write_text((Path(swarm.scenario.SCENARIO_DIR) / "paper_design.toml").read_text())
    before = src.read_text()
    for target in (str(src), str(tmp_path / "." / "d.toml")):
        assert main(["design", str(src), "-o", target]) == 2
        err = capsys.readouterr().err
        assert "is the design file itself" in err and err.count("\n") == 1, err
        assert src.read_text() == before
