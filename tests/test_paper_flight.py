"""The paper demo in physics, pinned at measured baselines with stated headroom.

Expected crossing times are worked out by hand from the paper's geometry (the README's
table): the formation moves at 6 m/s with b(t) = 6t from t = 2.5 s, so agent i crosses a wall
at x_w when 6t + x_i = x_w. The shapes' x-coordinates come from the scenario's g_l and, for the
followers, from g_f = -Omega_ff^-1 Omega_fl g_l with the paper's matrices of eq. (pao).
"""

import numpy as np
import pytest

import swarm

SPEED = 6.0
# x of each agent in each shape: flat (eq. po1), the colinear file, the flat shape at half scale
FLAT_X = [6, 0, 0, 0, -6, -6, -6]
FILE_X = [6, 3, 0, -2, -4, -7, -9]     # followers: Omega_ff g = -Omega_fl g_l, by hand (8/-2, -14/2, -7-2)
HALF_X = [3, 0, 0, 0, -3, -3, -3]
EXPECTED = {"flat-slit": (22.5, FLAT_X), "single-file-window": (49.5, FILE_X), "tilted-slot": (82.5, HALF_X)}


@pytest.fixture(scope="module")
def flight():
    return swarm.fly(swarm.load_scenario("paper"))


@pytest.mark.slow
@pytest.mark.parametrize("opening", list(EXPECTED))
def test_crossing_windows_match_the_hand_worked_timing(flight, opening):
    x_wall, xs = EXPECTED[opening]
    want = (x_wall - np.array(xs, float)) / SPEED
    got = np.array(flight.passage(opening).crossing_times, float)
    # crossings are detected at the first 2 ms physics step past the plane, and the drones track
    # their references to about 2 cm (3 ms at 6 m/s): 10 ms is three times that
    np.testing.assert_allclose(got, want, atol=0.01)


@pytest.mark.slow
def test_distances_clearance_and_tracking_at_measured_baselines(flight):
    m = flight.metrics
    # the closest pair is 2 m apart in the colinear file; measured 1.94 m (tracking errors)
    assert flight.min_interagent_distance > 1.8
    # the slit is 1.2 m tall and the drone's radius 0.30 m: 0.30 m at best; measured 0.296 m
    assert 0.28 < flight.min_wall_clearance <= 0.30 + 1e-9
    # measured 2.2 cm max and 0.36 cm RMS: twice that
    assert flight.max_tracking_error < 0.045 and flight.rms_tracking_error < 0.008
    assert m["formation_error_final"] < 1e-6
    # the log's ideal reference p* (world frame) is where the drones fly: within the tracking
    # error at every sample of the maneuver (measured 2.2 cm, the max tracking error; twice that)
    late = flight.log["t"] > flight.scenario.t_start
    gap = np.linalg.norm(flight.log["pos"][late] - flight.log["ref_star"][late], axis=-1)
    assert gap.max() < 0.045


@pytest.mark.slow
def test_planner_followers_stay_on_the_formation_during_the_maneuver(flight):
    """The planner's followers, which never see the maneuver, track their converged targets
    g_f throughout the shape changes: measured 2e-5 m (implicit switching); 1 mm is 50x that."""
    from swarm.planning.targets import desired_positions
    sc, log = flight.scenario, flight.log
    fol = list(sc.formation.followers)
    star = desired_positions(sc.formation, sc.schedule, log["plan_t"], 0)[0]  # at the planner's own clock
    err = np.linalg.norm(log["plan_x"][:, fol, 0] - star[:, fol], axis=-1)
    assert len(err) > 1000 and err.max() < 1e-3


@pytest.mark.slow
def test_crossing_above_the_wall_is_not_a_passage(tmp_path):
    """Drones that cross a wall's plane above its top (no ceiling, the wall 3 m tall, the formation
    at 3.5 and 9.5 m) touch nothing and still fail the wall: a crossing counts inside an opening."""
    text = (swarm.scenario.resolve("paper").read_text()
            .replace("height = 11.0", "height = 3.2").replace("ceiling = true", "ceiling = false")
            .replace("duration = 27.0", "duration = 8.0").replace("altitude = 3.5", "altitude = 6.0"))
    # only the slit's wall: the flat formation flies at z = 4 m, above the wall's 3.2 m top
    text = text[:text.index("[[world.corridor.wall]]\nname = \"window-wall\"")] + text[text.index("[rates]"):]
    p = tmp_path / "low_wall.toml"
    p.write_text(text)
    res = swarm.fly(swarm.load_scenario(p))
    slit = res.passage("flat-slit")
    assert res.wall_contacts == () and not res.success and not slit.passed
    assert set(slit.blocked) == set(range(7)) and slit.through == ()
    assert all(t is not None for t in slit.crossing_times)  # they did cross the plane
