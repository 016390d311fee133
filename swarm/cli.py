"""swarm: fly a quadrotor swarm through narrow passages in formation (Fang & Xie's planner, MuJoCo physics).

``main(argv) -> int`` is the ``swarm`` command; tests call it directly. Exit status: 0 success, 1 the run completed but missed its success criteria, 2 bad input
(one line on stderr naming the problem, never a traceback).
The parser is built in ``swarm.cli_parser`` and the command bodies live in ``swarm.commands``; this
module maps each subcommand to its body and every refusal to one line. ``swarm.commands`` (and with
it numpy, numba, scipy and MuJoCo) is imported only once a subcommand runs: ``--help``,
``--version`` and usage errors answer in a tenth of a second.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable

from .cli_parser import build_parser as _parser  # docs/hooks/generated.py walks swarm.cli._parser()
from .errors import SwarmError
from .errors import one_line as _one_line
from .media.gl import GLError, without_gl

__all__ = ["main", "entry"]

_INPUT_ERRORS = (SwarmError, GLError, FileNotFoundError)  # every refusal the library makes, and a missing file


def main(argv: list[str] | None = None) -> int:
    """Run ``swarm ARGV`` (default: ``sys.argv[1:]``) and return its exit status (0, 1, 2 or 130 on Ctrl-C)."""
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
    except ImportError as exc:  # Ctrl-C while a C extension initialises: MuJoCo's "initialization failed"
        if not _from_an_interrupt(exc):
            raise
        print(f"{cmd}: interrupted", file=sys.stderr)
        return 130


def _from_an_interrupt(exc: BaseException | None) -> bool:
    """Whether a KeyboardInterrupt is in ``exc``'s chain of causes and contexts."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def entry() -> None:
    """The ``swarm`` console script: :func:`main`, then leave without the interpreter's teardown
    (0.27 s of a warm 1.9 s ``swarm run``: LLVM's, MuJoCo's and numpy's objects freed one by one).
    Every file a command writes is closed when it returns; stdout and stderr are flushed here.
    Only ``swarm render`` and ``swarm bench`` (its render figures) draw with OpenGL: any other
    command's processes, a sweep's workers too, load no GL back-end
    (:func:`swarm.media.gl.without_gl`; a live view and a replay are the browser's, figures
    matplotlib's). GLFW's import is 0.07 s, and it spawns a Python that reads its version."""
    if sys.argv[1:2] not in (["render"], ["bench"]):
        without_gl()
    try:
        rc = main()
    except SystemExit as exc:  # argparse's --help, --version and usage errors (it printed them)
        rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    except BrokenPipeError:  # the reader left (swarm scenarios | head): no traceback, as a pipe's writer does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        rc = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):  # a reader that left (swarm scenarios | head), a closed stream
            pass
    os._exit(rc)


def _command(name: str) -> Callable[..., int]:
    """``swarm.commands.cmd_NAME``, imported when the subcommand runs."""

    def run(args) -> int:
        with warnings.catch_warnings():  # a library's warning at import is not the input's numerical failure
            warnings.simplefilter("ignore")
            from . import commands

        return getattr(commands, f"cmd_{name}")(args)

    return run


_NAMES = ("scenarios", "check", "run", "design", "scene", "track", "render", "plot", "view", "export", "sweep", "bench")
_COMMANDS = {name: _command(name) for name in _NAMES}


def __getattr__(name: str):
    """``check_report`` (the ``--json`` report) and ``default_run_dir``, re-exported from
    ``swarm.commands`` on first use."""
    if name in ("check_report", "default_run_dir"):
        from . import commands

        return getattr(commands, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":  # pragma: no cover
    entry()
