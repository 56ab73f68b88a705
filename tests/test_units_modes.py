"""Units, maximum intensity projection and the default transfer function, from DESIGN.md's
"Units", "Modes" and "Public surface": a field in metres renders as on a unit grid, MIP at
tolerance 0 equals the reference MIP and numpy's maximum along axis-aligned rays, and the
default transfer function shows structure on the built-in sets and a heavy-tailed field."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001
from oracle import oracle_stats
from render_helpers import assert_not_blank, build, max_diff, opacity_ramp, smooth_series

TOL = 1e-5


# --------------------------------------------------------------------------- units
@pytest.fixture(scope="module")
def field():
    return smooth_series(3, 19, 23, 29, seed=11)


@pytest.mark.parametrize("fov", [None, 35.0])
@pytest.mark.parametrize("shading", [False, True])
@pytest.mark.parametrize("explicit_tf", [False, True])
def test_metres_render_like_a_unit_grid(field, fov, shading, explicit_tf):
    """The same voxels on a unit grid and with spacing 0.0016 m (a 0.1 m box, as in an
    OpenFOAM case): steps are in voxel lengths and opacity per voxel length, so the images are
    the same, for the TSP renderer and the reference alike."""
    unit = build(field, brick=8)
    metres = build(field, brick=8, spacing=(0.0016,) * 3, origin=(0.05, -0.02, 1.3))
    lo, hi = unit.value_range
    tf = tspvol.TransferFunction("magma", opacity_ramp(lo, hi, 0.01, 0.2)) if explicit_tf else None
    frames = []
    for tree in (unit, metres):
        camera = tspvol.Camera.orbit(tree, 40, 25, fov=fov)
        r = tspvol.Renderer(tree, 41, 33, camera=camera, transfer_function=tf, shading=shading)
        frames.append((r.render(1), r.render_reference(1)))
    (a, a_ref), (b, b_ref) = frames
    assert_not_blank(a)
    assert max_diff(a, b) <= TOL
    assert max_diff(a_ref, b_ref) <= TOL
    assert max_diff(b, b_ref) <= TOL
    assert a.stats["samples"] == b.stats["samples"] > 0


def test_anisotropic_step_is_in_the_smallest_spacing():
    """On a grid with spacing (0.5, 2, 1) a step of 1 voxel length is 0.5 world units: a ray
    along z through 10 voxels (18 world units), its first sample a quarter step off a face,
    takes 36 samples inside the box."""
    data = np.full((1, 10, 6, 6), 1.0, dtype=np.float32)
    tree = build(data, brick=8, spacing=(0.5, 2.0, 2.0))
    c = np.array(tree.bounds).mean(axis=0)
    lo, hi = tree.bounds
    eye = (c[0], c[1], hi[2] + 3.25)  # 3.25 = 6.5 steps: no sample on a face
    cam = tspvol.Camera(eye, tuple(c), height=1.0)
    tf = tspvol.TransferFunction(opacity=[(0.0, 0.001)], range=(0.0, 2.0))
    frame = tspvol.Renderer(tree, 1, 1, camera=cam, transfer_function=tf, step=1.0).render_reference(0)
    k = np.arange(200)
    z = eye[2] - 0.5 * k
    assert frame.stats["samples"] == np.count_nonzero((z >= lo[2]) & (z <= hi[2])) == 36


def test_opacity_unit_scales_like_the_closed_form():
    """alpha per `unit` world units: a constant field seen through 1 voxel at step 1 has
    opacity 1 - (1 - alpha)^(l / unit) per sample."""
    data = np.full((1, 9, 9, 9), 2.0, dtype=np.float32)
    tree = build(data, brick=8, spacing=(0.25,) * 3)
    lo, hi = tree.bounds
    c = np.array(tree.bounds).mean(axis=0)
    cam = tspvol.Camera((c[0], c[1], hi[2] + 0.3), tuple(c), height=0.5)
    for unit, exponent in ((None, 1.0), (0.25, 1.0), (1.0, 0.25), (0.125, 2.0)):
        tf = tspvol.TransferFunction(opacity=[(0.0, 0.1)], range=(0.0, 4.0), unit=unit)
        r = tspvol.Renderer(tree, 3, 3, camera=cam, transfer_function=tf, step=1.0)
        f = r.render_reference(0)
        n = f.stats["samples"] // 9
        want = 1.0 - (1.0 - 0.1) ** (exponent * n)
        assert np.allclose(f.image[..., 3], want, atol=1e-5), (unit, f.image[1, 1, 3], want)


def test_bad_units_are_refused():
    with pytest.raises(tspvol.errors.ParameterError, match="unit"):
        tspvol.TransferFunction(opacity=[(0.0, 0.1)], unit=0.0)
    with pytest.raises(tspvol.errors.InputTypeError):
        tspvol.TransferFunction(opacity=[(0.0, 0.1)], unit="m")
    with pytest.raises(tspvol.errors.ParameterError, match="step"):
        tspvol.RenderSettings(step=1e-9)


# --------------------------------------------------------------------------- MIP
def test_mip_equals_numpy_maximum_along_axis_aligned_rays():
    """Orthographic, looking down -z with pixel centres on voxel centres and samples on voxel
    centres along z (step 1): each pixel's value is the column's maximum, its colour the colour
    map there, its alpha 1 where the opacity function is above zero."""
    rng = np.random.default_rng(5)
    T, nz, ny, nx = 2, 13, 11, 17
    data = rng.uniform(0.0, 10.0, (T, nz, ny, nx)).astype(np.float32)
    data[:, :, :, 3] = 0.5  # a column range below the opacity's start: alpha 0 there
    tree = build(data, brick=8)
    eye = ((nx - 1) / 2, (ny - 1) / 2, nz + 4.0)
    cam = tspvol.Camera(eye, ((nx - 1) / 2, (ny - 1) / 2, 0.0), height=float(ny))
    tf = tspvol.TransferFunction("viridis", opacity=[(1.0, 0.0), (1.5, 0.3)], range=(0.0, 10.0))
    r = tspvol.Renderer(tree, nx, ny, camera=cam, transfer_function=tf, step=1.0, mode="mip")
    want_value = data[1].max(axis=0)[::-1, :]  # row 0 is the top: y = ny - 1
    want_alpha = (want_value > 1.0).astype(np.float32)
    want_rgb = tf.colors(want_value, tree.value_range) * want_alpha[..., None]
    for frame in (r.render(1), r.render_reference(1)):
        np.testing.assert_allclose(frame.image[..., 3], want_alpha, atol=0)
        np.testing.assert_allclose(frame.image[..., :3], want_rgb, atol=1e-5)


@pytest.mark.parametrize("fov", [None, 30.0])
def test_mip_at_tolerance_zero_equals_the_reference_mip(field, fov):
    tree = build(field, brick=8, spacing=(1.0, 0.7, 1.3))
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("inferno", [(lo + 0.4 * (hi - lo), 0.0), (hi, 0.2)])
    r = tspvol.Renderer(tree, 45, 37, camera=tspvol.Camera.orbit(tree, 60, -15, fov=fov), transfer_function=tf,
                        mode="mip")
    for t in range(tree.steps):
        frame, ref = r.render(t), r.render_reference(t)
        assert_not_blank(ref)
        assert max_diff(frame, ref) <= TOL
        # Samples in macrocells whose largest value is below the maximum so far are passed over.
        assert frame.stats["samples"] + frame.stats["samples_skipped"] == ref.stats["samples"]
        assert frame.stats["items_skipped"] == 0  # a maximum needs every sample


def test_mip_reuses_images_over_time_like_a_fresh_renderer(field):
    """At tolerances > 0 the warm renderer (reusing partial images of maxima, MEAN items as
    their constant) gives what a cold one gives at each step."""
    tree = build(field, brick=8)
    settings = tspvol.RenderSettings(40, 30, tspvol.Camera.orbit(tree, 20, 30), mode="mip")
    warm = tspvol.Renderer(tree, settings)
    reused = 0
    for t in range(tree.steps):
        a = warm.render(t, 0.05, 0.2)
        reused += a.stats["images_reused"]
        b = tspvol.Renderer(tree, settings).render(t, 0.05, 0.2)
        np.testing.assert_array_equal(a.image, b.image)
    assert reused > 0


def test_mip_of_a_constant_field_is_its_colour_wherever_rays_meet_the_box():
    data = np.full((2, 12, 12, 12), 3.0, dtype=np.float32)
    tree = build(data, brick=8)
    tf = tspvol.TransferFunction("viridis", opacity=[(0.0, 0.1)], range=(0.0, 6.0))
    r = tspvol.Renderer(tree, 30, 30, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf, mode="mip")
    mean, ref = r.render(1, 0.01, 0.01), r.render_reference(1)
    assert mean.stats["items_mean"] > 0
    covered = ref.image[..., 3] > 0
    assert 0.2 < covered.mean() < 0.9
    np.testing.assert_array_equal(mean.image[..., 3] > 0, covered)
    np.testing.assert_allclose(mean.image[covered][:, :3], np.broadcast_to(tf.colors(np.array([3.0]), (0, 6))[0], (int(covered.sum()), 3)), atol=1e-5)


def test_unknown_mode_is_refused():
    with pytest.raises(tspvol.errors.ParameterError, match="mode"):
        tspvol.RenderSettings(mode="max")
    with pytest.raises(tspvol.errors.InputTypeError):
        tspvol.RenderSettings(mode=1)


# --------------------------------------------------------------------------- default transfer function
def _lit(frame) -> float:
    """Fraction of pixels visibly lit over black: a channel at least 0.05 (13 of 255)."""
    return float((frame.rgb((0.0, 0.0, 0.0)).max(axis=-1) >= 0.05).mean())


def _colours(frame) -> int:
    """Distinct colours among the lit pixels, at 16 levels per channel."""
    rgb = frame.rgb((0.0, 0.0, 0.0))
    lit = rgb.max(axis=-1) >= 0.05
    return len(np.unique((rgb[lit] * 15.999).astype(int), axis=0))


DEFAULT_TF_SETS = {
    "shock_wave": lambda: tspvol.datasets.shock_wave(nx=128, ny=32, nz=32, steps=4),
    "shear_flow": lambda: tspvol.datasets.shear_flow(n=48, steps=3),
    "delta_wing": lambda: tspvol.datasets.delta_wing(nx=40, ny=120, nz=30, steps=3),
    # vorticity-like: heavy tailed, values 0.001 to ~1000, median 1
    "heavy_tailed": lambda: np.random.default_rng(0).lognormal(0.0, 1.5, (2, 40, 40, 40)).astype(np.float32),
}


@pytest.mark.parametrize("name", DEFAULT_TF_SETS)
def test_the_default_transfer_function_shows_structure(name):
    tree = build(DEFAULT_TF_SETS[name](), brick=16)
    r = tspvol.Renderer(tree, 160, 160)
    frame = r.render(tree.steps // 2)
    assert _lit(frame) >= 0.10, _lit(frame)
    assert _colours(frame) >= 8, _colours(frame)
    tf = r.transfer_function
    (v0, a0), (v1, a1) = tf.opacity
    assert a0 == 0.0 and 0 < a1 <= 1 and tf.range == (v0, v1)
    lo, hi = tree.value_range
    assert lo <= v0 < v1 <= hi


def _blob_and_a_fill_value():
    """A Gaussian blob with one voxel of 1e30 (a fill value no attribute flags)."""
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (18, 21, 26)), indexing="ij")
    data = np.exp(-4 * (x**2 + y**2 + z**2))[None].repeat(2, 0).astype(np.float32)
    data[:, 3, 3, 3] = 1e30
    return data


QUANTILE_SETS = {
    "gamma": lambda rng: rng.gamma(2.0, 3.0, (3, 20, 24, 28)),
    "blob and one 1e30 voxel": lambda rng: _blob_and_a_fill_value(),
    "lognormal(0, 2)": lambda rng: rng.lognormal(0.0, 2.0, (2, 18, 21, 26)),
    "lognormal(0, 3), log scale": lambda rng: rng.lognormal(0.0, 3.0, (2, 18, 21, 26)),
    "normal, log scale": lambda rng: rng.normal(0.5, 1.0, (2, 18, 21, 26)),
}


@pytest.mark.parametrize("name", QUANTILE_SETS)
def test_the_default_ramp_is_the_quantiles_of_the_voxels(name):
    """Opacity from the 25th to the 99.5th percentile of the finite values, exactly numpy's
    quantiles of the voxels (a small series is read whole), however heavy the tail; on a log
    scale, of the values above 0. Missing voxels do not count."""
    data = QUANTILE_SETS[name](np.random.default_rng(1)).astype(np.float32)
    data[0, 2:5, 3:9, 4:7] = np.nan
    data[-1, -1, -1, :5] = np.nan
    log = name.endswith("log scale")
    tf = tspvol.TransferFunction(scale="log" if log else "linear").resolve(build(data, brick=8))
    (v0, a0), (v1, a1) = tf.opacity
    counted = data[data > 0] if log else data
    assert [v0, v1] == [float(q) for q in np.nanquantile(counted, [0.25, 0.995])]
    assert tf.range == (v0, v1) and a0 == 0.0 and a1 > 0.0


def test_the_default_ramp_of_unreadable_bricks_comes_from_their_statistics(tmp_path):
    """A store whose bricks cannot be read still gets a ramp inside its value range (from the
    leaf bricks' statistics)."""
    import os

    from store_corruption import brick_chunks
    from tspvol.histogram import value_quantiles

    data = np.random.default_rng(2).gamma(2.0, 3.0, (2, 16, 16, 16)).astype(np.float32)
    build(data, brick=8, path=tmp_path / "s.tsp")
    for chunk in brick_chunks(tmp_path / "s.tsp"):
        os.remove(chunk)
    tree = tspvol.open(tmp_path / "s.tsp")
    assert value_quantiles(tree, [0.5])["source"] == "brick statistics"
    (v0, _), (v1, _) = tspvol.TransferFunction().resolve(tree).opacity
    lo, hi = tree.value_range
    assert lo <= v0 < v1 <= hi


# Plateaus: three quarters of the values or more at one value, so that the quantiles coincide.
PLATEAUS = {
    # a sparse blob above a zero background: the background transparent, the blob shown
    "below a blob": (lambda d: np.where(d > 0.9, d, 0.0), lambda d: (0.0, float(d.max()))),
    # the largest value everywhere but in a dip: the plateau shown, what lies below fading out
    "above a dip": (lambda d: np.where(d > 0.5, 1.0 - d, 0.5), lambda d: (float(d.min()), 0.5)),
}


@pytest.mark.parametrize("name", PLATEAUS)
def test_the_default_ramp_over_a_plateau(name):
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, 16),) * 3, indexing="ij")
    blob = np.exp(-4 * (x**2 + y**2 + z**2))[None].repeat(2, 0)
    shape, expected = PLATEAUS[name]
    data = shape(blob).astype(np.float32)
    (v0, a0), (v1, a1) = tspvol.TransferFunction().resolve(build(data, brick=8)).opacity
    assert (v0, v1) == expected(data) and a0 == 0.0 and a1 > 0.0


@pytest.mark.parametrize("scale", ["linear", "log"])
@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_constant_data_shows_under_the_default_transfer_function(scale, mode):
    """Every value the same: opaque wherever a ray crosses the box (the pixels an opacity of
    1 everywhere covers), coloured from the middle of the colour map, as the reference draws it."""
    import matplotlib

    data = np.full((2, 16, 12, 20), 5.0, np.float32)
    tree = build(data, brick=8)
    camera = tspvol.Camera.orbit(tree, 35, 25, zoom=0.8)
    frame = tspvol.Renderer(tree, 40, 36, camera=camera, transfer_function=tspvol.TransferFunction(scale=scale),
                            mode=mode).render(1)
    opaque = tspvol.TransferFunction("viridis", [(0.0, 1.0)])
    covered = tspvol.Renderer(tree, 40, 36, camera=camera, transfer_function=opaque).render_reference(1)
    covered = covered.image[..., 3] > 0
    assert 0.2 < covered.mean() < 0.9  # the box and space around it
    alpha = frame.image[..., 3]
    assert (alpha[covered] > 0).all() and (alpha[~covered] == 0).all()
    r = tspvol.Renderer(tree, 40, 36, camera=camera, transfer_function=tspvol.TransferFunction(scale=scale), mode=mode)
    assert max_diff(r.render(1), r.render_reference(1)) <= TOL
    viridis = matplotlib.colormaps["viridis"](np.linspace(0, 1, 256))[:, :3]
    assert np.abs(frame.image[covered][:, :3] - (viridis[127] + viridis[128]) / 2).max() <= 1e-5


# --------------------------------------------------------------------------- missing voxels
def _masked(field):
    data = field.copy()
    data[:, :, :8, :8] = np.nan  # whole bricks
    data[:, 5, 10:14, 12:20] = np.nan  # part of a brick
    data[1, 9:13, 15:19, 20:25] = np.nan  # a body at one step only
    return data


@pytest.mark.parametrize("mode", ["composite", "mip"])
@pytest.mark.parametrize("shading", [False, True])
def test_missing_voxels_render_like_the_reference(field, mode, shading):
    """At tolerance 0 the TSP frame of masked data equals the reference march, and every
    frame is finite (a NaN sample is transparent, a NaN gradient unlit)."""
    data = _masked(field)
    tree = build(data, brick=8, spacing=(1.0, 0.8, 1.2))
    lo, hi = tree.value_range
    # Light enough that no ray stops early, so that both renderers take the same samples.
    tf = tspvol.TransferFunction("viridis", opacity_ramp(lo, hi, 0.005, 0.05))
    r = tspvol.Renderer(tree, 43, 35, camera=tspvol.Camera.orbit(tree, 35, 25), transfer_function=tf,
                        shading=shading, mode=mode)
    for t in range(tree.steps):
        frame, ref = r.render(t), r.render_reference(t)
        assert np.isfinite(frame.image).all() and np.isfinite(ref.image).all()
        assert_not_blank(ref)
        assert max_diff(frame, ref) <= TOL
        # Samples interpolated and samples jumped over (transparent space) are the reference's.
        assert frame.stats["samples"] + frame.stats["samples_skipped"] == ref.stats["samples"]
    # With tolerances on, frames stay finite and mixed nodes are never drawn as their mean.
    for t in range(tree.steps):
        assert np.isfinite(r.render(t, 0.05, 0.1).image).all()


def test_a_brick_missing_at_one_step_is_not_reused_across_it():
    """A whole brick missing at one step (a region the model did not write then): no voxel of
    it is present at every step of a span over that step, and its temporal error is +inf all
    the same, as numpy's recomputation says; so the smallest temporal tolerance draws it anew
    at every step and every frame equals the exact one."""
    rng = np.random.default_rng(0)
    data = rng.random((3, 8, 16, 16)).astype(np.float32)
    data[1, :, :8, :8] = np.nan  # brick (x < 8, y < 8) missing at step 1 only
    tree = build(data, brick=8, spacing=(2.0, 0.5, 1.5))
    nodes, stats = tree.nodes(), tree.stats()
    want = oracle_stats(data, nodes, (stats["node"], stats["a"], stats["b"]), tree.metric)
    assert np.isclose(stats["temporal_error"], want["temporal_error"], rtol=1e-7, atol=1e-12).all()
    spans_over_the_gap = (stats["a"] <= 1) & (stats["b"] >= 1) & (stats["a"] < stats["b"])
    leaf = np.flatnonzero(nodes["leaf"] & (nodes["x1"] <= 8) & (nodes["y1"] <= 8))
    assert (stats["temporal_error"][spans_over_the_gap & np.isin(stats["node"], leaf)] == np.inf).all()
    tf = tspvol.TransferFunction("viridis", opacity_ramp(0.0, 1.0, 0.0, 0.3))
    r = tspvol.Renderer(tree, 40, 40, camera=tspvol.Camera.orbit(tree, 30, 20), transfer_function=tf)
    for t in range(tree.steps):
        assert max_diff(r.render(t, 0.0, 1e-9), r.render_reference(t)) <= TOL


def test_a_grid_one_voxel_thick_is_warned_about_and_renders_nothing():
    """A grid of one voxel along an axis has no volume between its voxel centres: the renderer
    says so, and its frames (and the reference's) are indeed empty."""
    data = np.random.default_rng(1).random((2, 1, 7, 9)).astype(np.float32)
    tree = build(data, brick=8)
    tf = tspvol.TransferFunction(opacity=[(0.0, 0.5)], range=(0.0, 1.0))
    with pytest.warns(UserWarning, match="one voxel along z"):
        r = tspvol.Renderer(tree, 16, 16, camera=tspvol.Camera.orbit(tree, 30, 89), transfer_function=tf)
    for frame in (r.render(0), r.render_reference(0)):
        assert frame.stats["samples"] == 0 and not frame.image[..., 3].any()
    thick = build(np.concatenate([data, data], axis=1), brick=8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tspvol.Renderer(thick, 16, 16, transfer_function=tf)


def test_a_sample_reading_a_missing_voxel_is_transparent():
    """A constant field with one missing z plane, seen straight down z with samples every
    half voxel: the samples whose trilinear stencil reads that plane (cell z = k - 1 or k) add
    nothing, the others composite to the closed form."""
    nz, k_missing = 12, 6
    data = np.full((1, nz, 5, 5), 2.0, dtype=np.float32)
    data[0, k_missing] = np.nan
    tree = build(data, brick=8)
    alpha, step = 0.05, 0.5
    tf = tspvol.TransferFunction(opacity=[(0.0, alpha)], range=(0.0, 4.0))
    z_eye = nz + 2.25
    cam = tspvol.Camera((2.0, 2.0, z_eye), (2.0, 2.0, 0.0), height=1.0)
    r = tspvol.Renderer(tree, 1, 1, camera=cam, transfer_function=tf, step=step)
    z = z_eye - step * np.arange(200)
    inside = z[(z >= 0) & (z <= nz - 1)]
    cell = np.minimum(np.floor(inside), nz - 2)  # the last plane's samples use cell nz - 2
    shown = np.count_nonzero((cell != k_missing) & (cell != k_missing - 1))
    want = 1.0 - (1.0 - (1.0 - (1.0 - alpha) ** step)) ** shown
    for frame in (r.render(0), r.render_reference(0)):
        assert frame.stats["samples"] == len(inside)
        assert abs(frame.image[0, 0, 3] - want) <= 1e-6, (frame.image[0, 0, 3], want)
