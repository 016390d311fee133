"""A scenario's seed and the random streams drawn from it.

The planner's noise and initial errors draw from ``default_rng(seed)``; each disturbance draws
from a stream of its own (:func:`stream`), so switching a disturbance on leaves the noise of a
seed as it was.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAMS", "stream"]

STREAMS = {"comm": 1, "wind": 2}


def stream(seed: int, part: str) -> np.random.Generator:
    """The random generator of a disturbance ``part`` ("comm", "wind") for the scenario's ``seed``."""
    return np.random.default_rng([seed, STREAMS[part]])
