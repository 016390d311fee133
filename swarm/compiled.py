"""Compiled kernels: numba's ``njit(cache=True)``, applied by assignment after the definitions.

The kernels are compiled by ``name = compiled(name)`` at the end of their module rather than by
a decorator so that mutation testing (mutmut, which skips decorated functions) mutates them,
and under ``NUMBA_DISABLE_JIT=1`` they run as plain Python (docs: development, mutation testing).

Compilation is lazy: a kernel compiles (or loads from numba's cache) on its first call, so a run
pays only for the paths it takes. Each kernel is meant to have one specialisation: its callers
pass C-contiguous float64 arrays (int64 for indices) and no integer literals to kernels that
other kernels also call (``tests/test_startup.py`` checks that a flight compiles each once). The
kernels use loops and BLAS products (``np.dot``), not array expressions or slice assignments,
which take numba seconds to compile and give the same numbers element by element.
"""

from __future__ import annotations

from numba import njit

__all__ = ["compiled", "compile_for", "KERNELS"]

KERNELS: list = []  # every kernel made here, in the order their modules were imported


def compiled(*functions):
    """``njit(cache=True)`` of each function; one function gives one kernel, several a tuple."""
    out = tuple(njit(cache=True)(f) for f in functions)
    KERNELS.extend(out)
    return out[0] if len(out) == 1 else out


def compile_for(kernel, *args) -> None:
    """Compile (or load from numba's cache) ``kernel``'s specialisation for ``args`` without
    running it, the one a call with ``args`` then uses: a process compiles while another works.
    Nothing under ``NUMBA_DISABLE_JIT=1``."""
    if hasattr(kernel, "compile"):
        from numba import typeof

        kernel.compile(tuple(typeof(a) for a in args))
