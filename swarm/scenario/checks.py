"""Named checks on one scenario value: the range the key reference shows is the test applied.

A :class:`Check` carries the range as text (``"> 0"``, ``"[0, 1)"``), the test and the reason a
failure gives (the ``reason`` of ``FILE: key: reason``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["Check", "positive", "at_least", "within", "between", "one_of"]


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


def between(lo: int, hi: int) -> Check:
    """A whole number from ``lo`` to ``hi``, both included."""
    return Check(f"{lo} .. {hi}", lambda v: lo <= v <= hi, f"must be between {lo} and {hi}")


def one_of(options: Iterable[str], what: str = "") -> Check:
    """One of the strings ``options``; ``what`` names the value in the reason (``unknown law 'x'; ...``)."""
    opts = tuple(options)
    quoted = ", ".join(f'"{o}"' for o in opts)
    if what:
        return Check(f"one of {quoted}", lambda v: v in opts,
                     lambda v: f"unknown {what} {v!r}; choose one of {', '.join(opts)}")
    return Check(f"one of {quoted}", lambda v: v in opts, "must be " + " or ".join(f'"{o}"' for o in opts))
