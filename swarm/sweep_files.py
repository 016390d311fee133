"""A sweep's folder: the checks before anything flies, the run rows kept for a resume, and the
results written at the end (``results.csv``, ``summary.json``).

Each run's row lives in ``OUT/runs/KEY.json``, KEY a hash of the scenario, the overrides, the
cell and the seed (:func:`run_key`): a sweep started again with the same folder reads back the
rows it can trust (:func:`found_rows`) and flies only the others.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from . import rules
from .errors import UsageError
from .io import atomic_path, output_dir, write_json
from .sweep_cells import canonical

__all__ = ["OUTPUTS", "run_key", "is_row", "read_row", "check_out", "found_rows", "row", "write_csv", "write_summary"]

OUTPUTS = ("results.csv", "summary.json", "success.png")


def run_key(path: str, base: Mapping, cell: Mapping, seed: int) -> str:
    """The run's key: 16 hex digits of a hash of the scenario's path, the overrides and the cell
    (in their canonical form) and the seed."""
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


def is_row(row: object) -> bool:
    """A run's row as :func:`swarm.sweep_worker.fly_row` writes it: ``error`` text and
    ``run_wall_s``; a run without an error also has its ``success``."""
    return (
        isinstance(row, dict)
        and isinstance(row.get("error"), str)
        and "run_wall_s" in row
        and (row["error"] != "" or isinstance(row.get("success"), bool))
    )


def read_row(path: Path, key: str) -> dict | None:
    """The row of run ``key`` in ``path``, or None when there is none to trust (missing, empty, cut
    short, not a row, another run's row)."""
    try:
        row = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    return row if is_row(row) and row.get("key", key) == key else None


def check_out(out: object) -> Path:
    """The sweep's folder, refused before anything flies when it, ``runs`` or an output file is in the way."""
    folder = output_dir(rules.path_arg(out, "out"), create=False)
    near = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if near is not None and not os.access(near, os.W_OK | os.X_OK):
        raise UsageError(f"{folder}: {near} cannot be written to; give another --out")
    runs = folder / "runs"
    if runs.exists() and not runs.is_dir():
        raise UsageError(f"{runs}: is a file, where the sweep keeps its runs; give another --out or move it")
    for name in OUTPUTS:
        if (folder / name).is_dir():
            raise UsageError(
                f"{folder / name}: is a folder, where the sweep writes its {name}; give another --out or move it"
            )
    return folder


def found_rows(folder: Path, keys: Sequence[str]) -> dict[str, dict]:
    """The rows already in ``folder/runs`` for these run keys, by key; a folder where a run's file
    belongs is refused."""
    found = {}
    for key in keys:
        path = folder / "runs" / f"{key}.json"
        if path.is_dir():
            raise UsageError(f"{path}: is a folder, where the sweep writes a run; move it")
        got = read_row(path, key)
        if got is not None:
            found[key] = got
    return found


def row(keys: Sequence[str], cell: Mapping, seed: int, key: str, got: Mapping) -> dict:
    """A run's row: the varied values, its seed and key (these win over a metric of the same name),
    then what the run gave."""
    return {
        **{k: cell[k] for k in keys},
        "seed": seed,
        "key": key,
        **{k: v for k, v in got.items() if k not in keys and k not in ("seed", "key")},
    }


def write_csv(path: Path, keys: Sequence[str], rows: list[dict]) -> Path:
    """``results.csv``: the varied keys, seed, key, success and error first, the other columns
    sorted, the run's wall time last; lists and tables as JSON, None as an empty cell."""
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


def write_summary(path: Path, sc, keys: Sequence[str], seeds: list, base: dict, runs: int, cells: list) -> Path:
    """``summary.json``: the scenario's name and path, the varied keys, the seeds, the overrides,
    the number of runs and the per-cell records of :func:`swarm.sweeps.summarize`."""
    write_json(
        path,
        {
            "scenario": sc.name,
            "path": str(sc.path),
            "keys": list(keys),
            "seeds": seeds,
            "overrides": base,
            "runs": runs,
            "cells": cells,
        },
    )
    return path
