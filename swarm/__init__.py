"""swarm: formation maneuver control (Fang & Xie) flown by MuJoCo quadrotors.

The Python API (see the README):

    sc = swarm.load_scenario("paper", overrides={"dynamics.order": 3})
    sc = swarm.design(swarm.load_scenario("paper_design"))   # keyframes from the corridor
    result = swarm.fly(sc)          # MuJoCo physics -> FlightResult
    plan = swarm.plan(sc)           # the planner alone -> PlanResult
    swarm.sweep("paper", vary={"disturbance.wind.speed": [0, 2, 4]}, seeds=20, out="runs/wind")  # on Dask
    result.save("runs/mine")

Layers, each a folder:
  planning/  the paper's method, pure numerics (formation, maneuver, dynamics, planner, lattice);
  world/     MuJoCo: drone models, the corridor scene, trackers, passages, the physics loop;
  media/     off-screen video and figures.
At the top: the scenario schema (scenario), scenario -> planner and world (build), this API (api),
its results (results) and the `swarm` command (cli).

The names below are imported on first use (PEP 562), so ``import swarm`` loads nothing heavy and
each command loads only the layers it runs.
"""

from typing import TYPE_CHECKING

__version__ = "0.1.0"

if TYPE_CHECKING:  # for type checkers and the API docs; at run time each name loads on first use
    from .api import design, designed_toml, fly, load_scenario, plan
    from .errors import SwarmError, UsageError
    from .fleet.crazyswarm import export_crazyswarm
    from .results import FlightResult, PlanMetrics, PlanResult
    from .scenario import Scenario, ScenarioError
    from .sweeps import SweepResult, sweep
    from .world.records import Contact, FlightMetrics, Passage

# public name -> the module that defines it
_NAMES = {
    "load_scenario": "api",
    "design": "api",
    "designed_toml": "api",
    "fly": "api",
    "plan": "api",
    "sweep": "sweeps",
    "SweepResult": "sweeps",
    "FlightResult": "results",
    "PlanResult": "results",
    "PlanMetrics": "results",
    "FlightMetrics": "world.records",
    "Passage": "world.records",
    "Contact": "world.records",
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "SwarmError": "errors",
    "UsageError": "errors",
    "export_crazyswarm": "fleet.crazyswarm",
}

__all__ = [
    "load_scenario",
    "design",
    "designed_toml",
    "fly",
    "plan",
    "sweep",
    "SweepResult",
    "FlightResult",
    "PlanResult",
    "PlanMetrics",
    "FlightMetrics",
    "Passage",
    "Contact",
    "Scenario",
    "ScenarioError",
    "SwarmError",
    "UsageError",
    "export_crazyswarm",
]


def __getattr__(name: str):
    if name in _NAMES:
        import importlib

        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'swarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
