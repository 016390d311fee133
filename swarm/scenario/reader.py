"""Typed access to one TOML table: ``FILE: key: reason`` errors, unknown keys refused, and the schema.

Every read names the key's meaning (``doc``) and its check (:mod:`.checks`). A reader made with a
:class:`Recorder` also writes down, for each key it is asked for, its type, default, range and
meaning: the key reference (:mod:`.reference`) is what the loader itself asked for.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .checks import Check
from .model import ScenarioError

__all__ = ["Reader", "Recorder", "REQUIRED", "describe", "all_numbers"]

REQUIRED: Any = ...  # the default of a key that must be given

_KIND_NAMES = {
    float: "a number",
    int: "a whole number",
    str: "a string",
    bool: "true or false",
    list: "a list",
    dict: "a table",
}
_TYPE_TEXT = {float: "number", int: "whole number", str: "string", bool: "boolean", list: "list", dict: "table"}


def describe(val: object) -> str:
    """``a number 3.5``: the kind and (shortened) value, for the reasons."""
    kind = {
        bool: "a boolean",
        int: "a whole number",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(val), type(val).__name__)
    text = repr(val)
    return f"{kind} {text if len(text) <= 40 else text[:37] + '...'}"


def all_numbers(obj: object) -> bool:
    """A number, or (nested) lists of numbers only; booleans are not numbers."""
    if isinstance(obj, list):
        return all(all_numbers(v) for v in obj)
    return isinstance(obj, (int, float)) and not isinstance(obj, bool)


def show_default(value: object) -> str:
    """A default as a TOML reader would write it; ``REQUIRED`` shows as ``required``."""
    if value is REQUIRED:
        return "required"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (int, float, np.number)):
        return f"{float(value):g}" if isinstance(value, (float, np.floating)) else str(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(show_default(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{}" if not value else "{ " + ", ".join(f"{k} = {show_default(v)}" for k, v in value.items()) + " }"
    return str(value)


class Recorder:
    """The keys a loader asked for, in the order it asked: ``entries[key] = [type, default, ranges, meaning]``.

    A key asked for twice (each keyframe, each wall) must be described the same way each time; a
    check applied later (:meth:`Reader.require`) adds its range."""

    def __init__(self) -> None:
        self.entries: dict[str, list[Any]] = {}

    def record(self, key: str, type_text: str, default: str, range_text: str, meaning: str) -> None:
        entry = self.entries.get(key)
        if entry is None:
            self.entries[key] = [type_text, default, [range_text] if range_text else [], meaning]
            return
        if (entry[0], entry[1], entry[3]) != (type_text, default, meaning):
            raise RuntimeError(
                f"scenario key {key} is described two ways: {entry} and {[type_text, default, range_text, meaning]}"
            )
        if range_text and range_text not in entry[2]:
            entry[2].append(range_text)


class Reader:
    """One table of a scenario file at ``prefix`` (``world.corridor.wall[0].``); ``used`` collects the
    keys read, and :meth:`finish` refuses the others."""

    def __init__(self, file: str, table: dict, prefix: str = "", recorder: Recorder | None = None):
        self.file, self.table, self.prefix, self.recorder = file, table, prefix, recorder
        self.used: set[str] = set()

    def err(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.file}: {self.prefix}{key}: {reason}")

    def has(self, key: str) -> bool:
        return key in self.table

    def _note(
        self, key: str, type_text: str, default: object, check: Check | None, doc: str, default_text: str | None
    ) -> None:
        self.used.add(key)
        if self.recorder is not None:
            path = re.sub(r"\[\d+\]", "[i]", self.prefix) + key
            self.recorder.record(
                path,
                type_text,
                default_text if default_text is not None else show_default(default),
                check.range if check is not None else "",
                doc,
            )

    def raw(
        self,
        key: str,
        default: object,
        *,
        type_text: str,
        doc: str,
        range_text: str = "",
        default_text: str | None = None,
    ) -> Any:
        """The value as the file has it (``default`` when absent), for keys of more than one kind."""
        self._note(key, type_text, default, Check(range_text, bool, "") if range_text else None, doc, default_text)
        return self.table.get(key, default)

    def get(
        self,
        key: str,
        kind: type,
        default: object = REQUIRED,
        *,
        doc: str,
        check: Check | None = None,
        default_text: str | None = None,
        type_text: str | None = None,
    ) -> Any:
        """``key`` as ``kind`` (ints pass as floats), finite, and passing ``check``."""
        self._note(key, type_text or _TYPE_TEXT.get(kind, kind.__name__), default, check, doc, default_text)
        if key not in self.table:
            if default is REQUIRED:
                raise self.err(key, "missing")
            return default
        return self.parse(key, kind, check)

    def parse(self, key: str, kind: type, check: Check | None = None) -> Any:
        """The given value of ``key`` as ``kind`` (no record: the caller has described the key)."""
        val = self.table[key]
        if kind is float and isinstance(val, int) and not isinstance(val, bool):
            val = float(val)
        if not isinstance(val, kind) or isinstance(val, bool) and kind is not bool:
            raise self.err(key, f"expected {_KIND_NAMES.get(kind, kind.__name__)}, got {describe(val)}")
        if (
            kind is float and isinstance(val, float) and not np.isfinite(val)
        ):  # a float by now: the isinstance narrows it for mypy
            raise self.err(key, f"must be a finite number, got {val!r}")
        self.require(key, val, check, record=False)
        return val

    def array(
        self,
        key: str,
        shape: Sequence[int | None],
        default: object = REQUIRED,
        *,
        doc: str,
        check: Check | None = None,
        dims: Sequence[str] | None = None,
        default_text: str | None = None,
    ) -> Any:
        """``key`` as a float array of ``shape`` (None: any length); ``dims`` names the sizes for the reference."""
        self._note(
            key, array_type(dims or ["N" if s is None else str(s) for s in shape]), default, check, doc, default_text
        )
        if key not in self.table:
            if default is REQUIRED:
                raise self.err(key, "missing")
            return default
        return self.parse_array(key, shape, check)

    def parse_array(self, key: str, shape: Sequence[int | None], check: Check | None = None) -> np.ndarray:
        """The given value of ``key`` as a finite float array of ``shape`` (no record)."""
        raw = self.table[key]
        if not all_numbers(raw):
            raise self.err(key, f"expected an array of numbers, got {describe(raw)}")
        try:
            arr = np.asarray(raw, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self.err(key, "expected an array of numbers with rows of equal length") from None
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            want = "x".join("N" if s is None else str(s) for s in shape)
            raise self.err(key, f"expected shape {want}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise self.err(key, "non-finite value")
        self.require(key, arr, check, record=False)
        return arr

    def indices(self, key: str, default: object = REQUIRED, *, doc: str) -> list[int]:
        """A list of agent indices (whole numbers >= 0)."""
        self._note(key, "list of agent indices", default, None, doc, None)
        if key not in self.table:
            if default is REQUIRED:
                raise self.err(key, "missing")
            return default  # type: ignore[return-value]
        val = self.parse(key, list)
        bad = [v for v in val if isinstance(v, bool) or not isinstance(v, int) or v < 0]
        if bad:
            raise self.err(key, f"expected agent indices (whole numbers >= 0), got {bad[0]!r}")
        return val

    def sub(self, key: str, required: bool = False, *, doc: str) -> Reader:
        """The table ``[key]`` as a reader (empty when absent and not ``required``)."""
        self._note(key, "table", REQUIRED if required else None, None, doc, None if required else "absent")
        t = self.table.get(key, None)
        if t is None:
            if required:
                raise self.err(key, "missing table")
            t = {}
        if not isinstance(t, dict):
            raise self.err(key, f"expected a table, got {describe(t)}")
        return Reader(self.file, t, f"{self.prefix}{key}.", self.recorder)

    def tables(self, key: str, *, doc: str, most: int | None = None) -> list[Reader]:
        """A list of tables (``[[key]]``), each as a reader prefixed ``key[i].``; absent: empty;
        more than ``most`` refused."""
        self._note(key, "array of tables" + (f" (at most {most})" if most is not None else ""), [], None, doc, "none")
        items = self.parse(key, list) if key in self.table else []
        if most is not None and len(items) > most:
            raise self.err(key, f"{len(items)} tables: at most {most}")
        out = []
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise self.err(f"{key}[{i}]", f"expected a table, got {describe(item)}")
            out.append(Reader(self.file, item, f"{self.prefix}{key}[{i}].", self.recorder))
        return out

    def auto_or(
        self,
        key: str,
        auto: Callable[[], Any],
        given: Callable[[str], Any],
        *,
        type_text: str,
        doc: str,
        check: Check | None = None,
        default_text: str = "",
    ) -> Any:
        """``key`` absent or ``"auto"``: ``auto()``; otherwise ``given(key)`` (which reads it unrecorded)."""
        self._note(
            key, f'"auto" or {type_text}', "auto", check, doc, '"auto"' + (f" ({default_text})" if default_text else "")
        )
        if self.table.get(key, "auto") == "auto":
            return auto()
        return given(key)

    def require(self, key: str, value: Any, check: Check | None, *, record: bool = True) -> None:
        """Raise ``FILE: key: reason`` unless ``value`` passes ``check``; a rule across keys, applied
        after they are read, adds its range to ``key``'s entry in the reference."""
        if check is None:
            return
        if record and self.recorder is not None:
            path = re.sub(r"\[\d+\]", "[i]", self.prefix) + key
            entry = self.recorder.entries.get(path)
            if entry is not None and check.range not in entry[2]:
                entry[2].append(check.range)
        msg = check(value)
        if msg:
            raise self.err(key, msg)

    def finish(self) -> None:
        """Refuse the first key of this table (sorted) that nothing read."""
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.err(unknown[0], "unknown key")


def array_type(dims: Sequence[str]) -> str:
    """``array of 3 numbers``, ``N×3 array of numbers``."""
    if len(dims) == 1:
        return f"array of {dims[0]} numbers"
    return "×".join(dims) + " array of numbers"
