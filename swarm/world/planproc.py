"""The planner on the other core: the planner's steps in a second process, beside the physics.

The planner is a trajectory generator: the drones never feed back into it, so its run can be
computed beside the physics. :class:`ProcessFeed` forks a process that owns the planner (fork
copies it as built) and steps it through the same :class:`swarm.world.feed.PlanFeed`, writing
each chunk of its steps (``PLAN_AHEAD``, stacked) into one of two slots in shared memory; the
loop copies each chunk out whole and reads its intervals in order (a slot and a semaphore per
interval cost ``paper`` a quarter of its loop). The numbers are the same as in one process: the
same planner calls in the same order, the same products, with the loop's one BLAS thread (the
fork inherits the limit). The planner is a quarter to a third of the loop: ``paper`` flies at
88x real time instead of 36x, 1,000 drones at 1.9x instead of 1.4x.

:func:`use_process` says when: on Linux with a second core to spare (the last minute's load
average below the cores less a quarter: where other work fills the cores, parallel tests or other
jobs, a second process only competes with it, for 6 % more CPU in ``paper`` and 30 % in
``swarm70``), from a process that runs one thread (another thread could hold a lock at the fork: a
live view's server, a notebook's kernel) and is not itself a worker (a sweep's workers already fill
the cores), and without communication faults (their statistics live in the planner, which the loop
then never steps); elsewhere the planner stays in the loop's process. The planner's process ends
with the loop's, however that ends.
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import traceback
import weakref

import numpy as np

from .feed import Chunk, Interval, PlanFeed

__all__ = ["ProcessFeed", "use_process", "forkable", "die_with_parent"]

SLOTS = 2  # chunks of planner steps the planner may run ahead of the physics (1,000 agents: 35 MB each)
_WAIT = 1.0  # s between checks that the planner's process is still alive
_MESSAGE = 65536  # bytes for the planner process's exception (pickled)
_OK, _FAILED = 1.0, 2.0  # a slot's status once written: a chunk, or the planner's exception


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def forkable() -> bool:
    """Whether this process may fork a helper onto a second core: Linux with a second core, one
    thread, and not itself a worker (module docstring)."""
    me = mp.current_process()
    return (
        threading.active_count() == 1  # no other thread that could hold a lock at the fork
        and sys.platform.startswith("linux")  # macOS forks, but its Accelerate BLAS may crash in the child
        and _cores() >= 2
        and not me.daemon
        and mp.parent_process() is None
    )


def _core_to_spare() -> bool:
    """Whether the last minute's load average leaves this machine a core to spare."""
    try:
        return os.getloadavg()[0] < _cores() - 0.25
    except OSError:  # no load average here
        return True


def use_process(feed: PlanFeed) -> bool:
    """Whether the planner behind ``feed`` should step in a second process (module docstring)."""
    return feed.planner.comm is None and forkable() and _core_to_spare()


class ProcessFeed:
    """The intervals of ``feed`` (a :class:`PlanFeed` that has not stepped yet), computed in a
    forked process a chunk (``feed.ahead`` steps) at a time; the ``feed.count`` of the run, then
    :meth:`close`. A planner that fails there raises its exception here, as the planner in this
    process would, at the same chunk."""

    def __init__(self, feed: PlanFeed):
        self.initial = iv = feed.initial
        k = feed.ahead
        shapes = [iv.refs.shape, iv.x.shape, iv.u.shape, iv.after[1].shape, iv.after[2].shape, iv.after[3].shape]
        self._shapes = [(k,)] * 2 + [(k, *s) for s in shapes]  # t, after's t, refs, x, u, after's x, u, sigma
        sizes = [int(np.prod(s)) for s in self._shapes]
        self._offsets = np.cumsum([2, *sizes])  # slot: [status, steps | t | after's t | refs | ...]
        self._slot = int(self._offsets[-1])
        self._message_at = 8 * self._slot * SLOTS  # byte where a failed planner's exception goes
        self._buf = mmap.mmap(-1, self._message_at + _MESSAGE)  # anonymous, shared with the fork
        self._ring = np.frombuffer(self._buf, dtype=float, count=self._slot * SLOTS).reshape(SLOTS, self._slot)
        ctx = mp.get_context("fork")
        self._free, self._full = ctx.Semaphore(SLOTS), ctx.Semaphore(0)
        self._count, self._read, self._chunks = feed.count, 0, 0
        self._pending: list[Interval] = []
        self._parent = os.getpid()
        self._proc = ctx.Process(target=self._produce, args=(feed,), daemon=True, name="swarm-planner")
        self._proc.start()
        self._stop = weakref.finalize(self, _stop, self._proc)  # also when a loop drops this feed unclosed

    def _views(self, row: np.ndarray, steps: int) -> list[np.ndarray]:
        o = self._offsets
        return [row[o[j] : o[j + 1]].reshape(s)[:steps] for j, s in enumerate(self._shapes)]

    def _produce(self, feed: PlanFeed) -> None:
        """The forked process: step the planner, each chunk into the next free slot (its status
        set once written); a failure leaves its exception and wakes the loop. It ends with the
        loop's process, however that ends (killed too: the kernel's parent-death signal, and the
        parent's pid checked while it waits for a slot)."""
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's: it closes this process
        die_with_parent()
        if os.getppid() != self._parent:  # the parent died before the signal was asked for
            os._exit(1)
        done, j, holding = 0, 0, False  # holding: this chunk's slot is acquired
        try:
            while done < self._count:
                ch = feed.chunk()
                self._wait_free()
                holding = True
                row = self._ring[j % SLOTS]
                steps = len(ch.t)
                arrays = (ch.t, ch.after_t, ch.refs, ch.x, ch.u, ch.after_x, ch.after_u, ch.after_sigma)
                for view, value in zip(self._views(row, steps), arrays):
                    view[...] = value
                row[0], row[1] = _OK, steps
                self._full.release()
                done, j, holding = done + steps, j + 1, False
        except BaseException as exc:  # to the loop, which raises it as it is (a RuntimeWarning made an
            # error by the CLI stays one: its one line, exit 2)
            blob = _pickled(exc, traceback.format_exc())
            at = self._message_at
            self._buf[at : at + 8] = len(blob).to_bytes(8, "little")
            self._buf[at + 8 : at + 8 + len(blob)] = blob
            if not holding:  # the failed chunk's slot, once the loop has read what it held: the loop
                self._wait_free()  # flies every chunk before the failure, as in one process
            self._ring[j % SLOTS, 0] = _FAILED
            self._full.release()
            os._exit(1)
        os._exit(0)  # no atexit handlers or finalizers of the parent's objects in the fork

    def _wait_free(self) -> None:
        """(The planner's process) wait for a free slot; leave if the loop's process has died."""
        while not self._free.acquire(timeout=_WAIT):
            if os.getppid() != self._parent:
                os._exit(1)

    def next(self) -> Interval:
        """The next planner step's interval (copies: the slot is free for the planner again)."""
        if self._read >= self._count:
            raise RuntimeError(f"the planner's process computed the run's {self._count} steps; asked for another")
        if not self._pending:
            self._pending = self._take().intervals()[::-1]
        self._read += 1
        return self._pending.pop()

    def _take(self) -> Chunk:
        """The next chunk, copied out of its slot, which is then free."""
        while not self._full.acquire(timeout=_WAIT):
            if not self._proc.is_alive():
                if self._full.acquire(timeout=0):
                    break
                raise RuntimeError(
                    f"the planner's process exited before the run's end (exit code {self._proc.exitcode}; "
                    "-9: killed, often for memory)"
                )
        slot = self._ring[self._chunks % SLOTS]
        if slot[0] != _OK:  # the planner failed before writing this chunk: its exception
            at = self._message_at
            size = int.from_bytes(self._buf[at : at + 8], "little")
            exc, trace = pickle.loads(self._buf[at + 8 : at + 8 + size])
            exc.add_note(f"in the planner's process:\n{trace}")
            raise exc
        row = slot[: self._slot].copy()
        slot[0] = 0.0
        self._chunks += 1
        self._free.release()
        t, after_t, refs, x, u, after_x, after_u, sigma = self._views(row, int(row[1]))
        return Chunk(t, refs, x, u, after_t, after_x, after_u, sigma)

    def close(self) -> None:
        """Stop the planner's process (finished or not); the ring is freed with this feed."""
        self._stop()


def _stop(proc) -> None:
    if proc.is_alive():
        proc.terminate()
    proc.join()


def die_with_parent() -> None:
    """Ask Linux to send this process SIGKILL when its parent dies (prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl: the pid check while waiting still ends it
        pass


def _pickled(exc: BaseException, trace: str) -> bytes:
    """``(exc, trace)`` pickled so that it loads back: else a RuntimeError with its type and text;
    at most ``_MESSAGE`` bytes."""
    for candidate in (exc, RuntimeError(f"planner: {type(exc).__name__}: {str(exc)[:2000]}")):
        try:
            blob = pickle.dumps((candidate, trace[-20000:]))
            pickle.loads(blob)
        except Exception:
            continue
        if len(blob) <= _MESSAGE - 8:
            return blob
    return pickle.dumps((RuntimeError(f"planner: {type(exc).__name__}"), ""))
