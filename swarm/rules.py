"""The rules of the values a user gives by hand (a seed, a noise level, an order, a time limit),
each stated once and used by the scenario loader, the command line and the Python API.

A :class:`Rule` checks a Python value (numpy scalars count as numbers; booleans never do) and
parses a command-line word; either way a refusal is one :class:`~swarm.errors.UsageError` line
that names the value and what it must be. The functions below check the arguments that are not
one number (flags, paths, overrides, a sweep's seeds, a scheduler's address); a value of the
wrong type is a ``TypeError`` naming the argument.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import UsageError

__all__ = [
    "Rule",
    "SEED",
    "NOISE",
    "ORDER",
    "TIMEOUT",
    "COUNT",
    "PORT",
    "WORKERS",
    "SEED_COUNT",
    "MAX_SEEDS",
    "MAX_RUNS",
    "flag",
    "path_arg",
    "overrides",
    "seed_list",
    "scheduler_address",
]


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
        return bool(self.test(value))  # type: ignore[arg-type]  # typeshed's numbers.Real is no float (python/mypy#3186)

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


SEED = Rule("seed", int, "a whole number >= 0 (below 2**63)", lambda v: 0 <= v < 2**63)
NOISE = Rule("noise", float, "a number in [0, 10000] (m)", lambda v: _finite(v) and 0 <= v <= 1e4)
ORDER = Rule("order", int, "a whole number between 1 and 8", lambda v: 1 <= v <= 8)
TIMEOUT = Rule("timeout", float, "a finite number > 0 (s)", lambda v: _finite(v) and v > 0)
COUNT = Rule("count", int, "a whole number > 0", lambda v: v > 0)
PORT = Rule("port", int, "a whole number between 1 and 65535", lambda v: 0 < v < 65536)


WORKERS = Rule("workers", int, "a whole number between 1 and 256", lambda v: 1 <= v <= 256)
MAX_SEEDS = 10_000  # seeds per grid cell
MAX_RUNS = 100_000  # runs in one sweep (cells x seeds)
SEED_COUNT = Rule("seeds", int, f"a whole number between 1 and {MAX_SEEDS}", lambda v: 1 <= v <= MAX_SEEDS)
_SCHEMES = ("tcp", "tls")


def flag(value: object, what: str) -> bool:
    """A yes/no argument: ``True`` or ``False`` (numpy booleans too), nothing else."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise TypeError(f"{what}: must be True or False, got {_show(value)}")


def path_arg(value: object, what: str) -> Path:
    """A file or folder argument: a non-empty ``str`` or ``os.PathLike``."""
    if not isinstance(value, (str, os.PathLike)):
        raise TypeError(f"{what}: must be a path (str or os.PathLike), got {_show(value)}")
    if str(value).strip() == "":
        raise UsageError(f"{what} '': give a name")
    return Path(value)


def overrides(value: object, what: str = "overrides") -> dict:
    """Scenario overrides: ``None`` (none) or a mapping of keys (``str``, as the messages write
    them) to values."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        hint = " (dict(pairs) makes one from a list of pairs)" if isinstance(value, (list, tuple)) else ""
        raise TypeError(
            f'{what}: must be a mapping of scenario keys to values, e.g. {{"noise": 0.01}}, got {_show(value)}{hint}'
        )
    for key in value:
        if not isinstance(key, str):
            raise TypeError(f'{what}: keys must be scenario keys as text, e.g. "noise", got {_show(key)}')
    return dict(value)


def seed_list(seeds: object) -> list[int]:
    """The seeds of a sweep: a count N (seeds 0 .. N-1, N <= MAX_SEEDS) or distinct seeds (a list,
    tuple, range or 1-D array of whole numbers >= 0)."""
    if isinstance(seeds, (str, bytes, Mapping)) or isinstance(seeds, (bool, np.bool_)):
        raise TypeError(f"seeds: must be a count (a whole number) or a list of seeds, got {_show(seeds)}")
    if isinstance(seeds, numbers.Integral):
        return list(range(SEED_COUNT(seeds)))
    if isinstance(seeds, np.ndarray):
        if seeds.ndim != 1:
            raise ValueError(f"seeds: a 1-D array of seeds, got shape {seeds.shape}")
        seeds = seeds.tolist()
    if not isinstance(seeds, (list, tuple, range)):
        raise TypeError(f"seeds: must be a count (a whole number) or a list of seeds, got {_show(seeds)}")
    out = [SEED(s, "seeds: the seed") for s in seeds]
    if not out or len(out) > MAX_SEEDS:
        raise UsageError(f"seeds: give between 1 and {MAX_SEEDS} seeds, got {len(out)}")
    if len(set(out)) != len(out):
        twice = next(s for s in out if out.count(s) > 1)
        raise UsageError(f"seeds: seed {twice} is given twice; a sweep flies each seed once per cell")
    return out


def scheduler_address(text: object) -> tuple[str, str, int]:
    """A Dask scheduler's address ``tcp://HOST:PORT`` (or ``tls://``) as (scheme, host, port)."""
    if not isinstance(text, str):
        raise TypeError(f"scheduler: must be an address like 'tcp://host:8786', got {_show(text)}")
    scheme, sep, rest = text.strip().partition("://")
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or scheme not in _SCHEMES or not colon or not host or any(c.isspace() or c in "/?#@" for c in host):
        raise UsageError(
            f"--scheduler {text!r}: not a scheduler address; give tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786"
        )
    if not port.isdigit():
        raise UsageError(f"--scheduler {text!r}: the port {port!r} is not a whole number")
    return scheme, host, PORT(int(port), f"--scheduler {text!r}: the port")


def _show(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"
