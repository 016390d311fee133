"""``[disturbance]``: wind, motor lag, motor faults and communication faults; each off when absent."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..planning.planner import comm_rule
from ..world.disturbance import Comm, Disturbance, MotorFault, Wind, dryden_sigma
from .checks import (
    MAX_COMM_DELAY,
    MAX_DELAY_STEPS,
    MAX_DRAG,
    MAX_GUST,
    MAX_LENGTH,
    MAX_MOTOR_TAU,
    MAX_TABLES,
    MAX_WIND,
    Check,
    each_within,
    norm_at_most,
    up_to,
    within,
)
from .model import Rates
from .reader import Reader

__all__ = ["disturbance"]

_ROTOR = Check("0 .. 3", lambda v: 0 <= v < 4, "must be an actuator index 0..3")
_GUST = each_within(0, MAX_GUST, "m/s")
_DRAG = each_within(0, MAX_DRAG)


def disturbance(dr: Reader, n: int, law: str, rates: Rates, altitude: float) -> Disturbance:
    """``[disturbance]`` for ``n`` agents flown with ``law`` at ``rates``, ``altitude`` m (world.altitude)."""
    wind = _wind(dr.sub("wind", doc="mean wind and Dryden gusts, acting through drag"), altitude)
    mo = dr.sub("motor", doc="the actuators' lag")
    tau = mo.get(
        "tau", float, 0.0, check=up_to(MAX_MOTOR_TAU, "s"), doc="s, first-order lag of every actuator's ctrl (0: none)"
    )
    mo.finish()
    drone = Check("an agent index, 0 .. agents - 1", lambda v: 0 <= v < n, lambda v: f"no drone {v} (there are {n})")
    faults = []
    for fr in dr.tables("motor_fault", doc="actuator faults, one table each", most=MAX_TABLES):
        faults.append(
            MotorFault(
                drone=fr.get("drone", int, check=drone, doc="the drone (agent index) whose actuator fails"),
                rotor=fr.get("rotor", int, check=_ROTOR, doc="the actuator, in the drone file's order"),
                fraction=fr.get("fraction", float, check=within(0, 1), doc="share of its thrust lost"),
                t=fr.get("t", float, doc="s, paper time from which it is lost (within the flight)"),
            )
        )
        fr.finish()
    cm = dr.sub("comm", doc="faults on the links a follower receives its neighbours' outputs over")
    comm = Comm(
        packet_loss=cm.get(
            "packet_loss",
            float,
            0.0,
            check=within(0, 1, open_high=True),
            doc="probability that a link loses a planner step's packet",
        ),
        delay=cm.get("delay", float, 0.0, check=up_to(MAX_COMM_DELAY, "s"), doc="s, transport delay of every packet"),
    )
    cm.require(
        "delay",
        comm.delay,
        Check(
            "a whole multiple of rates.planner_dt",
            _whole_steps(rates.planner_dt),
            f"must be a whole multiple of rates.planner_dt ({rates.planner_dt} s)",
        ),
    )
    cm.require(
        "delay",
        comm.delay,
        Check(
            f"at most {MAX_DELAY_STEPS} planner steps",
            lambda v: v / rates.planner_dt <= MAX_DELAY_STEPS + 1e-9,
            f"must be at most {MAX_DELAY_STEPS} planner steps "
            f"({MAX_DELAY_STEPS * rates.planner_dt:g} s at rates.planner_dt)",
        ),
    )
    why = comm_rule(law, comm.enabled)  # the planner's own rule
    if why:
        raise cm.err("packet_loss" if comm.packet_loss > 0 else "delay", why)
    cm.finish()
    dr.finish()
    return Disturbance(wind=wind, motor_tau=tau, motor_faults=tuple(faults), comm=comm)


def _whole_steps(dt: float):
    def ok(v: float) -> bool:
        steps = v / dt
        return not abs(steps - round(steps)) > 1e-9

    return ok


def _wind(wr: Reader, altitude: float) -> Wind:
    """``[disturbance.wind]``: ``speed`` and ``direction_deg`` or ``velocity``; ``sigma``, Dryden
    ``altitude`` and ``airspeed``; ``drag`` and ``linear_drag``."""
    if wr.has("velocity") and (wr.has("speed") or wr.has("direction_deg")):
        raise wr.err("velocity", "give either velocity or speed and direction_deg, not both")
    given = wr.array(
        "velocity",
        (3,),
        None,
        default_text="from speed and direction_deg",
        check=norm_at_most(MAX_WIND, "m/s"),
        doc="m/s, the mean wind in the world frame (instead of speed and direction_deg)",
    )
    if given is not None:
        vel = given
    else:
        speed = wr.get("speed", float, 0.0, check=up_to(MAX_WIND, "m/s"), doc="m/s, the mean wind, horizontal")
        az = np.radians(
            wr.get(
                "direction_deg",
                float,
                90.0,
                doc="deg, azimuth the wind blows toward, from +x toward +y (90: a crosswind)",
            )
        )
        vel = speed * np.array([np.cos(az), np.sin(az), 0.0])
        vel[np.abs(vel) < 1e-12 * speed] = 0.0  # a crosswind at 90 deg has no 6e-17 part along x
    h = wr.auto_or(
        "altitude",
        lambda: altitude,
        lambda k: wr.parse(k, float, up_to(MAX_LENGTH, "m", strict_low=True)),
        type_text="number",
        check=up_to(MAX_LENGTH, "m", strict_low=True),
        default_text="world.altitude",
        doc="m, the height that sets the Dryden scale lengths",
    )
    sigma = _auto_triple(
        wr,
        "sigma",
        lambda: dryden_sigma(float(np.hypot(vel[0], vel[1])), h),
        _GUST,
        "MIL-F-8785C low altitude, from the speed",
        "m/s, standard deviation of the Dryden gusts per world axis ([0, 0, 0]: none)",
    )
    drag = _auto_triple(
        wr,
        "drag",
        lambda: None,
        _DRAG,
        "the drone's inertia box in air",
        "N s^2/m^2, quadratic drag coefficient per body axis",
    )
    linear = _auto_triple(
        wr,
        "linear_drag",
        lambda: None,
        _DRAG,
        "the drone's inertia box in air",
        "N s/m, linear drag coefficient per body axis",
    )
    airspeed = wr.get(
        "airspeed",
        float,
        1.0,
        check=up_to(MAX_WIND, "m/s", strict_low=True),
        doc="m/s, V of the Dryden filters (time constants L / V)",
    )
    wind = Wind(
        velocity=_three(vel), sigma=_three(sigma), altitude=float(h), airspeed=airspeed, drag=drag, linear_drag=linear
    )
    wr.finish()
    return wind


def _triple(rd: Reader, key: str, check: Check) -> tuple[float, float, float]:
    return _three(rd.parse_array(key, (3,), check))


def _three(v: np.ndarray | Sequence[float]) -> tuple[float, float, float]:
    """A vector (3,) as three floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


def _auto_triple(wr: Reader, key: str, auto, check: Check, default_text: str, doc: str):
    """``key``: "auto" (absent too) gives ``auto()``, else an array of 3 numbers each passing ``check``."""
    return wr.auto_or(
        key,
        auto,
        lambda k: _triple(wr, k, check),
        type_text="array of 3 numbers",
        check=check,
        default_text=default_text,
        doc=doc,
    )
