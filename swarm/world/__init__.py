"""The MuJoCo world: drone models, the generated corridor, trackers and the physics loop.

corridor     the corridor's walls and openings, as data
walls        each wall cut into boxes around its openings
drone        a quadrotor MJCF read into mass, inertia, allocation and thrust limits
scene        the corridor and the swarm built with MjSpec
state        where the drones' states sit in MuJoCo's arrays
tracker      the cascaded position/attitude tracker (compiled, vectorised over drones)
references   the drones' references between planner steps
feed         the planner run ahead of the physics, one interval per planner step
disturbance  wind, motor lag and faults, and their configuration
preflight    what a scenario must satisfy before it flies
loop         the physics loop: references -> trackers -> mj_step
flightlog    what the loop records every logged step
passages     passage verdicts: crossings and clearance in the openings
records      the verdicts, contacts and metrics as typed records
metrics      a run's metrics from its log
mjwarnings   MuJoCo's warnings, caught and reported in one line
single       one drone on a test reference (``swarm track``)
"""
