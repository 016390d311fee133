"""swarm: fly a quadrotor swarm through narrow passages in formation (Fang & Xie's planner, MuJoCo physics).

``main(argv) -> int`` is the ``swarm`` command; tests call it directly. Exit status: 0 success, 1 the run completed but missed its success criteria, 2 bad input
(one line on stderr naming the problem, never a traceback).
The world and media layers are imported inside the commands that use them: ``MUJOCO_GL`` must be
settled before MuJoCo is first imported (``render``), and the planner-only commands then start
without loading MuJoCo.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import __version__, build, rules, scenario
from .api import check, check_flight, design, designed_toml, fly, plan
from .errors import SwarmError, UsageError
from .io import atomic_path, output_dir, output_file, to_plain, write_json, write_npz
from .media.gl import GLError, select_gl

__all__ = ["main"]


_INPUT_ERRORS = (SwarmError, GLError, FileNotFoundError)  # every refusal the library makes, and a missing file


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line (exit status 2) instead of usage plus message."""

    def error(self, message: str):
        raise UsageError(f"{message} (see {self.prog} --help)")


def _checked(rule: rules.Rule):
    """An argparse type from a rule: the word parsed and checked, else 'must be NEED'."""

    def convert(text: str):
        try:
            return rule.parse(text)
        except UsageError:
            kind = "a whole number" if rule.kind is int else "a number"
            try:
                rule.kind(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
            raise argparse.ArgumentTypeError(f"{text!r}: must be {rule.need}") from None

    return convert


_ORDER = _checked(rules.ORDER)
_SEED = _checked(rules.SEED)
_POSITIVE = _checked(rules.Rule("value", float, "a finite number > 0", lambda v: math.isfinite(v) and v > 0))
_NONNEGATIVE = _checked(rules.Rule("value", float, "a finite number >= 0", lambda v: math.isfinite(v) and v >= 0))
_COUNT = _checked(rules.COUNT)
_PORT = _checked(rules.PORT)
_WHOLE = _checked(rules.Rule("value", int, "a whole number >= 0", lambda v: v >= 0))


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="swarm",
        description="Fly a quadrotor swarm through narrow passages in formation: Fang & Xie's "
        "planner as the trajectory generator, MuJoCo quadrotors as the world.",
        epilog="swarm COMMAND --help describes each command. Exit status: 0 success, 1 a run that missed "
        "its success criteria, 2 bad input (one line on stderr).",
    )
    p.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    c = sub.add_parser("check", help="formation analysis: Omega matrices, localizability, gains, LMI margins")
    c.add_argument("scenario", nargs="?", default="paper")
    c.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. world.corridor.wall[0].opening[0].width=10 (repeatable)",
    )
    c.add_argument("--json", action="store_true", help="print JSON instead of text")
    c.add_argument("--order", type=_ORDER, default=None, help="dynamics order m (default: the scenario's)")

    r = sub.add_parser("run", help="run a scenario (in physics, or the planner alone)")
    r.add_argument("scenario", nargs="?", default="paper")
    r.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. world.corridor.wall[0].opening[0].width=10 (repeatable)",
    )
    r.add_argument("--out", default=None, help="output folder (default: runs/SCENARIO)")
    r.add_argument("--planner-only", action="store_true", help="simulate the planner alone, no physics")
    r.add_argument("--order", type=_ORDER, default=None, help="dynamics order m (default: the scenario's)")
    r.add_argument(
        "--drone", default=None, help="quadrotor MJCF (Menagerie per-rotor or thrust-and-moments convention)"
    )
    r.add_argument("--seed", type=_SEED, default=None)
    r.add_argument("--noise", type=_checked(rules.NOISE), default=None, help="std (m) of the measurement noise on y_i")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    r.add_argument(
        "--references",
        default=None,
        metavar="DIR",
        help="fly the polynomials `swarm export crazyswarm` wrote to DIR instead of the planner",
    )
    r.add_argument(
        "--view",
        nargs="?",
        type=_PORT,
        const=8080,
        default=None,
        metavar="PORT",
        help="serve a live 3-D view on 127.0.0.1 while flying (port 8080 or the next free one)",
    )

    dg = sub.add_parser("design", help='design the maneuver of a scenario with design = "auto" and write it out')
    dg.add_argument("scenario")
    dg.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. maneuver.speed=4 (repeatable)",
    )
    dg.add_argument(
        "-o", "--output", default=None, help="the completed scenario file (.toml) to write; default: print it"
    )

    s = sub.add_parser("scene", help="write the generated MJCF of a scenario")
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. world.corridor.wall[0].opening[0].width=10 (repeatable)",
    )
    s.add_argument("--xml", required=True, help="output .xml path")
    s.add_argument("--drone", default=None)

    t = sub.add_parser("track", help="fly one drone on a test reference")
    t.add_argument("--drone", default=None)
    t.add_argument("--trajectory", choices=("hover", "step", "circle", "figure8"), default="figure8")
    t.add_argument("--speed", type=_POSITIVE, default=3.0, help="m/s (circle, figure8)")
    t.add_argument("--duration", type=_POSITIVE, default=None, help="s")
    t.add_argument("--out", required=True)

    rd = sub.add_parser("render", help="run a scenario and write a video off-screen")
    rd.add_argument("scenario", nargs="?", default="paper")
    rd.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. world.corridor.wall[0].opening[0].width=10 (repeatable)",
    )
    rd.add_argument("-o", "--output", default=None, help="video path (.mp4 or .gif)")
    rd.add_argument(
        "--camera",
        default="chase",
        help="chase|opening|side|top|grid (opening: from beyond each opening during its crossing)",
    )
    rd.add_argument("--width", type=_COUNT, default=1280)
    rd.add_argument("--height", type=_COUNT, default=720)
    rd.add_argument("--fps", type=_COUNT, default=30)
    rd.add_argument("--gl", default="auto", help="auto|egl|osmesa")
    rd.add_argument("--quality", default="fast", help="fast|high")
    rd.add_argument("--duration", type=_POSITIVE, default=None, help="render only S seconds (from --start)")
    rd.add_argument(
        "--start", type=_NONNEGATIVE, default=0.0, help="skip the first S seconds of the video (flown, not drawn)"
    )
    rd.add_argument(
        "--measure-every",
        type=_WHOLE,
        default=None,
        metavar="K",
        help="visibility: segmentation pass every K-th frame (default: 3 a second of video; 0: none)",
    )
    rd.add_argument("--drone", default=None)

    vw = sub.add_parser("view", help="write a run's interactive 3-D replay (one HTML file that opens offline)")
    vw.add_argument("run_dir")
    vw.add_argument("-o", "--output", default=None, help="HTML file (default: RUN_DIR/view.html)")

    ex = sub.add_parser("export", help="hand a run's maneuver to a real fleet")
    ex.add_argument(
        "format",
        choices=("crazyswarm",),
        help="crazyswarm: Crazyswarm2's piecewise polynomials, crazyflies.yaml and fly.py",
    )
    ex.add_argument("run_dir")
    ex.add_argument("--out", required=True, help="output folder")

    pl = sub.add_parser("plot", help="draw the figures of a run")
    pl.add_argument("run_dir")
    pl.add_argument("-o", "--out", default=None, help="figure folder (default: RUN_DIR/figures)")

    sw = sub.add_parser("sweep", help="success rates over a grid of scenario values x seeds, flown on Dask")
    sw.add_argument("scenario")
    sw.add_argument(
        "--vary",
        action="append",
        metavar="KEY=V1,V2,...",
        help="a scenario key and its values, e.g. disturbance.wind.speed=0,2,4 (repeatable: the grid; "
        "none: the scenario as written, over its seeds)",
    )
    sw.add_argument(
        "--seeds",
        type=_checked(rules.SEED_COUNT),
        default=1,
        help=f"runs per grid cell, seeds 0..N-1 (N at most {rules.MAX_SEEDS})",
    )
    sw.add_argument("--out", required=True, help="output folder; run again with the same folder to resume")
    sw.add_argument(
        "--workers", type=_checked(rules.WORKERS), default=None, help="worker processes, 1 to 256 (default: the cores)"
    )
    sw.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786"
    )
    sw.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a value in every run (repeatable)")
    sw.add_argument("--timeout", type=_checked(rules.TIMEOUT), default=600.0, help="s of wall time one run may take")
    sw.add_argument("--quiet", action="store_true", help="no progress line or table")

    b = sub.add_parser("bench", help="benchmarks (planner, physics, run, render, design, sweep, startup, scale)")
    b.add_argument("what", choices=("planner", "physics", "run", "render", "design", "sweep", "startup", "scale"))
    return p


def main(argv: list[str] | None = None) -> int:
    cmd = "swarm"
    try:
        with warnings.catch_warnings():
            # no library warning reaches the terminal raw: numerical ones (overflow, invalid values)
            # mean bad input and become errors; the rest are dropped
            warnings.simplefilter("ignore")
            warnings.simplefilter("error", RuntimeWarning)
            args = _parser().parse_args(argv)
            cmd = f"swarm {args.cmd}"
            return _COMMANDS[args.cmd](args)
    except _INPUT_ERRORS as exc:
        print(f"{cmd}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RuntimeWarning as exc:
        print(f"{cmd}: error: numerical failure ({_one_line(exc)}); check the scenario's values", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{cmd}: interrupted", file=sys.stderr)
        return 130


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())  # a multi-line library message, joined
    return text if text else type(exc).__name__


# ----------------------------------------------------------------------------- commands
def _scenarios(args) -> int:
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
        "n": fm.n,
        "dim": fm.dim,
        "order": sc.agent.m,
        "law": sc.law,
        "leaders": list(fm.leaders),
        "followers": list(fm.followers),
        "neighbors": {str(k): list(v) for k, v in fm.neighbors.items()},
        "omega_f": fm.omega_f,
        "omega_fl": fm.omega_fl,
        "omega_ff": fm.omega_ff,
        "omega_bar": fm.omega_bar,
        "omega_hat": fm.omega_hat,
        "localizable": fm.localizable,
        "omega_ff_condition": fm.condition,
        "gains": gains.as_dict(),
    }


def _check(args) -> int:
    sc = build.with_order(_load(args), args.order)
    gains = check(sc)  # everything `swarm run` checks, before the report
    rep = check_report(sc, gains)
    if args.json:
        print(json.dumps(to_plain(rep), indent=2))
        return 0
    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    fm = sc.formation
    print(
        f"scenario {sc.name}: n = {fm.n} agents in {fm.dim}-D, leaders {list(fm.leaders)}, "
        f"followers {list(fm.followers)}, order m = {sc.agent.m}, law {sc.law}"
    )
    for name in ("omega_f", "omega_bar", "omega_hat"):
        print(f"{name} =\n{getattr(fm, name)}")
    print(f"localizable: {fm.localizable} (cond(Omega_ff) = {fm.condition:.4g})")
    from .planning.graph import omega_ff_condition

    deg = np.array([len(v) for v in fm.neighbors.values()])
    print(
        f"graph: {len(deg)} followers, {deg.mean():.1f} neighbours each on average (min {deg.min()}, "
        f"max {deg.max()}); kappa_1(Omega_ff) = {omega_ff_condition(fm.omega_ff):.4g}"
    )
    g = gains
    print(f"beta = {g.beta}   (W_1 poles {g.details['poles']})")
    print(f"L^T =\n{g.L.T}\nK =\n{g.K}")
    for k, v in g.margins.items():
        print(f"LMI {k} < 0: max eigenvalue {v:.3e}")
    print(f"c1 = {g.c1:.4g}  (bound max(1, 1/lambda_min(Off^T Off)) = {g.details['c1_bound']:.4g})")
    print(
        f"gamma_u = {g.gamma_u:.4g}  (psi {g.details['psi']:.3g}, ||M|| ||M^-1|| {g.details['cond_M']:.3g}, "
        f"zeta {g.details['zeta']}, gamma_m {g.details['gamma_m']:.4g})"
    )
    d = g.details
    if d.get("c2_method") == "auto":
        print(
            f"c2 = {g.c2:.4g}  (auto: {d['c2_margin']:g} n_l sigma sup||u_l|| = {d['c2_margin']:g} x {d['n_l']} x "
            f"{d['sigma']:.4g} x {d['u_l_sup']:.4g}; sup||u_l|| measured at m = {sc.agent.m}: maneuver "
            f"max ||p*^({sc.agent.m})|| {d['u_l_maneuver']:.4g} + leaders' transient {d['u_l_transient']:.4g})"
        )
    else:
        print(f"c2 = {g.c2:.4g}  (given)")
    print(f"     Appendix bound n_l sigma gamma_u = {d['c2_bound']:.4g}; switching {sc.gains.switching}")
    return 0


def _run(args) -> int:
    sc = build.with_order(_load(args), args.order)
    if args.seed is not None:
        sc = replace(sc, seed=args.seed)
    out = output_dir(args.out if args.out is not None else default_run_dir(sc.name), create=False)  # saving creates it
    if args.planner_only:
        for flag, given in (("--references", args.references), ("--view", args.view)):
            if given is not None:
                raise UsageError(f"{flag}: flies in physics; leave out --planner-only")
        return _run_planner(sc, out, args)
    if sc.designed is not None and not args.quiet:
        print(sc.designed.report())
    result = fly(
        sc,
        drone=args.drone,
        noise=args.noise,
        progress=not args.quiet,
        references=args.references,
        view=False if args.view is None else args.view,
    )
    result.save(out)
    if not args.quiet:
        for note in result.notes:
            if not note.startswith("MuJoCo warnings"):  # that one is a line of the summary
                print(f"note: {note}", file=sys.stderr)
        print(result.summary() + f"; wrote {out}/")
    return 0 if result.success else 1


def _load(args):
    """The command's scenario with its ``--set KEY=VALUE`` overrides; a maneuver to design
    (``design = "auto"``) is designed, for the ``--drone`` that will fly it."""
    sc = scenario.load(args.scenario, dict(scenario.parse_override(o) for o in args.set or ()))
    if sc.design is not None:
        drone = getattr(args, "drone", None)
        sc = design(replace(sc, drone=Path(drone).resolve()) if drone else sc)
    return sc


def _design(args) -> int:
    out = None if args.output is None else output_file(args.output, "scenario file")
    if out is not None:
        if out.suffix != ".toml":
            raise UsageError(f"{out}: give a .toml file name (scenario files are found by that suffix)")
        source = scenario.resolve(args.scenario)
        if out.exists() and os.path.samefile(out, source):  # the same file by any name or link
            raise UsageError(f"-o {out}: is the design file itself; write the designed scenario to another file")
    sc = design(scenario.load(args.scenario, dict(scenario.parse_override(o) for o in args.set or ())))
    text = designed_toml(sc)
    if out is None:
        sys.stdout.write(text)
        return 0
    with atomic_path(out) as tmp:
        tmp.write_text(text)
    assert sc.designed is not None  # designed_toml refuses a scenario that is not designed
    print(sc.designed.report())
    print(f"wrote {out}")
    return 0


def default_run_dir(name: str) -> Path:
    """``runs/NAME``, with NAME reduced to one safe path component (a scenario's name never
    steers the output outside ``runs/``)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scenario"
    return Path("runs") / safe


def _run_planner(sc, out: Path, args) -> int:
    result = plan(sc, noise=args.noise)
    result.save(out)
    if not args.quiet:
        print(result.summary() + f"; wrote {out}/")
    return 0 if result.success else 1


def _scene(args) -> int:
    from .world.scene import build_scene

    sc = _load(args)
    xml = output_file(args.xml, "MJCF file")
    drone = args.drone or sc.drone
    scene = build_scene(sc.corridor, drone, build.start_positions(sc), sc.rates.physics_dt, thrust_mode="actuators")
    with atomic_path(xml) as tmp:
        tmp.write_text(scene.spec.to_xml())
    for note in scene.notes:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {xml}: {scene.n_drones} drones, {scene.model.ngeom} geoms")
    return 0


def _track(args) -> int:
    from .world.single import fly_single

    drone = args.drone or str(scenario.ASSETS / "quadrotor.xml")
    duration = args.duration or {"hover": 5.0, "step": 4.0}.get(args.trajectory, 12.0)
    out = output_dir(args.out)
    metrics, log = fly_single(drone, args.trajectory, args.speed, duration)
    write_npz(out / "log.npz", **log)
    write_json(out / "metrics.json", metrics)
    print(
        f"{args.trajectory}: rms {metrics['rms_error_m'] * 100:.2f} cm, max {metrics['max_error_m'] * 100:.2f} cm, "
        f"max tilt {metrics['max_tilt_deg']:.1f} deg, saturated {100 * metrics['saturation_fraction']:.1f} %, "
        f"{metrics['real_time_factor']:.0f}x real time; wrote {args.out}/"
    )
    return 0


def _render(args) -> int:
    from .media.render import check_options, render_scenario, visibility_lines  # PIL, and MuJoCo in its worker

    sc = _load(args)
    default = Path("renders") / f"{default_run_dir(sc.name).name}.mp4"
    out = output_file(args.output if args.output is not None else default, "video")
    check_options(out, args.camera, args.width, args.height, args.fps, args.quality)
    if args.start >= sc.duration:
        raise UsageError(f"--start {args.start:g}: {sc.name} lasts {sc.duration:g} s")
    end = min(args.start + args.duration, sc.duration) if args.duration is not None else sc.duration
    if round(end * args.fps) - round(args.start * args.fps) < 1:
        raise UsageError(f"--start {args.start:g} --duration {end - args.start:g} at {args.fps} fps gives no frame")
    select_gl(args.gl)  # before anything imports mujoco
    if args.drone is not None:
        sc = replace(sc, drone=Path(args.drone).resolve())
    check_flight(sc)  # here: the render worker's errors would come back as a bare message
    res = render_scenario(
        sc,
        out,
        make_sim=build.make_sim,
        camera=args.camera,
        width=args.width,
        height=args.height,
        fps=args.fps,
        quality=args.quality,
        duration=args.duration,
        start=args.start,
        measure_every=args.measure_every,
    )
    print(
        f"wrote {out}: {res['frames']} frames in {res['wall_time_s']:.1f} s ({res['fps_rendered']:.1f} frames/s, "
        f"GL {os.environ.get('MUJOCO_GL')})"
    )
    if res["measure_every"]:
        print("\n".join(visibility_lines(res["visibility"], res["measure_every"])))
    return 0


def _plot(args) -> int:
    run = Path(args.run_dir)
    if not (run / "log.npz").is_file() and not (run / "trajectory.npz").is_file():
        raise UsageError(f"{run}: no log.npz or trajectory.npz here; run `swarm run --out {run}` first")
    out = output_dir(args.out if args.out is not None else run / "figures")
    from .media.plots import plot_run

    try:
        written = plot_run(run, out)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # json errors are ValueErrors
        raise UsageError(f"{run}: its run files cannot be read ({_one_line(exc)}); run it again") from None
    for p in written:
        print(f"wrote {p}")
    return 0


def _sweep(args) -> int:
    from .sweeps import parse_vary, sweep

    vary = [parse_vary(v) for v in args.vary] if args.vary else None
    overrides = dict(scenario.parse_override(o) for o in args.set or ())
    res = sweep(
        args.scenario,
        vary,
        seeds=args.seeds,
        out=args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        overrides=overrides,
        timeout=args.timeout,
        progress=not args.quiet,
    )
    if not args.quiet:
        print(
            f"{len(res.rows)} runs ({res.ran} flown now, {res.skipped} found in {res.out}/runs), "
            f"{len(res.errors)} errors"
        )
        print(
            "  " + "  ".join(f"{k:>24s}" for k in res.keys) + "   success   95% Wilson   worst clearance  worst error"
        )
        for c in res.cells:
            lo, hi = c["wilson_95"]
            cl, er = c["worst_clearance_m"], c["worst_tracking_error_m"]
            print(
                "  "
                + "  ".join(f"{json.dumps(c['values'][k]):>24s}" for k in res.keys)
                + f"   {c['successes']:3d}/{c['runs']:<3d}  [{lo:.2f}, {hi:.2f}]   "
                + ("        -" if cl is None else f"{cl:9.3f} m")
                + "   "
                + ("      -" if er is None else f"{er * 100:7.1f} cm")
            )
        print(f"wrote {res.csv}, {res.summary}" + (f", {res.figure}" if res.figure else ""))
    return 1 if res.errors else 0


def _view(args) -> int:
    from .media.view import view_command

    print(f"wrote {view_command(args.run_dir, args.output)}")
    return 0


def _export(args) -> int:
    from .fleet import export_crazyswarm

    for path in export_crazyswarm(args.run_dir, args.out):
        print(f"wrote {path}")
    return 0


def _bench(args) -> int:
    from .bench import cli_bench

    return cli_bench(args)


_COMMANDS = {
    "scenarios": _scenarios,
    "check": _check,
    "run": _run,
    "design": _design,
    "scene": _scene,
    "track": _track,
    "render": _render,
    "plot": _plot,
    "view": _view,
    "export": _export,
    "sweep": _sweep,
    "bench": _bench,
}

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
