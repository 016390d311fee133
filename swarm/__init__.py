"""swarm: formation maneuver control (Fang & Xie) flown by MuJoCo quadrotors.

Layers (each module one concern):
  formation, maneuver, dynamics, planner  - the paper's method, pure numerics;
  scenario                                - TOML scenario files -> frozen dataclasses;
  drone, scene, tracker, sim              - MuJoCo world, trackers and the physics loop;
  render, plots                           - off-screen video and figures;
  cli                                     - the `swarm` command.
"""

__version__ = "0.1.0"
