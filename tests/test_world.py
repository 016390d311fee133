"""Physics in the loop: the drone models (both MuJoCo conventions, unnamed elements), the
trackers, unfit models, the drone file's options in the world, the corridor."""

import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

import swarm
from swarm.world.drone import DroneModelError, load_drone
from swarm.world.scene import build_scene
from swarm.build import make_sim
from swarm.world.single import fly_single

ROOT = Path(__file__).resolve().parent.parent
F450 = ROOT / "assets" / "quadrotor.xml"
Q550 = ROOT / "tests" / "fixtures" / "quad550.xml"
UNNAMED = ROOT / "tests" / "fixtures" / "quad_unnamed.xml"  # the F450 without names
CF2 = ROOT / "tests" / "fixtures" / "cf2_like.xml"          # thrust-and-moments convention
PER_ROTOR = [F450, Q550, UNNAMED]
PER_ROTOR_IDS = ["f450", "quad550", "unnamed"]
ALL = PER_ROTOR + [CF2]
ALL_IDS = PER_ROTOR_IDS + ["cf2_like"]


def test_model_compiles_and_steps_without_warnings():
    m = mujoco.MjModel.from_xml_path(str(F450))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("hover").id)
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)
    np.testing.assert_allclose(d.qvel, 0, atol=1e-9)  # the hover keyframe's thrust holds it


def test_allocation_read_from_the_model():
    dm = load_drone(F450)
    assert dm.mass == pytest.approx(0.468)
    np.testing.assert_allclose(dm.allocation[0], 1)
    np.testing.assert_allclose(np.abs(dm.allocation[1:3]), 0.159, atol=1e-12)
    np.testing.assert_allclose(np.abs(dm.allocation[3]), 0.0383)
    assert load_drone(Q550).arm_length == pytest.approx(0.212 * np.sqrt(2), rel=1e-6)


@pytest.mark.parametrize("path", ALL, ids=ALL_IDS)
def test_hover_holds_within_1cm(path):
    met, _ = fly_single(path, "hover", 0, 5.0)
    assert met["max_error_m"] < 0.01 and met["mujoco_warnings"] == 0


@pytest.mark.parametrize("path", ALL, ids=ALL_IDS)
def test_step_settles_within_2s_with_small_overshoot(path):
    _, log = fly_single(path, "step", 0, 4.0)
    t, x = log["t"], log["pos"][:, 0]
    after = t >= 1.0
    overshoot = x[after].max() - 1.0
    assert overshoot < 0.2
    settled = t >= 3.0  # 2 s after the step
    assert np.abs(x[settled] - 1.0).max() < 0.05


@pytest.mark.parametrize("path", PER_ROTOR, ids=PER_ROTOR_IDS)
def test_figure8_at_3ms_rms_under_5cm(path):
    met, log = fly_single(path, "figure8", 3.0, 12.0)
    assert met["rms_error_m"] < 0.05
    # measured 1.49 cm (F450, quad550): 3 cm is twice that; without the jerk feed-forward it is 6.4 cm
    assert met["rms_error_m"] < 0.03
    assert np.linalg.norm(log["vel"], axis=1).max() > 2.5  # it really flew fast


def _kick(path):
    """0.1 s of a violent pitch (and roll) kick: full thrust on the two front rotors and none on
    the rear ones; or, thrust and moments, full thrust and full roll and pitch moments."""
    dm = load_drone(path)
    hi = dm.ctrl_max
    if dm.convention == "per rotor":
        return np.array([hi[0], hi[1], 0.0, 0.0])
    return np.array([hi[0], hi[1], hi[2], 0.0])


@pytest.mark.parametrize("path", ALL, ids=ALL_IDS)
def test_saturation_gives_no_nan_and_recovers(path):
    met, log = fly_single(path, "hover", 0, 5.0, start_ctrl=_kick(path))
    assert met["finite"]
    err = np.linalg.norm(log["pos"] - log["ref"], axis=1)
    assert err[log["t"] > 4.0].max() < 0.05
    assert met["saturation_fraction"] > 0


def _write(tmp_path, text, name="bad.xml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('<motor name="thrust4" class="thrust" site="rotor4" gear="0 0 1 0 0 -0.0383"/>', "")
              .replace(' ctrl="1.14777 1.14777 1.14777 1.14777"', ""),
     "expected four motor actuators"),
    (lambda s: s.replace('<freejoint name="root"/>', "").replace('qpos="0 0 0.1 1 0 0 0" ', ""),
     "expected exactly one body with a free joint"),
    (lambda s: s.replace('pos="0.159 0.159 0.025"/>', 'pos="0.159 -0.159 0.025"/>')
              .replace('pos="-0.159 -0.159 0.025"/>', 'pos="-0.159 0.159 0.025"/>'), "cannot produce independent"),
    (lambda s: s.replace('gear="0 0 1 0 0 0.0383"', 'gear="1 0 0 0 0 0.0383"'), "expected \\(0 0 1 0 0 \\+-k\\)"),
])
def test_unfit_models_are_refused(tmp_path, edit, match):
    bad = _write(tmp_path, edit(F450.read_text()))
    with pytest.raises(DroneModelError, match=match):
        load_drone(bad)


def test_scene_has_corridor_cameras_and_named_drones():
    from swarm import scenario
    from swarm.build import start_positions
    sc = scenario.load("paper")
    scene = build_scene(sc.corridor, F450, start_positions(sc))
    m = scene.model
    for cam in ("chase", "side", "top"):
        assert m.camera(cam).id >= 0
    assert m.vis.global_.offwidth == 1920 and m.vis.global_.offheight == 1080
    assert scene.n_drones == 7 and m.nu == 28
    assert {"slit-wall", "window-wall", "slot-wall"} <= set(scene.wall_of_geom.values())
    assert m.actuator(int(scene.actuators[3, 0])).name == "d3/thrust1"


def test_a_single_flights_metrics_are_its_logs():
    """swarm track's metrics from its own log: the RMS and max error after the first second (the
    whole hover), the max tilt, which is the one the reference's acceleration asks for
    (atan(|a_h| / (g + a_z)); measured within 3.1 deg of it on the 3 m/s figure-8, tilting to
    44 deg), a saturated share (measured 2.3 %), the drone file, and a real-time factor no
    larger than the test's own clock allows."""
    from swarm.world.tracker import test_reference
    t0 = time.perf_counter()
    m, log = fly_single(F450, "figure8", 3.0, 4.0)
    elapsed = time.perf_counter() - t0
    err = np.linalg.norm(log["pos"] - log["ref"], axis=1)
    after = log["t"] > 1.0
    assert m["rms_error_m"] == pytest.approx(np.sqrt(np.mean(err[after] ** 2)), rel=1e-12)
    assert m["max_error_m"] == pytest.approx(err[after].max(), rel=1e-12)
    _, _, acc, _ = test_reference("figure8", log["t"] - 0.002, 3.0, np.array([0.0, 0.0, 2.0]))
    asked = np.degrees(np.arctan2(np.linalg.norm(acc[:, :2], axis=1), 9.81 + acc[:, 2]))
    assert np.abs(log["tilt_deg"] - asked)[after].max() < 5.0 and m["max_tilt_deg"] == log["tilt_deg"].max() > 40.0
    assert 0.0 < m["saturation_fraction"] < 0.1
    assert m["drone"] == str(load_drone(F450).path) and m["trajectory"] == "figure8" and m["finite"]
    assert 4.0 / elapsed <= m["real_time_factor"] < 1e6
    hover, hlog = fly_single(F450, "hover", 0.0, 2.0, start_ctrl=_kick(F450))  # knocked off its point at first
    herr = np.linalg.norm(hlog["pos"] - hlog["ref"], axis=1)
    assert hover["rms_error_m"] == pytest.approx(np.sqrt(np.mean(herr ** 2)), rel=1e-12)


def test_a_single_flight_uses_the_step_gains_and_faults_it_is_given():
    """fly_single (swarm track) at half the physics step tracks as well at twice the samples;
    softer position gains track worse (measured 2.0 cm RMS on the 3 m/s figure-8, 5.7 cm at
    half the bandwidth); without a disturbance the log has no motor or wind record; a motor
    fault strikes at its time on the reference's clock, on its rotor only."""
    from swarm.world.tracker import TrackerGains
    base, log = fly_single(F450, "figure8", 3.0, 4.0)
    fine, fine_log = fly_single(F450, "figure8", 3.0, 4.0, physics_dt=0.001)
    soft, _ = fly_single(F450, "figure8", 3.0, 4.0, gains=TrackerGains(pos_bandwidth=1.5))
    assert len(fine_log["t"]) == 2 * len(log["t"]) == 4000 and fine_log["t"][-1] == pytest.approx(4.0)
    assert abs(fine["rms_error_m"] - base["rms_error_m"]) < 0.1 * base["rms_error_m"]
    assert soft["rms_error_m"] > 2 * base["rms_error_m"]
    assert sorted(log) == ["ctrl", "pos", "ref", "t", "tilt_deg", "vel"]
    np.testing.assert_allclose(log["ref"][0], [0.0, 0.0, 2.0], atol=1e-12)  # step k flies the reference at k dt
    hover, _ = fly_single(F450, "hover", 0.0, 1.0)
    assert hover["saturation_fraction"] == 0.0  # no rotor at a bound: none counted
    # a fault on drone 0 strikes at its time on the reference's clock (from 0), not before
    from swarm.scenario import Disturbance, MotorFault
    _, hit = fly_single(F450, "hover", 0.0, 2.0, disturbance=Disturbance(motor_faults=(MotorFault(0, 2, 0.5, 1.0),)))
    before = np.arange(1000) * 0.002 < 1.0 - 1e-9  # the steps that start before t = 1 s
    np.testing.assert_array_equal(hit["ctrl_delivered"][before], hit["ctrl"][before])
    np.testing.assert_allclose(hit["ctrl_delivered"][~before, 2], 0.5 * hit["ctrl"][~before, 2], rtol=1e-12)
    np.testing.assert_array_equal(hit["ctrl_delivered"][:, [0, 1, 3]], hit["ctrl"][:, [0, 1, 3]])


@pytest.mark.parametrize("path", ALL, ids=ALL_IDS)
def test_wrench_mode_flies_like_the_actuators(path):
    """Large swarms apply the rotor wrench through xfrc_applied: the same flight as the motors."""
    a, la = fly_single(path, "figure8", 3.0, 4.0, thrust_mode="actuators")
    b, lb = fly_single(path, "figure8", 3.0, 4.0, thrust_mode="wrench")
    np.testing.assert_allclose(la["pos"], lb["pos"], atol=1e-6)
    np.testing.assert_allclose(la["ctrl"], lb["ctrl"], atol=1e-4)


def test_a_world_nobody_renders_flies_the_same_without_its_visual_geoms():
    """visual=False leaves out the drones' visual-only geoms and the openings' frames: the same
    masses and inertias, the same logs bit for bit (swarm70 for 1 s: wrench mode, 70 drones),
    and far fewer geoms."""
    import swarm
    from swarm.build import make_sim
    from swarm.world.loop import simulate
    sc = swarm.load_scenario("swarm70", overrides={"duration": 1.0})
    shown, bare = make_sim(sc), make_sim(sc, visual=False)
    a, b = shown.model, bare.model
    assert b.ngeom < a.ngeom / 4
    for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    la, lb = simulate(shown).log, simulate(bare).log
    for k in ("pos", "quat", "vel", "ctrl"):
        np.testing.assert_array_equal(la[k], lb[k], err_msg=k)


@pytest.mark.parametrize("hull_mass", ["", ' mass="0.3"'], ids=["only-the-visual-geom-has-mass", "both-have"])
def test_visual_geoms_that_carry_mass_are_kept(tmp_path, hull_mass):
    """A drone file whose visual geom has mass (no <inertial>: the body's inertia comes from its
    geoms) keeps it, and every other geom, without visuals: leaving it out would change the
    drone's inertia. With the file's own <inertial> the same geom carries nothing and goes."""
    import re
    text = F450.read_text().replace('name="plate" class="visual"', 'name="plate" class="visual" mass="0.2"')
    text = re.sub(r"<inertial [^>]*/>", "", text).replace('name="hull" class="collision"',
                                                           f'name="hull" class="collision"{hull_mass}')
    heavy = tmp_path / "heavy.xml"
    heavy.write_text(text)
    pos = np.array([[0.0, 0.0, 1.0]])
    full, bare = build_scene(None, heavy, pos).model, build_scene(None, heavy, pos, visual=False).model
    assert bare.ngeom == full.ngeom
    np.testing.assert_array_equal(full.body_mass, bare.body_mass)
    light = build_scene(None, F450, pos, visual=False).model
    assert light.ngeom < full.ngeom


def test_a_geom_that_only_others_collide_with_is_not_visual(tmp_path):
    """contype = 0 with conaffinity = 1 still collides (with the walls, whose contype is 1):
    visual=False keeps such a geom; only contype = conaffinity = 0 marks a visual geom."""
    import mujoco
    text = F450.read_text().replace('name="hull" class="collision"', 'name="hull" class="collision" contype="0"')
    assert 'contype="0"' in text
    passive = tmp_path / "passive_hull.xml"
    passive.write_text(text)
    pos = np.array([[0.0, 0.0, 1.0]])
    bare = build_scene(None, passive, pos, visual=False).model
    hull = [g for g in range(bare.ngeom) if bare.geom(g).name.endswith("hull")]
    assert len(hull) == 1 and bare.geom_contype[hull[0]] == 0 and bare.geom_conaffinity[hull[0]] == 1
    assert bare.ngeom == build_scene(None, F450, pos, visual=False).model.ngeom


# ----------------------------------------------------------------------------- unnamed elements
def test_unnamed_fixture_really_has_no_names():
    m = mujoco.MjModel.from_xml_path(str(UNNAMED))
    assert m.nu == 4 and m.nbody == 2
    assert all(m.actuator(a).name == "" for a in range(m.nu))
    assert m.body(1).name == "" and m.joint(0).name == ""
    assert all(m.geom(g).name == "" for g in range(m.ngeom))
    # a motor's site= refers to a site by name, so only the rotor sites keep theirs
    assert {m.site(s).name for s in range(m.nsite)} == {"", "rotor1", "rotor2", "rotor3", "rotor4"}
    dm = load_drone(UNNAMED)
    assert dm.body == "" and dm.actuators == ("actuator 0", "actuator 1", "actuator 2", "actuator 3")
    np.testing.assert_array_equal(dm.allocation, load_drone(F450).allocation)


def test_scene_indexes_unnamed_drones_by_id():
    from swarm import scenario
    from swarm.build import start_positions
    sc = scenario.load("paper")
    scene = build_scene(sc.corridor, UNNAMED, start_positions(sc))
    m = scene.model
    assert scene.actuators.shape == (7, 4) and len(set(scene.actuators.ravel())) == 28
    assert all(m.actuator(int(a)).name == "" for a in scene.actuators.ravel())
    for i in range(7):  # each drone's actuators act on that drone's sites, in the file's order
        sites = m.actuator_trnid[scene.actuators[i], 0]
        assert (m.site_bodyid[sites] == scene.drone_bodies[i]).all()
        np.testing.assert_allclose(m.actuator_gear[scene.actuators[i], 5], [0.0383, -0.0383, 0.0383, -0.0383])
    assert (scene.geom_drone[m.geom_bodyid == scene.drone_bodies[2]] == 2).all()


def test_cli_scene_and_track_take_unnamed_motors(tmp_path, capsys):
    from swarm.cli import main
    assert main(["scene", "--xml", str(tmp_path / "s.xml"), "--drone", str(UNNAMED)]) == 0
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "s.xml")).nu == 28
    assert main(["track", "--drone", str(UNNAMED), "--trajectory", "hover", "--duration", "1",
                 "--out", str(tmp_path / "t")]) == 0


# ----------------------------------------------------------------------------- the wrench matrix
@pytest.mark.parametrize("path", ALL, ids=ALL_IDS)
def test_wrench_matrix_is_what_mujoco_applies(path):
    """W[:, j] (per unit ctrl) against MuJoCo's own generalised actuator force: the free joint's
    translational dofs take the world force, its rotational dofs the body-frame torque about
    the body origin (the COM in these models); the drone starts level."""
    dm = load_drone(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    for j in range(4):
        d.ctrl[:] = 0.0
        d.ctrl[j] = dm.ctrl_max[j]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qfrc_actuator[:6], dm.wrench[:, j] * dm.ctrl_max[j], atol=1e-12)


def _variant(tmp_path, base, edits, name):
    text = base.read_text()
    for a, b in edits:
        assert a in text, a
        text = text.replace(a, b)
    return _write(tmp_path, text, name)


def test_site_orientation_and_gear_signs_are_read(tmp_path):
    """Rotor sites turned upside down (180 deg about x) with negated gears push the same way:
    the allocation comes from the compiled site frames and gears, not from a fixed pattern."""
    edits = [(f'<site name="rotor{k}" class="rotor"', f'<site name="rotor{k}" class="rotor" quat="0 1 0 0"')
             for k in range(1, 5)]
    edits += [('gear="0 0 1 0 0 0.0383"', 'gear="0 0 -1 0 0 -0.0383"'),
              ('gear="0 0 1 0 0 -0.0383"', 'gear="0 0 -1 0 0 0.0383"')]
    flipped = load_drone(_variant(tmp_path, F450, edits, "flipped.xml"))
    np.testing.assert_allclose(flipped.wrench, load_drone(F450).wrench, atol=1e-12)


def test_thrust_and_moments_allocation():
    dm = load_drone(CF2)
    assert dm.convention == "thrust and moments"
    assert dm.mass == pytest.approx(0.027)
    np.testing.assert_allclose(dm.inertia, [2.3951e-5, 2.3951e-5, 3.2347e-5])
    np.testing.assert_allclose(dm.allocation, np.diag([1.0, -1e-3, -1e-3, -1e-3]), atol=1e-15)
    np.testing.assert_allclose(dm.hover_ctrl, [0.027 * 9.81, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(dm.ctrl_min, [0, -1, -1, -1])
    np.testing.assert_allclose(dm.ctrl_max, [0.35, 1, 1, 1])
    assert dm.max_thrust == pytest.approx(0.35)
    assert load_drone(F450).max_thrust == pytest.approx(14.0)


def test_menagerie_crazyflie_actuators_are_accepted(tmp_path):
    """Menagerie's cf2.xml actuator block as written there: gear -1, moments within +-1e-5."""
    edits = [('gear="0 0 0 -1e-3 0 0"', 'gear="0 0 0 -1 0 0" ctrlrange="-0.00001 0.00001"'),
             ('gear="0 0 0 0 -1e-3 0"', 'gear="0 0 0 0 -1 0" ctrlrange="-0.00001 0.00001"'),
             ('gear="0 0 0 0 0 -1e-3"', 'gear="0 0 0 0 0 -1" ctrlrange="-0.00001 0.00001"'),
             ('<freejoint name="root"/>', '<freejoint/>')]
    path = _variant(tmp_path, CF2, edits, "cf2_menagerie.xml")
    dm = load_drone(path)
    np.testing.assert_allclose(dm.allocation, np.diag([1.0, -1, -1, -1]))
    np.testing.assert_allclose(dm.ctrl_max, [0.35, 1e-5, 1e-5, 1e-5])
    met, _ = fly_single(path, "hover", 0, 3.0)
    assert met["max_error_m"] < 0.01


def test_moment_gear_signs_do_not_matter(tmp_path):
    """Positive moment gears: the same flight, with the moment ctrls negated."""
    edits = [('gear="0 0 0 -1e-3 0 0"', 'gear="0 0 0 1e-3 0 0"'), ('gear="0 0 0 0 -1e-3 0"', 'gear="0 0 0 0 1e-3 0"'),
             ('gear="0 0 0 0 0 -1e-3"', 'gear="0 0 0 0 0 1e-3"')]
    plus = _variant(tmp_path, CF2, edits, "cf2_plus.xml")
    _, la = fly_single(CF2, "figure8", 0.5, 4.0)
    _, lb = fly_single(plus, "figure8", 0.5, 4.0)
    np.testing.assert_allclose(la["pos"], lb["pos"], atol=1e-9)
    np.testing.assert_allclose(la["ctrl"][:, 0], lb["ctrl"][:, 0], atol=1e-12)
    np.testing.assert_allclose(la["ctrl"][:, 1:], -lb["ctrl"][:, 1:], atol=1e-9)
    assert np.abs(la["ctrl"][:, 1:]).max() > 1e-3  # the moments were really used


def test_thrust_and_moments_figure8_at_half_a_metre_per_second():
    met, log = fly_single(CF2, "figure8", 0.5, 12.0)
    assert met["rms_error_m"] < 0.05 and met["mujoco_warnings"] == 0
    assert np.linalg.norm(log["vel"], axis=1).max() > 0.45  # it really flew at 0.5 m/s


@pytest.mark.parametrize("base, edit, match", [
    (CF2, ('gear="0 0 0 -1e-3 0 0"', 'gear="0 1 0 -1e-3 0 0"'), "pushes along body"),
    (CF2, ('class="moment" site="actuation" gear="0 0 0 0 0 -1e-3"', 'site="actuation" gear="0 0 0 0 0 -1e-3"'),
     "needs a finite"),
    (CF2, ('gear="0 0 0 0 0 -1e-3"', 'gear="0 0 0 -1e-3 0 0"'), "cannot produce independent"),
    (F450, ('<motor ctrlrange="0 3.5"/>', '<motor ctrlrange="0 1.2"/>'), "cannot lift"),
])
def test_unfit_thrust_and_moment_models_are_refused(tmp_path, base, edit, match):
    with pytest.raises(DroneModelError, match=match):
        load_drone(_variant(tmp_path, base, [edit], "bad.xml"))


# ----------------------------------------------------------------------------- the drone file's options
AIR = '<option timestep="0.002" density="1.225" viscosity="1.8e-5" wind="1 0 0"/>'


def test_drone_files_air_reaches_the_world(tmp_path):
    scene = build_scene(None, CF2, np.array([[0.0, 0, 2]]))
    assert scene.model.opt.density == 1.225 and scene.model.opt.viscosity == 1.8e-5
    assert scene.notes == ()  # the timestep agrees, nothing else differs
    air = _variant(tmp_path, F450, [('<option timestep="0.002" density="0" viscosity="0"/>', AIR)], "air.xml")
    for mode in ("actuators", "wrench"):
        m = build_scene(None, air, np.zeros((40, 3)) + [0, 0, 2], thrust_mode=mode).model
        assert (m.opt.density, m.opt.viscosity) == (1.225, 1.8e-5)
        np.testing.assert_array_equal(m.opt.wind, [1, 0, 0])
    assert build_scene(None, F450, np.array([[0.0, 0, 2]])).model.opt.density == 0


def test_thrusts_are_wrenches_above_32_drones():
    """thrust_mode "auto": the drone file's actuators up to WRENCH_ABOVE = 32 drones, body
    wrenches above (the README's benchmark counts on it)."""
    from swarm.world.scene import WRENCH_ABOVE
    assert WRENCH_ABOVE == 32
    grid = np.array([[2.0 * i, 0, 2] for i in range(33)])
    assert build_scene(None, F450, grid[:32], visual=False).thrust_mode == "actuators"
    assert build_scene(None, F450, grid, visual=False).thrust_mode == "wrench"
    with pytest.raises(ValueError, match=r"^thrust_mode must be auto, actuators or wrench, got 'rotors'$"):
        build_scene(None, F450, grid[:1], thrust_mode="rotors")


def test_where_the_world_differs_from_the_drone_file_one_note_says_so(tmp_path):
    own = _variant(tmp_path, F450, [('<option timestep="0.002" density="0" viscosity="0"/>',
                                     '<option timestep="0.01" integrator="RK4" density="1.225"/>')], "x2_like.xml")
    scene = build_scene(None, own, np.array([[0.0, 0, 2]]), timestep=0.002)
    assert scene.model.opt.timestep == 0.002 and scene.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert scene.model.opt.density == 1.225
    assert len(scene.notes) == 1 and "\n" not in scene.notes[0]
    note = scene.notes[0]
    assert note == ("x2_like.xml: the world keeps its own integrator Euler, not the drone file's RK4; "
                    "timestep 0.002 s (the scenario's physics_dt), not the drone file's 0.01 s")


def test_no_raw_mujoco_warning_reaches_the_terminal(tmp_path):
    """Build worlds from drone files whose options differ from the world's in a fresh process:
    nothing on stdout or stderr, and no MUJOCO_LOG.TXT (MuJoCo's C warnings go to both)."""
    own = _variant(tmp_path, F450, [('<option timestep="0.002" density="0" viscosity="0"/>',
                                     '<option timestep="0.01" integrator="RK4" density="1.225" viscosity="1.8e-5"/>')],
                   "x2_like.xml")
    script = (
        "import numpy as np, mujoco\n"
        "from swarm.world.scene import build_scene\n"
        f"for path in ({str(CF2)!r}, {str(own)!r}, {str(UNNAMED)!r}):\n"
        "    for mode in ('actuators', 'wrench'):\n"
        "        s = build_scene(None, path, np.array([[0.0, 0, 2], [2, 0, 2]]), thrust_mode=mode)\n"
        "        d = mujoco.MjData(s.model)\n"
        "        for _ in range(10): mujoco.mj_step(s.model, d)\n")
    res = subprocess.run([sys.executable, "-W", "default", "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, env={**os.environ, "PYTHONWARNINGS": "default"}, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stderr == "" and res.stdout == ""
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize("path", [F450, CF2], ids=["f450", "cf2_like"])
@pytest.mark.parametrize("yaw0", [40.0, -40.0])
def test_yaw_error_converges_from_either_side(path, yaw0):
    """A drone started yawed by +-40 deg turns back to the reference's yaw 0 and holds its place
    (a flipped yaw-error sign would turn it away)."""
    from swarm.world.state import DroneState
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(path)
    scene = build_scene(None, drone.path, np.array([[0.0, 0.0, 2.0]]), 0.002)
    data = mujoco.MjData(scene.model)
    st = DroneState(scene)
    q = scene.drone_qpos[0] + 3
    data.qpos[q:q + 4] = [np.cos(np.radians(yaw0) / 2), 0, 0, np.sin(np.radians(yaw0) / 2)]
    mujoco.mj_forward(scene.model, data)
    tracker = Tracker(drone, 1)
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[0.0, 0.0, 2.0]]), vel=z, acc=z, jerk=z, yaw=np.zeros(1))
    yaws = []
    for _ in range(1500):  # 3 s
        scene.apply_thrusts(data, tracker(*st.read(data), ref))
        mujoco.mj_step(scene.model, data)
        rot = data.xmat[scene.drone_bodies[0]].reshape(3, 3)
        yaws.append(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))
    assert abs(yaws[-1]) < 1.0 and abs(yaws[250]) < abs(yaw0)   # turning back within 0.5 s
    assert np.linalg.norm(data.qpos[scene.drone_qpos[0]:scene.drone_qpos[0] + 3] - [0, 0, 2]) < 0.05


# ----------------------------------------------------------------------------- the cascade by hand
def _torque(drone, ctrl):
    """(T, tau) the ctrl delivers: the drone's own allocation (the wrench MuJoCo applies, tested above)."""
    w = drone.allocation @ ctrl
    return w[0], w[1:]


def test_gyroscopic_term_with_a_full_inertia_by_hand():
    """On its reference, level and yaw 0 (R = R_d = I, e_R = 0, w_d = 0) a drone spinning at w
    gets tau = -k_w w + w x (J w) (Lee et al.'s law), J with off-diagonal terms; checked with
    numpy's cross product."""
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(F450)
    tr = Tracker(drone, 1)
    J = np.diag(drone.inertia) + np.array([[0, 4e-4, -3e-4], [4e-4, 0, 5e-4], [-3e-4, 5e-4, 0]])
    tr.J = J
    w = np.array([0.4, -0.3, 0.05])
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[0.0, 0.0, 2.0]]), vel=z, acc=z, jerk=z, yaw=np.zeros(1))
    ctrl = tr(np.array([[0.0, 0.0, 2.0]]), z, np.eye(3)[None], w[None], ref)[0]
    assert not tr.saturated[0]
    T, tau = _torque(drone, ctrl)
    np.testing.assert_allclose(T, drone.mass * 9.81, rtol=1e-3)
    np.testing.assert_allclose(tau, -tr.kw * w + np.cross(w, J @ w), atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_body_rates_from_the_jerk_by_hand(yaw):
    """Hovering yawed by psi with a horizontal jerk j in the reference: the thrust axis must turn as
    z_b' = w x z_b = j / g, so in the world w = (-j_y, j_x, 0) / g (derived from the kinematics,
    not from the code's projections), w_b = R^T w. A drone already spinning at that w_b gets no
    feedback torque: tau = w_b x (J w_b)."""
    from scipy.spatial.transform import Rotation
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(F450)
    tr = Tracker(drone, 1)
    R = Rotation.from_euler("z", yaw).as_matrix()
    j = np.array([0.6, -0.4, 0.0])
    w_body = R.T @ (np.array([-j[1], j[0], 0.0]) / 9.81)
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[1.0, 0.0, 2.0]]), vel=z, acc=z, jerk=j[None], yaw=np.array([yaw]))
    ctrl = tr(np.array([[1.0, 0.0, 2.0]]), z, R[None], w_body[None], ref)[0]
    assert not tr.saturated[0]
    _, tau = _torque(drone, ctrl)
    J = np.asarray(drone.inertia_tensor)
    np.testing.assert_allclose(tau, np.cross(w_body, J @ w_body), atol=1e-9)


@pytest.mark.parametrize("yaw", [0.7, -2.0])
def test_body_rates_from_the_jerk_at_a_tilted_yawed_attitude(yaw):
    """On a reference accelerating sideways and up (the thrust axis tilted about 15 deg) with a
    3-D jerk j, yawed by psi: the thrust axis z_b = t / |t|, t = a + g e3, turns at
    z_b' = (z_b(h) - z_b(-h)) / 2h by central differences along t(s) = a + j s + g e3 (no formula
    of the code's), so p = -z_b' . y_b and q = z_b' . x_b in R_d = [x_b, y_b, z_b] (y_b along
    z_b x (cos psi, sin psi, 0)); the tracker's yaw rate feed-forward is 0. A drone at R_d spinning
    at (p, q, 0) gets no feedback torque: tau = w x (J w)."""
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(F450)
    tr = Tracker(drone, 1)
    a, j = np.array([2.0, -1.5, 1.0]), np.array([0.6, -0.4, 0.8])
    unit = lambda v: v / np.linalg.norm(v)
    zb = unit(a + [0, 0, 9.81])
    R = _desired_rotation(zb, yaw)
    eps = 1e-4
    zdot = (unit(a + eps * j + [0, 0, 9.81]) - unit(a - eps * j + [0, 0, 9.81])) / (2 * eps)
    w = np.array([-zdot @ R[:, 1], zdot @ R[:, 0], 0.0])
    p, v = np.array([[1.0, 0.0, 2.0]]), np.array([[0.5, 0.2, 0.1]])
    ref = Reference(pos=p, vel=v, acc=a[None], jerk=j[None], yaw=np.array([yaw]))
    ctrl = tr(p, v, R[None], w[None], ref)[0]
    assert not tr.saturated[0] and np.degrees(np.arccos(zb[2])) > 10
    _, tau = _torque(drone, ctrl)
    J = np.asarray(drone.inertia_tensor)
    np.testing.assert_allclose(tau, np.cross(w, J @ w), atol=1e-7)


def _desired_rotation(zb, yaw=0.0):
    """R_d by Mellinger & Kumar's construction: z_b given, x_b towards the yaw reference."""
    yb = np.cross(zb, [np.cos(yaw), np.sin(yaw), 0.0])
    yb /= np.linalg.norm(yb)
    return np.column_stack([np.cross(yb, zb), yb, zb])


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, -0.8)])
def test_tilt_limit_by_hand(direction):
    """A reference acceleration far beyond a 5 deg tilt limit: the commanded thrust axis is tilted
    by exactly 5 deg towards it, so from level (R = I, w = 0) the torque is -k_R e_R for
    R_d's z axis e3 turned by 5 deg about e3 x direction (scipy), its x axis towards yaw 0, e_R =
    vee(R_d^T - R_d) / 2, and the thrust on the level body still holds the weight."""
    from scipy.spatial.transform import Rotation
    from swarm.world.tracker import Reference, Tracker, TrackerGains
    drone = load_drone(F450)
    tr = Tracker(drone, 1, TrackerGains(max_tilt_deg=5.0))
    d = np.array([*direction, 0.0])
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[0.0, 0.0, 2.0]]), vel=z, acc=(6.0 * d)[None], jerk=z, yaw=np.zeros(1))
    ctrl = tr(np.array([[0.0, 0.0, 2.0]]), z, np.eye(3)[None], z, ref)[0]
    assert not tr.saturated[0]
    T, tau = _torque(drone, ctrl)
    zb = Rotation.from_rotvec(np.radians(5.0) * np.cross([0, 0, 1.0], d)).apply([0, 0, 1.0])
    Rd = _desired_rotation(zb)
    S = Rd.T - Rd  # R_d^T R - R^T R_d at R = I: skew, vee(S) = (S_21, S_02, S_10)
    e_R = 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
    np.testing.assert_allclose(tau, -tr.kR * e_R, atol=1e-9)
    np.testing.assert_allclose(T, drone.mass * 9.81, rtol=1e-9)  # |F| cos 5 deg on the level body


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, -0.8)])
def test_thrust_bound_holds_the_height_first_by_hand(direction):
    """A drone with little thrust margin (CF2-like, thrust-to-weight 1.32) asked for 20 m/s^2
    sideways keeps the vertical 1 g and tilts only as far as its full thrust allows,
    cos(tilt) = g / (T_max / m), 40.8 deg, well inside the 70 deg tilt limit. So on R_d (z
    axis turned by that angle towards the demand, scipy; x axis towards yaw 0) with w = 0 it
    pushes its full thrust with no torque. Its thrust and moment motors are separate, so full
    thrust leaves the torques free: any other tilt would show as a torque."""
    from scipy.spatial.transform import Rotation
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(CF2)
    tr = Tracker(drone, 1)
    d = np.array([*direction, 0.0])
    tilt = np.arccos(9.81 / (drone.max_thrust / drone.mass))
    assert np.degrees(tilt) == pytest.approx(40.8, abs=0.1)
    Rd = _desired_rotation(Rotation.from_rotvec(tilt * np.cross([0, 0, 1.0], d)).apply([0, 0, 1.0]))
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[0.0, 0.0, 2.0]]), vel=z, acc=(20.0 * d)[None], jerk=z, yaw=np.zeros(1))
    ctrl = tr(np.array([[0.0, 0.0, 2.0]]), z, Rd[None], z, ref)[0]
    T, tau = _torque(drone, ctrl)
    np.testing.assert_allclose(T, drone.max_thrust, rtol=1e-9)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    assert not tr.saturated[0]


def test_a_climb_beyond_full_thrust_does_not_tilt():
    """Asked for more vertical acceleration than full thrust gives, and for some sideways as
    well, the drone (CF2-like) spends it all on the height: no tilt from level (tau = 0) and
    full thrust (the thrust motor at its top)."""
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(CF2)
    tr = Tracker(drone, 1)
    z = np.zeros((1, 3))
    ref = Reference(pos=np.array([[0.0, 0.0, 2.0]]), vel=z, acc=np.array([[3.0, -2.0, 10.0]]), jerk=z,
                    yaw=np.zeros(1))
    ctrl = tr(np.array([[0.0, 0.0, 2.0]]), z, np.eye(3)[None], z, ref)[0]
    T, tau = _torque(drone, ctrl)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    np.testing.assert_allclose(T, drone.max_thrust, rtol=1e-9)


def test_a_drop_faster_than_free_fall_keeps_a_tenth_of_the_weight():
    """Asked to accelerate downwards at 2 g (sideways too), the tracker keeps a tenth of the
    weight as thrust, level: the thrust direction stays defined and the drone falls no faster
    than the rotors allow. The commanded and the true velocity equal a descending reference
    (the velocity error is the difference of the two)."""
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(CF2)
    tr = Tracker(drone, 1)
    z = np.zeros((1, 3))
    v = np.array([[1.0, 0.5, -3.0]])
    p = np.array([[0.0, 0.0, 2.0]])
    ref = Reference(pos=p, vel=v, acc=np.array([[0.0, 0.0, -2 * 9.81]]), jerk=z, yaw=np.zeros(1))
    T, tau = _torque(drone, tr(p, v, np.eye(3)[None], z, ref)[0])
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    np.testing.assert_allclose(T, 0.1 * drone.mass * 9.81, rtol=1e-6)


def test_a_yaw_demand_beyond_the_rotors_gets_what_is_left_and_is_flagged():
    """The F450 at hover, yawed by psi from its reference: Lee et al.'s law asks for
    tau_z = -k_R sin(psi). At psi = 0.01 the rotors can give it (not saturated); at 0.03 they
    cannot: the thrust and the (zero) roll/pitch torques are kept, the yaw torque is cut to what
    is left, with its sign, a rotor sits at its bound, and the drone is flagged as saturated."""
    from scipy.spatial.transform import Rotation
    from swarm.world.tracker import Reference, Tracker
    drone = load_drone(F450)
    tr = Tracker(drone, 1)
    z = np.zeros((1, 3))
    p = np.array([[0.0, 0.0, 2.0]])
    ref = Reference(pos=p, vel=z, acc=z, jerk=z, yaw=np.zeros(1))
    for psi, cut in ((0.01, False), (0.03, True)):
        ctrl = tr(p, z, Rotation.from_euler("z", psi).as_matrix()[None], z, ref)[0]
        T, tau = _torque(drone, ctrl)
        asked = -tr.kR[2] * np.sin(psi)
        np.testing.assert_allclose(T, drone.mass * 9.81, rtol=1e-9)
        np.testing.assert_allclose(tau[:2], 0.0, atol=1e-12)
        assert bool(tr.saturated[0]) is cut
        if cut:
            assert 0.5 * abs(asked) < abs(tau[2]) < abs(asked) and np.sign(tau[2]) == np.sign(asked)
            assert np.isclose(ctrl, drone.ctrl_min, atol=1e-9).any() or np.isclose(ctrl, drone.ctrl_max, atol=1e-9).any()
        else:
            np.testing.assert_allclose(tau[2], asked, rtol=1e-9)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_attitude_loop_has_the_bandwidth_and_damping_asked_for(axis):
    """Lee et al.'s attitude law with the gains scaled by the inertia: about each body axis the
    linearised loop J th'' = tau(th, th') must be s^2 + 2 zeta w_n s + w_n^2 with the
    TrackerGains' w_n and zeta. The stiffness and damping are read from the torques at a small
    angle (R a rotation about that axis, e_R = sin th) and at a small rate, on the F450 at hover
    (diagonal inertia, so no gyroscopic term), and the poles' modulus and damping ratio
    compared with the gains (numpy's roots)."""
    from scipy.spatial.transform import Rotation
    from swarm.world.tracker import Reference, Tracker, TrackerGains
    drone = load_drone(F450)
    gains = TrackerGains(att_bandwidth=22.0, att_damping=0.7)
    tr = Tracker(drone, 1, gains)
    e = np.eye(3)[axis]
    J = drone.inertia_tensor[axis, axis]
    z = np.zeros((1, 3))
    p = np.array([[0.0, 0.0, 2.0]])
    ref = Reference(pos=p, vel=z, acc=z, jerk=z, yaw=np.zeros(1))
    th, rate = 0.02, 0.3
    ctrl = tr(p, z, Rotation.from_rotvec(th * e).as_matrix()[None], z, ref)[0]
    assert not tr.saturated[0]
    stiffness = -_torque(drone, ctrl)[1][axis] / np.sin(th) / J
    ctrl = tr(p, z, np.eye(3)[None], (rate * e)[None], ref)[0]
    assert not tr.saturated[0]
    tau = _torque(drone, ctrl)[1]
    np.testing.assert_allclose(np.delete(tau, axis), 0.0, atol=1e-12)
    damping = -tau[axis] / rate / J
    poles = np.roots([1.0, damping, stiffness])
    np.testing.assert_allclose(np.abs(poles), 22.0, rtol=1e-9)
    np.testing.assert_allclose(-poles.real / np.abs(poles), 0.7, rtol=1e-9)


@pytest.mark.parametrize("kind", ["hover", "step", "circle", "figure8"])
def test_single_drone_references_are_consistent_derivatives(kind):
    """`swarm track`'s references: vel, acc and jerk are the time derivatives of pos (numpy's
    finite differences, away from the step and from the end of the 2 s spin-up of the rate,
    where the acceleration has a kink; the jerk once the spin-up is over), from any start."""
    from swarm.world.tracker import test_reference as reference
    t = np.arange(0.0, 10.0, 1e-4)
    start = np.array([1.0, -2.0, 3.0])
    pos, vel, acc, jerk = reference(kind, t, 2.0, start)
    np.testing.assert_array_equal(pos[0], start)
    d = (lambda x: np.gradient(x, t, axis=0))
    inner = (t > 0.01) & (t < 9.99) & (np.abs(t - 1.0) > 0.01) & (np.abs(t - 2.0) > 0.01)  # the step at 1 s, the spin-up's end
    np.testing.assert_allclose(d(pos)[inner], vel[inner], atol=1e-5)
    np.testing.assert_allclose(d(vel)[inner], acc[inner], atol=1e-5)
    late = inner & (t > 2.01)
    np.testing.assert_allclose(d(acc)[late], jerk[late], atol=1e-5)
    if kind == "step":
        np.testing.assert_allclose(pos[t >= 1.0], np.broadcast_to(start + [1.0, 0.0, 0.0], pos[t >= 1.0].shape))
    if kind in ("circle", "figure8"):  # radius 2 m: 4 m along x, at about the speed asked
        assert abs(np.ptp(pos[:, 0]) - 4.0) < 0.01 and 1.0 < np.linalg.norm(vel[t > 3], axis=1).max() < 3.0


# ----------------------------------------------------------------------------- contacts
def test_contacts_are_recorded_once_per_pair_with_who_touched_what_and_when():
    """The paper's world with drones 5 and 6 put on drone 0 (4 cm above it, 12 cm beside it),
    drone 2 inside the first wall and drone 3 inside the second, near their side (far from every
    opening): each drone pair is recorded once, lower index first, at the time of its first
    touch; each wall contact names the drone, the wall and the wall's geom; stepping on while
    they still touch adds nothing."""
    sc = swarm.load_scenario("paper")
    sim = make_sim(sc, visual=False)
    wall, wall2 = sc.corridor.walls[:2]
    qp = sim.state.qp
    p0 = sim.data.qpos[qp[0, :3]].copy()
    sim.data.qpos[qp[5, :3]] = p0 + [0.0, 0.0, 0.04]
    sim.data.qpos[qp[6, :3]] = p0 + [0.0, 0.12, 0.0]
    sim.data.qpos[qp[2, :3]] = [wall.x, sc.corridor.width / 2 - 0.4, 0.3]
    sim.data.qpos[qp[3, :3]] = [wall2.x, -sc.corridor.width / 2 + 0.4, 0.3]
    mujoco.mj_forward(sim.model, sim.data)
    sim.step()
    t1 = sim.t
    for _ in range(3):
        sim.step()
    assert sorted(sim.drone_contacts)[:2] == [(t1, 0, 5), (t1, 0, 6)]
    assert all(t == t1 and i < j for t, i, j in sim.drone_contacts) and len(set(sim.drone_contacts)) == len(sim.drone_contacts)
    assert sorted((t, i, w) for t, i, w, _ in sim.contacts) == [(t1, 2, wall.name), (t1, 3, wall2.name)]
    for _, _, w, g in sim.contacts:
        assert sim.scene.wall_of_geom[mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, g)] == w


@pytest.mark.parametrize("d", [3, 4])  # d = 5 - m: the orders m = 2 and 1
def test_input_derivatives_are_a_differentiator_with_every_pole_at_minus_omega(d):
    """InputDerivatives feeds the drones p^(m+1..3) for m < 3. Its exact step over dt with u held
    has the characteristic polynomial (z - e^{-omega dt})^d (the continuous one is (s + omega)^d);
    a constant input is a fixed point at (u, 0, ..., 0); on a ramp sampled and held it settles
    on the ramp (half a step behind, the hold's delay) and its slope, each channel on its own."""
    from swarm.world.references import InputDerivatives
    omega, dt = 40.0, 0.002
    f = InputDerivatives(d, omega, dt, channels=2)
    np.testing.assert_allclose(np.poly(f.phi), np.poly(np.full(d, np.exp(-omega * dt))), rtol=0, atol=1e-12)
    fixed = np.linalg.solve(np.eye(d) - f.phi, f.gam)
    np.testing.assert_allclose(fixed, np.eye(d)[0], rtol=0, atol=1e-9)
    f.reset(np.array([1.0, -2.0]))
    np.testing.assert_array_equal(f.zeta, np.vstack([[1.0, -2.0], np.zeros((d - 1, 2))]))
    for k in range(500):  # 1 s: omega t = 40
        f.advance(np.array([1.0 + 3.0 * k * dt, -2.0]))
    t = 500 * dt
    assert abs(f.zeta[0, 0] - (1.0 + 3.0 * (t - dt / 2))) < 0.1 * 3.0 * dt
    assert f.zeta[1, 0] == pytest.approx(3.0, rel=0.01)
    np.testing.assert_allclose(f.zeta[:, 1], np.r_[-2.0, np.zeros(d - 1)], rtol=0, atol=1e-9)


def test_a_drones_parts_in_child_bodies_belong_to_it(tmp_path):
    """A drone file may put its rotors (sites, collision geoms) in child bodies of its free body:
    the world finds each drone's four motors there, and every geom of a drone's subtree is that
    drone's (for the contact verdicts), while the corridor's geoms belong to none."""
    from swarm import scenario
    from swarm.build import start_positions
    rotors = '      <geom class="collision" type="box" size="0.08'
    path = _variant(tmp_path, UNNAMED, [(rotors, '      <body name="rotors">\n' + rotors),
                                        ("    </body>\n  </worldbody>", "      </body>\n    </body>\n  </worldbody>")],
                    "nested.xml")
    sc = scenario.load("paper")
    scene = build_scene(sc.corridor, path, start_positions(sc))
    m = scene.model
    assert scene.actuators.shape == (7, 4)
    for i, b in enumerate(scene.drone_bodies):
        subtree = (m.body_rootid == b)
        assert subtree.sum() == 2
        assert (scene.geom_drone[subtree[m.geom_bodyid]] == i).all()
        sites = m.actuator_trnid[scene.actuators[i], 0]
        assert (m.body_parentid[m.site_bodyid[sites]] == b).all()  # the motors act on the child's sites
    world = ~np.isin(m.body_rootid[m.geom_bodyid], scene.drone_bodies)  # floor, walls, frames
    assert world.sum() > 10 and (scene.geom_drone[world] == -1).all()
