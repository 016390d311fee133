"""The package's refusals: one base class, so a caller (and the CLI) catches them all.

This module imports nothing, so every layer may use it without reaching into another. Each
refusal's message names the thing and the reason in one line; the CLI prints it and exits 2.
"""

__all__ = ["SwarmError", "UsageError", "PlannerError", "ScenarioError", "one_line"]


class SwarmError(ValueError):
    """Any input the library refuses: a scenario, a drone model, a planner configuration, a design,
    an argument. A ``ValueError``, so code that caught those before still does."""


class UsageError(SwarmError):
    """Bad command-line or API input, reported as one line with exit status 2."""


class PlannerError(SwarmError):
    """A planner configuration the paper's closed loop cannot run as asked (law, step, switching)."""


class ScenarioError(SwarmError):
    """A scenario cannot be run as written; the message is ``FILE: key: reason``."""


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (a multi-line library message, joined); its type's name if empty."""
    text = " ".join(str(exc).split())
    return text if text else type(exc).__name__
