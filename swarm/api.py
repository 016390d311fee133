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
import numbers
import os
import time
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from . import build, rules
from . import scenario as _scenario
from .errors import PlannerError, ScenarioError, UsageError
from .planning.dynamics import Gains
from .planning.planner import SWITCHINGS, check_step
from .planning.targets import desired_positions, formation_error_final
from .results import FlightResult, PlanMetrics, PlanResult
from .scenario import Scenario

__all__ = [
    "load_scenario",
    "design",
    "designed_toml",
    "fly",
    "plan",
    "check",
    "check_planner",
    "check_flight",
    "flight_of",
]


def design(scenario: Scenario) -> Scenario:
    """The scenario with its maneuver designed from its corridor (``[maneuver] design = "auto"``).

    :func:`swarm.planning.design.design_maneuver` computes keyframes that carry the formation
    through every opening within the drone's thrust and tilt (the drone model gives its radius and
    thrust). The result is a normal scenario: its tables, with the keyframes and the duration
    written out, are validated like a file and pass :func:`check_flight`; ``designed`` holds the
    design and its per-opening report, and :func:`designed_toml` writes the editable file. A
    corridor no formation can pass raises :class:`ScenarioError` naming the wall or opening.
    """
    _scenario_arg(scenario)
    from .planning.design import DesignError, DroneLimits, design_maneuver  # loads scipy.optimize, cvxpy
    from .world.drone import load_drone  # MuJoCo: the drone's radius and thrust come from its model
    from .world.tracker import TrackerGains

    spec = scenario.design
    if spec is None:
        raise _scenario.ScenarioError(
            f"{scenario.path}: maneuver: has its keyframes: nothing to design "
            '(write design = "auto" and a speed instead of the keyframes)'
        )
    drone = load_drone(scenario.drone)
    limits = DroneLimits(
        radius=drone.radius,
        max_thrust_accel=drone.max_thrust / drone.mass,
        max_tilt_deg=TrackerGains().max_tilt_deg,
        bounding_radius=drone.bounding_radius,
        max_speed=spec.max_speed,
        max_accel=spec.max_accel,
    )
    try:
        done = design_maneuver(
            scenario.formation,
            scenario.corridor,
            limits,
            speed=spec.speed,
            margin=spec.margin,
            start_translation=scenario.schedule.start_translation,
            t_start=scenario.t_start,
            length_scale=scenario.length_scale,
            altitude=scenario.altitude,
            smoothness=scenario.schedule.smoothness,
        )
    except DesignError as exc:
        raise _scenario.ScenarioError(f"{scenario.path}: {exc.key}: {exc}") from None
    sc = replace(_scenario.from_tables(_designed_tables(scenario, done), scenario.path), designed=done)
    check_flight(sc)
    return sc


def _designed_tables(sc: Scenario, done) -> dict:
    """``sc``'s tables with the design written out: keyframes, t_start and duration."""
    tables = copy.deepcopy(sc.source)
    mv = {
        k: v
        for k, v in tables.get("maneuver", {}).items()
        if k not in ("design", "speed", "margin", "max_speed", "max_accel")
    }
    mv["start_translation"] = [float(v) for v in done.start_translation]
    nominal = sc.formation.nominal[list(sc.formation.leaders)]
    keys = []
    for i, k in enumerate(done.keyframes):
        kf = {
            "t": float(k.t),
            **({"scale": 1.0, "rpy_deg": [0.0, 0.0, 0.0]} if i == 0 else {}),
            "velocity": [float(v) for v in k.velocity],
            "shape": "nominal" if np.array_equal(k.shape, nominal) else k.shape.tolist(),
        }
        keys.append(kf)
    tables["maneuver"] = {**mv, "keyframe": keys}
    tables.update(t_start=float(done.t_start), duration=float(done.duration))
    return tables


def designed_toml(sc: Scenario) -> str:
    """The scenario file of a designed ``sc`` (from :func:`design`): its tables, the design report
    as the header comment and a comment on every keyframe. It loads to the same scenario."""
    _scenario_arg(sc, "sc")
    from .planning.design import SETTLE_END  # planning.design loads scipy.optimize: only when designing

    done = sc.designed
    if done is None:
        raise UsageError(f"{sc.path}: not a designed scenario (swarm.design gives one)")
    head = [
        f'# scenario {sc.name!r} designed by `swarm design` from {sc.path.name} (design = "auto", '
        f"speed = {done.speed:g}, margin = {done.margin:g}).",
        "# Edit the keyframes freely: this file no longer "
        "designs itself. a(t) = 1 and Q(t) = I throughout: each fitted",
        "# shape's affine map A r + c of the nominal is in the leaders' shape g_l = A r_l + c.",
        "#",
    ] + [f"# {ln}" for ln in done.report().splitlines()]
    notes = {
        "duration": f"s: until the formation is at rest, plus {SETTLE_END:g} s for the followers to settle",
        "maneuver.keyframe": list(done.comments),
    }
    return _scenario.to_toml(sc.source, notes, header="\n".join(head))


def load_scenario(name_or_path: str | os.PathLike = "paper", overrides: Mapping[str, object] | None = None) -> Scenario:
    """A validated scenario: a built-in name (``swarm scenarios``) or a path to a ``.toml`` file.

    ``overrides`` maps keys, written as the validation messages write them (``"noise"``,
    ``"dynamics.order"``, ``"world.corridor.wall[0].opening[0].width"``), to values. Each goes
    through the same validation as the file; an unknown key raises :class:`ScenarioError`.
    A name that is not text or a path, or overrides that are not a mapping, raise ``TypeError``.
    """
    return _scenario.load(rules.path_arg(name_or_path, "name_or_path"), rules.overrides(overrides))


def fly(
    scenario: Scenario,
    drone: str | os.PathLike | None = None,
    seed: int | None = None,
    noise: float | None = None,
    progress: bool = False,
    timeout: float | None = None,
    references: str | os.PathLike | None = None,
    view: bool | int = False,
) -> FlightResult:
    """Fly ``scenario`` in MuJoCo physics: the planner's references, one tracker per drone.

    Args:
        scenario: from `load_scenario`.
        drone: a quadrotor MJCF to fly instead of the scenario's (``world.drone``).
        seed: replaces the scenario's seed (measurement noise, initial errors, disturbances).
        noise: std (m) of the measurement noise on y_i, instead of the scenario's ``noise``.
        progress: a progress bar on stderr (when it is a terminal).
        timeout: s of wall time after which the flight stops with ``TimeoutError``.
        references: a folder that `swarm.fleet.export_crazyswarm` wrote: fly its polynomials
            instead of the planner's references, through the same world and verdicts.
        view: serve a live 3-D view on 127.0.0.1 while flying, paced to real time (``True``: port
            8080 or the next free one; a number: that port first). The URL is printed once.

    Every argument is checked before anything flies: a value of the wrong type raises
    ``TypeError``, one out of its range :class:`UsageError`, both naming the argument.
    MuJoCo's warnings during the flight (an unstable simulation) are one line of ``notes``.
    """
    _scenario_arg(scenario)
    drone_path = None if drone is None else rules.path_arg(drone, "drone")
    progress = rules.flag(progress, "progress")
    timeout = None if timeout is None else rules.TIMEOUT(timeout)
    ref_dir = None if references is None else rules.path_arg(references, "references")
    port = _view_port(view)
    sc = _with_run_options(scenario, seed, noise)
    if drone_path is not None:
        sc = replace(sc, drone=drone_path.resolve())
    check_flight(sc)
    from .world import warmup
    from .world.loop import compile_ahead

    compile_ahead()  # a fresh install: the loop's kernels compile while the run sets itself up
    try:
        gains = build.make_gains(sc)
        check_planner(sc, gains)
        sim = build.make_sim(sc, visual=False, gains=gains)  # nobody renders this flight
        if ref_dir is not None:
            from .fleet import PolynomialFeed

            sim.feed = PolynomialFeed(sc, ref_dir)
            sim.plan = sim.feed.initial
        return flight_of(sc, sim, progress=progress, timeout=timeout, port=port)
    finally:
        warmup.cancel()  # refused or failed before the loop waited for it: no process left compiling


def flight_of(
    sc: Scenario, sim, progress: bool = False, timeout: float | None = None, port: int | None = None
) -> FlightResult:
    """Fly the built physics loop ``sim`` of ``sc`` (from ``build.make_sim``) to its result; the
    scene's notes and MuJoCo's warnings (one line) are the result's ``notes``."""
    from .world.loop import simulate  # the world loads MuJoCo: only when flying

    if port is None:
        flight = simulate(sim, progress=progress, timeout=timeout)
    else:
        from .media.view import LiveView

        with LiveView.for_scenario(sc, port=port) as live:
            flight = simulate(sim, progress=progress, timeout=timeout, observer=live.observe)
    notes = tuple(sim.scene.notes) + ((flight.mujoco_warnings,) if flight.mujoco_warnings else ())
    return FlightResult(scenario=sc, metrics=flight.metrics, log=flight.log, notes=notes)


def _view_port(view: object) -> int | None:
    """``view``: False (none), True (port 8080 or the next free one) or a port number."""
    if isinstance(view, (bool, np.bool_)):
        return 8080 if view else None
    if isinstance(view, numbers.Integral):
        return rules.PORT(view, "view port")
    raise TypeError(f"view: must be True, False or a port number, got {type(view).__name__} {view!r}")


def _scenario_arg(sc: object, what: str = "scenario") -> Scenario:
    if not isinstance(sc, Scenario):
        raise TypeError(
            f"{what}: expected a Scenario (from swarm.load_scenario), got {type(sc).__name__} {repr(sc)[:40]}"
        )
    return sc


def check(scenario: Scenario) -> Gains:
    """Everything a run checks before it starts, without running it: the pre-flight checks
    (:func:`check_flight`), the gains' LMIs and the planner's step (:func:`check_planner`).
    Returns the gains. ``swarm check`` runs it before it reports."""
    sc = _scenario_arg(scenario)
    check_flight(sc)
    gains = build.make_gains(sc)
    check_planner(sc, gains)
    return gains


def check_planner(sc: Scenario, gains: Gains) -> None:
    """The planner's step ``rates.planner_dt`` within RK4's reach of the closed loop's fastest mode
    (:func:`swarm.planning.planner.check_step`), refused as ``FILE: rates.planner_dt: reason``."""
    try:
        check_step(sc.formation, sc.agent, gains, sc.law, sc.rates.planner_dt)
    except PlannerError as exc:
        raise ScenarioError(f"{sc.path}: rates.planner_dt: {exc}") from None


def check_flight(sc: Scenario) -> None:
    """The pre-flight checks (``swarm.world.preflight``): the drone model loads, no wall at the
    start, targets inside the corridor and within the drone's thrust and tilt."""
    from .world.drone import load_drone  # MuJoCo: only when flying
    from .world.preflight import preflight

    preflight(sc, load_drone(sc.drone), build.start_positions(sc))


def plan(
    scenario: Scenario,
    order: int | None = None,
    seed: int | None = None,
    noise: float | None = None,
    switching: str | None = None,
) -> PlanResult:
    """Run the planner alone over the scenario's maneuver (no MuJoCo).

    Args:
        scenario: from :func:`load_scenario`.
        order: another dynamics order m (positions-only output, a schedule smooth enough for it).
        seed, noise: as for :func:`fly`.
        switching: ``"implicit"``, ``"explicit"`` or ``"boundary"`` instead of ``[gains] switching``.
    """
    _scenario_arg(scenario)
    order = None if order is None else rules.ORDER(order)
    if switching is not None and switching not in SWITCHINGS:
        raise UsageError(f"switching {switching!r}: must be one of {', '.join(SWITCHINGS)}")
    sc = build.with_order(_with_run_options(scenario, seed, noise), order)
    gains = build.make_gains(sc)
    check_planner(sc, gains)
    planner = build.make_planner(sc, np.random.default_rng(sc.seed), gains=gains, switching=switching)
    log_every = max(1, int(round(0.01 / planner.config.dt))) | 1  # odd: a period-2 chatter shows both phases
    t0 = time.perf_counter()
    t, states, inputs, sw = planner.simulate(sc.t_start + sc.duration, log_every=log_every)
    wall = time.perf_counter() - t0
    fm = sc.formation
    ref = desired_positions(fm, sc.schedule, t, 0)[0]
    err = np.linalg.norm(states[:, :, 0] - ref, axis=-1)
    lead, fol = list(fm.leaders), list(fm.followers)
    lead_final, fol_final = float(err[-1, lead].max()), float(err[-1, fol].max())
    metrics = PlanMetrics(
        scenario=sc.name,
        mode="planner-only",
        order=sc.agent.m,
        law=sc.law,
        switching=planner.config.switching,
        c2=planner.c2,
        dt=planner.config.dt,
        n=fm.n,
        sim_time_s=sc.duration,
        wall_time_s=wall,
        real_time_factor=sc.duration / wall,
        leader_error_final=lead_final,
        follower_error_final=fol_final,
        formation_error_final=formation_error_final(fm, states),
        leader_error_max=float(err[:, lead].max()),
        follower_error_max=float(err[:, fol].max()),
        success=bool(max(lead_final, fol_final) < sc.success.planner_error),
    )
    return PlanResult(scenario=sc, metrics=metrics, t=t, states=states, inputs=inputs, switching=sw, reference=ref)


def _with_run_options(sc: Scenario, seed: int | None, noise: float | None) -> Scenario:
    """``sc`` with the run's seed and noise (checked first), designed if it asks to be."""
    _scenario_arg(sc)
    seed = None if seed is None else rules.SEED(seed)
    noise = None if noise is None else rules.NOISE(noise)
    if sc.design is not None:  # [maneuver] design = "auto": flown as designed
        sc = design(sc)
    if seed is not None:
        sc = replace(sc, seed=seed)
    if noise is not None:
        sc = replace(sc, noise=noise)
    return sc
