"""A sweep's runs on Dask distributed: the scheduler checked, the cluster started, the runs
submitted and each row written as it arrives, with the progress on stderr.

The runs go to a ``LocalCluster`` of worker processes (one thread each) or to an existing
scheduler. A worker that dies is replaced and its run retried ``RETRIES`` more times; a run that
still fails becomes an error row.

The local workers fork from a server process that has imported what every run imports (numpy,
scipy, numba, MuJoCo and the package: ``PRELOAD``), where the platform has one (``forkserver``):
a worker starts in a tenth of a second instead of importing them again (about 1 s of CPU each).
The server starts with a process's first sweep and serves its later ones: the variables that
libraries read at import (``NUMBA_*``, ``OMP_*``, ``MUJOCO_GL``) are those of that moment, while
``SWARM_CACHE_DIR``, read at each run, is passed to each sweep's workers as it is then.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import time
from contextlib import contextmanager, nullcontext
from pathlib import Path

from . import rules
from .cache import CACHE_ENV
from .errors import UsageError
from .io import write_json
from .sweep_worker import dask_loggers, fly_row

__all__ = ["RETRIES", "PRELOAD", "Progress", "reachable", "fly_all"]

RETRIES = 2  # a run whose worker died is tried this many more times
PRELOAD = ("distributed", "swarm.build", "swarm.world.loop", "swarm.sweep_worker")  # imported once, by the server


class Progress:
    """Runs done of total with the ETA on stderr: a bar on a terminal, else a line every 10 %."""

    def __init__(self, total: int, done: int, label: str, show: bool):
        self.total, self.done, self.label, self.show = total, done, label, show
        self.t0, self.start, self.shown = time.perf_counter(), done, -1

    def tick(self) -> None:
        self.done += 1
        if not self.show or self.total == 0:
            return
        el = time.perf_counter() - self.t0
        now = self.done - self.start
        eta = el / now * (self.total - self.done) if now else 0.0
        frac = self.done / self.total
        if sys.stderr.isatty():
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30s}] {self.done}/{self.total} runs  eta {_clock(eta)}  ")
            if self.done == self.total:
                sys.stderr.write("\n")
        elif int(10 * frac) > self.shown or self.done == self.total:
            self.shown = int(10 * frac)
            sys.stderr.write(
                f"{self.label}: {self.done}/{self.total} runs ({100 * frac:.0f} %), {el:.0f} s, eta {_clock(eta)}\n"
            )
        sys.stderr.flush()


def _clock(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def reachable(scheduler: object) -> str:
    """``scheduler`` checked (``rules.scheduler_address``) and answering on its port."""
    _, host, port = rules.scheduler_address(scheduler)
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as exc:
        raise UsageError(
            f"--scheduler {scheduler}: nothing answers at {host}:{port} ({exc.strerror or type(exc).__name__})"
        ) from None
    return str(scheduler).strip()


@contextmanager
def _forked_workers(local: bool):
    """While in this block, Dask's ``local`` workers fork from a server process that holds
    ``PRELOAD`` (the platform's ``forkserver``); elsewhere (a running scheduler's workers, no
    forkserver) nothing changes."""
    import multiprocessing as mp

    if not local or "forkserver" not in mp.get_all_start_methods():
        yield
        return
    import dask
    from distributed.utils import get_mp_context

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        get_mp_context()  # Dask sets its own preload list once per process; this one replaces it
        mp.get_context("forkserver").set_forkserver_preload(list(PRELOAD))
        _start_server_deaf_to_ctrl_c()
        yield


def _start_server_deaf_to_ctrl_c() -> None:
    """Start the forkserver (if it is not running) with SIGINT blocked, which it inherits, and the
    workers it forks. Python's server ignores SIGINT only once it has imported its preload, so a
    terminal's Ctrl-C in a sweep's first second killed it with a traceback. A Ctrl-C while the
    server spawns reaches this process when the signal is unblocked, a moment later. The
    resource tracker starts first: its own start unblocks SIGINT when done."""
    import signal
    from multiprocessing import forkserver, resource_tracker

    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def _dask_silent():
    """Dask's loggers say nothing inside (and are as they were after): what the client, the
    scheduler and the nannies log while an abandoned sweep closes (keys they could not gather,
    comms closed under them) is noise after the one line that says why it stopped."""
    loggers = dask_loggers()
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _local_cluster(workers: int | None):
    """A new LocalCluster of ``workers`` processes (default: the machine's cores). It starts in a
    thread of its own: a Ctrl-C while it starts (about a second) then waits for it and closes it,
    where an interrupted constructor left its half-started workers to the interpreter's exit
    (and the leaked semaphores' warning on stderr)."""
    from concurrent.futures import ThreadPoolExecutor

    from distributed import LocalCluster

    kwargs = dict(
        n_workers=workers or os.cpu_count() or 1,
        processes=True,
        threads_per_worker=1,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        preload=["swarm.sweep_worker"],  # its dask_setup: a worker leaves Ctrl-C to the client
        env={CACHE_ENV: os.environ.get(CACHE_ENV, "")},  # read at each run: the caller's now ("": unset)
    )
    with ThreadPoolExecutor(1, thread_name_prefix="swarm-cluster") as pool:
        started = pool.submit(LocalCluster, **kwargs)
        try:
            return started.result()
        except KeyboardInterrupt:
            with _dask_silent():
                if started.exception() is None:
                    started.result().close()
            raise


def _connect(workers: int | None, scheduler: str | None):
    """A Dask client of ``scheduler``, or of a new LocalCluster of ``workers`` processes (default:
    the machine's cores); (client, the cluster to close or None). A UsageError if neither starts."""
    from distributed import Client

    cluster = None
    try:
        if scheduler:
            return Client(scheduler, timeout="10s"), None
        cluster = _local_cluster(workers)
        return Client(cluster), cluster
    except (OSError, TimeoutError, ValueError) as exc:
        if cluster is not None:
            cluster.close()
        where = f"--scheduler {scheduler}" if scheduler else "the local cluster"
        raise UsageError(f"{where}: cannot start the sweep's workers ({' '.join(str(exc).split())})") from None
    except KeyboardInterrupt:
        if cluster is not None:
            with _dask_silent():
                cluster.close()
        raise


def fly_all(
    sc,
    flown: list[dict],
    todo: list,
    folder: Path,
    workers: int | None,
    scheduler: str | None,
    timeout: float | None,
    bar: Progress,
) -> dict:
    """Submit the runs and write each row as it arrives; a run that dies with its workers
    ``RETRIES + 1`` times, or that never answers, becomes an error row. The rows by run key."""
    from distributed import as_completed

    with _forked_workers(local=not scheduler):  # to the end: a dead worker's replacement forks too
        client, cluster = _connect(workers, scheduler)
        rows: dict = {}
        abandoned = True  # until every row is in: interrupted, or a row that could not be written
        try:
            (folder / "runs").mkdir(parents=True, exist_ok=True)
            futures = {}
            for ci, _, seed, key in todo:
                fut = client.submit(
                    fly_row, flown[ci], str(sc.path), seed, timeout, key=f"swarm-run-{key}", retries=RETRIES, pure=False
                )
                futures[fut] = key
            for fut in as_completed(futures):
                key = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run killed its workers
                    row = {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())}", "run_wall_s": None}
                write_json(folder / "runs" / f"{key}.json", {**row, "key": key})
                rows[key] = row
                bar.tick()
            abandoned = False
        finally:
            with _dask_silent() if abandoned else nullcontext():
                client.close()
                if cluster is not None:
                    cluster.close()
        return rows
