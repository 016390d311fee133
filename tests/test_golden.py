"""Independent golden values: each expected value comes from a second method, never from the
code under test (scipy's null_space, Rotation, Slerp and Lyapunov solver, matplotlib's
point-in-polygon, brute-force distances, a relabelled formation)."""

import numpy as np
from numpy.testing import assert_allclose
import pytest
import scipy.linalg as sl
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath
from scipy.spatial.transform import Rotation, Slerp

from swarm.planning.dynamics import Integrator, design_gains
from swarm.planning.formation import displacement_weights, follower_matrix
from swarm.planning.maneuver import Keyframe, Schedule, rotation_from_rpy, smoothstep
from swarm.scenario import Corridor, Opening, Wall
from swarm.world.passages import clearance_in_opening
from swarm.world.walls import opening_polygon
from conftest import PAPER_NB, PAPER_R

coords = st.floats(-10, 10, allow_nan=False)


# ----------------------------------------------------------------------------- the weight rule
def _independent_weights(r, i, nb):
    """The documented rule from scratch: the all-ones vector projected onto the null space of
    [e_ij ...] (scipy's null_space), at unit norm, with a positive sum."""
    e = np.stack([r[i] - r[j] for j in nb], axis=1)
    basis = sl.null_space(e)
    w = basis @ np.linalg.lstsq(basis, np.ones(len(nb)), rcond=None)[0]
    w /= np.linalg.norm(w)
    return w if w.sum() > 0 else -w


@settings(max_examples=60, deadline=None)
@given(pts=st.lists(st.tuples(coords, coords, coords), min_size=7, max_size=7), perm_seed=st.integers(0, 10 ** 6))
def test_weights_are_the_projection_of_ones_onto_the_null_space(pts, perm_seed):
    r = np.array(pts)
    nb = [1, 2, 3, 4, 5, 6]  # six neighbours in 3-D: a 3-dimensional null space
    e = np.stack([r[0] - r[j] for j in nb], axis=1)
    assume(np.linalg.svd(e, compute_uv=False)[-1] > 1e-2)
    want = _independent_weights(r, 0, nb)
    got = displacement_weights(r, 0, nb)
    assume(abs(want.sum()) > 1e-3)  # the sum-zero case picks a basis vector by another rule
    np.testing.assert_allclose(got, want, atol=1e-9)
    # it maximises the sum (the diagonal of Omega_ff) among unit vectors of the null space
    rng = np.random.default_rng(perm_seed)
    basis = sl.null_space(e)
    for _ in range(20):
        v = basis @ rng.standard_normal(basis.shape[1])
        assert abs((v / np.linalg.norm(v)).sum()) <= got.sum() + 1e-9
    # the order of the neighbour list does not matter (no SVD-basis dependence)
    perm = rng.permutation(len(nb))
    again = displacement_weights(r, 0, [nb[k] for k in perm])
    np.testing.assert_allclose(again, got[perm], atol=1e-9)


def test_weight_rule_keeps_omega_ff_well_conditioned():
    """On the paper's formation with an over-determined follower (4 of 5 neighbours used), the
    projection rule gives cond(Omega_ff) near the paper's weights; the first null-space vector
    would not be basis-independent (checked above) and is worse here."""
    nb = dict(PAPER_NB)
    nb[4] = [0, 1, 2, 3, 5]
    fm = follower_matrix(PAPER_R, nb, [0, 1, 2, 3])
    first = sl.null_space(np.stack([PAPER_R[4] - PAPER_R[j] for j in nb[4]], axis=1))[:, 0]
    assert not np.allclose(np.abs(first), np.abs(fm.weights[4]))
    assert fm.condition < 50


# ----------------------------------------------------------------------------- rotations
@settings(max_examples=100, deadline=None)
@given(rpy=st.tuples(st.floats(-179, 179), st.floats(-89, 89), st.floats(-179, 179)))
def test_rpy_matches_scipy_extrinsic_xyz(rpy):
    want = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    np.testing.assert_allclose(rotation_from_rpy(*rpy), want, atol=1e-12)


def test_rpy_order_is_rz_ry_rx_not_another():
    q = rotation_from_rpy(30, 20, 40)
    other = Rotation.from_euler("XYZ", [30, 20, 40], degrees=True).as_matrix()  # intrinsic: Rx Ry Rz
    assert np.abs(q - other).max() > 0.05


@settings(max_examples=30, deadline=None)
@given(a=st.tuples(st.floats(-170, 170), st.floats(-80, 80), st.floats(-170, 170)),
       b=st.tuples(st.floats(-170, 170), st.floats(-80, 80), st.floats(-170, 170)), k=st.integers(1, 5))
def test_rotation_follows_the_so3_geodesic(a, b, k):
    qa, qb = rotation_from_rpy(*a), rotation_from_rpy(*b)
    assume(np.arccos(np.clip((np.trace(qa.T @ qb) - 1) / 2, -1, 1)) < np.pi - 1e-3)  # unique geodesic
    shape = PAPER_R[:4]
    sch = Schedule([Keyframe(0.0, 1.0, qa, np.zeros(3), shape), Keyframe(2.0, 1.0, qb, np.zeros(3), shape)],
                   np.zeros(3), smoothness=k)
    t = np.linspace(0, 2, 21)
    got = sch.broadcast(t, 0).rotation[0]
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([qa, qb]))
    want = slerp(np.clip(smoothstep(k)(t / 2), 0, 1)).as_matrix()
    # arccos of the trace resolves angles down to about 1e-8 rad: far below anything a maneuver asks
    np.testing.assert_allclose(got, want, atol=1e-7)


# ----------------------------------------------------------------------------- gains
@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
def test_h_and_p_are_the_lyapunov_solutions(m, paper_fm):
    """The LMIs are Lyapunov inequalities in H and P: with decay alpha > 0, (A + alpha I) has all
    its eigenvalues at +alpha, and every feasible H lies below the solution of the equation
    (A + aI)^T H + H (A + aI) = 2 C^T C (likewise P). Maximising the trace reaches it."""
    ag, alpha = Integrator.positions(m), 1.5
    g = design_gains(ag, paper_fm.omega_ff, paper_fm.sigma_matrix, decay=alpha, c2=10.0)
    A, B, C = ag.A, ag.B, ag.C
    shifted = A + alpha * np.eye(3 * m)
    H = sl.solve_continuous_lyapunov(shifted.T, 2 * C.T @ C)
    P = sl.solve_continuous_lyapunov(shifted, 2 * B @ B.T)
    np.testing.assert_allclose(g.H, H, rtol=0, atol=1e-5 * np.abs(H).max())
    np.testing.assert_allclose(g.P, P, rtol=0, atol=1e-5 * np.abs(P).max())
    L, K = -np.linalg.solve(H, C.T), -B.T @ np.linalg.inv(P)
    assert np.abs(g.L - L).max() <= 1e-2 * np.abs(L).max()
    assert np.abs(g.K - K).max() <= 1e-2 * np.abs(K).max()
    # the observer and the coupled loop are as fast as alpha promises (closed-loop poles <= -alpha)
    assert np.linalg.eigvals(A + g.L @ C).real.max() < -alpha + 1e-3
    assert np.linalg.eigvals(A + B @ g.K).real.max() < -alpha + 1e-3


# ----------------------------------------------------------------------------- openings
def _point_segment(p, a, b):
    d = b - a
    s = np.clip(np.dot(p - a, d) / np.dot(d, d), 0, 1)
    return np.linalg.norm(p - (a + s * d))


@settings(max_examples=300, deadline=None)
@given(w=st.floats(0.5, 12), h=st.floats(0.5, 8), ang=st.floats(-80, 80), y=st.floats(-6, 6), z=st.floats(2, 8),
       py=st.floats(-12, 12), pz=st.floats(-3, 13), radius=st.floats(0, 0.4))
def test_clearance_in_opening_matches_brute_force(w, h, ang, y, z, py, pz, radius):
    op = Opening("o", y=y, z=z, width=w, height=h, angle_deg=ang)
    wall = Wall("w", x=0.0, thickness=0.2, openings=(op,))
    c, s = np.cos(np.radians(ang)), np.sin(np.radians(ang))
    corners = np.array([[y + c * u - s * v, z + s * u + c * v]
                        for u, v in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))])
    p = np.array([py, pz])
    poly = MplPath(corners)
    edge = min(_point_segment(p, corners[k], corners[(k + 1) % 4]) for k in range(4))
    assume(edge > 1e-6)  # not on the outline itself
    clearance, name = clearance_in_opening(wall, p, radius)
    if poly.contains_point(p):
        assert name == "o" and clearance == pytest.approx(edge - radius, abs=1e-9)
    else:
        assert name is None and clearance == -np.inf


def test_a_point_above_the_opening_is_outside():
    """Within the opening's width but above its top edge: outside (the height is checked)."""
    op = Opening("slit", y=0.0, z=1.5, width=14.0, height=1.2, angle_deg=0.0)
    wall = Wall("w", x=0.0, thickness=0.3, openings=(op,))
    assert clearance_in_opening(wall, np.array([0.0, 2.2]), 0.3) == (-np.inf, None)
    assert clearance_in_opening(wall, np.array([0.0, 0.8]), 0.3) == (-np.inf, None)
    assert clearance_in_opening(wall, np.array([0.0, 1.5]), 0.3)[1] == "slit"


WALLS = {
    "slot 30 deg": (Opening("slot", y=0.5, z=4.0, width=8.0, height=1.2, angle_deg=30.0),),
    "slot -45 deg": (Opening("slot", y=0.5, z=4.0, width=8.0, height=1.2, angle_deg=-45.0),),
    "slot 12 deg": (Opening("slot", y=0.5, z=4.0, width=8.0, height=1.2, angle_deg=12.0),),
    "two holes": (Opening("a", y=-4.0, z=4.0, width=5.0, height=1.2, angle_deg=-45.0),
                  Opening("b", y=3.0, z=5.0, width=4.0, height=2.0, angle_deg=12.0)),
    "overlapping holes": (Opening("a", y=0.0, z=4.0, width=6.0, height=1.5, angle_deg=20.0),
                          Opening("b", y=1.0, z=4.5, width=4.0, height=2.0, angle_deg=-35.0)),
    "past the edges": (Opening("edge", y=9.0, z=0.5, width=6.0, height=3.0, angle_deg=40.0),
                       Opening("top", y=-5.0, z=10.5, width=3.0, height=3.0, angle_deg=0.0)),
    "tilted past the top": (Opening("t", y=0.0, z=11.5, width=6.0, height=2.0, angle_deg=20.0),),  # its lower edge meets the top
}


def test_corridor_sides_ceiling_and_floor_bound_it_from_x_min_to_x_max():
    """MuJoCo ray casts from inside an off-centre corridor (x from 2 to 30): the side walls at
    y = +-width/2 and the ceiling at its height from x_min to x_max, nothing beside it outside
    that span; the floor under it."""
    import mujoco
    from swarm.scenario import ASSETS
    from swarm.world.scene import build_scene
    corridor = Corridor(width=6.0, height=4.0, x_min=2.0, x_max=30.0, ceiling=True,
                        walls=(Wall("w", x=10.0, thickness=0.3, openings=(Opening("o", y=0.0, z=2.0, width=2.0, height=2.0, angle_deg=0.0),)),))
    scene = build_scene(corridor, ASSETS / "quadrotor.xml", np.array([[0.0, 0.0, 20.0]]), 0.002)
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    gid = np.zeros(1, np.int32)

    def ray(p, v):
        dist = mujoco.mj_ray(m, d, np.array(p, float), np.array(v, float), None, 1, -1, gid)
        return dist, (m.geom(int(gid[0])).name if dist >= 0 else None)
    for x in (2.05, 6.0, 20.0, 29.95):
        for z in (0.02, 1.0, 3.98):  # the sides reach the floor and the ceiling
            for v, name, want in (((0, 1, 0), "corridor:left", 3.0), ((0, -1, 0), "corridor:right", 3.0),
                                  ((0, 0, 1), "corridor:ceiling", 4.0 - z), ((0, 0, -1), "corridor:floor", z)):
                dist, hit = ray((x, 0.0, z), v)
                assert hit == name and dist == pytest.approx(want, abs=1e-9), (x, z, v, hit, dist)
    # a contact with them is named after them
    names = {m.geom(g).name: w for g, w in scene.wall_of_geom.items()}
    assert {k: v for k, v in names.items() if k.startswith("corridor:")} == {
        "corridor:left": "left-wall", "corridor:right": "right-wall", "corridor:ceiling": "ceiling"}
    for x in (1.95, 30.05):
        for v in ((0, 1, 0), (0, -1, 0), (0, 0, 1)):
            assert ray((x, 0.0, 1.0), v)[1] is None, (x, v)


@pytest.mark.parametrize("name", list(WALLS))
def test_physical_hole_is_the_declared_one(name):
    """MuJoCo's own ray casts through the compiled wall (boxes and prisms) hit it at every point
    of the wall plane outside the declared openings and pass at every point inside them, for
    rotated, several, overlapping and clipped openings (point-in-polygon by matplotlib). MuJoCo
    keeps mesh vertices in single precision: a prism's edge is exact to about a micron."""
    import mujoco
    from swarm.scenario import ASSETS
    from swarm.world.scene import build_scene
    ops = WALLS[name]
    corridor = Corridor(width=20.0, height=11.0, x_min=-5.0, x_max=5.0, ceiling=False,
                        walls=(Wall("w", x=0.0, thickness=0.3, openings=ops),))
    scene = build_scene(corridor, ASSETS / "quadrotor.xml", np.array([[-4.0, 0.0, 20.0]]), 0.002)
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-9.999, 9.999, 6000), rng.uniform(0.001, 10.999, 6000)])
    inside = np.zeros(len(pts), bool)
    for op in ops:
        inside |= MplPath(opening_polygon(op)).contains_points(pts)
    group0, gid = np.array([1, 0, 0, 0, 0, 0], np.uint8), np.zeros(1, np.int32)  # the collision geoms
    hit = np.zeros(len(pts), bool)
    for k, (y, z) in enumerate(pts):
        dist = mujoco.mj_ray(m, d, np.array([-1.0, y, z]), np.array([1.0, 0.0, 0.0]), group0, 1, -1, gid)
        hit[k] = dist >= 0 and m.geom(int(gid[0])).name.startswith("wall:w:")
        if hit[k]:
            assert abs(dist - (1.0 - 0.15)) < 1e-6  # on the wall's face (prism vertices are float32 in MuJoCo)
    assert inside.any() and (~inside).any()
    assert hit[~inside].all(), f"{(~inside & ~hit).sum()} points outside the openings are open"
    assert not hit[inside].any(), f"{(inside & hit).sum()} points inside the openings are blocked"
    # and the pieces fill exactly the corridor's cross-section and the wall's thickness, no more
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in (g for g in range(m.ngeom) if m.geom(g).name.startswith("wall:w:")):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:  # a prism: its vertices
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k]:m.mesh_vertadr[k] + m.mesh_vertnum[k]]
        else:  # a box: its corners
            v = np.array(np.meshgrid(*[[-h, h] for h in m.geom_size[g]])).reshape(3, -1).T
        pts3 = d.geom_xpos[g] + v @ d.geom_xmat[g].reshape(3, 3).T
        lo, hi = np.minimum(lo, pts3.min(0)), np.maximum(hi, pts3.max(0))
    np.testing.assert_allclose(np.r_[lo, hi], [-0.15, -10.0, 0.0, 0.15, 10.0, 11.0], atol=1e-6)
    # the openings' frames (drawn on the outline, outside the collision group the rays see)
    # collide with nothing: a drone brushing an opening's edge meets the wall, not its frame
    frames = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and m.geom_group[g] == 1]
    assert len(frames) == 4 * len(ops)
    assert all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in frames)


def _edges(poly):
    return [(poly[k], poly[(k + 1) % 4]) for k in range(4)]


def test_opening_corners_by_hand_and_by_scipy():
    """A 90 deg opening's corners by hand; a 30 deg one's by scipy's Rotation about the wall's
    normal (x), counter-clockwise in the (y, z) plane."""
    poly = opening_polygon(Opening("o", y=1.0, z=4.0, width=4.0, height=2.0, angle_deg=90.0))
    assert_allclose(poly, [[2, 2], [2, 6], [0, 6], [0, 2]], atol=1e-12)
    op = Opening("o", y=-0.5, z=3.0, width=5.0, height=1.2, angle_deg=30.0)
    local = np.array([[0, -2.5, -0.6], [0, 2.5, -0.6], [0, 2.5, 0.6], [0, -2.5, 0.6]])
    want = Rotation.from_euler("x", 30, degrees=True).apply(local)[:, 1:] + [-0.5, 3.0]
    assert_allclose(opening_polygon(op), want, atol=1e-12)


def test_the_tilted_slot_is_six_pieces():
    """The README's count: the paper's 30 deg slot wall is 2 boxes and 4 prisms (the pieces of a
    slab continue into the next one's where they lie on the same lines)."""
    from swarm import scenario
    from swarm.world.walls import wall_pieces
    sc = scenario.load("paper")
    c = sc.corridor
    slot = next(w for w in c.walls if w.name == "slot-wall")
    pieces = wall_pieces(slot, -c.width / 2, c.width / 2, c.height)
    assert len(pieces) == 6 and sum(p.flat for p in pieces) == 2


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-9, 9), st.floats(0, 11), st.floats(0.3, 8), st.floats(0.3, 5),
                          st.floats(-80, 80)), min_size=0, max_size=3))
def test_wall_pieces_cover_exactly_the_wall_less_its_openings(raw):
    """Any openings (rotated, overlapping, past the edges): the pieces are convex, do not overlap,
    and cover the wall plane's points outside every opening and none inside one."""
    from swarm.world.walls import wall_pieces
    ops = tuple(Opening(f"o{k}", y=y, z=z, width=w, height=h, angle_deg=a) for k, (y, z, w, h, a) in enumerate(raw))
    pieces = wall_pieces(Wall("w", x=0.0, thickness=0.3, openings=ops), -10.0, 10.0, 11.0)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-10, 10, 3000), rng.uniform(0, 11, 3000)])
    inside = np.zeros(len(pts), bool)
    for op in ops:
        inside |= MplPath(opening_polygon(op)).contains_points(pts)
    count = np.zeros(len(pts), int)
    for p in pieces:
        c = p.corners()
        e = np.roll(c, -1, axis=0) - c
        assert np.all(e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0] >= -1e-9)  # convex
        count += MplPath(c).contains_points(pts)
    # a point within a micron of an edge may fall either way
    near = np.zeros(len(pts), bool)
    for op in ops:
        for a, b in _edges(opening_polygon(op)):
            t = np.clip((pts - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            near |= np.linalg.norm(pts - (a + t[:, None] * (b - a)), axis=1) < 1e-6
    assert np.all(count[~inside & ~near] == 1), "outside the openings: covered by exactly one piece"
    assert np.all(count[inside & ~near] == 0), "inside an opening: no piece"


# ----------------------------------------------------------------------------- relabelling
@pytest.mark.parametrize("law", ["follower1", "follower"])
def test_relabelled_agents_give_permuted_states(law):
    """Leaders not at 0..n_l-1: the planner's outputs come back in the caller's order."""
    from swarm.planning.planner import Planner, PlannerConfig
    perm = np.array([4, 5, 6, 0, 1, 2, 3])  # new index k holds old agent perm[k]: leaders are 3..6
    inv = np.argsort(perm)
    nb_new = {int(inv[i]): [int(inv[j]) for j in js] for i, js in PAPER_NB.items()}
    fm_a = follower_matrix(PAPER_R, PAPER_NB, [0, 1, 2, 3])
    fm_b = follower_matrix(PAPER_R[perm], nb_new, [3, 4, 5, 6])
    ag = Integrator.positions(3)
    flat = np.array([[6, 0, -2], [0, 0, -2], [0, 6, -2], [0, -6, -2]], float)
    keys = [Keyframe(0.0, 1.0, np.eye(3), np.zeros(3), PAPER_R[:4]), Keyframe(2.0, 0.8, np.eye(3), np.array([1.0, 0, 0]), flat)]
    sch = Schedule(keys, np.zeros(3), smoothness=3)
    rng = np.random.default_rng(3)
    x0 = np.hstack([PAPER_R, np.zeros((7, 6))]) + 0.3 * rng.standard_normal((7, 9))
    out = []
    for fm, x in ((fm_a, x0), (fm_b, x0[perm])):
        g = design_gains(ag, fm.omega_ff, fm.sigma_matrix, decay=1.5, c2=20.0, law=law)
        pl = Planner(fm, ag, g, sch, x, PlannerConfig(law=law, dt=2e-3))
        out.append(pl.simulate(3.0, log_every=100)[:3][1])
    a, b = out
    np.testing.assert_allclose(b, a[:, perm], atol=1e-9)
    assert np.abs(a[-1] - a[0]).max() > 0.5  # they moved


# ----------------------------------------------------------------------------- verdicts
def test_wall_plane_crossings_by_hand():
    """The loop's crossing check, one physics step: a drone crosses a wall's plane when it was
    before it and is now at or past it (prev < x_wall <= x); touching the plane and leaving it
    again, or going back through it, is no crossing; each drone's saturated steps are counted."""
    from swarm.world.loop import _crossed
    qpos = np.array([9.0, 1.0, 9.0, 1.5, 9.0, 2.5, 0.5])  # drone i's x at qpos[2 i + 1]; the last drone at 6
    qpx = np.array([1, 3, 5, 6], dtype=np.int64)
    prev = np.array([0.5, 1.0, 1.5, 2.5])
    walls = np.array([1.0, 2.0])
    hit = np.ones((2, 4), dtype=np.bool_)  # stale flags from an earlier step are overwritten
    sat, steps = np.array([True, False, True, False]), np.array([3, 0, 0, 7], dtype=np.int64)
    assert _crossed(qpos, qpx, prev, walls, hit, sat, steps)
    assert hit.tolist() == [[True, False, False, False],   # drone 0 reaches x = 1 exactly; drone 1 left it
                            [False, False, True, False]]   # drone 2 passes x = 2; drone 3 goes back past both
    assert prev.tolist() == [1.0, 1.5, 2.5, 0.5] and steps.tolist() == [4, 0, 1, 7]
    assert not _crossed(qpos, qpx, prev, walls, hit, sat, steps)  # no move: no crossing
    assert not hit.any() and steps.tolist() == [5, 0, 2, 7]


def test_passage_verdicts_by_hand():
    """Hand-written verdicts: drone 0 through the slit, 1 through the window, 2 crossed the plane
    outside both, 3 never crossed; a single-opening wall reports every crossing time."""
    two = Wall("two", x=0.0, thickness=0.2, openings=(Opening("slit", 0, 1, 4, 1, 0), Opening("window", 3, 5, 1, 1, 0)))
    one = Wall("one", x=9.0, thickness=0.2, openings=(Opening("gap", 0, 1, 4, 1, 0),))
    from swarm.world.passages import passage_verdicts
    from swarm.world.records import as_json
    times = {"two": [1.234567, 2.5, 3.0, None], "one": [4.0, 4.123456, 4.5, 4.75]}
    through = {"two": ["slit", "window", None, None], "one": ["gap", "gap", None, "gap"]}
    slit, window, gap = (as_json(p) for p in passage_verdicts([two, one], times, through, 4))
    assert slit["passed"] is False and slit["missed_by"] == [2, 3] == window["missed_by"]
    assert slit["through"] == [0] and window["through"] == [1]
    assert slit["crossing_times_s"] == [1.2346, None, None, None]
    assert window["crossing_times_s"] == [None, 2.5, None, None]
    assert gap["through"] == [0, 1, 3] and gap["missed_by"] == [2] and not gap["passed"]
    assert gap["crossing_times_s"] == [4.0, 4.1235, 4.5, 4.75]  # every crossing, inside or not
    ok = as_json(passage_verdicts([one], {"one": [1.0, 2.0]}, {"one": ["gap", "gap"]}, 2)[0])
    assert ok["passed"] and ok["missed_by"] == []
