"""The ``swarm`` command. ``main(argv) -> int``; tests call it directly.

Exit status: 0 success, 1 the run completed but missed its success criteria, 2 bad input
(one line on stderr naming the problem, never a traceback).
MuJoCo-dependent modules are imported lazily, after ``MUJOCO_GL`` is settled.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]


class UsageError(Exception):
    """Bad command-line input, reported as one line with exit status 2."""


def _input_errors():
    from .dynamics import GainError
    from .formation import FormationError
    from .maneuver import ManeuverError
    from .scenario import ScenarioError
    errs = [ScenarioError, FormationError, GainError, ManeuverError, UsageError, FileNotFoundError]
    try:
        from .drone import DroneModelError
        errs.append(DroneModelError)
    except ImportError:  # pragma: no cover
        pass
    try:
        from .render import GLError
        errs.append(GLError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errs)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    sub.add_parser("scenarios", help="list the built-in scenarios")

    c = sub.add_parser("check", help="formation analysis: Omega matrices, localizability, gains, LMI margins")
    c.add_argument("scenario", nargs="?", default="paper")
    c.add_argument("--json", action="store_true", help="print JSON instead of text")
    c.add_argument("--order", type=int, default=None, help="dynamics order m (default: the scenario's)")

    r = sub.add_parser("run", help="run a scenario (in physics, or the planner alone)")
    r.add_argument("scenario", nargs="?", default="paper")
    r.add_argument("--out", default=None, help="output folder (default: runs/SCENARIO)")
    r.add_argument("--planner-only", action="store_true", help="simulate the planner alone, no physics")
    r.add_argument("--order", type=int, default=None, help="dynamics order m (planner-only)")
    r.add_argument("--drone", default=None, help="quadrotor MJCF (Skydio X2 convention)")
    r.add_argument("--seed", type=int, default=None)
    r.add_argument("--noise", type=float, default=None, help="std (m) of the measurement noise on y_i")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")

    s = sub.add_parser("scene", help="write the generated MJCF of a scenario")
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--xml", required=True, help="output .xml path")
    s.add_argument("--drone", default=None)

    t = sub.add_parser("track", help="fly one drone on a test reference")
    t.add_argument("--drone", default=None)
    t.add_argument("--trajectory", choices=("hover", "step", "circle", "figure8"), default="figure8")
    t.add_argument("--speed", type=float, default=3.0, help="m/s (circle, figure8)")
    t.add_argument("--duration", type=float, default=None, help="s")
    t.add_argument("--out", required=True)

    rd = sub.add_parser("render", help="run a scenario and write a video off-screen")
    rd.add_argument("scenario", nargs="?", default="paper")
    rd.add_argument("-o", "--output", default=None, help="video path (.mp4 or .gif)")
    rd.add_argument("--camera", default="chase", help="chase|side|top|grid")
    rd.add_argument("--width", type=int, default=1280)
    rd.add_argument("--height", type=int, default=720)
    rd.add_argument("--fps", type=int, default=30)
    rd.add_argument("--gl", default="auto", help="auto|egl|osmesa")
    rd.add_argument("--quality", default="fast", help="fast|high")
    rd.add_argument("--duration", type=float, default=None, help="render only the first S seconds")
    rd.add_argument("--drone", default=None)

    pl = sub.add_parser("plot", help="draw the figures of a run")
    pl.add_argument("run_dir")
    pl.add_argument("-o", "--out", default=None, help="figure folder (default: RUN_DIR/figures)")

    b = sub.add_parser("bench", help="benchmarks (planner, physics, run, render)")
    b.add_argument("what", choices=("planner", "physics", "run", "render"))
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _COMMANDS[args.cmd](args)
    except _input_errors() as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"swarm {args.cmd}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.cmd}: interrupted", file=sys.stderr)
        return 130


# ----------------------------------------------------------------------------- commands
def _scenarios(args) -> int:
    from . import scenario
    for name in scenario.builtin_names():
        try:
            desc = scenario.load(name).description
        except scenario.ScenarioError as exc:  # a broken built-in is still listed
            desc = f"(invalid: {exc})"
        print(f"{name:14s} {desc}")
    return 0


def check_report(sc, gains) -> dict:
    fm = sc.formation
    return {
        "scenario": sc.name,
        "n": fm.n, "dim": fm.dim, "order": sc.agent.m, "law": sc.law,
        "leaders": list(fm.leaders), "followers": list(fm.followers),
        "neighbors": {str(k): list(v) for k, v in fm.neighbors.items()},
        "omega_f": fm.omega_f, "omega_fl": fm.omega_fl, "omega_ff": fm.omega_ff,
        "omega_bar": fm.omega_bar, "omega_hat": fm.omega_hat,
        "localizable": fm.localizable, "omega_ff_condition": fm.condition,
        "gains": gains.as_dict(),
    }


def _check(args) -> int:
    from . import build, scenario
    from .io import _clean
    sc = build.with_order(scenario.load(args.scenario), args.order)
    gains = build.make_gains(sc)
    rep = check_report(sc, gains)
    if args.json:
        print(json.dumps(_clean(rep), indent=2))
        return 0
    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    fm = sc.formation
    print(f"scenario {sc.name}: n = {fm.n} agents in {fm.dim}-D, leaders {list(fm.leaders)}, "
          f"followers {list(fm.followers)}, order m = {sc.agent.m}, law {sc.law}")
    for name in ("omega_f", "omega_bar", "omega_hat"):
        print(f"{name} =\n{getattr(fm, name)}")
    print(f"localizable: {fm.localizable} (cond(Omega_ff) = {fm.condition:.4g})")
    g = gains
    print(f"beta = {g.beta}   (W_1 poles {g.details['poles']})")
    print(f"L^T =\n{g.L.T}\nK =\n{g.K}")
    for k, v in g.margins.items():
        print(f"LMI {k} < 0: max eigenvalue {v:.3e}")
    print(f"c1 = {g.c1:.4g}  (bound max(1, 1/lambda_min(Off^T Off)) = {g.details['c1_bound']:.4g})")
    print(f"gamma_u = {g.gamma_u:.4g}  (psi {g.details['psi']:.3g}, ||M|| ||M^-1|| {g.details['cond_M']:.3g}, "
          f"zeta {g.details['zeta']}, gamma_m {g.details['gamma_m']:.4g})")
    print(f"c2 = {g.c2:.4g}  (Appendix bound n_l sigma gamma_u = {g.details['c2_bound']:.4g}, sigma {g.details['sigma']:.4g})")
    return 0


def _run(args) -> int:
    from . import build, scenario
    sc = scenario.load(args.scenario)
    if args.seed is not None:
        from dataclasses import replace
        sc = replace(sc, seed=args.seed)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    if args.planner_only:
        sc = build.with_order(sc, args.order)
        return _run_planner(sc, out, args)
    if args.order is not None:
        raise UsageError("--order applies to --planner-only; set dynamics.order in the scenario for physics runs")
    from .sim import run_scenario
    return run_scenario(sc, out, drone=args.drone, noise=args.noise, progress=not args.quiet)


def _run_planner(sc, out: Path, args) -> int:
    from . import build
    from .io import write_json, write_npz
    from .planner import desired_positions, formation_error
    rng = np.random.default_rng(sc.seed)
    noise = args.noise if args.noise is not None else sc.noise
    planner = build.make_planner(sc, rng, noise=noise)
    t_end = sc.t_start + sc.duration
    log_every = max(1, int(round(0.01 / planner.config.dt)))
    t0 = time.perf_counter()
    times, states, inputs = planner.run(t_end, log_every=log_every)
    wall = time.perf_counter() - t0
    fm = sc.formation
    ref = desired_positions(fm, sc.schedule, times, 0)[0]
    err = np.linalg.norm(states[:, :, 0] - ref, axis=-1)
    lead, fol = list(fm.leaders), list(fm.followers)
    metrics = {
        "scenario": sc.name, "mode": "planner-only", "order": sc.agent.m, "law": sc.law,
        "dt": planner.config.dt, "n": fm.n,
        "sim_time_s": sc.duration, "wall_time_s": wall, "real_time_factor": sc.duration / wall,
        "leader_error_final": float(err[-1, lead].max()),
        "follower_error_final": float(err[-1, fol].max()),
        "formation_error_final": float(formation_error(fm, states[-1:])[0]),
        "leader_error_max": float(err[:, lead].max()), "follower_error_max": float(err[:, fol].max()),
    }
    metrics["success"] = bool(max(metrics["leader_error_final"], metrics["follower_error_final"])
                              < sc.success.planner_error)
    write_npz(out / "trajectory.npz", t=times, states=states, inputs=inputs, reference=ref,
              leaders=np.array(lead), followers=np.array(fol))
    write_json(out / "metrics.json", metrics)
    if not args.quiet:
        print(f"{sc.name}: planner-only, m = {sc.agent.m}, {fm.n} agents, {sc.duration:.1f} s in "
              f"{wall:.2f} s ({metrics['real_time_factor']:.1f}x real time)")
        print(f"  final error: leaders {metrics['leader_error_final']:.2e} m, followers "
              f"{metrics['follower_error_final']:.2e} m, eq. (obj2) residual {metrics['formation_error_final']:.2e}")
        print(f"  {'success' if metrics['success'] else 'FAILED'} (threshold {sc.success.planner_error:g} m); wrote {out}/")
    return 0 if metrics["success"] else 1


def _lazy(module: str, func: str):
    def call(args):
        import importlib
        return getattr(importlib.import_module(f"swarm.{module}"), func)(args)
    return call


_COMMANDS = {
    "scenarios": _scenarios,
    "check": _check,
    "run": _run,
    "scene": _lazy("scene", "cli_scene"),
    "track": _lazy("tracker", "cli_track"),
    "render": _lazy("render", "cli_render"),
    "plot": _lazy("plots", "cli_plot"),
    "bench": _lazy("bench", "cli_bench"),
}

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
