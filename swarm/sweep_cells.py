"""The cells of a sweep's grid and their statistics: one canonical form per value (two values
with the same form are one cell) and the Wilson interval of a success rate."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping

from .scenario.overrides import plain

__all__ = ["canonical", "wilson_interval"]


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate ``successes / n``."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # at 0 and at n successes the bound is 0 (1) exactly; the floating-point difference can miss it
    return (0.0 if successes == 0 else max(0.0, mid - half), 1.0 if successes == n else min(1.0, mid + half))


def canonical(value: object) -> object:
    """A value as the scenario reads it, hashable: numbers by their value (``0`` and ``0.0`` are
    one), lists as tuples, tables as sorted tuples. Two values with the same canonical form are
    the same cell."""
    value = plain(value)
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, numbers.Integral):
        return ("num", int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        return ("num", int(v)) if math.isfinite(v) and v.is_integer() else ("num", v)
    if isinstance(value, (list, tuple)):
        return ("list", tuple(canonical(v) for v in value))
    if isinstance(value, Mapping):
        return ("table", tuple(sorted((str(k), canonical(v)) for k, v in value.items())))
    return ("str", value) if isinstance(value, str) else ("other", repr(value))


def _number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
