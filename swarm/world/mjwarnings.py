"""MuJoCo's warnings as data: recorded, never printed, never written to ``MUJOCO_LOG.TXT``.

MuJoCo reports a warning (an unstable simulation, a full contact buffer) through
``mju_warning``, which by default prints it and appends it to ``MUJOCO_LOG.TXT`` in the working
folder. :func:`install` routes it to a recorder instead (``mujoco.set_mju_user_warning``);
:func:`line` turns a run's warnings (``data.warning``'s counters and the recorded texts) into the
one line that goes into the run's summary.
"""

from __future__ import annotations

import mujoco

__all__ = ["install", "reset", "line"]

_MESSAGES: list[str] = []  # the texts MuJoCo gave since the last reset (one per kind and run at most)
_KEEP = 16  # texts kept


def _record(message: str) -> None:
    if len(_MESSAGES) < _KEEP:
        _MESSAGES.append(" ".join(str(message).split()))


def install() -> None:
    """Route MuJoCo's warnings to the recorder, for this process (idempotent)."""
    mujoco.set_mju_user_warning(_record)


def reset() -> None:
    """Forget the texts recorded so far: a run starts."""
    install()
    _MESSAGES.clear()


def line(data: mujoco.MjData) -> str | None:
    """``MuJoCo warnings: ...``: each kind that occurred with its count and MuJoCo's text, or None."""
    parts = []
    for i, w in enumerate(data.warning):
        if int(w.number) > 0:
            name = mujoco.mjtWarning(i).name.removeprefix("mjWARN_")
            parts.append(f"{int(w.number)} x {name}")
    if not parts:
        return None
    texts = "; ".join(dict.fromkeys(m.removeprefix("WARNING: ") for m in _MESSAGES))
    return "MuJoCo warnings: " + ", ".join(parts) + (f" ({texts})" if texts else "")
