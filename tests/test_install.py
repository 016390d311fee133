"""A normal install carries its assets: the wheel, installed in a fresh virtual environment, lists
and flies the built-in scenarios from a folder outside the checkout."""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

CHECKOUT = Path(__file__).resolve().parent.parent
# what a clean clone holds for the build: the package, its assets and the project files
SOURCES = ("pyproject.toml", "README.md", "swarm", "assets")


def _call(args: list, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{args}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, Path]:
    """The wheel built from a copy of the checkout's sources, and that copy."""
    root = tmp_path_factory.mktemp("install")
    src = root / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    for name in SOURCES:
        path = CHECKOUT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    _call([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", root / "dist", "."],
          src)
    wheels = list((root / "dist").glob("swarm-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0], src


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A virtual environment (system site-packages for the dependencies) whose swarm is the wheel."""
    root = tmp_path_factory.mktemp("venv")
    env = root / "venv"
    _call([sys.executable, "-m", "venv", "--system-site-packages", env], root)
    _call([env / "bin" / "python", "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--force-reinstall",
           wheel[0]], root)
    return env


def test_the_wheel_holds_every_source_file_and_asset(wheel):
    """Each file of the package and of assets/ (scenarios, drone models) is in the wheel, where
    importlib.resources finds it: swarm/... and swarm/assets/..."""
    path, src = wheel
    names = set(zipfile.ZipFile(path).namelist())
    expected = {f"swarm/{p.relative_to(src / 'swarm').as_posix()}" for p in (src / "swarm").rglob("*") if p.is_file()}
    expected |= {f"swarm/assets/{p.relative_to(src / 'assets').as_posix()}" for p in (src / "assets").rglob("*")
                 if p.is_file()}
    assert "swarm/assets/scenarios/paper.toml" in expected and "swarm/assets/quadrotor.xml" in expected
    assert not expected - names, sorted(expected - names)


@pytest.fixture
def outside(tmp_path) -> Path:
    """A working folder that is not the checkout (nor inside it)."""
    assert CHECKOUT not in tmp_path.parents
    return tmp_path


def test_the_wheel_is_what_the_environment_imports(venv, outside):
    r = _call([venv / "bin" / "python", "-c",
               "import swarm, swarm.scenario as s; print(swarm.__file__); print(s.ASSETS)"], outside)
    module, assets = (Path(line) for line in r.stdout.split())
    assert venv in module.parents and venv in assets.parents
    assert (assets / "quadrotor.xml").is_file() and (assets / "scenarios" / "paper.toml").is_file()


def test_the_installed_command_lists_the_built_in_scenarios(venv, outside):
    names = [line.split()[0] for line in _call([venv / "bin" / "swarm", "scenarios"], outside).stdout.splitlines()]
    assert {"paper", "paper_design", "swarm70"} <= set(names)


def test_the_installed_command_plans_paper_outside_the_checkout(venv, outside):
    _call([venv / "bin" / "swarm", "run", "paper", "--planner-only"], outside)
    run = outside / "runs" / "paper"
    assert {"metrics.json", "trajectory.npz", "scenario.toml"} <= {p.name for p in run.iterdir()}
    assert json.loads((run / "metrics.json").read_text())["scenario"] == "paper"


@pytest.mark.slow
def test_the_installed_command_flies_paper_outside_the_checkout(venv, outside):
    out = outside / "X"
    _call([venv / "bin" / "swarm", "run", "paper", "--quiet", "--out", out], outside)
    assert {"metrics.json", "log.npz", "scenario.toml"} <= {p.name for p in out.iterdir()}
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] is True
