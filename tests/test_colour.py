"""Colour errors and quality targets: the value summaries against a numpy recomputation from the
raw voxels, colour errors that follow the transfer function, format version 1 stores, and frames
rendered for a quality or time target against the reference renderer."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from render_helpers import tspvol
from tspvol.quality import psnr

E = tspvol.errors
FULL = 65535
LEVELS = 24
HERE = os.path.dirname(os.path.abspath(__file__))
V1_STORE = os.path.join(HERE, "data", "store_v1.tsp")


def series(T=7, nz=11, ny=13, nx=19, seed=0, missing=True):
    """A smooth field that moves in time, values never on a lattice edge by construction; with
    ``missing``, a block missing at every step and a patch missing at odd steps only."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 2 * np.pi, 3)
    t, z, y, x = np.meshgrid(np.arange(T), np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    d = (np.sin(0.37 * x + p[0] + 0.3 * t) * np.cos(0.29 * y + p[1]) + 0.4 * np.sin(0.5 * z + p[2] - 0.2 * t)
         + 0.05 * t).astype(np.float32)
    if missing:
        d[:, :8, :8, :8] = np.nan
        d[1::2, 6:8, 9:, 15:] = np.nan
    return d


def time_spans(T):
    """The time tree's spans in preorder."""
    out = []

    def visit(a, b):
        out.append((a, b))
        if a < b:
            m = (a + b) // 2
            visit(a, m)
            visit(m + 1, b)

    visit(0, T - 1)
    return out


def cells(values, lo, hi):
    """The finest lattice cell of each value: floor((v - lo) * 2^24 / (hi - lo)), clamped."""
    scale = float(1 << LEVELS) / (hi - lo) if hi > lo else 0.0
    c = np.floor((values.astype(np.float64) - lo) * scale)
    return np.clip(c, 0, (1 << LEVELS) - 1).astype(np.int64)


def place(vmin, vmax, lo, hi, bins):
    i0, i1 = cells(np.array([vmin, vmax]), lo, hi)
    level = LEVELS
    while (i1 >> (LEVELS - level)) - (i0 >> (LEVELS - level)) >= bins:
        level -= 1
    return level, i0 >> (LEVELS - level)


def ratio_code(lines, voxels):
    """ceil(ratio * 255) of a line variance over the voxels' (255 where they do not vary)."""
    if not voxels > 0:
        return 255
    return math.ceil(min(max(lines / voxels, 0.0), 1.0) * 255)


def fraction(part, whole):
    return np.minimum((np.asarray(part, dtype=np.int64) * FULL + whole - 1) // whole, FULL)


def expected_summaries(data, tree):
    """The summaries of every (leaf, span), recomputed from the raw voxels (docs/design.md)."""
    nodes = tree.nodes()
    s = tree.summaries()
    bins = s["bins"]
    lo, hi = (float(v) for v in tree.value_range)
    T = data.shape[0]
    spans = time_spans(T)
    inner = [sp for sp in spans if sp[0] < sp[1]]
    leaves = s["leaf_node"]
    level = np.zeros((len(leaves), len(spans)), np.int64)
    first = np.zeros_like(level)
    counts = np.zeros((len(leaves), len(spans), bins + 1), np.int64)
    deviation = np.zeros((len(leaves), max(len(inner), 1), bins + 1, 2), np.int64)
    lines = np.zeros((len(leaves), len(spans), 6), np.int64)
    for li, n in enumerate(leaves):
        x0, x1, y0, y1, z0, z1 = (int(nodes[k][n]) for k in ("x0", "x1", "y0", "y1", "z0", "z1"))
        voxels = (x1 - x0) * (y1 - y0) * (z1 - z0)
        for si, (a, b) in enumerate(spans):
            block = data[a:b + 1, z0:z1, y0:y1, x0:x1].astype(np.float64)
            finite = np.isfinite(block)
            if not finite.any():
                counts[li, si, bins] = FULL
                lines[li, si, :3] = 255
                lines[li, si, 3:] = 0 if a == b else 255
                continue
            variance = block[finite].var()
            for axis, numpy_axis in enumerate((3, 2, 1)):  # x, y, z
                with np.errstate(invalid="ignore"):
                    means = np.nanmean(block, axis=numpy_axis)
                lines[li, si, axis] = ratio_code(means[np.isfinite(means)].var(), variance)
            vmin, vmax = block[finite].min(), block[finite].max()
            lv, f = place(vmin, vmax, lo, hi, bins)
            level[li, si], first[li, si] = lv, f
            k = (cells(block[finite], lo, hi) >> (LEVELS - lv)) - f
            exact = np.bincount(k, minlength=bins + 1)
            exact[bins] = (~finite).sum()
            counts[li, si] = fraction(exact, voxels * (b - a + 1))
            if a == b:
                continue
            n_steps = b - a + 1
            per_voxel = finite.reshape(n_steps, -1).sum(axis=0)
            whole = per_voxel == n_steps
            flat = block.reshape(n_steps, -1)[:, whole]
            # Differences from each voxel's value at the span's first step.
            m2 = ((flat - flat[0]) ** 2).sum(axis=0)
            kb = np.clip((cells(flat[0], lo, hi) >> (LEVELS - lv)) - f, 0, bins - 1)
            vox = np.bincount(kb, minlength=bins)
            sum_m2 = np.bincount(kb, weights=m2, minlength=bins)
            row = inner.index((a, b))
            deviation[li, row, :bins, 0] = fraction(vox, voxels)
            deviation[li, row, bins, 0] = fraction(((per_voxel > 0) & ~whole).sum(), voxels)
            with np.errstate(invalid="ignore", divide="ignore"):
                rms = np.sqrt(sum_m2 / (vox * n_steps))
                code = np.ceil(np.sqrt(rms / (vmax - vmin)) * FULL)
            deviation[li, row, :bins, 1] = np.where((vox > 0) & (rms > 0), np.minimum(code, FULL), 0)
            # How the lines' means change over the span, against the voxels' changes.
            voxel_change = m2.sum() / (max(len(m2), 1) * n_steps)
            for axis, numpy_axis in enumerate((3, 2, 1)):
                with np.errstate(invalid="ignore"):
                    means = np.nanmean(block, axis=numpy_axis)  # (steps, line, line)
                whole_lines = np.isfinite(means).all(axis=0)
                line_change = ((means - means[0]) ** 2).sum(axis=0)[whole_lines].sum()
                lines[li, si, 3 + axis] = ratio_code(line_change / (max(whole_lines.sum(), 1) * n_steps), voxel_change)
    return {"level": level, "first": first, "counts": counts, "deviation": deviation, "lines": lines}


@pytest.mark.parametrize("brick,missing", [(8, True), (16, False)])
def test_summaries_equal_a_numpy_recomputation_from_the_raw_voxels(brick, missing, tmp_path):
    data = series(missing=missing, nx=37 if brick == 16 else 19)
    memory = tspvol.build(data, brick=brick, spacing=(1.0, 1.5, 0.75), progress=False)
    stored = tspvol.build(data, tmp_path / "s.tsp", brick=brick, spacing=(1.0, 1.5, 0.75), progress=False)
    want = expected_summaries(data, memory)
    for tree in (memory, stored, tspvol.open(tmp_path / "s.tsp")):
        got = tree.summaries()
        assert got["bins"] == (6 if brick == 8 else min(brick, 32))
        for key in ("level", "first", "counts"):
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
        np.testing.assert_array_equal(got["deviation"][..., 0], want["deviation"][..., 0])
        # The RMS deviations come from Chan's merges in the core and numpy's two passes here.
        assert np.abs(got["deviation"][..., 1].astype(np.int64) - want["deviation"][..., 1]).max() <= 1
        assert np.abs(got["lines"].astype(np.int64) - want["lines"]).max() <= 1
    assert (want["counts"][..., :-1] > 0).sum() > 3 * memory.summaries()["level"].size, "values fill several bins"
    if missing:
        assert (want["counts"][..., -1] == FULL).any() and (want["deviation"][..., -1, 0] > 0).any()
    s = memory.summary()
    assert s["summary_bytes"] == memory.summary_nbytes > 0 and s["format_version"] == 2
    assert 0 < s["summary_percent_of_data"] < s["tree_percent_of_data"]


def test_the_summaries_of_the_default_brick_stay_within_five_percent_of_the_data():
    # Small grids get bricks of 8, where the budget is tightest.
    for shape in [(9, 32, 32, 32), (4, 17, 40, 23)]:
        data = np.random.default_rng(1).random(shape, dtype=np.float32)
        tree = tspvol.build(data, progress=False)
        s = tree.summary()
        assert s["brick"] == 8 and s["summary_percent_of_data"] < 5.0, s


# --------------------------------------------------------------------------- colour errors
def two_regions(T=6):
    """x < 8: values in [0, 1]; x >= 8: the same pattern plus 2; both vary in space and time."""
    t, z, y, x = np.meshgrid(np.arange(T), np.arange(10), np.arange(9), np.arange(19), indexing="ij")
    v = np.clip(0.5 + 0.5 * np.sin((x * 7 + y * 3 + z * 5 + t * 11) * 0.37), 0, 1)
    return np.where(x < 8, v, v + 2.0).astype(np.float32)


#: Transparent below 1.5: over every value of the region x < 8.
HIDES_LOW = dict(colormap="viridis", opacity=[(1.5, 0.0), (2.5, 0.6), (3.0, 0.1)], range=(0.0, 3.0))


def test_a_region_transparent_under_the_transfer_function_has_no_colour_error_whatever_its_data():
    data = two_regions()
    tree = tspvol.build(data, brick=8, progress=False)
    tf = tspvol.TransferFunction(**HIDES_LOW)
    colour = tree.colour_errors(tf)
    stats = tree.stats()
    nodes = tree.nodes()
    hidden = nodes["x1"][colour["node"]] <= 8
    assert (stats["spatial_error"][hidden] > 0.01).all() and (stats["temporal_error"][hidden & (colour["a"] < colour["b"])] > 0.001).all()
    assert (colour["spatial"][hidden] == 0).all() and (colour["temporal"][hidden] == 0).all()
    assert (colour["spatial_error"][~hidden] > 0).any()
    # The traversal takes the hidden region as coherent over every step; the data metric does not.
    by_colour = tree.select(3, 1e-9, 1e-9, error="colour", transfer_function=tf)
    by_data = tree.select(3, 1e-9, 1e-9)
    leaves = nodes["node"][nodes["leaf"] & (nodes["x1"] <= 8)]
    for sel, kind, span in ((by_colour, 0, (0, 5)), (by_data, 1, (3, 3))):
        picked = dict(zip(sel["node"].tolist(), zip(sel["kind"].tolist(), sel["a"].tolist(), sel["b"].tolist())))
        for leaf in leaves.tolist():
            covering = [n for n in picked if nodes["x0"][n] <= nodes["x0"][leaf] and nodes["x1"][n] >= nodes["x1"][leaf]
                        and nodes["y0"][n] <= nodes["y0"][leaf] and nodes["y1"][n] >= nodes["y1"][leaf]
                        and nodes["z0"][n] <= nodes["z0"][leaf] and nodes["z1"][n] >= nodes["z1"][leaf]]
            assert len(covering) == 1
            assert picked[covering[0]] == (kind, *span)
    # Tolerance 0 is exact with either error.
    exact = tree.select(3, 0.0, 0.0, error="colour", transfer_function=tf)
    assert (exact["kind"] == 1).all() and (exact["a"] == 3).all() and (exact["b"] == 3).all()


def test_colour_error_options_are_checked():
    tree = tspvol.build(two_regions(3), brick=8, progress=False)
    with pytest.raises(E.ParameterError, match="error"):
        tree.select(0, 0.1, 0.1, error="l2")
    with pytest.raises(E.ParameterError, match="transfer_function"):
        tree.select(0, 0.1, 0.1, transfer_function=tspvol.TransferFunction(**HIDES_LOW))
    with pytest.raises(E.InputTypeError, match="transfer_function"):
        tree.colour_errors("viridis")
    with pytest.raises(E.ParameterError, match="step"):
        tree.colour_errors(step=0.0)


# --------------------------------------------------------------------------- quality targets
#: Visible over the upper part of the values (-1.5 to 1.5) of the test below.
TARGET_LOOK = dict(colormap="viridis", opacity=[(-0.2, 0.0), (1.0, 0.3), (1.5, 0.8)], range=(-1.5, 1.5))


def over_black_rgb(frame):
    from tspvol.quality import over_black

    return over_black(frame).astype(np.float64)


@pytest.mark.parametrize("target", [30.0, 40.0])
def test_frames_for_a_psnr_target_are_predicted_to_meet_it_and_measure_within_a_decibel_of_it(target):
    # Odd sizes, missing voxels and a spacing other than 1: an animation played forward by one
    # renderer, whose later frames reuse what earlier ones drew (and keep their plan while it
    # is predicted to meet the target).
    t, z, y, x = np.meshgrid(np.arange(8), np.arange(21), np.arange(17), np.arange(29), indexing="ij")
    data = (np.sin(0.3 * x + 0.02 * t) * np.cos(0.25 * y) + 0.5 * np.sin(0.4 * z - 0.05 * t)).astype(np.float32)
    data[:, 3:6, 2:9, 4:12] = np.nan
    tree = tspvol.build(data, brick=8, spacing=(0.02, 0.05, 0.03), progress=False)
    tf = tspvol.TransferFunction(**TARGET_LOOK)
    cam = tspvol.Camera.orbit(tree, azimuth=35.0, elevation=25.0)
    r = tspvol.Renderer(tree, 72, 64, cam, tf, step=0.5)
    reused = 0
    for t in range(tree.steps):
        f = r.render(t, target_psnr=target)
        assert f.stats["predicted_psnr"] >= target
        measured = psnr(over_black_rgb(r.render_reference(t)), over_black_rgb(f))
        assert measured >= target - 1.0, (t, measured, f.stats["predicted_psnr"])
        reused += f.stats["images_reused"]
    assert reused > 0  # images of earlier steps were reused: the target was not met by exact frames
    # The exact end of the scale is the reference renderer's frame.
    exact = r.render(3, target_psnr=math.inf)
    assert np.abs(exact.image - r.render_reference(3).image).max() <= 1e-5


# --------------------------------------------------------------------------- format version 1
def v1_data():
    """The voxels tests/data/store_v1.tsp was built from (by tspvol with format version 1)."""
    t, z, y, x = np.meshgrid(np.arange(5), np.arange(9), np.arange(11), np.arange(13), indexing="ij")
    d = (np.sin(0.4 * x + 0.3 * t) * np.cos(0.5 * y) + 0.2 * z).astype(np.float32)
    d[:, 0, 0, :3] = np.nan
    return d


def test_a_version_1_store_opens_and_renders_with_the_data_metrics_and_refuses_colour_errors():
    old = tspvol.open(V1_STORE)
    new = tspvol.build(v1_data(), brick=8, spacing=(1.0, 1.5, 0.75), progress=False)
    assert old.metadata["format_version"] == 1 and old.summary()["format_version"] == 1
    assert old.summary_nbytes == 0 and old.summary()["summary_bytes"] == 0
    for key, value in new.stats().items():
        np.testing.assert_array_equal(old.stats()[key], value, err_msg=key)
    np.testing.assert_array_equal(old.read_step(2), v1_data()[2])
    tf = tspvol.TransferFunction(opacity=[(-0.5, 0.0), (1.5, 0.3)])
    r_old, r_new = (tspvol.Renderer(tr, 48, 40, transfer_function=tf) for tr in (old, new))
    assert np.abs(r_old.render(2).image - r_old.render_reference(2).image).max() < 1e-5
    np.testing.assert_array_equal(r_old.render(3, 0.05, 0.05).image, r_new.render(3, 0.05, 0.05).image)
    for ask in (lambda: old.colour_errors(tf), lambda: old.select(1, 0.1, 0.1, error="colour"), old.summaries):
        with pytest.raises(E.ParameterError, match=r"format version 1\).*rebuild"):
            ask()
