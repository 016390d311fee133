"""Interactive 3-D view of a run in the browser, built on viser.

:func:`write_replay` writes one self-contained HTML file: viser's scene serializer records the
scene (:class:`.scene3d.Stage`) and every frame's poses with their times, and ``as_html()``
embeds the recording in viser's client, which ships inside the wheel (no CDN, no server: the
file opens from ``file://``). The client's playback bar gives play/pause, speed and scrubbing;
its time counts from the run's start, the heads-up line shows the paper time. A small page
script (:data:`PAGE_JS`) adds the heads-up line (time, maneuver phase, formation error), camera
presets (swarm, chase, top, each opening) and switches for the targets, the graph and the trails.

:class:`LiveView` serves the same scene on 127.0.0.1 while a flight is computed: the loop calls
:meth:`LiveView.observe` at each logged step, which poses the scene and sleeps to keep to wall-clock
time. Its controls are viser GUI widgets.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..io import atomic_path
from .painter import maneuver_phase
from .replay import DISPLAY_HZ, Replay, load_run, replay_from_result, replay_of_scenario
from .scene3d import Stage

__all__ = ["LiveView", "PAGE_JS", "replay_html", "view_command", "write_replay", "write_result_replay"]

HUD = "/hud"  # the scene node whose text is the heads-up line and whose position the chase camera follows
FOV = 1.0  # rad, viser's default vertical field of view (about 57 deg)

PAGE_JS = (Path(__file__).with_name("view.js")).read_text()


def _hud_text(r: Replay, k: int, contacts: int) -> str:
    err = "" if r.error is None else f"   {r.error_label} {r.error[k]:.3f} m"
    hits = f"   contacts {contacts}" if contacts else ""
    return f"t = {r.t[k]:6.2f} s   {r.phase[k]}{err}{hits}"


def _framing(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera (eye, target) in m that frames ``points`` (M, 3) from behind and above, 3/4 view."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1.0)
    direction = np.array([-1.0, -0.6, 0.5]) / np.linalg.norm([-1.0, -0.6, 0.5])
    return centre + direction * radius / np.tan(FOV / 2) * 1.2, centre


def _presets(r: Replay) -> dict:
    """Page data: camera presets (eye, target) and the offsets (m) from the swarm's centre of the
    two views that follow it ("chase": behind and above; "top": straight down, x to the right)."""
    pts = r.points()
    views = {"swarm": [p.tolist() for p in _framing(pts[0])]}
    if r.corridor is not None:
        for w in r.corridor.walls:
            for op in w.openings:
                views[op.name] = [[w.x + 9.0, op.y + 2.0, op.z + 2.0], [w.x - 2.0, op.y, op.z]]
    extent = max(float(np.max(np.ptp(pts, axis=1))), 1.0)
    drones = r.drones()
    across = max(float(np.median(np.ptp(drones[..., 1], axis=1))), 2.0)  # the formation's usual width, m
    top = across / (0.8 * 2 * np.tan(FOV / 2)) + 2.0  # that width spans 80 % of the picture's height
    return {
        "views": views,
        "follow": {"chase": [-(extent + 6.0), 0.0, 0.4 * extent + 2.0], "top": [0.0, -0.01 * top, top]},
    }


def _hud_position(r: Replay, k: int) -> np.ndarray:
    pts = r.points()[k]
    return np.array([pts[:, 0].mean(), pts[:, 1].mean(), pts[:, 2].max() + 1.0])


def _record(server, r: Replay):
    """Build the scene and record every frame, spaced by its time, in the server's serializer."""
    stage = Stage(server, r)
    eye, target = _framing(r.points()[0])
    server.initial_camera.position, server.initial_camera.look_at = tuple(eye), tuple(target)
    hud = server.scene.add_label(
        HUD, _hud_text(r, 0, 0), position=_hud_position(r, 0), anchor="bottom-center", visible=False
    )  # the page script shows its text as the heads-up line
    serializer = server.get_scene_serializer()
    for k in range(len(r.t)):
        if k:
            serializer.insert_sleep(float(r.t[k] - r.t[k - 1]))
        stage.show(k)
        hud.position = _hud_position(r, k)
        hud.text = _hud_text(r, k, stage.shown_contacts)
    return serializer


def replay_html(r: Replay) -> str:
    """The standalone HTML page (one string) of a replay."""
    import viser  # here: importing it costs about 0.5 s of every command's start

    with _quiet():  # viser prints a banner on start and a line on stop
        server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        page = _record(server, r).as_html(dark_mode=False)
    finally:
        with _quiet():
            server.stop()
    data = json.dumps({"name": r.name, "hud": HUD, "t0": float(r.t[0]), **_presets(r)})
    script = f"<script>window.__SWARM_VIEW__={data};{PAGE_JS}</script>"
    return page.replace("</body>", script + "</body>", 1)


def write_replay(run_dir: str | Path, out_html: str | Path | None = None) -> Path:
    """Write the run folder's 3-D replay as one HTML file (default ``RUN_DIR/view.html``); returns its path.

    Raises :class:`UsageError` for a folder without a run, a file that cannot be read, or an
    output path that is a folder. Nothing is left under the final name unless it is complete.
    """
    out = Path(out_html) if out_html is not None else Path(run_dir) / "view.html"
    _check_output(out)
    return _write(load_run(run_dir), out)


def write_result_replay(result, out_html: str | Path) -> Path:
    """Write the 3-D replay of a :class:`swarm.api.FlightResult` (``FlightResult.view``)."""
    out = Path(out_html)
    _check_output(out)
    return _write(replay_from_result(result), out)


def view_command(run_dir: str, output: str | None = None) -> Path:
    """``swarm view RUN_DIR [-o FILE.html]``: write the replay and return its path."""
    return write_replay(run_dir, output)


def _check_output(out: Path) -> None:
    if out.is_dir():
        raise UsageError(f"{out}: is a folder; give the replay's file name, e.g. {out / 'view.html'}")
    if out.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"{out}: the replay is a web page; give a name ending in .html")


def _write(r: Replay, out: Path) -> Path:
    text = replay_html(r)
    with atomic_path(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out


@contextlib.contextmanager
def _quiet():
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        yield


def _free_port(start: int = 8200) -> int:
    """A port on 127.0.0.1 nobody listens on (viser takes the next one itself when it is taken)."""
    import socket

    for port in range(start, start + 200):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                return port
            except OSError:
                continue
    raise UsageError(f"no free port in {start}..{start + 199} on 127.0.0.1")


class LiveView:
    """The run's scene served on 127.0.0.1 while it is flown, paced to real time.

    ``replay``: the run's static part (corridor, drone model, formation); its frames are not shown,
    :meth:`observe` poses the scene. ``port``: the port asked for; when it is taken the next free
    one is used, and the URL printed once says which. ``speed``: the pace, times real time. Use as
    a context manager (the server stops on leaving it, an exception or Ctrl-C included), or call
    :meth:`close`. The server's threads are daemons: they never keep the process alive.
    """

    def __init__(self, replay: Replay, port: int = 8080, speed: float = 1.0, stream=None, scenario=None):
        import viser

        if not 0 < port < 65536:
            raise UsageError(f"--view {port}: choose a port in 1..65535")
        if not speed > 0:
            raise UsageError(f"speed {speed:g}: give a positive factor of real time")
        self.replay, self.speed, self.scenario = replay, speed, scenario
        with _quiet():
            self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        try:
            self.url = f"http://127.0.0.1:{self.server.get_port()}"
            self.stage = Stage(self.server, replay)
            eye, target = _framing(replay.points()[0])
            self.server.initial_camera.position, self.server.initial_camera.look_at = tuple(eye), tuple(target)
            self.hud = self.server.gui.add_markdown("waiting for the first step")
            self._controls(_presets(replay))
        except BaseException:
            self.close()
            raise
        self._t0_wall: float | None = None
        self._t0_sim = 0.0
        self._last_shown = -np.inf
        taken = "" if self.server.get_port() == port else f" (port {port} is in use)"
        print(f"live view: {self.url}{taken}", file=stream or sys.stdout, flush=True)

    @classmethod
    def for_scenario(cls, sc, port: int = 8080, speed: float = 1.0, stream=None) -> LiveView:
        """The live view of a scenario about to be flown: its corridor, drone model and formation,
        before any step (``swarm run --view``, ``swarm.fly(sc, view=...)``)."""
        return cls(replay_of_scenario(sc), port=port, speed=speed, stream=stream, scenario=sc)

    def _controls(self, presets: dict) -> None:
        gui = self.server.gui
        self.views, self.follow = presets["views"], presets["follow"]
        self.camera = gui.add_dropdown("camera", tuple(self.views) + tuple(self.follow), initial_value="swarm")

        @self.camera.on_update
        def _(_event) -> None:
            if self.camera.value in self.views:
                eye, target = self.views[self.camera.value]
                for client in self.server.get_clients().values():
                    client.camera.position, client.camera.look_at = tuple(eye), tuple(target)

        self.layers = {}  # label: its checkbox
        for label, handle in (("targets", self.stage.ghosts), ("neighbour graph", self.stage.graph)):
            if handle is not None:
                box = self.layers[label] = gui.add_checkbox(f"show {label}", True)
                box.on_update(_visibility_toggle(handle, box))

    def observe(self, t: float, pos: np.ndarray, quat: np.ndarray, targets: np.ndarray) -> None:
        """Pose the scene at paper time ``t`` (s): drones at ``pos`` (N, 3) m with attitudes ``quat``
        (N, 4, MuJoCo w, x, y, z), ghosts at ``targets`` (N, 3) m. Sleeps until wall-clock time
        catches up with ``t`` (at ``speed`` times real time); poses at most :data:`DISPLAY_HZ` per second."""
        now = time.perf_counter()
        if self._t0_wall is None:
            self._t0_wall, self._t0_sim = now, t
        ahead = (t - self._t0_sim) / self.speed - (now - self._t0_wall)
        if ahead > 0:
            time.sleep(ahead)
        if t - self._last_shown < 1.0 / DISPLAY_HZ - 1e-9:
            return
        self._last_shown = t
        pos, quat, targets = (np.asarray(a, dtype=float) for a in (pos, quat, targets))
        self.stage.pose(pos, quat, targets)
        phase = "" if self.scenario is None else f"   {maneuver_phase(self.scenario, t)}"
        err = float(np.linalg.norm(pos - targets, axis=1).max())
        self.hud.content = f"**{self.replay.name}   t = {t:.2f} s**{phase}   tracking error {err:.3f} m"
        offset = self.follow.get(self.camera.value)
        if offset is not None:
            centre = np.array([*pos[:, :2].mean(axis=0), pos[:, 2].max()])
            for client in self.server.get_clients().values():
                client.camera.position, client.camera.look_at = tuple(centre + offset), tuple(centre)

    def close(self) -> None:
        """Stop the server (its threads end; the port is freed). Safe to call twice."""
        server = getattr(self, "server", None)
        self.server = None  # type: ignore[assignment]  # closed: no server
        if server is not None:
            with _quiet():
                server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _visibility_toggle(handle, box):
    """The callback that shows ``handle`` while ``box`` is ticked."""

    def toggle(_event) -> None:
        handle.visible = box.value

    return toggle
