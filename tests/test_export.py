"""The Crazyswarm2 export of the lab, read by a second reader written here, and flown back.

The second reader is numpy.loadtxt plus Horner's rule: it shares no code with swarm.fleet. The
lab is flown once for the module (``slow``) and exported once; the refusals use small stand-ins
for runs where a flight is not needed.
"""

import ast
import json
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import swarm
import swarm.fleet
from swarm import build
from swarm.errors import UsageError

NAMES = [f"cf{i}" for i in range(1, 8)]
HEADER = "duration," + ",".join(f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(8))
MAX_SPEED, MAX_ACCEL = 1.0, 2.0      # the lab's limits: m/s, m/s^2
ONE_LINE = re.compile(r"^[^\n]+$")

pytestmark = pytest.mark.slow


# ----------------------------------------------------------------------------- the second reader
def load_pieces(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Durations (P,) and coefficients (P, 4, 8), constant term first, by numpy.loadtxt."""
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[1] == 33
    return rows[:, 0], rows[:, 1:].reshape(-1, 4, 8)


def horner(c: np.ndarray, tau: np.ndarray, order: int = 0) -> np.ndarray:
    """Derivative ``order`` of sum_k c_k tau^k (c (..., 8) constant first) at tau, by Horner's rule."""
    for _ in range(order):
        c = c[..., 1:] * np.arange(1, c.shape[-1])
    out = np.zeros(np.broadcast_shapes(c.shape[:-1], np.shape(tau)))
    for k in range(c.shape[-1] - 1, -1, -1):
        out = out * tau + c[..., k]
    return out


def evaluate(durations: np.ndarray, coeffs: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """(T, 3): derivative ``order`` of x, y, z at times t (T,) s from the first piece's start."""
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    piece = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(durations) - 1)
    tau = t - starts[piece]
    return np.stack([horner(coeffs[piece, a], tau, order) for a in range(3)], axis=1)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def lab():
    return swarm.fly(swarm.load_scenario("lab"))


@pytest.fixture(scope="module")
def export(lab, tmp_path_factory):
    out = tmp_path_factory.mktemp("lab_export")
    return out, swarm.fleet.export_crazyswarm(lab, out)


@pytest.fixture(scope="module")
def pieces(export):
    out, _ = export
    return [load_pieces(out / f"{n}.csv") for n in NAMES]


# ----------------------------------------------------------------------------- the files
def test_the_export_writes_one_csv_per_drone_a_configuration_and_a_script(export):
    out, paths = export
    assert [p.name for p in paths] == [f"{n}.csv" for n in NAMES] + ["crazyflies.yaml", "fly.py"]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths)  # no temporary left
    for n in NAMES:
        lines = (out / f"{n}.csv").read_text().splitlines()
        assert lines[0] == HEADER
        assert all(len(line.split(",")) == 33 for line in lines[1:])


def test_each_trajectory_stays_within_a_centimetre_and_5_cm_per_s_of_its_reference(lab, pieces):
    sc, log = lab.scenario, lab.log
    t = log["t"] - sc.t_start
    for i, (dur, c) in enumerate(pieces):
        assert np.abs(np.linalg.norm(evaluate(dur, c, t) - log["ref_pos"][:, i], axis=1)).max() <= 0.01
        assert np.abs(np.linalg.norm(evaluate(dur, c, t, 1) - log["ref_vel"][:, i], axis=1)).max() <= 0.05
        assert dur.sum() == pytest.approx(sc.duration, abs=0.01)


def test_the_pieces_join_in_position_velocity_and_acceleration(pieces):
    for dur, c in pieces:
        for k in range(len(dur) - 1):
            for order, tol in ((0, 1e-6), (1, 1e-5), (2, 1e-4)):
                end = horner(c[k, :3], dur[k], order)
                start = horner(c[k + 1, :3], 0.0, order)
                np.testing.assert_allclose(start, end, atol=tol, rtol=0)


def test_every_drone_has_2_to_31_pieces(pieces):
    counts = [len(dur) for dur, _ in pieces]
    assert all(2 <= n <= 31 for n in counts), counts


def test_the_polynomials_keep_the_speed_and_acceleration_limits(pieces):
    for dur, c in pieces:
        t = np.arange(0.0, dur.sum(), 0.002)
        assert np.linalg.norm(evaluate(dur, c, t, 1), axis=1).max() <= MAX_SPEED
        assert np.linalg.norm(evaluate(dur, c, t, 2), axis=1).max() <= MAX_ACCEL


def test_each_trajectory_starts_at_its_drones_start_and_sits_below_it(lab, pieces, export):
    yaml = pytest.importorskip("yaml")
    start = build.start_positions(lab.scenario)
    first = np.array([evaluate(dur, c, np.zeros(1))[0] for dur, c in pieces])
    np.testing.assert_allclose(first, start, atol=1e-9)
    out, _ = export
    cfg = yaml.safe_load((out / "crazyflies.yaml").read_text())
    assert list(cfg["robots"]) == NAMES
    for i, n in enumerate(NAMES):
        robot = cfg["robots"][n]
        np.testing.assert_allclose(robot["initial_position"], [start[i, 0], start[i, 1], 0.0], atol=1e-4)
        assert robot["uri"] == f"radio://0/80/2M/E7E7E7E7{i + 1:02X}" and robot["type"] in cfg["robot_types"]


def test_fly_py_takes_off_goes_to_the_start_uploads_starts_together_and_lands(export):
    out, _ = export
    tree = ast.parse((out / "fly.py").read_text())
    main = next(f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "main")
    calls = [n for n in ast.walk(main) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)]
    calls.sort(key=lambda n: (n.lineno, n.col_offset))
    names = [n.func.attr for n in calls]
    steps = ["takeoff", "goTo", "uploadTrajectory", "startTrajectory", "land"]
    assert [s for s in names if s in steps] == steps
    start = calls[names.index("startTrajectory")]
    assert any(k.arg == "relative" and k.value.value is False for k in start.keywords)  # the arena's frame
    assert ast.literal_eval(next(a.value for a in tree.body if isinstance(a, ast.Assign)
                                 and a.targets[0].id == "NAMES")) == NAMES


def test_a_run_folder_exports_the_same_files_as_its_result(lab, export, tmp_path):
    out, paths = export
    lab.save(tmp_path / "run")
    again = swarm.fleet.export_crazyswarm(tmp_path / "run", tmp_path / "again")
    assert [p.read_text() for p in again] == [p.read_text() for p in paths]


def test_a_folder_holding_another_exports_drones_is_refused(lab, tmp_path):
    (tmp_path / "cf9.csv").write_text(HEADER + "\n")
    with pytest.raises(UsageError, match=r"holds cf9\.csv of another export.*empty folder") as exc:
        swarm.fleet.export_crazyswarm(lab, tmp_path)
    assert ONE_LINE.match(str(exc.value)) and sorted(p.name for p in tmp_path.iterdir()) == ["cf9.csv"]


# ----------------------------------------------------------------------------- the round trip
def test_the_exported_polynomials_fly_the_lab_again_with_the_same_verdicts(lab, export):
    """The loop's references from the files (swarm.fleet.PolynomialFeed) instead of the planner."""
    out, _ = export
    flight = swarm.fly(lab.scenario, references=out)  # swarm run lab --references OUT
    m = flight.metrics
    assert m.success and m.wall_contacts == 0 and m.drone_contacts == 0
    assert [(p.name, p.passed, p.through) for p in m.passages] == [(p.name, p.passed, p.through) for p in lab.passages]
    assert np.abs(flight.log["ref_pos"] - lab.log["ref_pos"]).max() <= 0.01
    assert m.min_wall_clearance_m >= 0.15


def test_the_feed_gives_the_polynomials_values_and_derivatives(lab, export, pieces):
    out, _ = export
    sc = lab.scenario
    feed = swarm.fleet.PolynomialFeed(sc, out)
    dt = sc.rates.physics_dt
    for k in (0, 1, 700, 3000):
        iv = feed.next() if k == 0 else None
        while iv is None or iv.t < sc.t_start + k * sc.rates.planner_dt - 1e-9:
            iv = feed.next()
        tau = iv.t - sc.t_start + np.arange(iv.refs.shape[0]) * dt
        for i, (dur, c) in enumerate(pieces):
            for order in range(4):
                np.testing.assert_allclose(iv.refs[:, order, i], evaluate(dur, c, tau, order), atol=1e-9)
            np.testing.assert_allclose(sc.length_scale * iv.x[i, 0] + [0, 0, sc.altitude], iv.refs[0, 0, i], atol=1e-9)
        assert iv.x.shape == (7, sc.agent.m, 3) and iv.after[3].shape == (3, 3)


# ----------------------------------------------------------------------------- refusals
def _stand_in(sc, t, pos, vel):
    return SimpleNamespace(scenario=sc, log={"t": t, "ref_pos": pos, "ref_vel": vel}, success=True)


def test_a_drone_needing_more_than_31_pieces_is_refused_by_name(lab, tmp_path):
    """Drone 3 hovers at its start with a 1 cm wiggle at 2 Hz for the whole 23 s (0.13 m/s and
    1.6 m/s^2 at most: within the limits, but 46 periods)."""
    t, pos, vel = lab.log["t"], lab.log["ref_pos"].copy(), lab.log["ref_vel"].copy()
    w = 2 * np.pi * 2.0
    pos[:, 3] = build.start_positions(lab.scenario)[3]
    vel[:, 3] = 0.0
    pos[:, 3, 1] += 0.01 * (1 - np.cos(w * (t - lab.scenario.t_start)))
    vel[:, 3, 1] = 0.01 * w * np.sin(w * (t - lab.scenario.t_start))
    with pytest.raises(UsageError, match=r"drone 3 \(cf4\) needs (\d+) polynomial pieces.*more than the 31") as exc:
        swarm.fleet.export_crazyswarm(_stand_in(lab.scenario, t, pos, vel), tmp_path / "out")
    assert ONE_LINE.match(str(exc.value)) and int(re.search(r"needs (\d+)", str(exc.value)).group(1)) > 31
    assert not (tmp_path / "out").exists()


def test_a_reference_beyond_the_lab_speed_is_refused_never_scaled(lab, tmp_path):
    """The lab's log played twice as fast: 1.8 m/s."""
    log = lab.log
    fast = _stand_in(lab.scenario, log["t"] / 2, log["ref_pos"], 2 * log["ref_vel"])
    with pytest.raises(UsageError, match=r"reaches a speed of 1\.\d+ m/s.*beyond the Crazyflie 2\.x lab's 1 m/s"
                                         r".*never scales") as exc:
        swarm.fleet.export_crazyswarm(fast, tmp_path / "out")
    assert ONE_LINE.match(str(exc.value)) and not (tmp_path / "out").exists()


def test_a_run_of_the_paper_f450s_is_refused_as_another_drone_class(tmp_path):
    paper = swarm.fly(swarm.load_scenario("paper", overrides={"duration": 1.0}))
    paper.save(tmp_path / "paper")
    for run in (paper, tmp_path / "paper"):
        with pytest.raises(UsageError, match=r"flown by quadrotor\.xml, a 468 g drone, not a Crazyflie 2\.x "
                                             r"\(25-40 g\).*never scales") as exc:
            swarm.fleet.export_crazyswarm(run, tmp_path / "out")
        assert ONE_LINE.match(str(exc.value))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("edit, match", [
    (lambda rows: rows[:2] + [rows[2] + ",0.0"] + rows[3:], r"cf2\.csv: row 3: 34 columns, expected 33"),
    (lambda rows: rows[:3] + [_cell(rows[3], 1, "abc")] + rows[4:], r"cf2\.csv: row 4: column x\^0: 'abc' is not a number"),
    (lambda rows: rows[:4] + [_cell(rows[4], 1, repr(float(rows[4].split(",")[1]) + 0.1))] + rows[5:],
     r"cf2\.csv: row 5: the piece starts 0\.1 m off in position"),
    (lambda rows: rows[:2] + ["-" + rows[2]] + rows[3:], r"cf2\.csv: row 3: duration -\S+ s: must be positive"),
    (lambda rows: ["time" + rows[0][8:]] + rows[1:], r"cf2\.csv: row 1: the header is not Crazyswarm2's"),
    (lambda rows: rows[:2], r"cf2\.csv: 1 pieces: an exported trajectory has 2 to 31"),
    (lambda rows: rows[:2] + [_cell(rows[2], 1, "nan")] + rows[3:], r"cf2\.csv: row 3: column x\^0: nan is not finite"),
    (lambda rows: rows[:5] + [_cell(rows[5], 9, "0.5")] + rows[6:], r"cf2\.csv: row 6: the piece starts 0\.5 m off"),
])
def test_a_corrupted_or_hand_edited_csv_is_refused_with_one_line(lab, export, tmp_path, edit, match):
    out, _ = export
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    rows = (bad / "cf2.csv").read_text().splitlines()
    (bad / "cf2.csv").write_text("\n".join(edit(rows)) + "\n")
    for read in (swarm.fleet.read_crazyswarm, lambda d: swarm.fleet.PolynomialFeed(lab.scenario, d)):
        with pytest.raises(UsageError, match=match) as exc:
            read(bad)
        assert ONE_LINE.match(str(exc.value)) and str(bad / "cf2.csv") in str(exc.value)


def test_trajectories_of_another_scenario_are_refused(export):
    out, _ = export
    with pytest.raises(UsageError, match=r"cf1 starts \d+\.\d+ m from drone 0's start in 'paper'"):
        swarm.fleet.PolynomialFeed(swarm.load_scenario("paper"), out)


def _cell(row: str, column: int, text: str) -> str:
    """``row`` with its cell ``column`` (0: the duration, 1: x^0, ...) replaced by ``text``."""
    cells = row.split(",")
    cells[column] = text
    return ",".join(cells)


@pytest.mark.slow
def test_the_command_line_round_trip_exports_flies_back_and_refuses_a_damaged_file(lab, tmp_path, capsys):
    """swarm run lab, swarm export crazyswarm, swarm run lab --references: the same verdicts; a
    hand-edited CSV given to --references is one line and exit 2, and no run folder is written."""
    from swarm.cli import main
    run, files, again = tmp_path / "run", tmp_path / "cf", tmp_path / "again"
    assert main(["run", "lab", "--quiet", "--out", str(run)]) == 0
    assert main(["export", "crazyswarm", str(run), "--out", str(files)]) == 0
    assert main(["run", "lab", "--quiet", "--references", str(files), "--out", str(again)]) == 0
    first, second = (json.loads((d / "metrics.json").read_text()) for d in (run, again))
    assert second["success"] and second["wall_contacts"] == second["drone_contacts"] == 0
    assert [(p["name"], p["passed"], p["through"]) for p in second["passages"]] == \
        [(p["name"], p["passed"], p["through"]) for p in first["passages"]]
    rows = (files / "cf3.csv").read_text().splitlines()
    (files / "cf3.csv").write_text("\n".join(rows[:2] + [rows[2] + ",1.0"] + rows[3:]) + "\n")
    capsys.readouterr()
    assert main(["run", "lab", "--quiet", "--references", str(files), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm run: error:") and "\n" not in err and "cf3.csv: row 3" in err
    assert not (tmp_path / "bad").exists()
