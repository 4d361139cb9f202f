"""replay.html in headless Chromium from file://: the robot is drawn and the animation moves;
the playback bar pauses, scrubs and reads the time; the legend is a screen-space overlay; the
live viewer's page carries the same overlay.

Uses Debian's ``chromium`` (``make test`` installs it) driven by playwright, with no
browser download. Not skipped when Chromium is missing: the test fails and says how to get it.
``CC_UPDATE_SCREENSHOT=1`` refreshes the README's screenshot (docs/figures/viewer.png).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageChops

from constrained_control.viz.static import static_visualizer

from conftest import ROBOTS, ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not Path(CHROMIUM).exists():
        pytest.fail(
            "Debian chromium is not installed: run `make browser` (apt-get install chromium)"
        )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


def _shots(
    browser, html: Path, times_ms: list[int], tmp: Path
) -> tuple[list[Image.Image], list[str]]:
    page = browser.new_page(viewport={"width": 960, "height": 600})
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(html.as_uri())
    page.wait_for_function("window.constrained_control_ready === true", timeout=60000)
    images = []
    elapsed = 0
    for i, t in enumerate(times_ms):
        page.wait_for_timeout(t - elapsed)
        elapsed = t
        path = tmp / f"shot{i}.png"
        page.screenshot(path=str(path))
        images.append(Image.open(path).convert("RGB"))
    page.close()
    return images, requests


def _difference(a: Image.Image, b: Image.Image) -> float:
    """Fraction of pixels that differ by more than 16 levels in some channel."""
    d = np.asarray(ImageChops.difference(a, b)).max(axis=2)
    return float(np.mean(d > 16))


@pytest.fixture(scope="module")
def replay(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "constrained_control.cli",
            "simulate",
            str(ROBOTS / "two_link" / "paper_constant_layer.toml"),
            "--duration",
            "4",
            "--out",
            str(out),
            "--quiet",
        ],
        check=True,
        capture_output=True,
    )
    return out / "replay.html"


def test_replay_draws_the_robot_and_moves(browser, replay, tmp_path):
    empty = tmp_path / "empty.html"
    empty.write_text(static_visualizer().static_html())
    (blank,), _ = _shots(browser, empty, [800], tmp_path)
    page = browser.new_page(viewport={"width": 960, "height": 600})
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(replay.as_uri())
    page.wait_for_function("window.constrained_control_ready === true", timeout=60000)
    # it plays by itself (the clock runs from the page's load, so on a slow machine the 4 s run
    # may be over by the first frame) ...
    page.wait_for_function("window.cc_overlay.state().time > 0", timeout=20000)
    # ... and moves: from the start again, two times 1.8 s apart differ (the first frames are
    # taken once the animation's clock has passed each time, whatever the rendering speed)
    page.evaluate("window.cc_overlay.seek(0); if (!viewer.animator.playing) viewer.animator.play()")
    page.wait_for_function("window.cc_overlay.state().time >= 0.2", timeout=20000)
    first = _shot(page, tmp_path / "first.png")
    page.wait_for_function("window.cc_overlay.state().time >= 2.0", timeout=20000)
    later = _shot(page, tmp_path / "later.png")
    page.close()
    # the robot and the task are drawn: the page differs from the empty scene
    assert _difference(first, blank) > 0.02
    assert _difference(first, later) > 0.001
    # self-contained: nothing fetched but the file itself and inline data
    assert all(u.startswith(("file://", "data:", "blob:")) for u in requests), requests


ROBOT_POSE = """() => {
  const root = viewer.scene_tree.find(["meshcat", "robot"]);
  const out = [];
  (function walk(node) {
    node.object.updateMatrixWorld(true);
    out.push(Array.from(node.object.matrixWorld.elements));
    for (const k of Object.keys(node.children).sort()) walk(node.children[k]);
  })(root);
  return out;
}"""

SET_SLIDER = """(t) => {
  const s = document.getElementById("cc-time");
  s.value = String(t);
  s.dispatchEvent(new Event("input", {bubbles: true}));
  s.dispatchEvent(new Event("change", {bubbles: true}));
}"""

READOUT = re.compile(r"^t = (\d+\.\d\d) s / (\d+\.\d\d) s$")


def _open(browser, url: str, width: int = 960, height: int = 600):
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_function("window.constrained_control_ready === true", timeout=60000)
    return page


def _readout(page) -> tuple[float, float]:
    text = page.inner_text("#cc-readout")
    m = READOUT.match(text)
    assert m, text
    return float(m.group(1)), float(m.group(2))


def _shot(page, path: Path) -> Image.Image:
    """A screenshot once meshcat has rendered what changed (software WebGL can lag)."""
    page.wait_for_function("viewer.needs_render === false", timeout=20000)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    page.screenshot(path=str(path))
    return Image.open(path).convert("RGB")


def test_replay_controls_pause_scrub_and_read_the_time(browser, replay, tmp_path):
    page = _open(browser, replay.as_uri())
    page.wait_for_selector("#cc-controls", state="visible", timeout=20000)
    _, duration = _readout(page)
    assert duration == pytest.approx(4.0, abs=0.04)  # the 4 s run, in simulated seconds
    # pause (the replay starts playing; from t = 1 s it plays 3 s more, so it is still playing)
    page.evaluate(SET_SLIDER, 1.0)
    if page.evaluate("window.cc_overlay.state().playing"):
        page.click("#cc-play")
    state = page.evaluate("window.cc_overlay.state()")
    assert not state["playing"]
    assert "Play" in page.inner_text("#cc-play")
    # the pause holds the frame: two reads 0.8 s apart are equal
    t1, pose1, shot1 = _readout(page), page.evaluate(ROBOT_POSE), _shot(page, tmp_path / "a.png")
    page.wait_for_timeout(800)
    t2, pose2, shot2 = _readout(page), page.evaluate(ROBOT_POSE), _shot(page, tmp_path / "b.png")
    assert t1 == t2 and pose1 == pose2
    assert _difference(shot1, shot2) == 0.0
    # the slider moves the frame, and the readout shows the animator's time
    poses = {}
    for t in (0.5, 3.0, 2.5):
        page.evaluate(SET_SLIDER, t)
        page.wait_for_timeout(150)
        shown, _ = _readout(page)
        assert shown == pytest.approx(t, abs=0.006)
        assert page.evaluate("window.cc_overlay.state().time") == pytest.approx(t, abs=1e-9)
        poses[t] = page.evaluate(ROBOT_POSE)
    assert poses[0.5] != poses[3.0] and poses[3.0] != poses[2.5]
    assert not page.evaluate("window.cc_overlay.state().playing")  # scrubbing keeps it paused
    shot = _shot(page, tmp_path / "c.png")
    assert _difference(shot, shot2) > 0.001
    if os.environ.get("CC_UPDATE_SCREENSHOT"):
        # the README's screenshot is this frame (t = 2.5 s, paused)
        shot.save(ROOT / "docs" / "figures" / "viewer.png")
    # play resumes from the slider's time; the speed choice sets the animation's time scale
    page.select_option("#cc-speed", "2")
    assert page.evaluate("window.cc_overlay.state().speed") == 2.0
    page.click("#cc-play")
    assert page.evaluate("window.cc_overlay.state().playing")
    page.wait_for_function("window.cc_overlay.state().time > 2.7", timeout=10000)
    page.close()


def _legend_box(page) -> dict[str, float]:
    page.wait_for_selector("#cc-legend", state="visible", timeout=20000)
    return page.evaluate(
        "(() => { const r = document.getElementById('cc-legend').getBoundingClientRect();"
        " return {left: r.left, top: r.top, right: r.right, bottom: r.bottom,"
        " font: getComputedStyle(document.getElementById('cc-legend')).fontSize}; })()"
    )


def test_replay_legend_is_a_screen_overlay_and_desired_path_on_top(browser, replay):
    fonts = set()
    for width, height in ((960, 600), (480, 320)):
        page = _open(browser, replay.as_uri(), width, height)
        box = _legend_box(page)
        assert box["left"] >= 0 and box["top"] >= 0, box
        assert box["right"] <= width and box["bottom"] <= height, box
        fonts.add(box["font"])
        text = page.inner_text("#cc-legend")
        assert "50 N per m" in text and "constraint tip: cylinder" in text, text
        # no 3-D text label in the scene any more
        assert (
            page.evaluate("'label' in viewer.scene_tree.find(['meshcat', 'task']).children")
            is False
        )
        # the desired path: dashed (with the arc lengths three.js needs) and drawn on top
        desired = page.evaluate(
            """(() => { const o = viewer.scene_tree.find(
                 ['meshcat', 'task', 'desired_path', '0', '<object>']).object;
               return {type: o.material.type, depthTest: o.material.depthTest,
                       order: o.renderOrder, dist: !!o.geometry.attributes.lineDistance}; })()"""
        )
        assert desired == {
            "type": "LineDashedMaterial",
            "depthTest": False,
            "order": 10,
            "dist": True,
        }, desired
        page.close()
    assert fonts == {"12px"}  # the same size whatever the window


def test_live_viewer_page_has_the_overlay(browser, replay):
    from constrained_control.experiment import load_experiment
    from constrained_control.viz.replay import build_animation
    from constrained_control.viz.server import LoopbackServer

    log = dict(np.load(replay.parent / "log.npz"))
    exp = load_experiment(ROBOTS / "two_link" / "paper_constant_layer.toml", duration=4.0)
    scene = exp.scene()
    with LoopbackServer() as server:
        vis = server.visualizer()
        scene.draw(vis)
        vis.set_animation(build_animation(scene, vis, log), play=True, repetitions=1)
        page = browser.new_page(viewport={"width": 960, "height": 600})
        page.goto(server.web_url)
        box = _legend_box(page)
        assert box["right"] <= 960 and box["bottom"] <= 600, box
        assert "50 N per m" in page.inner_text("#cc-legend")
        page.wait_for_selector("#cc-controls", state="visible", timeout=20000)
        _, duration = _readout(page)
        assert duration == pytest.approx(4.0, abs=0.04)
        page.close()
