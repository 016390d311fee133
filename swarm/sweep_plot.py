"""The figure of a sweep: its success rate over the grid (``success.png``)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .io import atomic_path
from .sweep_cells import _number, canonical, wilson_interval

__all__ = ["sweep_figure"]


def _label(v: object) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_label(x) for x in v) + "]"
    return str(v)


def _axis(cells: list[dict], k: str) -> tuple[list, bool]:
    """The distinct values of key ``k`` over the cells, in order, and whether all are plain numbers."""
    vals = list({canonical(c["values"][k]): c["values"][k] for c in cells}.values())
    return vals, all(_number(v) for v in vals)


def _pooled(cells: list[dict], match: Mapping) -> tuple[int, int]:
    """Successes and runs over the cells whose values are ``match`` on its keys."""
    want = {k: canonical(v) for k, v in match.items()}
    mine = [c for c in cells if all(canonical(c["values"][k]) == v for k, v in want.items())]
    return sum(c["successes"] for c in mine), sum(c["runs"] for c in mine)


def sweep_figure(keys, cells: list[dict], path: str | os.PathLike, title: str = "success rate") -> Path:
    """Success rate over the grid, written to ``path`` (PNG): one bar with the 95 % Wilson interval
    when no key is varied, a curve with it over one varied key, a heat map (the rate in each cell, annotated) over the first two; further
    keys are pooled. Values that are not plain numbers (vectors, words) are placed in their order
    and labelled."""
    import matplotlib  # here, not at the top: importing it costs about 0.5 s

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not keys:  # the scenario as written, over its seeds: one bar
        ok, runs = _pooled(cells, {})
        a, b = wilson_interval(ok, runs)
        r = ok / runs if runs else float("nan")
        fig, ax = plt.subplots(figsize=(3.5, 3.8))
        ax.bar([0], [r], yerr=[[r - a], [b - r]], capsize=6, color="tab:blue", width=0.5)
        ax.set_xticks([0], [f"{ok}/{runs} runs"])
        ax.set_ylabel("success rate (95 % Wilson)")
        ax.set_ylim(0, 1.03)
    elif len(keys) == 1:
        vals, numeric = _axis(cells, keys[0])
        x = vals if numeric else list(range(len(vals)))
        rate, lo, hi = [], [], []
        for v in vals:
            ok, runs = _pooled(cells, {keys[0]: v})
            r = ok / runs if runs else float("nan")
            a, b = wilson_interval(ok, runs)
            rate.append(r)
            lo.append(r - a)
            hi.append(b - r)
        fig, ax = plt.subplots(figsize=(6, 3.8))
        ax.errorbar(x, rate, yerr=[lo, hi], marker="o", capsize=4, color="tab:blue")
        ax.set_xlabel(keys[0])
        if not numeric:
            ax.set_xticks(x, [_label(v) for v in vals])
        ax.set_ylabel("success rate (95 % Wilson)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    else:
        (xv, _), (yv, _) = _axis(cells, keys[0]), _axis(cells, keys[1])
        grid = [[_pooled(cells, {keys[0]: a, keys[1]: b}) for a in xv] for b in yv]
        rates = np.array([[ok / n if n else np.nan for ok, n in row] for row in grid])  # (len(yv), len(xv))
        fig, ax = plt.subplots(figsize=(1.1 * len(xv) + 2.5, 0.7 * len(yv) + 2.0))
        im = ax.imshow(rates, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        for i, row in enumerate(grid):
            for j, (ok, n) in enumerate(row):
                ax.text(j, i, f"{ok}/{n}", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(xv)), [_label(v) for v in xv])
        ax.set_yticks(range(len(yv)), [_label(v) for v in yv])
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
