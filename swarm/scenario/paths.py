"""Where scenarios and drone models are: the built-in ones ship in the package ``swarm.assets``
(the checkout's top-level ``assets/`` folder), found with :mod:`importlib.resources`."""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path

from .model import ScenarioError

__all__ = ["ASSETS", "SCENARIO_DIR", "builtin_names", "resolve", "read_toml", "drone_file"]

# a folder on disk in an installed wheel and in an editable checkout alike (MuJoCo reads files by path)
ASSETS = Path(str(resources.files("swarm.assets"))).resolve()
SCENARIO_DIR = ASSETS / "scenarios"


def builtin_names() -> list[str]:
    """The built-in scenarios' names, sorted (``paper``, ...)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str | os.PathLike | None) -> Path:
    """The file of a built-in name or a path to a ``.toml`` file (default: ``paper``)."""
    if name_or_path is None:
        name_or_path = "paper"
    p = Path(name_or_path)
    if p.suffix == ".toml":
        if not p.is_file():
            raise ScenarioError(f"{p}: no such scenario file")
        return p
    cand = SCENARIO_DIR / f"{name_or_path}.toml"
    if not cand.is_file():
        raise ScenarioError(
            f"{name_or_path}: unknown scenario; built-in ones are "
            f"{', '.join(builtin_names())}, or give a path to a .toml file"
        )
    return cand


def read_toml(path: Path) -> dict:
    """The tables of the TOML file ``path``; unreadable or invalid: :class:`ScenarioError`."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start}); TOML files are UTF-8") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror})") from None


def drone_file(drone: str, scenario: Path) -> Path | None:
    """``world.drone``: an absolute path, a built-in model (``quadrotor.xml``), or a path relative to
    the scenario file's folder, in that order; None when none of them is a file."""
    p = Path(drone)
    first = p if p.is_absolute() else ASSETS / drone
    if first.is_file():
        return first.resolve()
    alt = scenario.parent / drone
    return alt.resolve() if alt.is_file() else None
