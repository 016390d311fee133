"""From a simulated maneuver to a real fleet: Crazyswarm2 trajectories, read back and flown again.

    sc = swarm.design(swarm.load_scenario("lab_design"))          # within the lab's max_speed, max_accel
    result = swarm.fly(swarm.load_scenario("lab"))
    paths = swarm.fleet.export_crazyswarm(result, "out/lab")   # cf1.csv.., crazyflies.yaml, fly.py
    trajs = swarm.fleet.read_crazyswarm("out/lab")             # checked, {"cf1": Trajectory, ...}
    feed = swarm.fleet.PolynomialFeed(sc, "out/lab")           # the loop's references from the files

Modules: ``lab`` (the drone class and its limits), ``polynomials`` (pure
numerics: fitting, evaluating), ``crazyswarm`` (the files), ``templates`` (crazyflies.yaml and
fly.py), ``feed`` (the physics loop's reference source).
"""

from .crazyswarm import HEADER, drone_names, export_crazyswarm, fit_run, read_crazyswarm, read_trajectory_csv
from .feed import PolynomialFeed
from .lab import CRAZYFLIE, DESIGN_SHARE, DroneClass
from .polynomials import MAX_PIECES, FitTolerance, Trajectory, fit_reference

__all__ = [
    "export_crazyswarm",
    "read_crazyswarm",
    "read_trajectory_csv",
    "fit_run",
    "PolynomialFeed",
    "Trajectory",
    "FitTolerance",
    "fit_reference",
    "DroneClass",
    "CRAZYFLIE",
    "DESIGN_SHARE",
    "HEADER",
    "MAX_PIECES",
    "drone_names",
]
