"""What a run costs before it flies: the modules it imports, the gains' cache, the kernels it compiles."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import swarm
from swarm import build, cache
from swarm.planning.dynamics import design_gains

HEAVY = ("cvxpy", "dask", "distributed", "matplotlib", "imageio")
ARRAYS = ("beta", "L", "K", "H", "P")


def _python(code: str, env: dict, cwd: Path) -> str:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


@pytest.fixture
def cache_env(tmp_path, monkeypatch) -> dict:
    """An empty gains cache of this test's own (numba's stays the user's: compiling is not tested here)."""
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    return {**os.environ, cache.CACHE_ENV: str(tmp_path / "cache")}


def _same_gains(a, b) -> None:
    for k in ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype == np.float64 and x.tobytes() == y.tobytes(), k
    assert (a.c1, a.c2, a.gamma_u) == (b.c1, b.c2, b.gamma_u)
    assert a.margins == b.margins and a.details == b.details


def _entries(env: dict) -> list[Path]:
    return sorted((Path(env[cache.CACHE_ENV]) / "gains").glob("*.npz"))


def test_the_console_scripts_run_loads_no_gl_back_end_nor_kd_tree_and_render_still_draws(tmp_path):
    """`swarm run` and `swarm sweep` draw nothing, so they never import GLFW (0.07 s of every run); a
    user's own MUJOCO_GL is kept; `swarm render` still chooses and loads its back-end. A small
    swarm's pairs are measured with numpy: ``scipy.spatial`` (0.06-0.14 s) is not imported."""
    code = "import sys; sys.argv = ['swarm', *sys.argv[1:]]; from swarm.cli import entry; entry()"
    args = ["run", "--quiet", "--out", "fly", "--set", "duration=0.5"]
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}

    def imported(args, env):
        r = subprocess.run([sys.executable, "-X", "importtime", "-c", code, *args], env=env, cwd=tmp_path,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode in (0, 1), r.stderr[-2000:]
        return {line.split("|")[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")}

    paper = imported(args, env)
    assert "mujoco" in paper and not {"glfw", "scipy.spatial"} & paper
    assert "glfw" in imported(args, {**env, "MUJOCO_GL": "glfw"})  # the user's choice stands
    sweep = ["sweep", "paper", "--vary", "noise=0", "--seeds", "1", "--workers", "1", "--set", "duration=0.2",
             "--out", "sw", "--quiet"]
    assert "glfw" not in imported(sweep, env)  # GLFW's import spawns a Python to read its version
    render = ["render", "--duration", "0.2", "--quality", "fast", "--width", "160", "--height", "120", "-o", "c.mp4"]
    imported(render, env)
    assert (tmp_path / "c.mp4").stat().st_size > 0


def test_help_version_and_usage_errors_import_neither_numba_scipy_nor_mujoco():
    """`swarm --help`, `--version`, a subcommand's `--help` and a usage error print at once (0.15 s,
    was 0.6 s): the command bodies, and the libraries they fly with, are imported only once a
    subcommand runs (numpy, 0.06 s, checks the arguments)."""
    code = ("import sys; sys.argv = ['swarm', *sys.argv[1:]]\n"
            "from swarm.cli import main\n"
            "try:\n    sys.exit(main())\n"
            "finally:\n    print(sorted(m for m in ('numba', 'scipy', 'mujoco', 'swarm.commands')"
            " if m in sys.modules), file=sys.stderr)\n")
    for args, rc in ((["--help"], 0), (["--version"], 0), (["run", "--help"], 0), (["run", "--order", "x"], 2)):
        r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == rc and r.stderr.splitlines()[-1] == "[]", (args, r.stderr[-1000:])


def test_import_swarm_and_a_run_load_no_heavy_library(cache_env, tmp_path):
    """`import swarm` loads nothing heavy; `swarm run` (physics and planner-only) with its gains in the
    cache loads neither cvxpy, Dask, matplotlib nor imageio; a cache miss is the only thing that
    brings cvxpy in."""
    out = _python(f"""
        import json, sys
        import swarm
        after_import = sorted(m for m in {HEAVY!r} if m in sys.modules)
        from swarm.cli import main
        first = main(["run", "--planner-only", "--quiet", "--out", "plan"])  # the gains' cache is empty
        after_miss = "cvxpy" in sys.modules
        print(json.dumps([after_import, first, after_miss]))
    """, cache_env, tmp_path)
    after_import, first, after_miss = json.loads(out.splitlines()[-1])
    assert after_import == [] and first == 0 and after_miss
    for args in (["run", "--quiet", "--out", "fly"], ["run", "--planner-only", "--quiet", "--out", "plan"]):
        out = _python(f"""
            import json, sys
            from swarm.cli import main
            rc = main({args!r})
            print(json.dumps([rc, sorted(m for m in {HEAVY!r} if m in sys.modules)]))
        """, cache_env, tmp_path)
        assert json.loads(out.splitlines()[-1]) == [0, []], args


def test_cached_gains_are_the_solved_gains_bit_for_bit(cache_env):
    """Solving, a cold cache (solve and store) and a warm one (read) give the same arrays, numbers,
    LMI margins and details; the warm read writes nothing new."""
    sc = swarm.load_scenario("paper")
    args = (sc.agent, sc.formation.omega_ff, sc.formation.sigma_matrix)
    opts = dict(poles=sc.gains.poles, decay=sc.gains.decay, zeta=sc.gains.zeta, gamma_m=build.gamma_m(sc),
                c1=sc.gains.c1, c2=sc.gains.c2, law=sc.law)
    solved = design_gains(*args, **opts)
    cold = build.cached_design_gains(*args, **opts)
    (entry,) = _entries(cache_env)
    stamp = entry.stat().st_mtime_ns
    warm = build.cached_design_gains(*args, **opts)
    _same_gains(solved, cold)
    _same_gains(solved, warm)
    assert entry.stat().st_mtime_ns == stamp and _entries(cache_env) == [entry]
    assert set(warm.margins) == set(solved.margins) and all(v < 0 for v in warm.margins.values())


def test_each_input_of_the_lmi_has_its_own_entry(cache_env):
    """Another decay rate, order or law is another key: never the paper's stored solution."""
    sc = swarm.load_scenario("paper")
    base = build.make_gains(sc)
    other = build.make_gains(swarm.load_scenario("paper", overrides={"gains.decay": 2.0}))
    third = build.make_gains(build.with_order(sc, 3))
    assert len(_entries(cache_env)) == 3
    assert not np.array_equal(base.L, other.L) and third.L.shape != base.L.shape


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "foreign", "wrong shape", "bad numbers"])
def test_a_damaged_or_foreign_entry_is_solved_again_and_rewritten(cache_env, damage):
    """A truncated, corrupt, empty or foreign file under the entry's name is not trusted: the gains
    are solved again (the same as solving), and the entry is rewritten whole."""
    sc = swarm.load_scenario("paper")
    good = build.make_gains(sc)
    (entry,) = _entries(cache_env)
    data = entry.read_bytes()
    if damage == "truncated":
        entry.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        entry.write_bytes(b"\x00not a zip" * 50)
    elif damage == "empty":
        entry.write_bytes(b"")
    elif damage == "foreign":  # a whole entry, but another key's (a copied or renamed file)
        with np.load(entry) as z:
            arrays = {k: z[k] for k in z.files if not k.startswith("__")}
            meta = json.loads(str(z["__meta__"]))
        cache.store_entry("gains", "0" * 64, {k: v + 1.0 for k, v in arrays.items()}, meta)
        os.replace(entry.parent / f"{'0' * 64}.npz", entry)
    else:  # this key, but an L of the wrong shape, or margins and numbers that are not numbers
        with np.load(entry) as z:
            arrays = {k: z[k] for k in z.files if not k.startswith("__")}
            meta = json.loads(str(z["__meta__"]))
        if damage == "wrong shape":
            arrays["L"] = arrays["L"][:-1]
        else:
            meta.update(c2="large", margins=[-1.0])
        cache.store_entry("gains", entry.stem, arrays, meta)
    again = build.make_gains(sc)
    _same_gains(good, again)
    hit = cache.load_entry("gains", entry.stem)
    assert hit is not None and hit[0]["L"].tobytes() == good.L.tobytes()


def test_an_unwritable_cache_folder_still_gives_the_gains(tmp_path, monkeypatch):
    """A cache folder that cannot be made (a file is in its way) is no error: the gains are solved."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "cache"))
    sc = swarm.load_scenario("paper")
    gains = build.make_gains(sc)
    assert gains.L.shape == (12, 3) and all(v < 0 for v in gains.margins.values())


def test_two_processes_writing_one_entry_at_once_leave_it_whole(cache_env, tmp_path):
    """Two processes that solve and store the same gains at the same moment (sweep workers) leave one
    whole entry, equal to solving; neither fails."""
    code = """
        import os, time
        from pathlib import Path
        from swarm import build, cache, scenario
        sc = scenario.load("paper")
        Path(f"ready-{os.getpid()}").touch()
        while len(list(Path().glob("ready-*"))) < 2:  # start together, once both have imported
            time.sleep(0.001)
        g = build.make_gains(sc)
        for _ in range(30):  # and keep overwriting the entry while the other reads it
            key = next((cache.cache_dir() / "gains").glob("[!.]*.npz")).stem  # not a writer's temporary file
            assert cache.load_entry("gains", key) is not None
            cache.store_entry("gains", key, {k: getattr(g, k) for k in ("beta", "L", "K", "H", "P")},
                              {"c1": g.c1, "c2": g.c2, "gamma_u": g.gamma_u, "margins": g.margins,
                               "details": g.details})
        print(g.L.tobytes().hex())
    """
    procs = [subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], env=cache_env, cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-2000:] for _, e in outs]
    solved = build.make_gains(swarm.load_scenario("paper"))
    assert {o.strip() for o, _ in outs} == {solved.L.tobytes().hex()}
    assert len(_entries(cache_env)) == 1 and not list((Path(cache_env[cache.CACHE_ENV]) / "gains").glob(".*"))


@pytest.mark.slow
def test_a_fresh_installs_first_flight_compiles_the_loops_kernels_beside_its_set_up(tmp_path):
    """On an empty numba cache, ``fly`` forks a process that compiles the tracker's kernel and the
    crossing check while the checks, gains, planner and scene are built (a first `swarm run`:
    5.6 s -> 4.8 s); the flying process then loads both from the cache, compiling neither, and
    its flight is the one a process that compiled them itself flies. A warm cache forks nothing."""
    from swarm.world.planproc import _cores

    if not sys.platform.startswith("linux") or _cores() < 2:  # the subprocess below runs one thread
        pytest.skip("not Linux, or one core: nothing is compiled ahead")
    code = """
        import json
        from dataclasses import replace
        import swarm
        from swarm.world import warmup
        from swarm.world.loop import _crossed
        from swarm.world.tracker import track_from_data
        res = swarm.fly(replace(swarm.load_scenario("paper"), duration=0.5))
        stats = [[len(k.stats.cache_hits), len(k.stats.cache_misses)] for k in (track_from_data, _crossed)]
        from swarm.world.loop import compile_ahead
        compile_ahead()
        print(json.dumps([stats, bool(warmup._running), res.metrics.max_tracking_error_m]))
    """
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}  # the user's gains: no cvxpy
    stats, forked_again, error = json.loads(_python(code, env, tmp_path).splitlines()[-1])
    assert stats == [[1, 0], [1, 0]], stats  # one cache hit each, no miss (no compile here)
    assert not forked_again
    flown_here = swarm.fly(swarm.load_scenario("paper", overrides={"duration": 0.5}))
    assert error == flown_here.metrics.max_tracking_error_m


def test_a_flight_refused_after_its_compile_started_leaves_no_process_compiling(tmp_path):
    """A run the planner refuses (a 0.4 s step its RK4 cannot resolve), after the loop's kernels
    began compiling in a second process, stops that process: nothing is left running."""
    from swarm.world.planproc import _cores

    if not sys.platform.startswith("linux") or _cores() < 2:
        pytest.skip("not Linux, or one core: nothing is compiled ahead")
    code = """
        import json, multiprocessing as mp
        import swarm
        from swarm.world import warmup
        sc = swarm.load_scenario("paper", overrides={"rates.planner_dt": 0.4, "rates.tracker_dt": 0.4})
        started = []
        start = warmup.start
        warmup.start = lambda kernels: (start(kernels), started.append(bool(warmup._running)))
        try:
            swarm.fly(sc)
        except swarm.ScenarioError as exc:
            print(json.dumps([started, "too long" in str(exc), [p.name for p in mp.active_children()]]))
    """
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    assert json.loads(_python(code, env, tmp_path).splitlines()[-1]) == [[True], True, []]


@pytest.mark.slow
def test_a_flight_compiles_each_kernel_once(tmp_path):
    """A paper flight (the fused planner) and a swarm70 flight (the sparse implicit planner) in one
    process specialise every kernel they use once: no second compile of the same code for
    another layout, integer literal or dtype: the tracker compiled ahead of its first call while
    the planner's process starts (``compile_for``) is the one its calls use. (The last two flights
    step the planner in this process: its kernels are counted here.)"""
    out = _python("""
        import json, swarm
        from dataclasses import replace
        from swarm import build
        from swarm.compiled import KERNELS
        from swarm.world.loop import simulate
        paper, s70 = swarm.load_scenario("paper"), replace(swarm.load_scenario("swarm70"), duration=0.5)
        # first with the planner in a process (the tracker compiled ahead by compile_for), then here
        def counts():
            return {f"{k.py_func.__module__}.{k.__name__}": len(k.signatures) for k in KERNELS}
        for sc, process in ((replace(paper, duration=1.0), True), (paper, False)):
            simulate(build.make_sim(sc, visual=False, gains=build.make_gains(sc)), planner_process=process)
        print(json.dumps(counts()))
        simulate(build.make_sim(s70, visual=False, gains=build.make_gains(s70)), planner_process=False)
        print(json.dumps(counts()))
    """, dict(os.environ), tmp_path)
    after_paper, counts = (json.loads(line) for line in out.splitlines()[-2:])
    used = {k: v for k, v in counts.items() if v}
    assert all(v == 1 for v in used.values()), used
    for name in ("swarm.planning.laws.implicit_step_into", "swarm.planning.fused._implicit_step",
                 "swarm.world.tracker.track_from_data"):
        assert used.get(name) == 1, name
    # paper's fused probes run the right-hand side's Python code and its helpers' (5.8 s of
    # compiling saved on a fresh install): paper compiles none of the right-hand side's kernels;
    # swarm70's kernels compile the helpers into themselves, never rhs_into
    assert not [k for k, v in after_paper.items() if v and k.startswith("swarm.planning.laws.")], after_paper
    assert "swarm.planning.laws.rhs_into" not in used


def test_every_benchmark_the_cli_offers_is_one_it_runs():
    """`swarm bench WHAT`: the parser's choices are the registered benchmarks, each an importable function."""
    import importlib

    from swarm.bench import BENCHMARKS
    from swarm.cli import _parser

    bench = next(a for a in _parser()._subparsers._group_actions[0].choices["bench"]._actions if a.dest == "what")
    assert set(bench.choices) == set(BENCHMARKS)
    for module, func in BENCHMARKS.values():
        assert callable(getattr(importlib.import_module(f"swarm.bench.{module}"), func))
