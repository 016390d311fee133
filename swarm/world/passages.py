"""Passage verdicts: where a drone crosses a wall plane, and its clearance inside an opening.

A drone passes a wall when it crosses the wall's plane through any of the wall's openings; a
wall is passed when every drone passes it. Each opening's record names the drones that went
through it, and the drones that the wall blocked (they never crossed its plane, or crossed it
outside every opening).
"""

from __future__ import annotations

import numpy as np

from .records import Passage

__all__ = ["clearance_in_opening", "passage_verdicts"]


def clearance_in_opening(w, yz: np.ndarray, radius: float):
    """(clearance m, opening name) of a point in the wall plane: distance to the nearest opening
    edge minus the drone radius (negative: the drone overlaps the wall), or (-inf, None)."""
    best = (-np.inf, None)
    for op in w.openings:
        c, s = np.cos(np.radians(op.angle_deg)), np.sin(np.radians(op.angle_deg))
        d = yz - [op.y, op.z]
        u, v = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        margin = min(op.width / 2 - abs(u), op.height / 2 - abs(v)) - radius
        if op.width / 2 - abs(u) > 0 and op.height / 2 - abs(v) > 0 and margin > best[0]:
            best = (float(margin), op.name)
    return best


def passage_verdicts(walls, times: dict, through: dict, n: int) -> tuple[Passage, ...]:
    """One :class:`~swarm.world.records.Passage` per opening, in the corridor's order.

    ``times[wall]`` (n,): when each drone first crossed the wall's plane (None: never);
    ``through[wall]`` (n,): the opening it crossed through (None: outside every opening).
    A wall with one opening gives every crossing time to it (a drone that crossed outside it
    still shows when it reached the plane); with several, each opening has its own drones' times.
    """
    out = []
    for w in walls:
        ts, via = times[w.name], through[w.name]
        blocked = [i for i in range(n) if ts[i] is None or via[i] is None]
        for op in w.openings:
            mine = [i for i in range(n) if ts[i] is not None and via[i] == op.name]
            only = len(w.openings) == 1
            out.append(
                Passage(
                    name=op.name,
                    wall=w.name,
                    passed=not blocked,
                    crossing_times=tuple(
                        None if ts[i] is None or not (only or i in mine) else round(ts[i], 4) for i in range(n)
                    ),
                    through=tuple(mine),
                    blocked=tuple(blocked),
                )
            )
    return tuple(out)
