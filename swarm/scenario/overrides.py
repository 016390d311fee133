"""Overrides of scenario keys, written as the validation messages write them (``a.b[0].c``)."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping

import numpy as np

from .model import ScenarioError

__all__ = ["apply_override", "parse_override", "plain"]

_KEY_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _steps(key: str, file: str) -> list[str | int]:
    """``a.b[0].c`` as ``["a", "b", 0, "c"]``."""
    parts = key.split(".") if isinstance(key, str) else []
    steps: list[str | int] = []
    for part in parts:
        mt = _KEY_PART.match(part)
        if not mt:
            raise ScenarioError(
                f"{file}: {key}: not a scenario key (write it as in the messages, e.g. "
                f"world.corridor.wall[0].opening[0].width)"
            )
        steps.append(mt.group(1))
        steps += [int(ix) for ix in re.findall(r"\d+", mt.group(2))]
    if not steps:
        raise ScenarioError(f"{file}: {key!r}: not a scenario key")
    return steps


def apply_override(data: dict, key: str, value: object, file: str = "override") -> None:
    """Set ``key`` (``a.b[0].c``) in the raw tables ``data`` to ``value``; tables on the way may be
    missing (they are created), list entries must exist. Unknown keys are left to validation."""
    steps = _steps(key, file)
    node: object = data
    for here, nxt in zip(steps[:-1], steps[1:]):
        if isinstance(here, int):
            if not isinstance(node, list) or here >= len(node):
                raise ScenarioError(
                    f"{file}: {key}: no entry [{here}] (there are {len(node) if isinstance(node, list) else 0})"
                )
            node = node[here]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"{file}: {key}: {here} is inside a value that is not a table")
            if here not in node:
                node[here] = [] if isinstance(nxt, int) else {}
            node = node[here]
    last = steps[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ScenarioError(f"{file}: {key}: no entry [{last}]")
        node[last] = plain(value)
    elif not isinstance(node, dict):
        raise ScenarioError(f"{file}: {key}: {last} is inside a value that is not a table")
    else:
        node[last] = plain(value)


def plain(value: object) -> object:
    """numpy scalars and arrays as the TOML types they stand for."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    return value


def parse_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` from the command line; VALUE is read as TOML (``10.0``, ``[1, 2]``,
    ``"ground"``), and a bare word that is not TOML is taken as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. --set dynamics.order=3")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value
