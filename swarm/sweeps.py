"""Monte Carlo sweeps: a grid of scenario overrides times seeds, flown on Dask distributed.

    result = swarm.sweep("paper", vary={"disturbance.wind.speed": [0, 2, 4], "noise": [0, 0.02]},
                         seeds=20, out="runs/wind-noise")
    result.cells[0]["success_rate"], result.cells[0]["wilson_95"]

A grid is a set of distinct cells: a value given twice for one key (``0`` and ``0.0`` alike) is
refused, and so is ``seed`` as a varied key (the seeds are ``seeds``). Each run is one task: the
scenario's tables with the cell's overrides, validated on the client before anything runs (a bad
key or value raises :class:`swarm.ScenarioError`; a ``design = "auto"`` cell is designed there,
and its runs fly the designed maneuver), flown on a worker that keeps what the runs share
(:mod:`swarm.sweep_worker`). The runs go to a ``LocalCluster`` of worker processes (one thread
each) or to an existing scheduler (``scheduler="tcp://host:8786"``: the workers need this package
and the scenario's drone file at the same path). As each run finishes, the client writes its row
atomically to ``OUT/runs/KEY.json``, KEY a hash of the scenario, the cell's overrides (in their
canonical form, :func:`swarm.sweep_cells.canonical`) and the seed:
a sweep interrupted and started again with the same ``out`` skips the runs that have a row, and
none is duplicated; a row file that cannot be read back as this run's row (empty, cut short,
another shape, another run's) is flown again. A run that raises, or runs past ``timeout`` seconds, is an error row (its
``error`` text; delete its file to fly it again); a worker that dies is replaced and its run
retried (Dask's ``retries``). At the end: ``results.csv`` (one row per run: the varied values, the
seed, every scalar metric, the run's wall time, the error, MuJoCo's warnings), ``summary.json`` (per grid cell: runs,
successes, success rate with its 95 % Wilson interval, worst wall clearance, worst tracking
error) and ``success.png`` (a heat map over the first two varied keys, or a curve over one).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import os
import socket
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rules
from . import scenario as _scenario
from .errors import UsageError
from .io import atomic_path, output_dir, write_json
from .scenario.overrides import plain
from .sweep_cells import _number, canonical, wilson_interval
from .sweep_worker import flatten, fly_row

__all__ = [
    "sweep",
    "SweepResult",
    "wilson_interval",
    "parse_vary",
    "grid_cells",
    "summarize",
    "sweep_figure",
    "flatten",
    "fly_row",
    "canonical",
]

TIMEOUT = 600.0  # s, default wall-time limit of one run
RETRIES = 2  # a run whose worker died is tried this many more times
_TIMING = ("wall_time_s", "real_time_factor", "run_wall_s")  # differ between identical runs
_OUTPUTS = ("results.csv", "summary.json", "success.png")


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: ``rows`` (one dict per run, the CSV's rows), ``cells`` (summary.json's
    records), the files written, and how many runs were flown now or found already done."""

    out: Path
    keys: tuple[str, ...]
    rows: list
    cells: list
    csv: Path
    summary: Path
    figure: Path | None
    ran: int
    skipped: int

    @property
    def errors(self) -> list:
        return [r for r in self.rows if r.get("error")]


def parse_vary(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` from the command line; each value is read as TOML like ``--set`` values
    (commas inside brackets or quotes belong to the value: ``velocity=[0,4,0],[0,8,0]``)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise UsageError(f"--vary {text!r}: expected KEY=V1,V2,..., e.g. --vary disturbance.wind.speed=0,2,4")
    parts = _split_top(raw)
    if any(p == "" for p in parts):
        raise UsageError(f"--vary {text!r}: an empty value")
    return key, [_scenario.parse_override(f"{key}={part}")[1] for part in parts]


def _split_top(raw: str) -> list[str]:
    parts, depth, quote, cur = [], 0, None, ""
    for ch in raw:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
            continue
        cur += ch
    parts.append(cur.strip())
    return parts


def _values(key: str, vals: object) -> list:
    """The values of one varied key as plain TOML values, each once."""
    if isinstance(vals, np.ndarray):
        vals = vals.tolist() if vals.ndim else None
    if isinstance(vals, (str, bytes, Mapping)) or not isinstance(vals, (list, tuple, range)):
        raise TypeError(
            f"vary[{key!r}]: must be a list of values, e.g. [0.0, 0.01], got {type(vals).__name__} {repr(vals)[:40]}"
        )
    out = [plain(v) for v in vals]
    if not out:
        raise UsageError(f"vary {key}: give at least one value")
    seen: dict = {}
    for v in out:
        c = canonical(v)
        if c in seen:
            same = f"{seen[c]!r} and {v!r}" if repr(seen[c]) != repr(v) else f"{v!r}"
            raise UsageError(
                f"vary {key}: the value {v!r} is given twice ({same}); a grid is a set of distinct "
                "cells: give each value once"
            )
        seen[c] = v
    return out


def grid_cells(
    vary: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]] | None,
) -> tuple[tuple[str, ...], list[dict]]:
    """The varied keys and the cartesian product of their values, the last key varying fastest.

    ``vary`` maps scenario keys to lists of values (or is a list of (key, values) pairs); numpy
    arrays count as lists; None is no key: one cell, the scenario as written. Refused: an empty
    mapping (a grid meant and forgotten), a key given twice, ``seed`` (the seeds are the sweep's
    ``seeds``), a key with no value or a value given twice."""
    if vary is None:
        return (), [{}]
    if isinstance(vary, Mapping):
        items = list(vary.items())
    elif isinstance(vary, (list, tuple)) and all(isinstance(p, (list, tuple)) and len(p) == 2 for p in vary):
        items = [(k, v) for k, v in vary]
    else:
        raise TypeError(
            "vary: must be a mapping of scenario keys to lists of values, e.g. "
            f'{{"noise": [0.0, 0.01]}}, got {type(vary).__name__} {repr(vary)[:40]}'
        )
    if not items:
        raise UsageError('vary: give at least one scenario key and its values, e.g. {"noise": [0.0, 0.01]}')
    for k, _ in items:
        if not isinstance(k, str):
            raise TypeError(f'vary: keys must be scenario keys as text, e.g. "noise", got {type(k).__name__} {k!r}')
        if k.strip() == "seed":
            raise UsageError(
                "vary seed: the seeds are not a grid key; give them as the sweep's seeds "
                "(--seeds N, or seeds=[...] in swarm.sweep)"
            )
    keys = tuple(k for k, _ in items)
    if len(set(keys)) != len(keys):
        raise UsageError(f"a key is varied twice: {', '.join(keys)}")
    values = [_values(k, v) for k, v in items]
    return keys, [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def _run_key(path: str, base: Mapping, cell: Mapping, seed: int) -> str:
    blob = json.dumps(
        {
            "scenario": path,
            "set": sorted((k, canonical(v)) for k, v in base.items()),
            "cell": sorted((k, canonical(v)) for k, v in cell.items()),
            "seed": seed,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _tables(sc, cell: Mapping) -> dict:
    tables = copy.deepcopy(sc.source)
    for k, v in cell.items():
        _scenario.apply_override(tables, k, v, str(sc.path))
    return tables


def _validate(sc, cells: list[dict]) -> list[dict]:
    """Every cell's overrides pass the scenario's validation and the pre-flight checks, before any
    run; a ``design = "auto"`` cell is designed. The tables each cell's runs fly."""
    from .api import check_flight, design  # loads MuJoCo for the drone model

    out = []
    for cell in cells:
        one = _scenario.from_tables(_tables(sc, cell), sc.path)
        if one.design is not None:
            try:
                one = design(one)
            except _scenario.ScenarioError as exc:
                where = ", ".join(f"{k} = {v!r}" for k, v in cell.items())
                raise _scenario.ScenarioError(f"{exc} (the cell {where})") from None
        else:
            check_flight(one)
        out.append(one.source)
    return out


def _is_row(row: object) -> bool:
    """A run's row as :func:`fly_row` writes it: ``error`` text and ``run_wall_s``; a run without
    an error also has its ``success``."""
    return (
        isinstance(row, dict)
        and isinstance(row.get("error"), str)
        and "run_wall_s" in row
        and (row["error"] != "" or isinstance(row.get("success"), bool))
    )


def _read_row(path: Path, key: str) -> dict | None:
    """The row of run ``key`` in ``path``, or None when there is none to trust (missing, empty, cut
    short, not a row, another run's row)."""
    try:
        row = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    return row if _is_row(row) and row.get("key", key) == key else None


def _check_out(out: object) -> Path:
    """The sweep's folder, refused before anything flies when it, ``runs`` or an output file is in the way."""
    folder = output_dir(rules.path_arg(out, "out"), create=False)
    near = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if near is not None and not os.access(near, os.W_OK | os.X_OK):
        raise UsageError(f"{folder}: {near} cannot be written to; give another --out")
    runs = folder / "runs"
    if runs.exists() and not runs.is_dir():
        raise UsageError(f"{runs}: is a file, where the sweep keeps its runs; give another --out or move it")
    for name in _OUTPUTS:
        if (folder / name).is_dir():
            raise UsageError(
                f"{folder / name}: is a folder, where the sweep writes its {name}; give another --out or move it"
            )
    return folder


class _Progress:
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


def sweep(
    scenario: str | os.PathLike,
    vary: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]] | None = None,
    seeds: int | Sequence[int] = 1,
    out: str | os.PathLike = "runs/sweep",
    workers: int | None = None,
    scheduler: str | None = None,
    overrides: Mapping[str, object] | None = None,
    timeout: float | None = TIMEOUT,
    progress: bool = True,
    figure: bool = True,
) -> SweepResult:
    """Fly the grid of ``vary`` (key -> values; the cartesian product) times ``seeds`` on Dask.

    Args:
        scenario: a built-in name or a path to a .toml file.
        vary: scenario keys, written as the validation messages write them, to their values
            (lists, tuples or numpy arrays; each value once; not ``seed``); None: the scenario as
            written, over its seeds.
        seeds: a count N (seeds 0..N-1, N <= ``rules.MAX_SEEDS``) or the distinct seeds themselves.
        out: the folder: ``runs/*.json`` (one per run), ``results.csv``, ``summary.json``, ``success.png``.
        workers: worker processes of the LocalCluster, 1 to 256 (default: the machine's cores);
            not with ``scheduler``.
        scheduler: the address of a running Dask scheduler (``tcp://HOST:PORT``) to use instead of
            a LocalCluster; refused when nothing answers there.
        overrides: applied to every run (like ``--set``), before the cell's.
        timeout: s of wall time one run may take before it becomes an error row (None: no limit).
        progress: the progress line on stderr.
        figure: draw ``success.png``.

    Every argument is checked, every cell validated (and designed), the folder and the scheduler
    checked before any run flies; nothing is written before that.
    """
    base = rules.overrides(overrides)
    if "seed" in base:
        raise UsageError("overrides seed: a sweep flies its own seeds; give them as seeds (--seeds), not --set seed")
    keys, cells = grid_cells(vary)
    seed_list = rules.seed_list(seeds)
    if len(cells) * len(seed_list) > rules.MAX_RUNS:
        raise UsageError(
            f"{len(cells)} cells x {len(seed_list)} seeds = {len(cells) * len(seed_list)} runs: "
            f"a sweep flies at most {rules.MAX_RUNS}"
        )
    if scheduler is not None and workers is not None:
        raise UsageError("workers: sets the size of the local cluster; with scheduler the scheduler's workers fly")
    workers = None if workers is None else rules.WORKERS(workers)
    timeout = None if timeout is None else rules.TIMEOUT(timeout)
    progress, figure = rules.flag(progress, "progress"), rules.flag(figure, "figure")
    folder = _check_out(out)
    address = None if scheduler is None else _reachable(scheduler)
    if isinstance(scenario, _scenario.Scenario):
        raise TypeError("scenario: give a built-in name or a .toml path (a loaded Scenario's changes go in overrides=)")
    sc = _scenario.load(rules.path_arg(scenario, "scenario"), base)
    flown = _validate(sc, cells)
    runs = [
        (ci, cell, seed, _run_key(str(sc.path), base, cell, seed))
        for ci, cell in enumerate(cells)
        for seed in seed_list
    ]
    if len({key for *_, key in runs}) != len(runs):
        raise RuntimeError("two runs of the grid have one key: a bug of swarm.sweeps")
    found = {}
    for *_, key in runs:
        path = folder / "runs" / f"{key}.json"
        if path.is_dir():
            raise UsageError(f"{path}: is a folder, where the sweep writes a run; move it")
        row = _read_row(path, key)
        if row is not None:
            found[key] = row
    todo = [r for r in runs if r[3] not in found]
    bar = _Progress(len(runs), len(found), f"sweep {sc.name}", progress)
    flown_now = _fly_all(sc, flown, todo, folder, workers, address, timeout, bar) if todo else {}
    rows = [_row(keys, cell, seed, key, found.get(key) or flown_now[key]) for _, cell, seed, key in runs]
    output_dir(folder)
    csv_path = _write_csv(folder / "results.csv", keys, rows)
    cells_out = summarize(keys, cells, rows)
    summary = folder / "summary.json"
    write_json(
        summary,
        {
            "scenario": sc.name,
            "path": str(sc.path),
            "keys": list(keys),
            "seeds": seed_list,
            "overrides": base,
            "runs": len(rows),
            "cells": cells_out,
        },
    )
    fig = sweep_figure(keys, cells_out, folder / "success.png", title=f"{sc.name}: success rate") if figure else None
    return SweepResult(
        out=folder,
        keys=keys,
        rows=rows,
        cells=cells_out,
        csv=csv_path,
        summary=summary,
        figure=fig,
        ran=len(todo),
        skipped=len(found),
    )


def _reachable(scheduler: object) -> str:
    """``scheduler`` checked (``rules.scheduler_address``) and answering on its port."""
    _, host, port = rules.scheduler_address(scheduler)
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as exc:
        raise UsageError(
            f"--scheduler {scheduler}: nothing answers at {host}:{port} ({exc.strerror or type(exc).__name__})"
        ) from None
    return str(scheduler).strip()


def _fly_all(
    sc,
    flown: list[dict],
    todo: list,
    folder: Path,
    workers: int | None,
    scheduler: str | None,
    timeout: float | None,
    bar: _Progress,
) -> dict:
    """Submit the runs and write each row as it arrives; a run that dies with its workers
    ``RETRIES + 1`` times, or that never answers, becomes an error row. The rows by run key."""
    import logging

    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="10s")
        else:
            cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
    except (OSError, TimeoutError, ValueError) as exc:
        if cluster is not None:
            cluster.close()
        where = f"--scheduler {scheduler}" if scheduler else "the local cluster"
        raise UsageError(f"{where}: cannot start the sweep's workers ({' '.join(str(exc).split())})") from None
    rows: dict = {}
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
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return rows


def _row(keys, cell: Mapping, seed: int, key: str, row: Mapping) -> dict:
    """A run's row: the varied values, its seed and key (these win over a metric of the same name),
    then what the run gave."""
    return {
        **{k: cell[k] for k in keys},
        "seed": seed,
        "key": key,
        **{k: v for k, v in row.items() if k not in keys and k not in ("seed", "key")},
    }


def _write_csv(path: Path, keys, rows: list[dict]) -> Path:
    first = [*keys, "seed", "key", "success", "error"]
    rest = sorted({c for r in rows for c in r} - set(first) - {"run_wall_s"})
    cols = first + rest + ["run_wall_s"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: _cell_text(r.get(c)) for c in cols})
    return path


def _cell_text(v):
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


def _cell_of(keys, values: Mapping) -> tuple:
    return tuple(canonical(values[k]) for k in keys)


def summarize(keys, cells: list[dict], rows: list[dict]) -> list[dict]:
    """Per grid cell: runs, errors, successes, the success rate and its 95 % Wilson interval (error
    rows count as failures), the worst wall clearance and the worst tracking error over its runs.
    Each row counts in exactly one cell (its values' canonical form): the cells' runs add up to
    the rows."""
    by_cell: dict[tuple, list] = {_cell_of(keys, c): [] for c in cells}
    for r in rows:
        by_cell[_cell_of(keys, r)].append(r)
    out = []
    for cell in cells:
        mine = by_cell[_cell_of(keys, cell)]
        ok = sum(1 for r in mine if r.get("success") is True)
        clear = [r["min_wall_clearance_m"] for r in mine if _number(r.get("min_wall_clearance_m"))]
        err = [r["max_tracking_error_m"] for r in mine if _number(r.get("max_tracking_error_m"))]
        lo, hi = wilson_interval(ok, len(mine))
        out.append(
            {
                "values": {k: cell[k] for k in keys},
                "runs": len(mine),
                "errors": sum(1 for r in mine if r.get("error")),
                "successes": ok,
                "success_rate": ok / len(mine) if mine else None,
                "wilson_95": [lo, hi],
                "worst_clearance_m": min(clear) if clear else None,
                "worst_tracking_error_m": max(err) if err else None,
            }
        )
    return out


def sweep_figure(keys, cells: list[dict], path: str | os.PathLike, title: str = "success rate") -> Path:
    """Success rate over the grid as a PNG at ``path`` (:func:`swarm.sweep_plot.sweep_figure`)."""
    from .sweep_plot import sweep_figure as draw  # matplotlib: only when drawing

    return draw(keys, cells, path, title)
