"""Monte Carlo sweeps: a grid of scenario overrides times seeds, flown on Dask distributed.

    result = swarm.sweep("paper", vary={"disturbance.wind.speed": [0, 2, 4], "noise": [0, 0.02]},
                         seeds=20, out="runs/wind-noise")
    result.cells[0]["success_rate"], result.cells[0]["wilson_95"]

Each run is one task: the scenario's tables with the cell's overrides, validated on the client
before anything runs (a bad key or value raises :class:`swarm.ScenarioError`), flown with
:func:`swarm.fly` on a worker. The runs go to a ``LocalCluster`` of worker processes (one thread
each) or to an existing scheduler (``scheduler="tcp://host:8786"``: the workers need this package
and the scenario's drone file at the same path). As each run finishes, the client writes its row
atomically to ``OUT/runs/KEY.json``, KEY a hash of the scenario, the cell's overrides and the seed:
a sweep interrupted and started again with the same ``out`` skips the runs that have a row, and
none is duplicated. A run that raises, or runs past ``timeout`` seconds, is an error row (its
``error`` text; delete its file to fly it again); a worker that dies is replaced and its run
retried (Dask's ``retries``). At the end: ``results.csv`` (one row per run: the varied values, the
seed, every scalar metric, the run's wall time, the error), ``summary.json`` (per grid cell: runs,
successes, success rate with its 95 % Wilson interval, worst wall clearance, worst tracking
error) and ``success.png`` (a heat map over the first two varied keys, or a curve over one).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from . import scenario as _scenario
from .errors import UsageError
from .io import atomic_path, write_json

__all__ = ["sweep", "SweepResult", "wilson_interval", "parse_vary", "grid_cells", "summarize", "sweep_figure"]

TIMEOUT = 600.0       # s, default wall-time limit of one run
RETRIES = 2           # a run whose worker died is tried this many more times
_TIMING = ("wall_time_s", "real_time_factor", "run_wall_s")  # differ between identical runs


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


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate ``successes / n``."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def parse_vary(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` from the command line; each value is read as TOML like ``--set`` values
    (commas inside brackets or quotes belong to the value: ``velocity=[0,4,0],[0,8,0]``)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise UsageError(f"--vary {text!r}: expected KEY=V1,V2,..., e.g. --vary disturbance.wind.speed=0,2,4")
    values = [_scenario.parse_override(f"{key}={part}")[1] for part in _split_top(raw)]
    if any(isinstance(v, str) and v == "" for v in values):
        raise UsageError(f"--vary {text!r}: an empty value")
    return key, values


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


def grid_cells(vary: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]]) -> tuple[tuple[str, ...], list[dict]]:
    """The varied keys and the cartesian product of their values, the last key varying fastest."""
    items = list(vary.items()) if isinstance(vary, Mapping) else [(k, list(v)) for k, v in vary]
    keys = tuple(k for k, _ in items)
    if len(set(keys)) != len(keys):
        raise UsageError(f"a key is varied twice: {', '.join(keys)}")
    for k, vals in items:
        if not isinstance(vals, (list, tuple)) or not vals:
            raise UsageError(f"--vary {k}: give at least one value")
    return keys, [dict(zip(keys, combo)) for combo in itertools.product(*(list(v) for _, v in items))]


def _run_key(path: str, base: Mapping, cell: Mapping, seed: int) -> str:
    blob = json.dumps({"scenario": path, "set": sorted(base.items()), "cell": sorted(cell.items()), "seed": seed},
                      sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _tables(sc, cell: Mapping) -> dict:
    tables = copy.deepcopy(sc.source)
    for k, v in cell.items():
        _scenario.apply_override(tables, k, v, str(sc.path))
    return tables


def _validate(sc, cells: list[dict]) -> None:
    """Every cell's overrides pass the scenario's validation and the pre-flight checks, before any run."""
    from .api import check_flight  # loads MuJoCo for the drone model
    for cell in cells:
        one = _scenario.from_tables(_tables(sc, cell), sc.path)
        if one.design is None:
            check_flight(one)


def flatten(metrics: Mapping, prefix: str = "") -> dict:
    """The scalar metrics (numbers, booleans, strings, None), nested dicts as dotted names; lists dropped."""
    out = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v
    return out


def fly_row(tables: dict, path: str, seed: int, timeout: float | None) -> dict:
    """One run on a worker: the scenario from ``tables``, flown with ``seed``; its flattened metrics,
    or ``error`` (the exception's type and first line). Never raises for a failing run."""
    t0 = time.perf_counter()
    try:
        from .api import fly
        sc = _scenario.from_tables(tables, Path(path))
        row = flatten(fly(sc, seed=seed, timeout=timeout).metrics)
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 - every failure of a run becomes its row
        text = " ".join(str(exc).split())
        row = {"error": f"{type(exc).__name__}: {text}" if text else type(exc).__name__}
    row["run_wall_s"] = time.perf_counter() - t0
    return row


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
            sys.stderr.write(f"{self.label}: {self.done}/{self.total} runs ({100 * frac:.0f} %), "
                             f"{el:.0f} s, eta {_clock(eta)}\n")
        sys.stderr.flush()


def _clock(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def sweep(scenario: str | os.PathLike, vary: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]],
          seeds: int | Sequence[int] = 1, out: str | os.PathLike = "runs/sweep", workers: int | None = None,
          scheduler: str | None = None, overrides: Mapping[str, object] | None = None,
          timeout: float | None = TIMEOUT, progress: bool = True, figure: bool = True) -> SweepResult:
    """Fly the grid of ``vary`` (key -> values; the cartesian product) times ``seeds`` on Dask.

    Args:
        scenario: a built-in name or a path to a .toml file.
        vary: scenario keys, written as the validation messages write them, to their values.
        seeds: a count N (seeds 0..N-1) or the seeds themselves.
        out: the folder: ``runs/*.json`` (one per run), ``results.csv``, ``summary.json``, ``success.png``.
        workers: worker processes of the LocalCluster (default: the machine's cores); ignored with
            ``scheduler``.
        scheduler: the address of a running Dask scheduler to use instead of a LocalCluster.
        overrides: applied to every run (like ``--set``), before the cell's.
        timeout: s of wall time one run may take before it becomes an error row (None: no limit).
        progress: the progress line on stderr.
        figure: draw ``success.png``.
    """
    from .io import output_dir
    base = dict(overrides or {})
    sc = _scenario.load(scenario, base)
    keys, cells = grid_cells(vary)
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list or any(s < 0 for s in seed_list) or len(set(seed_list)) != len(seed_list):
        raise UsageError(f"seeds {seeds!r}: give a count > 0 or distinct seeds >= 0")
    _validate(sc, cells)
    folder = output_dir(out)
    (folder / "runs").mkdir(exist_ok=True)
    runs = [(ci, cell, seed, _run_key(str(sc.path), base, cell, seed)) for ci, cell in enumerate(cells)
            for seed in seed_list]
    done = {key for *_, key in runs if (folder / "runs" / f"{key}.json").is_file()}
    todo = [r for r in runs if r[3] not in done]
    bar = _Progress(len(runs), len(done), f"sweep {sc.name}", progress)
    if todo:
        _fly_all(sc, todo, folder, workers, scheduler, timeout, bar)
    rows = [_row(folder, keys, cell, seed, key) for _, cell, seed, key in runs]
    csv_path = _write_csv(folder / "results.csv", keys, rows)
    cells_out = summarize(keys, cells, rows)
    summary = folder / "summary.json"
    write_json(summary, {"scenario": sc.name, "path": str(sc.path), "keys": list(keys), "seeds": seed_list,
                         "overrides": base, "runs": len(rows), "cells": cells_out})
    fig = sweep_figure(keys, cells_out, folder / "success.png", title=f"{sc.name}: success rate") if figure else None
    return SweepResult(out=folder, keys=keys, rows=rows, cells=cells_out, csv=csv_path, summary=summary, figure=fig,
                       ran=len(todo), skipped=len(done))


def _fly_all(sc, todo: list, folder: Path, workers: int | None, scheduler: str | None, timeout: float | None,
             bar: _Progress) -> None:
    """Submit the runs and write each row as it arrives; a run that dies with its workers
    ``RETRIES + 1`` times, or that never answers, becomes an error row."""
    import logging
    from distributed import Client, LocalCluster, as_completed
    if scheduler:
        cluster, client = None, Client(scheduler, timeout="10s")
    else:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, processes=True, threads_per_worker=1,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        futures = {}
        for _, cell, seed, key in todo:
            fut = client.submit(fly_row, _tables(sc, cell), str(sc.path), seed, timeout, key=f"swarm-run-{key}",
                                retries=RETRIES, pure=False)
            futures[fut] = key
        for fut in as_completed(futures):
            key = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run killed its workers
                row = {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())}", "run_wall_s": None}
            write_json(folder / "runs" / f"{key}.json", row)
            bar.tick()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _row(folder: Path, keys, cell: Mapping, seed: int, key: str) -> dict:
    row = json.loads((folder / "runs" / f"{key}.json").read_text())
    return {**{k: cell[k] for k in keys}, "seed": seed, "key": key, **row}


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


def summarize(keys, cells: list[dict], rows: list[dict]) -> list[dict]:
    """Per grid cell: runs, errors, successes, the success rate and its 95 % Wilson interval (error
    rows count as failures), the worst wall clearance and the worst tracking error over its runs."""
    out = []
    for cell in cells:
        mine = [r for r in rows if all(r[k] == cell[k] for k in keys)]
        ok = sum(1 for r in mine if r.get("success") is True)
        clear = [r["min_wall_clearance_m"] for r in mine if isinstance(r.get("min_wall_clearance_m"), (int, float))]
        err = [r["max_tracking_error_m"] for r in mine if isinstance(r.get("max_tracking_error_m"), (int, float))]
        lo, hi = wilson_interval(ok, len(mine))
        out.append({"values": {k: cell[k] for k in keys}, "runs": len(mine),
                    "errors": sum(1 for r in mine if r.get("error")), "successes": ok,
                    "success_rate": ok / len(mine) if mine else None, "wilson_95": [lo, hi],
                    "worst_clearance_m": min(clear) if clear else None,
                    "worst_tracking_error_m": max(err) if err else None})
    return out


def sweep_figure(keys, cells: list[dict], path: str | os.PathLike, title: str = "success rate") -> Path:
    """Success rate over the grid, written to ``path`` (PNG): a curve with the 95 % Wilson interval
    over one varied key, a heat map (the rate in each cell, annotated) over the first two; further
    keys are pooled. Non-numeric values are placed in their order."""
    import matplotlib  # here, not at the top: importing it costs about 0.5 s
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def axis(k):
        vals = list(dict.fromkeys(c["values"][k] for c in cells))
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
        return vals, numeric

    def pooled(match):
        mine = [c for c in cells if all(c["values"][k] == v for k, v in match.items())]
        runs, ok = sum(c["runs"] for c in mine), sum(c["successes"] for c in mine)
        return ok, runs

    if len(keys) == 1:
        vals, numeric = axis(keys[0])
        x = vals if numeric else list(range(len(vals)))
        rate, lo, hi = [], [], []
        for v in vals:
            ok, runs = pooled({keys[0]: v})
            r = ok / runs if runs else float("nan")
            a, b = wilson_interval(ok, runs)
            rate.append(r), lo.append(r - a), hi.append(b - r)
        fig, ax = plt.subplots(figsize=(6, 3.8))
        ax.errorbar(x, rate, yerr=[lo, hi], marker="o", capsize=4, color="tab:blue")
        ax.set_xlabel(keys[0])
        if not numeric:
            ax.set_xticks(x, [str(v) for v in vals])
        ax.set_ylabel("success rate (95 % Wilson)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    else:
        (xv, _), (yv, _) = axis(keys[0]), axis(keys[1])
        grid = [[pooled({keys[0]: a, keys[1]: b}) for a in xv] for b in yv]
        import numpy as np
        rate = np.array([[ok / n if n else np.nan for ok, n in row] for row in grid])
        fig, ax = plt.subplots(figsize=(1.1 * len(xv) + 2.5, 0.7 * len(yv) + 2.0))
        im = ax.imshow(rate, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        for i, row in enumerate(grid):
            for j, (ok, n) in enumerate(row):
                ax.text(j, i, f"{ok}/{n}", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(xv)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xv])
        ax.set_yticks(range(len(yv)), [f"{v:g}" if isinstance(v, float) else str(v) for v in yv])
        ax.set_xlabel(keys[0])
        ax.set_ylabel(keys[1])
        fig.colorbar(im, ax=ax, label="success rate")
    ax.set_title(title + (f" (pooled over {', '.join(keys[2:])})" if len(keys) > 2 else ""), fontsize=10)
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return out
