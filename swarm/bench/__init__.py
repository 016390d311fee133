"""Benchmarks (commands, not tests): ``swarm bench planner|physics|run|render|design|sweep|startup|scale``.

One module per benchmark, imported when it runs: ``bench render`` must choose the GL back-end
before anything imports MuJoCo, which the world layer does at import. Each prints its figures
with the machine they were measured on.
"""

from __future__ import annotations

import importlib
import os
import platform

__all__ = ["cli_bench", "BENCHMARKS", "machine"]

# benchmark -> (module, function)
BENCHMARKS = {
    "planner": ("planner", "bench_planner"),
    "physics": ("physics", "bench_physics"),
    "run": ("run", "bench_run"),
    "render": ("render", "bench_render"),
    "design": ("design", "bench_design"),
    "sweep": ("sweep", "bench_sweep"),
    "startup": ("startup", "bench_startup"),
    "scale": ("scale", "bench_scale"),
}


def machine() -> str:
    """The CPU, its cores and the Python version, for the figures' caption."""
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def cli_bench(args) -> int:
    """``swarm bench WHAT``: run the benchmark ``args.what``; 0, or 2 for one not registered here."""
    if args.what not in BENCHMARKS:
        import sys

        print(
            f"swarm bench: error: {args.what}: no such benchmark here; choose one of {', '.join(BENCHMARKS)}",
            file=sys.stderr,
        )
        return 2
    module, function = BENCHMARKS[args.what]
    print(f"machine: {machine()}")
    getattr(importlib.import_module(f".{module}", __name__), function)()
    return 0
