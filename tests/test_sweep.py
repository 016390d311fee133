"""`swarm sweep` / swarm.sweep: the grid on Dask, rows equal to single runs, resume, error rows."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

import swarm
from swarm.cli import main
from swarm.errors import UsageError
from swarm.sweeps import _TIMING, flatten, fly_row, grid_cells, parse_vary, wilson_interval

SHORT = {"duration": 2.0}  # the paper's first 2 s: the same loop, a tenth of the time
GRID = {"noise": [0.0, 0.01], "disturbance.wind.speed": [0.0, 2.0]}


def _same_metrics(row: dict, metrics: dict) -> None:
    """The row holds every scalar metric of the run, the same values (timings aside)."""
    want = {k: v for k, v in flatten(metrics).items() if k not in _TIMING}
    got = {k: row[k] for k in want}
    assert got == want


def test_wilson_interval_golden_values():
    """Wilson (1927) score interval at 95 %: 0/20, 10/20 and 20/20 (by hand: z = 1.96)."""
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert wilson_interval(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(20, 20) == pytest.approx((0.8389, 1.0), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for n in range(1, 60):  # the rate itself lies inside, to the bit, at 0 and at n successes too
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_the_figure_of_a_sweep_whose_runs_all_fail_or_all_pass_is_drawn(tmp_path):
    from swarm.sweep_plot import sweep_figure
    for ok, runs in ((0, 6), (10, 10)):
        cell = {"values": {}, "runs": runs, "errors": 0, "successes": ok, "success_rate": ok / runs}
        assert sweep_figure([], [cell], tmp_path / f"{ok}.png").stat().st_size > 1000
        cells = [{**cell, "values": {"noise": v}} for v in (0.0, 0.01)]
        assert sweep_figure(["noise"], cells, tmp_path / f"{ok}-curve.png").stat().st_size > 1000


def test_vary_values_are_read_as_toml():
    assert parse_vary("disturbance.wind.speed=0,2,4.5") == ("disturbance.wind.speed", [0, 2, 4.5])
    assert parse_vary("disturbance.wind.velocity=[0,4,0],[0, 8, 0]") == ("disturbance.wind.velocity",
                                                                        [[0, 4, 0], [0, 8, 0]])
    assert parse_vary('world.start="hover",ground') == ("world.start", ["hover", "ground"])
    for bad in ("noise", "noise=", "=1,2", "noise=1,,2"):
        with pytest.raises(UsageError):
            parse_vary(bad)
    keys, cells = grid_cells([("a", [1, 2]), ("b", ["x", "y", "z"])])
    assert keys == ("a", "b") and len(cells) == 6 and cells[1] == {"a": 1, "b": "y"}


def test_bad_vary_exits_2_with_one_line_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "s"
    for args in (["--vary", "disturbance.wind.sped=0,2"], ["--vary", "disturbance.wind.speed=0,-2"],
                 ["--vary", "world.corridor.wall[0].opening[0].width=14,30"], ["--vary", "noise"],
                 ["--vary", "noise=0,1", "--vary", "noise=2"]):
        assert main(["sweep", "paper", *args, "--seeds", "2", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("swarm sweep: error:") and "\n" not in err
        assert not out.exists()  # nothing ran, nothing written
    main(["sweep", "paper", "--vary", "world.corridor.wall[0].opening[0].width=14,30", "--seeds", "1", "--out",
          str(out)])
    assert "opening 'flat-slit' reaches outside its wall" in capsys.readouterr().err


@pytest.mark.slow
def test_a_2x2_grid_of_3_seeds_on_2_workers_equals_the_runs_one_by_one(tmp_path):
    res = swarm.sweep("paper", GRID, seeds=3, out=tmp_path / "s", workers=2, overrides=SHORT, progress=False)
    assert len(res.rows) == 12 and res.ran == 12 and not res.errors
    assert len({r["key"] for r in res.rows}) == 12
    with open(res.csv) as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 12 and {"noise", "disturbance.wind.speed", "seed", "success", "error", "run_wall_s",
                                 "max_tracking_error_m", "min_interagent_distance_m"} <= set(table[0])
    for row in res.rows:
        sc = swarm.load_scenario("paper", overrides={**SHORT, "noise": row["noise"],
                                                     "disturbance.wind.speed": row["disturbance.wind.speed"]})
        _same_metrics(row, swarm.fly(sc, seed=row["seed"]).metrics)
    summary = json.loads(res.summary.read_text())
    assert [c["values"] for c in summary["cells"]] == [c for c in grid_cells(GRID)[1]]
    cell = summary["cells"][3]
    assert cell["runs"] == 3 and cell["wilson_95"] == list(wilson_interval(cell["successes"], 3))
    assert res.figure.is_file() and res.figure.stat().st_size > 1000


@pytest.mark.slow
def test_a_resumed_sweep_runs_only_what_is_missing_and_duplicates_nothing(tmp_path):
    out = tmp_path / "s"
    first = swarm.sweep("paper", GRID, seeds=2, out=out, workers=1, overrides=SHORT, progress=False)
    assert first.ran == 8
    (out / "runs" / f"{first.rows[0]['key']}.json").unlink()  # a run lost (say, never written)
    again = swarm.sweep("paper", GRID, seeds=3, out=out, workers=1, overrides=SHORT, progress=False)
    assert (again.ran, again.skipped, len(again.rows)) == (5, 7, 12)
    assert len({r["key"] for r in again.rows}) == 12 and len(list((out / "runs").glob("*.json"))) == 12
    with open(again.csv) as fh:
        assert len(list(csv.DictReader(fh))) == 12


@pytest.mark.slow
def test_a_sweep_interrupted_while_its_workers_start_says_one_line_and_leaves_no_process(tmp_path):
    """Ctrl-C (SIGINT to the process group) the moment the workers' server has started, while it
    imports and the cluster waits for it: one line, exit 130, and no process of the sweep left.
    The server used to die with a traceback, and the half-started cluster leaked semaphores."""
    import psutil

    args = [sys.executable, "-m", "swarm.cli", "sweep", "paper", "--vary", "noise=0,0.01", "--seeds", "2", "--out",
            str(tmp_path / "s"), "--workers", "2", "--set", "duration=1", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    me, t0 = psutil.Process(proc.pid), time.time()

    def server_started():
        try:
            return any("forkserver" in " ".join(c.cmdline()) for c in me.children())
        except psutil.Error:
            return False
    while time.time() - t0 < 60 and proc.poll() is None and not server_started():
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and err == "swarm sweep: interrupted\n", err
    t0 = time.time()
    while time.time() - t0 < 10 and _alive_in_group(proc.pid):
        time.sleep(0.1)
    assert not _alive_in_group(proc.pid)


def _rows_written(out) -> int:
    """The run files under their final names (not a row being written, ``.KEY.*.json``)."""
    return sum(not p.name.startswith(".") for p in (out / "runs").glob("*.json"))


def _alive_in_group(pgid: int) -> list:
    import psutil

    def alive(p):
        try:
            return os.getpgid(p.pid) == pgid and p.status() != psutil.STATUS_ZOMBIE
        except (psutil.Error, OSError):
            return False
    return [p.pid for p in psutil.process_iter() if alive(p)]


@pytest.mark.slow
def test_an_interrupted_sweep_resumed_completes_with_no_duplicates(tmp_path):
    """`swarm sweep` stopped by Ctrl-C (SIGINT to its process group) after a few runs: one line,
    exit 130. Started again with the same --out, it flies only the rest, and results.csv has each
    run once."""
    out = tmp_path / "s"
    args = [sys.executable, "-m", "swarm.cli", "sweep", "paper", "--vary", "noise=0,0.01", "--seeds", "4", "--out",
            str(out), "--workers", "2", "--set", "duration=3", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t0 = time.time()
    while time.time() - t0 < 120 and _rows_written(out) < 2 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the command and its workers
    _, err = proc.communicate(timeout=120)
    done = _rows_written(out)
    assert proc.returncode == 130 and err == "swarm sweep: interrupted\n", err  # no worker's traceback
    assert 2 <= done < 8 and not (out / "results.csv").exists()
    assert main(["sweep", "paper", "--vary", "noise=0,0.01", "--seeds", "4", "--out", str(out), "--workers", "2",
                 "--set", "duration=3", "--quiet"]) == 0
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and len({r["key"] for r in rows}) == 8 and all(r["error"] == "" for r in rows)


@pytest.mark.slow
def test_a_run_that_raises_is_an_error_row_and_the_sweep_goes_on(tmp_path):
    """A 0.4 s planner step passes the file's checks but the planner refuses it (RK4 cannot resolve
    the loop): that run is an error row with the message; the other cell flies."""
    res = swarm.sweep("paper", {"rates.planner_dt": [0.004, 0.4]}, seeds=2, out=tmp_path / "s", workers=1,
                      overrides=SHORT, progress=False)
    bad = [r for r in res.rows if r["rates.planner_dt"] == 0.4]
    good = [r for r in res.rows if r["rates.planner_dt"] == 0.004]
    assert len(bad) == 2 and all("too long for this closed loop" in r["error"] for r in bad)
    assert all(r["error"] == "" and r["max_tracking_error_m"] < 0.05 for r in good)
    assert [c["errors"] for c in res.cells] == [0, 2] and res.cells[1]["success_rate"] == 0.0
    assert main(["sweep", "paper", "--vary", "rates.planner_dt=0.004,0.4", "--seeds", "2", "--out",
                 str(tmp_path / "s"), "--set", "duration=2", "--quiet"]) == 1  # done, but with error rows


def test_a_run_past_its_timeout_stops():
    sc = swarm.load_scenario("paper", overrides=SHORT)
    with pytest.raises(TimeoutError, match=rf"^paper: the run exceeded its 1e-09 s wall-time limit "
                                           rf"\(at t = .* s of {sc.t_start + sc.duration:g} s\)$"):
        swarm.fly(sc, timeout=1e-9)


def test_a_failing_run_becomes_a_row_on_the_worker_side():
    sc = swarm.load_scenario("paper", overrides=SHORT)
    row = fly_row(sc.source, str(sc.path), 0, 1e-9)
    assert row["error"].startswith("TimeoutError: paper: the run exceeded") and row["run_wall_s"] > 0
    assert os.fspath(sc.path).endswith("paper.toml")


# ----------------------------------------------------------------------------- a grid is a set; resume repairs
VECTOR = {"disturbance.wind.velocity": [[0, 0, 0], [0, 2, 0]], "noise": [0.0, 0.01]}
ONE_SECOND = {"duration": 1.0}


@pytest.mark.parametrize("argv, match", [
    (["--vary", "noise=0,0.0,0.01"], r"vary noise: the value 0.0 is given twice \(0 and 0.0\)"),
    (["--vary", "noise=0.01,0.01"], r"vary noise: the value 0.01 is given twice"),
    (["--vary", "disturbance.wind.velocity=[0,2,0],[0.0,2.0,0]"], r"vary disturbance.wind.velocity: the value"),
    (["--vary", "seed=5,6"], r"vary seed: .*--seeds"),
    (["--vary", "noise=0", "--seeds", "100000000000000000000"], r"--seeds.*between 1 and 10000"),
    (["--vary", "noise=0", "--scheduler", ""], r"--scheduler '': not a scheduler address"),
    (["--vary", "noise=0", "--scheduler", "not an address"], r"not a scheduler address"),
    (["--vary", "noise=0", "--scheduler", "tcp://127.0.0.1:1"], r"nothing answers at 127.0.0.1:1"),
])
def test_a_grid_that_is_not_a_set_of_cells_or_a_bad_scheduler_is_refused_before_anything(tmp_path, capsys, argv,
                                                                                           match):
    out = tmp_path / "s"
    assert main(["sweep", "paper", *argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm") and err.count("\n") == 1 and re.search(match, err), err
    assert not out.exists()


def test_a_designed_scenarios_cells_are_designed_before_any_run(tmp_path, capsys):
    """design = "auto": the 0.5 m margin leaves the flat slit too small; refused (exit 2) before
    anything flies, naming the opening and the cell."""
    out = tmp_path / "s"
    assert main(["sweep", "paper_design", "--vary", "maneuver.margin=0.1,0.5", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "opening[0]" in err and "maneuver.margin = 0.5" in err and err.count("\n") == 1, err
    assert not out.exists()


def test_an_out_folder_holding_the_sweeps_names_the_wrong_way_is_refused(tmp_path, capsys):
    for name, make in (("runs", lambda p: p.write_text("x")), ("results.csv", lambda p: p.mkdir()),
                       ("summary.json", lambda p: p.mkdir())):
        out = tmp_path / name.replace(".", "_")
        out.mkdir()
        make(out / name)
        assert main(["sweep", "paper", "--vary", "noise=0", "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"{out / name}: is a" in err and err.count("\n") == 1, err
        assert sorted(p.name for p in out.iterdir()) == [name]
    from swarm.sweeps import _run_key
    out = tmp_path / "folder_run"
    sc = swarm.load_scenario("paper")
    (out / "runs" / f"{_run_key(str(sc.path), {}, {'noise': 0.0}, 0)}.json").mkdir(parents=True)
    assert main(["sweep", "paper", "--vary", "noise=0.0", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is a folder, where the sweep writes a run" in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_a_resume_over_damaged_run_files_flies_them_again_and_every_run_counts_once(tmp_path):
    """A vector-valued grid of 4 cells x 2 seeds; five run files then damaged (empty, cut short,
    ``[]``, a table of other keys, another run's row): the resume flies exactly those five. Rows, results.csv and
    summary.json agree run for run, the rows equal single flights, and the figure is drawn."""
    out = tmp_path / "s"
    first = swarm.sweep("paper", VECTOR, seeds=2, out=out, workers=1, overrides=ONE_SECOND, progress=False)
    assert (first.ran, first.skipped, len(first.rows)) == (8, 0, 8) and not first.errors
    damaged = [r["key"] for r in first.rows[::2]]
    for key, text in zip(damaged, ("", '{"error": "", "succ', "[]", '{"foo": 1}')):
        (out / "runs" / f"{key}.json").write_text(text)
    other = out / "runs" / f"{first.rows[3]['key']}.json"
    (out / "runs" / f"{first.rows[1]['key']}.json").write_text(other.read_text())
    damaged.append(first.rows[1]["key"])
    again = swarm.sweep("paper", VECTOR, seeds=2, out=out, workers=1, overrides=ONE_SECOND, progress=False)
    assert (again.ran, again.skipped, len(again.rows)) == (5, 3, 8) and not again.errors
    assert [r["key"] for r in again.rows] == [r["key"] for r in first.rows]
    for key in damaged:
        assert json.loads((out / "runs" / f"{key}.json").read_text())["error"] == ""
    with open(again.csv) as fh:
        table = list(csv.DictReader(fh))
    assert [t["key"] for t in table] == [r["key"] for r in again.rows]
    summary = json.loads(again.summary.read_text())
    assert summary["runs"] == 8 == sum(c["runs"] for c in summary["cells"])
    assert [c["runs"] for c in summary["cells"]] == [2, 2, 2, 2]
    assert [c["values"] for c in summary["cells"]] == grid_cells(VECTOR)[1]
    for cell in summary["cells"]:
        mine = [r for r in again.rows if all(r[k] == v for k, v in cell["values"].items())]
        assert cell["successes"] == sum(r["success"] for r in mine)
    assert json.loads(table[2]["disturbance.wind.velocity"]) == [0, 0, 0]
    assert again.figure.is_file() and again.figure.stat().st_size > 1000
    for row in (again.rows[0], again.rows[1], again.rows[7]):  # re-flown; flown after the worker kept its parts
        sc = swarm.load_scenario("paper", overrides={**ONE_SECOND, **{k: row[k] for k in VECTOR}})
        _same_metrics(row, swarm.fly(sc, seed=row["seed"]).metrics)


@pytest.mark.skipif(sys.platform == "win32", reason="no forkserver")
def test_the_local_workers_fork_from_a_server_that_has_imported_what_a_run_needs(tmp_path, monkeypatch):
    """A local worker starts with MuJoCo, numba and the physics loop imported (forked from the
    server that imported them once), not as a fresh interpreter importing them again; a later
    sweep's workers, forked from the same server, still read the gains cache the caller names now."""
    from swarm import sweep_cluster

    def seen():
        modules = sorted(m for m in ("mujoco", "numba", "swarm.world.loop", "swarm.build") if m in sys.modules)
        return modules, os.environ.get("SWARM_CACHE_DIR")

    got = []
    for folder in ("first", "second"):
        monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path / folder))
        with sweep_cluster._forked_workers(local=True):
            client, cluster = sweep_cluster._connect(1, None)
            try:
                got.extend(client.run(seen).values())
            finally:
                client.close()
                cluster.close()
    modules = ["mujoco", "numba", "swarm.build", "swarm.world.loop"]
    assert got == [(modules, str(tmp_path / "first")), (modules, str(tmp_path / "second"))]


@pytest.mark.parametrize("interrupted", [True, False])
def test_what_dask_logs_while_an_interrupted_sweep_closes_is_not_shown(tmp_path, monkeypatch, interrupted):
    """Closing a sweep stopped by Ctrl-C, the scheduler may log the keys it could no longer
    gather: after "swarm sweep: interrupted" that was a stray traceback. Dask's loggers are
    silent while such a sweep closes, and as they were after it; a sweep that ends is closed as
    it always was, its loggers heard."""
    import logging

    import distributed

    from swarm import sweep_cluster

    seen = []
    handler = logging.Handler(logging.ERROR)  # what a sweep's cluster shows (silence_logs=ERROR)
    handler.emit = lambda record: seen.append(record.getMessage())
    logging.getLogger("distributed").addHandler(handler)
    close = distributed.Client.close

    def noisy_close(client, *args, **kwargs):
        if client.status != "closed":  # not an earlier test's client, closed again as it is collected
            logging.getLogger("distributed.scheduler").error("Couldn't gather keys")
            logging.getLogger("distributed.client").error("Stream is closed")
        return close(client, *args, **kwargs)

    monkeypatch.setattr(distributed.Client, "close", noisy_close)
    if interrupted:
        monkeypatch.setattr(sweep_cluster.Progress, "tick", lambda self: (_ for _ in ()).throw(KeyboardInterrupt))
    levels = {n: logging.getLogger(n).level for n in ("distributed", "distributed.scheduler", "distributed.client")}
    try:
        if interrupted:
            with pytest.raises(KeyboardInterrupt):
                swarm.sweep("paper", {"noise": [0.0]}, seeds=2, out=tmp_path / "s", workers=1, overrides=ONE_SECOND,
                            progress=False)
        else:
            swarm.sweep("paper", {"noise": [0.0]}, seeds=1, out=tmp_path / "s", workers=1, overrides=ONE_SECOND,
                        progress=False)
    finally:
        logging.getLogger("distributed").removeHandler(handler)
    assert {n: logging.getLogger(n).level for n in levels} == levels
    assert set(seen) == (set() if interrupted else {"Couldn't gather keys", "Stream is closed"})


async def _heartbeat_to_a_gone_scheduler(dask_worker):
    """In a worker: its heartbeat when the scheduler has gone, a result the client no longer takes,
    and a critical message; what the worker's Dask loggers pass on (at ERROR and above, as a
    sweep's cluster shows them)."""
    import logging

    class Gone:
        async def heartbeat_worker(self, **_):
            raise OSError("the scheduler has closed")

    seen = []
    handler = logging.Handler(logging.ERROR)
    handler.emit = lambda record: seen.append(record.getMessage())
    logger = logging.getLogger("distributed")
    logger.addHandler(handler)
    scheduler, dask_worker.scheduler = dask_worker.scheduler, Gone()
    try:
        await dask_worker.heartbeat()
        logging.getLogger("distributed.worker").error("failed during get data with tcp://127.0.0.1:1 -> None")
        logging.getLogger("distributed.worker").critical("a critical message")
    finally:
        dask_worker.scheduler = scheduler
        logger.removeHandler(handler)
    return seen


@pytest.mark.parametrize("preload", [["swarm.sweep_worker"], []])
def test_a_local_worker_logs_only_dasks_critical_messages(preload):
    """A local cluster's scheduler closes before its workers do, and the client before either:
    a heartbeat in between, or a result the client no longer takes, printed a traceback after a
    sweep's last line (seen on an interrupted one). A sweep's workers show Dask's critical
    messages only; workers without the preload show the rest too."""
    from distributed import Client, LocalCluster

    from swarm import sweep_cluster

    with sweep_cluster._forked_workers(local=True), LocalCluster(
            n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None, preload=preload) as cluster, \
            Client(cluster) as client:
        (seen,) = client.run(_heartbeat_to_a_gone_scheduler).values()
    errors = ["Failed to communicate with scheduler during heartbeat.",
              "failed during get data with tcp://127.0.0.1:1 -> None"]
    assert seen == (["a critical message"] if preload else [*errors, "a critical message"])


def test_a_worker_keeps_what_runs_share_and_rebuilds_what_their_overrides_touch(monkeypatch):
    """In one worker process: a second seed reuses the scenario, the gains and the scene; a wind
    (a disturbance) reuses the gains and the scene; a wider opening rebuilds the scene only. The
    rows are those of single flights."""
    from swarm import sweep_worker
    monkeypatch.setattr(sweep_worker, "_CACHES", {})
    sc = swarm.load_scenario("paper", overrides=ONE_SECOND)

    def tables(**cell):
        return swarm.sweeps._tables(sc, cell)

    def sizes():
        return {k: len(v) for k, v in sweep_worker._CACHES.items()}
    rows = [fly_row(tables(), str(sc.path), 0, None), fly_row(tables(), str(sc.path), 1, None)]
    assert sizes() == {"scenario": 1, "gains": 1, "drone": 1, "scene": 1}
    rows.append(fly_row(tables(**{"disturbance.wind.speed": 2.0}), str(sc.path), 1, None))
    assert sizes() == {"scenario": 2, "gains": 1, "drone": 1, "scene": 1}
    wider = {"world.corridor.wall[0].opening[0].width": 14.5}
    rows.append(fly_row(tables(**wider), str(sc.path), 0, None))
    assert sizes() == {"scenario": 3, "gains": 1, "drone": 1, "scene": 2}
    for row, (seed, cell) in zip(rows, [(0, {}), (1, {}), (1, {"disturbance.wind.speed": 2.0}), (0, wider)]):
        assert row["error"] == "" and row["warnings"] == ""
        single = swarm.fly(swarm.load_scenario("paper", overrides={**ONE_SECOND, **cell}), seed=seed)
        _same_metrics(row, single.metrics)


def test_a_sweep_with_no_varied_key_flies_the_scenario_over_its_seeds(tmp_path, capsys):
    """`swarm sweep SCENARIO --seeds 2`: one cell, the scenario as written, two runs, counted once."""
    out = tmp_path / "s"
    assert main(["sweep", "paper", "--seeds", "2", "--set", "duration=0.5", "--out", str(out), "--workers", "1",
                 "--quiet"]) in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["keys"] == [] and len(summary["cells"]) == 1 and summary["cells"][0]["runs"] == 2
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(int(r["seed"]) for r in rows) == [0, 1] and (out / "success.png").stat().st_size > 0
