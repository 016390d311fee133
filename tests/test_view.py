"""The 3-D replay (`swarm view`) and the live view: one offline HTML file, sizes, bad input, and
the page in headless Chromium (marked ``browser``; skipped without a browser)."""

from __future__ import annotations

import re
import shutil
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from swarm.cli import main
from swarm.errors import UsageError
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
    for name in ("swarm", "top", "flat-slit", "single-file-window", "tilted-slot"):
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


# ----------------------------------------------------------------------------- in a browser
def _browser():
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no {CHROMIUM} (apt-get install chromium)")
    sync = pytest.importorskip("playwright.sync_api", reason="no Playwright for Python (pip install playwright)")
    return sync.sync_playwright


def _blobs(png: bytes) -> tuple[int, int]:
    """Drone halos in a screenshot: (red blobs, blue blobs), connected regions of at least 25 pixels."""
    from io import BytesIO

    from PIL import Image
    from scipy import ndimage
    rgb = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    red = (r > 170) & (r - g > 60) & (r - b > 60)
    blue = (b > 170) & (b - r > 60) & (b - g > 30)
    count = lambda m: int(np.sum(np.bincount(ndimage.label(m)[0].ravel())[1:] >= 25))  # noqa: E731
    return count(red), count(blue)


def _seek(page, t_run: float) -> None:
    box = page.locator("input").first
    box.fill(f"{t_run:.3f}")
    box.press("Enter")
    page.wait_for_timeout(1500)


def _hud_time(page) -> float:
    return float(re.search(r"t =\s*(-?[\d.]+) s", page.locator("#swarm-hud").text_content()).group(1))


@pytest.mark.browser
def test_the_replay_plays_in_a_browser_from_a_file(paper_html, runs):
    sync_playwright = _browser()
    out, _ = paper_html
    t0 = load_run(runs / "paper").t[0]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 960, "height": 540})
        errors, remote = [], []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("request", lambda q: remote.append(q.url) if q.url.startswith("http") else None)
        page.goto(out.as_uri())
        page.wait_for_selector("#swarm-hud", timeout=20000)
        page.wait_for_timeout(2000)
        _seek(page, 3.75 - t0)
        page.locator("#swarm-bar button", has_text="flat-slit").click()
        for layer in ("targets", "graph", "trails"):  # the halos alone carry the two colours
            page.locator("#swarm-bar button", has_text=layer).click()
        page.wait_for_timeout(1500)
        assert abs(_hud_time(page) - 3.75) < 0.05
        at_slit = page.screenshot()
        red, blue = _blobs(at_slit)
        assert (red, blue) == (4, 3), (red, blue)
        _seek(page, 8.5 - t0)
        at_window = page.screenshot()
        assert np.mean(np.asarray(at_window) != np.asarray(at_slit)) > 0 and at_window != at_slit
        before = _hud_time(page)
        page.locator("button").filter(has=page.locator("svg")).first.click()  # the playback bar's play
        page.wait_for_timeout(1500)
        assert _hud_time(page) > before + 0.3
        browser.close()
    assert errors == [] and remote == []


@pytest.mark.browser
def test_the_live_view_shows_the_flight_in_a_browser(runs):
    sync_playwright = _browser()
    r = load_run(runs / "paper")
    with LiveView(r, port=8340) as live, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 960, "height": 540})
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(live.url)
        page.wait_for_timeout(3000)
        k = int(np.argmin(np.abs(r.t - 3.75)))
        live.observe(r.t[k], r.pos[k], r.quat[k], r.targets[k])
        page.get_by_text("view: flat-slit").click()
        page.wait_for_timeout(1500)
        first = page.screenshot()
        red, blue = _blobs(first)
        assert red >= 3 and blue >= 2, (red, blue)
        k2 = int(np.argmin(np.abs(r.t - 8.5)))
        live.observe(r.t[k2], r.pos[k2], r.quat[k2], r.targets[k2])
        page.wait_for_timeout(1500)
        assert page.screenshot() != first
        assert "8.50" in page.content() or "8.5" in page.content()
        browser.close()
    assert errors == []
