"""Off-screen rendering and figures. MUJOCO_GL is fixed when MuJoCo is imported: a frame of each
back-end is drawn in a subprocess, and each video by the worker process the renderer spawns."""

import io
import json
import os
import subprocess
import sys
from contextlib import contextmanager, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from swarm.cli import main
from swarm.media.gl import _probe

ROOT = Path(__file__).resolve().parent.parent

FRAME = """
import mujoco, numpy as np
from swarm import scenario
from swarm.world.scene import build_scene
from swarm.build import start_positions
sc = scenario.load("paper")
s = build_scene(sc.corridor, sc.drone, start_positions(sc))
d = mujoco.MjData(s.model); mujoco.mj_forward(s.model, d)
r = mujoco.Renderer(s.model, 90, 160); r.update_scene(d, camera="chase"); img = r.render()
print(float(img.std()), img.shape)
"""


@pytest.mark.render
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_backend_renders_a_frame_that_is_not_blank(backend):
    if not _probe(backend):
        pytest.skip(f"{backend} is not available on this machine")
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    out = subprocess.run([sys.executable, "-c", FRAME], env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    std = float(out.stdout.split()[0])
    assert std > 5.0  # a corridor, not a uniform colour


@contextmanager
def _gl_env():
    """Choosing the back-end sets MUJOCO_GL and PYOPENGL_PLATFORM in this process (a video's frames
    are drawn by a worker process it spawns, which reads them): put back afterwards."""
    with pytest.MonkeyPatch.context() as mp:
        for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
            mp.setenv(var, os.environ.get(var, ""))
        yield


def _render_cli(out: Path, *args: str, stdout: bool = False):
    """`swarm render -o OUT ARGS`; its frames (and what it printed)."""
    printed = io.StringIO()
    with _gl_env(), redirect_stdout(printed):
        rc = main(["render", "-o", str(out), *args])
    assert rc == 0
    import imageio.v3 as iio
    return (iio.imread(out), printed.getvalue()) if stdout else iio.imread(out)


def _render_api(out: Path, name: str, **options):
    """render_scenario(NAME, OUT, **options): (frames, its result with ``visibility``)."""
    from swarm import scenario
    from swarm.build import make_sim
    from swarm.media.gl import select_gl
    from swarm.media.render import render_scenario

    with _gl_env():
        select_gl("auto")
        res = render_scenario(scenario.load(name), out, make_sim=make_sim, progress=False, **options)
    import imageio.v3 as iio
    return iio.imread(out), res


def _wall_boxes(name: str) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """(lo, hi, name) of the scenario's walls: each passage wall's whole slab (its pieces may be
    prisms), and the box geoms of the side walls and ceiling."""
    import mujoco
    from swarm import scenario
    from swarm.build import start_positions
    from swarm.world.scene import build_scene
    sc = scenario.load(name)
    c = sc.corridor
    m = build_scene(c, sc.drone, start_positions(sc)).model
    slabs = [(np.array([w.x - w.thickness / 2, -c.width / 2, 0.0]), np.array([w.x + w.thickness / 2, c.width / 2, c.height]),
              w.name) for w in c.walls]
    return slabs + [(m.geom_pos[g] - m.geom_size[g], m.geom_pos[g] + m.geom_size[g], m.geom(g).name)
                    for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                    and m.geom(g).name.startswith("corridor:")]


@pytest.mark.render
def test_short_render_has_exact_frames_and_a_late_start_frames_as_the_whole(tmp_path):
    size = ("--fps", "10", "--width", "160", "--height", "96")
    whole, out = _render_cli(tmp_path / "v.mp4", "--start", "5", "--duration", "1.0", *size, stdout=True)
    assert whole.shape == (10, 96, 160, 3)  # duration x fps frames of the requested size
    assert not list(tmp_path.glob(".v.*"))  # no temporary left behind
    assert "chase: drones visible in" in out and "bounding box in frame" in out  # the visibility report
    # --start flies the skipped seconds: the clip's cameras and pictures are the longer clip's
    late = _render_cli(tmp_path / "late.mp4", "--start", "5.6", "--duration", "0.4", *size).astype(float)
    assert late.shape == (4, 96, 160, 3)
    same, before = np.abs(late - whole[6:]).mean(), np.abs(late - whole[2:6]).mean()
    assert same < 2.0 and before > 3 * same, (same, before)  # (each encoded on its own)


@pytest.mark.render
def test_grid_render_tiles_four_views_and_a_legend(tmp_path):
    frames = _render_cli(tmp_path / "g.mp4", "--duration", "0.3", "--fps", "10", "--camera", "grid",
                         "--width", "320", "--height", "180")
    assert frames.shape == (3, 180, 320, 3)
    f = frames[-1].astype(float)
    tiles = [f[:90, :160], f[:90, 160:], f[90:, :160], f[90:, 160:]]  # chase, opening, side, top
    assert all(t.std() > 5.0 for t in tiles)  # four camera views, none blank
    assert min(np.abs(a - b).mean() for k, a in enumerate(tiles) for b in tiles[k + 1:]) > 5.0  # four views
    band = tiles[3][:14]  # the legend along the top view's upper edge: its first line is the leaders' red
    assert ((band[..., 0] > 150) & (band[..., 1] < 120)).sum() > 20


# The paper demo's walls are crossed between 5.75 and 17.25 s of video (paper time + 3 s); the
# chase camera follows about 3 s behind and passes each wall then. One clip per camera covers
# every wall, from before the first crossing to after the camera has passed the last wall.
AROUND_THE_WALLS = dict(start=5.0, duration=14.4, fps=5, width=640, height=360, measure_every=1)
FLAT_STD = 12.0  # a frame whose pixels' standard deviation (all channels) is below this is one flat colour


@pytest.mark.render
@pytest.mark.parametrize("camera", ["chase", "opening"])
def test_paper_demo_never_loses_a_drone_around_the_walls(tmp_path, camera):
    frames, res = _render_api(tmp_path / f"{camera}.mp4", "paper", camera=camera, **AROUND_THE_WALLS)
    vis = res["visibility"][camera]
    t = AROUND_THE_WALLS["start"] + np.arange(len(frames)) / AROUND_THE_WALLS["fps"]
    assert len(vis.measured) == len(frames)  # every frame measured
    share = vis.drone_share()
    hidden = t[vis.measured[(vis.pixels < vis.min_pixels).any(axis=1)]]
    assert share.min() >= 0.99, f"drone visibility {np.round(share, 3)}; a drone hidden at t = {hidden} s"
    std = frames.reshape(len(frames), -1).std(axis=1)
    assert std.min() >= FLAT_STD, f"flat frames at t = {t[std < FLAT_STD]} s"
    inside = [(round(float(t[k]), 2), name) for k, c in enumerate(vis.camera) for lo, hi, name in _wall_boxes("paper")
              if ((c > lo) & (c < hi)).all()]
    assert not inside, f"camera inside a wall: {inside}"


@pytest.mark.render
def test_swarm70_stays_inside_every_chase_frame(tmp_path):
    # the lattice crosses its window between t = 6.5 and 12.5 s; the chase camera passes it after
    frames, res = _render_api(tmp_path / "s70.mp4", "swarm70", start=5.0, duration=11.0, fps=4, width=320, height=180,
                              measure_every=0)
    vis = res["visibility"]["chase"]
    assert len(vis.bbox_inside) == len(frames) == 44
    assert vis.bbox_inside.all(), f"bounding box outside the frame at frames {np.flatnonzero(~vis.bbox_inside)}"


@pytest.mark.parametrize("size, camera, suffix", [(("641", "360"), "chase", "mp4"), (("640", "361"), "grid", "gif")])
def test_odd_size_that_cannot_be_encoded_exits_2(tmp_path, capsys, size, camera, suffix):
    out = tmp_path / f"x.{suffix}"
    rc = main(["render", "-o", str(out), "--width", size[0], "--height", size[1], "--camera", camera,
               "--duration", "0.1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "even width and height" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_gl_back_ends_are_probed_once_per_process(monkeypatch):
    """Choosing the back-end tries each in a child process (0.5 s); a session's second video (or a
    second choice) asks no child again, whatever the first found."""
    import subprocess as sp

    from swarm.media import gl

    calls = []
    run = sp.run
    monkeypatch.setattr(gl.subprocess, "run", lambda *a, **k: calls.append(a) or run(*a, **k))
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM"):
        monkeypatch.setenv(var, os.environ.get(var, ""))  # restored after the test: select_gl sets them
    gl._probe.cache_clear()
    outcomes = []
    for _ in range(2):
        try:
            outcomes.append(gl.select_gl("auto"))
        except gl.GLError as exc:
            outcomes.append(str(exc))
        outcomes.append(len(calls))
    assert outcomes[1] >= 1 and outcomes[3] == outcomes[1] and outcomes[0] == outcomes[2]


def test_unknown_camera_exits_2(tmp_path, capsys):
    rc = main(["render", "--camera", "fisheye", "-o", str(tmp_path / "x.mp4"), "--duration", "0.1"])
    assert rc == 2
    assert "fisheye" in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()


def test_interrupted_write_leaves_no_file(tmp_path):
    from swarm.io import atomic_path
    final = tmp_path / "video.mp4"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(final) as tmp:
            tmp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert not final.exists() and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_plot_writes_every_figure(tmp_path):
    from swarm.media.plots import FIGURES
    # a short physics run of the paper scenario
    assert main(["run", "--out", str(tmp_path / "run"), "--quiet"]) in (0, 1)
    assert main(["plot", str(tmp_path / "run"), "-o", str(tmp_path / "fig")]) == 0
    for f in FIGURES:
        p = tmp_path / "fig" / f
        assert p.is_file() and p.stat().st_size > 10_000


@pytest.mark.render
def test_interrupted_render_leaves_no_file(tmp_path):
    import signal
    import time
    out = tmp_path / "v.mp4"
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "render", "-o", str(out), "--duration", "20",
                          "--width", "320", "--height", "180"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and not list(tmp_path.glob(".v.*")):  # wait until the video is being written
        time.sleep(0.2)
    assert list(tmp_path.glob(".v.*")), "the render never started writing"
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    time.sleep(0.5)
    assert p.returncode != 0
    assert not out.exists()
    assert not list(tmp_path.iterdir())  # no temporary either


def test_plot_planner_only_run(tmp_path):
    assert main(["run", "--planner-only", "--out", str(tmp_path), "--quiet"]) == 0
    assert main(["plot", str(tmp_path)]) == 0
    for f in ("trajectories.png", "tracking_errors.png", "control_inputs.png"):
        assert (tmp_path / "figures" / f).stat().st_size > 10_000


def test_graph_arrows_point_from_neighbour_to_follower():
    from swarm.media.render import graph_segments
    pos = np.array([[0.0, 0, 2], [6, 0, 2], [3, 4, 2], [3, 4, 8]])
    top = np.array([0.0, 0, -1])  # the top camera looks down
    segs = graph_segments(pos, [(2, 0), (2, 1), (2, 3)], top)
    # each edge's line, and a two-wing head on the two edges not seen end-on (2-3 is vertical)
    assert segs.shape == (3 + 2 * 2, 2, 3)
    np.testing.assert_allclose(segs[0], [pos[0], pos[2]])
    u = (pos[2] - pos[0]) / 5.0
    tip = pos[2] - 0.5 * u
    for wing in segs[1:3]:
        np.testing.assert_allclose(wing[0], tip)  # the head sits at follower 2, outside its halo
        back = wing[1] - tip
        assert np.dot(back, u) == pytest.approx(-0.7)  # swept back toward the neighbour
        assert np.dot(back, top) == pytest.approx(0.0, abs=1e-12)  # in the image plane
    assert np.allclose(segs[1, 1] + segs[2, 1], 2 * (tip - 0.7 * u))  # wings symmetric about the edge
    np.testing.assert_allclose(segs[-1], [pos[3], pos[2]])  # end-on edge: the line alone
    shifted = graph_segments(pos + [10.0, -3, 1], [(2, 0), (2, 1), (2, 3)], top)
    np.testing.assert_allclose(shifted, segs + [10.0, -3, 1])  # translation invariant


# ---------------------------------------------------------------- camera geometry (no GL)

def test_framing_distance_fits_the_box_in_the_central_share():
    from swarm.media.camera import FOVY, Pose, direction, framing_distance, project
    ty = np.tan(np.radians(FOVY) / 2)
    # looking along +x (right = -y): points at y = +-a, the closed form a / (fill tan(fovx/2))
    pts = np.array([[0.0, 3.0, 0.0], [0.0, -3.0, 0.0]])
    d = framing_distance(pts, np.zeros(3), 0.0, 0.0, 16 / 9, 0.8)
    assert d == pytest.approx(3.0 / (0.8 * ty * 16 / 9))
    rng = np.random.default_rng(0)
    for _ in range(50):  # any box, any direction: the farthest corner lands on the share's edge
        lo = rng.uniform(-20, 0, 3)
        box = lo + rng.uniform(0, 15, 3) * np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        az, el, fill = rng.uniform(0, 360), rng.uniform(-80, 0), rng.uniform(0.4, 0.9)
        fwd, up, right = direction(az, el)
        np.testing.assert_allclose([fwd @ up, np.linalg.norm(fwd), np.linalg.norm(up)], [0, 1, 1], atol=1e-12)
        np.testing.assert_allclose(right, np.cross(fwd, up), atol=1e-12)  # right-handed: x right, y up, z back
        c = box.mean(axis=0)
        d = framing_distance(box, c, az, el, 16 / 9, fill, z_min=0.1)
        xy, depth = project(box, Pose(c, d, az, el, c - d * direction(az, el)[0]), 16 / 9)
        assert (depth > 0).all() and np.abs(xy).max() == pytest.approx(fill, rel=1e-9)


def test_keep_out_moves_the_camera_to_the_nearer_face():
    from swarm.media.camera import Box, keep_out
    wall = Box("w", np.array([22.35, -10, 0]), np.array([22.65, 10, 11]), axis=0)
    np.testing.assert_allclose(keep_out([22.4, 0, 5], [wall], 0.4), [21.95, 0, 5])
    np.testing.assert_allclose(keep_out([22.7, 0, 5], [wall], 0.4), [23.05, 0, 5])
    np.testing.assert_allclose(keep_out([22.4, -10.3, 5], [wall], 0.4), [21.95, -10.3, 5])  # within the margin
    np.testing.assert_allclose(keep_out([20.0, 0, 5], [wall], 0.4), [20.0, 0, 5])  # clear of it


def test_a_wall_between_camera_and_a_drone_is_see_through():
    from swarm.media.camera import Box, SeeThrough, segments_hit_box
    wall = Box("w", np.array([22.35, -10, 0]), np.array([22.65, 10, 11]), axis=0)
    cam = np.array([10.0, -5, 8])
    drones = np.array([[20.0, 0, 3], [25.0, 0, 3], [18.0, 30, 3]])
    assert segments_hit_box(cam, drones, wall.lo, wall.hi).tolist() == [False, True, False]
    see = SeeThrough([wall], ["chase"])
    still = np.zeros((1, 3))
    assert not see.update("chase", cam, drones[:1], still, 0.1)[0]
    assert see.update("chase", cam, drones[:1], np.array([[10.0, 0, 0]]), 0.1)[0]  # beyond the wall in 0.4 s
    assert see.update("chase", cam, drones[:1], still, 0.1)[0]  # held for half a second
    for _ in range(5):
        clear = see.update("chase", cam, drones[:1], still, 0.1)[0]
    assert not clear


def test_opening_view_during_each_crossing_chase_between():
    from swarm.media.camera import Director, Opening3
    slit = Opening3("slit-wall", 22.5, np.array([[22.5, -7, 0.9], [22.5, 7, 0.9], [22.5, 7, 2.1], [22.5, -7, 2.1]]))
    d = Director(("opening",), 16 / 9, [], [slit])
    vel = np.tile([6.0, 0, 0], (4, 1))
    shape = np.array([[6.0, 0, 1.5], [0, 0, 1.5], [0, 6, 1.5], [0, -6, 1.5]])
    for x, label in ((0.0, "chase"), (12.0, "opening: slit-wall"), (24.0, "opening: slit-wall"), (40.0, "chase")):
        pose, got = d.update(shape + [x, 0, 0], vel, 1 / 30)["opening"]
        assert got == label, x
        if label != "chase":
            assert pose.pos[0] >= 22.5 + Director.ANCHOR  # beyond the wall, looking back
            assert np.cos(np.radians(pose.azimuth)) < 0


@pytest.mark.render
def test_projection_matches_mujoco_segmentation(tmp_path):
    """The bounding-box measure projects with camera.project: each drone's pixels in MuJoCo's
    segmentation render sit where project() puts the drone (within 2.5 pixels at 640 x 360)."""
    code = """
from swarm.media.gl import select_gl
select_gl("auto")
import json, mujoco, numpy as np
from swarm import scenario
from swarm.media.camera import FOVY, Rig, VIEWS, bbox_corners, project
from swarm.world.scene import build_scene
from swarm.build import start_positions
sc = scenario.load("paper")
s = build_scene(sc.corridor, sc.drone, start_positions(sc))
m = s.model; m.vis.global_.fovy = FOVY
m.vis.quality.offsamples = 0  # multisampling would blend the segmentation's colour ids at every edge
for g, wall in s.wall_of_geom.items():  # the see-through sides would cover everything in segmentation
    if wall in ("left-wall", "right-wall", "ceiling"):
        m.geom_group[g] = 5
d = mujoco.MjData(m); mujoco.mj_forward(m, d)
pos = d.xpos[s.drone_bodies]
pose = Rig(VIEWS["chase"], 640 / 360).update(bbox_corners(pos), 0.1)
cam = mujoco.MjvCamera(); cam.type = mujoco.mjtCamera.mjCAMERA_FREE
cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = pose.lookat, pose.distance, pose.azimuth, pose.elevation
r = mujoco.Renderer(m, 360, 640); r.enable_segmentation_rendering(); r.update_scene(d, camera=cam)
seg = r.render()
owner = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), s.geom_drone[seg[..., 0]], -1)
got = [np.argwhere(owner == i).mean(axis=0)[::-1].tolist() for i in range(s.n_drones)]
xy = project(pos, pose, 640 / 360)[0]
want = np.stack([(1 + xy[:, 0]) * 320, (1 - xy[:, 1]) * 180], axis=1).tolist()
eyes = (np.array(r.scene.camera[0].pos) + np.array(r.scene.camera[1].pos)) / 2  # mono: the eyes' mean
print(json.dumps([got, want, eyes.tolist(), pose.pos.tolist()]))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    got, want, gl_pos, pos = json.loads(out.stdout.splitlines()[-1])
    np.testing.assert_allclose(gl_pos, pos, atol=1e-4)  # MuJoCo puts the camera where the pose says
    np.testing.assert_allclose(got, want, atol=2.5)
