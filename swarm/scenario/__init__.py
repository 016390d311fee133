"""Scenario files (TOML) -> frozen dataclasses, validated before anything runs.

Every error is a :class:`ScenarioError` whose message reads ``FILE: key: reason``. Built-in
scenarios ship in the package ``swarm.assets`` (``assets/scenarios/NAME.toml`` in a checkout); a
path to a ``.toml`` file works wherever a name does. :func:`key_reference` lists every key with its
type, default, range and meaning; :func:`to_toml` writes tables back as an editable file.

model       the Scenario dataclass and its parts
checks      named checks on one value (their range is what the reference shows)
reader      typed access to a TOML table, recording the schema on request
paths       built-in names, files, drone models
tables, motion, world_table, disturbance_table   the loader of each table
load        load / from_tables
overrides   apply_override / parse_override
reference   key_reference
writer      to_toml

The world's configuration dataclasses (``Corridor``, ``Wall``, ``Opening``, ``Disturbance``,
``Wind``, ``MotorFault``, ``Comm``) and the Dryden formula are the world layer's
(:mod:`swarm.world.corridor`, :mod:`swarm.world.disturbance`); they are importable from here too,
loaded on first use so that ``import swarm`` does not load the world layer.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from .load import from_tables, load
from .model import GainSpec, ManeuverDesign, Rates, Scenario, ScenarioError, Success
from .overrides import apply_override, parse_override
from .paths import ASSETS, SCENARIO_DIR, builtin_names, resolve
from .reference import KeyDoc, key_reference
from .writer import to_toml

__all__ = [
    "ScenarioError",
    "Scenario",
    "Corridor",
    "Wall",
    "Opening",
    "Rates",
    "Success",
    "GainSpec",
    "ManeuverDesign",
    "Disturbance",
    "Wind",
    "MotorFault",
    "Comm",
    "FEET",
    "dryden_sigma",
    "load",
    "from_tables",
    "builtin_names",
    "resolve",
    "apply_override",
    "parse_override",
    "ASSETS",
    "SCENARIO_DIR",
    "KeyDoc",
    "key_reference",
    "to_toml",
]

if TYPE_CHECKING:
    from ..world.corridor import Corridor, Opening, Wall
    from ..world.disturbance import FEET, Comm, Disturbance, MotorFault, Wind, dryden_sigma

_WORLD = {
    "Corridor": "corridor",
    "Wall": "corridor",
    "Opening": "corridor",
    "Disturbance": "disturbance",
    "Wind": "disturbance",
    "MotorFault": "disturbance",
    "Comm": "disturbance",
    "FEET": "disturbance",
    "dryden_sigma": "disturbance",
}


def __getattr__(name: str) -> Any:
    if name in _WORLD:
        return getattr(import_module(f"swarm.world.{_WORLD[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WORLD))
