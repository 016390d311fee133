"""Glue from a scenario to the objects that fly it: gains, initial states, the planner, the world.

The layers below never read a scenario file: this module builds the planner
(:mod:`swarm.planning`) and the MuJoCo scene (:mod:`swarm.world`) from a :class:`Scenario` and
hands both to the physics loop (:func:`make_sim`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .cache import content_key, load_entry, store_entry
from .planning.dynamics import C2_MARGIN, GainError, Gains, Integrator, c2_measured, design_gains, leader_transient_sup
from .planning.maneuver import to_derivatives
from .planning.planner import Planner, PlannerConfig
from .planning.targets import desired_positions
from .scenario import Scenario, ScenarioError
from .seeds import stream

if TYPE_CHECKING:
    from .world.drone import DroneModel
    from .world.loop import SwarmSim
    from .world.scene import Scene

__all__ = [
    "with_order",
    "make_gains",
    "cached_design_gains",
    "initial_states",
    "make_planner",
    "gamma_m",
    "leader_input_sup",
    "start_positions",
    "make_sim",
]


def with_order(sc: Scenario, order: int | None) -> Scenario:
    """The scenario with another dynamics order m (positions-only output, smoother schedule)."""
    if order is None or order == sc.agent.m:
        return sc
    sched = sc.schedule.with_smoothness(max(order, sc.schedule.smoothness))
    return replace(sc, agent=Integrator.positions(order), schedule=sched)


def gamma_m(sc: Scenario, dt: float = 0.01) -> float:
    """sup_t ||p*_i^(m)(t)|| over the leaders (Assumption 2), sampled every ``dt``."""
    t = np.arange(sc.t_start, sc.t_start + sc.duration + dt, dt)
    d = sc.schedule.desired(t, sc.agent.m)
    return float(np.linalg.norm(to_derivatives(d)[sc.agent.m], axis=-1).max())


def leader_input_sup(sc: Scenario, gains: Gains, dt: float = 0.01) -> dict:
    """sup ||u_l|| over the run, measured: the leaders (eq. vi2) never read the followers, so
    their inputs are known before the run. Returns ``{"u_l_sup", "u_l_maneuver", "u_l_transient"}``
    with u_l_sup = u_l_maneuver + u_l_transient (the two sups added, which bounds the sup of the
    sum whatever their timing): the maneuver's max ||p*_l^(m)|| (:func:`gamma_m`) and the
    largest feedback part of (vi2) from the run's initial errors (the leaders' rows of
    :func:`initial_states` with the scenario's seed, observers from C^+ y)."""
    m, C = sc.agent.m, sc.agent.C
    x0 = initial_states(sc, np.random.default_rng(sc.seed))
    lead = list(sc.formation.leaders)
    d = desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), m - 1)[:, 0]  # (m, n, 3)
    xstar = np.moveaxis(d, 0, 1).reshape(sc.formation.n, 3 * m)[lead]
    xl = x0[lead]
    eta = xl @ C.T @ np.linalg.pinv(C).T
    gm = gamma_m(sc, dt)
    tr = leader_transient_sup(gains.beta, sc.agent.A, gains.L, C, xl - xstar, eta - xl, sc.duration, dt)
    return {"u_l_sup": gm + tr, "u_l_maneuver": gm, "u_l_transient": tr}


def make_gains(sc: Scenario) -> Gains:
    """The scenario's gains; ``c2 = "auto"`` is c2 = C2_MARGIN n_l sigma sup||u_l|| with sup||u_l||
    measured on this scenario at its order (:func:`leader_input_sup`); the Appendix bound
    n_l sigma gamma_u stays in ``details["c2_bound"]``."""
    g = sc.gains
    try:
        gains = cached_design_gains(
            sc.agent,
            sc.formation.omega_ff,
            sc.formation.sigma_matrix,
            poles=g.poles,
            decay=g.decay,
            zeta=g.zeta,
            gamma_m=gamma_m(sc),
            c1=g.c1,
            c2=g.c2,
            law=sc.law,
        )
    except GainError as exc:  # a scenario's gains: FILE: key: reason like every scenario error
        raise ScenarioError(f"{sc.path}: {exc.key}: {exc}") from None
    if g.c2 is not None:
        return replace(gains, details={**gains.details, "c2_method": "given"})
    sup = leader_input_sup(sc, gains)
    n_l, sig = len(sc.formation.leaders), gains.details["sigma"]
    c2 = c2_measured(n_l, sig, sup["u_l_sup"])
    return replace(
        gains, c2=c2, details={**gains.details, "c2_method": "auto", "c2_margin": C2_MARGIN, "n_l": n_l, **sup}
    )


_GAIN_ARRAYS = ("beta", "L", "K", "H", "P")


def _gains_key(agent: Integrator, omega_ff: np.ndarray, sigma: np.ndarray, options: dict) -> str:
    """Everything :func:`design_gains` depends on: its inputs, the code that solves (dynamics.py's
    bytes), the solver and the numerics' versions."""
    from importlib.metadata import PackageNotFoundError, version

    from . import __version__
    from .planning import dynamics

    def ver(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "absent"

    return content_key(
        "gains",
        {
            "m": agent.m,
            "C": np.asarray(agent.C, dtype=float),
            "omega_ff": np.asarray(omega_ff, dtype=float),
            "sigma": np.asarray(sigma, dtype=float),
            "options": options,
            "swarm": __version__,
            "code": Path(dynamics.__file__).read_bytes(),
            "versions": [ver(d) for d in ("numpy", "scipy", "cvxpy", "clarabel")],
        },
    )


def _gains_of_entry(arrays: dict, meta: dict, agent: Integrator) -> Gains | None:
    """The Gains a cache entry holds, or None where it is not a whole, certified one: the five
    float64 arrays at their shapes and finite, the numbers, every LMI margin negative."""
    m3, q = 3 * agent.m, agent.C.shape[0]
    shapes = {"beta": (agent.m,), "L": (m3, q), "K": (3, m3), "H": (m3, m3), "P": (m3, m3)}
    try:
        if set(arrays) != set(shapes) or not all(
            arrays[k].shape == shapes[k] and arrays[k].dtype == np.float64 and np.isfinite(arrays[k]).all()
            for k in shapes
        ):
            return None
        margins, details = meta["margins"], meta["details"]
        numbers = [meta["c1"], meta["c2"], meta["gamma_u"]]
        if not (
            isinstance(details, dict)
            and all(isinstance(v, float) for v in numbers)
            and all(isinstance(v, float) and v < 0 for v in margins.values())
        ):
            return None
    except (KeyError, AttributeError, TypeError):
        return None
    return Gains(
        **{k: arrays[k] for k in _GAIN_ARRAYS},
        c1=numbers[0],
        c2=numbers[1],
        gamma_u=numbers[2],
        margins=margins,
        details=details,
    )


def cached_design_gains(agent: Integrator, omega_ff: np.ndarray, sigma: np.ndarray, **options) -> Gains:
    """:func:`design_gains` through the content-addressed cache (:mod:`swarm.cache`).

    A hit gives the stored float64 arrays and numbers, bit for bit what solving again gives,
    without importing cvxpy; a miss solves, then stores beta, L, K, H, P, c1, c2, gamma_u, the
    LMI margins and the details. ``options``: design_gains' keywords (poles, decay, zeta, ...)."""
    try:
        key = _gains_key(agent, omega_ff, sigma, options)
    except (TypeError, ValueError):  # an input with no exact content (not numbers): solved, not cached
        return design_gains(agent, omega_ff, sigma, **options)
    hit = load_entry("gains", key)
    gains = None if hit is None else _gains_of_entry(*hit, agent)
    if gains is not None:
        return gains
    gains = design_gains(agent, omega_ff, sigma, **options)
    store_entry(
        "gains",
        key,
        {k: getattr(gains, k) for k in _GAIN_ARRAYS},
        {"c1": gains.c1, "c2": gains.c2, "gamma_u": gains.gamma_u, "margins": gains.margins, "details": gains.details},
    )
    return gains


def initial_states(sc: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(n, 3m) planner states at t_start: on the desired formation, plus ``initial_error``."""
    m = sc.agent.m
    d = desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), m - 1)[:, 0]  # (m, n, 3)
    x0 = np.moveaxis(d, 0, 1).reshape(sc.formation.n, 3 * m).copy()
    if sc.initial_error > 0:
        x0[:, :3] += sc.initial_error * rng.standard_normal((sc.formation.n, 3))
    return x0


def make_planner(
    sc: Scenario,
    rng: np.random.Generator,
    dt: float | None = None,
    gains: Gains | None = None,
    switching: str | None = None,
) -> Planner:
    """The scenario's planner; ``switching`` replaces ``[gains] switching`` (e.g. "explicit")."""
    sw = sc.gains.switching if switching is None else switching
    comm = sc.disturbance.comm
    dt = sc.rates.planner_dt if dt is None else dt
    cfg = PlannerConfig(
        law=sc.law,
        dt=dt,
        switching=sw,
        boundary_layer=sc.gains.boundary_layer if sw == "boundary" else 0.0,
        noise_sigma=sc.noise,
        packet_loss=comm.packet_loss,
        comm_delay=int(round(comm.delay / dt)),
    )
    gains = make_gains(sc) if gains is None else gains
    return Planner(
        sc.formation,
        sc.agent,
        gains,
        sc.schedule,
        initial_states(sc, rng),
        cfg,
        rng=rng,
        comm_rng=stream(sc.seed, "comm"),
    )


def start_positions(sc: Scenario) -> np.ndarray:
    """World positions (N, 3) of the drones at the start (their first reference, or the floor)."""
    p = desired_positions(sc.formation, sc.schedule, np.array([sc.t_start]), 0)[0, 0]
    pos = sc.length_scale * p + [0, 0, sc.altitude]
    if sc.start == "ground":
        pos[:, 2] = 0.1
    return pos


def make_sim(
    sc: Scenario,
    visual: bool = True,
    gains: Gains | None = None,
    drone: DroneModel | None = None,
    scene: Scene | None = None,
) -> SwarmSim:
    """The physics loop of ``sc``: its drone model, its planner (seeded ``default_rng(sc.seed)``),
    its scene with the drones at :func:`start_positions`, and the wind's stream. ``visual=False``
    leaves out what only shows (``build_scene``), for runs nobody renders. ``gains``, ``drone``
    and ``scene``, when given (a sweep worker keeps them between runs), are used as they are."""
    from .world.drone import load_drone  # the world loads MuJoCo: only when flying
    from .world.loop import SwarmSim
    from .world.scene import build_scene

    drone = load_drone(sc.drone) if drone is None else drone
    planner = make_planner(sc, np.random.default_rng(sc.seed), gains=gains)
    start = start_positions(sc)
    if scene is None:
        scene = build_scene(sc.corridor, drone.path, start, sc.rates.physics_dt, visual=visual)
    return SwarmSim(sc, drone, planner, scene, start, stream(sc.seed, "wind"))
