"""Every bad input of DESIGN.md gives its typed error from ``tspvol.errors``.

DESIGN.md ("Errors"): input errors subclass ValueError (a step out of range may also
subclass IndexError), wrong types TypeError, missing files FileNotFoundError, all from one
``tspvol.errors`` module. Each test checks the class, the builtin it subclasses, that the
message names the offending thing, and that the objects involved still work afterwards.
"""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001  (imports tspvol, retrying while the core is rebuilt)
from render_helpers import build, max_diff, opacity_ramp, smooth_series
from tspvol import errors as E

T, NZ, NY, NX = 3, 13, 17, 21


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def data():
    d = smooth_series(T, NZ, NY, NX, seed=2)
    d.setflags(write=False)
    return d


@pytest.fixture(scope="module")
def tree(data):
    return build(data, brick=8)


@pytest.fixture(scope="module")
def tf(tree):
    lo, hi = tree.value_range
    return tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.05, 0.3))


@pytest.fixture
def renderer(tree, tf):
    return tspvol.Renderer(tree, 23, 19, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf)


@pytest.fixture(scope="module")
def baseline(tree, tf):
    """The images a healthy renderer gives, to check that objects still work after errors."""
    r = tspvol.Renderer(tree, 23, 19, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf)
    return {"tsp": r.render(1).image, "tsp_tol": r.render(1, 0.02, 0.05).image, "ref": r.render_reference(1).image}


def still_works(renderer, tree, baseline):
    assert np.array_equal(renderer.render(1).image, baseline["tsp"])
    assert np.array_equal(renderer.render(1, 0.02, 0.05).image, baseline["tsp_tol"])
    assert np.array_equal(renderer.render_reference(1).image, baseline["ref"])
    sel = tree.select(1, 0.0, 0.0)
    assert len(sel["node"]) > 0 and np.all(sel["a"] == 1)


def check(excinfo, cls, builtin, *words):
    """The exception is ``cls`` from tspvol.errors, subclasses ``builtin`` (one class or a
    tuple, every one required), and its message contains every word (case-insensitive)."""
    err = excinfo.value
    assert type(err).__module__ == "tspvol.errors", f"{type(err)} is not from tspvol.errors"
    assert isinstance(err, cls), f"expected {cls.__name__}, got {type(err).__name__}: {err}"
    assert isinstance(err, E.TspvolError)
    for b in builtin if isinstance(builtin, tuple) else (builtin,):
        assert isinstance(err, b), f"{type(err).__name__} does not subclass {b.__name__}"
    msg = str(err).lower()
    for w in words:
        assert str(w).lower() in msg, f"message {str(err)!r} does not mention {w!r}"
    return str(err)


def test_error_hierarchy():
    assert issubclass(E.ShapeError, ValueError)
    assert issubclass(E.NonFiniteError, ValueError)
    assert issubclass(E.ParameterError, ValueError)
    assert issubclass(E.CameraError, ValueError)
    assert issubclass(E.StepOutOfRangeError, ValueError) and issubclass(E.StepOutOfRangeError, IndexError)
    assert issubclass(E.InputTypeError, TypeError)
    assert issubclass(E.StoreNotFoundError, FileNotFoundError)
    for name in E.__all__:
        assert issubclass(getattr(E, name), E.TspvolError)


# --------------------------------------------------------------------------- data
@pytest.mark.parametrize("shape", [(13, 17, 21), (2, 3, 13, 17, 21), (21,), (4, 4)])
def test_wrong_rank(shape, tree, renderer, baseline):
    with pytest.raises(E.ShapeError) as ei:
        tspvol.build(np.ones(shape, np.float32), brick=8, progress=False)
    msg = check(ei, E.ShapeError, ValueError)
    assert f"{len(shape)}-d" in msg.lower() or str(shape) in msg, msg
    still_works(renderer, tree, baseline)


def test_zero_dimensional_input():
    with pytest.raises(E.ShapeError) as ei:
        tspvol.build(np.float32(1.0), progress=False)
    check(ei, E.ShapeError, ValueError)


@pytest.mark.parametrize("shape", [(0, 4, 4, 4), (2, 0, 4, 4), (2, 4, 0, 4), (2, 4, 4, 0), (0, 0, 0, 0)])
def test_empty_axis(shape):
    with pytest.raises(E.ShapeError) as ei:
        tspvol.build(np.ones(shape, np.float32), brick=8, progress=False)
    check(ei, E.ShapeError, ValueError, str(shape))


def _bad_voxel_message(msg, t, z, y, x):
    """The message names step t and then voxel (z, y, x), in that order."""
    m = re.search(rf"step\D{{0,3}}\b{t}\b", msg)
    assert m, f"{msg!r} does not name step {t}"
    rest = msg[m.end():]
    assert re.search(rf"\b{z}\b\D+\b{y}\b\D+\b{x}\b", rest), f"{msg!r} does not name voxel (z={z}, y={y}, x={x})"


@pytest.mark.parametrize("value", [np.inf, -np.inf])
@pytest.mark.parametrize("where", [(2, 5, 7, 11), (0, 0, 0, 0), (T - 1, NZ - 1, NY - 1, NX - 1), (1, 12, 3, 19)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_non_finite_input_names_step_and_voxel(value, where, dtype, data, tree, renderer, baseline):
    """Inf is refused naming its step and voxel; NaN is a missing voxel (DESIGN.md)."""
    bad = data.astype(dtype)
    bad[where] = value
    with pytest.raises(E.NonFiniteError) as ei:
        tspvol.build(bad, brick=8, progress=False)
    msg = check(ei, E.NonFiniteError, ValueError)
    _bad_voxel_message(msg, *where)
    still_works(renderer, tree, baseline)


def test_non_finite_reports_the_first_bad_voxel(data):
    bad = data.copy()
    bad[2, 0, 0, 0] = -np.inf
    bad[1, 9, 4, 6] = np.inf
    bad[1, 3, 8, 2] = -np.inf  # first in (t, z, y, x) order
    bad[1, 3, 10, 1] = np.inf
    bad[0, 1, 1, 1] = np.nan  # a missing voxel, before them all, is a value
    with pytest.raises(E.NonFiniteError) as ei:
        tspvol.build(bad, brick=8, progress=False)
    _bad_voxel_message(check(ei, E.NonFiniteError, ValueError), 1, 3, 8, 2)


def test_value_that_overflows_float32_is_refused(data):
    """Inputs are computed in float32: a float64 value beyond its range would become inf."""
    bad = data.astype(np.float64)
    bad[1, 2, 3, 4] = 1e39
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the error says it all; no cast warning
        with pytest.raises(E.NonFiniteError) as ei:
            tspvol.build(bad, brick=8, progress=False)
    _bad_voxel_message(check(ei, E.NonFiniteError, ValueError), 1, 2, 3, 4)


@pytest.mark.parametrize(
    "array",
    [
        np.full((2, 3, 3, 3), "a"),
        np.full((2, 3, 3, 3), b"ab"),
        np.full((2, 3, 3, 3), 1.0, dtype=object),
        np.full((2, 3, 3, 3), 1 + 2j),
        np.full((2, 3, 3, 3), 1 + 2j, dtype=np.complex64),
    ],
    ids=["str", "bytes", "object", "complex128", "complex64"],
)
def test_non_numeric_dtype(array, tree, renderer, baseline):
    with pytest.raises(E.InputTypeError) as ei:
        tspvol.build(array, brick=8, progress=False)
    check(ei, E.InputTypeError, TypeError, "dtype", str(array.dtype).lstrip("<|>"))
    still_works(renderer, tree, baseline)


def test_a_path_string_is_not_data():
    with pytest.raises(E.InputTypeError) as ei:
        tspvol.build("volume.raw", progress=False)
    check(ei, E.InputTypeError, TypeError)


@pytest.mark.parametrize("dtype", [np.int8, np.uint8, np.int16, np.uint16, np.int32, np.int64, np.float16, np.float64])
def test_integer_and_float_dtypes_are_accepted(dtype, data):
    d = (data * 10).astype(dtype)
    tr = tspvol.build(d, brick=8, progress=False)
    assert tr.shape == d.shape
    assert tr.value_range == (float(np.float32(d.min())), float(np.float32(d.max())))


@pytest.mark.parametrize("metric", ["foo", "RMS", "", "coV "])
def test_unknown_metric(metric, data):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.build(data, brick=8, metric=metric, progress=False)
    check(ei, E.ParameterError, ValueError, "metric", repr(metric).strip("'"))


@pytest.mark.parametrize("brick", [4, 12, 256, 0, 1, 2, 7, 24, 96, 129])
def test_bad_brick_size(brick, data):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.build(data, brick=brick, progress=False)
    check(ei, E.ParameterError, ValueError, "brick", str(brick))


@pytest.mark.parametrize("brick", [-8, -1])
def test_negative_brick_size(brick, data):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.build(data, brick=brick, progress=False)
    check(ei, E.ParameterError, ValueError, "brick", str(brick))


@pytest.mark.parametrize("brick", [8.0, "8", True])
def test_brick_of_wrong_type(brick, data):
    with pytest.raises(E.InputTypeError) as ei:
        tspvol.build(data, brick=brick, progress=False)
    check(ei, E.InputTypeError, TypeError, "brick")


@pytest.mark.parametrize("dims,want", [((64, 64, 64), 16), ((512, 64, 64), 32), ((30, 20, 10), 8), ((40, 130, 33), 16), ((17, 130, 33), 8)])
def test_brick_none_is_the_largest_giving_64_leaves(dims, want):
    """DESIGN.md: the largest power of two from 8 to 32 with at least 64 leaves (8 if none)."""
    nx, ny, nz = dims
    tree = tspvol.build(np.zeros((1, nz, ny, nx), np.float32), progress=False)
    leaves = int(tree.nodes()["leaf"].sum())
    assert tree.brick == want
    assert leaves == np.prod([-(-n // want) for n in dims])
    bigger = [b for b in (16, 32) if b > want]
    assert want == 8 or leaves >= 64
    assert all(np.prod([-(-n // b) for n in dims]) < 64 for b in bigger)


@pytest.mark.parametrize("brick", [8, 16, 32, 64, 128])
def test_good_brick_sizes(brick, data):
    assert tspvol.build(data, brick=brick, progress=False).brick == brick


# --------------------------------------------------------------------------- tolerances and steps
@pytest.mark.parametrize("bad", [-1e-9, -1.0, -math.inf, math.nan])
@pytest.mark.parametrize("which", ["spatial_tol", "temporal_tol"])
def test_bad_tolerance_render_and_select(bad, which, tree, renderer, baseline):
    kw = {"spatial_tol": 0.0, "temporal_tol": 0.0, which: bad}
    with pytest.raises(E.ParameterError) as ei:
        renderer.render(1, **kw)
    check(ei, E.ParameterError, ValueError, which)
    with pytest.raises(E.ParameterError) as ei:
        tree.select(1, **kw)
    check(ei, E.ParameterError, ValueError, which)
    with pytest.raises(E.ParameterError):
        list(renderer.iter_time([0], **kw))
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("bad", ["0.1", None, [0.1]])
def test_tolerance_of_wrong_type(bad, tree, renderer):
    with pytest.raises(E.InputTypeError):
        renderer.render(1, bad, 0.0)
    with pytest.raises(E.InputTypeError):
        tree.select(1, 0.0, bad)


def test_infinite_tolerance_is_allowed(tree, renderer):
    sel = tree.select(1, math.inf, math.inf)
    assert len(sel["node"]) == 1 and sel["kind"][0] == 0  # the root as MEAN
    f = renderer.render(1, math.inf, math.inf)
    assert f.stats["items_mean"] + f.stats["items_skipped"] == 1


@pytest.mark.parametrize("t", [-1, T, T + 5, -T, 2**40])
def test_step_out_of_range(t, tree, renderer, baseline):
    for call in (lambda: renderer.render(t), lambda: renderer.render_reference(t), lambda: tree.select(t, 0.0, 0.0),
                 lambda: renderer.render(t, 0.1, 0.1)):
        with pytest.raises(E.StepOutOfRangeError) as ei:
            call()
        check(ei, E.StepOutOfRangeError, (ValueError, IndexError), str(t))
    still_works(renderer, tree, baseline)


def test_absurd_step_out_of_range(renderer):
    with pytest.raises(E.StepOutOfRangeError):
        renderer.render(2**70)


@pytest.mark.parametrize("t", [1.0, 1.5, "1", None, np.float64(1.0), True])
def test_non_integer_step(t, tree, renderer, baseline):
    for call in (lambda: renderer.render(t), lambda: renderer.render_reference(t), lambda: tree.select(t)):
        with pytest.raises(E.InputTypeError) as ei:
            call()
        check(ei, E.InputTypeError, TypeError)
    still_works(renderer, tree, baseline)


def test_numpy_integer_step_is_a_step(renderer, baseline):
    assert np.array_equal(renderer.render(np.int64(1)).image, baseline["tsp"])
    assert np.array_equal(renderer.render_reference(np.int32(1)).image, baseline["ref"])


# --------------------------------------------------------------------------- image size
@pytest.mark.parametrize("w,h", [(0, 10), (10, 0), (100000, 10), (10, 100000), (0, 0)])
def test_bad_image_size(w, h, tree, tf, renderer, baseline):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(tree, w, h, transfer_function=tf)
    bad = w if w in (0, 100000) else h
    check(ei, E.ParameterError, ValueError, str(bad))
    with pytest.raises(E.ParameterError):
        renderer.size = (w, h)
    assert renderer.size == (23, 19)
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("w,h", [(-1, 10), (10, -1), (-5, -5), (2**64, 10), (-2**70, 10)])
def test_negative_or_absurd_image_size(w, h, tree, tf, renderer, baseline):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(tree, w, h, transfer_function=tf)
    # The message names the side and the value given.
    bad = ("width", w) if w < 0 or w > 2**32 else ("height", h)
    check(ei, E.ParameterError, ValueError, f"{bad[0]} must be 1 to 16384 pixels, got {bad[1]}")
    with pytest.raises(E.ParameterError):
        renderer.size = (w, h)
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("w", [10.0, "10", None])
def test_image_size_of_wrong_type(w, tree, tf):
    with pytest.raises(E.InputTypeError):
        tspvol.Renderer(tree, w, 10, transfer_function=tf)


# --------------------------------------------------------------------------- cameras
def grid_center(tree):
    _, nz, ny, nx = tree.shape
    o, s = np.asarray(tree.origin), np.asarray(tree.spacing)
    return o + (np.array([nx, ny, nz]) - 1) * s / 2


def test_orthographic_camera_inside_the_volume(tree, tf, renderer, baseline):
    c = grid_center(tree)
    for look in (c + (0, 0, -5), c + (3, 2, 1)):
        cam = tspvol.Camera(tuple(c + (0.5, 0.25, 0.1)), tuple(look))
        with pytest.raises(E.CameraError) as ei:
            tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
        check(ei, E.CameraError, ValueError, "orthographic")
        with pytest.raises(E.CameraError):
            renderer.camera = cam
        with pytest.raises(E.CameraError):
            tree.select(1, 0.0, 0.0, cam)
    still_works(renderer, tree, baseline)


def test_orthographic_camera_behind_the_volume(tree, tf, renderer, baseline):
    """Outside the volume but looking away from it (or with part of it behind the plane)."""
    c = grid_center(tree)
    _, nz, ny, nx = tree.shape
    for pos, look in [
        (c + (0, 0, 40), c + (0, 0, 80)),  # +z side looking +z
        (c + (-50, 0, 0), c + (-60, 1, 0)),  # -x side looking -x
        (c + (30, 0, 0), c + (30, 0, -10)),  # beside the box: its image plane cuts the box
    ]:
        cam = tspvol.Camera(tuple(pos), tuple(look))
        with pytest.raises(E.CameraError) as ei:
            tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
        check(ei, E.CameraError, ValueError)
        with pytest.raises(E.CameraError):
            renderer.camera = cam
    assert renderer.camera == tspvol.Camera.orbit(tree, 30, 20)
    still_works(renderer, tree, baseline)


def test_a_camera_too_far_for_float32_sample_positions(tree, tf, renderer, baseline):
    """Sample positions are float32 in voxel space: a field of view so narrow that the eye is
    about 1e8 voxels away (or an orthographic camera as far) would put every sample off
    its place, so the camera is refused, naming the distance; a narrow 0.5 degrees is not."""
    c = grid_center(tree)
    for cam in (tspvol.Camera.orbit(tree, 30, 20, fov=1e-5), tspvol.Camera(tuple(c + (0, 0, 1e8)), tuple(c))):
        with pytest.raises(E.CameraError) as ei:
            tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
        check(ei, E.CameraError, ValueError, "voxels from", "closer")
        with pytest.raises(E.CameraError):
            renderer.camera = cam
    narrow = tspvol.Renderer(tree, 16, 12, camera=tspvol.Camera.orbit(tree, 30, 20, fov=0.5), transfer_function=tf)
    assert narrow.render(1).stats["samples"] > 0
    still_works(renderer, tree, baseline)


def test_perspective_camera_inside_is_accepted(tree, tf):
    c = grid_center(tree)
    cam = tspvol.Camera(tuple(c + (0.5, 0.25, 0.1)), tuple(c + (3, 2, 1)), fov=70)
    r = tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
    f, ref = r.render(1), r.render_reference(1)
    assert np.all(ref.image[..., 3] > 0)  # every ray starts inside the grid
    assert max_diff(f, ref) <= 1e-5
    assert len(tree.select(1, 0.0, 0.0, cam)["node"]) > 0


def test_perspective_camera_looking_away_renders_nothing(tree, tf):
    c = grid_center(tree)
    cam = tspvol.Camera(tuple(c + (0, 0, 40)), tuple(c + (0, 0, 80)), fov=40)
    r = tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
    f, ref = r.render(1), r.render_reference(1)
    assert np.all(f.image == 0) and np.all(ref.image == 0)
    assert f.stats["samples"] == 0 == ref.stats["samples"]


@pytest.mark.parametrize("fov", [None, 40.0])
def test_degenerate_cameras(fov, tree, tf, renderer, baseline):
    c = tuple(grid_center(tree) + (0, 0, 60))
    cases = [
        (dict(position=c, look_at=c), "look_at"),
        (dict(position=c, look_at=(c[0], c[1], c[2] - 10), up=(0, 0, 1)), "up"),
        (dict(position=c, look_at=(c[0], c[1], c[2] - 10), up=(0, 0, -3)), "up"),
        (dict(position=c, look_at=(c[0], c[1], c[2] - 10), up=(0, 0, 0)), "up"),
        (dict(position=(c[0] + 5, c[1] + 5, c[2]), look_at=(c[0], c[1], c[2] - 60), up=(5, 5, 60)), "up"),
    ]
    for kw, word in cases:
        with pytest.raises(E.CameraError) as ei:
            cam = tspvol.Camera(**kw, fov=fov)
            tspvol.Renderer(tree, 16, 12, camera=cam, transfer_function=tf)
        check(ei, E.CameraError, ValueError, word)
        with pytest.raises(E.CameraError):
            renderer.camera = tspvol.Camera(**kw, fov=fov)
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize(
    "kw",
    [dict(fov=0.0), dict(fov=180.0), dict(fov=-10.0), dict(fov=math.nan), dict(height=0.0), dict(height=-1.0),
     dict(height=math.inf), dict(position=(0, math.nan, 100))],
)
def test_bad_camera_parameters(kw):
    args = dict(position=(10, 8, 100), look_at=(10, 8, 6))
    args.update(kw)
    with pytest.raises(E.CameraError) as ei:
        tspvol.Camera(**args)
    check(ei, E.CameraError, ValueError, next(iter(kw)))


@pytest.mark.parametrize("kw", [dict(zoom=0.0), dict(zoom=-1.0), dict(zoom=math.nan), dict(fov=0.0), dict(fov=200.0),
                                dict(azimuth=math.inf)])
def test_bad_orbit_parameters(kw, tree):
    with pytest.raises(E.InvalidInputError) as ei:
        tspvol.Camera.orbit(tree, **kw)
    check(ei, E.InvalidInputError, ValueError)


def test_camera_of_wrong_type(tree, renderer, baseline):
    with pytest.raises(E.InputTypeError):
        tspvol.Renderer(tree, 8, 8, camera=((0, 0, 50), (0, 0, 0)))
    with pytest.raises(E.InputTypeError):
        renderer.camera = "front"
    with pytest.raises(E.InputTypeError):
        tree.select(1, 0.0, 0.0, camera=(0, 0, 50))
    with pytest.raises(E.InputTypeError):
        tspvol.Camera((0, 0), (0, 0, 1))
    still_works(renderer, tree, baseline)


# --------------------------------------------------------------------------- transfer function
def _tf_error(tree, renderer, cls, *words, **tf_kw):
    """The bad transfer function is refused either when made or when given to a renderer
    (new or existing); the existing renderer keeps its transfer function."""
    old = renderer.transfer_function
    with pytest.raises(cls) as ei:
        tf = tspvol.TransferFunction(**tf_kw)
        tspvol.Renderer(tree, 8, 8, transfer_function=tf)
    msg = check(ei, cls, ValueError, *words)
    try:
        tf = tspvol.TransferFunction(**tf_kw)
    except cls:
        pass
    else:
        with pytest.raises(cls):
            renderer.transfer_function = tf
    assert renderer.transfer_function == old
    return msg


@pytest.mark.parametrize("points", [[(2.0, 0.0), (1.0, 0.5)], [(0.0, 0.1), (3.0, 0.2), (2.0, 0.3)]])
def test_opacity_points_out_of_order(points, tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, "order", opacity=points)
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("alpha", [1.5, -0.1, math.nan, math.inf])
def test_alpha_outside_unit_interval(alpha, tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, "alpha", opacity=[(0.0, 0.1), (2.0, alpha)])
    still_works(renderer, tree, baseline)


def test_opacity_value_not_finite(tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, opacity=[(math.nan, 0.1)])
    _tf_error(tree, renderer, E.ParameterError, opacity=[])
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("name", ["nope", "viridiss", "Gray ", ""])
def test_unknown_colour_map(name, tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, "colour map", repr(name), colormap=name)
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("scale", ["sqrt", "Log", "", "lin"])
def test_unknown_scale(scale, tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, "scale", repr(scale), scale=scale)
    still_works(renderer, tree, baseline)


def test_bad_colour_range(tree, renderer, baseline):
    _tf_error(tree, renderer, E.ParameterError, "range", range=(2.0, 1.0))
    _tf_error(tree, renderer, E.ParameterError, "range", range=(1.0, 1.0))
    _tf_error(tree, renderer, E.ParameterError, "log", range=(0.0, 2.0), scale="log")
    still_works(renderer, tree, baseline)


def test_log_scale_over_non_positive_data_needs_a_range(data):
    # No value above 0: the default range cannot be chosen on a log scale.
    negative = build(-data, brick=8)
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(negative, 8, 8, transfer_function=tspvol.TransferFunction(scale="log"))
    check(ei, E.ParameterError, ValueError, "log")
    # Opacity given and no range: the colour map spans the data's range, which a log scale
    # cannot when it reaches 0 or below.
    signed = build(data - data.mean(), brick=8)
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(signed, 8, 8, transfer_function=tspvol.TransferFunction(opacity=[(0.0, 0.1)], scale="log"))
    check(ei, E.ParameterError, ValueError, "log")
    # Left out, the range is chosen among the values above 0.
    chosen = tspvol.Renderer(signed, 8, 8, transfer_function=tspvol.TransferFunction(scale="log")).transfer_function
    assert chosen.range[0] > 0 and chosen.range[1] <= float(np.max(data - data.mean())) + 1e-6
    # with an explicit positive range it renders
    tf = tspvol.TransferFunction(scale="log", range=(0.1, 1.0), opacity=[(0.0, 0.1)])
    f = tspvol.Renderer(signed, 8, 8, transfer_function=tf).render(0)
    assert f.image[..., 3].max() > 0


def test_transfer_function_of_wrong_type(tree, renderer, baseline):
    with pytest.raises(E.InputTypeError):
        tspvol.Renderer(tree, 8, 8, transfer_function="viridis")
    with pytest.raises(E.InputTypeError):
        renderer.transfer_function = [(0, 0.1)]
    with pytest.raises(E.InputTypeError):
        tspvol.TransferFunction(opacity=[0.1, 0.2])
    still_works(renderer, tree, baseline)


# --------------------------------------------------------------------------- renderer settings
@pytest.mark.parametrize("budget", ["lots", "", "12 parsecs", "-5MB", "0", "0MB", "1.2.3MB", "MB", "inf", "nan", 0, -1])
def test_bad_memory_budget(budget, tree, tf, renderer, baseline):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(tree, 8, 8, transfer_function=tf, memory_budget=budget)
    check(ei, E.ParameterError, ValueError, "memory_budget")
    still_works(renderer, tree, baseline)


@pytest.mark.parametrize("budget,want", [("512MB", (512 * 10**6, 512 * 2**20)), ("2GiB", 2 * 2**30), ("1 kb", (1000, 1024)),
                                         (12345, 12345), ("1.5MiB", int(1.5 * 2**20)), ("300 MiB", 300 * 2**20)])
def test_good_memory_budget(budget, want, tree, tf):
    got = tspvol.Renderer(tree, 8, 8, transfer_function=tf, memory_budget=budget).cache_usage["budget"]
    # "MB" / "kb" may be read as SI or binary units; "MiB" / "GiB" and plain ints are exact
    assert got in want if isinstance(want, tuple) else got == want


@pytest.mark.parametrize("budget", [[1], True, (1, "MB")])
def test_memory_budget_of_wrong_type(budget, tree, tf):
    with pytest.raises(E.InputTypeError):
        tspvol.Renderer(tree, 8, 8, transfer_function=tf, memory_budget=budget)


def test_absurd_memory_budget(tree, tf):
    with pytest.raises(E.TspvolError):
        tspvol.Renderer(tree, 8, 8, transfer_function=tf, memory_budget=2**70)


@pytest.mark.parametrize("kw,word", [(dict(step=0.0), "step"), (dict(step=-0.5), "step"), (dict(step=math.nan), "step"),
                                     (dict(step=math.inf), "step"), (dict(threads=0), "threads"),
                                     (dict(threads=-2), "threads"), (dict(termination=0.0), "termination"),
                                     (dict(termination=1.5), "termination"), (dict(background=(2, 0, 0)), "background"),
                                     (dict(background=(0.5, 0.5, -0.1)), "background")])
def test_bad_renderer_settings(kw, word, tree, tf, renderer, baseline):
    with pytest.raises(E.ParameterError) as ei:
        tspvol.Renderer(tree, 8, 8, transfer_function=tf, **kw)
    check(ei, E.ParameterError, ValueError, word)
    if "step" in kw:
        with pytest.raises(E.ParameterError):
            renderer.step = kw["step"]
        assert renderer.step == 0.5
    still_works(renderer, tree, baseline)


def test_renderer_needs_a_tree(data):
    with pytest.raises(E.InputTypeError):
        tspvol.Renderer(data, 8, 8)
    with pytest.raises(E.InputTypeError):
        tspvol.Camera.orbit(data)


# --------------------------------------------------------------------------- files
@pytest.mark.parametrize("name", ["missing.tsp", "no/such/dir/store"])
def test_open_missing_path(name, tmp_path):
    path = str(tmp_path / name)
    with pytest.raises(E.StoreNotFoundError) as ei:
        tspvol.open(path)
    check(ei, E.StoreNotFoundError, FileNotFoundError, name.split("/")[-1])
    # also caught by plain FileNotFoundError handlers
    with pytest.raises(FileNotFoundError):
        tspvol.open(path)
