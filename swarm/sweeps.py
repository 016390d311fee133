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

This module holds the grid and the API; the folder, the rows and the result files are
:mod:`swarm.sweep_files`, the Dask cluster and the progress line :mod:`swarm.sweep_cluster`.
"""

from __future__ import annotations

import copy
import itertools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rules
from . import scenario as _scenario
from .errors import UsageError
from .io import output_dir
from .scenario.overrides import plain
from .sweep_cells import _number, canonical, wilson_interval
from .sweep_cluster import Progress, reachable
from .sweep_cluster import fly_all as _fly_all  # looked up here at each sweep: a test may fly without Dask
from .sweep_files import check_out, found_rows, row, write_csv, write_summary
from .sweep_files import run_key as _run_key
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
    base, keys, cells, seed_list = _grid(vary, seeds, overrides)
    if scheduler is not None and workers is not None:
        raise UsageError("workers: sets the size of the local cluster; with scheduler the scheduler's workers fly")
    workers = None if workers is None else rules.WORKERS(workers)
    timeout = None if timeout is None else rules.TIMEOUT(timeout)
    progress, figure = rules.flag(progress, "progress"), rules.flag(figure, "figure")
    folder = check_out(out)
    address = None if scheduler is None else reachable(scheduler)
    if isinstance(scenario, _scenario.Scenario):
        raise TypeError("scenario: give a built-in name or a .toml path (a loaded Scenario's changes go in overrides=)")
    sc = _scenario.load(rules.path_arg(scenario, "scenario"), base)
    flown = _validate(sc, cells)
    runs = _runs(str(sc.path), base, cells, seed_list)
    found = found_rows(folder, [key for *_, key in runs])
    todo = [r for r in runs if r[3] not in found]
    bar = Progress(len(runs), len(found), f"sweep {sc.name}", progress)
    flown_now = _fly_all(sc, flown, todo, folder, workers, address, timeout, bar) if todo else {}
    rows = [row(keys, cell, seed, key, found.get(key) or flown_now[key]) for _, cell, seed, key in runs]
    output_dir(folder)
    csv_path = write_csv(folder / "results.csv", keys, rows)
    cells_out = summarize(keys, cells, rows)
    summary = write_summary(folder / "summary.json", sc, keys, seed_list, base, len(rows), cells_out)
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


def _grid(
    vary: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]] | None,
    seeds: int | Sequence[int],
    overrides: Mapping[str, object] | None,
) -> tuple[dict, tuple[str, ...], list[dict], list[int]]:
    """The overrides (checked; never ``seed``), the varied keys, the grid's cells and the seeds,
    refused when the grid times the seeds is more than ``rules.MAX_RUNS`` runs."""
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
    return base, keys, cells, seed_list


def _runs(path: str, base: Mapping, cells: list[dict], seed_list: list[int]) -> list[tuple[int, dict, int, str]]:
    """Every run of the grid, cell by cell and seed by seed: (cell index, cell, seed, run key)."""
    runs = [(ci, cell, seed, _run_key(path, base, cell, seed)) for ci, cell in enumerate(cells) for seed in seed_list]
    if len({key for *_, key in runs}) != len(runs):
        raise RuntimeError("two runs of the grid have one key: a bug of swarm.sweeps")
    return runs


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
