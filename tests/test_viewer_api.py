"""The viewer's HTTP API, against a real server on a loopback port: frames equal the Python
API's at the same view (MIP, steps in voxel lengths, the data-derived transfer function), slices
equal numpy's planes through the colour map, malformed requests get a 4xx that names the
parameter and the server keeps serving, sessions keep their own views and are admitted,
queued and refused as documented, the Host header is checked, and the command stops cleanly on
Ctrl-C."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import httpx
import imageio.v3 as iio
import numpy as np
import pytest

import tspvol
from tspvol.server import bind, create_app, running
from tspvol.server.view import View

STEPS = 4
SIZE = "w=48&h=40"


@pytest.fixture(scope="module")
def data():
    return tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=STEPS)


@pytest.fixture(scope="module")
def tree(data):
    return tspvol.build(data, brick=16, progress=False)


@pytest.fixture(scope="module")
def server(tree, data):
    # many tests, each with pages of its own: room for all of them
    with running(create_app(tree, data=data, title="tiny shock", times=[0.5 * t for t in range(STEPS)],
                            max_sessions=64)) as url:
        with httpx.Client(base_url=url, timeout=30) as client:
            yield client


def frame(client, query: str):
    r = client.get(f"/api/frame?{query}")
    assert r.status_code == 200, r.text
    return iio.imread(r.content), json.loads(r.headers["x-tspvol-frame"])


def expected(tree, query: str) -> np.ndarray:
    """The 8-bit frame the Python API renders for the view ``query`` describes."""
    params = dict(p.split("=", 1) for p in query.split("&"))
    from tspvol.server.view import VIEW_KEYS, Limits, parse_view

    v: View = parse_view({k: v for k, v in params.items() if k in VIEW_KEYS}, Limits(steps=tree.steps))
    r = tspvol.Renderer(tree, v.width, v.height, v.camera(tree), v.transfer_function(), step=v.step, shading=v.shading,
                        mode=v.mode)
    return r.render(v.t, v.spatial_tol, v.temporal_tol).to_uint8(v.background)


# ----------------------------------------------------------------------------- good requests
def test_info_describes_the_data(server, tree, data):
    info = server.get("/api/info").json()
    assert info["shape"] == list(data.shape) and info["steps"] == STEPS
    assert info["title"] == "tiny shock" and info["times"] == [0.0, 0.5, 1.0, 1.5]
    assert info["value_range"] == pytest.approx(list(tree.value_range))
    hist = info["histogram"]
    assert len(hist["edges"]) == len(hist["counts"]) + 1
    assert hist["source"] == "data, every step" and sum(hist["counts"]) == data.size
    assert np.array_equal(hist["counts"], np.histogram(data, bins=np.array(hist["edges"]))[0])
    assert "viridis" in info["colormaps"] and "gray" in info["all_colormaps"]
    # exact frames by default, two samples per voxel length
    assert info["defaults"]["tt"] == "0" and info["defaults"]["ts"] == "0" and info["defaults"]["step"] == "0.5"
    assert info["defaults"]["mode"] == "composite" and info["modes"] == ["composite", "mip"]
    # the page's default transfer function is the one chosen from the data
    tf = tspvol.TransferFunction().resolve(tree)
    op = [float(x) for p in info["defaults"]["op"].split(",") for x in p.split(":")]
    assert op == pytest.approx([x for p in tf.opacity for x in p], rel=1e-5)
    assert [float(x) for x in info["defaults"]["range"].split(",")] == pytest.approx(list(tf.range), rel=1e-5)
    assert info["auto"]["linear"] == {"op": info["defaults"]["op"], "range": info["defaults"]["range"]}
    log = tspvol.TransferFunction(scale="log").resolve(tree)
    assert [float(x) for x in info["auto"]["log"]["range"].split(",")] == pytest.approx(list(log.range), rel=1e-5)
    assert info["bounds"] == [list(b) for b in tree.bounds] and info["diagonal"] == pytest.approx(tree.diagonal)
    assert info["limits"]["min_step"] == 0.05 and info["limits"]["max_samples"] > 0


def test_page_and_its_files_are_served_locally(server):
    page = server.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    for name in ("static/app.js", "static/style.css"):
        assert f'"{name}"' in page.text
        r = server.get("/" + name)
        assert r.status_code == 200 and len(r.content) > 1000
        # everything the page needs comes from this server: no CDN, no remote fonts
        assert not re.search(r"https?://", r.text), name
    assert not re.search(r"(src|href)=\"(https?:)?//", page.text)


def test_frame_equals_the_python_api(server, tree):
    query = f"sid=same&t=2&ts=0&tt=0.01&az=40&el=10&zoom=1.2&cmap=magma&op=1.05:0,3.8:0.2&range=1,3.8&{SIZE}&fmt=png"
    image, meta = frame(server, query)
    assert image.shape == (40, 48, 3)
    assert np.array_equal(image, expected(tree, query))
    assert meta["t"] == 2 and meta["time"] == 1.0 and (meta["width"], meta["height"]) == (48, 40)
    assert meta["items_data"] + meta["items_mean"] > 0 and meta["ms"] > 0


def test_jpeg_frames_have_the_requested_size(server, tree):
    image, meta = frame(server, "sid=jpeg&t=1&w=64&h=24&q=95")
    assert image.shape == (24, 64, 3)
    assert np.abs(image.astype(int) - expected(tree, "t=1&w=64&h=24")).mean() < 3  # JPEG, not exact


def test_scrubbing_reuses_and_a_new_camera_drops(server):
    _, first = frame(server, f"sid=scrub&t=0&tt=1&{SIZE}&ahead=0")
    _, scrub = frame(server, f"sid=scrub&t=1&tt=1&{SIZE}&ahead=0")
    assert scrub["dropped"] is None
    assert scrub["images_reused"] > 0 and scrub["images_reused"] == first["images_rendered"]
    _, turned = frame(server, f"sid=scrub&t=1&tt=1&{SIZE}&az=80&ahead=0")
    assert turned["dropped"]["changed"] == ["camera"] and turned["dropped"]["images"] > 0
    assert turned["images_reused"] == 0
    _, recoloured = frame(server, f"sid=scrub&t=1&tt=1&{SIZE}&az=80&cmap=gray&ahead=0")
    assert recoloured["dropped"]["changed"] == ["transfer function"]


def test_playback_is_rendered_ahead(server):
    _, first = frame(server, f"sid=ahead&t=0&tt=0&{SIZE}&ahead=2")
    assert not first["ahead"]
    time.sleep(0.5)  # the background job renders steps 1 and 2 after the response
    served = [frame(server, f"sid=ahead&t={t}&tt=0&{SIZE}&ahead=2")[1] for t in (1, 2)]
    assert [m["t"] for m in served] == [1, 2]
    assert all(m["ahead"] for m in served), served
    assert all(m["wait_ms"] < first["ms"] + 50 for m in served)


def test_error_against_the_exact_frame(server, tree):
    query = f"sid=err&t=3&tt=1&{SIZE}&fmt=png"
    approx, _ = frame(server, query)
    r = server.get(f"/api/error?{query}")
    assert r.status_code == 200, r.text
    e = r.json()
    exact = expected(tree, f"t=3&tt=0&{SIZE}")
    diff = (approx.astype(float) - exact) / 255
    assert e["t"] == 3 and e["temporal_tol"] == 1
    assert e["rmse"] == pytest.approx(math.sqrt((diff ** 2).mean()), rel=1e-9) and e["rmse"] > 0
    assert e["max_abs"] == pytest.approx(np.abs(diff).max())
    assert e["psnr_db"] == pytest.approx(-20 * math.log10(e["rmse"]))
    same = server.get(f"/api/error?sid=err&t=3&ts=0&tt=0&{SIZE}").json()
    assert same["rmse"] == 0 and same["psnr_db"] is None


def test_mip_frame_equals_the_renderers(server, tree):
    query = f"sid=mip&t=1&mode=mip&az=50&el=25&cmap=inferno&{SIZE}&fmt=png&ahead=0"
    image, meta = frame(server, query)
    assert meta["mode"] == "mip"
    v = View(t=1, azimuth=50, elevation=25, colormap="inferno", width=48, height=40, mode="mip")
    r = tspvol.Renderer(tree, v.render_settings(tree))
    assert np.array_equal(image, r.render(1).to_uint8())
    composite, meta = frame(server, query.replace("mode=mip", "mode=composite"))
    assert meta["mode"] == "composite" and np.abs(composite.astype(int) - image).mean() > 5
    # the mode is a setting of the renderer: switching drops its images
    assert meta["dropped"]["changed"] == ["mode"]


def test_the_default_transfer_function_is_chosen_from_the_data(server, tree):
    image, _ = frame(server, f"sid=auto&t=2&{SIZE}&fmt=png&ahead=0")
    r = tspvol.Renderer(tree, 48, 40, transfer_function=tspvol.TransferFunction())  # resolved from the data
    assert np.array_equal(image, r.render(2).to_uint8())
    assert image.std() > 5  # it shows structure


@pytest.mark.parametrize("view", ["", "&step=0.25&shading=1", "&fov=35&zoom=1.3", "&mode=mip"])
def test_the_step_is_in_voxel_lengths_whatever_the_units(view):
    """A data set in metres (spacing 0.0016) gives the frames of the same data on a unit grid
    (to 1e-5, as the renderer's own frames agree: at most one level of 255 where that difference
    crosses a rounding boundary)."""
    data = tspvol.datasets.shock_wave(nx=33, ny=17, nz=11, steps=2)
    frames = []
    for spacing in (None, (0.0016,) * 3):
        tree = tspvol.build(data, brick=8, progress=False, spacing=spacing)
        with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
            info = c.get("/api/info").json()
            assert info["defaults"]["step"] == "0.5" and info["limits"]["min_step"] == 0.05
            frames.append(frame(c, f"t=1&az=40&el=15&w=61&h=47&fmt=png&ahead=0{view}")[0])
    assert frames[0].std() > 5
    assert np.abs(frames[0].astype(int) - frames[1]).max() <= 1


# ----------------------------------------------------------------------------- slices
@pytest.fixture(scope="module")
def holed():
    """Odd sizes and anisotropic spacing."""
    data = tspvol.datasets.shock_wave(nx=23, ny=11, nz=9, steps=3)
    return data, tspvol.build(data, brick=8, spacing=(0.5, 1.0, 2.0), progress=False)


def _through_colormap(values, cmap, lo, hi, log=False):
    """Independently: values to 8-bit RGB by linear interpolation in matplotlib's 256-colour table."""
    import matplotlib

    table = matplotlib.colormaps[cmap](np.linspace(0, 1, 256))[:, :3]
    v = np.log(values) if log else values
    lo, hi = (np.log(lo), np.log(hi)) if log else (lo, hi)
    u = np.clip((v - lo) / (hi - lo), 0, 1) * 255
    rgb = np.stack([np.interp(u, np.arange(256), table[:, c]) for c in range(3)], axis=-1)
    return np.rint(rgb * 255).astype(int)


@pytest.mark.parametrize("axis, index", [("x", 6), ("y", 3), ("z", 2), ("x", 22), ("z", 0)])
def test_a_slice_is_the_plane_through_the_colour_map(holed, axis, index):
    data, tree = holed
    with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
        r = c.get(f"/api/slice?t=1&axis={axis}&index={index}&cmap=magma&range=1.5,3.5")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        image = iio.imread(r.content).astype(int)
        meta = json.loads(r.headers["x-tspvol-slice"])
    step = data[1]
    plane = (step[:, :, index] if axis == "x" else step[:, index, :] if axis == "y" else step[index])[::-1]  # rows upwards
    assert image.shape == plane.shape + (3,)
    assert np.abs(image - _through_colormap(plane, "magma", 1.5, 3.5)).max() <= 1
    assert image.std() > 5
    assert meta["t"] == 1 and meta["axis"] == axis and meta["index"] == index and meta["range"] == [1.5, 3.5]
    assert meta["position"] == pytest.approx(index * {"x": 0.5, "y": 1.0, "z": 2.0}[axis])
    assert (meta["across"], meta["up"]) == {"x": ("y", "z"), "y": ("x", "z"), "z": ("x", "y")}[axis]


def test_missing_voxels_are_grey_in_a_slice(holed):
    from tspvol.server.slice import parse_slice_request, slice_image

    data, tree = holed
    step = data[1].copy()
    step[2:5, 3:7, 4:9] = np.nan  # missing voxels, as a store with them reads back
    request = parse_slice_request({"t": "1", "axis": "z", "index": "3", "cmap": "gray", "range": "1.5,3.5"}, tree)
    image = slice_image(step, request).astype(int)
    plane = step[3][::-1]
    missing = np.isnan(plane)
    assert missing.sum() == 4 * 5
    assert (image[missing] == 128).all()
    assert np.abs(image - _through_colormap(np.where(missing, 2, plane), "gray", 1.5, 3.5))[~missing].max() <= 1


def test_slice_defaults_are_the_middle_plane_and_the_default_range(holed):
    data, tree = holed
    with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
        image = iio.imread(c.get("/api/slice?t=2").content).astype(int)
        logged = iio.imread(c.get("/api/slice?t=0&axis=y&scale=log&cmap=gray").content).astype(int)
    lo, hi = tspvol.TransferFunction().resolve(tree).range
    assert np.abs(image - _through_colormap(data[2][9 // 2][::-1], "viridis", lo, hi)).max() <= 1
    lo, hi = tspvol.TransferFunction(scale="log").resolve(tree).range
    assert np.abs(logged - _through_colormap(data[0][:, 11 // 2, :][::-1], "gray", lo, hi, log=True)).max() <= 1


@pytest.mark.parametrize("query, status, message", [
    ("axis=w", 400, "axis: choose x, y or z, got 'w'"),
    ("axis=x&index=23", 400, "index: the x index 23 is out of range: 0 to 22"),
    ("index=-1", 400, "index: the z index -1 is out of range"),
    ("t=3", 400, "t: the step 3 is out of range: 0 to 2"),
    ("range=2", 400, "range: expected two numbers low,high"),
    ("range=3,1", 400, "range must have low < high"),
    ("cmap=virdis", 400, "unknown colour map 'virdis'"),
    ("w=10", 400, "unknown parameter 'w'"),
])
def test_a_bad_slice_request_names_the_parameter(holed, query, status, message):
    _, tree = holed
    with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
        r = c.get(f"/api/slice?{query}")
    assert r.status_code == status and message in r.json()["error"]


# ----------------------------------------------------------------------------- cost bounds
def test_the_sample_estimate_is_the_cores_count_for_a_whole_box(holed):
    """Orthographic, the whole box in view, rays that never terminate: the estimate is the
    number of samples the core takes."""
    from tspvol.server.view import estimated_samples

    _, tree = holed
    lo, hi = tree.value_range
    faint = tspvol.TransferFunction("viridis", [(lo - 1, 1e-6), (hi + 1, 1e-6)])
    for v in (View(width=64, height=48), View(width=97, height=61, azimuth=75, elevation=-30, step=0.3)):
        r = tspvol.Renderer(tree, v.width, v.height, v.camera(tree), faint, step=v.step)
        assert estimated_samples(v, tree) == pytest.approx(r.render(0).stats["samples"], rel=0.01)


def test_frames_over_the_sample_budget_get_413_and_render_ahead_shrinks(tree):
    from tspvol.server.view import estimated_samples

    small = View(width=48, height=40)
    per_frame = estimated_samples(small, tree)
    budget = 3 * per_frame  # render-ahead may take half of it: one frame of this size
    with running(create_app(tree, max_samples=budget)) as url, httpx.Client(base_url=url) as c:
        big = c.get("/api/frame?sid=b&w=96&h=80")  # four times the pixels
        assert big.status_code == 413
        body = big.json()
        assert body["max_samples"] == budget and body["samples"] == estimated_samples(View(width=96, height=80), tree)
        assert "the limit is" in body["error"] and "samples a frame (max_samples)" in body["error"]
        assert c.get("/api/frame?sid=b&w=96&h=80&step=2&ahead=0").status_code == 200  # a larger step fits
        _, meta = frame(c, f"sid=b&{SIZE}&ahead=4")
        assert meta["samples_estimate"] == per_frame and meta["ahead_granted"] == 1
        status = c.get("/api/status").json()
        assert status["refused_samples"] == 1 and status["ahead_dropped"] == 1


def test_a_request_whose_client_went_away_renders_nothing(tree):
    """One worker, busy with a long frame: a request queued behind it whose client disconnects
    is dropped, and its render-ahead never starts."""
    with running(create_app(tree, workers=1)) as url:
        slow = "sid=slow&w=1024&h=1024&step=0.05&shading=1&ahead=0"
        with httpx.Client(base_url=url, timeout=60) as c:
            import threading

            done = threading.Event()
            threading.Thread(target=lambda: (c.get(f"/api/frame?{slow}"), done.set()), daemon=True).start()
            while httpx.get(url + "api/status").json()["running_jobs"] == 0:
                time.sleep(0.01)  # until the slow frame is rendering (queued, it could go second)
            with pytest.raises(httpx.ReadTimeout):
                httpx.get(url + f"api/frame?sid=gone&{SIZE}&ahead=4", timeout=0.3)
            assert done.wait(60)
        for _ in range(600):  # up to 30 s: on a loaded machine the worker may come to it late
            status = httpx.get(url + "api/status").json()
            if status["cancelled"]:
                break
            time.sleep(0.05)
        assert status["cancelled"] == 1 and status["jobs_cancelled"] == 1
        gone = {s["sid"]: s for s in status["session_list"]}["gone"]
        assert gone["frames"] == 0 and gone["ahead_rendered"] == 0 and status["queued_jobs"] == 0


def test_a_frame_whose_client_went_away_stops_rendering():
    """One worker, rendering a frame that takes many seconds (about 2e9 samples: 16 s on two
    cores): once its client disconnects the render stops, and the worker serves another
    page's frame at once."""
    big = tspvol.build(tspvol.datasets.shock_wave(nx=96, ny=96, nz=96, steps=2), brick=16, progress=False)
    with running(create_app(big, workers=1, max_samples=10**15)) as url:
        slow = "sid=slow&w=2048&h=2048&step=0.05&shading=1&ahead=0"
        with pytest.raises(httpx.ReadTimeout):
            httpx.get(url + f"api/frame?{slow}", timeout=0.5)
        started = time.perf_counter()
        quick = httpx.get(url + f"api/frame?sid=quick&{SIZE}&ahead=0", timeout=60)
        assert quick.status_code == 200
        assert time.perf_counter() - started < 4.0
        status = httpx.get(url + "api/status").json()
        assert status["cancelled"] == 1
        slow_session = {s["sid"]: s for s in status["session_list"]}["slow"]
        assert slow_session["frames"] == 0


# ----------------------------------------------------------------------------- the Host header
def test_only_host_headers_naming_this_server_are_answered(tree):
    with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
        port = int(url.rsplit(":", 1)[1].strip("/"))
        for host in ("evil.example.com", f"evil.example.com:{port}", f"127.0.0.1:{port + 1}", "127.0.0.1",
                     f"localhost.evil.example.com:{port}", f"[::2]:{port}", f"127.0.0.1:{port}x", ""):
            for path in ("/", "/api/info", f"/api/frame?{SIZE}", "/api/slice", "/static/app.js"):
                r = c.get(path, headers={"Host": host})
                assert r.status_code == 421, (host, path)
                assert "is not an address this server listens on" in r.json()["error"]
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
            assert c.get("/api/info", headers={"Host": host}).status_code == 200, host
            assert c.get(f"/api/frame?{SIZE}", headers={"Host": host}).status_code == 200, host


def test_the_host_check_accepts_the_name_the_server_listens_on(tree):
    import socket

    try:
        socket.create_server(("::1", 0), family=socket.AF_INET6).close()
    except OSError:
        pytest.skip("no IPv6 loopback here")
    with running(create_app(tree), host="::1") as url, httpx.Client(base_url=url) as c:
        port = int(url.rsplit(":", 1)[1].strip("/"))
        assert url.startswith("http://[::1]:")
        assert c.get("/api/info").status_code == 200
        assert c.get("/api/info", headers={"Host": f"[::1]:{port}"}).status_code == 200
        assert c.get("/api/info", headers={"Host": f"[0:0:0:0:0:0:0:1]:{port}"}).status_code == 200
        assert c.get("/api/info", headers={"Host": f"evil.example.com:{port}"}).status_code == 421
    with running(create_app(tree, allowed_hosts=["viewer.lab"])) as url, httpx.Client(base_url=url) as c:
        port = int(url.rsplit(":", 1)[1].strip("/"))
        assert c.get("/api/info", headers={"Host": f"viewer.lab:{port}"}).status_code == 200
        assert c.get("/api/info", headers={"Host": f"other.lab:{port}"}).status_code == 421


# ----------------------------------------------------------------------------- bad requests
BAD_REQUESTS = [
    # a bad step
    ("t=4", "t: step 4 is out of range: the series has steps 0 to 3"),
    ("t=-1", "t: step -1 is out of range"),
    ("t=1.5", "t: the step must be an integer, got '1.5'"),
    ("t=abc", "t: the step must be an integer"),
    # bad numbers
    ("ts=-0.1", "ts: the spatial tolerance must be >= 0"),
    ("tt=nan", "tt: the temporal tolerance must be a finite number"),
    ("az=left", "az: the azimuth (degrees) must be a number, got 'left'"),
    ("el=95", "el: the elevation (degrees) must be <= 90"),
    ("zoom=0", "zoom: the zoom factor must be >= 0.01"),
    ("fov=180", "fov: the field of view (degrees) must be <= 179"),
    ("step=0", "step: the sample step (voxel lengths) must be >= 0.05"),
    ("step=1e-9", "step: the sample step (voxel lengths) must be >= 0.05"),
    ("mode=volume", "mode: choose composite or mip, got 'volume'"),
    ("bg=1,1", "bg: expected r,g,b"),
    ("q=0", "q: the JPEG quality must be 1 to 100"),
    ("ahead=99", "ahead: the number of steps to render ahead must be 0 to 8"),
    ("w=12.5", "w: image size: the width must be an integer"),
    # an unknown colour map, a bad transfer function
    ("cmap=virdis", "unknown colour map 'virdis'; did you mean viridis"),
    ("op=1:0,x", "op: opacity points must be value:alpha pairs"),
    ("op=3:0,1:0.1", "opacity points must be in ascending order"),
    ("op=1:2", "alpha in [0, 1]"),
    ("range=3,1", "range must have low < high"),
    ("scale=log&range=-1,2", "a log scale needs a range with low > 0"),
    ("scale=cubic", "scale: choose linear or log"),
    # a huge image
    ("w=100000", "w: image size: the width must be 8 to 2048 pixels, got 100000"),
    ("w=64&h=50000", "h: image size: the height must be 8 to 2048 pixels, got 50000"),
    # the request itself
    ("colour=red", "unknown parameter 'colour'"),
    ("t=1&t=2", "t: given more than once"),
    ("sid=" + "x" * 65, "sid: a session id is 1 to 64"),
    ("fmt=gif", "fmt: choose jpeg or png"),
]


def _bad(query: str) -> str:
    return query if query.startswith("sid=") else f"sid=bad&{query}"


@pytest.mark.parametrize("query, message", BAD_REQUESTS, ids=[q[:24] for q, _ in BAD_REQUESTS])
def test_a_malformed_frame_request_gets_400_and_a_message(server, query, message):
    r = server.get(f"/api/frame?{_bad(query)}")
    assert r.status_code == 400
    assert r.headers["content-type"] == "application/json"
    assert message in r.json()["error"]
    e = server.get(f"/api/error?{_bad(query)}")  # the same checks
    assert e.status_code == 400 and message in e.json()["error"]


def test_the_server_keeps_serving_after_bad_requests(server):
    for query, _ in BAD_REQUESTS:
        assert server.get(f"/api/frame?{_bad(query)}").status_code == 400
    assert server.get("/api/colormap?name=nope").status_code == 400
    assert server.get("/api/colormap?name=gray&n=1").status_code == 400
    assert server.get("/api/nothing").status_code == 404
    assert server.get("/api/nothing").json() == {"error": "Not Found"}
    image, meta = frame(server, f"sid=bad&t=3&{SIZE}")
    assert image.shape == (40, 48, 3) and meta["t"] == 3


def test_a_refused_view_leaves_the_session_as_it_was():
    """The camera is applied before the core refuses the colour scale; the session must not
    keep the half-applied view."""
    signed = tspvol.datasets.shock_wave(nx=32, ny=8, nz=8, steps=2) - 2.0  # values on both sides of 0
    tree = tspvol.build(signed, brick=8, progress=False)
    with running(create_app(tree)) as url, httpx.Client(base_url=url) as c:
        good = f"sid=s&t=1&{SIZE}&fmt=png&ahead=0"
        before = iio.imread(c.get(f"/api/frame?{good}").content)
        # Opacity points given and no range: the colour map spans the data's range, which a
        # log scale cannot over values <= 0.
        r = c.get(f"/api/frame?{good}&az=100&scale=log&op=0:0.1")
        assert r.status_code == 400
        assert "a log scale over data with values <= 0 needs an explicit range" in r.json()["error"]
        r = c.get(f"/api/frame?{good}")
        assert np.array_equal(iio.imread(r.content), before)
        assert json.loads(r.headers["x-tspvol-frame"])["dropped"] is None
        turned = c.get(f"/api/frame?{good}&az=100")
        assert json.loads(turned.headers["x-tspvol-frame"])["dropped"]["changed"] == ["camera"]


# ----------------------------------------------------------------------------- sessions
def test_two_clients_views_do_not_leak(server, tree):
    view_a = f"cmap=inferno&az=0&el=10&{SIZE}&tt=1&fmt=png&ahead=0"
    view_b = f"cmap=viridis&az=90&el=30&zoom=1.5&{SIZE}&tt=1&fmt=png&ahead=0"
    first = {}
    for t in range(STEPS):  # interleaved, as two tabs playing at once
        for sid, view in (("tab-a", view_a), ("tab-b", view_b)):
            query = f"sid={sid}&t={t}&{view}"
            image, meta = frame(server, query)
            assert np.array_equal(image, expected(tree, query)), (sid, t)
            assert meta["dropped"] is None  # the other tab never changed this tab's renderer
            if t == 0:
                first[sid] = meta
            elif meta["images_reused"] == 0:
                pytest.fail(f"{sid} step {t}: its reusable images were lost")
    a, _ = frame(server, f"sid=tab-a&t=0&{view_a}")
    b, _ = frame(server, f"sid=tab-b&t=0&{view_b}")
    assert np.abs(a.astype(int) - b).mean() > 5  # really different views


def test_idle_sessions_make_way_idle_longest_first(tree):
    with running(create_app(tree, max_sessions=2, memory_budget="32MB", idle_timeout=0.2)) as url, \
            httpx.Client(base_url=url) as c:
        for sid in ("one", "two"):
            assert c.get(f"/api/frame?sid={sid}&{SIZE}&ahead=0").status_code == 200
        time.sleep(0.05)
        assert c.get(f"/api/frame?sid=two&t=1&{SIZE}&ahead=0").status_code == 200  # "one" is idle longest
        time.sleep(0.3)  # both idle now
        _, meta = frame(c, f"sid=three&{SIZE}&ahead=0")
        assert meta["new_session"]
        status = c.get("/api/status").json()
        assert status["sessions"] == 2 and status["evicted"] == 1 and status["max_sessions"] == 2
        assert sorted(s["sid"] for s in status["session_list"]) == ["three", "two"]
        assert status["evicted_idle_min_s"] >= 0.2
        # the dropped page keeps working: its next frame makes it a new session
        _, meta = frame(c, f"sid=one&t=1&{SIZE}&ahead=0")
        assert meta["new_session"] and c.get("/api/status").json()["evicted"] == 2


def test_a_page_beyond_the_sessions_waits_then_gets_503(tree):
    """Active sessions are kept: a new page queues for queue_timeout and is told when to retry;
    the pages already served keep their sessions (and caches)."""
    with running(create_app(tree, max_sessions=1, idle_timeout=60, queue_timeout=0.2)) as url, \
            httpx.Client(base_url=url) as c:
        _, first = frame(c, f"sid=active&tt=1&{SIZE}&ahead=0")
        r = c.get(f"/api/frame?sid=newcomer&{SIZE}")
        assert r.status_code == 503
        assert 1 <= int(r.headers["retry-after"]) <= 2
        assert "every session is in use (1 pages are active)" in r.json()["error"]
        assert c.get(f"/api/error?sid=newcomer&tt=1&{SIZE}").status_code == 503
        _, again = frame(c, f"sid=active&t=1&tt=1&{SIZE}&ahead=0")
        assert not again["new_session"] and again["images_reused"] > 0
        status = c.get("/api/status").json()
        assert status["evicted"] == 0 and status["refused_busy"] == 2 and status["waiting"] == 0
        # a page that closes frees its session at once
        assert c.post("/api/close?sid=active").json() == {"closed": True}
        _, meta = frame(c, f"sid=newcomer&{SIZE}&ahead=0")
        assert meta["new_session"] and c.get("/api/status").json()["evicted"] == 0


# ----------------------------------------------------------------------------- the command
def _serve(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "tspvol.cli", "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def test_a_store_is_served(tmp_path, data, tree):
    store = tmp_path / "tiny.tspvol"
    tspvol.build(data, store, brick=16, progress=False)
    with running(create_app(tspvol.open(store))) as url, httpx.Client(base_url=url) as c:
        hist = c.get("/api/info").json()["histogram"]
        assert hist["source"] == "data, every step"  # read back through the store's bricks
        assert np.array_equal(hist["counts"], np.histogram(data, bins=np.array(hist["edges"]))[0])
        query = f"t=2&tt=0.01&{SIZE}&fmt=png"
        image, meta = frame(c, query)
        assert np.array_equal(image, expected(tree, query))
        assert meta["bricks_loaded"] > 0


def test_serve_stops_cleanly_on_ctrl_c(tmp_path, data):
    store = tmp_path / "store"
    tspvol.build(data, store, brick=16, progress=False)
    proc = _serve(str(store), "--port", "0", "--no-progress")
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://\S+/", line)
        assert url, line + proc.stderr.read()
        r = httpx.get(url.group(0) + "api/frame?t=2&w=32&h=32", timeout=30)
        assert r.status_code == 200 and json.loads(r.headers["x-tspvol-frame"])["t"] == 2
        assert httpx.get(url.group(0) + "api/frame?t=9", timeout=30).status_code == 400
        assert httpx.get(url.group(0) + "api/status", timeout=30).json()["sessions"] == 1
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "error" not in err.lower(), err
    assert "stopped" in out


def test_serve_refuses_a_port_in_use():
    sock = bind("127.0.0.1", 0)
    try:
        port = sock.getsockname()[1]
        proc = _serve("shock_wave:32x8x8x3", "--port", str(port))
        out, err = proc.communicate(timeout=30)
    finally:
        sock.close()
    assert proc.returncode == 2
    assert err.strip() == f"error: port {port} on 127.0.0.1 is in use; choose another with --port"
