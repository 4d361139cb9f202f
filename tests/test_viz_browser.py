"""replay.html in headless Chromium from file://: the robot is drawn and the animation moves.

Uses Debian's ``chromium`` (``make test`` installs it) driven by playwright, with no
browser download. Not skipped when Chromium is missing: the test fails and says how to get it.
"""

from __future__ import annotations

import os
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
    (first, later), requests = _shots(browser, replay, [300, 2500], tmp_path)
    # the robot and the task are drawn: the page differs from the empty scene
    assert _difference(first, blank) > 0.02
    # the animation moves: two times differ
    assert _difference(first, later) > 0.001
    # self-contained: nothing fetched but the file itself and inline data
    assert all(u.startswith(("file://", "data:", "blob:")) for u in requests), requests
    if os.environ.get("CC_UPDATE_SCREENSHOT"):
        # the README's screenshot is this test's picture: CC_UPDATE_SCREENSHOT=1 to refresh it
        later.save(ROOT / "docs" / "figures" / "viewer.png")
