"""Run mutmut's mutants of one module, fast (docs/mutation.md, "The driver").

    python tests/mutation.py swarm/planning/planner.py --tests tests/test_planner.py ... \
        [--functions fastest_mode,_SigmaResponse] [--every 4 [--offset 1]] [--budget 25] [--survivors-of FILE] [--out FILE]

mutmut (3.10) only generates the mutants; this driver runs them, for three reasons a plain
`NUMBA_DISABLE_JIT=1 mutmut run` is slow here:
- every other module stays the original, and the module's own numba kernels are compiled from
  their original source, so only its Python code runs through mutmut's trampolines (its
  kernels' mutants need `--jit-off`, which runs the kernels as Python);
- each mutant runs in a child forked from a parent that has only imported and flown a short
  warm-up (no thread exists at the fork; mutmut's own fork hung on a lock now and then);
- each mutant runs only the tests that call its function (recorded once through the
  trampolines' stats mode), fastest first, `-x --tb=no` (pytest's traceback of a failure
  parses the whole mutated module: 26 s for planner.py).
Mutants that change only a string literal (an error's wording) are compared as syntax trees
with their original, string constants blanked, and are not run.

Writes one JSON line per mutant: name, function, status (killed, survived, timeout,
message-only, no tests), seconds. Outside CI: a module takes hours on two cores.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _work_copy(module: str, work: Path) -> Path:
    """A copy of the repository whose [tool.mutmut] mutates `module` alone; mutmut generates
    its mutants there. Returns mutmut's `mutants/` folder."""
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(".git", "mutants", "*.egg-info", "runs", "out",
                                                              "mutation-results.jsonl"))
    text = (work / "pyproject.toml").read_text()
    text = re.sub(r"only_mutate = \[.*?\]", f'only_mutate = ["{module}"]', text, flags=re.S)
    text = text.replace("mutate_only_covered_lines = true", "mutate_only_covered_lines = false")
    (work / "pyproject.toml").write_text(text)
    os.chdir(work)
    from mutmut import __main__ as mm
    from mutmut.mutation.trampoline import set_mutant_under_test
    set_mutant_under_test("mutant_generation")
    mm.config()
    mm.makedirs(mm.get_mutants_dir(), exist_ok=True)
    mm.copy_src_dir()
    mm.copy_also_copy_files()
    mm.create_mutants(1)
    set_mutant_under_test("")
    mutants = mm.get_mutants_dir().resolve()
    shutil.copytree(work / "tests", mutants / "tests", dirs_exist_ok=True)
    return mutants


def _kernels(source: str) -> list[str]:
    """The module-level names compiled by assignment: `f = njit(...)(f)`."""
    names = []
    for node in ast.parse(source).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name) and isinstance(node.value, ast.Call)
                and isinstance(node.value.func, ast.Call)
                and getattr(node.value.func.func, "id", "") == "njit"):
            names.append(node.targets[0].id)
    return names


def _rejit(original: str, mutated_path: Path) -> None:
    """Append the module's kernels, from the original source, compiled, to the mutated module:
    numba cannot compile a trampoline."""
    tree = ast.parse(original)
    names = set(_kernels(original))
    defs = [ast.get_source_segment(original, n) for n in tree.body
            if isinstance(n, ast.FunctionDef) and n.name in names]
    tail = "\n\n# original kernels, compiled (tests/mutation.py)\n" + "\n\n".join(defs) + "\n"
    tail += "".join(f"{k} = njit(cache=True)({k})\n" for k in _kernels(original))
    mutated_path.write_text(mutated_path.read_text() + tail)


def _blank(node: ast.AST) -> str:
    node = ast.parse(ast.unparse(node))
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, str):
            n.value = ""
        if isinstance(n, ast.FunctionDef):
            n.name = ""
    return ast.dump(node)


def _mutants(mutated: str) -> list[tuple[str, str, bool]]:
    """(mutant key, mangled function, message-only) for every mutant of the mutated module."""
    defs = {}
    for node in ast.walk(ast.parse(mutated)):
        if isinstance(node, ast.FunctionDef) and "__mutmut_" in node.name:
            defs[node.name] = node
    out = []
    for name, node in defs.items():
        func, _, k = name.rpartition("__mutmut_")
        if k == "orig" or not k.isdigit():
            continue
        orig = defs.get(f"{func}__mutmut_orig")
        out.append((name, func, orig is not None and _blank(orig) == _blank(node)))
    return sorted(out, key=lambda t: (t[1], int(t[0].rpartition("_")[2])))


# pytest in this process (no xdist workers: the plugins below must see the tests), quiet, no cache
_QUIET = ["-n", "0", "-q", "--tb=no", "-p", "no:cacheprovider"]


class _Stats:
    """pytest plugin: per test, the mutated functions it calls (trampolines in stats mode).

    A module- or session-scoped fixture runs in the setup of the first test that needs it; what
    it calls is counted for every test that shares the fixture (each of them reads its result)."""

    def __init__(self):
        import mutmut.mutation.trampoline as tr
        self.hits, self.current, self.seconds = {}, None, {}
        self.setup_hits, self.shared, self.in_setup = {}, {}, False
        tr.record_trampoline_hit = lambda name, caller=None: self._hit(name)

    def _hit(self, name):
        if self.current is not None:
            self.hits[self.current].add(name)
            if self.in_setup:
                self.setup_hits[self.current].add(name)

    def pytest_runtest_setup(self, item):
        self.current, self.in_setup = item.nodeid, True
        self.hits.setdefault(item.nodeid, set())
        self.setup_hits.setdefault(item.nodeid, set())
        defs = getattr(item, "_fixtureinfo", None)
        for name, fdefs in (defs.name2fixturedefs.items() if defs else ()):
            scope = fdefs[-1].scope if fdefs else "function"
            if scope != "function":
                key = (name, item.nodeid.split("::")[0] if scope in ("module", "class") else "")
                self.shared.setdefault(key, []).append(item.nodeid)
        self.t0 = time.perf_counter()

    def pytest_runtest_call(self, item):
        self.in_setup = False

    def pytest_runtest_teardown(self, item):
        self.seconds[item.nodeid] = time.perf_counter() - self.t0
        self.current = None

    def merged(self) -> dict:
        """Each test's hits, with those of the shared fixtures it reads."""
        out = {k: set(v) for k, v in self.hits.items()}
        for users in self.shared.values():
            fixture_hits = set().union(*(self.setup_hits.get(u, set()) for u in users))
            for u in users:
                out[u] |= fixture_hits
        return out


class _Select:
    """pytest plugin: only the given node ids, in the given order."""

    def __init__(self, order):
        self.rank = {nid: i for i, nid in enumerate(order)}

    def pytest_collection_modifyitems(self, session, config, items):
        keep = [it for it in items if it.nodeid in self.rank]
        keep.sort(key=lambda it: self.rank[it.nodeid])
        config.hook.pytest_deselected(items=[it for it in items if it.nodeid not in self.rank])
        items[:] = keep


def _pytest(args, plugins, timeout):
    """pytest.main in a forked child; its exit status (or 'timeout')."""
    import pytest
    pid = os.fork()
    if pid == 0:
        signal.alarm(int(timeout)) if timeout else None
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1), os.dup2(devnull, 2)
        try:
            code = pytest.main(args, plugins=plugins)
        except BaseException:
            code = 3
        os._exit(int(code))
    try:
        _, status = os.waitpid(pid, 0)
    except KeyboardInterrupt:
        os.kill(pid, signal.SIGKILL)
        raise
    if os.WIFSIGNALED(status):
        return "timeout" if os.WTERMSIG(status) == signal.SIGALRM else f"signal {os.WTERMSIG(status)}"
    return os.WEXITSTATUS(status)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("module", help="e.g. swarm/planning/planner.py")
    ap.add_argument("--tests", nargs="+", default=["tests/"], help="test files whose tests may run")
    ap.add_argument("--functions", default="", help="comma-separated names; mutants of the functions (or classes) matching one")
    ap.add_argument("--every", type=int, default=1, help="run every k-th mutant of each function")
    ap.add_argument("--offset", type=int, default=0, help="with --every K: start at this one (0..K-1), e.g. the other half")
    ap.add_argument("--budget", type=float, default=0, help="stop a mutant's tests after this many seconds of them (0: all)")
    ap.add_argument("--timeout", type=float, default=600, help="seconds before a mutant counts as a timeout")
    ap.add_argument("--survivors-of", help="a result file of an earlier run: run only its survivors again")
    ap.add_argument("--jit-off", action="store_true", help="run the kernels as Python (their mutants too)")
    ap.add_argument("--work", default="/tmp/swarm-mutation", help="scratch copy of the repository")
    ap.add_argument("--out", default="mutation-results.jsonl")
    a = ap.parse_args(argv)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"  # no thread pool in the parent: a thread held at a fork can hang the child
    out = Path(a.out).resolve()
    if a.jit_off:
        os.environ["NUMBA_DISABLE_JIT"] = "1"
    original = (ROOT / a.module).read_text()
    mutants = _work_copy(a.module, Path(a.work) / Path(a.module).stem)
    mutated_path = mutants / a.module
    mutated = mutated_path.read_text()
    if not a.jit_off:
        _rejit(original, mutated_path)
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    os.environ["PYTHONPATH"] = str(mutants)  # the CLI's subprocesses import the mutant too
    modname = a.module[:-3].replace("/", ".")

    import numpy, scipy, mujoco, cvxpy, pytest  # noqa: F401,E401  imported before the fork
    import swarm
    assert Path(swarm.__file__).resolve().is_relative_to(mutants), swarm.__file__
    from mutmut.mutation.trampoline import set_mutant_under_test
    if not a.jit_off:  # warm-up: the kernels compiled before the fork
        swarm.fly(swarm.load_scenario("paper", overrides={"duration": 1.0}))
        swarm.plan(swarm.load_scenario("paper"))
    if Path("/proc/self/task").exists() and len(os.listdir("/proc/self/task")) > 1:
        print("warning: threads exist before the fork; a child may hang", file=sys.stderr)

    # which tests call which function, in a child too: the tests may leave threads behind
    stats_file = mutants / "stats.json"
    pid = os.fork()
    if pid == 0:
        stats = _Stats()
        set_mutant_under_test("stats")
        pytest.main([*a.tests, *_QUIET, "-m", "not render"], plugins=[stats])
        stats_file.write_text(json.dumps({"hits": {k: sorted(v) for k, v in stats.merged().items()},
                                          "seconds": stats.seconds}))
        os._exit(0)
    os.waitpid(pid, 0)
    stats = json.loads(stats_file.read_text())
    seconds = stats["seconds"]
    by_func = {}
    for nid, names in stats["hits"].items():
        for name in names:
            by_func.setdefault(name.rpartition(".")[2], []).append(nid)

    wanted = [w for w in a.functions.split(",") if w]
    todo = [m for m in _mutants(mutated)
            if not wanted or any(re.search(rf"(^x_|ǁ){re.escape(w)}(ǁ|$)", m[1]) for w in wanted)]
    if a.survivors_of:
        rows = [json.loads(line) for line in Path(a.survivors_of).read_text().splitlines() if line.strip()]
        again = {r["mutant"] for r in rows if r["status"] == "survived" and r["module"] == a.module}
        todo = [t for t in todo if t[0] in again]
    seen = {}
    with out.open("a") as f:
        for name, func, message_only in todo:
            seen[func] = seen.get(func, -1) + 1
            if (seen[func] - a.offset) % a.every:
                continue
            tests = sorted(by_func.get(func, []), key=seconds.get)
            if a.budget:
                acc, keep = 0.0, []
                for t in tests:
                    keep.append(t)
                    acc += seconds[t]
                    if acc > a.budget:
                        break
                tests = keep
            t0 = time.perf_counter()
            if message_only:
                status = "message-only"
            elif not tests:
                status = "no tests"
            else:
                set_mutant_under_test(f"{modname}.{name}")
                code = _pytest([*a.tests, *_QUIET, "-x"],
                               [_Select(tests)], a.timeout)
                set_mutant_under_test("")
                status = {0: "survived", 1: "killed"}.get(code, code if code == "timeout" else f"error {code}")
            row = {"module": a.module, "mutant": name, "function": func, "status": status,
                   "tests": len(tests), "seconds": round(time.perf_counter() - t0, 1)}
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
