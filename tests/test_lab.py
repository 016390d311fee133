"""The lab: the paper's formation by 7 Crazyflie 2.x drones in a 6 m x 4 m x 2.5 m arena.

Fast tests check the drone model's published figures and that lab.toml is the fleet design of
lab_design.toml; physics runs (``slow``, the lab flown once for the module) check what a lab
cares about: the nominal shape hits a gate, the designed run passes both gates with no contact,
every drone's reference keeps 1 m/s and 2 m/s^2, and 0.15 m of clearance to the gates and
between hulls holds, judged by a second computation from the log.
"""

import tomllib

import mujoco
import numpy as np
import pytest

import swarm
import swarm.fleet
from swarm.scenario import ASSETS, SCENARIO_DIR
from swarm.world.drone import load_drone

CRAZYFLIE_XML = ASSETS / "crazyflie.xml"
LAB_TOML = SCENARIO_DIR / "lab.toml"
G = 9.81
MAX_SPEED, MAX_ACCEL, CLEARANCE = 1.0, 2.0, 0.15  # the lab's limits: m/s, m/s^2, m


# ----------------------------------------------------------------------------- the drone
def test_the_crazyflie_model_carries_the_published_figures():
    """Foerster 2015: 28 g, inertia diag(16.6, 16.6, 29.3)e-6 kg m^2, 46 mm arms; 0.6 N of thrust."""
    d = load_drone(CRAZYFLIE_XML)
    assert d.convention == "thrust and moments"
    assert d.mass == pytest.approx(0.028) and 0.027 <= d.mass <= 0.034
    np.testing.assert_allclose(d.inertia, [16.6e-6, 16.6e-6, 29.3e-6], rtol=1e-9)
    assert d.max_thrust == pytest.approx(0.6)
    np.testing.assert_allclose(d.hover_ctrl, [0.028 * G, 0, 0, 0], atol=1e-12)
    model = mujoco.MjModel.from_xml_path(str(CRAZYFLIE_XML))
    rotors = [model.site(f"rotor{k}").pos for k in range(1, 5)]
    np.testing.assert_allclose([np.hypot(p[0], p[1]) for p in rotors], 0.046, atol=5e-4)  # motor to centre


def test_the_crazyflie_hovers_on_its_keyframe_without_warnings():
    model = mujoco.MjModel.from_xml_path(str(CRAZYFLIE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.keyframe("hover").id)
    for _ in range(500):  # 1 s
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos[:3], [0, 0, 0.1], atol=1e-9)
    assert sum(int(w.number) for w in data.warning) == 0
    geoms = [model.geom(g) for g in range(model.ngeom)]
    visual = [g for g in geoms if g.name != "hull"]
    assert all(g.contype[0] == 0 and g.conaffinity[0] == 0 for g in visual)  # only the hull collides


# ----------------------------------------------------------------------------- the scenario
def test_lab_toml_is_the_design_of_lab_design():
    """lab.toml holds the keyframes `swarm design` computes from lab_design.toml, within its max_speed
    and max_accel."""
    designed = swarm.design(swarm.load_scenario("lab_design", overrides={"name": "lab"}))
    shipped = swarm.load_scenario("lab")
    assert shipped.name == "lab" and shipped.drone == CRAZYFLIE_XML.resolve()
    assert shipped.duration == pytest.approx(designed.duration, rel=1e-6)
    a, b = designed.schedule.keyframes, shipped.schedule.keyframes
    assert len(a) == len(b) >= 6
    for ka, kb in zip(a, b):
        assert ka.t == pytest.approx(kb.t, rel=1e-6, abs=1e-9)
        np.testing.assert_allclose(ka.shape, kb.shape, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ka.velocity, kb.velocity, rtol=1e-6, atol=1e-9)
    # the arena's bounds and the two gates, the paper's formation and graph
    tables = tomllib.loads(LAB_TOML.read_text())
    arena = tables["world"]["corridor"]
    assert (arena["x_max"] - arena["x_min"], arena["width"], arena["height"], arena["ceiling"]) == (6.0, 4.0, 2.5, True)
    paper = tomllib.loads((SCENARIO_DIR / "paper.toml").read_text())["formation"]
    assert tables["formation"] == paper
    assert [w["thickness"] for w in arena["wall"]] == [0.02, 0.02]


def test_the_designed_references_keep_the_lab_limits_with_room():
    """The schedule the planner flies (followers converged), sampled every 5 ms: within 90 % of
    the lab's speed and acceleration, as designed."""
    from swarm.planning.targets import desired_positions
    sc = swarm.load_scenario("lab")
    t = np.arange(sc.t_start, sc.t_start + sc.duration, 0.005)
    d = sc.length_scale * desired_positions(sc.formation, sc.schedule, t, 2)
    assert np.linalg.norm(d[1], axis=-1).max() <= 0.9 * MAX_SPEED * (1 + 1e-3)
    assert np.linalg.norm(d[2], axis=-1).max() <= 0.9 * MAX_ACCEL * (1 + 1e-3)


def test_the_designs_speed_and_acceleration_caps_give_the_closed_form_durations():
    """The smoothstep of degree 9 peaks at s' = 2.4609375 (tau = 1/2): a speed change dv within an
    acceleration cap A lasts dv s'/A; a sideways move D from rest within a speed cap V lasts D s'/V
    (here longer than the acceleration cap's sqrt(D max|s''| / A)); at the speed cap along x no
    sideways move fits at all."""
    from swarm.planning.design import DroneLimits, _min_duration
    from swarm.planning.design.timing import _TAU
    from swarm.planning.maneuver import smoothstep
    s = smoothstep(4)
    deriv, caps = (s.deriv(1)(_TAU), s.deriv(2)(_TAU)), (0.9, 1.8, s(_TAU))
    env = DroneLimits(radius=0.06, max_thrust_accel=0.6 / 0.028, max_tilt_deg=70.0).envelope()
    at_rest = np.zeros((7, 3))
    h, why = _min_duration(at_rest, at_rest, 0.0, 0.5, env, deriv, caps)
    assert h == pytest.approx(0.5 * 2.4609375 / 1.8, rel=1e-6) and why == "acceleration"
    aside = at_rest + [0.0, 1.0, 0.0]
    h, why = _min_duration(at_rest, aside, 0.0, 0.0, env, deriv, caps)
    assert h == pytest.approx(2.4609375 / 0.9, rel=1e-6) and why == "speed"
    assert _min_duration(at_rest, aside, 0.0, 0.0, env, deriv)[0] < 1.0  # the drone alone allows far quicker
    assert _min_duration(at_rest, aside, 0.9, 0.9, env, deriv, caps) == (np.inf, "speed")


# ----------------------------------------------------------------------------- flights
@pytest.fixture(scope="module")
def lab():
    return swarm.fly(swarm.load_scenario("lab"))


@pytest.mark.slow
def test_the_nominal_shape_kept_hits_the_slit_gate(tmp_path):
    """Every keyframe's shape replaced by the nominal: the 0.45 m tall formation meets the 0.6 m
    slit's board (flown until the slit is behind)."""
    tables = tomllib.loads(LAB_TOML.read_text())
    keys = tables["maneuver"]["keyframe"]
    assert sum(k.get("shape") != "nominal" for k in keys) >= 2  # the design reshapes the formation
    for k in keys:
        k["shape"] = "nominal"
    overrides = {"duration": 9.0, "maneuver.keyframe": keys}
    res = swarm.fly(swarm.load_scenario(LAB_TOML, overrides=overrides))
    assert not res.success and not res.passage("slit").passed
    assert res.wall_contacts and {c.wall for c in res.wall_contacts} == {"slit-gate"}


@pytest.mark.slow
def test_the_designed_lab_passes_both_gates_with_no_contact(lab):
    assert lab.success
    assert lab.metrics.wall_contacts == 0 and lab.metrics.drone_contacts == 0
    for name in ("slit", "slot"):
        p = lab.passage(name)
        assert p.passed and p.through == tuple(range(7))
    assert lab.max_tracking_error < 0.01  # m: 1 cm of the 5 cm between the design's margin and the lab's


@pytest.mark.slow
def test_every_drones_reference_keeps_the_speed_and_acceleration_limits(lab):
    """From the log: the references' velocity (ref_vel) and the planner agents' acceleration state
    (plan_x[..., 2, :], exact, times the length scale), and the velocity's finite difference."""
    sc, log = lab.scenario, lab.log
    assert np.linalg.norm(log["ref_vel"], axis=-1).max() <= MAX_SPEED
    assert np.linalg.norm(sc.length_scale * log["plan_x"][:, :, 1], axis=-1).max() <= MAX_SPEED
    assert np.linalg.norm(sc.length_scale * log["plan_x"][:, :, 2], axis=-1).max() <= MAX_ACCEL
    acc = np.gradient(log["ref_vel"], log["t"], axis=0)
    assert np.linalg.norm(acc, axis=-1).max() <= MAX_ACCEL


@pytest.mark.slow
def test_the_clearances_hold_to_the_gates_and_between_hulls(lab):
    """0.15 m from every hull to the opening's edges while a drone is at a gate, and between hulls
    (bounding spheres), computed from the logged positions; the drones stay inside the arena."""
    sc, pos = lab.scenario, lab.log["pos"]
    drone = load_drone(sc.drone)
    for w in sc.corridor.walls:
        op = w.openings[0]
        assert op.angle_deg == 0.0
        near = np.abs(pos[..., 0] - w.x) <= w.thickness / 2 + drone.radius
        assert near.any(), w.name
        y, z = pos[..., 1][near], pos[..., 2][near]
        gap = np.minimum(op.width / 2 - np.abs(y - op.y), op.height / 2 - np.abs(z - op.z)) - drone.radius
        assert gap.min() >= CLEARANCE, (w.name, gap.min())
    i, j = np.triu_indices(pos.shape[1], 1)
    hulls = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1) - 2 * drone.bounding_radius
    assert hulls.min() >= CLEARANCE
    assert lab.min_wall_clearance >= CLEARANCE
    arena = sc.corridor
    assert arena.x_min < pos[..., 0].min() and pos[..., 0].max() < arena.x_max
    assert np.abs(pos[..., 1]).max() + drone.radius < arena.width / 2
    assert pos[..., 2].min() > drone.radius and pos[..., 2].max() + drone.radius < arena.height
