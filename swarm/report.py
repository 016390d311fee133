"""The text ``swarm run`` prints for a result: one line per opening, contact and disturbance."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .results import FlightResult, PlanResult

__all__ = ["flight_summary", "plan_summary", "disturbance_lines"]


def flight_summary(r: FlightResult) -> str:
    """A physics run: time, each opening's verdict and crossing times, contacts, clearances,
    tracking errors, the disturbances, MuJoCo's warnings (one line, if any), SUCCESS or FAILED."""
    m = r.metrics
    lines = [
        f"{m.scenario}: {m.n_drones} drones, {m.sim_time_s:.1f} s simulated in "
        f"{m.wall_time_s:.1f} s ({m.real_time_factor:.1f}x real time)",
        f"  {'opening':22s} {'passed':7s} crossing times (s)",
    ]
    for p in r.passages:
        lines.append(f"  {p.name:22s} {'yes' if p.passed else 'NO':7s} {_crossing_times(p.crossing_times)}")
        if not p.passed:
            lines.append(f"  {'':22s} blocked for drones {_drone_list(p.blocked)}")
    clear = "-" if r.min_wall_clearance is None else f"{r.min_wall_clearance:.3f}"
    lines.append(
        f"  contacts: {len(r.wall_contacts)} wall, {len(r.drone_contacts)} drone; "
        f"min wall clearance {clear} m; min inter-drone distance {r.min_interagent_distance:.2f} m"
    )
    for c in r.contacts[:5]:
        what = f"wall {c.wall} ({c.geom})" if c.wall is not None else f"drone {c.other_drone}"
        lines.append(f"    t = {c.t:.2f} s: drone {c.drone} touched {what}")
    lines.append(f"  tracking error: max {r.max_tracking_error * 100:.1f} cm, rms {r.rms_tracking_error * 100:.1f} cm")
    lines += disturbance_lines(m.disturbance)
    lines += [f"  {n}" for n in r.notes if n.startswith("MuJoCo warnings")]  # one line, MuJoCo's own words
    lines.append("  SUCCESS" if r.success else "  FAILED")
    return "\n".join(lines)


LISTED = 12  # drones whose crossing times the summary lists one by one; a larger swarm gets the range


def _crossing_times(ts) -> str:
    """Each drone's crossing time (s, "-": never), or for more than ``LISTED`` drones the first
    and the last and how many crossed."""
    if len(ts) <= LISTED:
        return ", ".join("-" if t is None else f"{t:.2f}" for t in ts)
    crossed = [t for t in ts if t is not None]
    if not crossed:
        return f"- (none of {len(ts)} drones)"
    who = f"all {len(ts)} drones" if len(crossed) == len(ts) else f"{len(crossed)} of {len(ts)} drones"
    return f"{min(crossed):.2f} to {max(crossed):.2f} ({who})"


def _drone_list(drones) -> str:
    """The drones' indices, the first ``LISTED`` of a longer list and how many more."""
    drones = [int(i) for i in drones]
    if len(drones) <= LISTED:
        return str(drones)
    return f"{drones[:LISTED]} and {len(drones) - LISTED} more"


def plan_summary(r: PlanResult) -> str:
    """A planner-only run: time, the final errors, success against its threshold."""
    m, sc = r.metrics, r.scenario
    return "\n".join(
        [
            f"{sc.name}: planner-only, m = {sc.agent.m}, {sc.formation.n} agents, {sc.duration:.1f} s in "
            f"{m.wall_time_s:.2f} s ({m.real_time_factor:.1f}x real time)",
            f"  final error: leaders {m.leader_error_final:.2e} m, followers {m.follower_error_final:.2e} m, "
            f"eq. (obj2) residual {m.formation_error_final:.2e}",
            f"  {'success' if m.success else 'FAILED'} (threshold {sc.success.planner_error:g} m)",
        ]
    )


def disturbance_lines(d: Mapping) -> list[str]:
    """One line per disturbance that was on (``metrics["disturbance"]``): what it was and what it did."""
    out = []
    w = d.get("wind", {})
    if w.get("enabled"):
        out.append(
            f"  wind: mean ({', '.join(f'{v:.1f}' for v in w['mean_m_s'])}) m/s, gusts sigma "
            f"({', '.join(f'{v:.2f}' for v in w['sigma_m_s'])}) m/s (largest {w['max_gust_m_s']:.2f} m/s); "
            f"drag up to {w['max_drag_component_N']:.2f} N per axis"
        )
    mo = d.get("motor", {})
    if mo.get("enabled"):
        out.append(
            f"  motors: first-order lag tau {mo['tau_s'] * 1e3:.0f} ms (delivered within "
            f"{mo.get('max_lag_ctrl', 0.0):.2f} of the command)"
        )
    for f in d.get("motor_faults", []):
        verdict = "survived" if f["survived"] else "NOT survived"
        why = (
            []
            if f["survived"]
            else (
                [f"missed {', '.join(f['missed_openings'])}"] * bool(f["missed_openings"])
                + [f"{f['contacts_after']} contacts"] * bool(f["contacts_after"])
            )
        )
        out.append(
            f"  motor fault: drone {f['drone']} actuator {f['rotor']} loses {f['fraction'] * 100:.0f}% from "
            f"t = {f['t_s']:g} s: {verdict} (max tracking error after it {f['max_tracking_error_after_m'] * 100:.1f} cm"
            + "".join(f"; {x}" for x in why)
            + ")"
        )
    c = d.get("comm", {})
    if c.get("enabled"):
        out.append(
            f"  communication: packet loss {c['packet_loss']:g}, delay {c['delay_s'] * 1e3:g} ms on {c['links']} "
            f"links: {c['lost']} of {c['packets']} packets lost, oldest value used {c['max_age_s'] * 1e3:.0f} ms"
        )
    return out
