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

import sys
import types

from numba import njit

__all__ = ["compiled", "compile_for", "in_python", "KERNELS"]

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


_TWINS: dict[str, dict] = {}  # module name -> its globals with every kernel replaced by its Python code


def in_python(kernel):
    """``kernel``'s Python code, calling its callee kernels' Python code too: nothing compiles.

    For a few calls whose compile would cost more than running them in Python (a small system's
    probes). The same operations in the same order; where a kernel's product is a BLAS call, the
    Python code's is numpy's. Under ``NUMBA_DISABLE_JIT=1`` the kernel itself."""
    py = getattr(kernel, "py_func", None)
    return kernel if py is None else _twin_globals(py.__module__)[py.__name__]


def _twin_globals(module: str) -> dict:
    """A copy of ``module``'s globals in which each kernel is a plain function over this copy (a
    kernel of another module: that module's twin)."""
    if module not in _TWINS:
        g = _TWINS[module] = dict(vars(sys.modules[module]))
        for name, value in list(g.items()):
            py = getattr(value, "py_func", None)
            if py is None or not any(value is k for k in KERNELS):
                continue
            if py.__module__ == module:
                g[name] = types.FunctionType(py.__code__, g, py.__name__, py.__defaults__, py.__closure__)
            else:
                g[name] = _twin_globals(py.__module__)[py.__name__]
    return _TWINS[module]
