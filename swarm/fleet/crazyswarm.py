"""Crazyswarm2 files: a run's references as ``uav_trajectory`` CSVs, ``crazyflies.yaml``, ``fly.py``.

The CSV format (Crazyswarm2's ``crazyflie_py.uav_trajectory``, the firmware's piecewise
polynomials): a header line, then one row per piece, 33 columns
``duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7``; coefficients constant term first, in the
piece's own time from 0; metres, seconds, radians. The firmware's 4 KB trajectory memory holds 31
pieces. The positions are in the arena's frame, which is the scenario's world frame (``ref_pos``
of its ``log.npz``); yaw stays 0 (the references fly at zero yaw).

:func:`export_crazyswarm` refuses what a lab cannot fly as it is (another drone class, a reference
beyond the class's speed or acceleration, a failed run, more than 31 pieces): it never scales a
trajectory. :func:`read_crazyswarm` reads the CSVs back and refuses a corrupted or hand-edited one
with one line naming the file, the row and the reason.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io import atomic_path
from ..scenario import Scenario
from .lab import CRAZYFLIE, DroneClass
from .polynomials import DEGREE, MAX_PIECES, FitTolerance, Trajectory, fit_reference
from .templates import crazyflies_yaml, fly_script

__all__ = ["export_crazyswarm", "read_crazyswarm", "read_trajectory_csv", "HEADER", "drone_names"]

AXES = ("x", "y", "z", "yaw")
HEADER = "duration," + ",".join(f"{a}^{k}" for a in AXES for k in range(DEGREE + 1))
COLUMNS = HEADER.split(",")
JOIN_TOL = (1e-6, 1e-5, 1e-4)  # m, m/s, m/s^2: how far pieces may part at a joint (rounding, not edits)
FIT = FitTolerance()  # half the export's bounds of 1 cm and 5 cm/s, at the log's samples
LIMIT_TOL = 1e-3  # relative: a limit counts as kept within this


def drone_names(n: int) -> list[str]:
    """Crazyswarm2's names of the drones, agent i as ``cf{i+1}``."""
    return [f"cf{i + 1}" for i in range(n)]


@dataclass(frozen=True)
class _Run:
    """What the export reads of a run: its scenario, the log's times (T,) s and the drones'
    references ``ref_pos``, ``ref_vel`` (T, N, 3), whether it passed, and a label for messages."""

    scenario: Scenario
    t: np.ndarray
    ref_pos: np.ndarray
    ref_vel: np.ndarray
    success: bool
    label: str


def _load_run(run) -> _Run:
    """A FlightResult (``scenario``, ``log``, ``success``) or a run folder (``swarm run --out``)."""
    if hasattr(run, "log") and hasattr(run, "scenario"):
        log = run.log
        return _Run(
            run.scenario,
            np.asarray(log["t"]),
            np.asarray(log["ref_pos"]),
            np.asarray(log["ref_vel"]),
            bool(run.success),
            f"run of {run.scenario.name!r}",
        )
    from ..scenario import load as load_scenario

    folder = Path(run)
    for name in ("log.npz", "metrics.json", "scenario.toml"):
        if not (folder / name).is_file():
            raise UsageError(
                f"{folder}: no {name}: not a run folder (swarm run --out DIR writes log.npz, "
                "metrics.json and scenario.toml)"
            )
    with np.load(folder / "log.npz") as log:
        missing = [k for k in ("t", "ref_pos", "ref_vel") if k not in log]
        if missing:
            raise UsageError(f"{folder / 'log.npz'}: has no {', '.join(missing)}: not a flight's log")
        t, pos, vel = log["t"], log["ref_pos"], log["ref_vel"]
    success = bool(json.loads((folder / "metrics.json").read_text()).get("success", False))
    return _Run(load_scenario(folder / "scenario.toml"), t, pos, vel, success, str(folder))


def _start_and_samples(run: _Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (T,) from the start t_start, positions and velocities (T, N, 3) with the start point
    (the planner's first reference, at rest) first."""
    from ..planning.targets import desired_positions

    sc = run.scenario
    start = sc.length_scale * desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), 0)[0, 0] + [
        0.0,
        0.0,
        sc.altitude,
    ]
    keep = run.t > sc.t_start + 1e-9
    t = np.concatenate([[sc.t_start], run.t[keep]]) - sc.t_start
    pos = np.concatenate([start[None], run.ref_pos[keep]])
    vel = np.concatenate([np.zeros((1,) + start.shape), run.ref_vel[keep]])
    return t, pos, vel


def _check_class(run: _Run, fleet: DroneClass) -> None:
    """Refuse a run of another drone class, a failed run, or references beyond the class's limits."""
    from ..world.drone import load_drone  # MuJoCo: the drone's mass from its model

    sc = run.scenario
    drone = load_drone(sc.drone)
    lo, hi = fleet.mass
    if not lo <= drone.mass <= hi:
        raise UsageError(
            f"{run.label}: flown by {Path(sc.drone).name}, a {drone.mass * 1e3:.0f} g drone, not a "
            f"{fleet.name} ({lo * 1e3:.0f}-{hi * 1e3:.0f} g): the export writes trajectories only for "
            "the drone class they were flown with and never scales them"
        )
    if not run.success:
        raise UsageError(f"{run.label}: the run failed (swarm run reports why): export a run that passed")
    t, _, vel = _start_and_samples(run)
    speed = np.linalg.norm(vel, axis=-1)
    acc = np.linalg.norm(np.gradient(vel, t, axis=0), axis=-1)
    for what, value, limit, unit in (
        ("speed", speed, fleet.max_speed, "m/s"),
        ("acceleration", acc, fleet.max_accel, "m/s^2"),
    ):
        if value.max() > limit * (1 + LIMIT_TOL):
            k, i = np.unravel_index(int(np.argmax(value)), value.shape)
            raise UsageError(
                f"{run.label}: drone {i}'s reference reaches a {what} of {value[k, i]:.2f} {unit} at "
                f"t = {t[k] + sc.t_start:.2f} s, beyond the {fleet.name} lab's {limit:g} {unit}: design "
                "the maneuver within it ([maneuver] max_speed, max_accel); the export never scales it"
            )


def fit_run(run, fleet: DroneClass = CRAZYFLIE, tol: FitTolerance = FIT) -> list[Trajectory]:
    """One :class:`Trajectory` per drone, fitted to its reference from the run (a FlightResult or a
    run folder), time 0 at the scenario's t_start; raises :class:`UsageError` (one line) for what
    :func:`export_crazyswarm` refuses."""
    return _fit(_load_run(run), fleet, tol)


def _fit(r: _Run, fleet: DroneClass, tol: FitTolerance) -> list[Trajectory]:
    _check_class(r, fleet)
    t, pos, vel = _start_and_samples(r)
    out = []
    for i, name in enumerate(drone_names(pos.shape[1])):
        traj, count = fit_reference(t, pos[:, i], vel[:, i], tol, caps=(fleet.max_speed, fleet.max_accel))
        if traj is None:
            raise UsageError(
                f"{r.label}: drone {i} ({name}) needs {count} polynomial pieces to stay within "
                f"{tol.position * 100:g} cm and {tol.velocity * 100:g} cm/s of its reference, more than "
                f"the {MAX_PIECES} a Crazyflie's trajectory memory holds"
            )
        out.append(traj)
    return out


def csv_text(traj: Trajectory) -> str:
    """The ``uav_trajectory`` CSV of one trajectory (numbers as Python's shortest round-trip repr)."""
    rows = [HEADER]
    for d, c in zip(traj.durations, traj.coeffs):
        rows.append(",".join(repr(float(v)) for v in np.concatenate([[d], c.ravel()])))
    return "\n".join(rows) + "\n"


def export_crazyswarm(result_or_run_dir, out_dir: str | os.PathLike, fleet: DroneClass = CRAZYFLIE) -> list[Path]:
    """Write a run's references for Crazyswarm2: ``cf1.csv`` .. ``cfN.csv`` (one trajectory per
    drone, agent i as ``cf{i+1}``), ``crazyflies.yaml`` and ``fly.py``; returns their paths.

    ``result_or_run_dir``: a ``FlightResult`` (``swarm.fly``) or a folder ``swarm run --out``
    wrote. Each trajectory stays within 1 cm and 5 cm/s of the drone's reference (fitted within
    half of that at the log's samples), joins in position, velocity and acceleration, keeps the
    class's speed and acceleration, and has 2 to 31 pieces. Raises :class:`UsageError` with one
    line for a run of another drone class, a failed run, a reference beyond the limits, or a drone
    that needs more than 31 pieces; nothing is written then."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: is a file, not a folder")
    r = _load_run(result_or_run_dir)
    trajs = _fit(r, fleet, FIT)
    names = drone_names(len(trajs))
    stale = (
        sorted(p.name for p in out.glob("cf*.csv") if re.fullmatch(r"cf[0-9]+", p.stem) and p.stem not in names)
        if out.is_dir()
        else []
    )
    if stale:
        raise UsageError(
            f"{out}: holds {', '.join(stale)} of another export, which a reader would take for "
            f"drones of this one: export into an empty folder"
        )
    _, pos, _ = _start_and_samples(r)
    files = {f"{n}.csv": csv_text(tr) for n, tr in zip(names, trajs)}
    files["crazyflies.yaml"] = crazyflies_yaml(names, pos[0], fleet)
    files["fly.py"] = fly_script(names, max(tr.duration for tr in trajs), r.scenario.name)
    paths = []
    for name, text in files.items():
        with atomic_path(out / name) as tmp:
            tmp.write_text(text)
        paths.append(out / name)
    return paths


# ----------------------------------------------------------------------------- reading back
def _rows(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, fields) of each piece's row, after checking the header."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot be read: {exc}") from None
    if not lines or not lines[0].strip():
        raise UsageError(f"{path}: row 1: empty; expected the header {HEADER[:24]}... and one row per piece")
    if [c.strip() for c in lines[0].split(",")] != COLUMNS:
        raise UsageError(
            f"{path}: row 1: the header is not Crazyswarm2's uav_trajectory columns ({HEADER[:24]}..., 33 columns)"
        )
    return [(n, line.split(",")) for n, line in enumerate(lines[1:], start=2) if line.strip()]


def read_trajectory_csv(path: str | os.PathLike, fleet: DroneClass = CRAZYFLIE) -> Trajectory:
    """One ``uav_trajectory`` CSV, checked: the header, 33 finite numbers a row, positive durations,
    2 to 31 pieces, pieces that join in position, velocity and acceleration, and the fleet's speed and
    acceleration kept. Raises :class:`UsageError` naming the file, the row (its line) and the reason."""
    path = Path(path)
    rows = _rows(path)
    values = np.zeros((len(rows), len(COLUMNS)))
    for k, (n, fields) in enumerate(rows):
        if len(fields) != len(COLUMNS):
            raise UsageError(
                f"{path}: row {n}: {len(fields)} columns, expected {len(COLUMNS)} (the duration and "
                f"{DEGREE + 1} coefficients each of x, y, z and yaw)"
            )
        for j, f in enumerate(fields):
            try:
                values[k, j] = float(f)
            except ValueError:
                raise UsageError(f"{path}: row {n}: column {COLUMNS[j]}: {f.strip()!r} is not a number") from None
            if not np.isfinite(values[k, j]):
                raise UsageError(f"{path}: row {n}: column {COLUMNS[j]}: {f.strip()} is not finite")
        if values[k, 0] <= 0:
            raise UsageError(f"{path}: row {n}: duration {values[k, 0]:g} s: must be positive")
    if not 2 <= len(rows) <= MAX_PIECES:
        raise UsageError(
            f"{path}: {len(rows)} pieces: an exported trajectory has 2 to {MAX_PIECES} (the "
            "Crazyflie's trajectory memory holds 31)"
        )
    traj = Trajectory(durations=values[:, 0].copy(), coeffs=values[:, 1:].reshape(-1, 4, DEGREE + 1))
    _check_joints(path, traj, rows)
    _check_limits(path, traj, rows, fleet)
    return traj


def _check_joints(path: Path, traj: Trajectory, rows) -> None:
    jumps = np.abs(traj.joints(2)).max(axis=-1)  # (P - 1, 3): position, velocity, acceleration (x, y, z, yaw)
    for k, d in zip(*np.nonzero(jumps > np.array(JOIN_TOL))):
        what, unit = (("position", "m"), ("velocity", "m/s"), ("acceleration", "m/s^2"))[d]
        raise UsageError(
            f"{path}: row {rows[k + 1][0]}: the piece starts {jumps[k, d]:.3g} {unit} off in {what} "
            "from where the one before ends: the pieces must join in position, velocity and acceleration"
        )


def _check_limits(path: Path, traj: Trajectory, rows, fleet: DroneClass) -> None:
    t = np.concatenate([np.linspace(a, a + d, 65) for a, d in zip(traj.breaks[:-1], traj.durations)])
    ev = traj.evaluate(t, 2)
    for order, what, limit, unit in (
        (1, "speed", fleet.max_speed, "m/s"),
        (2, "acceleration", fleet.max_accel, "m/s^2"),
    ):
        value = np.linalg.norm(ev[order, :, :3], axis=1)
        if value.max() > limit * (1 + LIMIT_TOL):
            k = int(np.argmax(value))
            piece = min(int(np.searchsorted(traj.breaks, t[k], side="right")) - 1, traj.pieces - 1)
            raise UsageError(
                f"{path}: row {rows[piece][0]}: the {what} reaches {value[k]:.2f} {unit} at t = "
                f"{t[k]:.2f} s, beyond the {fleet.name} lab's {limit:g} {unit}"
            )


def read_crazyswarm(directory: str | os.PathLike, fleet: DroneClass = CRAZYFLIE) -> dict[str, Trajectory]:
    """The trajectories of an export folder, ``{"cf1": Trajectory, ...}`` in drone order, each
    checked by :func:`read_trajectory_csv`; the files must be ``cf1.csv`` .. ``cfN.csv``."""
    folder = Path(directory)
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such folder (swarm.fleet.export_crazyswarm writes one)")
    found = {}
    for p in folder.glob("cf*.csv"):
        m = re.fullmatch(r"cf([1-9][0-9]*)", p.stem)
        if m:
            found[int(m.group(1))] = p
    if not found:
        raise UsageError(f"{folder}: no trajectories cf1.csv, cf2.csv, ... (swarm.fleet.export_crazyswarm writes them)")
    missing = [i for i in range(1, max(found) + 1) if i not in found]
    if missing:
        raise UsageError(
            f"{folder}: cf{missing[0]}.csv is missing (found {', '.join(f'cf{i}' for i in sorted(found))})"
        )
    return {f"cf{i}": read_trajectory_csv(found[i], fleet) for i in sorted(found)}
