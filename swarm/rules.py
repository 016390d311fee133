"""The rules of the values a user gives by hand (a seed, a noise level, an order, a time limit),
each stated once and used by the scenario loader, the command line and the Python API.

A :class:`Rule` checks a Python value (numpy scalars count as numbers; booleans never do) and
parses a command-line word; either way a refusal is one :class:`~swarm.errors.UsageError` line
that names the value and what it must be.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

from .errors import UsageError

__all__ = ["Rule", "SEED", "NOISE", "ORDER", "TIMEOUT", "COUNT", "PORT"]


@dataclass(frozen=True)
class Rule:
    """A value named ``name`` of kind ``kind`` (int or float) that passes ``test``, else 'must be NEED'."""

    name: str
    kind: type
    need: str
    test: Callable[[float], bool]

    def accepts(self, value: object) -> bool:
        """``value`` is of the rule's kind (an int for a float rule too) and passes its test."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        if self.kind is int and not isinstance(value, numbers.Integral):
            return False
        return bool(self.test(value))

    def __call__(self, value: object, what: str | None = None):
        """``value`` as the rule's kind; :class:`UsageError` ``NAME VALUE: must be NEED`` if it fails."""
        if not self.accepts(value):
            raise UsageError(f"{what or self.name} {value!r}: must be {self.need}")
        return self.kind(value)

    def parse(self, text: str):
        """A command-line word as the rule's kind (an argparse ``type``)."""
        try:
            value = self.kind(text)
        except ValueError:
            kind = "a whole number" if self.kind is int else "a number"
            raise UsageError(f"{self.name} {text!r}: is not {kind}") from None
        return self(value)


def _finite(v) -> bool:
    return math.isfinite(v)


SEED = Rule("seed", int, "a whole number >= 0 (below 2**63)", lambda v: 0 <= v < 2 ** 63)
NOISE = Rule("noise", float, "a finite number >= 0 (m)", lambda v: _finite(v) and v >= 0)
ORDER = Rule("order", int, "a whole number between 1 and 8", lambda v: 1 <= v <= 8)
TIMEOUT = Rule("timeout", float, "a finite number > 0 (s)", lambda v: _finite(v) and v > 0)
COUNT = Rule("count", int, "a whole number > 0", lambda v: v > 0)
PORT = Rule("port", int, "a whole number between 1 and 65535", lambda v: 0 < v < 65536)
