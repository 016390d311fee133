"""``swarm bench render``: off-screen video of the paper scenario and of swarm1000 (GL chosen first)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from .. import build, scenario

__all__ = ["bench_render"]


def bench_render() -> None:
    from ..media.gl import select_gl

    gl = select_gl("auto")
    from ..media.render import render_scenario, visibility_lines  # after select_gl: it loads the world

    sc = scenario.load("paper")
    for w, h, quality in ((640, 360, "fast"), (1280, 720, "fast"), (640, 360, "high")):
        runs = _three_clips(render_scenario, sc, width=w, height=h, fps=30, quality=quality, duration=10.0)
        steady, mid = [r["fps_steady"] for r in runs], runs[1]
        print(
            f"render {quality} {w}x{h} ({gl}), 10 s clip: {steady[1]:.1f} frames/s steady, median of 3 "
            f"({steady[0]:.1f}-{steady[2]:.1f}; {mid['fps_rendered']:.1f} with the {mid['startup_s']:.1f} s worker "
            f"start-up; physics, encoding and visibility measure included)"
        )
    _large_swarm(render_scenario)
    for camera in ("chase", "opening"):  # the whole demo: its time, and what each view showed
        with tempfile.TemporaryDirectory() as d:
            res = render_scenario(
                sc,
                Path(d) / "demo.mp4",
                make_sim=build.make_sim,
                camera=camera,
                width=1280,
                height=720,
                fps=30,
                progress=False,
            )
        print(
            f"render whole paper demo, {camera}, 1280x720 30 fps ({res['frames']} frames): "
            f"{res['wall_time_s']:.1f} s wall"
        )
        for line in visibility_lines(res["visibility"], res["measure_every"]):
            print(f"  {line}")


def _three_clips(render_scenario, sc, **options) -> list[dict]:
    """Three clips of ``sc`` (this VM is noisy: the median of three), sorted by steady frames/s."""
    runs = []
    for _ in range(3):
        with tempfile.TemporaryDirectory() as d:
            runs.append(render_scenario(sc, Path(d) / "b.mp4", make_sim=build.make_sim, progress=False, **options))
    return sorted(runs, key=lambda r: r["fps_steady"])


def _large_swarm(render_scenario) -> None:
    """swarm1000 at 1280x720 through its slit (4 s from t = 8 s, flown from the start): the median
    of three clips' steady frames/s, every geom and the light overlay drawn."""
    runs = _three_clips(render_scenario, scenario.load("swarm1000"), duration=4.0, start=8.0)
    steady = [r["fps_steady"] for r in runs]
    print(
        f"render swarm1000 fast 1280x720, 4 s clip at the slit: {steady[1]:.2f} frames/s steady, median of 3 "
        f"({steady[0]:.2f}-{steady[2]:.2f}; start-up and the 8 s flown first: {runs[1]['startup_s']:.0f} s)"
    )
