"""The planner in a second process: the same flight to the bit, its failures raised by the loop,
no process left behind, and the cases where the planner stays in the loop's process."""

import multiprocessing as mp
import os
import threading
from dataclasses import replace

import numpy as np
import pytest

import swarm
from swarm import build
from swarm.world import loop
from swarm.world.planproc import ProcessFeed, use_process


def _sim(sc):
    return build.make_sim(sc, visual=False, gains=build.make_gains(sc))


def _fly(sc, process: bool):
    sim = _sim(sc)
    return sim, loop.simulate(sim, planner_process=process)


@pytest.fixture(scope="module")
def paper():
    return swarm.load_scenario("paper")


@pytest.mark.slow
def test_the_planner_in_a_process_flies_the_same_flight_to_the_bit(paper):
    sc = replace(paper, duration=12.0)  # the slit and its crossing
    (s0, one), (s1, two) = _fly(sc, False), _fly(sc, True)
    assert type(s0.feed).__name__ == "PlanFeed" and isinstance(s1.feed, ProcessFeed)
    assert one.log.keys() == two.log.keys()
    for k in one.log:
        np.testing.assert_array_equal(one.log[k], two.log[k], err_msg=k)
    a, b = one.metrics.as_json(), two.metrics.as_json()
    for key in ("wall_time_s", "real_time_factor"):
        a.pop(key), b.pop(key)
    assert a == b
    assert not mp.active_children()  # the planner's process ended with the run


@pytest.mark.parametrize("process", [False, True])
def test_the_log_keeps_no_view_of_the_planners_chunks(paper, process):
    """The intervals are views of a chunk of planner steps (64 of them: 35 MB at 1,000 drones); a
    log row that kept one would keep its whole chunk alive (swarm1000 peaked at 4.6 GB, not 1.1)."""
    from swarm.world.flightlog import FlightLog

    sim = _sim(replace(paper, duration=1.0))
    sim.plan_ahead(process=process)
    try:
        log = FlightLog(sim, paper.corridor.walls)
        for _ in range(3):
            for _ in range(10):
                sim.step()
            log.record()
        chunk = (sim.plan.refs, sim.plan.x, sim.plan.u, *sim.plan.after[1:])
        for key, rows in log.rows.items():
            for row in rows:
                if isinstance(row, np.ndarray):
                    assert not any(np.shares_memory(row, c) for c in chunk), key
    finally:
        sim.close()


@pytest.mark.parametrize("fail_at", [150, 400])
def test_a_planner_that_fails_late_is_raised_where_the_planner_in_the_loop_would_raise_it(paper, fail_at):
    """The planner runs up to two chunks ahead of a slow loop (an observer that takes its time):
    its failure in the planner's process reaches the loop only after every chunk before it is
    flown, at the same step as with the planner in the loop's process."""
    import time

    def fly(process: bool) -> list:
        sim = _sim(replace(paper, duration=3.0))
        step, calls, seen = sim.planner.step, [], []

        def failing_step():
            calls.append(1)
            if len(calls) > fail_at:
                raise FloatingPointError("the state is not finite")
            step()

        def observer(t, *_):
            seen.append(t)
            time.sleep(0.005)

        sim.planner.step = failing_step
        with pytest.raises(FloatingPointError):
            loop.simulate(sim, planner_process=process, observer=observer)
        return seen

    assert fly(True) == fly(False)


def test_a_planner_that_fails_in_its_process_raises_its_exception_in_the_loop(paper):
    sim = _sim(replace(paper, duration=2.0))
    step, calls = sim.planner.step, []

    def failing_step():
        calls.append(1)
        if len(calls) > 100:
            raise FloatingPointError("the state is not finite")
        step()

    sim.planner.step = failing_step  # forked with the planner
    with pytest.raises(FloatingPointError, match=r"^the state is not finite") as raised:
        loop.simulate(sim, planner_process=True)
    assert str(raised.value) == "the state is not finite"  # its own text; where it happened in a note
    assert "in the planner's process" in raised.value.__notes__[0] and "failing_step" in raised.value.__notes__[0]
    assert not calls  # the loop's own planner never stepped: its process did
    assert not mp.active_children()


def test_a_run_past_its_timeout_leaves_no_planner_process(paper):
    sim = _sim(paper)
    with pytest.raises(TimeoutError):
        loop.simulate(sim, timeout=1e-6, planner_process=True)
    assert not mp.active_children()


def test_the_planner_stays_in_the_loops_process_on_busy_cores_from_a_thread_and_with_comm_faults(paper,
                                                                                                monkeypatch):
    sim = _sim(replace(paper, duration=1.0))
    feed = sim._feed(loop.PLAN_AHEAD)
    cores = len(os.sched_getaffinity(0))
    monkeypatch.setattr(os, "getloadavg", lambda: (float(cores), 0.0, 0.0))
    assert not use_process(feed)  # other work fills the cores: a second process would only compete
    monkeypatch.setattr(os, "getloadavg", lambda: (cores - 0.5, 0.0, 0.0))
    assert use_process(feed) == (cores >= 2)
    seen = []
    worker = threading.Thread(target=lambda: seen.append(use_process(feed)))
    worker.start()
    worker.join()
    assert seen == [False]  # a forked thread could hold a lock the planner needs
    faulty = swarm.load_scenario("paper", overrides={"disturbance.comm.packet_loss": 0.2})
    assert not use_process(_sim(faulty)._feed(loop.PLAN_AHEAD))  # their statistics live in the planner


def test_a_numerical_failure_in_the_planners_process_is_the_clis_one_line(tmp_path, monkeypatch, capsys):
    """The CLI turns numpy's RuntimeWarnings into one line and exit 2; from the planner's process too."""
    from swarm.cli import main
    from swarm.planning.planner import Planner

    step, calls = Planner.step, [0]

    def overflowing(self):
        calls[0] += 1
        if calls[0] > 50:
            np.multiply(np.array([1e308]), 1e308)  # numpy's overflow warning, an error under the CLI
        step(self)

    monkeypatch.setattr(Planner, "step", overflowing)
    assert main(["run", "paper", "--quiet", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm run: error: numerical failure (overflow encountered in multiply)") and "\n" not in err
    assert not (tmp_path / "run" / "metrics.json").exists() and not mp.active_children()


def test_the_planners_process_ends_when_the_loops_process_is_killed(tmp_path):
    """SIGKILL gives the loop no chance to close: the kernel's parent-death signal ends the planner."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import sys, swarm; from swarm import build; from swarm.world import loop; "
            "sc = swarm.load_scenario('paper'); sim = build.make_sim(sc, visual=False, gains=build.make_gains(sc)); "
            "sim.plan_ahead(process=True); print(sim.feed._proc.pid, flush=True); import time; time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    child = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=30)

    def running() -> bool:  # a zombie (exited, not yet reaped by init) does not run
        try:
            return open(f"/proc/{child}/stat").read().split()[2] != "Z"
        except FileNotFoundError:
            return False

    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and running():
        time.sleep(0.05)
    assert not running(), "the planner's process outlived the loop's"
