"""Helpers for the rendering tests, written from DESIGN.md ("Rendering", "Traversal",
"Public surface") without reference to the implementation.

* data generators (smooth, noisy, constant, part static / part changing);
* :func:`max_diff` and :func:`assert_not_blank` for image comparisons;
* :func:`item_keys` -- DESIGN.md's partial-image cache keys of a selection;
* :func:`padded_range` / :func:`expected_skipped` -- the transfer-function skip rule from the
  raw data and the tree's tables;
* :func:`ortho_axis_rays` -- the world positions of orthographic pixel rays, to count samples
  in numpy for the analytic checks.
"""

from __future__ import annotations

import math
import time

import numpy as np


def _import_tspvol(attempts=40):
    """``import tspvol``, retried for a while: the Rust core may be rebuilt by someone else
    while the tests start, and a half-written extension fails to import."""
    for i in range(attempts):
        try:
            import tspvol as module

            return module
        except ImportError:
            if i == attempts - 1:
                raise
            time.sleep(0.5)


tspvol = _import_tspvol()

MEAN = 0
DATA = 1


# --------------------------------------------------------------------------- robustness
def retry_import_errors(fn, *args, attempts=20, **kwargs):
    """Calls ``fn``; the Rust core may be rebuilt by someone else while the tests run, so an
    ImportError / AttributeError of a half-written extension is retried a few times."""
    for i in range(attempts):
        try:
            return fn(*args, **kwargs)
        except ImportError:
            if i == attempts - 1:
                raise
            time.sleep(0.5)
    raise AssertionError("unreachable")


# --------------------------------------------------------------------------- data sets
def smooth_series(T, nz, ny, nx, seed=0, offset=2.0):
    """A smooth, time-varying field in about [offset - 1.5, offset + 1.5]."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 2 * np.pi, size=4)
    t, z, y, x = np.meshgrid(np.arange(T), np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    f = (
        offset
        + np.sin(0.23 * x + 0.31 * t + p[0]) * np.cos(0.19 * y + p[1])
        + 0.5 * np.cos(0.17 * z - 0.2 * t + p[2])
        + 0.1 * np.sin(0.7 * x * 0.5 + 0.4 * y + 0.3 * z + p[3])
    )
    return f.astype(np.float32)


def opacity_ramp(lo, hi, a_lo=0.02, a_hi=0.25):
    """Opacity points that are positive over the whole range (nothing is ever skipped)."""
    return [(lo, a_lo), (0.5 * (lo + hi), 0.5 * (a_lo + a_hi)), (hi, a_hi)]


def build(data, brick=8, **kw):
    return retry_import_errors(tspvol.build, data, brick=brick, progress=False, **kw)


# --------------------------------------------------------------------------- images
def max_diff(a, b):
    a = np.asarray(a.image if hasattr(a, "image") else a, dtype=np.float64)
    b = np.asarray(b.image if hasattr(b, "image") else b, dtype=np.float64)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def assert_not_blank(frame, min_alpha=0.05, min_fraction=0.05):
    """The frame shows something: enough pixels with a real opacity and some colour."""
    img = frame.image
    alpha = img[..., 3]
    covered = alpha > min_alpha
    assert covered.mean() >= min_fraction or (alpha.size == 1 and covered.all()), (
        f"frame is (nearly) blank: {covered.sum()} of {alpha.size} pixels have alpha > {min_alpha}"
    )
    assert img[..., :3][covered].max() > 0.05, "the covered pixels have no colour"


# --------------------------------------------------------------------------- cache keys
def item_keys(sel, visible=None):
    """DESIGN.md's cache keys of the selected items: (node, DATA, a) for a DATA item (its
    pixels depend on step a only) and (node, MEAN, a, b) for a MEAN item."""
    keys = []
    for i, (n, a, b, k) in enumerate(zip(sel["node"], sel["a"], sel["b"], sel["kind"])):
        if visible is not None and not visible[i]:
            continue
        if int(k) == DATA:
            keys.append((int(n), DATA, int(a)))
        else:
            keys.append((int(n), MEAN, int(a), int(b)))
    return keys


# --------------------------------------------------------------------------- skipping
def node_bounds(tree):
    """node id -> (x0, x1, y0, y1, z0, z1)."""
    n = tree.nodes()
    return {
        int(i): tuple(int(n[c][j]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        for j, i in enumerate(n["node"])
    }


def padded_range(data, step, bounds):
    """Min and max over a brick's own voxels plus one ghost voxel beyond each face of its
    owned box [x0, x1): voxels x0-1 .. x1+1 inclusive (clamped to the grid). These are every
    voxel a sample in the box reads for trilinear interpolation (floor(p) .. floor(p)+1 <= x1)
    and for the central-difference gradient at p +- 1 (x0-1 .. x1+1)."""
    x0, x1, y0, y1, z0, z1 = bounds
    _, nz, ny, nx = data.shape
    blk = data[
        step,
        max(z0 - 1, 0) : min(z1 + 2, nz),
        max(y0 - 1, 0) : min(y1 + 2, ny),
        max(x0 - 1, 0) : min(x1 + 2, nx),
    ].astype(np.float32)
    return float(blk.min()), float(blk.max())


def own_range(data, step, bounds):
    x0, x1, y0, y1, z0, z1 = bounds
    blk = data[step, z0:z1, y0:y1, x0:x1].astype(np.float32)
    return float(blk.min()), float(blk.max())


def stat_mean(tree, node, a, b, _cache={}):
    key = id(tree)
    if key not in _cache:
        s = tree.stats()
        _cache[key] = (tree, {(int(n), int(aa), int(bb)): float(m) for n, aa, bb, m in zip(s["node"], s["a"], s["b"], s["mean"])})
    return _cache[key][1][(node, a, b)]


def expected_visibility(tree, data, sel, threshold, ghost=True):
    """Per selected item, True when it is drawn: for an opacity function that is zero for
    values <= ``threshold`` and positive above, an item is skipped when every value its
    samples read is <= threshold (DATA: the padded brick at step a; MEAN: its mean)."""
    bounds = node_bounds(tree)
    vis = []
    for n, a, b, k in zip(sel["node"], sel["a"], sel["b"], sel["kind"]):
        n, a, b, k = int(n), int(a), int(b), int(k)
        if k == MEAN:
            hi = np.float32(stat_mean(tree, n, a, b))
        else:
            hi = (padded_range if ghost else own_range)(data, a, bounds[n])[1]
        vis.append(bool(hi > threshold))
    return np.array(vis, dtype=bool)


# --------------------------------------------------------------------------- rays
def ortho_pixel_offsets(width, height, view_height):
    """Offsets (sx, sy) in world units of the pixel centres from the camera position for an
    orthographic camera: image x along forward x up, row 0 at the top (DESIGN.md)."""
    half_h = 0.5 * view_height
    half_w = half_h * width / height
    sx = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * half_w
    sy = (1.0 - 2.0 * (np.arange(height) + 0.5) / height) * half_h
    return sx, sy


def count_samples_1d(start, step, direction, lo, hi, kmax=100000):
    """Number of k >= 0 with lo <= start + direction * k * step <= hi (sample positions as in
    DESIGN.md: t_k = k * dt from the ray origin), counted in float64."""
    k = np.arange(kmax, dtype=np.float64)
    pos = start + direction * (k * step)
    return int(np.count_nonzero((pos >= lo) & (pos <= hi))), pos


def sample_alpha(alpha, dt):
    """Per-sample opacity of DESIGN.md: 1 - (1 - alpha)^dt."""
    return 1.0 - (1.0 - alpha) ** dt


def colormap_rgb(name, u):
    """RGB of a matplotlib colour map at u in [0, 1], interpolated linearly in a 256-entry
    table (the table is what DESIGN.md's "colour map" is sampled into; with u on a table
    entry this is matplotlib's own colour)."""
    import matplotlib

    table = matplotlib.colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3]
    f = float(np.clip(u, 0.0, 1.0)) * 255.0
    i = min(int(math.floor(f)), 254)
    w = f - i
    return (1 - w) * table[i] + w * table[i + 1]
