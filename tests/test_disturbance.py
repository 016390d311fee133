"""Disturbances and faults: off means off (identical logs), and each one does what its model says."""

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

import swarm
from swarm import build, scenario
from swarm.seeds import stream
from swarm.planning.comm import CommChannel
from swarm.scenario import ASSETS, Disturbance, MotorFault, Wind, dryden_sigma
from swarm.world.disturbance import STANDARD_AIR, Gusts, Motors, drag_model, dryden_lengths
from swarm.world.drone import load_drone
from swarm.build import make_sim
from swarm.world.single import fly_single
from swarm.world.scene import build_scene

ROOT = Path(__file__).resolve().parent.parent
F450 = ASSETS / "quadrotor.xml"
OFF = {"disturbance.wind.speed": 0.0, "disturbance.wind.sigma": [0.0, 0.0, 0.0], "disturbance.motor.tau": 0.0,
       "disturbance.motor_fault": [], "disturbance.comm.packet_loss": 0.0, "disturbance.comm.delay": 0.0}
LOG_KEYS = ("t", "pos", "vel", "quat", "ref_pos", "ref_vel", "plan_t", "plan_x", "plan_u", "switching", "ctrl")


def _final_qpos(res) -> np.ndarray:
    """The drones' final positions and attitudes from a flight's log (its last sample)."""
    return np.concatenate([res.log["pos"][-1], res.log["quat"][-1]], axis=1)


def _metrics_but_timing(m: dict) -> dict:
    return {k: v for k, v in m.items() if k not in ("wall_time_s", "real_time_factor")}


# ----------------------------------------------------------------------------- off is off
@pytest.mark.slow
def test_no_disturbance_flies_todays_paper_run_exactly():
    """The table absent and every part present but zero give the same log, bit for bit, and it is the
    log the step-by-step loop gave before the loop was compiled and disturbances existed (to 1e-9 of
    each quantity's scale, the floating point of another CPU); the
    planner stepped one interval at a time (as the renderer drives it) ends in the same state
    (tests/fixtures/paper_log_every_50th.npz: every 50th log sample of `swarm run` at commit e53e44c;
    regenerate it only for an intended change of the physics: fly paper, np.savez_compressed every
    50th sample of these keys)."""
    absent = swarm.fly(swarm.load_scenario("paper"))
    zero = swarm.fly(swarm.load_scenario("paper", overrides=OFF))
    stepwise = make_sim(swarm.load_scenario("paper"))  # the planner one step at a time, as the renderer drives it
    for _ in range(int(round(27.0 / 0.002))):
        stepwise.step()
    for k in LOG_KEYS:
        np.testing.assert_array_equal(absent.log[k], zero.log[k], err_msg=k)
    qp = stepwise.state.qp
    np.testing.assert_array_equal(stepwise.data.qpos[qp], _final_qpos(absent))
    assert _metrics_but_timing(absent.metrics) == _metrics_but_timing(zero.metrics)
    assert absent.metrics["disturbance"]["enabled"] is False and set(absent.log) == set(zero.log)
    golden = np.load(ROOT / "tests" / "fixtures" / "paper_log_every_50th.npz")
    for k in golden.files:  # to 1e-9 of each key's scale: another CPU's floating point (FMA, the LMI
        # solver's arithmetic) moves the planner's inputs by up to 5e-11 of theirs (an AMD EPYC
        # against the machine that stored the log), and kernels run as Python by 1e-19 m
        np.testing.assert_allclose(absent.log[k][::50], golden[k], rtol=0, atol=1e-9 * np.abs(golden[k]).max(),
                                   err_msg=k)


@pytest.mark.slow
def test_no_disturbance_is_identical_in_wrench_mode_too():
    """Above 32 drones thrusts go through xfrc_applied: the zero table changes nothing there either."""
    a = swarm.fly(swarm.load_scenario("swarm70", overrides={"duration": 1.0}))
    b = swarm.fly(swarm.load_scenario("swarm70", overrides={"duration": 1.0, **OFF}))
    for k in LOG_KEYS:
        np.testing.assert_array_equal(a.log[k], b.log[k], err_msg=k)


def test_scenario_reads_and_refuses_disturbances():
    sc = scenario.load("paper", {"disturbance.wind.speed": 4.0, "disturbance.motor.tau": 0.02,
                                 "disturbance.motor_fault": [{"drone": 3, "rotor": 1, "fraction": 0.5, "t": 5.0}],
                                 "disturbance.comm.packet_loss": 0.2, "disturbance.comm.delay": 0.008})
    d = sc.disturbance
    assert d.wind.velocity == (0.0, 4.0, 0.0)  # direction_deg 90 by default: a crosswind toward +y
    np.testing.assert_allclose(d.wind.sigma, dryden_sigma(4.0, 3.5))
    assert d.motor_faults == (MotorFault(drone=3, rotor=1, fraction=0.5, t=5.0),) and d.comm.delay == 0.008
    assert not scenario.load("paper").disturbance.enabled
    bad = [({"disturbance.wind.speed": -1.0}, "disturbance.wind.speed: must be >= 0"),
           ({"disturbance.wind.velocity": [0, 1, 0], "disturbance.wind.speed": 1.0}, "give either velocity or speed"),
           ({"disturbance.wind.sigma": [1, -1, 0]}, "disturbance.wind.sigma: must be >= 0"),
           ({"disturbance.wind.gust": 1.0}, "disturbance.wind.gust: unknown key"),
           ({"disturbance.motor.tau": -0.1}, "disturbance.motor.tau: must be >= 0"),
           ({"disturbance.motor_fault": [{"drone": 7, "rotor": 0, "fraction": 0.5, "t": 1.0}]},
            "disturbance.motor_fault[0].drone: no drone 7"),
           ({"disturbance.motor_fault": [{"drone": 0, "rotor": 4, "fraction": 0.5, "t": 1.0}]}, "motor_fault[0].rotor"),
           ({"disturbance.motor_fault": [{"drone": 0, "rotor": 0, "fraction": 1.5, "t": 1.0}]},
            "motor_fault[0].fraction: must be within [0, 1]"),
           ({"disturbance.comm.packet_loss": 1.0}, "disturbance.comm.packet_loss: must be within [0, 1)"),
           ({"disturbance.comm.delay": 0.005}, "whole multiple of rates.planner_dt"),
           ({"disturbance.comm.packet_loss": 0.1, "dynamics.law": "followerr"},
            "communication faults apply to the laws follower, follower1 and rea")]
    for ov, msg in bad:
        with pytest.raises(scenario.ScenarioError, match=re.escape(msg)):
            scenario.load("paper", ov)


# ----------------------------------------------------------------------------- wind
def test_dryden_scale_lengths_and_standard_deviation():
    """RotorPy's parametrisation (MIL-F-8785C low altitude, h in feet), and sigma is each axis's
    standard deviation (the filter runs from its stationary distribution)."""
    h_ft = 3.5 * 3.281
    np.testing.assert_allclose(dryden_lengths(3.5), [h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 / 3.281] * 2 + [3.5])
    g = Gusts([1.0, 0.5, 0.0], dryden_lengths(3.5), 10.0, 0.002, 400, np.random.default_rng(1))
    x = np.array([g.advance() for _ in range(5000)])  # 10 s, T = L/V up to 2.6 s: many correlation times
    np.testing.assert_allclose(x[:, :, :2].std(axis=(0, 1)), [1.0, 0.5], rtol=0.05)
    assert np.all(x[:, :, 2] == 0.0)
    again = Gusts([1.0, 0.5, 0.0], dryden_lengths(3.5), 10.0, 0.002, 400, np.random.default_rng(1))
    np.testing.assert_array_equal(x[0], again.advance())  # seeded


def test_drag_model_is_mujocos_fluid_model(tmp_path):
    """With the drone file's air set, the coefficients are MuJoCo's inertia-box model: MuJoCo's own
    fluid force on the moving drone in a wind equals the model's."""
    text = F450.read_text().replace('density="0" viscosity="0"', 'density="1.2" viscosity="1.8e-5"')
    path = tmp_path / "f450_air.xml"
    path.write_text(text)
    drone = load_drone(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.gravity[:] = 0
    model.opt.wind[:] = [1.0, -3.0, 0.5]
    data = mujoco.MjData(model)
    data.qvel[:3] = [4.0, 1.0, -2.0]
    mujoco.mj_forward(model, data)
    dm = drag_model(drone, 1.2, 1.8e-5, Wind())
    assert dm.mujoco_fluid
    np.testing.assert_allclose(dm.force_body(data.qvel[:3] - model.opt.wind), data.qfrc_passive[:3], rtol=1e-9)
    air = drag_model(load_drone(F450), 0.0, 0.0, Wind())  # a file without air: the same model at standard air
    np.testing.assert_allclose(air.quad, dm.quad * STANDARD_AIR[0] / 1.2)
    given = drag_model(drone, 0.0, 0.0, Wind(drag=(0.01, 0.02, 0.03), linear_drag=(0.0, 0.0, 0.0)))
    np.testing.assert_array_equal(given.quad, [0.01, 0.02, 0.03])


@pytest.mark.parametrize("air", ["none", "file"])
def test_constant_wind_on_a_hovering_drone_gives_the_predicted_drag(tmp_path, air):
    """A hovering drone in a steady 4 m/s crosswind settles where its tracker's PD holds the drag:
    m kp e = F (no integral action). F from the drag model, within 5 %: through xfrc_applied for a
    file without air, through MuJoCo's own fluid model (model.opt.wind) for a file with it."""
    path = F450
    if air == "file":
        path = tmp_path / "f450_air.xml"
        path.write_text(F450.read_text().replace('density="0" viscosity="0"', 'density="1.2" viscosity="1.8e-5"'))
    wind = Wind(velocity=(0.0, 4.0, 0.0))
    m, log = fly_single(path, "hover", 1.0, 8.0, disturbance=Disturbance(wind=wind))
    drone = load_drone(path)
    dm = drag_model(drone, 1.2 if air == "file" else 0.0, 1.8e-5 if air == "file" else 0.0, wind)
    predicted = dm.force_body(-np.array(wind.velocity))[1]  # the drone at rest in the wind
    settled = log["t"] > 6.0
    e = (log["pos"][settled, 1] - log["ref"][settled, 1]).mean()
    kp = 3.0 ** 2  # TrackerGains().pos_bandwidth ** 2
    assert predicted > 0.3  # 0.35 N at standard air: a real push, 7 % of the weight
    np.testing.assert_allclose(drone.mass * kp * e, predicted, rtol=0.05)
    if air == "none":  # the force applied is the model's (the drone tilts 4 deg: within 1 %)
        np.testing.assert_allclose(log["drag"][settled, 1].mean(), predicted, rtol=0.01)


def test_zero_wind_pushes_nothing_and_gusts_move_each_drone_their_own_way():
    m0, log0 = fly_single(F450, "hover", 1.0, 1.0)
    g = Disturbance(wind=Wind(sigma=(0.5, 0.5, 0.2), altitude=2.0, airspeed=5.0))
    _, a = fly_single(F450, "hover", 1.0, 1.0, disturbance=g, seed=0)
    _, b = fly_single(F450, "hover", 1.0, 1.0, disturbance=g, seed=0)
    _, c = fly_single(F450, "hover", 1.0, 1.0, disturbance=g, seed=1)
    np.testing.assert_array_equal(a["pos"], b["pos"])  # same seed, same gusts
    assert not np.array_equal(a["pos"], c["pos"]) and not np.array_equal(a["pos"], log0["pos"])


# ----------------------------------------------------------------------------- motors
@pytest.mark.parametrize("tau", [0.02, 0.05, 0.1])
def test_motor_lag_is_a_first_order_lag(tau):
    """A commanded step reaches 1 - e^(-t/tau) of itself: the ctrl delivered over each physics step
    is the lag's exact mean over that step; 63 % at t = tau."""
    dt = 0.002
    mo = Motors(Disturbance(motor_tau=tau), 1, np.ones(4), dt)
    out = np.array([mo.deliver(np.full((1, 4), 2.0), k * dt)[0, 0] for k in range(400)])
    t0 = np.arange(400) * dt  # each step [t0, t0 + dt): the mean of 1 + (1 - e^(-t/tau))
    mean = 2.0 - tau / dt * (np.exp(-t0 / tau) - np.exp(-(t0 + dt) / tau))
    np.testing.assert_allclose(out, mean, rtol=1e-12)
    k63 = np.argmax(out >= 1 + (1 - np.exp(-1)))
    assert abs(k63 * dt - tau) <= dt


def test_step_response_slows_as_tau_grows():
    """In MuJoCo: all four rotors commanded from hover to 1.3 x hover. The vertical speed of a lag
    tau is a/(1) (t - tau (1 - e^(-t/tau))): it lags the instant response by tau, growing with tau."""
    drone = load_drone(F450)
    lags = []
    for tau in (0.0, 0.02, 0.05, 0.1):
        scene = build_scene(None, F450, np.array([[0.0, 0.0, 5.0]]), 0.002)
        model, data = scene.model, mujoco.MjData(scene.model)
        mo = Motors(Disturbance(motor_tau=tau), 1, drone.hover_ctrl, 0.002)
        cmd = 1.3 * drone.hover_ctrl[None]
        for k in range(250):
            data.ctrl[scene.actuators[0]] = mo.deliver(cmd, k * 0.002)[0]
            mujoco.mj_step(model, data)
        a = 0.3 * 9.81  # m/s^2 once the thrust has risen
        t = 250 * 0.002
        lag = t - data.qvel[scene.drone_qvel[0] + 2] / a
        predicted = tau * (1 - np.exp(-t / tau)) if tau else 0.0
        assert abs(lag - predicted) < 0.004, (tau, lag, predicted)
        lags.append(lag)
    assert np.all(np.diff(lags) > 0)


def test_tracked_step_with_f450_class_motors_is_unchanged():
    """tau = 20 ms (a few tens of ms: F450 class) leaves the tracked 1 m step within 2 cm of the
    ideal motors' (measured 1.1 cm; the position loop is 3 rad/s, the attitude loop, 30 rad/s,
    tolerates the lag: from about 50 ms on the F450 wobbles, at 60 ms it flips)."""
    _, ideal = fly_single(F450, "step", 1.0, 4.0)
    m, lag = fly_single(F450, "step", 1.0, 4.0, disturbance=Disturbance(motor_tau=0.02))
    assert np.abs(ideal["pos"] - lag["pos"]).max() < 0.02 and "ctrl_delivered" in lag
    assert not np.array_equal(lag["ctrl"], lag["ctrl_delivered"])


@pytest.mark.slow
def test_half_a_rotor_lost_on_one_drone_is_survived_or_named():
    """Drone 3 loses 50 % of rotor 0 from t = 5 s: the report names the drone and says whether it
    survived; a run that fails says so in the summary, with the drone."""
    fault = [{"drone": 3, "rotor": 0, "fraction": 0.5, "t": 5.0}]
    res = swarm.fly(swarm.load_scenario("paper", overrides={"disturbance.motor_fault": fault}))
    rec, = res.metrics["disturbance"]["motor_faults"]
    assert rec["drone"] == 3 and rec["rotor"] == 0 and rec["t_s"] == 5.0
    per = res.metrics["max_tracking_error_per_drone_m"]
    assert rec["max_tracking_error_after_m"] == pytest.approx(per[3], rel=1e-9)  # its error is the fault's
    assert max(per[:3] + per[4:]) < 0.1  # the other drones fly as before
    assert rec["survived"] or not res.success
    line = next(ln for ln in res.summary().splitlines() if "motor fault" in ln)
    assert "drone 3" in line and ("NOT survived" in line) == (not rec["survived"])
    # saturation_fraction is the share of drone-steps with a rotor at its bound: counted here from
    # the logged commands (one sample in 10 physics steps), drone 3 after its fault most of all
    dm = load_drone(res.metrics["drone"])
    at_bound = ((res.log["ctrl"] >= dm.ctrl_max - 1e-9) | (res.log["ctrl"] <= dm.ctrl_min + 1e-9)).any(axis=2)
    assert at_bound[:, 3].mean() > 0.05 and not at_bound[res.log["t"] < 5.0, 3].any()
    assert res.metrics["saturation_fraction"] == pytest.approx(at_bound.mean(), rel=0.1)  # measured: 1 %


def test_a_fault_record_counts_what_came_at_or_after_the_fault_and_survives_only_all_clean():
    """Each motor fault's record by hand: the drone's largest tracking error from the fault's
    instant on (that sample included), the contacts it took part in from then on (as the drone or
    as the other drone of a drone-drone contact), the openings it missed, and survived only when
    all three are clean (the error strictly below the scenario's bound)."""
    from swarm.world.metrics import fault_records
    from swarm.world.records import Contact, Passage
    faults = [MotorFault(0, 0, 0.5, 2.0),   # error 0.5 at its instant; a wall contact then, one before
              MotorFault(1, 1, 0.5, 1.0),   # small error; the other drone of a later drone-drone contact
              MotorFault(2, 2, 0.5, 0.0),   # small error; missed an opening
              MotorFault(3, 3, 0.5, 3.0),   # error exactly at the bound; the contact came before it
              MotorFault(4, 0, 0.5, 1.0),   # clean
              MotorFault(4, 1, 0.5, 10.0)]  # after the last sample: nothing seen
    ts = np.array([0.0, 1.0, 2.0, 3.0])
    err = np.array([[9.0, 0.0, 0.2, 0.0, 9.0],  # each drone's error at each sample, along x
                    [9.0, 0.1, 0.1, 0.0, 0.0],
                    [0.5, 0.1, 0.0, 9.0, 0.1],
                    [0.1, 0.0, 0.1, 0.3, 0.0]])
    ref = np.zeros((4, 5, 3))
    pos = ref + err[..., None] * [1.0, 0.0, 0.0]
    contacts = (Contact(1.0, 0, wall="w", geom="g"), Contact(2.0, 0, wall="w", geom="g"), Contact(2.5, 3, other_drone=1))
    passages = (Passage("slit", "w", False, (None,) * 5, (0, 1, 3, 4), (2,)), Passage("window", "v", True, (None,) * 5, (), ()))
    recs = fault_records(tuple(faults), 0.3, {"t": ts, "pos": pos, "ref_pos": ref}, contacts, passages)
    got = [(r["drone"], r["rotor"], r["t_s"], r["max_tracking_error_after_m"], r["contacts_after"],
            r["missed_openings"], r["survived"]) for r in recs]
    assert got == [(0, 0, 2.0, 0.5, 1, [], False), (1, 1, 1.0, 0.1, 1, [], False),
                   (2, 2, 0.0, 0.2, 0, ["slit"], False), (3, 3, 3.0, 0.3, 0, [], False),
                   (4, 0, 1.0, 0.1, 0, [], True), (4, 1, 10.0, 0.0, 0, [], True)]
    assert [r["fraction"] for r in recs] == [0.5] * 6


# ----------------------------------------------------------------------------- communication
def test_channel_holds_the_last_packet_and_delays_it():
    W = np.array([[1.0, -0.5, 0.0, 2.0]])  # one follower (own column 2 = nl + 0) hearing agents 0, 1, 3
    initial = np.zeros((4, 1))
    ch = CommChannel(W, 2, 0.0, 3, np.random.default_rng(0), initial)
    assert ch.links == 3
    got = []
    for k in range(8):
        packets = np.full((4, 1), float(k + 1))  # every agent sends k + 1 at step k
        corr = ch.step(packets)
        # correction = sum_j w_ij (received_j - current_j): received = k - 2 (sent 3 steps before), or the start's 0
        received = k + 1 - 3 if k >= 3 else 0.0
        got.append(corr[0, 0])
        assert corr[0, 0] == pytest.approx((1.0 - 0.5 + 2.0) * (received - (k + 1)))
    lossy = CommChannel(W, 2, 0.5, 0, np.random.default_rng(0), initial)
    for k in range(2000):
        lossy.step(np.full((4, 1), float(k)))
    assert abs(lossy.stats()["lost_fraction"] - 0.5) < 0.03 and lossy.stats()["max_age_steps"] >= 5


def test_packet_loss_zero_equals_the_baseline():
    a = swarm.plan(swarm.load_scenario("paper"))
    b = swarm.plan(swarm.load_scenario("paper", overrides={"disturbance.comm.packet_loss": 0.0}))
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.inputs, b.inputs)


def test_packet_loss_half_still_converges_planner_only():
    """Half of every link's packets lost (the last received value held): the followers still reach
    their formation once the maneuver is over (final error below 1e-3 m; the run succeeds)."""
    res = swarm.plan(swarm.load_scenario("paper", overrides={"disturbance.comm.packet_loss": 0.5}))
    assert res.success and res.follower_error_final < 1e-3 and res.leader_error_final < 1e-3
    clean = swarm.plan(swarm.load_scenario("paper"))
    assert res.follower_error_max > clean.follower_error_max  # the loss is felt during the maneuver
    delayed = swarm.plan(swarm.load_scenario("paper", overrides={"disturbance.comm.packet_loss": 0.5,
                                                                 "disturbance.comm.delay": 0.02}))
    assert delayed.follower_error_final < 1e-2


def test_measurement_noise_reaches_the_planner():
    """noise = 0.01 (paper units, the sigma of y = C x + nu) moves the planner's agents' positions
    off the noiseless run, by a little: measured 0.016, under 5 sigma."""
    quiet = swarm.plan(swarm.load_scenario("paper", overrides={"duration": 3.0}))
    noisy = swarm.plan(swarm.load_scenario("paper", overrides={"noise": 0.01, "duration": 3.0}))
    gap = np.abs(noisy.states - quiet.states)[:, :, 0].max()
    assert 1e-3 < gap < 0.05


def test_comm_faults_do_not_move_the_noise_draws():
    """The losses have their own random stream: with noise on, switching them on changes only what
    the followers receive (the leaders, who receive nothing, fly the same)."""
    sc = swarm.load_scenario("paper", overrides={"noise": 0.01, "duration": 3.0})
    lossy = swarm.load_scenario("paper", overrides={"noise": 0.01, "duration": 3.0,
                                                    "disturbance.comm.packet_loss": 0.3})
    a, b = swarm.plan(sc), swarm.plan(lossy)
    lead = list(sc.formation.leaders)
    np.testing.assert_allclose(a.states[:, lead], b.states[:, lead], atol=1e-9)
    assert stream(0, "comm").random() != np.random.default_rng(0).random()


@pytest.mark.parametrize("tau", [0.02, 1.0, 1e6, 1e12, 1e20])
def test_a_slow_motor_lags_by_its_exact_step_factor_never_none_or_negative(tau):
    """alpha = 1 - e^(-dt/tau) by expm1 and beta = 1 - (1 - e^(-h))/h by its series for small h:
    at tau = 1e12 s the naive 1 - exp(-dt/tau) rounds to 8e-4 of the true 2e-15, at 1e20 to zero (no lag)."""
    dt = 0.002
    m = Motors(Disturbance(motor_tau=tau), 1, np.ones(4), dt)
    h = dt / tau
    assert m.alpha == pytest.approx(-np.expm1(-h), rel=1e-12) and 0 < m.alpha <= h
    assert 0 < m.beta < 1 and m.beta == pytest.approx(h / 2 if h < 1e-6 else 1 + np.expm1(-h) / h, rel=1e-9)
