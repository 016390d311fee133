"""1,000 drones: the swarm1000 scenario's formation and maneuver, a scene whose cost grows with N only."""

import time
import tomllib

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.distance import pdist

import swarm
from swarm.planning.targets import desired_positions
from swarm.scenario import ASSETS
from swarm.world.flightlog import nearest_distance
from swarm.world.passages import clearance_in_opening
from swarm.world.scene import REPLICATE_ABOVE, build_scene

SWARM1000 = ASSETS / "scenarios" / "swarm1000.toml"
DRONE = ASSETS / "quadrotor.xml"


@pytest.fixture(scope="module")
def sc():
    return swarm.load_scenario("swarm1000")


def crossing_clearances(sc) -> dict[str, np.ndarray]:
    """Each wall's clearance (m) of every agent's reference where it crosses the wall's plane."""
    t = np.arange(sc.t_start, sc.t_start + sc.duration, 0.01)
    p = sc.length_scale * desired_positions(sc.formation, sc.schedule, t, 0)[0] + [0, 0, sc.altitude]  # (T, n, 3)
    radius = swarm.world.drone.load_drone(sc.drone).radius
    out = {}
    for w in sc.corridor.walls:
        k = np.argmax(p[:, :, 0] >= w.x, axis=0)  # first sample at or past the plane, per agent
        assert np.all(p[k, np.arange(sc.formation.n), 0] >= w.x)  # every agent reaches the wall
        yz = p[k, np.arange(sc.formation.n), 1:]
        out[w.name] = np.array([clearance_in_opening(w, q, radius)[0] for q in yz])
    return out


def test_swarm1000_is_a_localizable_grid_of_1000_with_barycentric_sigma(sc):
    fm = sc.formation
    assert fm.n == 1000 and len(fm.leaders) == 8 and fm.localizable
    sigma = -fm.sigma_matrix
    assert sigma.min() >= -1e-9 and sigma.max() <= 1 + 1e-9
    assert_allclose(sigma.sum(axis=1), 1.0, atol=1e-9)
    assert_allclose(fm.omega_f @ fm.nominal, 0.0, atol=1e-9)  # eq. (root) for every follower


def test_the_designed_references_pass_both_openings_with_clearance(sc):
    for wall, c in crossing_clearances(sc).items():
        assert c.min() > 0.5, wall  # m: the design's 0.1 m margin plus its clearance of about 1 m


def test_the_nominal_shape_kept_hits_the_slit():
    tables = tomllib.loads(SWARM1000.read_text())
    keys = tables["maneuver"]["keyframe"]
    assert sum(k.get("shape") != "nominal" for k in keys) >= 2  # the design reshapes the formation
    for k in keys:
        k["shape"] = "nominal"
    sc = swarm.load_scenario(SWARM1000, overrides={"maneuver.keyframe": keys})
    c = crossing_clearances(sc)
    assert (c["slit-wall"] < 0).sum() >= 200  # the grid's top and bottom layers, at least, meet the wall
    assert (c["window-wall"] < 0).sum() >= 500


def test_a_replicated_swarm_is_the_attached_swarm_with_one_collision_box_per_drone():
    n = REPLICATE_ABOVE + 1
    pos = np.column_stack([2.0 * (np.arange(n) % 11), 2.0 * (np.arange(n) // 11), np.full(n, 3.0)])
    big = build_scene(None, DRONE, pos, visual=False)
    small = [build_scene(None, DRONE, pos[k:k + 1], visual=False, thrust_mode="wrench") for k in (0, n - 1)]
    m = big.model
    assert big.n_drones == n and m.body(f"d{n - 1}/f450").id == big.drone_bodies[-1]
    assert_array_equal(m.body_mass[big.drone_bodies], small[0].model.body_mass[small[0].drone_bodies][0])
    assert_allclose(m.body_inertia[big.drone_bodies], np.tile(small[0].model.body_inertia[small[0].drone_bodies], (n, 1)),
                    rtol=1e-6)
    assert_array_equal(m.qpos0[big.drone_qpos[-1]:big.drone_qpos[-1] + 3], pos[-1])  # exact start positions
    collide = (m.geom_contype > 0) | (m.geom_conaffinity > 0)
    assert_array_equal(np.bincount(big.geom_drone[collide & (big.geom_drone >= 0)], minlength=n), np.ones(n))
    # the box holds the drone's own collision geoms (their bounding boxes in the body frame)
    one = small[0].model
    own = [g for g in range(one.ngeom) if small[0].geom_drone[g] == 0 and one.geom_contype[g]]
    box = next(g for g in range(m.ngeom) if big.geom_drone[g] == 0 and m.geom_contype[g])
    for g in own:
        lo, hi = one.geom_pos[g] - one.geom_size[g], one.geom_pos[g] + one.geom_size[g]
        assert np.all(lo >= m.geom_pos[box] - m.geom_size[box] - 1e-12)
        assert np.all(hi <= m.geom_pos[box] + m.geom_size[box] + 1e-12)


def test_two_replicated_drones_that_touch_make_a_drone_contact_and_no_warning():
    n = REPLICATE_ABOVE + 1
    pos = np.column_stack([3.0 * np.arange(n), np.zeros(n), np.full(n, 3.0)])
    pos[1] = pos[0] + [0.5, 0.0, 0.0]  # boxes 0.57 m wide: they overlap
    scene = build_scene(None, DRONE, pos, visual=False)
    data = mujoco.MjData(scene.model)
    mujoco.mj_step(scene.model, data)
    pairs = {tuple(sorted(scene.geom_drone[[c.geom1, c.geom2]])) for c in data.contact[: data.ncon]}
    assert pairs == {(0, 1)}
    assert all(w.number == 0 for w in data.warning)


def test_the_1000_drone_scene_builds_within_ten_seconds(sc):
    start = swarm.build.start_positions(sc)
    t0 = time.perf_counter()
    scene = build_scene(sc.corridor, DRONE, start, sc.rates.physics_dt, visual=True)
    assert time.perf_counter() - t0 <= 10.0
    assert scene.n_drones == 1000 and scene.thrust_mode == "wrench"


@pytest.mark.parametrize("n", [2, 7, 33, 300])
def test_the_nearest_drone_distance_from_the_kd_tree_is_the_least_pair_distance(n):
    pos = np.random.default_rng(n).uniform(-5, 5, (n, 3))
    least = pdist(pos).min()
    assert nearest_distance(pos) == pytest.approx(least, rel=1e-12)
    for below in (0.5 * least, least, 2 * least):  # the running minimum: only closer pairs are searched
        assert nearest_distance(pos, below) == pytest.approx(min(below, least), rel=1e-12)
