"""Compiled kernels: numba's ``njit(cache=True)``, applied by assignment after the definitions.

The kernels are compiled by ``name = compiled(name)`` at the end of their module rather than by
a decorator so that mutation testing (mutmut, which skips decorated functions) mutates them,
and under ``NUMBA_DISABLE_JIT=1`` they run as plain Python (docs: development, mutation testing).
"""

from __future__ import annotations

from numba import njit

__all__ = ["compiled"]


def compiled(*functions):
    """``njit(cache=True)`` of each function; one function gives one kernel, several a tuple."""
    out = tuple(njit(cache=True)(f) for f in functions)
    return out[0] if len(out) == 1 else out
