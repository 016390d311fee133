"""The bodies of the ``swarm`` subcommands: each takes the parsed arguments and returns the exit status.

``swarm.cli`` maps a subcommand's name to its ``cmd_NAME`` here and turns the library's refusals into
one line on stderr. The world and media layers are imported inside the commands that use them:
``MUJOCO_GL`` must be settled before MuJoCo is first imported (``render``), and the planner-only
commands then start without loading MuJoCo.
"""

from __future__ import annotations

import json
import os
import re
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import build, scenario
from .api import check, check_flight, design, designed_toml, fly, plan
from .errors import UsageError, one_line
from .io import atomic_path, output_dir, output_file, to_plain, write_json, write_npz
from .media.gl import select_gl

__all__ = [
    "check_report",
    "cmd_bench",
    "cmd_check",
    "cmd_design",
    "cmd_export",
    "cmd_plot",
    "cmd_render",
    "cmd_run",
    "cmd_scenarios",
    "cmd_scene",
    "cmd_sweep",
    "cmd_track",
    "cmd_view",
    "default_run_dir",
    "one_line",
]


def cmd_scenarios(args) -> int:
    """``swarm scenarios``: each built-in scenario's name and description, a broken one marked invalid."""
    for name in scenario.builtin_names():
        try:
            desc = scenario.load(name).description
        except scenario.ScenarioError as exc:  # a broken built-in is still listed
            desc = f"(invalid: {exc})"
        print(f"{name:14s} {desc}")
    return 0


def check_report(sc, gains) -> dict:
    """The formation and gain analysis of ``sc`` as a dict (the ``swarm check --json`` report)."""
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


def cmd_check(args) -> int:
    """``swarm check``: the formation's matrices, localizability, gains and LMI margins, as text or JSON."""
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


def cmd_run(args) -> int:
    """``swarm run``: fly the scenario (or simulate the planner alone) and save the run; 1 if it missed."""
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


def cmd_design(args) -> int:
    """``swarm design``: design the maneuver and print the completed scenario or write it to ``-o``."""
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
    """``swarm run --planner-only``: simulate the planner alone and save the run."""
    result = plan(sc, noise=args.noise)
    result.save(out)
    if not args.quiet:
        print(result.summary() + f"; wrote {out}/")
    return 0 if result.success else 1


def cmd_scene(args) -> int:
    """``swarm scene``: write the scenario's generated MJCF."""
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


def cmd_track(args) -> int:
    """``swarm track``: fly one drone on a test reference and save its log and metrics."""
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


def cmd_render(args) -> int:
    """``swarm render``: check the options, then fly the scenario and write its video off-screen."""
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


def cmd_plot(args) -> int:
    """``swarm plot``: draw a run's figures."""
    run = Path(args.run_dir)
    if not (run / "log.npz").is_file() and not (run / "trajectory.npz").is_file():
        raise UsageError(f"{run}: no log.npz or trajectory.npz here; run `swarm run --out {run}` first")
    out = output_dir(args.out if args.out is not None else run / "figures")
    from .media.plots import plot_run

    try:
        written = plot_run(run, out)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # json errors are ValueErrors
        raise UsageError(f"{run}: its run files cannot be read ({one_line(exc)}); run it again") from None
    for p in written:
        print(f"wrote {p}")
    return 0


def cmd_sweep(args) -> int:
    """``swarm sweep``: fly the grid x seeds and print the success table; 1 if any run erred."""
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


def cmd_view(args) -> int:
    """``swarm view``: write a run's interactive 3-D replay."""
    from .media.view import view_command

    print(f"wrote {view_command(args.run_dir, args.output)}")
    return 0


def cmd_export(args) -> int:
    """``swarm export``: write a run's maneuver for a real fleet."""
    from .fleet import export_crazyswarm

    for path in export_crazyswarm(args.run_dir, args.out):
        print(f"wrote {path}")
    return 0


def cmd_bench(args) -> int:
    """``swarm bench``: run one benchmark."""
    from .bench import cli_bench

    return cli_bench(args)
