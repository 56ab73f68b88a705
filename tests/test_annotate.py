"""tspvol.annotate: the labels never overlap one another, stay inside the frame and draw only
inside their boxes; the colour bar shows the transfer function; the axes triad points where
the camera convention puts the world's axes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import tspvol
from tspvol.annotate import Annotation, Box, burn_in, camera_axes, text_strip

KINDS = ("label", "colorbar", "axes")


@pytest.fixture(scope="module")
def tree():
    return tspvol.build(tspvol.datasets.shock_wave(nx=48, ny=16, nz=16, steps=12), brick=16, progress=False)


def annotation(tree, width, height, *, camera=None, **kw):
    r = tspvol.Renderer(tree, tspvol.RenderSettings(width, height, camera=camera))
    return Annotation.for_renderer(r, **kw), r


def drawn(labels: Annotation, r, t=3, background=0):
    plain = np.full((labels.height, labels.width, 3), background, dtype=np.uint8)
    return plain, labels.draw(plain, t, r.camera)


SIZES = [(40, 30), (64, 48), (96, 64), (101, 75), (160, 120), (300, 300), (512, 128), (128, 512), (800, 450)]
OPTIONS = [dict(zip(KINDS, on)) for on in itertools.product([True, False], repeat=3)]


@pytest.mark.parametrize("width, height", SIZES)
def test_label_boxes_do_not_intersect_and_stay_inside(tree, width, height):
    for extras in ({}, {"name": "density", "units": "kg m^-3", "times": [0.125 * t for t in range(12)]},
                   {"name": "a rather long variable name", "units": "units of something"}):
        for options in OPTIONS:
            labels, _ = annotation(tree, width, height, **options, **extras)
            boxes = labels.boxes
            assert set(boxes) <= {k for k in KINDS if options[k]}
            for a, b in itertools.combinations(boxes.values(), 2):
                assert not a.intersects(b), (width, height, options, boxes)
            assert all(b.inside(width, height) for b in boxes.values()), boxes
    everything, _ = annotation(tree, width, height, name="density", units="kg m^-3")
    if min(width, height) >= 96:  # room for every element, none left out
        assert set(everything.boxes) == set(KINDS)


@pytest.mark.parametrize("width, height", [(96, 64), (300, 200), (200, 300)])
def test_each_element_draws_only_inside_its_box(tree, width, height):
    full, r = annotation(tree, width, height, name="density", units="kg m^-3", times=[0.5 * t for t in range(12)])
    for kind in full.boxes:
        alone, _ = annotation(tree, width, height, name="density", units="kg m^-3", times=[0.5 * t for t in range(12)],
                              **{k: k == kind for k in KINDS})
        assert alone.boxes[kind] == full.boxes[kind]  # placed alone where it goes with the others
        for background in (0, 255):
            plain, out = drawn(alone, r, background=background)
            changed = np.any(out != plain, axis=2)
            b = alone.boxes[kind]
            inside = np.zeros_like(changed)
            inside[b.y0:b.y1, b.x0:b.x1] = True
            assert changed[inside].any(), kind
            assert not changed[~inside].any(), kind
    # Elements that share the frame cover no pixel outside their boxes either.
    plain, out = drawn(full, r)
    covered = np.zeros((height, width), dtype=bool)
    for b in full.boxes.values():
        covered[b.y0:b.y1, b.x0:b.x1] = True
    assert not np.any(out != plain, axis=2)[~covered].any()


def test_labels_sit_in_margins_and_corners(tree):
    labels, _ = annotation(tree, 320, 240, name="density", units="kg m^-3")
    b = labels.boxes
    assert b["label"].x0 < 20 and b["label"].y0 < 20  # top left
    assert b["colorbar"].x1 > 300  # at the right edge
    assert b["axes"].y1 > 220 and b["axes"].x0 < 20  # bottom left
    covered = sum(box.width * box.height for box in b.values())
    assert covered < 0.25 * 320 * 240


def test_a_title_and_times_make_room_for_themselves(tree):
    bare, _ = annotation(tree, 320, 240, axes=False)
    titled, _ = annotation(tree, 320, 240, axes=False, name="density", units="kg m^-3",
                           times=[1000.0 + t for t in range(12)])
    assert titled.boxes["colorbar"].height > bare.boxes["colorbar"].height  # the title above the bar
    assert titled.boxes["label"].width > bare.boxes["label"].width  # "step 3, t = 1003"
    # The label's box fits the widest step, so it does not move or grow from frame to frame.
    r = tspvol.Renderer(tree, 320, 240)
    plain = np.zeros((240, 320, 3), dtype=np.uint8)
    for t in (0, 11):
        changed = np.any(titled.draw(plain, t, r.camera) != plain, axis=2)
        b = titled.boxes["label"]
        assert not changed[: b.y1 + 2, b.x1:b.x1 + 40].any()


def test_the_label_shows_the_dates_a_store_keeps(tmp_path):
    """A series with CF dates: the label names each step's date (to the day at midnight, to the
    minute otherwise), from the store's `time_values`, not seconds since the first."""
    xr = pytest.importorskip("xarray")
    import pandas as pd

    days = pd.date_range("2000-01-01", periods=3, freq="D")
    data = np.random.default_rng(0).random((3, 6, 7, 8)).astype(np.float32)
    path = tmp_path / "days.nc"
    xr.Dataset({"v": (("time", "z", "y", "x"), data)}, coords={"time": days}).to_netcdf(path)
    tree = tspvol.build(tspvol.readers.open_reader(f"{path}:v"), tmp_path / "days.tsp", brick=8, progress=False)
    labels = Annotation.for_renderer(tspvol.Renderer(tree, 64, 48))
    assert [labels._label_text(t) for t in range(3)] == ["step 0, 2000-01-01", "step 1, 2000-01-02", "step 2, 2000-01-03"]
    hours = Annotation(64, 48, dates=["2000-01-01T00:00:00", "2000-01-01T06:30:00"])
    assert hours._label_text(1) == "step 1, 2000-01-01 06:30"
    seconds = Annotation(64, 48, dates=["2000-01-01T00:00:00.000000000", "2000-01-01T00:00:10.000000000"])
    assert [seconds._label_text(t) for t in range(2)] == ["step 0, 2000-01-01 00:00:00", "step 1, 2000-01-01 00:00:10"]


def test_the_colour_bar_shows_the_transfer_function(tree):
    tf = tspvol.TransferFunction("plasma", [(1.0, 0.0), (3.0, 0.1)], range=(1.0, 3.0))
    r = tspvol.Renderer(tree, tspvol.RenderSettings(300, 200, transfer_function=tf))
    labels = Annotation.for_renderer(r, label=False, axes=False)
    plain = np.zeros((200, 300, 3), dtype=np.uint8)
    out = labels.draw(plain, 0, r.camera).astype(int)
    b = labels.boxes["colorbar"]
    strip = out[b.y0:b.y1, b.x1 - 4]  # a column inside the strip, right of the tick values
    want_top = np.rint(tf.colors(np.array([3.0]), (1.0, 3.0))[0] * 255)
    want_bottom = np.rint(tf.colors(np.array([1.0]), (1.0, 3.0))[0] * 255)
    # Inside the one-pixel outline: top row the high end of the map, bottom row the low end.
    assert np.abs(strip[1] - want_top).max() <= 1 and np.abs(strip[-2] - want_bottom).max() <= 1


def colour_centroid(out: np.ndarray, box: Box, channel: int):
    patch = out[box.y0:box.y1, box.x0:box.x1].astype(int)
    others = [c for c in range(3) if c != channel]
    mask = (patch[..., channel] > 140) & (patch[..., channel] > patch[..., others].max(axis=-1) + 60)
    ys, xs = np.nonzero(mask)
    cx, cy = (box.width - 1) / 2, (box.height - 1) / 2
    return xs.mean() - cx, cy - ys.mean(), mask.sum()  # screen up positive


@pytest.mark.parametrize("azimuth, elevation, right, up", [
    (0.0, 0.0, "x", "y"),     # from +z: image right = +x, up = +y
    (180.0, 0.0, "-x", "y"),  # from -z: right = -x
    (90.0, 0.0, "-z", "y"),   # from +x: right = -z
    (0.0, 90.0, "-x", "z"),   # from above: right = -x, up = +z
])
def test_the_triad_points_along_the_projected_axes(tree, azimuth, elevation, right, up):
    camera = tspvol.Camera.orbit(tree, azimuth=azimuth, elevation=elevation)
    labels, r = annotation(tree, 320, 240, camera=camera, label=False, colorbar=False)
    _, out = drawn(labels, r)
    box = labels.boxes["axes"]
    # Blue on black is dim: z's arrow is found by its blue channel alone.
    centroids = {axis: colour_centroid(out, box, c) for axis, c in (("x", 0), ("y", 1), ("z", 2))}
    signed = {right.lstrip("-"): (1 if not right.startswith("-") else -1, 0),
              up.lstrip("-"): (1 if not up.startswith("-") else -1, 1)}
    for axis, (dx, dy, count) in centroids.items():
        assert count > 0, axis
        if axis in signed:
            sign, which = signed[axis]
            along, across = (dx, dy) if which == 0 else (dy, dx)
            assert sign * along > 5 and abs(across) < 3, (axis, dx, dy)
        else:  # along the view: a dot with its letter beside it, near the centre
            assert np.hypot(dx, dy) < 8, (axis, dx, dy)


def test_camera_axes_follow_the_convention(tree):
    frame = camera_axes(tspvol.Camera.orbit(tree, azimuth=0.0, elevation=0.0))
    np.testing.assert_allclose(frame["x"], (1, 0, 0), atol=1e-9)
    np.testing.assert_allclose(frame["y"], (0, 1, 0), atol=1e-9)
    np.testing.assert_allclose(frame["z"], (0, 0, -1), atol=1e-9)  # forward looks along -z


def test_burn_in_and_text_strip(tree):
    r = tspvol.Renderer(tree, 120, 90)
    frame = r.render(2)
    out = burn_in(frame, r, name="density")
    plain = frame.to_uint8()
    assert out.shape == plain.shape == (90, 120, 3) and np.any(out != plain)
    assert np.array_equal(burn_in(frame, r, colorbar=False, label=False, axes=False), plain)
    strip = text_strip([(0.25, "left"), (0.75, "right")], 200, 24)
    assert strip.shape == (24, 200, 3)
    lit = np.any(strip > 100, axis=2)
    assert lit[:, :100].any() and lit[:, 100:].any() and not lit[:, 95:105].any()
