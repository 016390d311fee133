"""The ``swarm`` command line: its argument parser, one small builder per subcommand.

``build_parser()`` is what ``swarm.cli`` parses with (and what the docs walk, as ``swarm.cli._parser``).
Argument types come from ``swarm.rules``, so a flag is refused with the same words as the file key
or API argument it stands for.
"""

from __future__ import annotations

import argparse
import math

from . import __version__, rules
from .errors import UsageError

__all__ = ["build_parser"]

_SET_EXAMPLE = "world.corridor.wall[0].opening[0].width=10"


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


def _add_set(p: argparse.ArgumentParser, example: str = _SET_EXAMPLE) -> None:
    """The repeatable ``--set KEY=VALUE`` scenario override, with an example key in its help."""
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help=f"override a scenario value, e.g. {example} (repeatable)"
    )


def _add_check(sub) -> None:
    c = sub.add_parser("check", help="formation analysis: Omega matrices, localizability, gains, LMI margins")
    c.add_argument("scenario", nargs="?", default="paper")
    _add_set(c)
    c.add_argument("--json", action="store_true", help="print JSON instead of text")
    c.add_argument("--order", type=_ORDER, default=None, help="dynamics order m (default: the scenario's)")


def _add_run(sub) -> None:
    r = sub.add_parser("run", help="run a scenario (in physics, or the planner alone)")
    r.add_argument("scenario", nargs="?", default="paper")
    _add_set(r)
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


def _add_design(sub) -> None:
    dg = sub.add_parser("design", help='design the maneuver of a scenario with design = "auto" and write it out')
    dg.add_argument("scenario")
    _add_set(dg, "maneuver.speed=4")
    dg.add_argument(
        "-o", "--output", default=None, help="the completed scenario file (.toml) to write; default: print it"
    )


def _add_scene(sub) -> None:
    s = sub.add_parser("scene", help="write the generated MJCF of a scenario")
    s.add_argument("scenario", nargs="?", default="paper")
    _add_set(s)
    s.add_argument("--xml", required=True, help="output .xml path")
    s.add_argument("--drone", default=None)


def _add_track(sub) -> None:
    t = sub.add_parser("track", help="fly one drone on a test reference")
    t.add_argument("--drone", default=None)
    t.add_argument("--trajectory", choices=("hover", "step", "circle", "figure8"), default="figure8")
    t.add_argument("--speed", type=_POSITIVE, default=3.0, help="m/s (circle, figure8)")
    t.add_argument("--duration", type=_POSITIVE, default=None, help="s")
    t.add_argument("--out", required=True)


def _add_render(sub) -> None:
    rd = sub.add_parser("render", help="run a scenario and write a video off-screen")
    rd.add_argument("scenario", nargs="?", default="paper")
    _add_set(rd)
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


def _add_view(sub) -> None:
    vw = sub.add_parser("view", help="write a run's interactive 3-D replay (one HTML file that opens offline)")
    vw.add_argument("run_dir")
    vw.add_argument("-o", "--output", default=None, help="HTML file (default: RUN_DIR/view.html)")


def _add_export(sub) -> None:
    ex = sub.add_parser("export", help="hand a run's maneuver to a real fleet")
    ex.add_argument(
        "format",
        choices=("crazyswarm",),
        help="crazyswarm: Crazyswarm2's piecewise polynomials, crazyflies.yaml and fly.py",
    )
    ex.add_argument("run_dir")
    ex.add_argument("--out", required=True, help="output folder")


def _add_plot(sub) -> None:
    pl = sub.add_parser("plot", help="draw the figures of a run")
    pl.add_argument("run_dir")
    pl.add_argument("-o", "--out", default=None, help="figure folder (default: RUN_DIR/figures)")


def _add_sweep(sub) -> None:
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


def _add_bench(sub) -> None:
    from .bench import BENCHMARKS  # names only: a benchmark's module is imported when it runs

    b = sub.add_parser("bench", help=f"benchmarks ({', '.join(BENCHMARKS)})")
    b.add_argument("what", choices=tuple(BENCHMARKS))


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm`` parser: every subcommand, in the order ``swarm --help`` lists them."""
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
    for add in (
        _add_check,
        _add_run,
        _add_design,
        _add_scene,
        _add_track,
        _add_render,
        _add_view,
        _add_export,
        _add_plot,
        _add_sweep,
        _add_bench,
    ):
        add(sub)
    return p
