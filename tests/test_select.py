"""Oracle tests of ``Tree.select``: DESIGN.md's traversal, reimplemented in
``tests/oracle.py`` from the ``Tree.stats()`` and ``Tree.nodes()`` tables alone.

The oracle reads the tree's own statistics, so these tests check the traversal logic
(strict comparisons, the widest span that passed the temporal check, MEAN and DATA
rules, depth-first order) independently of how the statistics were computed
(``test_tree_stats.py`` checks those).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import tspvol
from oracle import DATA, MEAN, as_items, children_of, dfs_leaves
from oracle import select as oracle_select

HUGE = 1e300


# --------------------------------------------------------------------------- data sets
def _rng(seed):
    return np.random.default_rng(seed)


def random_T7():
    return (1.0 + _rng(1).random((7, 27, 13, 37))).astype(np.float32)


def random_T2():
    return (1.0 + _rng(2).random((2, 20, 9, 33))).astype(np.float32)


def random_T1():
    return (1.0 + _rng(3).random((1, 12, 30, 17))).astype(np.float32)


def smooth_T5():
    t, z, y, x = np.meshgrid(
        np.arange(5), np.arange(32), np.arange(24), np.arange(40), indexing="ij"
    )
    f = 2.0 + np.sin(0.21 * x + 0.3 * t) * np.cos(0.17 * y) + 0.5 * np.cos(0.13 * z - 0.2 * t)
    return f.astype(np.float32)


def const_static_T6():
    """Random time-varying data with an exactly constant cube (spatial error 0 -> MEAN
    items) and an exactly static region (temporal error 0 -> wide DATA spans)."""
    rng = _rng(4)
    d = (1.5 + rng.random((6, 30, 21, 40))).astype(np.float32)
    d[:, 0:16, 0:16, 0:16] = 2.0
    static = (1.2 + rng.random((30, 21, 40))).astype(np.float32)
    d[:, 16:, :, 16:] = static[16:, :, 16:]
    return d


def signed_T4():
    """A signed field with an exactly zero block, a block alternating +1/-1 over time
    (zero temporal mean: cov errors +inf) and a static block."""
    rng = _rng(5)
    d = rng.standard_normal((4, 17, 24, 19)).astype(np.float32)
    d[:, 8:16, 16:24, 8:16] = 0.0
    d[0::2, 0:8, 0:8, 0:8] = 1.0
    d[1::2, 0:8, 0:8, 0:8] = -1.0
    d[:, 0:17, 8:16, 8:19] = rng.standard_normal((17, 8, 11)).astype(np.float32)
    return d


# name -> (factory, brick, whether MEAN items and wide DATA spans must occur)
DATASETS = {
    "random_T7": (random_T7, 8, False),
    "random_T2": (random_T2, 16, False),
    "random_T1": (random_T1, 8, False),
    "smooth_T5": (smooth_T5, 8, False),
    "const_static_T6": (const_static_T6, 8, True),
    "const_static_T6_B16": (const_static_T6, 16, True),
    "signed_T4": (signed_T4, 8, False),
}
METRICS = ("cov", "range")
CASES = [(n, m) for n in DATASETS for m in METRICS]
CASE_IDS = [f"{n}-{m}" for n, m in CASES]


@functools.lru_cache(maxsize=None)
def get_data(name):
    d = DATASETS[name][0]()
    d.setflags(write=False)
    return d


@functools.lru_cache(maxsize=None)
def get_tree(name, metric):
    return tspvol.build(get_data(name), brick=DATASETS[name][1], metric=metric, progress=False)


@functools.lru_cache(maxsize=None)
def get_tables(name, metric):
    tree = get_tree(name, metric)
    nodes = {k: np.asarray(v) for k, v in tree.nodes().items()}
    stats = {k: np.asarray(v) for k, v in tree.stats().items()}
    return nodes, stats


def tolerance_grid(stats):
    """ts and tt values: 0, quantiles of the actual positive finite errors (values taken
    from the table, so strictness matters), the root's own errors, and inf."""

    def pick(col, qs):
        e = np.asarray(stats[col], dtype=np.float64)
        pos = e[(e > 0) & np.isfinite(e)]
        vals = [0.0]
        if pos.size:
            vals += [float(v) for v in np.quantile(pos, qs, method="lower")]
        root = np.asarray(stats["node"]).astype(np.int64) == 0
        a = np.asarray(stats["a"]).astype(np.int64)
        b = np.asarray(stats["b"]).astype(np.int64)
        top = root & (a == 0) & (b == b.max())
        vals += [float(v) for v in e[top] if np.isfinite(v) and v > 0]
        vals.append(math.inf)
        return sorted(set(vals))

    return pick("spatial_error", [0.1, 0.5, 0.9]), pick("temporal_error", [0.25, 0.75])


# --------------------------------------------------------------------------- helpers
def boxes(nodes):
    ids = np.asarray(nodes["node"]).astype(np.int64)
    cols = [np.asarray(nodes[c]).astype(np.int64) for c in ("x0", "x1", "y0", "y1", "z0", "z1")]
    return {int(n): tuple(int(c[i]) for c in cols) for i, n in enumerate(ids)}


def leaf_flags(nodes):
    return {
        int(n): bool(l)
        for n, l in zip(np.asarray(nodes["node"]).astype(np.int64), np.asarray(nodes["leaf"]))
    }


def check_invariants(items, t, box, leaf, grid_shape, where):
    paint = np.zeros(grid_shape, np.int32)
    for n, a, b, kind in items:
        assert kind in (MEAN, DATA), f"{where}: bad kind {kind}"
        assert a <= t <= b, f"{where}: item {(n, a, b, kind)} does not contain t={t}"
        if kind == DATA:
            assert leaf[n], f"{where}: DATA item on inner node {n}"
        x0, x1, y0, y1, z0, z1 = box[n]
        paint[z0:z1, y0:y1, x0:x1] += 1
    assert np.all(paint == 1), f"{where}: selected boxes do not partition the grid"


def first_difference(got, exp):
    for i, (g, e) in enumerate(zip(got, exp)):
        if g != e:
            return f"first difference at item {i}: got {g}, expected {e}"
    return f"lengths differ: got {len(got)} items, expected {len(exp)}"


def parents_of(nodes):
    ids = np.asarray(nodes["node"]).astype(np.int64).tolist()
    par = np.asarray(nodes["parent"]).astype(np.int64).tolist()
    return dict(zip(ids, par))


def ancestors(n, parent):
    out = []
    while n != -1:
        out.append(n)
        n = parent[n]
    return out


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("name,metric", CASES, ids=CASE_IDS)
def test_select_output_format(name, metric):
    tree = get_tree(name, metric)
    sel = tree.select(0, 0.0, 0.0)
    assert isinstance(sel, dict)
    for k in ("node", "a", "b", "kind"):
        assert k in sel, f"select() lacks column {k!r}"
        arr = np.asarray(sel[k])
        assert arr.ndim == 1
        assert np.issubdtype(arr.dtype, np.integer), f"column {k} has dtype {arr.dtype}"
    assert len({len(np.asarray(sel[k])) for k in ("node", "a", "b", "kind")}) == 1


@pytest.mark.parametrize("name,metric", CASES, ids=CASE_IDS)
def test_select_matches_oracle(name, metric):
    data = get_data(name)
    T = data.shape[0]
    tree = get_tree(name, metric)
    nodes, stats = get_tables(name, metric)
    box, leaf = boxes(nodes), leaf_flags(nodes)
    ts_grid, tt_grid = tolerance_grid(stats)
    n_mean = n_wide = 0
    for t in range(T):
        for ts in ts_grid:
            for tt in tt_grid:
                where = f"select(t={t}, ts={ts!r}, tt={tt!r})"
                got = as_items(tree.select(t, ts, tt))
                exp = oracle_select(stats, nodes, t, ts, tt)
                assert got == exp, f"{where}: {first_difference(got, exp)}"
                check_invariants(got, t, box, leaf, data.shape[1:], where)
                n_mean += sum(1 for it in got if it[3] == MEAN)
                n_wide += sum(1 for it in got if it[3] == DATA and it[1] < it[2])
    if DATASETS[name][2]:
        assert n_mean > 0, "test data should produce MEAN items"
        assert n_wide > 0, "test data should produce DATA items over spans wider than one step"


@pytest.mark.parametrize("name,metric", CASES, ids=CASE_IDS)
def test_zero_tolerances_select_every_leaf_as_data(name, metric):
    T = get_data(name).shape[0]
    tree = get_tree(name, metric)
    nodes, _ = get_tables(name, metric)
    leaves = dfs_leaves(nodes)
    for t in range(T):
        got = as_items(tree.select(t, 0.0, 0.0))
        assert got == [(n, t, t, DATA) for n in leaves], f"t={t}"


@pytest.mark.parametrize("name,metric", CASES, ids=CASE_IDS)
def test_extreme_tolerances(name, metric):
    """Huge tolerances: the root as MEAN over [0, T-1]; huge ts alone: the root as MEAN
    over [t, t]; huge tt alone: every leaf as DATA over [0, T-1] -- wherever the
    relevant errors are finite (cov errors can be +inf, which no tolerance passes)."""
    T = get_data(name).shape[0]
    tree = get_tree(name, metric)
    nodes, stats = get_tables(name, metric)
    node = np.asarray(stats["node"]).astype(np.int64)
    a = np.asarray(stats["a"]).astype(np.int64)
    b = np.asarray(stats["b"]).astype(np.int64)
    se = np.asarray(stats["spatial_error"], dtype=np.float64)
    te = np.asarray(stats["temporal_error"], dtype=np.float64)
    top = (a == 0) & (b == T - 1)
    root_top = (node == 0) & top
    leaves = dfs_leaves(nodes)
    leaf_tops = np.isin(node, leaves) & top
    checked = 0
    for t in range(T):
        if np.all(np.isfinite(se[root_top])) and np.all(np.isfinite(te[root_top])):
            for tol in (HUGE, math.inf):
                assert as_items(tree.select(t, tol, tol)) == [(0, 0, T - 1, MEAN)], (t, tol)
            checked += 1
        if np.all(np.isfinite(se[(node == 0) & (a == t) & (b == t)])):
            assert as_items(tree.select(t, HUGE, 0.0)) == [(0, t, t, MEAN)], t
            checked += 1
        if np.all(np.isfinite(te[leaf_tops])):
            assert as_items(tree.select(t, 0.0, HUGE)) == [(n, 0, T - 1, DATA) for n in leaves], t
            checked += 1
    assert checked > 0 or metric == "cov"


@pytest.mark.parametrize("name,metric", CASES, ids=CASE_IDS)
def test_step_out_of_range_is_refused(name, metric):
    T = get_data(name).shape[0]
    tree = get_tree(name, metric)
    for t in (-1, T):
        with pytest.raises((ValueError, IndexError)):
            tree.select(t, 0.0, 0.0)


def _cameras(tree):
    return [
        ("orbit-30-20", tspvol.Camera.orbit(tree, azimuth=30, elevation=20)),
        ("orbit-210--35", tspvol.Camera.orbit(tree, azimuth=210, elevation=-35)),
        ("orbit-120-60-persp", tspvol.Camera.orbit(tree, azimuth=120, elevation=60, fov=40)),
    ]


CAMERA_CASES = [
    ("random_T7", "range"),
    ("const_static_T6", "cov"),
    ("const_static_T6_B16", "range"),
    ("smooth_T5", "cov"),
]


@pytest.mark.parametrize("name,metric", CAMERA_CASES, ids=[f"{n}-{m}" for n, m in CAMERA_CASES])
def test_select_with_camera_is_a_permutation(name, metric):
    """A camera changes only the order (front to back), never the set of items; the
    order is still depth first (each subtree's items are contiguous)."""
    data = get_data(name)
    T = data.shape[0]
    tree = get_tree(name, metric)
    nodes, stats = get_tables(name, metric)
    parent = parents_of(nodes)
    ts_grid, tt_grid = tolerance_grid(stats)
    for label, cam in _cameras(tree):
        for t in sorted({0, T // 2, T - 1}):
            for ts in sorted({ts_grid[0], ts_grid[len(ts_grid) // 2], ts_grid[-1]}):
                for tt in sorted({tt_grid[0], tt_grid[len(tt_grid) // 2], tt_grid[-1]}):
                    where = f"{label}: select(t={t}, ts={ts!r}, tt={tt!r})"
                    plain = as_items(tree.select(t, ts, tt))
                    with_cam = as_items(tree.select(t, ts, tt, camera=cam))
                    assert len(with_cam) == len(plain), where
                    assert sorted(with_cam) == sorted(plain), where
                    # depth first: every subtree's items form one contiguous run
                    pos = {}
                    for i, (n, _, _, _) in enumerate(with_cam):
                        for anc in ancestors(n, parent):
                            pos.setdefault(anc, []).append(i)
                    for anc, p in pos.items():
                        assert p[-1] - p[0] + 1 == len(p), (
                            f"{where}: items under node {anc} are not contiguous"
                        )


def _orbit_direction(azimuth, elevation):
    az, el = math.radians(azimuth), math.radians(elevation)
    return np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])


@pytest.mark.parametrize("name,metric", CAMERA_CASES, ids=[f"{n}-{m}" for n, m in CAMERA_CASES])
@pytest.mark.parametrize("azimuth,elevation", [(30, 20), (210, -35), (-100, 50)])
def test_orthographic_camera_order_is_front_to_back(name, metric, azimuth, elevation):
    """For two sibling octree nodes that differ along one axis only (their boxes share a
    face), the one on the eye's side of that face comes first.  Orthographic orbit
    camera, so the eye's side is the sign of the view direction's component."""
    tree = get_tree(name, metric)
    nodes, _ = get_tables(name, metric)
    box = boxes(nodes)
    parent = parents_of(nodes)
    children = children_of(nodes)
    d = _orbit_direction(azimuth, elevation)  # from the centre towards the eye
    cam = tspvol.Camera.orbit(tree, azimuth=azimuth, elevation=elevation)
    T = get_data(name).shape[0]
    items = as_items(tree.select(T // 2, 0.0, 0.0, camera=cam))
    first = {}
    for i, (n, _, _, _) in enumerate(items):
        for anc in ancestors(n, parent):
            first.setdefault(anc, i)
    checked = 0
    for p, kids in children.items():
        for i, u in enumerate(kids):
            for v in kids[i + 1 :]:
                bu, bv = box[u], box[v]
                diff = [k for k in range(3) if bu[2 * k : 2 * k + 2] != bv[2 * k : 2 * k + 2]]
                if len(diff) != 1 or abs(d[diff[0]]) < 1e-6:
                    continue
                k = diff[0]
                lo, hi = (u, v) if box[u][2 * k] < box[v][2 * k] else (v, u)
                near, far = (hi, lo) if d[k] > 0 else (lo, hi)
                assert first[near] < first[far], (
                    f"node {near} (eye side along axis {'xyz'[k]}) must come before {far}"
                )
                checked += 1
    assert checked > 0
