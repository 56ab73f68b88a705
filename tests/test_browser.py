"""The viewer page in headless Chromium (Debian's ``chromium`` driven by Playwright): a frame
appears, the time slider changes the frame and its overlay, the colour map changes the pixels,
dragging orbits the camera, the URL reopens the same view, and playback is rendered ahead.

Skipped only where /usr/bin/chromium is missing and CI is not set (``make test`` installs it).
"""

from __future__ import annotations

import base64
import io
import os
import re

import imageio.v3 as iio
import numpy as np
import pytest

import tspvol
from tspvol.server import create_app, running

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
STEPS = 4
TIMEOUT_MS = 15_000

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} is missing under CI: 'make browser' installs it", pytrace=False)
    pytest.skip(f"{CHROMIUM} is missing ('make browser' installs Debian's chromium)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402  (after the skip)


@pytest.fixture(scope="module")
def url():
    data = tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=STEPS)
    tree = tspvol.build(data, brick=16, progress=False)
    times = [0.25 * t for t in range(STEPS)]  # physical time, shown beside the step
    with running(create_app(tree, data=data, title="tiny shock", times=times)) as address:
        yield address


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=FLAGS,
            headless=True, viewport={"width": 1000, "height": 800})
        yield context
        context.close()


def canvas_pixels(page) -> np.ndarray:
    """The frame canvas's own pixels (not the overlay drawn over it), as RGB."""
    data_url = page.evaluate("document.getElementById('frame').toDataURL('image/png')")
    return iio.imread(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1])))[..., :3].astype(int)


def wait_for_frame(page, condition: str, after: int) -> None:
    """Waits until more than ``after`` frames were shown and the canvas satisfies ``condition``."""
    page.wait_for_function(
        f"(() => {{ const c = document.getElementById('frame'); "
        f"return Number(document.body.dataset.frames || 0) > {after} && ({condition}); }})()",
        timeout=TIMEOUT_MS)


def frames(page) -> int:
    return int(page.evaluate("Number(document.body.dataset.frames || 0)"))


def test_viewer_in_chromium(browser, url, tmp_path):
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url + "?w=160&h=128&tt=0.01")

    # a frame appears, and it is not blank
    wait_for_frame(page, "c.dataset.t === '0'", 0)
    first = canvas_pixels(page)
    assert first.shape == (128, 160, 3)
    lit = first.max(axis=2) > 20
    assert 0.05 < lit.mean() < 0.95 and first.std() > 10
    overlay = page.inner_text("#overlay")
    assert "step 0 / 3" in overlay and re.search(r"items MEAN \d+ +DATA [1-9]\d* +skipped \d+", overlay), overlay

    # the time slider: frame and overlay change
    n = frames(page)
    page.focus("#time")
    page.keyboard.press("End")
    wait_for_frame(page, "c.dataset.t === '3'", n)
    last = canvas_pixels(page)
    assert np.abs(last - first).mean() > 1  # the shock has moved
    overlay_3 = page.inner_text("#overlay")
    assert "step 3 / 3" in overlay_3 and overlay_3 != overlay
    assert re.fullmatch(r"step 3 / 3\s+time 0\.75", page.inner_text("#step-label"))
    assert re.search(r"step 3 / 3\s+time 0\.75\s", overlay_3)

    # scrubbing back with a still camera reuses images
    n = frames(page)
    page.keyboard.press("ArrowLeft")
    wait_for_frame(page, "c.dataset.t === '2'", n)
    assert re.search(r"images reused [1-9]", page.inner_text("#ov-reuse"))

    # the colour map: gray makes every pixel grey, which viridis does not
    assert np.abs(last[..., 0] - last[..., 1]).max() > 40
    n = frames(page)
    page.select_option("#cmap", "gray")
    wait_for_frame(page, "c.dataset.cmap === 'gray'", n)
    grey = canvas_pixels(page)
    assert np.abs(grey[..., 0] - grey[..., 1]).max() <= 12  # JPEG chroma noise only
    assert np.abs(grey - last).mean() > 3
    page.wait_for_selector("#notice:not([hidden])", timeout=TIMEOUT_MS)
    assert "transfer function changed" in page.inner_text("#notice")

    # the opacity editor: a double-click adds a control point, which the next frame uses
    n = frames(page)
    page.dblclick("#opacity", position={"x": 170, "y": 40})
    wait_for_frame(page, "(window.tspvolViewer.query.match(/op=([^&]*)/)[1].split('%2C').length === 3)", n)
    assert page.inner_text("#notice").startswith("transfer function changed")
    raised = canvas_pixels(page)
    assert np.abs(raised - grey).mean() > 1  # more opaque in the middle of the range

    # dragging orbits the camera: previews while moving, full size when released
    box = page.locator("#frame").bounding_box()
    n = frames(page)
    page.mouse.move(box["x"] + 80, box["y"] + 64)
    page.mouse.down()
    page.mouse.move(box["x"] + 130, box["y"] + 74, steps=4)
    page.mouse.up()
    wait_for_frame(page, "c.dataset.preview === '0'", n + 1)
    turned = canvas_pixels(page)
    assert np.abs(turned - raised).mean() > 1
    assert "camera" in page.inner_text("#notice")

    # the URL holds the view; a new tab opened on it shows the same view
    # The page writes its URL at most every 250 ms: wait until it holds the final camera.
    page.wait_for_load_state("networkidle")
    page.wait_for_function(
        "(() => { const q = new URLSearchParams(location.search); "
        "const near = (k) => Math.abs(Number(q.get(k)) - Number(document.getElementById(k).value)) < 0.01; "
        "return q.get('cmap') === 'gray' && q.get('t') === '2' && q.get('az') !== '30' && near('az') && near('el'); })()",
        timeout=TIMEOUT_MS)
    az = float(re.search(r"[?&]az=([-0-9.]+)", page.url).group(1))
    assert az != 30.0
    again = browser.new_page()
    again.goto(page.url)
    wait_for_frame(again, "c.dataset.t === '2' && c.dataset.cmap === 'gray'", 0)
    assert again.input_value("#cmap") == "gray" and float(again.input_value("#az")) == pytest.approx(az, abs=0.05)
    # Both tabs settled (the first may still refine its last dragged frame): the same frame,
    # from another session.
    page.wait_for_load_state("networkidle")
    again.wait_for_load_state("networkidle")
    assert np.abs(canvas_pixels(again) - canvas_pixels(page)).mean() < 2

    # the other tab's view did not leak into this one
    n = frames(page)
    again.select_option("#cmap", "magma")
    page.focus("#time")
    page.keyboard.press("Home")
    wait_for_frame(page, "c.dataset.t === '0'", n)
    assert page.input_value("#cmap") == "gray"
    mine = canvas_pixels(page)
    assert np.abs(mine[..., 0] - mine[..., 1]).max() <= 12

    # playback shows frames rendered ahead
    n = frames(page)
    page.click("#play")
    wait_for_frame(page, "c.dataset.ahead === '1'", n + 3)
    page.click("#play")
    assert "rendered ahead" in page.inner_text("#ov-serve")

    shot = tmp_path / "viewer.png"
    page.screenshot(path=str(shot), full_page=True)
    assert iio.imread(shot).shape[0] > 300
    assert errors == []
    again.close()
    page.close()

