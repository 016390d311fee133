"""The Python API: load a scenario, fly it in physics or plan it alone, assert on typed results.

    import swarm
    sc = swarm.load_scenario("paper", overrides={"world.corridor.wall[0].opening[0].width": 10.0})
    result = swarm.fly(sc)
    assert not result.passage("flat-slit").passed

Computations return results; writing files is the separate call ``result.save(directory)``,
which the CLI uses. The CLI is a thin shell over these functions.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import tomli_w

from . import build
from . import scenario as _scenario
from .errors import UsageError
from .io import atomic_path, write_json, write_npz
from .planning.planner import desired_positions, formation_error_final
from .scenario import Scenario

__all__ = ["load_scenario", "design", "designed_toml", "fly", "plan", "PlanResult", "check_flight", "FlightResult", "Passage", "Contact", "output_dir",
           "output_file"]


def design(scenario: Scenario) -> Scenario:
    """The scenario with its maneuver designed from its corridor (``[maneuver] design = "auto"``).

    :func:`swarm.planning.design.design_maneuver` computes keyframes that carry the formation
    through every opening within the drone's thrust and tilt (the drone model gives its radius and
    thrust). The result is a normal scenario: its tables, with the keyframes and the duration
    written out, are validated like a file and pass :func:`check_flight`; ``designed`` holds the
    design and its per-opening report, and :func:`designed_toml` writes the editable file. A
    corridor no formation can pass raises :class:`ScenarioError` naming the wall or opening.
    """
    from .planning.design import DesignError, DroneLimits, design_maneuver  # loads scipy.optimize, cvxpy
    from .world.drone import load_drone  # MuJoCo: the drone's radius and thrust come from its model
    from .world.tracker import TrackerGains
    if not isinstance(scenario, Scenario):
        raise TypeError(f"expected a Scenario (from swarm.load_scenario), got {type(scenario).__name__}")
    spec = scenario.design
    if spec is None:
        raise _scenario.ScenarioError(f"{scenario.path}: maneuver: has its keyframes: nothing to design "
                                      '(write design = "auto" and a speed instead of the keyframes)')
    drone = load_drone(scenario.drone)
    limits = DroneLimits(radius=drone.radius, max_thrust_accel=drone.max_thrust / drone.mass,
                         max_tilt_deg=TrackerGains().max_tilt_deg,
                         bounding_radius=drone.bounding_radius)
    try:
        done = design_maneuver(scenario.formation, scenario.corridor, limits, speed=spec.speed, margin=spec.margin,
                               start_translation=scenario.schedule.start_translation, t_start=scenario.t_start,
                               length_scale=scenario.length_scale, altitude=scenario.altitude,
                               smoothness=scenario.schedule.smoothness)
    except DesignError as exc:
        raise _scenario.ScenarioError(f"{scenario.path}: {exc.key}: {exc}") from None
    sc = replace(_scenario.from_tables(_designed_tables(scenario, done), scenario.path), designed=done)
    check_flight(sc)
    return sc


def _designed_tables(sc: Scenario, done) -> dict:
    """``sc``'s tables with the design written out: keyframes, t_start and duration."""
    tables = copy.deepcopy(sc.source)
    mv = {k: v for k, v in tables.get("maneuver", {}).items() if k not in ("design", "speed", "margin")}
    mv["start_translation"] = [float(v) for v in done.start_translation]
    nominal = sc.formation.nominal[list(sc.formation.leaders)]
    keys = []
    for i, k in enumerate(done.keyframes):
        kf = {"t": float(k.t), **({"scale": 1.0, "rpy_deg": [0.0, 0.0, 0.0]} if i == 0 else {}),
              "velocity": [float(v) for v in k.velocity],
              "shape": "nominal" if np.array_equal(k.shape, nominal) else k.shape.tolist()}
        keys.append(kf)
    tables["maneuver"] = {**mv, "keyframe": keys}
    tables.update(t_start=float(done.t_start), duration=float(done.duration))
    return tables


def designed_toml(sc: Scenario) -> str:
    """The scenario file of a designed ``sc`` (from :func:`design`): its tables, the design report
    as the header comment and a comment on every keyframe. It loads to the same scenario."""
    from .planning.design import SETTLE_END  # planning.design loads scipy.optimize: only when designing
    done = sc.designed
    if done is None:
        raise UsageError(f"{sc.path}: not a designed scenario (swarm.design gives one)")
    head = [f"# scenario {sc.name!r} designed by `swarm design` from {sc.path.name} (design = \"auto\", "
            f"speed = {done.speed:g}, margin = {done.margin:g}).", "# Edit the keyframes freely: this file no longer "
            "designs itself. a(t) = 1 and Q(t) = I throughout: each fitted", "# shape's affine map A r + c of the "
            "nominal is in the leaders' shape g_l = A r_l + c.", "#"] + [f"# {ln}" for ln in done.report().splitlines()]
    notes = {"duration": f"s: until the formation is at rest, plus {SETTLE_END:g} s for the followers to settle",
             "maneuver.keyframe": list(done.comments)}
    return "\n".join(head) + "\n" + _toml_text(sc.source, notes)


def _toml_text(tables: dict, notes: Mapping[str, object], prefix: str = "") -> str:
    """TOML text of ``tables`` (arrays inline, agent-index maps as inline tables), with a comment after
    the keys and array-of-table headers that ``notes`` names (a list: one comment per entry)."""
    def value(v) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return tomli_w.dumps({"v": v})[4:].rstrip("\n")  # tomli_w's own literal (floats by repr)

    def inline(v) -> bool:
        return not isinstance(v, (dict, list)) or isinstance(v, list) and not any(isinstance(x, dict) for x in v) \
            or isinstance(v, dict) and all(str(k).isdigit() for k in v)

    out = []
    for k, v in tables.items():
        if inline(v):
            note = notes.get(f"{prefix}{k}")
            out.append(f"{k} = {value(v)}" + (f"  # {note}" if isinstance(note, str) else ""))
    for k, v in tables.items():
        if inline(v):
            continue
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out += ["", f"[{name}]", _toml_text(v, notes, name + ".").rstrip("\n")]
            continue
        per = notes.get(name) or []
        for i, item in enumerate(v):
            out += ["", f"[[{name}]]" + (f"   # {per[i]}" if i < len(per) else ""),
                    _toml_text(item, notes, name + ".").rstrip("\n")]
    return "\n".join(line for line in out if line is not None) + "\n"


def load_scenario(name_or_path: str | os.PathLike = "paper", overrides: Mapping[str, object] | None = None) -> Scenario:
    """A validated scenario: a built-in name (``swarm scenarios``) or a path to a ``.toml`` file.

    ``overrides`` maps keys, written as the validation messages write them (``"noise"``,
    ``"dynamics.order"``, ``"world.corridor.wall[0].opening[0].width"``), to values. Each goes
    through the same validation as the file; an unknown key raises :class:`ScenarioError`.
    """
    return _scenario.load(name_or_path, overrides)


@dataclass(frozen=True)
class Passage:
    """One opening's verdict. A drone passes a wall when it crosses the wall's plane through any
    of its openings; ``passed`` is true when the wall let every drone through."""

    name: str
    wall: str
    passed: bool
    crossing_times: tuple[float | None, ...]  # s, per drone (None: did not cross the wall's plane here)
    blocked: tuple[int, ...]                  # drones the wall stopped (not through any of its openings)
    through: tuple[int, ...] = ()             # drones that crossed the wall through this opening


@dataclass(frozen=True)
class Contact:
    """First touch of a drone with a wall geom (``wall``, ``geom``) or with another drone."""

    t: float                       # s, paper time
    drone: int
    wall: str | None = None
    geom: str | None = None
    other_drone: int | None = None


@dataclass(frozen=True)
class FlightResult:
    """A physics run: verdicts, contacts, clearances, tracking errors, the metrics and the log.

    ``metrics`` is the dict written to ``metrics.json``; ``log`` holds the arrays of
    ``log.npz`` (``t`` (T,), ``pos``/``vel``/``ref_pos`` (T, N, 3), ``plan_x`` (T, n, m, 3), ...).
    """

    scenario: Scenario
    success: bool
    passages: tuple[Passage, ...]
    contacts: tuple[Contact, ...]
    min_wall_clearance: float | None   # m, drone hull to the nearest opening edge (None: no walls)
    min_interagent_distance: float     # m, between drone centres
    max_tracking_error: float          # m, drone versus its reference
    rms_tracking_error: float          # m
    metrics: dict = field(repr=False)
    log: dict = field(repr=False)
    notes: tuple[str, ...] = ()        # where the world differs from the drone file (e.g. its timestep)

    @property
    def wall_contacts(self) -> tuple[Contact, ...]:
        return tuple(c for c in self.contacts if c.wall is not None)

    @property
    def drone_contacts(self) -> tuple[Contact, ...]:
        return tuple(c for c in self.contacts if c.other_drone is not None)

    def passage(self, name: str) -> Passage:
        """The verdict of the opening called ``name``."""
        for p in self.passages:
            if p.name == name:
                return p
        raise KeyError(f"no opening {name!r}; this corridor has {', '.join(p.name for p in self.passages) or 'none'}")

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``metrics.json``, ``log.npz`` and the scenario as flown (``scenario.toml``)."""
        out = output_dir(directory)
        log = dict(self.log)
        log["contacts"] = np.array([[c.t, c.drone, -1 if c.other_drone is None else c.other_drone]
                                    for c in self.contacts], dtype=float).reshape(-1, 3)
        write_npz(out / "log.npz", **log)
        save_scenario(self.scenario, out / "scenario.toml")
        write_json(out / "metrics.json", self.metrics)
        return out

    def summary(self) -> str:
        """The lines ``swarm run`` prints."""
        m = self.metrics
        lines = [f"{m['scenario']}: {m['n_drones']} drones, {m['sim_time_s']:.1f} s simulated in "
                 f"{m['wall_time_s']:.1f} s ({m['real_time_factor']:.1f}x real time)",
                 f"  {'opening':22s} {'passed':7s} crossing times (s)"]
        for p in self.passages:
            ts = ", ".join("-" if t is None else f"{t:.2f}" for t in p.crossing_times)
            lines.append(f"  {p.name:22s} {'yes' if p.passed else 'NO':7s} {ts}")
            if not p.passed:
                lines.append(f"  {'':22s} blocked for drones {list(p.blocked)}")
        clear = "-" if self.min_wall_clearance is None else f"{self.min_wall_clearance:.3f}"
        lines.append(f"  contacts: {len(self.wall_contacts)} wall, {len(self.drone_contacts)} drone; "
                     f"min wall clearance {clear} m; min inter-drone distance {self.min_interagent_distance:.2f} m")
        for c in self.contacts[:5]:
            what = f"wall {c.wall} ({c.geom})" if c.wall is not None else f"drone {c.other_drone}"
            lines.append(f"    t = {c.t:.2f} s: drone {c.drone} touched {what}")
        lines.append(f"  tracking error: max {self.max_tracking_error * 100:.1f} cm, "
                     f"rms {self.rms_tracking_error * 100:.1f} cm")
        lines += disturbance_lines(m.get("disturbance", {}))
        lines.append("  SUCCESS" if self.success else "  FAILED")
        return "\n".join(lines)


def fly(scenario: Scenario, drone: str | os.PathLike | None = None, seed: int | None = None,
        noise: float | None = None, progress: bool = False, timeout: float | None = None) -> FlightResult:
    """Fly ``scenario`` in MuJoCo physics: the planner's references, one tracker per drone.

    Args:
        scenario: from :func:`load_scenario`.
        drone: a quadrotor MJCF to fly instead of the scenario's (``world.drone``).
        seed: replaces the scenario's seed (measurement noise, initial errors, disturbances).
        noise: std (m) of the measurement noise on y_i, instead of the scenario's ``noise``.
        progress: a progress bar on stderr (when it is a terminal).
        timeout: s of wall time after which the flight stops with ``TimeoutError``.
    """
    sc = _with_run_options(scenario, seed, noise)
    if drone is not None:
        sc = replace(sc, drone=Path(drone).resolve())
    check_flight(sc)
    from .world.loop import SwarmSim, simulate  # the world loads MuJoCo: only when flying
    sim = SwarmSim(sc, visual=False)  # nobody renders this flight
    res = simulate(sim, progress=progress, timeout=timeout)
    m = res.metrics
    passages = tuple(Passage(name=p["name"], wall=p["wall"], passed=bool(p["passed"]),
                             crossing_times=tuple(p["crossing_times_s"]), blocked=tuple(p["missed_by"]),
                             through=tuple(p["through"]))
                     for p in m["passages"])
    contacts = tuple(Contact(t=c["t"], drone=c["drone"], wall=c.get("wall"), geom=c.get("geom"),
                             other_drone=c.get("other_drone")) for c in m["contacts"])
    return FlightResult(scenario=sc, success=bool(m["success"]), passages=passages, contacts=contacts,
                        min_wall_clearance=m["min_wall_clearance_m"],
                        min_interagent_distance=m["min_interagent_distance_m"],
                        max_tracking_error=m["max_tracking_error_m"], rms_tracking_error=m["rms_tracking_error_m"],
                        metrics=m, log=res.log, notes=tuple(sim.scene.notes))


def disturbance_lines(d: Mapping) -> list[str]:
    """One line per disturbance that was on (``metrics["disturbance"]``): what it was and what it did."""
    out = []
    w = d.get("wind", {})
    if w.get("enabled"):
        out.append(f"  wind: mean ({', '.join(f'{v:.1f}' for v in w['mean_m_s'])}) m/s, gusts sigma "
                   f"({', '.join(f'{v:.2f}' for v in w['sigma_m_s'])}) m/s (largest {w['max_gust_m_s']:.2f} m/s); "
                   f"drag up to {w['max_drag_component_N']:.2f} N per axis")
    mo = d.get("motor", {})
    if mo.get("enabled"):
        out.append(f"  motors: first-order lag tau {mo['tau_s'] * 1e3:.0f} ms (delivered within "
                   f"{mo.get('max_lag_ctrl', 0.0):.2f} of the command)")
    for f in d.get("motor_faults", []):
        verdict = "survived" if f["survived"] else "NOT survived"
        why = [] if f["survived"] else ([f"missed {', '.join(f['missed_openings'])}"] * bool(f["missed_openings"])
                                        + [f"{f['contacts_after']} contacts"] * bool(f["contacts_after"]))
        out.append(f"  motor fault: drone {f['drone']} actuator {f['rotor']} loses {f['fraction'] * 100:.0f}% from "
                   f"t = {f['t_s']:g} s: {verdict} (max tracking error after it {f['max_tracking_error_after_m'] * 100:.1f} cm"
                   + "".join(f"; {x}" for x in why) + ")")
    c = d.get("comm", {})
    if c.get("enabled"):
        out.append(f"  communication: packet loss {c['packet_loss']:g}, delay {c['delay_s'] * 1e3:g} ms on {c['links']} "
                   f"links: {c['lost']} of {c['packets']} packets lost, oldest value used {c['max_age_s'] * 1e3:.0f} ms")
    return out


def check_flight(sc: Scenario) -> None:
    """The pre-flight checks (``swarm.world.preflight``): the drone model loads, no wall at the
    start, targets inside the corridor and within the drone's thrust and tilt."""
    from .world.drone import load_drone  # MuJoCo: only when flying
    from .world.loop import start_positions
    from .world.preflight import preflight
    preflight(sc, load_drone(sc.drone), start_positions(sc))


@dataclass(frozen=True)
class PlanResult:
    """A planner-only run (no physics): the agents of the paper's closed loop.

    Arrays in the agents' order: ``t`` (T,), ``states`` (T, n, m, 3), ``inputs`` (T, n, 3),
    ``switching`` (T, n_f, 3) (the followers' c2 term), ``reference`` (T, n, 3) (p* of every
    agent, the followers' part from g_f, for evaluation only).
    """

    scenario: Scenario
    success: bool                  # final leader and follower errors below success.planner_error
    leader_error_final: float      # m, max over the leaders
    follower_error_final: float    # m, max over the followers
    formation_error_final: float   # eq. (obj2) on positions, at the end
    leader_error_max: float        # m, over the run
    follower_error_max: float      # m, over the run
    metrics: dict = field(repr=False)
    t: np.ndarray = field(repr=False, default=None)
    states: np.ndarray = field(repr=False, default=None)
    inputs: np.ndarray = field(repr=False, default=None)
    switching: np.ndarray = field(repr=False, default=None)
    reference: np.ndarray = field(repr=False, default=None)

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``metrics.json``, ``trajectory.npz`` and ``scenario.toml``."""
        out = output_dir(directory)
        fm = self.scenario.formation
        write_npz(out / "trajectory.npz", t=self.t, states=self.states, inputs=self.inputs, switching=self.switching,
                  reference=self.reference, leaders=np.array(fm.leaders), followers=np.array(fm.followers))
        save_scenario(self.scenario, out / "scenario.toml")
        write_json(out / "metrics.json", self.metrics)
        return out

    def summary(self) -> str:
        m, sc = self.metrics, self.scenario
        return "\n".join([
            f"{sc.name}: planner-only, m = {sc.agent.m}, {sc.formation.n} agents, {sc.duration:.1f} s in "
            f"{m['wall_time_s']:.2f} s ({m['real_time_factor']:.1f}x real time)",
            f"  final error: leaders {self.leader_error_final:.2e} m, followers {self.follower_error_final:.2e} m, "
            f"eq. (obj2) residual {self.formation_error_final:.2e}",
            f"  {'success' if self.success else 'FAILED'} (threshold {sc.success.planner_error:g} m)"])


def plan(scenario: Scenario, order: int | None = None, seed: int | None = None, noise: float | None = None,
         switching: str | None = None) -> PlanResult:
    """Run the planner alone over the scenario's maneuver (no MuJoCo).

    Args:
        scenario: from :func:`load_scenario`.
        order: another dynamics order m (positions-only output, a schedule smooth enough for it).
        seed, noise: as for :func:`fly`.
        switching: ``"implicit"``, ``"explicit"`` or ``"boundary"`` instead of ``[gains] switching``.
    """
    sc = build.with_order(_with_run_options(scenario, seed, noise), order)
    planner = build.make_planner(sc, np.random.default_rng(sc.seed), switching=switching)
    log_every = max(1, int(round(0.01 / planner.config.dt))) | 1  # odd: a period-2 chatter shows both phases
    t0 = time.perf_counter()
    t, states, inputs, sw = planner.simulate(sc.t_start + sc.duration, log_every=log_every)
    wall = time.perf_counter() - t0
    fm = sc.formation
    ref = desired_positions(fm, sc.schedule, t, 0)[0]
    err = np.linalg.norm(states[:, :, 0] - ref, axis=-1)
    lead, fol = list(fm.leaders), list(fm.followers)
    metrics = {
        "scenario": sc.name, "mode": "planner-only", "order": sc.agent.m, "law": sc.law,
        "switching": planner.config.switching, "c2": planner.c2, "dt": planner.config.dt, "n": fm.n,
        "sim_time_s": sc.duration, "wall_time_s": wall, "real_time_factor": sc.duration / wall,
        "leader_error_final": float(err[-1, lead].max()),
        "follower_error_final": float(err[-1, fol].max()),
        "formation_error_final": formation_error_final(fm, states),
        "leader_error_max": float(err[:, lead].max()), "follower_error_max": float(err[:, fol].max()),
    }
    metrics["success"] = bool(max(metrics["leader_error_final"], metrics["follower_error_final"])
                              < sc.success.planner_error)
    keys = ("leader_error_final", "follower_error_final", "formation_error_final", "leader_error_max",
            "follower_error_max")
    return PlanResult(scenario=sc, success=metrics["success"], **{k: metrics[k] for k in keys}, metrics=metrics,
                      t=t, states=states, inputs=inputs, switching=sw, reference=ref)


def _with_run_options(sc: Scenario, seed: int | None, noise: float | None) -> Scenario:
    if not isinstance(sc, Scenario):
        raise TypeError(f"expected a Scenario (from swarm.load_scenario), got {type(sc).__name__}")
    if sc.design is not None:  # [maneuver] design = "auto": flown as designed
        sc = design(sc)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise UsageError(f"seed {seed!r}: must be a whole number >= 0")
        sc = replace(sc, seed=int(seed))
    if noise is not None:
        if not (isinstance(noise, (int, float, np.floating)) and math.isfinite(noise) and noise >= 0):
            raise UsageError(f"noise {noise!r}: must be a finite number >= 0 (m)")
        sc = replace(sc, noise=float(noise))
    return sc


def output_dir(directory: str | os.PathLike) -> Path:
    """``directory``, created if needed; refused when it names an existing file (or lies under one)."""
    out = Path(directory)
    if str(directory) == "":
        raise UsageError("output folder '': give a folder name")
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            raise UsageError(f"{out}: {p} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def output_file(path: str | os.PathLike, what: str = "output file") -> Path:
    """``path`` for a file to be written: refused when it is an existing folder or lies under a file."""
    out = Path(path)
    if str(path) == "":
        raise UsageError(f"{what} '': give a file name")
    if out.is_dir():
        raise UsageError(f"{out}: is a folder; give a file name for the {what}")
    for p in out.parents:
        if p.exists() and not p.is_dir():
            raise UsageError(f"{out}: {p} is a file, not a folder")
    return out


def save_scenario(sc: Scenario, path: str | os.PathLike) -> None:
    """The scenario as flown (its file with the overrides applied), with the drone's path made
    absolute so the copy loads from anywhere."""
    tables = copy.deepcopy(sc.source)
    # the values a run may change after loading (--seed, --noise, --order, --drone) as flown
    tables.update(name=sc.name, seed=sc.seed, noise=sc.noise)
    dyn = tables.setdefault("dynamics", {})
    if dyn.get("order") != sc.agent.m:
        dyn["order"] = sc.agent.m
        dyn.pop("C", None)  # another order flies the positions-only output
    tables.setdefault("maneuver", {})["smoothness"] = sc.schedule.smoothness
    tables.setdefault("world", {})["drone"] = str(sc.drone)
    with atomic_path(path) as tmp:
        tmp.write_text(f"# scenario {sc.name!r} as flown, from {sc.path}\n" + tomli_w.dumps(tables))
