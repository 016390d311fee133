"""What a physics run found, as typed records: each opening's verdict, each contact, the metrics.

The loop builds these; ``metrics.json`` is written from them (:func:`as_json`). A field's JSON
name is its own unless its metadata names another (``json``); a field marked ``omit_none`` is
left out of the JSON when it is None. ``doc`` is the field's meaning, which the documentation's
metrics reference is generated from.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Passage", "Contact", "FlightMetrics", "JsonRecord", "as_json"]


def _doc(text: str, **more) -> Any:
    return field(metadata={"doc": text, **more})


@dataclass(frozen=True)
class Passage:
    """One opening's verdict. A drone passes a wall when it crosses the wall's plane through any
    of its openings; ``passed`` is true when the wall let every drone through."""

    name: str = _doc("the opening's name")
    wall: str = _doc("the wall it is in")
    passed: bool = _doc("the wall let every drone through (through any of its openings)")
    crossing_times: tuple[float | None, ...] = _doc(
        "s, per drone: when it crossed the wall's plane through this opening (None: not here)", json="crossing_times_s"
    )
    through: tuple[int, ...] = _doc("the drones that crossed the wall through this opening")
    blocked: tuple[int, ...] = _doc("the drones the wall stopped (not through any of its openings)", json="missed_by")


@dataclass(frozen=True)
class Contact:
    """First touch of a drone with a wall geom (``wall``, ``geom``) or with another drone."""

    t: float = _doc("s, paper time of the first touch")
    drone: int = _doc("the drone (agent index)")
    wall: str | None = field(default=None, metadata={"doc": "the wall it touched", "omit_none": True})
    geom: str | None = field(default=None, metadata={"doc": "the wall's geom it touched", "omit_none": True})
    other_drone: int | None = field(default=None, metadata={"doc": "the other drone it touched", "omit_none": True})


class JsonRecord(Mapping):
    """A frozen dataclass that also reads as the mapping of its JSON file: ``record[key]``,
    ``record.items()`` give the values as the file holds them (records as dicts, tuples as lists)."""

    def as_json(self) -> dict:
        return as_json(self)

    def __getitem__(self, key: str):
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.metadata.get("json", f.name) == key:
                return as_json(getattr(self, f.name))  # this field alone, not the whole record
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        return iter(f.metadata.get("json", f.name) for f in dataclasses.fields(self))  # type: ignore[arg-type]

    def __len__(self) -> int:
        return len(dataclasses.fields(self))  # type: ignore[arg-type]


@dataclass(frozen=True)
class FlightMetrics(JsonRecord):
    """The metrics of a physics run: the keys of ``metrics.json``, in its order (a mapping too:
    ``metrics["success"]``)."""

    scenario: str = _doc("the scenario's name")
    drone: str = _doc("path of the drone model flown")
    n_drones: int = _doc("drones flown")
    seed: int = _doc("the run's seed (noise, initial errors, disturbances)")
    noise_m: float = _doc("m, std of the measurement noise on the agents' outputs y_i")
    wall_contacts: int = _doc("drone-wall pairs that touched (each pair counted once)")
    drone_contacts: int = _doc("drone-drone pairs that touched (each pair counted once)")
    contacts: tuple[Contact, ...] = _doc("every first touch: wall ones first, then drone ones")
    min_wall_clearance_m: float | None = _doc(
        "m, the least distance from a drone's hull to an opening's edge while in a wall (None: no walls)"
    )
    min_interagent_distance_m: float = _doc("m, the least distance between two drone centres")
    max_tracking_error_m: float = _doc("m, the largest distance of a drone from its reference after the start")
    rms_tracking_error_m: float = _doc("m, the RMS of that distance over the drones and the logged steps")
    max_tracking_error_per_drone_m: tuple[float, ...] = _doc("m, the largest tracking error of each drone")
    formation_error_final: float = _doc("eq. (obj2) on the planner agents' positions at the end (paper units)")
    passages: tuple[Passage, ...] = _doc("one verdict per opening, in the corridor's order")
    saturation_fraction: float = _doc("share of drone-steps whose tracker hit its thrust or tilt limit")
    sim_time_s: float = _doc("s, simulated time (take-off included)")
    wall_time_s: float = _doc("s, wall-clock time of the loop")
    real_time_factor: float = _doc("simulated time over wall-clock time")
    success: bool = _doc("no contact, every opening passed and the tracking error below success.max_tracking_error")
    disturbance: dict = _doc("each disturbance, on or off, and what it did (wind, motor, motor_faults, comm)")


def as_json(obj):
    """``obj`` with its records as dicts under their JSON names, tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None and f.metadata.get("omit_none"):
                continue
            out[f.metadata.get("json", f.name)] = as_json(value)
        return out
    if isinstance(obj, (list, tuple)):
        return [as_json(v) for v in obj]
    if isinstance(obj, dict):
        return {k: as_json(v) for k, v in obj.items()}
    return obj
