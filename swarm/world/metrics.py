"""A physics run's metrics from its log, its contacts and its verdicts (:class:`FlightMetrics`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..planning.targets import formation_error_final
from .disturbance import MotorFault
from .records import Contact, FlightMetrics, Passage

if TYPE_CHECKING:
    from .flightlog import FlightLog
    from .loop import SwarmSim

__all__ = ["flight_metrics", "fault_records", "contact_records"]


def contact_records(sim: SwarmSim) -> tuple[Contact, ...]:
    """The run's first touches: wall ones, then drone ones (times rounded to 0.1 ms)."""
    return tuple(
        [Contact(t=round(t, 4), drone=i, wall=w, geom=g) for t, i, w, g in sim.contacts]
        + [Contact(t=round(t, 4), drone=i, other_drone=j) for t, i, j in sim.drone_contacts]
    )


def flight_metrics(
    sim: SwarmSim,
    log: FlightLog,
    arrays: dict,
    passages: tuple[Passage, ...],
    sat_steps,
    steps: int,
    total: float,
    wall: float,
) -> FlightMetrics:
    """The metrics of a finished run: ``steps`` physics steps, ``total`` s simulated in ``wall`` s."""
    sc, n = sim.sc, sim.n
    contacts = contact_records(sim)
    ok = (
        not sim.contacts
        and not sim.drone_contacts
        and all(p.passed for p in passages)
        and log.err_max < sc.success.max_tracking_error
    )
    comm = sim.planner.comm
    comm_report = None
    if comm is not None:
        stats = comm.stats()
        comm_report = {
            "enabled": True,
            "packet_loss": sc.disturbance.comm.packet_loss,
            "delay_s": sc.disturbance.comm.delay,
            **stats,
            "max_age_s": stats["max_age_steps"] * sim.planner.config.dt,
        }
    faults = fault_records(sc.disturbance.motor_faults, sc.success.max_tracking_error, arrays, contacts, passages)
    return FlightMetrics(
        scenario=sc.name,
        drone=str(sim.drone.path),
        n_drones=n,
        seed=sc.seed,
        noise_m=sim.planner.config.noise_sigma,
        wall_contacts=len(sim.contacts),
        drone_contacts=len(sim.drone_contacts),
        contacts=contacts,
        min_wall_clearance_m=None if not np.isfinite(log.min_clear) else float(log.min_clear),
        min_interagent_distance_m=float(log.min_inter),
        max_tracking_error_m=log.err_max,
        rms_tracking_error_m=float(np.sqrt(log.err_sq / max(log.cnt, 1))),
        max_tracking_error_per_drone_m=tuple(log.err_drone.tolist()),
        formation_error_final=formation_error_final(sc.formation, arrays["plan_x"]),
        passages=passages,
        saturation_fraction=int(sat_steps.sum()) / max(1, steps * n),
        sim_time_s=total,
        wall_time_s=wall,
        real_time_factor=total / wall,
        success=bool(ok),
        disturbance=sim.disturbance.report(faults, comm_report),
    )


def fault_records(
    faults: tuple[MotorFault, ...],
    bound: float,
    arrays: dict,
    contacts: tuple[Contact, ...],
    passages: tuple[Passage, ...],
) -> list[dict]:
    """Per motor fault: what it did to its drone after it struck (tracking error from the fault's
    instant on, contacts as either drone, the openings it missed) and whether the drone survived
    it (all three clean, the error strictly below ``bound``, m). ``arrays``: the log's ``t``,
    ``pos`` and ``ref_pos``, which hold the last step at least."""
    out = []
    ts = arrays["t"]
    err = np.linalg.norm(arrays["pos"] - arrays["ref_pos"], axis=-1)
    for f in faults:
        after = ts >= f.t
        e = float(err[after, f.drone].max()) if after.any() else 0.0
        touched = [c for c in contacts if (c.drone == f.drone or c.other_drone == f.drone) and c.t >= f.t]
        missed = [p.name for p in passages if f.drone in p.blocked]
        out.append(
            {
                "drone": f.drone,
                "rotor": f.rotor,
                "fraction": f.fraction,
                "t_s": f.t,
                "max_tracking_error_after_m": e,
                "contacts_after": len(touched),
                "missed_openings": missed,
                "survived": bool(e < bound and not touched and not missed),
            }
        )
    return out
