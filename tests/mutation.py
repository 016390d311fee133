"""Run mutmut's mutants of one module, one fresh process per mutant (docs/development.md, "Mutation testing").

    python tests/mutation.py swarm/planning/formation.py --tests tests/test_formation.py ... \
        [--functions follower_matrix,FollowerMatrix] [--every 3 [--offset 1]] [--budget 25] \
        [--survivors-of FILE] [--out FILE]
    python tests/mutation.py --summary FILE...

mutmut (3.10) only generates the mutants (`mutate_file_contents`, the same trampolines as
`mutmut run`); this driver runs them:
- the scratch copy mutates the one module; every other module stays the original, and the
  module's own numba kernels are compiled from their original source, so only its Python code
  runs through the trampolines (its kernels' mutants need `--jit-off`, which runs them as Python);
- each mutant runs in a process of its own, started fresh (spawned: a new interpreter, nothing
  inherited but the environment; a fork of a parent that had imported the libraries hung on a
  lock now and then), with `MUTANT_UNDER_TEST` naming the mutant, so the CLI's subprocesses run
  it too;
- it runs only the tests that call its function (recorded once, in a spawned stats run, through
  the trampolines' stats mode), fastest first, `-x --tb=no`.
Every mutant is run, those that change only a string literal (an error's wording) too; their
rows say `"strings_only": true`.

Writes one JSON line per mutant: module, mutant, function, status (killed, survived, timeout,
no tests, error N), strings_only, tests, seconds. A module takes an hour or more on two cores:
sample with --every.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# pytest in the child (no xdist workers: the stats plugin must see the tests), quiet, no cache
_QUIET = ["-n", "0", "-q", "--tb=no", "-p", "no:cacheprovider"]
_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _kernels(source: str) -> tuple[set[str], list[str]]:
    """The module-level names compiled by assignment (`f = njit(...)(f)`, `f = compiled(f)`,
    `(f, g) = compiled(f, g)`), and the statements that compile them."""
    names, lines = set(), []
    for node in ast.parse(source).body:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.value, ast.Call)):
            continue
        call, target = node.value, node.targets[0]
        if (isinstance(target, ast.Name) and isinstance(call.func, ast.Call)
                and getattr(call.func.func, "id", "") == "njit"):
            names.add(target.id)
            lines.append(f"{target.id} = njit(cache=True)({target.id})")
        elif getattr(call.func, "id", "") == "compiled":
            names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
            lines.append(ast.unparse(node))
    return names, lines


def _rejit(original: str, mutated: str) -> str:
    """The mutated module with its kernels appended, from the original source, compiled: numba
    cannot compile a trampoline."""
    names, lines = _kernels(original)
    if not names:
        return mutated
    defs = [ast.get_source_segment(original, n) for n in ast.parse(original).body
            if isinstance(n, ast.FunctionDef) and n.name in names]
    tail = "\n\n# original kernels, compiled (tests/mutation.py)\n" + "\n\n".join(defs) + "\n"
    return mutated + tail + "".join(f"{line}\n" for line in lines)


def _work_copy(module: str, work: Path, jit_off: bool) -> str:
    """A copy of the repository at `work` whose `module` holds all of mutmut's mutants of it.
    Returns the mutated source."""
    from mutmut.mutation.file_mutation import mutate_file_contents
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(
        ".git", "mutants", "*.egg-info", "runs", "out", "renders", "__pycache__", ".hypothesis", "*.jsonl"))
    original = (ROOT / module).read_text()
    mutated = mutate_file_contents(module, original).code
    (work / module).write_text(mutated if jit_off else _rejit(original, mutated))
    return mutated


def _blank(node: ast.AST) -> str:
    node = ast.parse(ast.unparse(node))
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, str):
            n.value = ""
        if isinstance(n, ast.FunctionDef):
            n.name = ""
    return ast.dump(node)


def _mutants(mutated: str) -> list[tuple[str, str, bool]]:
    """(mutant key, mangled function, strings only) for every mutant of the mutated module."""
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


def _stats_child(out: str, args: list[str]) -> int:
    """In the spawned stats process (MUTANT_UNDER_TEST=stats): run the tests, write the hits."""
    import pytest

    import swarm
    if not Path(swarm.__file__).resolve().is_relative_to(Path.cwd().resolve()):
        raise SystemExit(f"tests/mutation.py: swarm imports from {swarm.__file__}, not the scratch copy")
    stats = _Stats()
    pytest.main([*args, *_QUIET], plugins=[stats])
    Path(out).write_text(json.dumps({"hits": {k: sorted(v) for k, v in stats.merged().items()},
                                     "seconds": stats.seconds}))
    return 0


def _spawn(argv: list[str], work: Path, mutant: str, timeout: float | None) -> int | str:
    """Run `argv` in a new interpreter in `work` with `mutant` active; its exit status, or
    'timeout' (its whole process group is killed then)."""
    env = {**os.environ, "MUTANT_UNDER_TEST": mutant, "PYTHONPATH": str(work)}
    env.update({v: "1" for v in _THREADS})
    proc = subprocess.Popen([sys.executable, *argv], cwd=work, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return proc.wait(timeout=timeout or None)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return "timeout"
    except KeyboardInterrupt:
        os.killpg(proc.pid, signal.SIGKILL)
        raise


def _tests_by_function(a, work: Path) -> tuple[dict, dict]:
    """{mangled function: [node ids that call it]}, {node id: seconds}, from a spawned stats run."""
    stats_file = work / "stats.json"
    code = _spawn(["tests/mutation.py", "--stats-child", str(stats_file), *a.tests, "-m", a.marks],
                  work, "stats", None)
    if not stats_file.exists():
        raise SystemExit(f"tests/mutation.py: the stats run failed (exit status {code})")
    stats = json.loads(stats_file.read_text())
    by_func: dict = {}
    for nid, names in stats["hits"].items():
        for name in names:
            by_func.setdefault(name.rpartition(".")[2], []).append(nid)
    return by_func, stats["seconds"]


def _select(tests: list[str], seconds: dict, budget: float) -> list[str]:
    """The tests fastest first, cut after `budget` s of them (0: all)."""
    tests = sorted(tests, key=lambda t: seconds.get(t, 0.0))
    if not budget:
        return tests
    acc, keep = 0.0, []
    for t in tests:
        keep.append(t)
        acc += seconds.get(t, 0.0)
        if acc > budget:
            break
    return keep


def summary(files: list[str]) -> str:
    """Per module: killed over every mutant run (strings counted), the string-only ones among them,
    and the mutants not killed."""
    rows = [json.loads(line) for f in files for line in Path(f).read_text().splitlines() if line.strip()]
    lines = []
    for mod in sorted({r["module"] for r in rows}):
        mine = {r["mutant"]: r for r in rows if r["module"] == mod}.values()  # a re-run replaces a row
        killed = sum(r["status"] == "killed" for r in mine)
        strings = [r for r in mine if r.get("strings_only")]
        lines.append(f"{mod}: {killed} of {len(mine)} killed ({100 * killed / max(1, len(mine)):.1f} %); "
                     f"strings only: {sum(r['status'] == 'killed' for r in strings)} of {len(strings)}; "
                     f"not killed: {', '.join(sorted(r['mutant'] for r in mine if r['status'] != 'killed')) or '-'}")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("module", help="e.g. swarm/planning/formation.py")
    ap.add_argument("--tests", nargs="+", default=["tests/"], help="test files whose tests may run")
    ap.add_argument("--marks", default="not render and not slow", help="pytest -m expression of the tests to run")
    ap.add_argument("--functions", default="", help="comma-separated names: mutants of the functions (classes) named")
    ap.add_argument("--every", type=int, default=1, help="run every k-th mutant of each function")
    ap.add_argument("--offset", type=int, default=0, help="with --every K: start at this one (0..K-1)")
    ap.add_argument("--strings", action="store_true", help="only the string-only mutants (--every samples them)")
    ap.add_argument("--budget", type=float, default=0, help="stop a mutant's tests after this many s of them (0: all)")
    ap.add_argument("--timeout", type=float, default=600, help="seconds before a mutant counts as a timeout")
    ap.add_argument("--survivors-of", nargs="+", help="result files of earlier runs: run only what they did not kill")
    ap.add_argument("--jit-off", action="store_true", help="run the kernels as Python (their mutants too)")
    ap.add_argument("--work", default="/tmp/swarm-mutation", help="scratch copy of the repository")
    ap.add_argument("--out", default="mutation-results.jsonl")
    return ap


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--stats-child"]:
        return _stats_child(argv[1], argv[2:])
    if argv[:1] == ["--summary"]:
        print(summary(argv[1:]))
        return 0
    a = _parser().parse_args(argv)
    if a.jit_off:
        os.environ["NUMBA_DISABLE_JIT"] = "1"
    out = Path(a.out).resolve()
    work = Path(a.work).resolve() / Path(a.module).stem
    mutated = _work_copy(a.module, work, a.jit_off)
    modname = a.module[:-3].replace("/", ".")
    by_func, seconds = _tests_by_function(a, work)

    wanted = [w for w in a.functions.split(",") if w]
    todo = [m for m in _mutants(mutated)
            if not wanted or any(re.search(rf"(^x_|ǁ){re.escape(w)}(ǁ|$)", m[1]) for w in wanted)]
    if a.survivors_of:
        rows = [json.loads(line) for f in a.survivors_of for line in Path(f).read_text().splitlines() if line.strip()]
        again = {r["mutant"] for r in rows if r["status"] != "killed" and r["module"] == a.module}
        todo = [t for t in todo if t[0] in again]
    seen: dict = {}
    with out.open("a") as f:
        for name, func, strings_only in todo:
            if a.strings and not strings_only:
                continue
            seen[func] = seen.get(func, -1) + 1
            if (seen[func] - a.offset) % a.every:
                continue
            tests = _select(by_func.get(func, []), seconds, a.budget)
            t0 = time.perf_counter()
            if not tests:
                status = "no tests"
            else:
                code = _spawn(["-m", "pytest", *tests, *_QUIET, "-x"], work, f"{modname}.{name}", a.timeout)
                status = {0: "survived", 1: "killed"}.get(code, code if code == "timeout" else f"error {code}")
            row = {"module": a.module, "mutant": name, "function": func, "status": status,
                   "strings_only": strings_only, "tests": len(tests),
                   "seconds": round(time.perf_counter() - t0, 1)}
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
