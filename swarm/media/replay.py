"""A run's motion at the display rate: what the 3-D view (:mod:`.view`) shows, read from a run folder.

Three kinds of run folder are read:

- a physics run (``swarm run``: ``log.npz``, ``metrics.json``, ``scenario.toml``): the drones'
  positions and attitudes, their planner targets, contacts and each opening's verdict;
- a planner-only run (``swarm run --planner-only``: ``trajectory.npz``): the agents, shown as targets;
- a single-drone ``swarm track`` run (``log.npz`` with ``ref``, ``metrics.json``): one drone and its reference.

Time is decimated to at most :data:`DISPLAY_HZ` by keeping every k-th logged sample (no
interpolation: what is shown was logged). Positions are world metres; quaternions MuJoCo's
(w, x, y, z).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import scenario as scen
from ..errors import UsageError
from ..planning.targets import desired_positions, formation_error
from .painter import maneuver_phase

__all__ = ["DISPLAY_HZ", "Contact3", "Replay", "Verdict", "load_run", "replay_from_result", "replay_of_scenario"]

DISPLAY_HZ = 30.0  # frames per second of the view, at most


@dataclass(frozen=True)
class Contact3:
    """A touch, where and when it happened."""

    t: float  # s, paper time
    drone: int
    what: str  # the wall or the other drone touched
    pos: np.ndarray  # (3,) m, the drone's centre at that time


@dataclass(frozen=True)
class Verdict:
    """One opening's verdict, as ``metrics.json`` states it."""

    name: str
    wall: str
    passed: bool
    through: int  # drones through this opening
    n: int  # drones in the run


@dataclass(frozen=True)
class Replay:
    """A run's frames at the display rate (F frames, N drones or agents)."""

    name: str
    kind: str  # "physics", "planner", "track" or "live" (a scenario not flown yet)
    t: np.ndarray  # (F,) s, paper time
    pos: np.ndarray | None  # (F, N, 3) m, drone centres (None: planner-only)
    quat: np.ndarray | None  # (F, N, 4) MuJoCo (w, x, y, z) attitudes (None: level)
    targets: np.ndarray | None  # (F, N, 3) m, the planner's targets (or the track reference)
    error: np.ndarray | None  # (F,) formation error (m; the track: tracking error)
    phase: tuple[str, ...]  # (F,) maneuver phase per frame
    leaders: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]  # (i, j): follower i measures neighbour j
    contacts: tuple[Contact3, ...] = ()
    verdicts: tuple[Verdict, ...] = ()
    corridor: scen.Corridor | None = None
    drone: Path | None = None  # the drone MJCF whose visual geoms draw each drone

    @property
    def n(self) -> int:
        return self.drones().shape[1]

    def drones(self) -> np.ndarray:
        """(T, N, 3) what stands for the drones: their positions, or the targets of a planner-only run."""
        out = self.pos if self.pos is not None else self.targets
        assert out is not None  # a replay has one or the other
        return out

    @property
    def error_label(self) -> str:
        return "tracking error" if self.kind == "track" else "formation error"

    def points(self) -> np.ndarray:
        """(F, M, 3) every drawn point per frame (drones and targets): what a camera frames."""
        parts = [a for a in (self.pos, self.targets) if a is not None]
        return np.concatenate(parts, axis=1)


def _stride(t: np.ndarray, rate: float = DISPLAY_HZ) -> np.ndarray:
    """Indices of every k-th sample, k the smallest stride that keeps the rate <= ``rate`` (Hz)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    k = max(1, int(np.ceil(1.0 / (rate * dt) - 1e-9)))
    idx = np.arange(0, len(t), k)
    return idx if idx[-1] == len(t) - 1 else np.append(idx, len(t) - 1)


def _verdicts(metrics: dict, n: int) -> tuple[Verdict, ...]:
    return tuple(
        Verdict(p["name"], p["wall"], bool(p["passed"]), len(p.get("through", ())), n)
        for p in metrics.get("passages", ())
    )


def _from_physics(sc, log: dict, metrics: dict, name: str) -> Replay:
    """A swarm physics run: ``log`` holds the arrays of log.npz (see :class:`swarm.api.FlightResult`)."""
    t = np.asarray(log["t"], dtype=float)
    idx = _stride(t)
    pos, quat = np.asarray(log["pos"], float), np.asarray(log["quat"], float)
    fm = sc.formation
    err = formation_error(fm, np.asarray(log["plan_x"], float)[idx][:, :, :1]) if "plan_x" in log else None
    contacts = []
    for ct, drone, other in np.asarray(log.get("contacts", np.zeros((0, 3))), float).reshape(-1, 3):
        k = int(np.argmin(np.abs(t - ct)))
        what = f"drone {int(other)}" if other >= 0 else "a wall"
        contacts.append(Contact3(float(ct), int(drone), what, pos[k, int(drone)].copy()))
    return Replay(
        name=name,
        kind="physics",
        t=t[idx],
        pos=pos[idx],
        quat=quat[idx],
        targets=np.asarray(log["ref_pos"], float)[idx],
        error=err,
        phase=tuple(maneuver_phase(sc, float(s)) for s in t[idx]),
        leaders=tuple(fm.leaders),
        edges=tuple((i, j) for i in fm.followers for j in fm.neighbors[i]),
        contacts=tuple(contacts),
        verdicts=_verdicts(metrics, fm.n),
        corridor=sc.corridor,
        drone=Path(sc.drone),
    )


def _from_planner(sc, tr: dict, metrics: dict, name: str) -> Replay:
    t = np.asarray(tr["t"], dtype=float)
    idx = _stride(t)
    states = np.asarray(tr["states"], float)[idx]
    fm = sc.formation
    targets = sc.length_scale * states[:, :, 0] + [0.0, 0.0, sc.altitude]
    return Replay(
        name=name,
        kind="planner",
        t=t[idx],
        pos=None,
        quat=None,
        targets=targets,
        error=formation_error(fm, states[:, :, :1]),
        phase=tuple(maneuver_phase(sc, float(s)) for s in t[idx]),
        leaders=tuple(fm.leaders),
        edges=tuple((i, j) for i in fm.followers for j in fm.neighbors[i]),
        verdicts=_verdicts(metrics, fm.n),
        corridor=sc.corridor,
    )


def _from_track(log: dict, metrics: dict, name: str) -> Replay:
    t = np.asarray(log["t"], dtype=float)
    idx = _stride(t)
    pos = np.asarray(log["pos"], float).reshape(len(t), -1, 3)[idx]
    ref = np.asarray(log["ref"], float).reshape(len(t), -1, 3)[idx]
    drone = metrics.get("drone")
    path = Path(drone) if drone and Path(drone).is_file() else scen.ASSETS / "quadrotor.xml"
    return Replay(
        name=name,
        kind="track",
        t=t[idx],
        pos=pos,
        quat=None,
        targets=ref,
        error=np.linalg.norm(pos - ref, axis=2).max(axis=1),
        phase=("tracking",) * len(idx),
        leaders=(0,),
        edges=(),
        drone=path,
    )


def load_run(run_dir: str | Path) -> Replay:
    """The replay of a run folder (physics, planner-only or ``swarm track``).

    Raises :class:`UsageError` naming the folder or file and the reason when it holds no run
    or a file cannot be read (a truncated ``log.npz``, a broken ``metrics.json``).
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise UsageError(f"{run}: no such run folder")
    log_path, traj_path = run / "log.npz", run / "trajectory.npz"
    if not log_path.is_file() and not traj_path.is_file():
        raise UsageError(f"{run}: no log.npz or trajectory.npz here; run `swarm run --out {run}` first")
    path = log_path if log_path.is_file() else traj_path
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise UsageError(f"{path}: cannot be read ({' '.join(str(exc).split())}); run it again") from None
    try:
        metrics = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").is_file() else {}
    except (OSError, ValueError) as exc:
        raise UsageError(f"{run / 'metrics.json'}: cannot be read ({exc}); run it again") from None
    name = str(metrics.get("scenario", run.name))
    need = (
        {"t", "pos", "ref"}
        if "ref" in arrays
        else {"t", "states"}
        if path == traj_path
        else {"t", "pos", "quat", "ref_pos"}
    )
    if need - arrays.keys():
        raise UsageError(f"{path}: missing {', '.join(sorted(need - arrays.keys()))}; not a swarm run log")
    if "ref" in arrays:
        return _from_track(arrays, metrics, name)
    if not (run / "scenario.toml").is_file():
        raise UsageError(f"{run}: no scenario.toml (the scenario as flown); run it again with `swarm run`")
    try:
        sc = scen.load(run / "scenario.toml")
    except scen.ScenarioError as exc:
        raise UsageError(str(exc)) from None
    return _from_planner(sc, arrays, metrics, name) if path == traj_path else _from_physics(sc, arrays, metrics, name)


def replay_from_result(result) -> Replay:
    """The replay of a :class:`swarm.api.FlightResult` (``.scenario``, ``.log``, ``.metrics``)."""
    log = dict(result.log)
    log["contacts"] = np.array(
        [[c.t, c.drone, -1 if c.other_drone is None else c.other_drone] for c in result.contacts], dtype=float
    ).reshape(-1, 3)
    return _from_physics(result.scenario, log, result.metrics, result.scenario.name)


def replay_of_scenario(sc) -> Replay:
    """The static part of a flight not flown yet (the live view's scene): the corridor, the drone
    model, the formation's leaders and graph, and one frame, the planner's first targets (N, 3) m
    at ``sc.t_start``, where the drones are drawn until the flight poses them."""
    fm = sc.formation
    t = np.array([sc.t_start], dtype=float)
    first = sc.length_scale * desired_positions(fm, sc.schedule, t, 0)[0] + [0.0, 0.0, sc.altitude]
    return Replay(
        name=sc.name,
        kind="live",
        t=t,
        pos=first.copy(),
        quat=None,
        targets=first,
        error=None,
        phase=(maneuver_phase(sc, sc.t_start),),
        leaders=tuple(fm.leaders),
        edges=tuple((i, j) for i in fm.followers for j in fm.neighbors[i]),
        corridor=sc.corridor,
        drone=Path(sc.drone),
    )
