"""Scenario tables -> TOML text a user can read and edit: arrays inline, each row of a matrix on
its own line, agent-index maps as inline tables, and optional comments after keys."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TypeGuard

import tomli_w

__all__ = ["to_toml"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def to_toml(tables: dict, notes: Mapping[str, object] | None = None, header: str = "") -> str:
    """TOML text of ``tables`` that ``tomllib.loads`` reads back to ``tables``.

    ``notes`` maps dotted keys (``"duration"``, ``"world.corridor.width"``) to a comment written
    after the key, and an array of tables (``"maneuver.keyframe"``) to a list of comments, one
    after each entry's ``[[header]]``. ``header`` (comment lines) comes first.
    """
    body = _table(tables, notes or {}, "")
    if not header:
        return body
    return header + ("" if header.endswith("\n") else "\n") + body


def _key(k: object) -> str:
    k = str(k)
    return k if _BARE.match(k) else _scalar(k)


def _scalar(v: object) -> str:
    return tomli_w.dumps({"v": v})[4:].rstrip("\n")  # tomli_w's own literal (floats by repr)


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_matrix(v: object) -> TypeGuard[list[list[float]]]:
    """A list of two or more rows, each a non-empty list of numbers."""
    return (
        isinstance(v, list)
        and len(v) > 1
        and all(isinstance(r, list) and r and all(_is_number(x) for x in r) for r in v)
    )


def _value(v: object) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return _scalar(v)


def _is_table_array(v: object) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _inline(v: object) -> bool:
    """Written as ``key = value``: everything but sub-tables (agent-index maps excepted) and arrays of tables."""
    if isinstance(v, dict):
        return all(str(k).isdigit() for k in v)
    return not _is_table_array(v)


def _assignment(k: str, v: object, note: object) -> list[str]:
    comment = f"  # {note}" if isinstance(note, str) else ""
    if _is_matrix(v):
        rows = [f"    {_value(r)}" + ("," if i < len(v) - 1 else "") for i, r in enumerate(v)]
        return [f"{_key(k)} = [{comment}", *rows, "]"]
    return [f"{_key(k)} = {_value(v)}{comment}"]


def _table(tables: Mapping, notes: Mapping[str, object], prefix: str) -> str:
    out: list[str] = []
    for k, v in tables.items():
        if _inline(v):
            out += _assignment(k, v, notes.get(f"{prefix}{k}"))
    for k, v in tables.items():
        if _inline(v):
            continue
        name = f"{prefix}{_key(k)}"
        if isinstance(v, dict):
            out += ["", f"[{name}]", _table(v, notes, name + ".").rstrip("\n")]
            continue
        per = notes.get(f"{prefix}{k}") or []
        for i, item in enumerate(v):
            note = per[i] if isinstance(per, list) and i < len(per) else None
            out += [
                "",
                f"[[{name}]]" + (f"   # {note}" if note is not None else ""),
                _table(item, notes, name + ".").rstrip("\n"),
            ]
    return "\n".join(out) + "\n"
