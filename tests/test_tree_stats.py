"""Oracle tests of the TSP tree's skeleton and per-(node, span) statistics.

Written from DESIGN.md ("The TSP tree", "Public surface") only: every number in
``Tree.stats()`` is recomputed in float64 straight from the raw voxels by
``tests/oracle.py`` and compared row by row.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import tspvol
from oracle import isclose_err, oracle_stats, time_spans

NODE_COLS = ("node", "parent", "leaf", "x0", "x1", "y0", "y1", "z0", "z1")
STATS_COLS = ("node", "a", "b", "mean", "spatial_error", "temporal_error", "min", "max")
ERR_COLS = ("spatial_error", "temporal_error")


# --------------------------------------------------------------------------- data
def _rng(seed):
    return np.random.default_rng(seed)


def positive_data(T, shape=(50, 23, 37), seed=0):
    """1 + U[0, 1): strictly positive, so the cov metric has no zero means."""
    return (1.0 + _rng(seed + T).random((T,) + tuple(shape))).astype(np.float32)


def signed_data(T, shape=(29, 17, 41), seed=10):
    return (3.0 * _rng(seed + T).standard_normal((T,) + tuple(shape)) - 0.5).astype(np.float32)


def alternating_data():
    """Zeros, plus a brick-aligned region that is +1 at step 0 and -1 at step 1."""
    d = np.zeros((2, 16, 9, 24), np.float32)
    d[0, 0:8, :, 8:16] = 1.0
    d[1, 0:8, :, 8:16] = -1.0
    return d


def constant_region_data(T=4, seed=3):
    """Random positive data with an exactly constant cube [0, 16)^3 (brick aligned)."""
    d = (1.0 + _rng(seed).random((T, 40, 19, 35))).astype(np.float32)
    d[:, 0:16, 0:16, 0:16] = 2.0
    return d


DATA = {
    "pos_T1": lambda: positive_data(1),
    "pos_T2": lambda: positive_data(2),
    "pos_T7": lambda: positive_data(7),
    "signed_T5": lambda: signed_data(5),
    "signed_T2": lambda: signed_data(2, shape=(21, 33, 9)),
    "alternating": alternating_data,
    "const_region": constant_region_data,
}


@functools.lru_cache(maxsize=None)
def get_data(name):
    d = DATA[name]()
    d.setflags(write=False)
    return d


@functools.lru_cache(maxsize=None)
def get_tree(name, brick, metric):
    return tspvol.build(get_data(name), brick=brick, metric=metric, progress=False)


def tables(tree):
    nodes = tree.nodes()
    stats = tree.stats()
    assert isinstance(nodes, dict) and isinstance(stats, dict)
    for c in NODE_COLS:
        assert c in nodes, f"Tree.nodes() lacks column {c!r}"
    for c in STATS_COLS:
        assert c in stats, f"Tree.stats() lacks column {c!r}"
    nodes = {k: np.asarray(v) for k, v in nodes.items()}
    stats = {k: np.asarray(v) for k, v in stats.items()}
    assert len({len(v) for v in nodes.values()}) == 1, "nodes columns of unequal length"
    assert len({len(v) for v in stats.values()}) == 1, "stats columns of unequal length"
    out_n = {c: nodes[c].astype(np.int64) for c in NODE_COLS if c != "leaf"}
    out_n["leaf"] = nodes["leaf"].astype(bool)
    out_s = {c: stats[c].astype(np.int64) for c in ("node", "a", "b")}
    for c in STATS_COLS[3:]:
        out_s[c] = stats[c].astype(np.float64)
    return out_n, out_s


# --------------------------------------------------------------------------- checks
def check_octree(nodes, shape, B):
    T, nz, ny, nx = shape
    ids = nodes["node"]
    N = len(ids)
    assert N >= 1
    assert np.array_equal(np.sort(ids), np.arange(N)), "node ids are not exactly 0..N-1"
    order = np.argsort(ids)
    nd = {c: v[order] for c, v in nodes.items()}  # row i is node i
    parent = nd["parent"]
    x0, x1, y0, y1, z0, z1 = (nd[c] for c in ("x0", "x1", "y0", "y1", "z0", "z1"))

    # root
    assert parent[0] == -1, "root 0 must have parent -1"
    assert (x0[0], x1[0], y0[0], y1[0], z0[0], z1[0]) == (0, nx, 0, ny, 0, nz), (
        "root must cover the whole grid"
    )
    assert np.all(parent[1:] >= 0) and np.all(parent[1:] < N), "bad parent ids"
    assert np.all(parent[1:] != np.arange(1, N)), "a node is its own parent"

    # boxes non-empty and inside the grid
    assert np.all((0 <= x0) & (x0 < x1) & (x1 <= nx))
    assert np.all((0 <= y0) & (y0 < y1) & (y1 <= ny))
    assert np.all((0 <= z0) & (z0 < z1) & (z1 <= nz))

    children = {i: [] for i in range(N)}
    for i in range(1, N):
        children[int(parent[i])].append(i)

    # every node reachable from the root (no cycles, no orphans)
    seen = set()
    stack = [0]
    while stack:
        n = stack.pop()
        assert n not in seen, f"node {n} reached twice"
        seen.add(n)
        stack.extend(children[n])
    assert len(seen) == N, "some nodes are not descendants of the root"

    for i in range(N):
        kids = children[i]
        assert len(kids) in (0, 1, 2, 4, 8), f"node {i} has {len(kids)} children"
        assert bool(nd["leaf"][i]) == (len(kids) == 0), f"node {i}: leaf flag vs children"
        if kids:
            # children partition the parent: paint a counter over the parent's box
            cnt = np.zeros((z1[i] - z0[i], y1[i] - y0[i], x1[i] - x0[i]), np.int32)
            for c in kids:
                assert x0[i] <= x0[c] and x1[c] <= x1[i], f"child {c} outside parent {i} (x)"
                assert y0[i] <= y0[c] and y1[c] <= y1[i], f"child {c} outside parent {i} (y)"
                assert z0[i] <= z0[c] and z1[c] <= z1[i], f"child {c} outside parent {i} (z)"
                cnt[
                    z0[c] - z0[i] : z1[c] - z0[i],
                    y0[c] - y0[i] : y1[c] - y0[i],
                    x0[c] - x0[i] : x1[c] - x0[i],
                ] += 1
            assert np.all(cnt == 1), f"children of node {i} do not partition it"

    leaves = np.flatnonzero(nd["leaf"])
    assert len(leaves) >= 1
    ext = np.stack([x1 - x0, y1 - y0, z1 - z0], axis=1)[leaves]
    assert np.all(ext <= B), f"leaf larger than {B} voxels along an axis: {ext.max(axis=0)}"
    grid = np.zeros((nz, ny, nx), np.int32)
    for i in leaves:
        grid[z0[i] : z1[i], y0[i] : y1[i], x0[i] : x1[i]] += 1
    assert np.all(grid == 1), "leaves do not partition the grid"
    return nd, children


def check_spans(stats, N, T):
    keys = list(zip(stats["node"].tolist(), stats["a"].tolist(), stats["b"].tolist()))
    assert len(keys) == N * (2 * T - 1), (
        f"{len(keys)} stats rows, expected N*(2T-1) = {N * (2 * T - 1)}"
    )
    assert len(set(keys)) == len(keys), "duplicate (node, a, b) rows"
    expected = {(n, a, b) for n in range(N) for (a, b) in time_spans(T)}
    assert set(keys) == expected, "stats spans are not the binary time tree's spans"


def _bad_rows(stats, mask, col, expected, limit=5):
    idx = np.flatnonzero(~mask)[:limit]
    return "; ".join(
        f"node {stats['node'][i]} [{stats['a'][i]},{stats['b'][i]}] {col}: "
        f"got {stats[col][i]!r}, expected {expected[i]!r}"
        for i in idx
    )


def compare_with_oracle(stats, expected, data):
    scale = max(1.0, float(np.nanmax(np.abs(np.asarray(data, np.float32)), initial=0.0)))
    for col in ("mean", "min", "max"):
        got = stats[col]
        exp = expected[col]
        atol = 1e-12 * scale if col == "mean" else 0.0
        # NaN exactly where the (node, span) is empty, close values elsewhere.
        both_missing = np.isnan(got) & np.isnan(exp)
        ok = both_missing | (np.isfinite(got) & (np.abs(got - exp) <= atol + 1e-9 * np.abs(exp)))
        assert ok.all(), f"{(~ok).sum()} rows differ: " + _bad_rows(stats, ok, col, exp)
    for col in ERR_COLS:
        ok = isclose_err(stats[col], expected[col], rtol=1e-7, atol=1e-12)
        assert ok.all(), f"{(~ok).sum()} rows differ: " + _bad_rows(stats, ok, col, expected[col])
    for col in ERR_COLS:
        assert np.all(stats[col] >= 0), f"negative {col}"


def check_tree_against_oracle(tree, data, metric):
    nodes, stats = tables(tree)
    check_spans(stats, len(nodes["node"]), data.shape[0])
    expected = oracle_stats(data, nodes, (stats["node"], stats["a"], stats["b"]), metric)
    compare_with_oracle(stats, expected, data)
    return nodes, stats


# --------------------------------------------------------------------------- cases
CASES = [
    (name, B, metric)
    for name in ("pos_T1", "pos_T2", "pos_T7")
    for B in (8, 16)
    for metric in ("cov", "range")
] + [
    ("signed_T5", 8, "range"),
    ("signed_T2", 16, "range"),
    ("alternating", 8, "cov"),
    ("alternating", 8, "range"),
    ("const_region", 8, "cov"),
    ("const_region", 16, "range"),
]
CASE_IDS = [f"{n}-B{B}-{m}" for n, B, m in CASES]


@pytest.mark.parametrize("name,B,metric", CASES, ids=CASE_IDS)
def test_tree_metadata(name, B, metric):
    data = get_data(name)
    tree = get_tree(name, B, metric)
    assert tuple(tree.shape) == data.shape
    assert tree.brick == B
    assert tree.metric == metric


@pytest.mark.parametrize("name,B,metric", CASES, ids=CASE_IDS)
def test_octree_skeleton(name, B, metric):
    data = get_data(name)
    nodes, _ = tables(get_tree(name, B, metric))
    check_octree(nodes, data.shape, B)


@pytest.mark.parametrize("name,B", sorted({(n, B) for n, B, _ in CASES}))
def test_leaves_are_brick_aligned(name, B):
    """Branch-on-need with B a power of two splits on multiples of B, so the leaves are
    exactly the cells [kB, min((k+1)B, n)) of the brick grid."""
    data = get_data(name)
    _, nz, ny, nx = data.shape
    nodes, _ = tables(get_tree(name, B, "range"))
    leaf = nodes["leaf"]
    got = set(
        zip(*(nodes[c][leaf].tolist() for c in ("x0", "x1", "y0", "y1", "z0", "z1")))
    )

    def cells(n):
        return [(k, min(k + B, n)) for k in range(0, n, B)]

    expected = {
        (xa, xb, ya, yb, za, zb)
        for (za, zb) in cells(nz)
        for (ya, yb) in cells(ny)
        for (xa, xb) in cells(nx)
    }
    assert got == expected


@pytest.mark.parametrize("name,B,metric", CASES, ids=CASE_IDS)
def test_stats_match_oracle(name, B, metric):
    data = get_data(name)
    check_tree_against_oracle(get_tree(name, B, metric), data, metric)


# --------------------------------------------------------------------------- exact zeros
@pytest.mark.parametrize("metric", ["cov", "range"])
@pytest.mark.parametrize("value", [2.5, 0.0, -1.25, 0.1])
def test_constant_data_errors_exactly_zero(metric, value):
    data = np.full((5, 19, 12, 21), value, np.float32)
    tree = tspvol.build(data, brick=8, metric=metric, progress=False)
    nodes, stats = tables(tree)
    check_spans(stats, len(nodes["node"]), 5)
    v = float(np.float32(value))
    assert np.all(stats["spatial_error"] == 0.0)
    assert np.all(stats["temporal_error"] == 0.0)
    assert np.all(stats["min"] == v) and np.all(stats["max"] == v)
    np.testing.assert_allclose(stats["mean"], v, rtol=1e-12, atol=0)


@pytest.mark.parametrize("B,metric", [(8, "cov"), (8, "range"), (16, "cov"), (16, "range")])
def test_constant_region_errors_exactly_zero(B, metric):
    data = get_data("const_region")
    tree = get_tree("const_region", B, metric)
    nodes, stats = tables(tree)
    inside = (
        (nodes["x1"] <= 16) & (nodes["y1"] <= 16) & (nodes["z1"] <= 16)
    )  # boxes start at >= 0, so this is "box inside [0, 16)^3"
    inside_ids = set(nodes["node"][inside].tolist())
    assert inside_ids, "no node lies inside the constant cube"
    rows = np.isin(stats["node"], list(inside_ids))
    assert rows.sum() == len(inside_ids) * (2 * data.shape[0] - 1)
    assert np.all(stats["spatial_error"][rows] == 0.0)
    assert np.all(stats["temporal_error"][rows] == 0.0)
    assert np.all(stats["mean"][rows] == 2.0)
    assert np.all(stats["min"][rows] == 2.0) and np.all(stats["max"][rows] == 2.0)


def test_cov_ratio_rules():
    """0/0 = 0 and x/0 = +inf (x > 0), on values where all the arithmetic is exact."""
    data = get_data("alternating")
    nodes, stats = tables(get_tree("alternating", 8, "cov"))
    box = {
        int(n): tuple(int(nodes[c][i]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        for i, n in enumerate(nodes["node"])
    }

    def touches_region(b):
        x0, x1, y0, y1, z0, z1 = b
        return x0 < 16 and x1 > 8 and z0 < 8 and z1 > 0

    def inside_region(b):
        x0, x1, y0, y1, z0, z1 = b
        return x0 >= 8 and x1 <= 16 and z1 <= 8

    n_inf = 0
    for i in range(len(stats["node"])):
        n, a, b = int(stats["node"][i]), int(stats["a"][i]), int(stats["b"][i])
        se, te, m = stats["spatial_error"][i], stats["temporal_error"][i], stats["mean"][i]
        if not touches_region(box[n]):
            # all zeros: mean 0, std 0 -> 0/0 = 0
            assert (m, se, te) == (0.0, 0.0, 0.0), (n, a, b, m, se, te)
        elif (a, b) == (0, 1):
            # +1 and -1 in equal numbers: mean exactly 0, std > 0 -> inf, and every
            # region voxel has mean 0 and std 1 over the span -> temporal inf
            assert m == 0.0, (n, m)
            assert se == math.inf and te == math.inf, (n, se, te)
            n_inf += 1
        else:
            # a single step: every voxel's temporal std is 0 -> temporal error 0
            assert te == 0.0, (n, a, b, te)
            if inside_region(box[n]):
                assert se == 0.0 and abs(m) == 1.0, (n, a, b, m, se)
            else:
                assert 0.0 < se < math.inf, (n, a, b, se)
    assert n_inf >= 1
    check_tree_against_oracle(get_tree("alternating", 8, "cov"), data, "cov")


# --------------------------------------------------------------------------- built-in data
@pytest.mark.parametrize("metric", ["cov", "range"])
def test_shock_wave_small(metric):
    try:
        from tspvol.datasets import shock_wave
    except ImportError as exc:  # pragma: no cover - depends on the package
        pytest.skip(f"tspvol.datasets.shock_wave is not importable: {exc}")
    data = np.asarray(shock_wave(nx=64, ny=32, nz=32, steps=6))
    assert data.shape == (6, 32, 32, 64)
    tree = tspvol.build(data, brick=16, metric=metric, progress=False)
    assert tuple(tree.shape) == data.shape
    nodes, _ = tables(tree)
    check_octree(nodes, data.shape, 16)
    check_tree_against_oracle(tree, data, metric)


# --------------------------------------------------------------------------- dtypes
def _int16():
    return _rng(21).integers(-30000, 30001, size=(3, 19, 10, 21)).astype(np.int16)


def _int16_positive():
    return _rng(25).integers(1, 30001, size=(3, 19, 10, 21)).astype(np.int16)


def _uint8():
    d = _rng(22).integers(0, 256, size=(4, 17, 11, 20)).astype(np.uint8)
    d[:, :8, :8, :8] = 0  # an all-zero brick: 0/0 = 0 under cov
    return d


def _int32_large():
    # magnitudes above 2**24: the float32 conversion rounds
    return _rng(23).integers(-(2**30), 2**30, size=(3, 12, 9, 18)).astype(np.int32)


def _float64_off_grid():
    x32 = (1.0 + _rng(24).random((4, 13, 18, 11))).astype(np.float32)
    # +0.45 ulp: rounds back to x32, but biases every float64 statistic by ~5e-8
    x64 = x32.astype(np.float64) + 0.45 * np.spacing(x32).astype(np.float64)
    assert np.array_equal(x64.astype(np.float32), x32)
    return x64


DTYPE_CASES = [
    ("int16", _int16, "range"),
    ("int16", _int16_positive, "cov"),
    ("uint8", _uint8, "cov"),
    ("uint8", _uint8, "range"),
    ("int32", _int32_large, "range"),
    ("float64", _float64_off_grid, "cov"),
    ("float64", _float64_off_grid, "range"),
]


@pytest.mark.parametrize(
    "label,make,metric", DTYPE_CASES, ids=[f"{l}-{m}" for l, _, m in DTYPE_CASES]
)
def test_dtype_inputs_use_float32_conversion(label, make, metric):
    raw = make()
    assert raw.dtype == np.dtype(label)
    x32 = raw.astype(np.float32)
    tree = tspvol.build(raw, brick=8, metric=metric, progress=False)
    assert tuple(tree.shape) == raw.shape
    nodes, stats = check_tree_against_oracle(tree, x32, metric)

    if label == "float64":
        # the check can tell float64 statistics from float32 ones
        assert float(raw.min()) != float(x32.min())
        assert stats["min"].min() == float(x32.min())
        assert stats["max"].max() == float(x32.max())

    # and the same table as building from the float32 array itself
    ref_nodes, ref_stats = tables(tspvol.build(x32, brick=8, metric=metric, progress=False))
    o = np.argsort(nodes["node"])
    ro = np.argsort(ref_nodes["node"])
    for c in NODE_COLS:
        assert np.array_equal(nodes[c][o], ref_nodes[c][ro]), f"nodes column {c} differs"
    key = np.lexsort((stats["b"], stats["a"], stats["node"]))
    rkey = np.lexsort((ref_stats["b"], ref_stats["a"], ref_stats["node"]))
    for c in ("node", "a", "b"):
        assert np.array_equal(stats[c][key], ref_stats[c][rkey])
    scale = max(1.0, float(np.abs(x32).max()))
    for c in STATS_COLS[3:]:
        atol = 1e-12 * scale if c == "mean" else 1e-12
        ok = isclose_err(stats[c][key], ref_stats[c][rkey], rtol=1e-12, atol=atol)
        assert ok.all(), f"{c} differs from the float32 build"


# --------------------------------------------------------------------------- voxels held once
class CountingReader:
    """A reader that records which steps were read, and hands out each step once."""

    def __init__(self, data):
        self.data, self.shape, self.dtype = data, data.shape, data.dtype
        self.reads = []

    def read_step(self, t):
        self.reads.append(t)
        return self.data[t].copy()


@pytest.mark.parametrize("dtype", [np.float32, np.int16])
def test_an_in_memory_tree_keeps_no_reference_to_its_input(dtype):
    """The tree's voxels are its own padded bricks: the input array can be collected once the
    tree is built, and every step still reads back exactly (in float32)."""
    import gc
    import weakref

    source = (get_data("signed_T5") * 100).astype(dtype)  # odd grid: short bricks on every axis
    expected = source.astype(np.float32)
    array = source.copy()
    alive = weakref.ref(array)
    tree = tspvol.build(array, brick=8, metric="range", spacing=(0.5, 1.0, 2.0), progress=False)
    del array
    gc.collect()
    assert alive() is None, "the tree holds its input"
    for t in range(expected.shape[0]):
        assert np.array_equal(tree.read_step(t), expected[t])
    assert np.array_equal(tree.to_dask().compute(), expected)
    check_tree_against_oracle(tree, expected, "range")


def test_a_reader_is_read_one_step_at_a_time_into_the_same_tree():
    data = get_data("pos_T7")
    reader = CountingReader(data)
    tree = tspvol.build(reader, brick=16, metric="cov", progress=False)
    assert reader.reads == list(range(data.shape[0]))
    _, stats = tables(tree)
    _, from_array = tables(get_tree("pos_T7", 16, "cov"))
    for c in STATS_COLS:
        assert np.array_equal(stats[c], from_array[c]), c


# --------------------------------------------------------------------------- missing voxels
def masked_data(T=6, nz=19, ny=21, nx=27, seed=8):
    """A positive field with missing voxels (NaN, as a land mask or a solid body): whole
    bricks (x < 8, y < 8 at B = 8), part of a brick (one z plane of a few columns), a body
    that appears at some steps only, and a column missing at every step but one."""
    data = positive_data(T, (nz, ny, nx), seed=seed)
    data[:, :, :8, :8] = np.nan  # land: whole bricks of 8
    data[:, 11, 3:6, 12:19] = np.nan  # part of a brick
    data[1::2, 4:9, ny - 7:ny - 1, nx - 7:nx - 1] = np.nan  # a body at odd steps only
    data[:-1, :, ny - 4, 2] = np.nan  # missing at every step but the last
    return data


@pytest.mark.parametrize("B", [8, 16])
@pytest.mark.parametrize("metric", ["cov", "range"])
def test_missing_voxels_match_the_nan_aware_oracle(B, metric):
    """Every (node, span) against numpy's nan-aware recomputation of DESIGN.md's rules."""
    data = masked_data()
    tree = tspvol.build(data, brick=B, metric=metric, spacing=(0.5, 1.0, 2.0), progress=False)
    nodes, stats = check_tree_against_oracle(tree, data, metric)
    empty = np.isnan(stats["mean"])
    if B == 8:
        assert empty.any(), "whole bricks are missing at B = 8"
    assert np.all(stats["spatial_error"][empty] == 0) and np.all(stats["temporal_error"][empty] == 0)
    assert np.isinf(stats["spatial_error"]).any() and np.isinf(stats["temporal_error"]).any()
    lo, hi = tree.value_range
    assert (lo, hi) == (np.nanmin(data), np.nanmax(data))


def test_missing_voxels_survive_a_store(tmp_path):
    """A store keeps missing voxels (a brick missing everywhere is written like any other)
    and gives the same statistics and voxels as the tree in memory."""
    data = masked_data(T=3, nz=16, ny=16, nx=16)
    memory = tspvol.build(data, brick=8, progress=False)
    stored = tspvol.build(data, tmp_path / "masked.tsp", brick=8, progress=False)
    for col in ("mean", "spatial_error", "temporal_error", "min", "max"):
        np.testing.assert_array_equal(stored.stats()[col], memory.stats()[col])
    for t in range(3):
        np.testing.assert_array_equal(tspvol.open(tmp_path / "masked.tsp").read_step(t), data[t])
    chunks = list((tmp_path / "masked.tsp" / "bricks" / "c").rglob("*"))
    assert sum(c.is_file() for c in chunks) == 3 * len(memory.nodes()["node"][memory.nodes()["leaf"]])


def test_a_series_missing_everywhere_is_empty():
    data = np.full((2, 9, 9, 9), np.nan, dtype=np.float32)
    tree = tspvol.build(data, brick=8, progress=False)
    stats = tree.stats()
    assert np.isnan(stats["mean"]).all() and (stats["spatial_error"] == 0).all()
    assert all(np.isnan(v) for v in tree.value_range)
