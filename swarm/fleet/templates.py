"""The two text files an export adds to the CSVs: Crazyswarm2's ``crazyflies.yaml`` and ``fly.py``.

``crazyflies.yaml`` follows Crazyswarm2's configuration layout (``crazyflie/config``): a
``robots`` map of name -> enabled, uri, initial_position, type, a ``robot_types`` entry for the
type, and ``all`` firmware parameters (the high-level commander, which flies uploaded
trajectories). The radio addresses follow the Crazyswarm convention 0xE7E7E7E7<X>, X the number
in hexadecimal; a lab sets its own channel. ``initial_position`` is where each drone sits on the
floor: below its start point, so that taking off straight up and going to the start cross no
other drone's path (the starts' horizontal positions are apart by the formation's spacing).
"""

from __future__ import annotations

import numpy as np

from .lab import DroneClass

__all__ = ["crazyflies_yaml", "fly_script"]

RADIO = "radio://0/80/2M/E7E7E7E7{:02X}"


def _number(v: float) -> str:
    return f"{float(v):.4f}".rstrip("0").rstrip(".") if abs(v) > 5e-5 else "0.0"


def crazyflies_yaml(names: list[str], starts: np.ndarray, fleet: DroneClass) -> str:
    """The configuration of drones ``names`` whose trajectories start at ``starts`` (N, 3) m."""
    lines = [
        f"# Crazyswarm2 configuration of {len(names)} {fleet.name} drones, written by swarm.fleet.export_crazyswarm.",
        "# Each drone sits on the floor below its trajectory's first point; set the uris to your radios.",
        "robots:",
    ]
    for i, (name, p) in enumerate(zip(names, starts)):
        lines += [
            f"  {name}:",
            "    enabled: true",
            f"    uri: {RADIO.format(i + 1)}",
            f"    initial_position: [{_number(p[0])}, {_number(p[1])}, 0.0]",
            f"    type: {fleet.robot_type}",
        ]
    lines += [
        "robot_types:",
        f"  {fleet.robot_type}:",
        "    motion_capture:",
        "      enabled: true",
        "      marker: default_single_marker",
        "      dynamics: default",
        "    big_quad: false",
        "    battery:",
        "      voltage_warning: 3.8  # V",
        "      voltage_critical: 3.7  # V",
        "all:",
        "  firmware_params:",
        "    commander:",
        "      enHighLevel: 1",
        "    stabilizer:",
        "      estimator: 2  # 2: Kalman",
        "      controller: 2  # 2: Mellinger",
    ]
    return "\n".join(lines) + "\n"


_FLY = '''#!/usr/bin/env python3
"""Fly {scenario!r} on {n} Crazyflies with Crazyswarm2 (written by swarm.fleet.export_crazyswarm).

Start the Crazyswarm2 server with this folder's crazyflies.yaml, then run: python3 fly.py
1. take off, 2. go to each trajectory's first point, 3. upload each drone's trajectory,
4. start them together (absolute positions in the arena's frame: relative=False), 5. land.
"""

from pathlib import Path

from crazyflie_py import Crazyswarm
from crazyflie_py.uav_trajectory import Trajectory

HERE = Path(__file__).resolve().parent
NAMES = {names!r}
TAKEOFF_HEIGHT = 0.5   # m, straight up from the floor
TAKEOFF_TIME = 2.5     # s
GOTO_TIME = 4.0        # s, from the take-off height to each trajectory's first point
DURATION = {duration:.3f}     # s, the longest trajectory
TIMESCALE = 1.0        # > 1 stretches the trajectories' time: slower, gentler first flights
LAND_TIME = 4.0        # s


def main():
    swarm = Crazyswarm()
    time_helper, allcfs = swarm.timeHelper, swarm.allcfs
    cfs = [allcfs.crazyfliesByName[name] for name in NAMES]
    trajectories = []
    for name in NAMES:
        traj = Trajectory()
        traj.loadcsv(HERE / f"{{name}}.csv")
        trajectories.append(traj)

    allcfs.takeoff(targetHeight=TAKEOFF_HEIGHT, duration=TAKEOFF_TIME)
    time_helper.sleep(TAKEOFF_TIME + 0.5)
    for cf, traj in zip(cfs, trajectories):
        cf.goTo(traj.eval(0.0).pos, 0.0, GOTO_TIME)
    time_helper.sleep(GOTO_TIME + 1.0)
    for cf, traj in zip(cfs, trajectories):
        cf.uploadTrajectory(0, 0, traj)
    time_helper.sleep(1.0)
    allcfs.startTrajectory(0, timescale=TIMESCALE, relative=False)
    time_helper.sleep(DURATION * TIMESCALE + 1.0)
    allcfs.land(targetHeight=0.03, duration=LAND_TIME)
    time_helper.sleep(LAND_TIME + 0.5)


if __name__ == "__main__":
    main()
'''


def fly_script(names: list[str], duration: float, scenario: str) -> str:
    """``fly.py`` for ``crazyflie_py``: the five steps above, for trajectories ``{name}.csv``."""
    return _FLY.format(scenario=scenario, n=len(names), names=list(names), duration=duration)
