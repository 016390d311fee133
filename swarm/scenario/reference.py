"""The key reference: every scenario key with its type, default, range and meaning, as the loader
asks for it.

The loader's reads each carry their meaning and check (:mod:`.reader`, :mod:`.checks`); loading
the built-in scenarios, and one more with every disturbance on, through a recording reader
collects them. No table here repeats the schema, so the reference cannot drift from the code.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import cache

from .load import read
from .paths import builtin_names, read_toml, resolve
from .reader import Reader, Recorder

__all__ = ["KeyDoc", "key_reference"]


@dataclass(frozen=True)
class KeyDoc:
    """One scenario key: ``key`` dotted (list entries as ``[i]``: ``world.corridor.wall[i].x``);
    ``type``, ``default`` (``required`` when it must be given), ``range`` (empty when any value of
    the type will do) and ``meaning``, all as text."""

    key: str
    type: str
    default: str
    range: str
    meaning: str


def _every_disturbance(tables: dict) -> dict:
    """``tables`` with every part of ``[disturbance]`` on: the branches no built-in file reaches."""
    out = copy.deepcopy(tables)
    dt = out.get("rates", {}).get("planner_dt", 0.004)
    out["disturbance"] = {
        "wind": {
            "velocity": [0.0, 1.0, 0.0],
            "sigma": [0.1, 0.1, 0.05],
            "altitude": 5.0,
            "airspeed": 1.0,
            "drag": [0.02, 0.02, 0.07],
            "linear_drag": [0.001, 0.001, 0.001],
        },
        "motor": {"tau": 0.01},
        "motor_fault": [{"drone": 0, "rotor": 0, "fraction": 0.1, "t": 0.0}],
        "comm": {"packet_loss": 0.1, "delay": 2 * dt},
    }
    return out


@cache
def _collect() -> tuple[KeyDoc, ...]:
    rec = Recorder()
    paths = [resolve(name) for name in builtin_names()]
    runs = [(read_toml(p), p) for p in paths]
    runs.append((_every_disturbance(read_toml(resolve("paper"))), resolve("paper")))
    for data, path in runs:
        read(Reader(str(path), data, recorder=rec), path)
    order = {key: i for i, key in enumerate(rec.entries)}
    docs = [
        KeyDoc(key, type_text, default, "; ".join(ranges), meaning)
        for key, (type_text, default, ranges, meaning) in rec.entries.items()
    ]
    return tuple(sorted(docs, key=lambda d: _schema_position(d.key, order)))


def _schema_position(key: str, order: dict[str, int]) -> tuple[int, ...]:
    """Where ``key`` goes: after its table, among its siblings in the order the loader read them."""
    parts = key.split(".")
    prefixes = [".".join(parts[: i + 1]) for i in range(len(parts))]
    return tuple(order[p.removesuffix("[i]")] for p in prefixes)


def key_reference() -> list[KeyDoc]:
    """Every key a scenario file may hold, in the order the loader reads them (tables before their keys)."""
    return list(_collect())
