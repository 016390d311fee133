"""The physics loop's kernels compiled beside a run's set-up, on a fresh install.

On an empty numba cache the tracker's kernel takes about 3 s to compile, and the loop asks for it
only once the gains, the planner and the scene are built. :func:`start`
forks a process that compiles it, and the loop's crossing check, into numba's cache meanwhile
(``swarm.world.loop.compile_ahead``); :func:`wait`, before the loop's first step, waits for that
process, and the loop's own call then loads the kernels from the cache (the same code, the same
specialisation: the arguments' types are the loop's). Nothing happens where numba's cache
already holds them, and only where the planner's process could run too
(:func:`swarm.world.planproc.forkable`).
"""

from __future__ import annotations

import multiprocessing as mp
import os

from ..compiled import compile_for
from .planproc import die_with_parent, forkable

__all__ = ["start", "wait", "cancel"]

_running: list = []  # the compiling process, while it runs


def _cached(kernel) -> bool:
    """Whether numba's cache has an index for ``kernel`` (its file: an earlier run compiled it)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except AttributeError:  # no numba cache here (NUMBA_DISABLE_JIT), or another numba's layout
        return True


def start(kernels: list) -> None:
    """Compile ``kernels``, each (kernel, arguments of the types it will be called with), in a
    forked process, those numba's cache lacks."""
    if _running or not forkable():
        return
    todo = [(k, args) for k, args in kernels if not _cached(k)]
    if todo:
        proc = mp.get_context("fork").Process(target=_compile, args=(todo,), daemon=True, name="swarm-compile")
        proc.start()
        _running.append(proc)


def _compile(todo: list) -> None:
    die_with_parent()
    try:
        for kernel, args in todo:
            compile_for(kernel, *args)
    finally:
        os._exit(0)  # no atexit handlers or finalizers of the parent's objects in the fork


def wait() -> None:
    """Wait for the compiling process, if one runs (its kernels are then in numba's cache)."""
    while _running:
        _running.pop().join()


def cancel() -> None:
    """Stop the compiling process, if one still runs (a run refused before its loop): nothing is
    left compiling, and numba's cache holds no half-written entry (it renames each into place)."""
    while _running:
        proc = _running.pop()
        if proc.is_alive():
            proc.terminate()
        proc.join()
