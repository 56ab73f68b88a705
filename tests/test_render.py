"""Rendering tests of tspvol, written from DESIGN.md ("Rendering", "Traversal", "Public
surface"): every test checks pixels or counters against an independent computation
(the reference renderer, a closed-form alpha, numpy sample counts, the selection of
``Tree.select``, the raw data), never only that a call runs.
"""

from __future__ import annotations

import functools
import io
import math

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001  (imports tspvol, retrying while the core is rebuilt)
from render_helpers import (
    DATA,
    MEAN,
    assert_not_blank,
    build,
    colormap_rgb,
    count_samples_1d,
    expected_visibility,
    item_keys,
    max_diff,
    node_bounds,
    opacity_ramp,
    ortho_pixel_offsets,
    own_range,
    padded_range,
    sample_alpha,
    smooth_series,
)

TOL = 1e-5


# --------------------------------------------------------------------------- geometry
def world_box(tree):
    """(lo, hi) of the grid's box in world units, (x, y, z) order."""
    _, nz, ny, nx = tree.shape
    o = np.asarray(tree.origin, dtype=np.float64)
    s = np.asarray(tree.spacing, dtype=np.float64)
    return o, o + (np.array([nx, ny, nz]) - 1) * s


def center_diag(tree):
    lo, hi = world_box(tree)
    return (lo + hi) / 2, float(np.linalg.norm(hi - lo))


def side_camera(tree, axis, sign, fov=None, distance=1.6):
    """A camera on one of the six sides, looking at the centre along an axis."""
    c, diag = center_diag(tree)
    e = np.zeros(3)
    e[axis] = sign
    pos = c + e * distance * diag
    up = (0.0, 0.0, 1.0) if axis == 1 else (0.0, 1.0, 0.0)
    height = None if fov is not None else 1.05 * diag
    return tspvol.Camera(tuple(pos), tuple(c), up, fov=fov, height=height)


def oblique_camera(tree, fov):
    c, diag = center_diag(tree)
    d = np.array([1.0, 0.7, -0.4])
    d /= np.linalg.norm(d)
    pos = c + 1.7 * diag * d
    return tspvol.Camera(tuple(pos), tuple(c), (0.2, 1.0, 0.3), fov=fov, height=None if fov else 0.9 * diag)


def inside_camera(tree, fov=75.0):
    c, _ = center_diag(tree)
    s = np.asarray(tree.spacing)
    pos = c + np.array([1.3, -0.7, 0.4]) * s
    look = c + np.array([10.0, 3.0, -5.0]) * s
    return tspvol.Camera(tuple(pos), tuple(look), (0.0, 1.0, 0.0), fov=fov)


def beside_camera(tree, fov=100.0):
    """A perspective eye just outside the box, looking along it, so that part of the volume
    is behind the eye (footprints cannot be found by projecting every corner)."""
    lo, hi = world_box(tree)
    c = (lo + hi) / 2
    pos = (hi[0] + 2.0, c[1], c[2])
    return tspvol.Camera(pos, (c[0], c[1], lo[2] - 20.0), (0.0, 1.0, 0.0), fov=fov)


# --------------------------------------------------------------------------- trees
GRIDS = {
    # name: (shape (T, nz, ny, nx), brick, spacing, origin)
    "odd_b8": ((3, 19, 23, 37), 8, None, None),
    "odd_b16": ((3, 19, 23, 37), 16, None, None),
    "aniso_b8": ((2, 21, 17, 29), 8, (1.0, 0.5, 2.0), (5.0, -3.0, 10.0)),
}


@functools.lru_cache(maxsize=None)
def grid_data(name):
    shape = GRIDS[name][0]
    d = smooth_series(*shape, seed=len(name))
    d.setflags(write=False)
    return d


@functools.lru_cache(maxsize=None)
def grid_tree(name):
    _, brick, spacing, origin = GRIDS[name]
    return build(grid_data(name), brick=brick, spacing=spacing, origin=origin)


def default_tf(tree, colormap="viridis"):
    # Opacity per world unit (not per voxel length): on the anisotropic grid a ray then stays
    # below the termination threshold, so that both renderers take the same samples.
    lo, hi = tree.value_range
    return tspvol.TransferFunction(colormap, opacity_ramp(lo, hi, 0.03, 0.3), unit=1.0)


# --------------------------------------------------------------------------- tol 0 == reference
CAMERAS = {
    "orbit_ortho": lambda tr: tspvol.Camera.orbit(tr, 30, 20),
    "orbit_persp": lambda tr: tspvol.Camera.orbit(tr, 30, 20, fov=40),
    "orbit_ortho_zoom": lambda tr: tspvol.Camera.orbit(tr, 200, -35, zoom=2.5),
    "orbit_persp_zoom": lambda tr: tspvol.Camera.orbit(tr, 123, 47, zoom=1.8, fov=55),
    "orbit_top": lambda tr: tspvol.Camera.orbit(tr, 0, 90),
    "orbit_bottom_persp": lambda tr: tspvol.Camera.orbit(tr, 10, -90, fov=30),
    "oblique_persp": lambda tr: oblique_camera(tr, 35.0),
    "oblique_ortho": lambda tr: oblique_camera(tr, None),
    "inside_persp": lambda tr: inside_camera(tr),
    "beside_persp": lambda tr: beside_camera(tr),
}
for _axis in range(3):
    for _sign in (1, -1):
        _n = f"side_{'xyz'[_axis]}{'+' if _sign > 0 else '-'}"
        CAMERAS[_n + "_ortho"] = functools.partial(lambda tr, a, s: side_camera(tr, a, s), a=_axis, s=_sign)
        CAMERAS[_n + "_persp"] = functools.partial(lambda tr, a, s: side_camera(tr, a, s, fov=45.0), a=_axis, s=_sign)

# (grid, camera, width, height, shading)
REF_CASES = [
    ("odd_b8", "orbit_ortho", 37, 29, False),
    ("odd_b8", "orbit_ortho", 37, 29, True),
    ("odd_b8", "orbit_persp", 37, 29, False),
    ("odd_b8", "orbit_persp", 37, 29, True),
    ("odd_b8", "orbit_ortho", 1, 1, False),
    ("odd_b8", "orbit_persp", 1, 1, True),
    ("odd_b8", "orbit_persp", 64, 17, False),
    ("odd_b8", "orbit_ortho", 17, 64, True),
    ("odd_b8", "orbit_ortho_zoom", 31, 23, True),
    ("odd_b8", "orbit_persp_zoom", 31, 23, False),
    ("odd_b8", "orbit_top", 33, 27, True),
    ("odd_b8", "orbit_bottom_persp", 33, 27, False),
    ("odd_b8", "oblique_persp", 41, 31, True),
    ("odd_b8", "oblique_ortho", 41, 31, False),
    ("odd_b8", "inside_persp", 37, 29, True),
    ("odd_b8", "inside_persp", 37, 29, False),
    ("odd_b8", "beside_persp", 33, 25, True),
    ("aniso_b8", "beside_persp", 33, 25, False),
    ("odd_b16", "orbit_ortho", 31, 23, True),
    ("odd_b16", "orbit_persp", 64, 17, False),
    ("odd_b16", "oblique_persp", 37, 29, True),
    ("odd_b16", "inside_persp", 31, 23, False),
    ("aniso_b8", "orbit_ortho", 37, 29, True),
    ("aniso_b8", "orbit_persp", 37, 29, False),
    ("aniso_b8", "oblique_ortho", 31, 23, True),
    ("aniso_b8", "inside_persp", 37, 29, True),
]
for _axis in "xyz":
    for _sign in "+-":
        REF_CASES.append(("odd_b8", f"side_{_axis}{_sign}_ortho", 31, 23, _sign == "+"))
        REF_CASES.append(("aniso_b8", f"side_{_axis}{_sign}_persp", 29, 31, _sign == "-"))
        REF_CASES.append(("odd_b16", f"side_{_axis}{_sign}_ortho", 23, 19, _axis == "y"))


@pytest.mark.parametrize(
    "grid,cam,w,h,shading", REF_CASES, ids=[f"{g}-{c}-{w}x{h}-{'shade' if s else 'flat'}" for g, c, w, h, s in REF_CASES]
)
def test_tolerance_zero_equals_reference(grid, cam, w, h, shading):
    tree = grid_tree(grid)
    camera = CAMERAS[cam](tree)
    r = tspvol.Renderer(tree, w, h, camera=camera, transfer_function=default_tf(tree), shading=shading)
    t = 1
    frame = r.render(t)
    ref = r.render_reference(t)
    assert frame.image.shape == ref.image.shape == (h, w, 4)
    assert_not_blank(ref)
    d = max_diff(frame, ref)
    assert d <= TOL, f"max |TSP - reference| = {d:.3g} > {TOL}"
    assert frame.stats["samples"] == ref.stats["samples"] > 0
    # At ts = tt = 0 every selected item is DATA over [t, t] and is drawn (opacity > 0).
    sel = tree.select(t, 0.0, 0.0, camera)
    assert np.all(sel["kind"] == DATA) and np.all(sel["a"] == t) and np.all(sel["b"] == t)
    assert frame.stats["items_mean"] == 0
    assert frame.stats["items_data"] == len(sel["node"])


@pytest.mark.parametrize("step", [1.0, 0.13, 3.7])
def test_tolerance_zero_equals_reference_other_steps(step):
    tree = grid_tree("odd_b8")
    r = tspvol.Renderer(tree, 31, 23, camera=tspvol.Camera.orbit(tree, 60, 30, fov=40), transfer_function=default_tf(tree),
                        step=step, shading=True)
    frame, ref = r.render(1), r.render_reference(1)
    assert_not_blank(ref)
    assert max_diff(frame, ref) <= TOL
    assert frame.stats["samples"] == ref.stats["samples"] > 0


@pytest.mark.parametrize("threshold", [0.9, 0.99])
def test_early_termination_difference_is_bounded(threshold):
    """DESIGN.md: item-wise termination differs from monolithic termination by at most
    1 - threshold (in accumulated opacity and premultiplied colour); the TSP renderer takes
    at least the reference's samples."""
    tree = grid_tree("odd_b8")
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.2, 0.9))
    r = tspvol.Renderer(tree, 33, 25, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf, termination=threshold)
    f, ref = r.render(1), r.render_reference(1)
    pa = f.image.astype(np.float64)
    pb = ref.image.astype(np.float64)
    pa[..., :3] *= pa[..., 3:4]
    pb[..., :3] *= pb[..., 3:4]
    assert np.max(np.abs(pa - pb)) <= 1 - threshold + TOL
    assert (pb[..., 3] >= threshold - TOL).mean() > 0.2, "the threshold should be reached on many rays"
    assert f.stats["samples"] >= ref.stats["samples"]
    # without reaching the threshold (default 0.999999) the images agree
    r2 = tspvol.Renderer(tree, 33, 25, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf)
    assert max_diff(r2.render(1), r2.render_reference(1)) <= TOL


@pytest.mark.parametrize("x", [8.0 - 1e-12, 16.0 - 1e-10])
def test_inside_eye_just_below_a_split_plane(x):
    tree = grid_tree("odd_b8")  # leaves split x at 8, 16, 24, 32
    cam = tspvol.Camera((x, 11.3, 9.2), (x - 20.0, 11.3, 9.2), fov=60.0)
    r = tspvol.Renderer(tree, 33, 25, camera=cam, transfer_function=default_tf(tree))
    frame, ref = r.render(1), r.render_reference(1)
    assert_not_blank(ref)
    assert frame.stats["samples"] == ref.stats["samples"]
    assert max_diff(frame, ref) <= TOL


@pytest.mark.parametrize("x", [8.0, 8.0 + 1e-12, 24.0 + 2e-8, 8.0 - 1e-5])
def test_inside_eye_on_or_near_a_split_plane(x):
    tree = grid_tree("odd_b8")
    for look_dx in (-20.0, 20.0):
        cam = tspvol.Camera((x, 11.3, 9.2), (x + look_dx, 11.3, 9.2), fov=60.0)
        r = tspvol.Renderer(tree, 33, 25, camera=cam, transfer_function=default_tf(tree), shading=True)
        frame, ref = r.render(1), r.render_reference(1)
        assert_not_blank(ref)
        assert max_diff(frame, ref) <= TOL


@pytest.mark.parametrize("seed", range(6))
def test_random_views_equal_reference(seed):
    """Seeded random grids, bricks, spacings, cameras (orbit, hand-made, inside), image sizes,
    steps and shading: tol 0 equals the reference and takes the same samples."""
    rng = np.random.default_rng(1000 + seed)
    shape = (2, *rng.integers(9, 34, size=3))
    spacing = tuple(rng.uniform(0.4, 2.0, size=3)) if seed % 2 else None
    origin = tuple(rng.uniform(-20, 20, size=3)) if seed % 3 else None
    data = smooth_series(*shape, seed=seed)
    tree = build(data, brick=int(rng.choice([8, 16])), spacing=spacing, origin=origin)
    tf = default_tf(tree, colormap=str(rng.choice(["viridis", "magma", "turbo", "coolwarm"])))
    lo, hi = world_box(tree)
    c, diag = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    for i in range(8):
        w, h = (int(v) for v in rng.integers(1, 48, size=2))
        kind = i % 4
        if kind == 0:
            cam = tspvol.Camera.orbit(tree, rng.uniform(0, 360), rng.uniform(-89, 89), rng.uniform(0.5, 2.5))
        elif kind == 1:
            cam = tspvol.Camera.orbit(tree, rng.uniform(0, 360), rng.uniform(-89, 89), rng.uniform(0.5, 2.5),
                                      fov=rng.uniform(10, 120))
        elif kind == 2:
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            fov = None if rng.random() < 0.5 else rng.uniform(10, 90)
            cam = tspvol.Camera(tuple(c + 1.5 * diag * d), tuple(c + rng.normal(size=3)), tuple(rng.normal(size=3)),
                                fov=fov, height=None if fov else rng.uniform(0.3, 1.5) * diag)
        else:
            pos = lo + rng.uniform(0.05, 0.95, size=3) * (hi - lo)
            cam = tspvol.Camera(tuple(pos), tuple(pos + rng.normal(size=3)), tuple(rng.normal(size=3)),
                                fov=rng.uniform(20, 120))
        r = tspvol.Renderer(tree, w, h, camera=cam, transfer_function=tf, step=float(rng.uniform(0.2, 1.5)),
                            shading=bool(rng.random() < 0.5))
        f, ref = r.render(1), r.render_reference(1)
        assert max_diff(f, ref) <= TOL, f"view {i}: {cam}, {w}x{h}"
        if ref.image[..., 3].max() < 0.99999:
            assert f.stats["samples"] == ref.stats["samples"], f"view {i}"
        else:  # rays that reach the termination threshold stop item-wise in the TSP renderer
            assert f.stats["samples"] >= ref.stats["samples"], f"view {i}"


def test_reference_differs_between_steps_and_tsp_follows():
    """The tol-0 comparison is not trivially satisfied: different steps give different
    reference images and the TSP frame at t matches the reference at t, not at t+1."""
    tree = grid_tree("odd_b8")
    r = tspvol.Renderer(tree, 37, 29, camera=tspvol.Camera.orbit(tree, 30, 20, fov=40), transfer_function=default_tf(tree))
    f0, f1 = r.render(0), r.render(1)
    r0, r1 = r.render_reference(0), r.render_reference(1)
    assert max_diff(r0, r1) > 1e-2
    assert max_diff(f0, r0) <= TOL and max_diff(f1, r1) <= TOL
    assert max_diff(f1, r0) > 1e-2


def test_inside_camera_sees_everything_around_it():
    """A perspective eye inside the volume: every pixel's ray starts inside the grid, so
    every pixel has some opacity (the opacity function is positive everywhere)."""
    tree = grid_tree("odd_b8")
    r = tspvol.Renderer(tree, 31, 23, camera=inside_camera(tree, 90.0), transfer_function=default_tf(tree))
    frame, ref = r.render(0), r.render_reference(0)
    assert np.all(ref.image[..., 3] > 0)
    assert max_diff(frame, ref) <= TOL


# --------------------------------------------------------------------------- MEAN items
CONST_TF = dict(colormap="viridis", range=(0.0, 255.0))


@pytest.mark.parametrize("fov", [None, 40.0])
@pytest.mark.parametrize("shading", [False, True])
def test_mean_of_constant_field_equals_sampling(fov, shading):
    data = np.full((3, 21, 19, 23), 100.0, dtype=np.float32)
    tree = build(data, brick=8)
    tf = tspvol.TransferFunction(opacity=[(0.0, 0.08), (200.0, 0.08)], **CONST_TF)
    r = tspvol.Renderer(tree, 37, 29, camera=tspvol.Camera.orbit(tree, 35, 25, fov=fov), transfer_function=tf, shading=shading)
    mean = r.render(1, 1e-6, 1e-6)
    dat = r.render(1, 0.0, 0.0)
    ref = r.render_reference(1)
    assert mean.stats["items_mean"] > 0 and mean.stats["items_data"] == 0
    assert dat.stats["items_data"] > 0 and dat.stats["items_mean"] == 0
    assert mean.stats["samples"] == 0  # a MEAN item takes no samples
    assert_not_blank(ref)
    assert max_diff(mean, dat) <= TOL
    assert max_diff(mean, ref) <= TOL
    # Straight alpha: the colour is the colour map at 100 wherever anything is drawn.
    want = colormap_rgb("viridis", 100.0 / 255.0)
    covered = mean.image[..., 3] > 1e-3
    assert covered.sum() > 50
    assert np.max(np.abs(mean.image[covered][:, :3] - want)) <= TOL


def const_region_data():
    """Constant 1.5 for x <= 17 (so the bricks [0, 8) and [8, 16) and every voxel their
    samples and gradients read are constant), smooth and time-varying elsewhere."""
    d = smooth_series(3, 20, 22, 40, seed=7)
    d[:, :, :, :18] = 1.5
    return d


@pytest.mark.parametrize("fov", [None, 50.0])
@pytest.mark.parametrize("shading", [False, True])
def test_mean_items_in_constant_region_equal_data(fov, shading):
    data = const_region_data()
    tree = build(data, brick=8)
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("plasma", opacity_ramp(lo, hi, 0.05, 0.3))
    cam = tspvol.Camera.orbit(tree, -60, 25, fov=fov)
    r = tspvol.Renderer(tree, 41, 33, camera=cam, transfer_function=tf, shading=shading)
    mixed = r.render(1, 1e-9, 1e-9)
    exact = r.render(1, 0.0, 0.0)
    ref = r.render_reference(1)
    assert mixed.stats["items_mean"] > 0, "the constant region should give MEAN items"
    assert mixed.stats["items_data"] > 0
    # The MEAN items cover exactly the nodes whose own voxels are constant over the span.
    sel = tree.select(1, 1e-9, 1e-9, cam)
    b = node_bounds(tree)
    for n, a, bb, k in zip(sel["node"], sel["a"], sel["b"], sel["kind"]):
        x0, x1, y0, y1, z0, z1 = b[int(n)]
        block = data[a : bb + 1, z0:z1, y0:y1, x0:x1]
        assert (int(k) == MEAN) == bool(block.min() == block.max())
    assert_not_blank(ref)
    assert max_diff(mixed, exact) <= TOL
    assert max_diff(mixed, ref) <= TOL


AXIS_CASES = [
    # (view axis, sign of the side the camera is on, spacing, origin)
    (2, 1, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
    (2, -1, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
    (0, 1, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
    (1, -1, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
    (0, -1, (0.5, 1.25, 2.0), (3.0, -2.0, 7.0)),
    (1, 1, (0.5, 1.25, 2.0), (3.0, -2.0, 7.0)),
    (2, 1, (0.5, 1.25, 2.0), (3.0, -2.0, 7.0)),
]


def axis_view(c_val, tf, axis=2, sign=1, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), dt=0.37, W=37, H=29):
    """A constant field c_val and an orthographic camera looking straight down ``axis`` from
    the ``sign`` side. Returns the renderer, the number k of samples every ray through the
    box takes (counted in numpy from the sample positions k * dt of DESIGN.md) and masks of
    the pixels whose rays are well inside / well outside the box."""
    shape = (2, 13, 17, 21)  # T, nz, ny, nx
    data = np.full(shape, c_val, dtype=np.float32)
    tree = build(data, brick=8, spacing=spacing, origin=origin)
    lo, hi = world_box(tree)
    center = (lo + hi) / 2
    e = np.zeros(3)
    e[axis] = sign
    pos = center + e * ((hi[axis] - lo[axis]) / 2 + 7.3137)
    up = np.array([0.0, 0.0, 1.0]) if axis == 1 else np.array([0.0, 1.0, 0.0])
    others = [a for a in range(3) if a != axis]
    view_h = 1.4 * max(hi[a] - lo[a] for a in others)
    cam = tspvol.Camera(tuple(pos), tuple(center), tuple(up), height=view_h)
    r = tspvol.Renderer(tree, W, H, camera=cam, transfer_function=tf, step=dt)

    # Pixel rays: origin on the image plane through the camera, direction forward.
    forward = -e
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    up2 = np.cross(right, forward)
    sx, sy = ortho_pixel_offsets(W, H, view_h)
    origins = pos[None, None, :] + sx[None, :, None] * right + sy[:, None, None] * up2  # (H, W, 3)
    # The step is in voxel lengths l (the smallest spacing): samples are dt * l world units apart.
    voxel_length = min(spacing)
    k, positions = count_samples_1d(pos[axis], dt * voxel_length, forward[axis], lo[axis], hi[axis], kmax=1000)
    margin = np.min(np.abs(np.concatenate([positions - lo[axis], positions - hi[axis]])))
    assert margin > 1e-3, "pick a camera distance that keeps samples off the box faces"
    assert k > 10
    inside = np.ones((H, W), bool)
    outside = np.zeros((H, W), bool)
    for a in others:
        p = origins[..., a]
        inside &= (p > lo[a] + 1e-3) & (p < hi[a] - 1e-3)
        outside |= (p < lo[a] - 1e-3) | (p > hi[a] + 1e-3)
    assert inside.sum() > 100 and outside.sum() > 20
    return r, k, inside, outside


def check_closed_form(r, inside, outside, want_alpha, want_rgb, tol=TOL):
    frames = {
        "mean": r.render(1, 1e-6, 1e-6),
        "data": r.render(1, 0.0, 0.0),
        "reference": r.render_reference(1),
    }
    assert frames["mean"].stats["items_mean"] > 0 and frames["mean"].stats["items_data"] == 0
    assert frames["data"].stats["items_data"] > 0
    for name, f in frames.items():
        img = f.image.astype(np.float64)
        got_alpha = img[..., 3][inside]
        assert np.max(np.abs(got_alpha - want_alpha)) <= tol, (
            f"{name}: alpha {got_alpha.min():.7f}..{got_alpha.max():.7f}, want {want_alpha:.7f}"
        )
        got_rgb = img[..., :3][inside]
        assert np.max(np.abs(got_rgb - want_rgb)) <= tol, f"{name}: colour {got_rgb[0]}, want {want_rgb}"
        assert np.all(img[outside] == 0.0), f"{name}: pixels whose rays miss the box must be empty"


@pytest.mark.parametrize("axis,sign,spacing,origin", AXIS_CASES)
def test_constant_field_alpha_in_closed_form(axis, sign, spacing, origin):
    """Constant value c, opacity alpha per voxel length l (the transfer function's default
    unit), step dt voxel lengths, orthographic camera looking straight down an axis: alpha =
    1 - (1 - (1 - (1 - alpha)^(dt l / l)))^k with k the number of samples k * dt * l inside the
    box, colour = colour map at c; for MEAN, DATA and the reference."""
    c_val, alpha, dt = 100.0, 0.06, 0.37
    tf = tspvol.TransferFunction(opacity=[(0.0, alpha), (255.0, alpha)], **CONST_TF)
    r, k, inside, outside = axis_view(c_val, tf, axis, sign, spacing, origin, dt)
    want_alpha = 1.0 - (1.0 - sample_alpha(alpha, dt)) ** k
    check_closed_form(r, inside, outside, want_alpha, colormap_rgb("viridis", c_val / 255.0))


# (id, value, transfer-function kwargs, expected u on the colour map, opacity at value)
TF_CASES = [
    ("linear", 10.0, dict(opacity=[(0.0, 0.05)], range=(1.0, 1000.0)), 9.0 / 999.0, 0.05),
    ("log-10", 10.0, dict(opacity=[(0.0, 0.05)], range=(1.0, 1000.0), scale="log"), 1.0 / 3.0, 0.05),
    ("log-300", 300.0, dict(opacity=[(0.0, 0.05)], range=(1.0, 1000.0), scale="log"), math.log(300) / math.log(1000), 0.05),
    ("ramp", 100.0, dict(opacity=[(0.0, 0.0), (255.0, 0.2)], range=(0.0, 255.0)), 100.0 / 255.0, 0.2 * 100 / 255),
    ("log-1.5", 1.5, dict(opacity=[(0.0, 0.05)], range=(1.0, 1000.0), scale="log"),
                 math.log(1.5) / math.log(1000), 0.05),
    ("log-decades", 0.01, dict(opacity=[(0.0, 0.05)], range=(1e-3, 1e3), scale="log"),
                 1.0 / 6.0, 0.05),
    ("wide-opacity-points", 100.0, dict(opacity=[(-1e6, 0.05), (1e6, 0.05)], range=(0.0, 255.0)),
                 100.0 / 255.0, 0.05),
    ("opacity-kink-in-wide-cell", 0.5, dict(opacity=[(0.0, 0.0), (1.0, 0.5), (1e5, 0.5)], range=(0.0, 1.0)),
                 0.5, 0.25),
]


@pytest.mark.parametrize("name,value,tf_kw,u,alpha", TF_CASES)
def test_transfer_function_in_closed_form(name, value, tf_kw, u, alpha):
    """Colour = colour map at u (linear or log in value over the colour range), opacity from
    the piecewise-linear points, checked on a constant field against the closed form. The
    tolerance is docs/design.md's stated accuracy of the tabulated classification (1e-3)."""
    tf = tspvol.TransferFunction("viridis", **tf_kw)
    r, k, inside, outside = axis_view(value, tf, axis=2, sign=-1, dt=0.37)
    want_alpha = 1.0 - (1.0 - sample_alpha(alpha, 0.37)) ** k
    check_closed_form(r, inside, outside, want_alpha, colormap_rgb("viridis", u), tol=1e-3)


# --------------------------------------------------------------------------- parallel == serial
@functools.lru_cache(maxsize=None)
def coherent_tree():
    return build(coherent_data(), brick=8)


@functools.lru_cache(maxsize=None)
def coherent_data():
    """Part static (x < 16), part slowly changing (16 <= x < 24), part changing (x >= 24),
    with a near-constant block so that MEAN items occur at moderate tolerances."""
    T, nz, ny, nx = 6, 20, 24, 40
    d = smooth_series(T, nz, ny, nx, seed=3)
    static = smooth_series(1, nz, ny, nx, seed=4)[0]
    d[:, :, :, :16] = static[:, :, :16]
    slow = static[:, :, 16:24]
    for t in range(T):
        d[t, :, :, 16:24] = slow + 0.004 * t * np.sin(np.arange(8))[None, None, :]
    d[:, 0:8, 0:8, 0:8] = 1.75
    d.setflags(write=False)
    return d


@pytest.mark.parametrize("tols", [(0.05, 0.05), (0.02, 0.1), (0.0, 0.0)])
def test_parallel_equals_serial(tols):
    tree = coherent_tree()
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("magma", opacity_ramp(lo, hi, 0.02, 0.35))
    cam = tspvol.Camera.orbit(tree, 40, 25, fov=35)
    rs = [tspvol.Renderer(tree, 47, 37, camera=cam, transfer_function=tf, shading=True, threads=n) for n in (1, 2, None)]
    any_mean = False
    for t in range(tree.shape[0]):
        frames = [r.render(t, *tols) for r in rs]
        any_mean |= frames[0].stats["items_mean"] > 0
        assert_not_blank(frames[0])
        for f in frames[1:]:
            assert np.array_equal(frames[0].image, f.image)
            assert f.stats["samples"] == frames[0].stats["samples"]
    if tols[0] > 0:
        assert any_mean, "nonzero tolerances should give MEAN items on this data"
    refs = [r.render_reference(2).image for r in rs]
    assert np.array_equal(refs[0], refs[1]) and np.array_equal(refs[0], refs[2])


# --------------------------------------------------------------------------- cache
@functools.lru_cache(maxsize=None)
def coherent_tree_cov():
    return build(coherent_data(), brick=8, metric="cov")


@pytest.mark.parametrize("metric", ["range", "cov"])
@pytest.mark.parametrize("fov", [None, 40.0])
def test_warm_cache_equals_cold_and_reuse_count(fov, metric):
    tree = coherent_tree() if metric == "range" else coherent_tree_cov()
    T = tree.shape[0]
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.02, 0.3))
    cam = tspvol.Camera.orbit(tree, 20, 30, fov=fov)
    ts, tt = 0.03, 0.05
    kw = dict(camera=cam, transfer_function=tf, shading=True)
    warm = tspvol.Renderer(tree, 45, 35, **kw)
    seen: set = set()
    reused_total = 0
    kinds = set()
    for t in range(T):
        f = warm.render(t, ts, tt)
        cold = tspvol.Renderer(tree, 45, 35, **kw).render(t, ts, tt)
        assert cold.stats["images_reused"] == 0
        assert np.array_equal(f.image, cold.image), f"step {t}: warm cache changed pixels"
        sel = tree.select(t, ts, tt, cam)
        kinds |= set(int(k) for k in sel["kind"])
        assert f.stats["items_skipped"] == 0  # the opacity is positive everywhere
        keys = item_keys(sel)
        want_reused = sum(1 for k in keys if k in seen)
        assert f.stats["images_reused"] == want_reused, f"step {t}"
        assert f.stats["images_rendered"] == len(keys) - want_reused, f"step {t}"
        assert f.stats["items_mean"] + f.stats["items_data"] == len(keys)
        if t > 0:
            reused_total += f.stats["images_reused"]
        seen |= set(keys)
    assert reused_total > 0, "the static part should be reused on later steps"
    assert kinds == {MEAN, DATA}, "the test data should give both MEAN and DATA items"


def test_reuse_counts_wide_spans():
    """On the later steps of the warm run, the reused images are those of items whose span
    started before t (and was therefore already drawn)."""
    tree = coherent_tree()
    T = tree.shape[0]
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.02, 0.3))
    cam = tspvol.Camera.orbit(tree, 20, 30)
    r = tspvol.Renderer(tree, 40, 30, camera=cam, transfer_function=tf)
    for t in range(T):
        f = r.render(t, 0.0, 0.05)
        sel = tree.select(t, 0.0, 0.05, cam)
        started_before = int(np.count_nonzero(sel["a"] < t))
        # Every item is DATA (ts = 0) and its image was drawn at step a < t if a < t.
        assert f.stats["images_reused"] == started_before
        if t > 0:
            assert started_before > 0


def step_a_data():
    """Static everywhere except the interior of one leaf (voxels that no neighbouring brick
    reads as ghosts), whose values are base + (0, d, J, J + d) over 4 steps: the span [0, 3]
    fails a temporal tolerance, [0, 1] and [2, 3] pass it."""
    T, nz, ny, nx = 4, 16, 16, 32
    base = smooth_series(1, nz, ny, nx, seed=11)[0]
    d = np.repeat(base[None], T, axis=0)
    delta = [0.0, 0.12, 0.9, 1.02]
    # Leaf x in [16, 24), y in [0, 8), z in [0, 8). Its neighbours' bricks read x = 16, 17
    # (x0, x0 + 1: the ghosts x1, x1 + 1 of the leaf below) and x = 23, y = 7, z = 7 (their
    # x0 - 1 / y0 - 1 / z0 - 1 ghosts); y = 0 and z = 0 are grid faces with no neighbour.
    for t in range(T):
        d[t, 0:7, 0:7, 18:23] += delta[t]
    return d


def test_data_item_is_drawn_from_first_step_of_its_span():
    data = step_a_data()
    tree = build(data, brick=8)
    lo, hi = tree.value_range
    # explicit colour range: the second tree below has another data range
    tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.05, 0.4), range=(lo, hi))
    cam = tspvol.Camera.orbit(tree, 25, 35, fov=40)
    tt = 0.02
    r = tspvol.Renderer(tree, 48, 36, camera=cam, transfer_function=tf)
    b = node_bounds(tree)
    changing = [n for n, bb in b.items() if bb == (16, 24, 0, 8, 0, 8)]
    assert len(changing) == 1
    refs = [r.render_reference(t) for t in range(4)]
    for t, a_want in ((0, 0), (1, 0), (2, 2), (3, 2)):
        sel = tree.select(t, 0.0, tt, cam)
        spans = {int(n): (int(a), int(bb)) for n, a, bb in zip(sel["node"], sel["a"], sel["b"])}
        assert spans[changing[0]] == (a_want, a_want + 1), "the data should give spans [0,1] and [2,3]"
        assert all(s == (0, 3) for n, s in spans.items() if n != changing[0]), "static leaves span all steps"
        f = r.render(t, 0.0, tt)
        # Everything else is static, so the whole frame is the reference frame of step a.
        assert max_diff(f, refs[a_want]) <= TOL, f"t={t}: not drawn from step {a_want}"
        if t != a_want:
            assert max_diff(refs[t], refs[a_want]) > 1e-3, "the slight change must be visible"
            assert max_diff(f, refs[t]) > 1e-3
    # The same frame from a tree built on data whose step 3 is replaced by step 2's values.
    data2 = data.copy()
    data2[3] = data[2]
    tree2 = build(data2, brick=8)
    r2 = tspvol.Renderer(tree2, 48, 36, camera=cam, transfer_function=tf)
    assert max_diff(r.render(3, 0.0, tt), r2.render(3)) <= 1e-6
    # Viewing order does not matter: a fresh renderer at t=3 alone gives the same image.
    fresh = tspvol.Renderer(tree, 48, 36, camera=cam, transfer_function=tf).render(3, 0.0, tt)
    assert np.array_equal(fresh.image, r.render(3, 0.0, tt).image)


# --------------------------------------------------------------------------- skipping
THRESH = 1.0


@functools.lru_cache(maxsize=None)
def skip_data():
    """Background noise below the threshold, a moving ball above it, a constant block above
    it, and three single voxels above it placed where only a neighbouring brick's ghost
    voxels reach: x = x1 (first voxel past a brick's own range), y = y0 - 1 and z = z1 + 1."""
    T, nz, ny, nx = 3, 27, 29, 33
    rng = np.random.default_rng(21)
    d = (0.2 + 0.2 * rng.random((T, nz, ny, nx))).astype(np.float32)
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    for t in range(T):
        r2 = (x - (12 + 3 * t)) ** 2 + (y - 14) ** 2 + (z - 13) ** 2
        d[t][r2 <= 4.5**2] = (2.5 - 0.05 * np.sqrt(r2))[r2 <= 4.5**2]
    d[:, 24:27, 24:29, 24:33] = 1.8
    d[:, 3, 3, 16] = 2.0  # read by the brick x[8,16) y[0,8) z[0,8) as its x1 ghost
    d[:, 20, 15, 28] = 2.0  # read by the brick x[24,32) y[16,24) z[16,24) as its y0-1 ghost
    d[:, 25, 4, 4] = 2.0  # read by the brick x[0,8) y[0,8) z[16,24) as its z1+1 ghost
    d.setflags(write=False)
    return d


@functools.lru_cache(maxsize=None)
def skip_tree():
    return build(skip_data(), brick=8)


def skip_tf():
    return tspvol.TransferFunction("inferno", [(THRESH, 0.0), (3.0, 0.4)], range=(0.0, 3.0))


def test_skip_data_has_bricks_that_only_ghosts_keep():
    """The data set is discriminating: some bricks' own voxels are all below the threshold
    but a ghost voxel is above it, so a skip test on the own-voxel min/max would be wrong."""
    data, tree = skip_data(), skip_tree()
    b = node_bounds(tree)
    for box in [(8, 16, 0, 8, 0, 8), (24, 32, 16, 24, 16, 24), (0, 8, 0, 8, 16, 24)]:
        n = [k for k, v in b.items() if v == box]
        assert len(n) == 1, box
        for t in range(3):
            assert own_range(data, t, box)[1] < THRESH
            assert padded_range(data, t, box)[1] > THRESH
    s = tree.stats()
    rows = [i for i in range(len(s["node"])) if b[int(s["node"][i])] == (8, 16, 0, 8, 0, 8)]
    assert all(s["max"][i] < THRESH for i in rows), "stats min/max are over own voxels only"


SKIP_CASES = [
    (0.0, 0.0, None, True),
    (0.0, 0.0, 40.0, True),
    (0.0, 0.0, None, False),
    (0.05, 0.05, None, True),
    (0.05, 0.05, 40.0, False),
    (0.08, 0.3, 50.0, True),
]


@pytest.mark.parametrize("ts,tt,fov,shading", SKIP_CASES)
def test_skipped_items_are_counted_exactly(ts, tt, fov, shading):
    data, tree = skip_data(), skip_tree()
    cam = tspvol.Camera.orbit(tree, 30, 20, fov=fov)
    r = tspvol.Renderer(tree, 41, 31, camera=cam, transfer_function=skip_tf(), shading=shading)
    n_mean_skipped = 0
    for t in range(tree.shape[0]):
        f = r.render(t, ts, tt)
        sel = tree.select(t, ts, tt, r.camera)
        vis = expected_visibility(tree, data, sel, THRESH)
        kind = np.asarray(sel["kind"])
        st = f.stats
        assert st["items_mean"] + st["items_data"] + st["items_skipped"] == len(kind)
        assert st["items_skipped"] == int(np.count_nonzero(~vis)), f"t={t}"
        assert st["items_mean"] == int(np.count_nonzero(vis & (kind == MEAN))), f"t={t}"
        assert st["items_data"] == int(np.count_nonzero(vis & (kind == DATA))), f"t={t}"
        assert st["items_skipped"] > 0 and (st["items_mean"] + st["items_data"]) > 0
        # A naive own-voxel test would skip more: the count really depends on the ghosts.
        naive = expected_visibility(tree, data, sel, THRESH, ghost=False)
        if ts == 0:
            assert np.count_nonzero(~naive) > np.count_nonzero(~vis)
        n_mean_skipped += int(np.count_nonzero(~vis & (kind == MEAN)))
        assert_not_blank(f, min_alpha=0.05, min_fraction=0.02)
        if ts == 0 and tt == 0:
            ref = r.render_reference(t)
            assert max_diff(f, ref) <= TOL
            assert f.stats["samples"] <= ref.stats["samples"]
    if ts > 0:
        assert n_mean_skipped > 0, "MEAN items below the threshold should be skipped"


# --------------------------------------------------------------------------- frame basics
@functools.lru_cache(maxsize=None)
def small_tree():
    return build(smooth_series(4, 20, 22, 26, seed=5), brick=8)


def small_renderer(**kw):
    tree = small_tree()
    kw.setdefault("transfer_function", default_tf(tree))
    kw.setdefault("camera", tspvol.Camera.orbit(tree, 30, 20))
    return tspvol.Renderer(tree, kw.pop("width", 37), kw.pop("height", 29), **kw)


def test_frame_image_layout():
    r = small_renderer(width=37, height=29)
    for f in (r.render(1, 0.02, 0.02), r.render_reference(1)):
        img = f.image
        assert isinstance(img, np.ndarray)
        assert img.shape == (29, 37, 4) and img.dtype == np.float32
        assert np.all(np.isfinite(img)) and img.min() >= 0.0 and img.max() <= 1.0
        assert f.width == 37 and f.height == 29
        for k in ("ms", "items_mean", "items_data", "items_skipped", "images_reused", "images_rendered",
                  "bricks_loaded", "bytes_read", "samples"):
            assert k in f.stats, k
    f = small_renderer(width=37, height=29).render(1)  # fresh: nothing cached
    st = f.stats
    assert st["ms"] >= 0 and st["bricks_loaded"] > 0
    # Every DATA item at tol 0 needs its own brick (a fresh cache holds none); bricks are
    # padded, so together they hold at least every voxel once.
    assert st["bricks_loaded"] >= st["items_data"] > 0
    assert st["bytes_read"] >= 4 * np.prod(small_tree().shape[1:])


def test_frame_is_straight_alpha_and_background_free():
    tree = small_tree()
    cam = tspvol.Camera.orbit(tree, 30, 20)
    tf = default_tf(tree)
    a = tspvol.Renderer(tree, 31, 23, camera=cam, transfer_function=tf, background=(0.0, 0.0, 0.0)).render(2)
    b = tspvol.Renderer(tree, 31, 23, camera=cam, transfer_function=tf, background=(1.0, 0.5, 0.25)).render(2)
    assert np.array_equal(a.image, b.image), "the background must not enter Frame.image"
    # Straight alpha: a constant field has the colour map's colour at any opacity.
    data = np.full((1, 12, 12, 12), 100.0, np.float32)
    t2 = build(data)
    f = tspvol.Renderer(t2, 31, 23, transfer_function=tspvol.TransferFunction(opacity=[(0, 0.01)], **CONST_TF)).render(0)
    cov = f.image[..., 3] > 0
    assert 0 < f.image[..., 3].max() < 0.5
    assert np.max(np.abs(f.image[cov][:, :3] - colormap_rgb("viridis", 100 / 255))) <= TOL


def expected_uint8(frame, bg):
    img = frame.image.astype(np.float64)
    a = img[..., 3:4]
    v = 255.0 * (img[..., :3] * a + np.asarray(bg, dtype=np.float64) * (1.0 - a))
    return np.clip(np.round(v), 0, 255), v


def check_png(got, frame, bg):
    want, raw = expected_uint8(frame, bg)
    assert got.dtype == np.uint8 and got.shape[:2] == frame.image.shape[:2]
    got = got[..., :3].astype(np.float64)
    diff = np.abs(got - want)
    # float32 vs float64 rounding may differ only for values within a hair of a half
    near_half = np.abs(raw - np.floor(raw) - 0.5) < 1e-3
    assert np.all(diff[~near_half] == 0), f"max diff {diff[~near_half].max()}"
    assert np.all(diff <= 1)


def test_frame_save_png_roundtrip(tmp_path):
    import imageio.v3 as iio

    bg = (0.2, 0.4, 0.6)
    r = small_renderer(width=33, height=21, background=bg)
    f = r.render(1, 0.01, 0.01)
    assert_not_blank(f)
    path = tmp_path / "frame.png"
    f.save(str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    got = iio.imread(path)
    check_png(got, f, bg)
    # Fully transparent pixels show exactly the background.
    empty = f.image[..., 3] == 0
    assert empty.any()
    assert np.all(got[empty][:, :3] == np.round(255 * np.array(bg)))


def test_frame_repr_png():
    import imageio.v3 as iio

    bg = (0.1, 0.0, 0.3)
    r = small_renderer(width=19, height=27, background=bg)
    f = r.render(2)
    data = f._repr_png_()
    assert isinstance(data, bytes) and data[:8] == b"\x89PNG\r\n\x1a\n"
    check_png(iio.imread(io.BytesIO(data)), f, bg)


@pytest.mark.parametrize("tols", [(0.0, 0.0), (0.02, 0.05)])
def test_iter_time_yields_one_frame_per_step(tols):
    r = small_renderer()
    T = small_tree().shape[0]
    frames = list(r.iter_time(spatial_tol=tols[0], temporal_tol=tols[1]))
    assert len(frames) == T
    for t, f in enumerate(frames):
        fresh = small_renderer().render(t, *tols)
        assert f.t == t
        assert np.array_equal(f.image, fresh.image)
    sub = list(small_renderer().iter_time([3, 1], *tols))
    assert [f.t for f in sub] == [3, 1]
    assert np.array_equal(sub[0].image, frames[3].image) and np.array_equal(sub[1].image, frames[1].image)


# --------------------------------------------------------------------------- cache budget
@pytest.mark.parametrize("budget,limit", [("1MB", (10**6, 2**20)), (300_000, 300_000), ("64KiB", 65536), (2000, 2000)])
def test_memory_budget_is_never_exceeded(budget, limit):
    tree = coherent_tree()
    T = tree.shape[0]
    cam = tspvol.Camera.orbit(tree, 50, 30, fov=45)
    tf = default_tf(tree)
    kw = dict(camera=cam, transfer_function=tf, shading=True)
    small = tspvol.Renderer(tree, 64, 64, memory_budget=budget, **kw)
    big = tspvol.Renderer(tree, 64, 64, **kw)
    if isinstance(limit, tuple):  # "MB": SI or binary megabytes are both defensible readings
        assert small.cache_usage["budget"] in limit
        limit = small.cache_usage["budget"]
    assert small.cache_usage["budget"] == limit
    tols = [(0.0, 0.0), (0.03, 0.05), (0.0, 0.1)]
    for rep in range(2):
        for t in range(T):
            for ts, tt in tols:
                a = small.render(t, ts, tt)
                assert small.cache_usage["bytes"] <= limit
                b = big.render(t, ts, tt)
                assert np.array_equal(a.image, b.image), f"t={t} tol=({ts},{tt})"
                if (ts, tt) == (0.0, 0.0) and rep == 0:
                    assert max_diff(a, small.render_reference(t)) <= TOL
    # The budget really binds: an unlimited renderer holds more than it after the same work.
    assert big.cache_usage["bytes"] > limit


# --------------------------------------------------------------------------- transfer function
def test_gray_and_grey_are_the_same_colour_map():
    tree = small_tree()
    lo, hi = tree.value_range
    imgs = []
    for name in ("gray", "grey"):
        tf = tspvol.TransferFunction(name, opacity_ramp(lo, hi))
        r = tspvol.Renderer(tree, 31, 23, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf)
        f = r.render(1)
        assert max_diff(f, r.render_reference(1)) <= TOL
        imgs.append(f.image)
    assert np.array_equal(imgs[0], imgs[1])
    rgb = imgs[0][..., :3]
    assert np.max(np.abs(rgb[..., 0] - rgb[..., 1])) <= 1e-6 and np.max(np.abs(rgb[..., 0] - rgb[..., 2])) <= 1e-6
    assert rgb.max() > 0.2


def test_log_scale_renders_like_reference():
    tree = small_tree()  # values roughly in [0.4, 3.6], all > 0
    lo, hi = tree.value_range
    assert lo > 0
    log_tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi), range=(lo, hi), scale="log")
    lin_tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi), range=(lo, hi))
    cam = tspvol.Camera.orbit(tree, 70, 10, fov=30)
    r = tspvol.Renderer(tree, 37, 29, camera=cam, transfer_function=log_tf, shading=True)
    f = r.render(2)
    assert_not_blank(f)
    assert max_diff(f, r.render_reference(2)) <= TOL
    lin = tspvol.Renderer(tree, 37, 29, camera=cam, transfer_function=lin_tf, shading=True).render(2)
    assert max_diff(f, lin) > 1e-2
    assert max_diff(f.image[..., 3], lin.image[..., 3]) <= TOL, "the scale changes colour, not opacity"


def test_changing_transfer_function_and_camera():
    tree = coherent_tree()
    lo, hi = tree.value_range
    tf1 = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.02, 0.3))
    tf2 = tspvol.TransferFunction("plasma", [(lo, 0.3), (hi, 0.01)])
    cam1 = tspvol.Camera.orbit(tree, 30, 20)
    cam2 = tspvol.Camera.orbit(tree, 140, -25, fov=45)
    tols = (0.03, 0.05)
    r = tspvol.Renderer(tree, 39, 31, camera=cam1, transfer_function=tf1, shading=True)
    for t in range(3):  # warm the cache under the first settings
        r.render(t, *tols)
    a = r.render(3, *tols)
    r.transfer_function = tf2
    assert r.transfer_function == tf2
    b = r.render(3, *tols)
    fresh_b = tspvol.Renderer(tree, 39, 31, camera=cam1, transfer_function=tf2, shading=True).render(3, *tols)
    assert max_diff(a, b) > 1e-2
    assert np.array_equal(b.image, fresh_b.image)
    r.camera = cam2
    assert r.camera == cam2
    c = r.render(4, *tols)
    fresh_c = tspvol.Renderer(tree, 39, 31, camera=cam2, transfer_function=tf2, shading=True).render(4, *tols)
    assert np.array_equal(c.image, fresh_c.image)
    assert max_diff(c, r.render(4, *tols)) == 0.0
    c_ref = r.render_reference(4)
    assert max_diff(r.render(4), c_ref) <= TOL
    # and back: the first settings give the first image again
    r.camera, r.transfer_function = cam1, tf1
    assert np.array_equal(r.render(3, *tols).image, a.image)
