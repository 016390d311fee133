"""Named checks on one scenario value: the range the key reference shows is the test applied.

A :class:`Check` carries the range as text (``"> 0"``, ``"[0, 1)"``), the test and the reason a
failure gives (the ``reason`` of ``FILE: key: reason``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "Check",
    "positive",
    "at_least",
    "within",
    "between",
    "one_of",
    "up_to",
    "each_within",
    "norm_at_most",
    "MAX_DURATION",
    "MAX_STEPS",
    "MAX_AGENTS",
    "MAX_TABLES",
    "MAX_SMOOTHNESS",
    "MAX_WIND",
    "MAX_GUST",
    "MAX_DRAG",
    "MAX_MOTOR_TAU",
    "MAX_COMM_DELAY",
    "MAX_DELAY_STEPS",
    "MAX_SPEED",
    "MAX_LENGTH",
    "MAX_GAIN",
]

# The physical and size bounds of a scenario: what a file may set, each stated once.
MAX_DURATION = 3600.0  # s, a run (and a designed maneuver) lasts at most an hour
MAX_STEPS = 5_000_000  # physics steps of one run (an hour at 1 ms is 3.6 million)
MAX_AGENTS = 1000  # rows of formation.nominal
MAX_TABLES = 1000  # keyframes, walls, openings of a wall, motor faults
MAX_SMOOTHNESS = 12  # the schedule's continuity C^k
MAX_WIND = 100.0  # m/s, mean wind (a category-5 hurricane is 70 m/s)
MAX_GUST = 50.0  # m/s, gust standard deviation per axis
MAX_DRAG = 10.0  # N s^2/m^2 or N s/m per axis (a 1 kg quadrotor's is about 0.01)
MAX_MOTOR_TAU = 1.0  # s, an actuator's lag (real motors: 10 to 100 ms)
MAX_COMM_DELAY = 1.0  # s, transport delay of a packet
MAX_DELAY_STEPS = 1000  # planner steps a packet may be delayed
MAX_SPEED = 100.0  # m/s, a designed cruise speed or a reference's limit
MAX_LENGTH = 1.0e4  # m, lengths, heights and distances in the world
MAX_GAIN = 1.0e6  # c1, c2, the decay rate, zeta, the poles' magnitude, a boundary layer


@dataclass(frozen=True)
class Check:
    """``ok(value)`` or the reason ``message`` (text, or a function of the value)."""

    range: str
    ok: Callable[[Any], bool]
    message: str | Callable[[Any], str]

    def __call__(self, value: Any) -> str | None:
        """None when ``value`` passes, else the reason it fails."""
        if self.ok(value):
            return None
        return self.message(value) if callable(self.message) else self.message


def _num(v: float) -> str:
    return f"{v:g}"


positive = Check("> 0", lambda v: bool(v > 0), "must be positive")


def at_least(lo: float, unit: str = "") -> Check:
    """``v >= lo``; ``unit`` is named in the reason (``must be >= 0 (s)``)."""
    return Check(f">= {_num(lo)}", lambda v: bool(v >= lo), f"must be >= {_num(lo)}" + (f" ({unit})" if unit else ""))


def within(lo: float, hi: float, *, open_high: bool = False, unit: str = "") -> Check:
    """``lo <= v <= hi`` (``v < hi`` with ``open_high``): ``[lo, hi]`` or ``[lo, hi)``."""
    text = f"[{_num(lo)}, {_num(hi)}{')' if open_high else ']'}" + (f" {unit}" if unit else "")
    return Check(text, lambda v: bool(lo <= v < hi if open_high else lo <= v <= hi), f"must be within {text}")


def up_to(hi: float, unit: str = "", *, strict_low: bool = False) -> Check:
    """``0 <= v <= hi`` (``0 < v`` with ``strict_low``): a quantity with a physical bound."""
    text = f"{'(' if strict_low else '['}0, {_num(hi)}]" + (f" {unit}" if unit else "")

    def reason(v: float) -> str:
        if strict_low and not v > 0:
            return "must be positive"
        if not v >= 0:
            return "must be >= 0" + (f" ({unit})" if unit else "")
        return f"must be at most {_num(hi)}" + (f" {unit}" if unit else "") + " (the bound of what is physical here)"

    return Check(text, lambda v: bool((v > 0 if strict_low else v >= 0) and v <= hi), reason)


def each_within(lo: float, hi: float, unit: str = "") -> Check:
    """Every entry of an array within ``[lo, hi]``."""
    text = f"[{_num(lo)}, {_num(hi)}] on every axis" + (f" ({unit})" if unit else "")
    units = f" {unit}" if unit else ""

    def reason(a) -> str:
        if np.any(np.asarray(a) < lo):
            return f"must be >= {_num(lo)} on every axis"
        return f"must be at most {_num(hi)}{units} on every axis (the bound of what is physical here)"

    return Check(text, lambda a: bool(np.all((np.asarray(a) >= lo) & (np.asarray(a) <= hi))), reason)


def norm_at_most(hi: float, unit: str = "") -> Check:
    """A vector no longer than ``hi``."""
    text = f"norm <= {_num(hi)}" + (f" {unit}" if unit else "")
    return Check(text, lambda a: bool(np.linalg.norm(a) <= hi), f"must have a {text}")


def between(lo: int, hi: int) -> Check:
    """A whole number from ``lo`` to ``hi``, both included."""
    return Check(f"{lo} .. {hi}", lambda v: lo <= v <= hi, f"must be between {lo} and {hi}")


def one_of(options: Iterable[str], what: str = "") -> Check:
    """One of the strings ``options``; ``what`` names the value in the reason (``unknown law 'x'; ...``)."""
    opts = tuple(options)
    quoted = ", ".join(f'"{o}"' for o in opts)
    if what:
        return Check(
            f"one of {quoted}", lambda v: v in opts, lambda v: f"unknown {what} {v!r}; choose one of {', '.join(opts)}"
        )
    return Check(f"one of {quoted}", lambda v: v in opts, "must be " + " or ".join(f'"{o}"' for o in opts))
