"""The package's layers: planning is pure numerics, and no module imports one that imports it back."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import swarm

ROOT = Path(swarm.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    where = ROOT.parent / Path(*name.split("."))
    return where.with_suffix(".py").exists() or (where / "__init__.py").exists()


def _typing_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:``: names for the type checker, which the
    running code never imports."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def _imports(path: Path) -> set[str]:
    """swarm modules imported anywhere in a file (top level or inside functions), but for the
    type checker's (``if TYPE_CHECKING:``)."""
    name = _module_name(path)
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    tree = ast.parse(path.read_text())
    skip = _typing_only(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("swarm")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("swarm"):
                continue
            for a in node.names:  # `from . import build` names a module
                sub = f"{mod}.{a.name}"
                out.add(sub if _is_module(sub) else mod)
    return out - {name}


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    return {m: {d for d in _imports(p) if d in files} for m, p in files.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state: dict[str, int] = {}
    found = []

    def visit(m, stack):
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                found.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return found


def test_no_import_cycles():
    graph = _graph()
    assert "swarm.planning.formation" in graph["swarm.planning.planner"]  # the graph is read
    assert not _cycles(graph), f"import cycles: {_cycles(graph)}"


def test_cycle_detector_sees_a_cycle():
    """With one back edge added (formation -> planner), the walk reports that cycle."""
    graph = _graph()
    graph["swarm.planning.formation"] = graph["swarm.planning.formation"] | {"swarm.planning.planner"}
    assert ["swarm.planning.formation", "swarm.planning.planner", "swarm.planning.formation"] in _cycles(graph) \
        or ["swarm.planning.planner", "swarm.planning.formation", "swarm.planning.planner"] in _cycles(graph)


def test_planning_imports_no_mujoco():
    """Importing the whole planning layer loads neither MuJoCo nor the world or media layers."""
    code = ("import sys, swarm.planning.formation, swarm.planning.maneuver, swarm.planning.dynamics, "
            "swarm.planning.planner, swarm.planning.lattice; "
            "bad = [m for m in sys.modules if m == 'mujoco' or m.startswith(('swarm.world', 'swarm.media'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_planning_sources_never_name_mujoco():
    for p in (ROOT / "planning").glob("*.py"):
        assert "mujoco" not in _imports(p) and "import mujoco" not in p.read_text(), p


_LEAVES = {"swarm.errors", "swarm.threads", "swarm.progress", "swarm.io", "swarm.compiled", "swarm.seeds", "swarm.nearby"}


@pytest.mark.parametrize("layer, below", [("planning", ()), ("world", ("planning",)),
                                         ("media", ("world", "planning", "scenario"))])
def test_a_layer_imports_only_itself_the_layers_below_and_the_leaf_utilities(layer, below):
    """Data flows down: the planning layer imports no other layer; the world imports planning but
    never the glue above it (build, api, scenario, cli); the media layer reads the world and the
    run folders' scenario files. Each may use the leaf utilities (errors, atomic files, the BLAS thread limit, the compile helper, close pairs)."""
    allowed = {f"swarm.{x}" for x in (layer, *below)}
    graph = _graph()
    for mod, deps in graph.items():
        if mod == f"swarm.{layer}" or mod.startswith(f"swarm.{layer}."):
            bad = {d for d in deps - _LEAVES if not any(d == a or d.startswith(a + ".") for a in allowed)}
            assert not bad, f"{mod} imports {sorted(bad)}"


def test_every_public_name_loads_on_first_use_and_import_swarm_loads_no_layer():
    """``import swarm`` imports no layer (each name loads when first used), and every name in
    ``swarm.__all__`` resolves to what its module defines."""
    code = ("import sys, swarm; heavy = [m for m in sys.modules if m.startswith(('swarm.', 'numpy', 'mujoco'))]; "
            "print(heavy); sys.exit(1 if heavy else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert set(swarm.__all__) == set(swarm._NAMES)
    for name in swarm.__all__:
        assert getattr(swarm, name).__name__ == name
