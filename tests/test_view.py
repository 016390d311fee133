"""The 3-D replay (`swarm view`) and the live view: one offline HTML file, sizes, bad input, and
the page in headless Chromium (marked ``browser``; skipped without a browser)."""

from __future__ import annotations

import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import swarm
from swarm.cli import main
from swarm.errors import UsageError
from swarm.media.painter import halo_radii
from swarm.media.replay import DISPLAY_HZ, load_run
from swarm.media.view import LiveView, write_replay

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
        "--disable-background-networking", "--disable-component-update", "--no-first-run", "--disable-sync"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    assert main(["run", "paper", "--quiet", "--out", str(root / "paper")]) == 0
    assert main(["run", "paper", "--planner-only", "--quiet", "--out", str(root / "plan")]) == 0
    return root


@pytest.fixture(scope="module")
def paper_html(runs):
    t0 = time.perf_counter()
    out = write_replay(runs / "paper", runs / "paper.html")
    return out, time.perf_counter() - t0


def test_the_paper_replay_is_one_offline_file_under_10_mb_written_in_5_s(paper_html):
    out, wall = paper_html
    text = out.read_text()
    assert out.stat().st_size <= 10e6
    assert wall <= 5.0
    srcs = re.findall(r"<(?:script|link|img|iframe)[^>]*(?:src|href)\s*=\s*[\"']([^\"']+)", text, re.I)
    assert not [s for s in srcs if re.match(r"(https?:)?//", s)], srcs
    assert "__VISER_EMBED_DATA__" in text and "__SWARM_VIEW__" in text
    views = re.search(r"window.__SWARM_VIEW__=(\{.*?\});", text).group(1)
    for name in ("swarm", "top", "chase", "flat-slit", "single-file-window", "tilted-slot"):
        assert f'"{name}"' in views


def test_the_replay_is_decimated_to_the_display_rate(runs):
    r = load_run(runs / "paper")
    rate = 1.0 / np.median(np.diff(r.t))
    assert 20.0 <= rate <= DISPLAY_HZ + 1e-6
    assert r.pos.shape == (len(r.t), 7, 3) and r.quat.shape == (len(r.t), 7, 4)
    np.testing.assert_allclose(np.linalg.norm(r.quat, axis=2), 1.0, atol=1e-6)
    assert [v.passed for v in r.verdicts] == [True, True, True]
    assert set(r.phase) >= {"hold shape", "reshaping"}


def test_a_planner_only_run_shows_its_agents_as_targets(runs, tmp_path):
    r = load_run(runs / "plan")
    assert r.pos is None and r.targets.shape[1:] == (7, 3)
    # world coordinates: the paper's origin lifted by the altitude offset (3.5 m)
    assert 0.0 < r.targets[0, :, 2].min() < 12.0
    out = write_replay(runs / "plan", tmp_path / "plan.html")
    assert 0 < out.stat().st_size <= 10e6


def test_a_track_run_is_one_drone_and_its_reference(tmp_path):
    assert main(["track", "--trajectory", "hover", "--duration", "1", "--out", str(tmp_path / "t")]) == 0
    r = load_run(tmp_path / "t")
    assert r.kind == "track" and r.pos.shape[1] == 1 and r.targets.shape == r.pos.shape
    assert write_replay(tmp_path / "t", tmp_path / "t.html").stat().st_size > 0


def test_the_cli_path_gets_one_line_and_exit_2_for_bad_input(runs, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    shutil.copytree(runs / "paper", broken)
    data = (broken / "log.npz").read_bytes()
    (broken / "log.npz").write_bytes(data[: len(data) // 3])
    cases = [(empty, tmp_path / "a.html", "no log.npz"), (broken, tmp_path / "b.html", "log.npz: cannot be read"),
             (runs / "paper", tmp_path, "is a folder")]
    for run, out, reason in cases:
        with pytest.raises(UsageError, match=reason) as info:
            write_replay(run, out)
        assert "\n" not in str(info.value)
        assert not out.is_file() if out.suffix else True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken", "empty"]  # nothing half-written


def test_a_live_view_takes_the_next_port_when_its_port_is_taken(runs, capsys):
    r = load_run(runs / "paper")
    with LiveView(r, port=8300) as first, LiveView(r, port=first.server.get_port()) as second:
        assert second.url != first.url
        out = capsys.readouterr().out
        assert out.count("live view: http://127.0.0.1:") == 2 and second.url in out
        html = urllib.request.urlopen(second.url, timeout=10).read()
        assert b"<html" in html.lower()


def test_a_live_view_keeps_to_wall_clock_time(runs):
    r = load_run(runs / "paper")
    with LiveView(r, port=8320) as live:
        t0 = time.perf_counter()
        for k in range(16):  # 15 steps of 1/25 s: 0.6 s of flight
            live.observe(r.t[k], r.pos[k], r.quat[k], r.targets[k])
        wall = time.perf_counter() - t0
    assert wall == pytest.approx(r.t[15] - r.t[0], abs=0.15)


@pytest.mark.slow
def test_the_swarm70_replay_is_under_30_mb(tmp_path):
    assert main(["run", "swarm70", "--quiet", "--out", str(tmp_path / "s70")]) in (0, 1)
    out = write_replay(tmp_path / "s70", tmp_path / "s70.html")
    assert 1e6 < out.stat().st_size <= 30e6


def test_the_halos_scale_with_the_drone_and_stay_apart_in_the_lab():
    from swarm.world.drone import load_drone
    lab = swarm.load_scenario("lab")
    halo, ghost = halo_radii(load_drone(lab.drone).radius)
    assert (halo, ghost) == pytest.approx((2.5 * 0.0601, 0.0601), abs=1e-3)  # the Crazyflie: 6 cm radius
    assert 2 * halo < 0.36  # the lab's 0.36 m spacing: two halos side by side do not touch
    assert halo_radii(load_drone(swarm.load_scenario("paper").drone).radius) == (0.45, 0.12)
    with LiveView.for_scenario(lab, port=8390) as live:  # the 3-D view's halos: the same radius
        np.testing.assert_allclose(np.ptp(live.stage.halos.vertices, axis=0), 2 * halo, rtol=0.05)


def test_a_live_view_of_a_scenario_is_built_before_the_flight(capsys):
    sc = swarm.load_scenario("paper")
    with LiveView.for_scenario(sc, port=8360) as live:
        assert live.stage.drones is not None and live.replay.n == 7
        assert urllib.request.urlopen(live.url, timeout=10).status == 200
        port = live.server.get_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # closed on leaving the block: the port is free again


def test_ctrl_c_stops_a_flight_with_a_live_view_and_its_server(tmp_path):
    cmd = [sys.executable, "-c", "import sys; from swarm.cli import main; sys.exit(main())",
           "run", "paper", "--view", "8380", "--quiet", "--out", str(tmp_path / "run")]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    url = p.stdout.readline().split()[-1]
    assert url.startswith("http://127.0.0.1:")
    time.sleep(1.0)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 10.0
    assert not (tmp_path / "run").exists()  # nothing saved from a flight cut short
    with socket.socket() as s:
        s.bind(("127.0.0.1", int(url.rsplit(":", 1)[1])))


# ----------------------------------------------------------------------------- in a browser
HIDE_NOTES = ".mantine-Notifications-root{display:none !important}"  # viser's "software WebGL" note
HIDE_PANEL = """() => {
  let e = [...document.querySelectorAll("*")].find((n) => !n.childElementCount && n.textContent.trim() === "Connected");
  while (e && !["fixed", "absolute"].includes(getComputedStyle(e).position)) e = e.parentElement;
  if (e) e.style.display = "none";
  return !!e;
}"""  # the live view's control panel
THROUGH_SLIT = ([29.9, 3.6, 2.2], [20.9, -1.1, 1.5])  # eye, target (m): sees all seven drones at 3.75 s


def _browser():
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no {CHROMIUM} (apt-get install chromium)")
    sync = pytest.importorskip("playwright.sync_api", reason="no Playwright for Python (pip install playwright)")
    return sync.sync_playwright


def _blobs(png: bytes) -> tuple[list, list]:
    """Drones in a screenshot: centroids (row, column) px of the red and the blue blobs (pieces
    within 10 px of each other are one; at least 40 pixels), found by hue (the orange frames are not red);
    none in the bottom-left corner, where the live client draws its axes."""
    from io import BytesIO

    from PIL import Image
    from scipy import ndimage
    hsv = np.asarray(Image.open(BytesIO(png)).convert("HSV")).astype(int)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    coloured = (s > 40) & (v > 60)  # a halo lit from above is pale, the grey walls and floor are greyer
    out = []
    for mask in (coloured & ((h < 12) | (h > 245)), coloured & (h > 140) & (h < 172)):
        lab, _ = ndimage.label(ndimage.binary_dilation(mask, np.ones((11, 11))))  # a halo's shaded parts as one
        lab[~mask] = 0
        big = [k + 1 for k, size in enumerate(np.bincount(lab.ravel())[1:]) if size >= 40]
        found = ndimage.center_of_mass(mask, lab, big) if big else []
        out.append([(y, x) for y, x in found if not (y > mask.shape[0] - 80 and x < 80)])
    return out[0], out[1]


def _wait_for(page, what: str, until, timeout: float = 60.0):
    """Poll the page's expression ``what`` until ``until(value)``; software WebGL draws a frame a second or so."""
    t_end = time.perf_counter() + timeout
    while True:
        value = page.evaluate(what)
        if until(value) or time.perf_counter() > t_end:
            return value
        page.wait_for_timeout(100)


FRAMES = """() => new Promise((done) => {
  let left = 3;
  const next = () => (--left ? requestAnimationFrame(next) : done());
  requestAnimationFrame(next);
})"""  # three frames drawn: what the page was told is on screen


def _shot(page, settle_s: float = 0.0) -> bytes:
    """The canvas once the page has drawn three frames (after ``settle_s``: what a live server sent
    reaches the page first)."""
    page.wait_for_timeout(1000 * settle_s)
    page.evaluate(FRAMES)
    return page.locator("canvas").first.screenshot()


def _rows(blobs) -> np.ndarray:
    return np.array([c[0] for group in blobs for c in group])


@pytest.mark.browser
def test_the_replay_plays_in_a_browser_from_a_file(paper_html, runs):
    sync_playwright = _browser()
    out, _ = paper_html
    r = load_run(runs / "paper")
    frame = lambda t: float(r.t[np.searchsorted(r.t, t + 1e-9) - 1])  # noqa: E731  the frame shown at t
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 960, "height": 540})
        errors, remote = [], []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("request", lambda q: remote.append(q.url) if q.url.startswith("http") else None)
        page.goto(out.as_uri())
        page.wait_for_selector("#swarm-hud", timeout=20000)
        page.add_style_tag(content=HIDE_NOTES)
        assert _wait_for(page, "swarmView.seek(3.75)", bool)
        for layer in ("targets", "graph", "trails"):  # the halos alone carry the two colours
            page.evaluate(f"swarmView.layer('{layer}', false)")
        page.evaluate(f"swarmView.look({THROUGH_SLIT[0]}, {THROUGH_SLIT[1]})")
        shown = _wait_for(page, "swarmView.time()", lambda v: abs(v - frame(3.75)) < 0.006)
        assert shown == pytest.approx(frame(3.75), abs=0.006)  # the heads-up line's 2 decimals
        hud = _wait_for(page, "document.getElementById('swarm-hud').textContent", lambda s: "t =   3.7" in s)
        assert hud.startswith(f"paper   t = {frame(3.75):6.2f} s   hold shape   formation error 0.0")
        red, blue = _blobs(_shot(page))
        assert (len(red), len(blue)) == (4, 3), (red, blue)
        page.evaluate("swarmView.view('top')")
        at_slit = _blobs(_shot(page))
        page.evaluate("swarmView.seek(8.5)")
        shown = _wait_for(page, "swarmView.time()", lambda v: abs(v - frame(8.5)) < 0.006)
        assert shown == pytest.approx(frame(8.5), abs=0.006)
        at_window = _blobs(_shot(page))
        # from above, the flat slit's formation spans 12 m across; the window's single file one row
        assert len(at_window[0]) + len(at_window[1]) >= 6
        assert np.ptp(_rows(at_window)) < 0.15 * np.ptp(_rows(at_slit)), (at_slit, at_window)
        assert not page.evaluate("swarmView.playing()")
        before = page.evaluate("swarmView.time()")
        page.evaluate("swarmView.play()")
        assert _wait_for(page, "swarmView.time()", lambda v: v > before + 0.5) > before + 0.5
        assert page.evaluate("swarmView.playing()")
        browser.close()
    assert errors == [] and remote == []


def _feed(live: LiveView, r, stops: dict) -> threading.Thread:
    """Replay the recorded flight into ``live`` from a thread, as the physics loop would, holding
    at each stop's last frame (paper time, s) until its event is set."""
    def run():
        for k in range(len(r.t)):
            for t_stop, go in stops.items():
                if r.t[k] > t_stop >= r.t[k - 1]:
                    go.wait(120)
            live.observe(r.t[k], r.pos[k], r.quat[k], r.targets[k])
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


@pytest.mark.browser
def test_the_live_view_shows_the_flight_in_a_browser(runs):
    sync_playwright = _browser()
    r = load_run(runs / "paper")
    frame = lambda t: float(r.t[np.searchsorted(r.t, t + 1e-9) - 1])  # noqa: E731  the last frame at t
    stops = {3.75: threading.Event(), 8.5: threading.Event()}
    with LiveView.for_scenario(swarm.load_scenario("paper"), port=8340, speed=4.0) as live, \
            sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 960, "height": 540})
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(live.url)
        page.wait_for_selector("canvas", timeout=20000)
        page.add_style_tag(content=HIDE_NOTES)
        assert _wait_for(page, "document.body.textContent.includes('waiting for the first step')", bool)
        assert page.evaluate(HIDE_PANEL)  # the control panel's blue ticks are not drones
        for box in live.layers.values():  # the halos alone carry the two colours
            box.value = False
        assert not live.stage.ghosts.visible and not live.stage.graph.visible
        feeder = _feed(live, r, stops)
        text = _wait_for(page, "document.body.textContent", lambda s: f"t = {frame(3.75):.2f} s" in s)
        assert "hold shape" in text and "tracking error 0.0" in text
        for client in live.server.get_clients().values():
            client.camera.position, client.camera.look_at = THROUGH_SLIT
        red, blue = _blobs(_shot(page, settle_s=0.5))
        assert (len(red), len(blue)) == (4, 3), (red, blue)
        live.camera.value = "top"
        k = int(np.searchsorted(r.t, 3.75 + 1e-9)) - 1
        live.observe(r.t[k] + 1.0 / DISPLAY_HZ, r.pos[k], r.quat[k], r.targets[k])  # the follow camera moves
        at_slit = _blobs(_shot(page, settle_s=0.5))
        stops[3.75].set()
        assert _wait_for(page, "document.body.textContent", lambda s: f"t = {frame(8.5):.2f} s" in s)
        at_window = _blobs(_shot(page, settle_s=0.5))
        assert len(at_window[0]) + len(at_window[1]) >= 6
        assert np.ptp(_rows(at_window)) < 0.15 * np.ptp(_rows(at_slit)), (at_slit, at_window)
        stops[8.5].set()  # and on: the time advances
        assert _wait_for(page, "document.body.textContent", lambda s: re.search(r"t = (9|1\d)\.\d\d s", s))
        feeder.join(timeout=60)
        assert not feeder.is_alive()
        browser.close()
    assert errors == []
