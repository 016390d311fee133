"""Figures from a run's log (pure drawing: takes arrays, writes PNG)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import scenario as scen
from ..io import atomic_path
from ..world.drone import load_drone
from ..world.passages import clearance_in_opening
from ..world.walls import opening_polygon

__all__ = ["plot_run", "switching_figure", "FIGURES"]

FIGURES = (
    "trajectories.png",
    "tracking_errors.png",
    "control_inputs.png",
    "drone_tracking.png",
    "wall_clearance.png",
    "switching.png",
)
_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


def switching_figure(series, zoom: tuple[float, float] | None = None):
    """Figure of the followers' switching input c2 sigma_i over time, one row per run.

    ``series``: a sequence of (label, t (T,), switching (T, n_f, 3)). Left: the whole run; right:
    the window ``zoom`` (default: the last 0.1 s), drawn as the held (step) values it is. Axes
    x, y, z in red, green, blue; one line per follower and axis. Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt  # the caller has chosen the back-end

    fig, axs = plt.subplots(
        len(series), 2, figsize=(11, 2.8 * len(series)), squeeze=False, gridspec_kw={"width_ratios": (3, 1)}
    )
    for row, (label, t, w) in enumerate(series):
        t, w = np.asarray(t), np.asarray(w)
        lo, hi = zoom if zoom is not None else (t[-1] - 0.1, t[-1])
        inside = (t >= lo) & (t <= hi)
        for f in range(w.shape[1]):
            for k in range(3):
                axs[row, 0].plot(t, w[:, f, k], color=_AXIS_COLORS[k], lw=0.6, alpha=0.8)
                axs[row, 1].step(t[inside], w[inside, f, k], where="post", color=_AXIS_COLORS[k], lw=0.8)
        axs[row, 0].set_title(
            f"{label}: switching input c2 sigma_i of the followers (x red, y green, z blue)", fontsize=9
        )
        axs[row, 1].set_title(f"t in [{lo:.2f}, {hi:.2f}] s", fontsize=9)
        axs[row, 0].set_ylabel("c2 sigma (m/s^m)")
        for ax in axs[row]:
            ax.grid(alpha=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def _run_scenario(run_dir: Path):
    """The scenario stored with the run (``scenario.toml``, as flown); runs saved before it was
    stored fall back to a built-in scenario of the name in ``metrics.json``; None if neither loads."""
    stored = run_dir / "scenario.toml"
    if stored.is_file():
        return scen.load(stored)  # a broken copy is an error, never another scenario's walls
    meta = run_dir / "metrics.json"
    try:
        return scen.load(json.loads(meta.read_text())["scenario"]) if meta.is_file() else None
    except (scen.ScenarioError, KeyError, ValueError):
        return None


def _read_log(run_dir: Path) -> tuple[dict, bool]:
    """The run's arrays and whether it flew in physics; a planner-only run's agents stand in for
    the drones and their p* for the references."""
    if (run_dir / "log.npz").is_file():
        return dict(np.load(run_dir / "log.npz")), True
    tr = np.load(run_dir / "trajectory.npz")
    p = tr["states"][:, :, 0]
    log = {"t": tr["t"], "pos": p, "ref_pos": p, "ref_star": tr["reference"], "plan_u": tr["inputs"]}
    if "switching" in tr:
        log["switching"] = tr["switching"]
    return log, False


def plot_run(run_dir: Path, out: Path) -> list[Path]:
    """The figures of a run folder (``FIGURES``; a planner-only run has no drone-level ones)."""
    import matplotlib  # here, not at the top: importing it costs about 0.5 s of every command's start

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log, physics = _read_log(run_dir)
    n = log["pos"].shape[1]
    sc = _run_scenario(run_dir)
    leaders = list(sc.formation.leaders) if sc is not None else [0, 1, 2, 3]
    colors = ["tab:red" if i in leaders else "tab:blue" for i in range(n)]
    written = []

    def save(fig, name):
        path = out / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
        plt.close(fig)
        written.append(path)

    save(_trajectories(plt, log, sc, colors, leaders, physics), FIGURES[0])
    save(_planner_errors(plt, log, sc, colors), FIGURES[1])
    save(_inputs(plt, log, colors), FIGURES[2])
    if "switching" in log and log["switching"].size:  # the followers' switching input c2 sigma
        save(
            switching_figure([("physics run" if physics else "planner-only run", log["t"], log["switching"])]),
            FIGURES[5],
        )
    if physics:
        save(_drone_errors(plt, log, colors), FIGURES[3])
        save(_clearance(plt, log, sc, colors), FIGURES[4])
    return written


def _trajectories(plt, log, sc, colors, leaders, physics):
    """3-D trajectories with the openings, and the shape held at each wall."""
    n = log["pos"].shape[1]
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(projection="3d")
    for i in range(n):
        ax.plot(
            *log["pos"][:, i].T,
            color=colors[i],
            lw=1.2,
            label=("leader" if i == leaders[0] else "follower" if i == n - 1 else None),
        )
    if sc is not None and sc.corridor is not None:
        for w in sc.corridor.walls:
            for op in w.openings:
                if physics:  # openings live in world coordinates
                    poly = np.vstack([opening_polygon(op), opening_polygon(op)[:1]])
                    ax.plot(np.full(5, w.x), poly[:, 0], poly[:, 1], color="tab:orange", lw=2)
        if physics and sc.corridor.walls:  # the shape held at each wall: targets as its centre crosses
            cx = log["ref_star"][..., 0].mean(axis=1)
            for j, w in enumerate(sc.corridor.walls):
                ax.scatter(
                    *log["ref_star"][int(np.argmin(np.abs(cx - w.x)))].T,
                    c=colors,
                    s=14,
                    marker="s",
                    depthshade=False,
                    label="shape at each wall" if j == 0 else None,
                )
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.set_box_aspect((4, 1, 0.6))
    ax.set_title(
        "Trajectories of the leaders (red) and followers (blue)"
        + ("; openings in orange, the shape at each wall as squares" if physics else " (planner, paper units)")
    )
    ax.legend(loc="upper left")
    return fig


def _planner_errors(plt, log, sc, colors):
    """||p_i - p_i*|| (log scale); the drones' references are the planner agents propagated exactly to
    the logged physics time, so they are compared there."""
    e = np.linalg.norm(log["ref_pos"] - log["ref_star"], axis=-1) / (sc.length_scale if sc else 1.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(e.shape[1]):
        ax.semilogy(log["t"], np.maximum(e[:, i], 1e-12), color=colors[i], lw=1, label=f"agent {i + 1}")
    ax.set_xlabel("t (s)"), ax.set_ylabel("||p_i - p_i*|| (m)"), ax.set_title("Planner tracking errors")
    ax.legend(ncol=4, fontsize=8), ax.grid(True, which="both", alpha=0.3)
    return fig


def _inputs(plt, log, colors):
    """The control inputs u_i = p_i^(m) of the planner's agents."""
    u = log["plan_u"]
    fig, axs = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for k, lab in enumerate("xyz"):
        for i in range(u.shape[1]):
            axs[k].plot(log["t"], u[:, i, k], color=colors[i], lw=0.8)
        axs[k].set_ylabel(f"u_{lab} (m/s^m)")
    axs[0].set_title("Control inputs of the planner's agents (leaders red, followers blue)")
    axs[-1].set_xlabel("t (s)")
    return fig


def _drone_errors(plt, log, colors):
    """Each drone's distance from its reference."""
    de = np.linalg.norm(log["pos"] - log["ref_pos"], axis=-1)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for i in range(de.shape[1]):
        ax.plot(log["t"], de[:, i] * 100, color=colors[i], lw=0.8)
    ax.set_xlabel("t (s)"), ax.set_ylabel("error (cm)")
    ax.set_title("Drone tracking error: MuJoCo body versus planner reference")
    ax.grid(alpha=0.3)
    return fig


def _clearance(plt, log, sc, colors):
    """The margin from each drone's hull to the opening's edge while it is in a wall."""
    t, pos = log["t"], log["pos"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if sc is not None and sc.corridor is not None and sc.corridor.walls:
        rad = load_drone(sc.drone).radius
        for i in range(pos.shape[1]):
            c = np.full(len(t), np.nan)
            for w in sc.corridor.walls:
                near = np.abs(pos[:, i, 0] - w.x) < w.thickness / 2 + rad
                for k in np.flatnonzero(near):
                    c[k] = clearance_in_opening(w, pos[k, i, 1:], rad)[0]
            ax.plot(t, c, "o", ms=2, color=colors[i])
        ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("t (s)"), ax.set_ylabel("clearance (m)")
    ax.set_title("Wall clearance inside the openings (drone hull to the opening's edge)")
    ax.grid(alpha=0.3)
    return fig
