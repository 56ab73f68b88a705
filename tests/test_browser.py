"""The viewer page in headless Chromium (Debian's ``chromium`` driven by Playwright): the image
fills the window and follows it; its box and axes are drawn with the camera the frames are
rendered with; labels never overlap; a frame appears, the time slider changes the frame and its
overlay, the colour map changes the pixels, the auto button and the mode switch give the
server's frames, a tolerance shows the measured error, the slice panel shows the server's
slice, dragging orbits the camera, the URL reopens the same view, and playback is rendered ahead.

Skipped only where /usr/bin/chromium is missing and CI is not set (``make test`` installs it).
"""

from __future__ import annotations

import base64
import io
import math
import os
import re
from urllib.parse import parse_qs, urlencode

import httpx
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
VIEWPORT = {"width": 1000, "height": 760}

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} is missing under CI: 'make browser' installs it", pytrace=False)
    pytest.skip(f"{CHROMIUM} is missing ('make browser' installs Debian's chromium)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402  (after the skip)


@pytest.fixture(scope="module")
def data():
    return tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=STEPS)


@pytest.fixture(scope="module")
def url(data):
    tree = tspvol.build(data, brick=16, spacing=(1.0, 1.0, 1.5), progress=False)
    times = [0.25 * t for t in range(STEPS)]  # physical time, shown beside the step
    with running(create_app(tree, data=data, title="tiny shock", times=times, max_sessions=16)) as address:
        yield address


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, args=FLAGS,
            headless=True, viewport=VIEWPORT)
        yield context
        context.close()


@pytest.fixture
def page(browser):
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    page.close()
    assert errors == []


def canvas_pixels(page) -> np.ndarray:
    """The frame canvas's own pixels (not what is drawn over it), as RGB."""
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


def query(page) -> dict[str, str]:
    """The last frame request's parameters."""
    return {k: v[0] for k, v in parse_qs(page.evaluate("window.tspvolViewer.query")).items()}


def server_frame(url: str, params: dict[str, str]) -> np.ndarray:
    """The frame the API serves for ``params`` (another session), as RGB."""
    params = {**params, "sid": "check", "ahead": "0"}
    r = httpx.get(url + "api/frame?" + urlencode(params), timeout=30)
    assert r.status_code == 200, r.text
    return iio.imread(r.content).astype(int)


def rect(page, selector: str) -> dict:
    return page.locator(selector).bounding_box()


LABELS_JS = """(() => {
  const stage = document.getElementById('stage').getBoundingClientRect();
  const box = (el) => { const r = el.getBoundingClientRect(); return {id: el.id || el.dataset.axis, x: r.left, y: r.top, w: r.width, h: r.height}; };
  const shown = (el) => !el.hidden && getComputedStyle(el).display !== 'none' && el.getBoundingClientRect().width > 0;
  const on = ['notice', 'error'].map((id) => document.getElementById(id)).filter(shown).map(box);
  const triad = document.getElementById('triad');
  const axes = shown(triad) ? [...triad.querySelectorAll('.axis-label')].map(box) : [];
  return {stage: {x: stage.left, y: stage.top, w: stage.width, h: stage.height}, labels: on,
          triad: shown(triad) ? box(triad) : null, axes};
})()"""


def _overlap(a, b) -> bool:
    return a["x"] < b["x"] + b["w"] and b["x"] < a["x"] + a["w"] and a["y"] < b["y"] + b["h"] and b["y"] < a["y"] + a["h"]


def _inside(a, b, slack=0.5) -> bool:
    return (a["x"] >= b["x"] - slack and a["y"] >= b["y"] - slack and a["x"] + a["w"] <= b["x"] + b["w"] + slack
            and a["y"] + a["h"] <= b["y"] + b["h"] + slack)


def check_labels(page) -> None:
    """No two labels over the image overlap, each lies inside the image, the axis labels inside
    the triad, and the lasting one (the triad; notices go after a moment) covers little of the
    volume. The statistics are below the image, not over it."""
    found = page.evaluate(LABELS_JS)
    stage, triad = found["stage"], found["triad"]
    boxes = found["labels"] + ([triad] if triad else [])
    for i, a in enumerate(boxes):
        assert _inside(a, stage), a
        for b in boxes[i + 1:]:
            assert not _overlap(a, b), (a, b)
    axes = found["axes"]
    assert len(axes) == 3
    for i, a in enumerate(axes):
        assert _inside(a, triad), a
        for b in axes[i + 1:]:
            assert not _overlap(a, b), (a, b)
    lit = canvas_pixels(page).max(axis=2) > 24
    sy, sx = lit.shape[0] / stage["h"], lit.shape[1] / stage["w"]  # frame pixels per CSS pixel
    covered = np.zeros_like(lit)
    for b in boxes:
        if b["id"] == "triad":
            x0, y0 = int((b["x"] - stage["x"]) * sx), int((b["y"] - stage["y"]) * sy)
            covered[y0:int(np.ceil(y0 + b["h"] * sy)), x0:int(np.ceil(x0 + b["w"] * sx))] = True
    assert (lit & covered).sum() < 0.02 * lit.sum()
    statistics = page.evaluate("(() => { const r = document.getElementById('stats').getBoundingClientRect(); "
                               "return {x: r.left, y: r.top, w: r.width, h: r.height}; })()")
    assert statistics["y"] >= stage["y"] + stage["h"] - 0.5


def set_input(page, selector: str, value: str) -> None:
    page.fill(selector, value)
    page.dispatch_event(selector, "change")


# ----------------------------------------------------------------------------- layout
def test_the_image_fills_the_window_and_follows_it(page, url):
    page.goto(url)
    wait_for_frame(page, "c.dataset.t === '0'", 0)
    stage, panel, header = rect(page, "#stage"), rect(page, "#panel"), rect(page, "header")
    assert rect(page, "#frame") == stage
    # the stage takes what the header, the panel and the bars below leave
    assert 0 <= panel["x"] - (stage["x"] + stage["width"]) < 24
    assert panel["x"] + panel["width"] > VIEWPORT["width"] - 24
    assert stage["y"] - (header["y"] + header["height"]) < 24
    assert stage["height"] > 0.7 * (VIEWPORT["height"] - header["height"])
    assert rect(page, "#timebar")["y"] + rect(page, "#timebar")["height"] <= VIEWPORT["height"]
    meta = page.evaluate("window.tspvolViewer.meta")
    assert (meta["width"], meta["height"]) == (round(stage["width"]), round(stage["height"]))
    assert canvas_pixels(page).shape == (meta["height"], meta["width"], 3)
    assert "step 0 / 3" in page.inner_text("#ov-step") and "exact" in page.inner_text("#ov-step")
    assert re.search(r"items MEAN \d+ +DATA [1-9]\d* +skipped \d+", page.inner_text("#stats"))
    check_labels(page)

    # a smaller window: the next frame has the new size of the stage
    n = frames(page)
    page.set_viewport_size({"width": 760, "height": 560})
    wait_for_frame(page, "Number(window.tspvolViewer.meta.width) < 500", n)
    stage = rect(page, "#stage")
    meta = page.evaluate("window.tspvolViewer.meta")
    assert (meta["width"], meta["height"]) == (round(stage["width"]), round(stage["height"]))
    check_labels(page)
    page.set_viewport_size(VIEWPORT)


@pytest.mark.parametrize("view", ["&zoom=0.7", "&fov=40&zoom=0.8", "&zoom=0.8&az=120&el=-35", "&fov=25&az=-70&el=60&zoom=0.75"])
def test_the_box_is_projected_as_the_frames_are_rendered(page, url, view):
    """With every voxel opaque, the frame's lit pixels span exactly the projected box (zoomed
    out so that none of it is cut off by the image's edges)."""
    page.goto(url + "?op=0:1&range=0,4" + view)
    wait_for_frame(page, "c.dataset.t === '0'", 0)
    meta = page.evaluate("window.tspvolViewer.meta")
    W, H = meta["width"], meta["height"]
    corners = np.array(page.evaluate(
        f"[...Array(8).keys()].map((i) => {{ const [lo, hi] = [[0, 0, 0], [63, 15, 22.5]]; "
        f"return window.tspvolViewer.project([0, 1, 2].map((a) => ((i >> a) & 1) ? hi[a] : lo[a]), {W}, {H}); }})"))
    assert corners.min() > 3 and (corners[:, 0] < W - 3).all() and (corners[:, 1] < H - 3).all()
    lit = np.argwhere(canvas_pixels(page).max(axis=2) > 24)  # (row, column) of pixels the volume covers
    (top, left), (bottom, right) = lit.min(axis=0), lit.max(axis=0) + 1
    assert corners[:, 0].min() == pytest.approx(left, abs=2.5) and corners[:, 0].max() == pytest.approx(right, abs=2.5)
    assert corners[:, 1].min() == pytest.approx(top, abs=2.5) and corners[:, 1].max() == pytest.approx(bottom, abs=2.5)


@pytest.mark.parametrize("az, el", [(0, 0), (90, 0), (0, 90), (45, -60), (180, 30), (-90, 89.5), (30, 20)])
def test_labels_never_collide(page, url, az, el):
    page.set_viewport_size({"width": 640, "height": 480})
    page.goto(url + f"?az={az}&el={el}&tt=0.05")
    wait_for_frame(page, "c.dataset.t === '0'", 0)
    n = frames(page)
    page.select_option("#cmap", "gray")  # a notice appears at the bottom
    wait_for_frame(page, "c.dataset.cmap === 'gray'", n)
    page.wait_for_selector("#notice:not([hidden])", timeout=TIMEOUT_MS)
    page.wait_for_function("/PSNR|identical/.test(document.getElementById('ov-step').textContent)", timeout=TIMEOUT_MS)
    check_labels(page)
    page.set_viewport_size(VIEWPORT)


# ----------------------------------------------------------------------------- controls
def test_viewer_in_chromium(browser, page, url, tmp_path):
    page.goto(url)
    wait_for_frame(page, "c.dataset.t === '0'", 0)
    first = canvas_pixels(page)
    lit = first.max(axis=2) > 20
    assert 0.05 < lit.mean() < 0.95 and first.std() > 10
    info = httpx.get(url + "api/info").json()
    q = query(page)
    assert (q["op"], q["range"]) == (info["auto"]["linear"]["op"], info["auto"]["linear"]["range"])
    assert q["tt"] == "0" and q["mode"] == "composite"

    # the time slider: frame and overlay change
    n = frames(page)
    page.focus("#time")
    page.keyboard.press("End")
    wait_for_frame(page, "c.dataset.t === '3'", n)
    last = canvas_pixels(page)
    assert np.abs(last - first).mean() > 1  # the shock has moved
    assert re.fullmatch(r"step 3 / 3\s+time 0\.75", page.inner_text("#step-label"))
    assert re.search(r"step 3 / 3\s+time 0\.75\s+exact", page.inner_text("#ov-step"))

    n = frames(page)
    page.keyboard.press("ArrowLeft")
    wait_for_frame(page, "c.dataset.t === '2'", n)

    # the colour map: gray makes every pixel grey, which viridis does not
    assert np.abs(last[..., 0] - last[..., 1]).max() > 40
    n = frames(page)
    page.select_option("#cmap", "gray")
    wait_for_frame(page, "c.dataset.cmap === 'gray'", n)
    grey = canvas_pixels(page)
    assert np.abs(grey[..., 0] - grey[..., 1]).max() <= 12  # JPEG chroma noise only
    page.wait_for_selector("#notice:not([hidden])", timeout=TIMEOUT_MS)
    assert "transfer function changed" in page.inner_text("#notice")

    # a colour range of one's own, then the auto button: the data-derived one again
    n = frames(page)
    set_input(page, "#range-lo", "3")
    wait_for_frame(page, "window.tspvolViewer.query.includes('range=3%2C')", n)
    assert np.abs(canvas_pixels(page) - grey).mean() > 1
    n = frames(page)
    page.click("#auto")
    wait_for_frame(page, "!window.tspvolViewer.query.includes('range=3%2C')", n)
    q = query(page)
    assert (q["op"], q["range"]) == (info["auto"]["linear"]["op"], info["auto"]["linear"]["range"])
    assert page.input_value("#range-lo") == info["auto"]["linear"]["range"].split(",")[0]
    assert np.abs(canvas_pixels(page) - server_frame(url, q)).mean() < 2  # the server's frame (JPEG both)

    # the opacity editor: a double-click adds a control point, which the next frame uses
    n = frames(page)
    page.dblclick("#opacity", position={"x": 170, "y": 40})
    wait_for_frame(page, "(window.tspvolViewer.query.match(/op=([^&]*)/)[1].split('%2C').length === 3)", n)
    raised = canvas_pixels(page)

    # the mode switch: MIP frames, as the server renders them
    n = frames(page)
    page.select_option("#mode", "mip")
    wait_for_frame(page, "c.dataset.mode === 'mip'", n)
    mip = canvas_pixels(page)
    assert query(page)["mode"] == "mip" and np.abs(mip - raised).mean() > 3
    assert np.abs(mip - server_frame(url, query(page))).mean() < 2
    assert "mode changed" in page.inner_text("#notice")
    n = frames(page)
    page.select_option("#mode", "composite")
    wait_for_frame(page, "c.dataset.mode === 'composite'", n)

    # a quality target: the frame's predicted PSNR, then the measured one, beside the step
    n = frames(page)
    page.eval_on_selector("#psnr", "el => { el.value = '35'; el.dispatchEvent(new Event('input', {bubbles: true})); }")
    wait_for_frame(page, "window.tspvolViewer.query.includes('psnr=35')", n)
    page.wait_for_function("/vs exact \\(step 2\\)/.test(document.getElementById('ov-error').textContent)",
                           timeout=TIMEOUT_MS)
    page.wait_for_function("/measured/.test(document.getElementById('ov-step').textContent)", timeout=TIMEOUT_MS)
    label = page.inner_text("#ov-step")
    # A frame planned for a target depends on what its renderer holds (a cached image costs
    # less, a plan is kept while it meets the target): the page's own session measures it.
    e = httpx.get(url + "api/error?" + urlencode(query(page)), timeout=30).json()
    assert page.inner_text("#psnr-num") == "35 dB" and "target 35 dB" in label
    shown = re.search(r"predicted ([0-9.]+) dB", label)  # none when the plan drew the exact frame
    predicted = math.inf if shown is None else float(shown.group(1))
    assert predicted >= 35 - 0.05  # the plan meets its target as predicted
    if e["psnr_db"] is None:
        assert "measured: identical to exact" in label and shown is None
    else:
        assert f"measured {e['psnr_db']:.1f} dB" in label
        assert e["psnr_db"] >= predicted - 1  # the prediction is conservative here
    # the right end of the slider is the exact frame again
    n = frames(page)
    page.eval_on_selector("#psnr", "el => { el.value = '61'; el.dispatchEvent(new Event('input', {bubbles: true})); }")
    wait_for_frame(page, "window.tspvolViewer.query.includes('psnr=inf')", n)
    assert page.inner_text("#psnr-num") == "exact" and "exact" in page.inner_text("#ov-step")

    # a raw tolerance (under Advanced): the frame's measured error is shown beside the statistics and the step
    page.click("#advanced > summary")
    n = frames(page)
    set_input(page, "#tt-num", "0.05")
    wait_for_frame(page, "window.tspvolViewer.query.includes('tt=0.05')", n)
    page.wait_for_function("/vs exact \\(step 2\\)/.test(document.getElementById('ov-error').textContent)",
                           timeout=TIMEOUT_MS)
    measured = page.inner_text("#ov-error")
    e = httpx.get(url + "api/error?" + urlencode({**query(page), "sid": "check"}), timeout=30).json()
    expected = "identical" if e["psnr_db"] is None else f"PSNR {e['psnr_db']:.1f} dB"
    assert expected in measured
    shown = "identical to exact" if e["psnr_db"] is None else f"measured {e['psnr_db']:.1f} dB"
    assert "tt 0.05" in page.inner_text("#ov-step") and shown in page.inner_text("#ov-step")
    assert "psnr" not in query(page)  # a tolerance turns the quality target off
    # scrubbing with a still camera and a tolerance reuses images
    n = frames(page)
    page.focus("#time")
    page.keyboard.press("ArrowRight")
    wait_for_frame(page, "c.dataset.t === '3'", n)
    assert re.search(r"images reused [1-9]", page.inner_text("#ov-reuse"))
    page.wait_for_function("/vs exact \\(step 3\\)/.test(document.getElementById('ov-error').textContent)",
                           timeout=TIMEOUT_MS)
    n = frames(page)
    page.keyboard.press("ArrowLeft")
    wait_for_frame(page, "c.dataset.t === '2'", n)
    n = frames(page)
    set_input(page, "#tt-num", "0")
    wait_for_frame(page, "window.tspvolViewer.query.includes('tt=0&')", n)
    assert "exact" in page.inner_text("#ov-step") and page.inner_text("#ov-error") == ""

    # dragging orbits the camera: previews while moving, full size when released
    box = rect(page, "#frame")
    n = frames(page)
    page.mouse.move(box["x"] + 200, box["y"] + 200)
    page.mouse.down()
    page.mouse.move(box["x"] + 260, box["y"] + 215, steps=4)
    page.mouse.up()
    wait_for_frame(page, "c.dataset.preview === '0'", n + 1)
    turned = canvas_pixels(page)
    assert turned.shape != raised.shape or np.abs(turned - raised).mean() > 1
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
    again = browser.new_page()
    again.goto(page.url)
    wait_for_frame(again, "c.dataset.t === '2' && c.dataset.cmap === 'gray'", 0)
    assert again.input_value("#cmap") == "gray" and float(again.input_value("#az")) == pytest.approx(az, abs=0.05)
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
    again.close()

    # playback shows frames rendered ahead
    n = frames(page)
    page.click("#play")
    # (read while playing: once stopped, the page may show a frame of its own, not one ahead)
    wait_for_frame(page, "c.dataset.ahead === '1' && "
                         "document.getElementById('ov-serve').textContent.includes('rendered ahead')", n + 3)
    page.click("#play")

    shot = tmp_path / "viewer.png"
    page.screenshot(path=str(shot))
    assert iio.imread(shot).shape[:2] == (VIEWPORT["height"], VIEWPORT["width"])


def slice_pixels(page) -> np.ndarray:
    data_url = page.evaluate("""(() => { const img = document.getElementById('slice');
        const c = document.createElement('canvas'); c.width = img.naturalWidth; c.height = img.naturalHeight;
        c.getContext('2d').drawImage(img, 0, 0); return c.toDataURL('image/png'); })()""")
    return iio.imread(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1])))[..., :3].astype(int)


def wait_for_slice(page, condition: str) -> dict:
    page.wait_for_function(f"(() => {{ const s = window.tspvolViewer && window.tspvolViewer.slice; "
                           f"return s && ({condition}); }})()", timeout=TIMEOUT_MS)
    return page.evaluate("window.tspvolViewer.slice")


def test_the_slice_panel_shows_the_servers_slice(page, url):
    page.goto(url)
    meta = wait_for_slice(page, "s.axis === 'z' && s.t === 0")
    assert meta["index"] == 8 and page.evaluate("document.getElementById('slice').naturalWidth") == 64
    info = httpx.get(url + "api/info").json()
    params = {"t": "0", "axis": "z", "index": "8", "cmap": "viridis", "scale": "linear",
              "range": ",".join(str(float(x)) for x in info["auto"]["linear"]["range"].split(","))}
    served = iio.imread(httpx.get(url + "api/slice?" + urlencode(params)).content).astype(int)
    assert np.array_equal(slice_pixels(page), served)
    assert "z = 12 (index 8): x across, y up" in page.inner_text("#slice-label")  # spacing 1.5 along z
    # another axis and plane; the time slider moves it to another step
    page.select_option("#slice-axis", "x")
    wait_for_slice(page, "s.axis === 'x' && s.index === 32")
    set_input(page, "#slice-index-num", "5")
    meta = wait_for_slice(page, "s.axis === 'x' && s.index === 5")
    assert (meta["across"], meta["up"]) == ("y", "z")
    assert page.evaluate("[document.getElementById('slice').naturalWidth, document.getElementById('slice').naturalHeight]") == [16, 16]
    page.focus("#time")
    page.keyboard.press("End")
    wait_for_slice(page, "s.t === 3 && s.index === 5")
    # the page keeps the plane's world proportions: y is 15 long, z 22.5
    img = rect(page, "#slice")
    assert img["width"] / img["height"] == pytest.approx(16 / 24, rel=0.05)


def test_frames_are_downscaled_to_the_sample_budget(browser, data):
    """A server whose budget is below the stage's frame: the page asks for the largest frame that
    fits and draws it over the whole image."""
    from tspvol.server.view import View, estimated_samples

    tree = tspvol.build(data, brick=16, progress=False)
    budget = estimated_samples(View(width=200, height=200), tree)
    with running(create_app(tree, max_samples=budget)) as address:
        page = browser.new_page()
        page.goto(address)
        wait_for_frame(page, "c.dataset.t === '0'", 0)
        meta = page.evaluate("window.tspvolViewer.meta")
        stage = rect(page, "#stage")
        assert meta["samples_estimate"] <= budget and meta["width"] < 0.75 * stage["width"]
        assert meta["width"] / meta["height"] == pytest.approx(stage["width"] / stage["height"], rel=0.02)
        assert rect(page, "#frame") == stage  # drawn over the whole image
        assert "downscaled to the sample budget" in page.inner_text("#ov-cost")
        page.close()


def test_a_page_beyond_the_sessions_is_told_and_retries(browser, data):
    tree = tspvol.build(data, brick=16, progress=False)
    with running(create_app(tree, max_sessions=1, idle_timeout=3, queue_timeout=0.2)) as address:
        first = browser.new_page()
        first.goto(address)
        wait_for_frame(first, "c.dataset.t === '0'", 0)
        second = browser.new_page()
        second.goto(address)
        second.wait_for_function("/server busy: every session is in use/.test(document.getElementById('notice').textContent)",
                                 timeout=TIMEOUT_MS)
        assert frames(second) == 0 and second.is_hidden("#error")
        first.close()  # its page-hide beacon frees the session
        wait_for_frame(second, "c.dataset.t === '0'", 0)
        status = httpx.get(address + "api/status").json()
        assert status["evicted"] == 0 and status["refused_busy"] >= 1 and status["sessions"] == 1
        second.close()
