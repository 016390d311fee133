"""Off-screen video of a scenario run (EGL or OSMesa), written with imageio.

``MUJOCO_GL`` must be set before ``mujoco`` is first imported: :func:`select_gl` does that
(``auto`` tries EGL, then OSMesa) and the CLI calls it before anything imports MuJoCo.
Frames show each drone with a halo (leaders red, followers blue) and a half-second trail, its
planner target as a ghost sphere, the neighbour graph (an arrow from each neighbour j to the
follower i that measures it, the directed graph of the paper's Fig. 3d), the openings' frames, and a text
overlay with time, maneuver phase and formation error. The video is written to a temporary
file and renamed at the end, so an interrupted render leaves nothing under the final name.

The cameras (:mod:`.camera`) frame the formation's bounding box, keep out of the walls and
look through a wall (drawn see-through) while it stands between them and a drone. What each
view showed is measured (:class:`Visibility`): every ``measure_every``-th frame is rendered
again with MuJoCo's segmentation (``Renderer.enable_segmentation_rendering``), the see-through
walls, overlays and sites left out, and a drone counts as visible with at least ``MIN_PIXELS``
pixels of its own geoms.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import signal
import sys
import time as _time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from ..errors import UsageError
from ..io import atomic_path
from ..progress import progress_bar
from ..threads import single_blas_thread
from .painter import Painter, graph_segments
from .visibility import MIN_PIXELS, Visibility, visibility_lines

if TYPE_CHECKING:
    from ..scenario import Scenario

__all__ = [
    "check_options",
    "graph_segments",
    "render_scenario",
    "visibility_lines",
    "Visibility",
    "CAMERAS",
    "GRID",
    "MIN_PIXELS",
]

CAMERAS = ("chase", "opening", "side", "top", "grid")
GRID = ("chase", "opening", "side", "top")  # the grid's tiles: left to right, top to bottom
MEASURES_PER_S = 3  # segmentation passes per second of video, by default (each costs about a frame)


@dataclass(frozen=True)
class _Job:
    """One video: the scenario and the drawing options, run in a fresh worker process."""

    sc: Scenario
    make_sim: Callable  # scenario -> SwarmSim (swarm.build.make_sim), run in the worker
    width: int
    height: int
    cams: tuple
    fast: bool
    fps: int
    path: str
    suffix: str
    start: float  # s from the run's start: frames before it are flown, not drawn
    measure_every: int  # segmentation pass every k-th drawn frame (0: none)


def check_options(output: Path, camera: str, width: int, height: int, fps: int, quality: str) -> None:
    """Refuse, with a UsageError naming the option, what cannot be rendered or encoded."""
    if camera not in CAMERAS:
        raise UsageError(f"--camera {camera!r}: choose one of {', '.join(CAMERAS)}")
    if quality not in ("fast", "high"):
        raise UsageError(f"--quality {quality!r}: choose fast or high")
    suffix = Path(output).suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise UsageError(f"{output}: the video must end in .mp4 or .gif")
    if width < 16 or height < 16 or width > 3840 or height > 2160 or fps < 1:
        raise UsageError(f"video size {width}x{height} at {fps} fps is out of range (16x16 .. 3840x2160, fps >= 1)")
    if (suffix == ".mp4" or camera == "grid") and (width % 2 or height % 2):
        why = "an mp4 (H.264 with 4:2:0 chroma)" if suffix == ".mp4" else "the grid (2 x 2 tiles)"
        raise UsageError(
            f"video size {width}x{height}: {why} needs an even width and height, "
            f"e.g. {width - width % 2}x{height - height % 2}"
        )


def render_scenario(
    sc,
    output: Path,
    *,
    make_sim: Callable,
    camera: str = "chase",
    width: int = 1280,
    height: int = 720,
    fps: int = 30,
    quality: str = "fast",
    duration: float | None = None,
    progress: bool = True,
    start: float = 0.0,
    measure_every: int | None = None,
) -> dict:
    """Run the scenario and write its video; returns frames, wall time, frames per second and
    ``visibility`` ({view: :class:`Visibility`}).

    ``make_sim``: builds the physics loop of a scenario (``swarm.build.make_sim``; a module-level
    function, so the worker process receives it); the video draws what that loop flies.

    ``start``, ``duration`` (s): draw only that window of the run (the physics flies from the
    beginning). ``measure_every``: the segmentation pass's stride in drawn frames (default:
    ``MEASURES_PER_S`` per second of video; 0: none).

    Each video is made by a worker process spawned for it: it runs the physics and draws every
    frame, so it owns a clean GL context (with MuJoCo 4.0.1 on Mesa's EGL, a second context in
    one process rendered 30x slower after ``Renderer.close()`` and sometimes crashed). This
    process shows the progress and cleans up. In the worker the physics runs in a thread one
    frame ahead of the drawing, which releases the GIL inside MuJoCo's GL calls.
    """

    check_options(output, camera, width, height, fps, quality)
    sc, n_frames = _window(sc, start, duration, fps)
    if measure_every is None:
        measure_every = max(1, int(round(fps / MEASURES_PER_S)))
    w, h = (width // 2, height // 2) if camera == "grid" else (width, height)
    ctx = mp.get_context("spawn")  # a fresh interpreter: MUJOCO_GL is read before mujoco loads
    reports = ctx.Queue()
    t0 = _time.perf_counter()
    with atomic_path(output) as tmp:
        job = _Job(
            sc=sc,
            make_sim=make_sim,
            width=w,
            height=h,
            cams=GRID if camera == "grid" else (camera,),
            fast=quality == "fast",
            fps=fps,
            path=str(tmp),
            suffix=output.suffix.lower(),
            start=start,
            measure_every=measure_every,
        )
        msg, t_first = _run_worker(ctx, reports, job, n_frames, t0, f"render {output.name}" if progress else None)
    wall = _time.perf_counter() - t0
    startup = (t_first - t0) if t_first is not None else 0.0  # spawn, imports, model, GL context, pre-roll
    return {
        "frames": n_frames,
        "wall_time_s": wall,
        "fps_rendered": n_frames / wall,
        "fps_steady": (n_frames - 1) / max(wall - startup, 1e-9),
        "startup_s": startup,
        "path": str(output),
        "visibility": msg,
        "measure_every": measure_every,
    }


def _window(sc: Scenario, start: float, duration: float | None, fps: int) -> tuple[Scenario, int]:
    """The scenario cut to end at ``start + duration`` s (at most its own duration) and the number
    of frames drawn from ``start`` on; a UsageError when the window holds no frame."""
    if not 0.0 <= start < sc.duration:
        raise UsageError(f"--start {start:g}: the run lasts {sc.duration:g} s")
    sc = replace(sc, duration=min(start + duration, sc.duration) if duration is not None else sc.duration)
    n_frames = int(round(sc.duration * fps)) - int(round(start * fps))
    if n_frames < 1:
        raise UsageError(f"--start {start:g} --duration {sc.duration - start:g} at {fps} fps gives no frame")
    return sc, n_frames


def _run_worker(ctx, reports, job: _Job, n_frames: int, t0: float, label: str | None) -> tuple[dict, float | None]:
    """Spawn the render worker (a process of ``ctx``) and wait for its ``reports``, showing its
    frames done under ``label`` (None: no progress); returns its views' visibility and when its
    first frame was drawn (perf_counter s, None if none was). The worker is terminated if this
    process is interrupted; a RuntimeError if it exits or fails without a result."""
    t_first = None
    worker = ctx.Process(target=_worker, args=(job, reports), daemon=True)
    worker.start()
    try:
        while True:
            try:
                msg = reports.get(timeout=1.0)
            except queue.Empty:
                if not worker.is_alive():
                    raise RuntimeError("render worker exited without a result") from None
                continue
            if isinstance(msg, int):  # frames done
                t_first = t_first or _time.perf_counter()
                if label is not None:
                    progress_bar(msg / n_frames, t0, label)
                continue
            break
        worker.join(timeout=60)
    except BaseException:
        worker.terminate()
        worker.join()
        raise
    if not isinstance(msg, dict):
        raise RuntimeError(f"render worker failed: {msg}")
    return msg, t_first


def _worker(job: _Job, reports) -> None:
    """Render process: fly the scenario, draw each frame, encode the video."""
    # terminate() sends SIGTERM: leave through the writer's close, which waits for ffmpeg, so no
    # encoder outlives the parent's clean-up of the temporary file
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    try:
        reports.put(_render_frames(job, reports))
    except BaseException as exc:  # report to the parent, which raises
        reports.put(f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")


def _render_frames(job: _Job, reports) -> dict:
    """Physics one frame ahead in a thread, drawing and encoding here; returns the views' Visibility."""
    # MuJoCo (and the world that imports it) only here, in the worker: MUJOCO_GL is settled
    # before it starts, and the parent never loads a GL context
    sim = job.make_sim(job.sc)
    painter = Painter(sim, job)
    n_total = int(round(job.sc.duration * job.fps))
    f0 = int(round(job.start * job.fps))  # frames before the window: flown and tracked, not drawn
    steps_per_frame = 1.0 / (job.fps * job.sc.rates.physics_dt)

    def advance(f: int) -> None:  # physics up to frame f's time
        while sim.step_count < round((f + 1) * steps_per_frame):
            sim.step()

    with _writer(job) as writer, single_blas_thread(), ThreadPoolExecutor(1) as physics:
        pending = physics.submit(advance, 0)
        for f in range(n_total):
            pending.result()
            snapshot = painter.snapshot()
            if f + 1 < n_total:  # the GL calls release the GIL: the next frame's physics runs meanwhile
                pending = physics.submit(advance, f + 1)
            shots = painter.track(snapshot[0])
            if f < f0:
                continue
            k = f - f0
            measure = job.measure_every > 0 and k % job.measure_every == 0
            pos, targets, t, err = snapshot
            writer.append_data(painter.frame(shots, pos, targets, t, err, measure=measure))
            if k % 10 == 0 or f == n_total - 1:
                reports.put(k + 1)
    return painter.visibility()


def _writer(job: _Job):
    if job.suffix == ".mp4":  # x264 shares the cores with the rasteriser: the fastest preset
        import imageio.v2 as imageio  # with the world, in the worker only

        return imageio.get_writer(
            job.path,
            format="FFMPEG",
            fps=job.fps,
            macro_block_size=1,
            codec="libx264",
            quality=7,
            output_params=["-preset", "ultrafast" if job.fast else "medium"],
        )
    return _GifWriter(Path(job.path), job.fps)


class _GifWriter:
    """GIF for embedding: frames quantised to a 64-colour palette, written by Pillow at the end."""

    def __init__(self, path: Path, fps: int):
        self.path, self.fps = path, fps
        self.frames: list[Image.Image] = []

    def __enter__(self):
        return self

    def append_data(self, frame: np.ndarray) -> None:
        self.frames.append(Image.fromarray(frame).quantize(colors=64, method=Image.Quantize.MEDIANCUT))

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None and self.frames:
            self.frames[0].save(
                self.path,
                format="GIF",
                save_all=True,
                append_images=self.frames[1:],
                duration=round(1000 / self.fps),
                loop=0,
                optimize=True,
            )
