"""1,000 drones: the swarm1000 scenario's formation and maneuver, a scene whose cost grows with N only."""

import time
import tomllib

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.distance import pdist

import swarm
from swarm.nearby import ALL_PAIRS, close_pairs, nearest_distance, nearest_distances
from swarm.planning.targets import desired_positions
from swarm.scenario import ASSETS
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
def test_the_nearest_drone_distance_pair_by_pair_or_from_the_kd_tree_is_the_least_pair_distance(n):
    pos = np.random.default_rng(n).uniform(-5, 5, (n, 3))
    least = pdist(pos).min()
    assert nearest_distance(pos) == pytest.approx(least, rel=1e-12)
    for below in (0.5 * least, least, 2 * least):  # the running minimum: only closer pairs are searched
        assert nearest_distance(pos, below) == pytest.approx(min(below, least), rel=1e-12)
    # a run's frames: the least of every frame's least, to the bit, as the frames one at a time
    frames = np.random.default_rng(n + 1).uniform(-5, 5, (40, n, 3))
    one_by_one = min(nearest_distance(f) for f in frames)
    assert nearest_distances(frames) == one_by_one == min(pdist(f).min() for f in frames)


def test_a_replicated_drone_is_drawn_as_one_mesh_per_colour_covering_its_visual_geoms():
    """The 1,000-drone frame's lever: a drone's 9 visual geoms and 5 visible sites become one mesh
    per colour (6), each spanning what the geoms of that colour spanned; mass and inertia unchanged."""
    from swarm.world.replicas import HIDDEN_GROUP, one_mesh_per_colour

    spec = mujoco.MjSpec.from_file(str(DRONE))
    before = spec.compile()
    one_mesh_per_colour(spec)
    after = spec.compile()
    for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        assert_array_equal(getattr(after, f), getattr(before, f))
    drawn = [g for g in range(after.ngeom) if after.geom_group[g] < 3]
    assert len(drawn) == 6 and all(after.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH for g in drawn)
    assert (after.site_group == HIDDEN_GROUP).all() and after.nsite == before.nsite  # the rotor sites stay
    d0, d1 = mujoco.MjData(before), mujoco.MjData(after)
    mujoco.mj_forward(before, d0)
    mujoco.mj_forward(after, d1)

    def colour(m, g):
        return tuple(np.round(m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g], 6))

    T = mujoco.mjtGeom

    def area(kind, size):  # m^2 of a primitive of half-sizes ``size``
        r, h = size[0], size[1]
        return {int(T.mjGEOM_BOX): 8 * (size[0] * size[1] + size[1] * size[2] + size[2] * size[0]),
                int(T.mjGEOM_CYLINDER): 2 * np.pi * r * r + 4 * np.pi * r * h,
                int(T.mjGEOM_CAPSULE): 4 * np.pi * r * r + 4 * np.pi * r * h,
                int(T.mjGEOM_SPHERE): 4 * np.pi * r * r}[int(kind)]

    for g in drawn:  # each mesh: inside its colour's old shapes, with their surface area
        mesh = after.geom_dataid[g]
        v = after.mesh_vert[after.mesh_vertadr[mesh]:after.mesh_vertadr[mesh] + after.mesh_vertnum[mesh]]
        f = after.mesh_face[after.mesh_faceadr[mesh]:after.mesh_faceadr[mesh] + after.mesh_facenum[mesh]]
        world = d1.geom_xpos[g] + v @ d1.geom_xmat[g].reshape(3, 3).T
        tri = world[f]
        mesh_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        old = [(before.geom_type[h], before.geom_size[h], d0.geom_xpos[h], d0.geom_xmat[h]) for h in range(before.ngeom)
               if before.geom_group[h] < 3 and colour(before, h) == colour(after, g)]
        old += [(before.site_type[k], before.site_size[k], d0.site_xpos[k], d0.site_xmat[k]) for k in range(before.nsite)
                if tuple(np.round(before.site_rgba[k], 6)) == colour(after, g)]
        assert old
        assert mesh_area == pytest.approx(sum(area(k, sz) for k, sz, _, _ in old), rel=0.05)
        inside = np.zeros(len(world), bool)
        for kind, size, centre, xmat in old:  # each vertex lies on one of the old shapes (to 1 um)
            local = (world - centre) @ xmat.reshape(3, 3)
            kind = int(kind)
            if kind == T.mjGEOM_BOX:
                inside |= (np.abs(local) <= size + 1e-6).all(axis=1)
            elif kind == T.mjGEOM_SPHERE:
                inside |= np.linalg.norm(local, axis=1) <= size[0] + 1e-6
            else:  # cylinder; capsule: within r of its axis segment
                z = np.clip(local[:, 2], -size[1], size[1]) if kind == T.mjGEOM_CAPSULE else 0 * local[:, 2]
                rad = np.linalg.norm(local - np.column_stack([0 * z, 0 * z, z]), axis=1) if kind == T.mjGEOM_CAPSULE \
                    else np.linalg.norm(local[:, :2], axis=1)
                inside |= (rad <= size[0] + 1e-6) & (np.abs(local[:, 2]) <= size[1] + (size[0] if kind == T.mjGEOM_CAPSULE else 0) + 1e-6)
        assert inside.all()


def test_a_drawn_replicated_swarm_flies_as_the_undrawn_one():
    n = REPLICATE_ABOVE + 1
    pos = np.column_stack([2.0 * (np.arange(n) % 11), 2.0 * (np.arange(n) // 11), np.full(n, 3.0)])
    runs = []
    for visual in (False, True):
        scene = build_scene(None, DRONE, pos, visual=visual)
        m, d = scene.model, mujoco.MjData(scene.model)
        d.xfrc_applied[scene.drone_bodies] = [2.0, -1.0, 6.0, 0.01, -0.02, 0.005]  # N and N m: mass and inertia matter
        for _ in range(200):
            mujoco.mj_step(m, d)
        runs.append(np.concatenate([d.qpos[scene.drone_qpos[i]:scene.drone_qpos[i] + 7] for i in range(n)]))
        if visual:
            assert m.ngeom < 7 * n + 20  # a few meshes per drone, not its dozen primitives
    assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("visual", [False, True])
def test_a_replicated_drone_with_mesh_files_in_its_own_folder_builds(tmp_path, visual):
    """A Menagerie-style drone: its meshes in a folder beside it (``meshdir``), read relative to the
    drone file, not to where the swarm is built; the drawn meshes keep their colours."""
    import trimesh

    (tmp_path / "assets").mkdir()
    trimesh.creation.box(extents=(0.14, 0.14, 0.04)).export(tmp_path / "assets" / "plate.obj")
    text = DRONE.read_text()
    text = text.replace('<compiler autolimits="true" angle="radian"/>',
                        '<compiler autolimits="true" angle="radian" meshdir="assets"/>')
    text = text.replace('<material name="frame"', '<mesh name="plate" file="plate.obj"/>\n    <material name="frame"')
    text = text.replace('<geom name="plate" class="visual" type="box" size="0.07 0.07 0.02" material="frame"/>',
                        '<geom name="plate" class="visual" type="mesh" mesh="plate" material="frame" rgba="0 1 0 1"/>')
    assert 'mesh="plate"' in text and 'meshdir="assets"' in text
    drone = tmp_path / "drone.xml"
    drone.write_text(text)
    n = REPLICATE_ABOVE + 1
    pos = np.column_stack([2.0 * (np.arange(n) % 11), 2.0 * (np.arange(n) // 11), np.full(n, 3.0)])
    scene = build_scene(None, drone, pos, visual=visual)
    m = scene.model
    assert scene.n_drones == n
    if visual:  # the plate's own rgba (green) over its material's: one mesh of that colour per drone
        drawn = (m.geom_group < 3) & (scene.geom_drone == 0)
        colours = {tuple(np.round(m.geom_rgba[g], 3)) for g in np.flatnonzero(drawn)}
        assert (0.0, 1.0, 0.0, 1.0) in colours


@pytest.mark.parametrize("n", [1, 2, 7, ALL_PAIRS, ALL_PAIRS + 1, 300])
def test_the_close_pairs_pair_by_pair_and_from_the_kd_tree_are_the_pairs_within_the_distance(n):
    """Both ways give every pair (i < j) within r and no other, sorted: the first pair a check
    reports is the same either way."""
    pos = np.random.default_rng(n).uniform(-2, 2, (n, 3))
    r = 1.0
    want = [(i, j) for i in range(n) for j in range(i + 1, n) if np.linalg.norm(pos[i] - pos[j]) <= r]
    got = close_pairs(pos, r)
    assert got.dtype == np.int64 and got.shape == (len(want), 2)
    assert [tuple(p) for p in got] == want
