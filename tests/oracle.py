"""Independent pure-numpy oracle for tspvol's TSP tree.

Written from ``DESIGN.md`` ("The TSP tree", "Traversal", "Public surface") and the
paper's sections 3.1-3.2 only, without reference to the implementation, so that the
tests built on it are an independent check.

* :func:`time_spans` -- the spans of the binary time tree over steps ``[0, T-1]``.
* :func:`node_span_stats` -- mean, spatial error, temporal error, min and max of one
  (octree node, time span) pair, straight from the raw voxels, in float64.
* :func:`oracle_stats` -- the same for every row of a ``Tree.stats()``-like table.
* :func:`select` -- the traversal of DESIGN.md, from the ``Tree.stats()`` and
  ``Tree.nodes()`` tables only.
* :func:`dfs_leaves` -- the octree leaves in depth-first, ascending-id order.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MEAN",
    "DATA",
    "time_spans",
    "time_child",
    "data_range",
    "node_span_stats",
    "oracle_stats",
    "select",
    "dfs_leaves",
    "children_of",
    "as_table",
    "as_items",
    "isclose_err",
]

MEAN = 0
DATA = 1

_NODE_INT_COLS = ("node", "parent", "x0", "x1", "y0", "y1", "z0", "z1")
_STATS_INT_COLS = ("node", "a", "b")
_STATS_FLOAT_COLS = ("mean", "spatial_error", "temporal_error", "min", "max")


# --------------------------------------------------------------------------- time tree
def time_spans(T):
    """All spans ``(a, b)`` of the binary time tree over ``[0, T-1]``, pre-order.

    A span with ``a < b`` has the children ``(a, m)`` and ``(m + 1, b)`` with
    ``m = (a + b) // 2``; a span with ``a == b`` is a leaf.  There are ``2T - 1``.
    """
    T = int(T)
    if T < 1:
        raise ValueError("T must be >= 1")
    out = []
    stack = [(0, T - 1)]
    while stack:
        a, b = stack.pop()
        out.append((a, b))
        if a < b:
            m = (a + b) // 2
            stack.append((m + 1, b))  # pushed first so (a, m) comes out first
            stack.append((a, m))
    return out


def time_child(a, b, t):
    """The child span of ``(a, b)`` (``a < b``) that contains step ``t``."""
    if not a < b:
        raise ValueError(f"span ({a}, {b}) is a time leaf")
    if not a <= t <= b:
        raise ValueError(f"step {t} is not in span ({a}, {b})")
    m = (a + b) // 2
    return (a, m) if t <= m else (m + 1, b)


# --------------------------------------------------------------------------- statistics
def _as_f64_block(data, x0, x1, y0, y1, z0, z1, a, b):
    """The voxels of the box and span as float64 values of their float32 conversion."""
    blk = np.asarray(data[a : b + 1, z0:z1, y0:y1, x0:x1])
    if blk.size == 0:
        raise ValueError("empty node or span")
    return blk.astype(np.float32).astype(np.float64)


def data_range(data):
    """R = max - min of the whole data set's finite values (float32 values, difference in
    float64); 0 when every value is missing (NaN)."""
    arr = np.asarray(data).astype(np.float32)
    if np.isnan(arr).all():
        return 0.0
    return float(np.float64(np.nanmax(arr)) - np.float64(np.nanmin(arr)))


def _ratio(num, den):
    """num / den elementwise with 0/0 = 0 and x/0 = +inf for x > 0 (num >= 0)."""
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = num / den
    return np.where(num == 0.0, 0.0, np.where(den == 0.0, np.inf, q))


def node_span_stats(data, x0, x1, y0, y1, z0, z1, a, b, metric, R=None):
    """Statistics of one (octree node, time span) pair, straight from the voxels.

    ``data`` is ``(T, nz, ny, nx)`` (converted to float32 first, then float64); the box
    is ``[x0, x1) x [y0, y1) x [z0, z1)`` and the span is steps ``a..b`` inclusive.
    Population standard deviations.  ``metric`` is ``"cov"`` or ``"range"``; ``R`` is the
    whole data set's range (needed for ``"range"``; see :func:`data_range`).

    Returns a dict with ``mean, spatial_error, temporal_error, min, max`` (floats).
    """
    blk = _as_f64_block(data, x0, x1, y0, y1, z0, z1, a, b)
    # DESIGN.md's missing voxels: statistics over the finite voxels; none is an empty
    # (node, span); some missing makes the spatial error +inf; a voxel missing at every step
    # of the span is left out of the temporal error, one missing at some steps makes it +inf.
    finite = ~np.isnan(blk)
    if not finite.any():
        return {"mean": np.nan, "spatial_error": 0.0, "temporal_error": 0.0, "min": np.nan, "max": np.nan}
    values = blk[finite]
    mean = float(values.mean())
    s = float(values.std())  # population (ddof=0), two-pass in numpy
    vmin = float(values.min())
    vmax = float(values.max())
    present = finite.all(axis=0)
    partly = finite.any(axis=0) & ~present
    # per-voxel moments over the span's steps (axis 0), of the voxels present at every step
    m_i = blk[:, present].mean(axis=0)
    s_i = blk[:, present].std(axis=0)
    if metric == "cov":
        spatial = float(_ratio(s, abs(mean)))
        temporal = float(_ratio(s_i, np.abs(m_i)).mean()) if present.any() else 0.0
    elif metric == "range":
        if R is None:
            raise ValueError('metric "range" needs R (the whole data set\'s max - min)')
        R = float(R)
        if R == 0.0:
            spatial = 0.0
            temporal = 0.0
        else:
            spatial = s / R
            temporal = float(s_i.mean()) / R if present.any() else 0.0
    else:
        raise ValueError(f"unknown metric {metric!r}")
    if not finite.all():
        spatial = np.inf
    if partly.any():
        temporal = np.inf
    return {
        "mean": mean,
        "spatial_error": spatial,
        "temporal_error": temporal,
        "min": vmin,
        "max": vmax,
    }


# --------------------------------------------------------------------------- tables
def as_table(d, int_cols=(), float_cols=()):
    """A dict of numpy arrays (copies) with the named columns typed int64 / float64."""
    out = {}
    for k, v in d.items():
        arr = np.asarray(v)
        if k in int_cols:
            arr = arr.astype(np.int64)
        elif k in float_cols:
            arr = arr.astype(np.float64)
        out[k] = arr
    return out


def _nodes_table(nodes):
    t = as_table(nodes, int_cols=_NODE_INT_COLS)
    t["leaf"] = np.asarray(nodes["leaf"]).astype(bool)
    return t


def _stats_table(stats):
    return as_table(stats, int_cols=_STATS_INT_COLS, float_cols=_STATS_FLOAT_COLS)


def oracle_stats(data, nodes, stats_keys, metric):
    """Oracle values for the rows ``stats_keys`` = (node_array, a_array, b_array).

    ``nodes`` is a ``Tree.nodes()``-like table giving each node's box.  Returns a dict
    of float64 arrays ``mean, spatial_error, temporal_error, min, max`` aligned with
    the given rows.
    """
    nt = _nodes_table(nodes)
    box = {
        int(n): tuple(int(nt[c][i]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        for i, n in enumerate(nt["node"])
    }
    node_col, a_col, b_col = (np.asarray(k).astype(np.int64) for k in stats_keys)
    R = data_range(data) if metric == "range" else None
    out = {c: np.empty(len(node_col), dtype=np.float64) for c in _STATS_FLOAT_COLS}
    for i, (n, a, b) in enumerate(zip(node_col.tolist(), a_col.tolist(), b_col.tolist())):
        x0, x1, y0, y1, z0, z1 = box[n]
        st = node_span_stats(data, x0, x1, y0, y1, z0, z1, a, b, metric, R)
        for c in _STATS_FLOAT_COLS:
            out[c][i] = st[c]
    return out


# --------------------------------------------------------------------------- traversal
def children_of(nodes):
    """{node: [children in ascending id]} derived from the parent column."""
    nt = _nodes_table(nodes)
    ch = {int(n): [] for n in nt["node"]}
    for n, p in zip(nt["node"].tolist(), nt["parent"].tolist()):
        if p >= 0:
            if p not in ch:
                raise ValueError(f"node {n} has unknown parent {p}")
            ch[p].append(n)
    for v in ch.values():
        v.sort()
    return ch


class _Prepared:
    """Lookup structures for :func:`select`, built once per (stats, nodes) pair."""

    def __init__(self, stats, nodes):
        nt = _nodes_table(nodes)
        st = _stats_table(stats)
        self.children = children_of(nodes)
        self.leaf = {int(n): bool(l) for n, l in zip(nt["node"], nt["leaf"])}
        roots = [int(n) for n, p in zip(nt["node"], nt["parent"]) if p == -1]
        if roots != [0]:
            raise ValueError(f"expected the single root 0, got roots {roots}")
        self.root = 0
        for n, kids in self.children.items():
            if self.leaf[n] != (len(kids) == 0):
                raise ValueError(f"node {n}: leaf flag {self.leaf[n]} but {len(kids)} children")
        self.T = int(st["b"].max()) + 1
        self.err = {}
        for n, a, b, se, te in zip(
            st["node"].tolist(),
            st["a"].tolist(),
            st["b"].tolist(),
            st["spatial_error"].tolist(),
            st["temporal_error"].tolist(),
        ):
            self.err[(n, a, b)] = (se, te)

    def check(self, n, t, ts, tt):
        """The time-tree check of octree node n.

        Returns ``("MEAN", a, b)`` if the node passed (MEAN over the current span), or
        ``("FAIL", wa, wb)`` with the widest span that passed step 1.
        """
        a, b = 0, self.T - 1
        widest = None
        while True:
            # step 1: temporal check (a time leaf always passes)
            while a < b and self.err[(n, a, b)][1] >= tt:
                a, b = time_child(a, b, t)
            if widest is None:
                widest = (a, b)
            # step 2: spatial check
            if self.err[(n, a, b)][0] < ts:
                return ("MEAN", a, b)
            if a == b:
                return ("FAIL",) + widest
            a, b = time_child(a, b, t)

    def select(self, t, ts, tt):
        out = []
        stack = [self.root]
        while stack:
            n = stack.pop()
            res, a, b = self.check(n, t, ts, tt)
            if res == "MEAN":
                out.append((n, a, b, MEAN))
            elif self.leaf[n]:
                out.append((n, a, b, DATA))
            else:
                stack.extend(reversed(self.children[n]))  # ascending ids come out first
        return out


_CACHE = []  # [(stats_obj, nodes_obj, prepared)]; objects kept alive so `is` is safe


def _prepared(stats, nodes):
    for s, n, p in _CACHE:
        if s is stats and n is nodes:
            return p
    p = _Prepared(stats, nodes)
    _CACHE.append((stats, nodes, p))
    del _CACHE[:-16]
    return p


def select(stats, nodes, t, ts, tt):
    """DESIGN.md's traversal, from the ``Tree.stats()`` and ``Tree.nodes()`` tables.

    Returns a list of ``(node, a, b, kind)`` tuples in depth-first order, children in
    ascending node id, kind 0 = MEAN and 1 = DATA.  Comparisons are strict
    (``error < tol``).  (Lookup structures are cached per table object, so do not
    mutate a table between calls.)
    """
    p = _prepared(stats, nodes)
    t = int(t)
    if not 0 <= t < p.T:
        raise ValueError(f"step {t} out of range [0, {p.T - 1}]")
    return p.select(t, float(ts), float(tt))


def dfs_leaves(nodes):
    """Octree leaves in depth-first order with children in ascending id."""
    ch = children_of(nodes)
    out = []
    stack = [0]
    while stack:
        n = stack.pop()
        if ch[n]:
            stack.extend(reversed(ch[n]))
        else:
            out.append(n)
    return out


def as_items(sel):
    """A ``Tree.select`` result (dict of arrays node, a, b, kind) as a list of tuples."""
    cols = [np.asarray(sel[k]) for k in ("node", "a", "b", "kind")]
    lengths = {len(c) for c in cols}
    if len(lengths) != 1:
        raise AssertionError(f"select() columns of unequal lengths {sorted(lengths)}")
    cols = [c.astype(np.int64).tolist() for c in cols]
    return list(zip(*cols))


def isclose_err(actual, expected, rtol=1e-7, atol=1e-12):
    """Elementwise error comparison: inf must match inf exactly, finite values closely."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    inf_e = np.isinf(expected)
    inf_a = np.isinf(actual)
    ok = inf_e == inf_a
    ok &= np.where(inf_e, actual == expected, True)
    fin = ~inf_e & ~inf_a
    with np.errstate(invalid="ignore"):
        close = np.abs(actual - expected) <= atol + rtol * np.abs(expected)
    ok &= np.where(fin, close, True)
    ok &= ~np.isnan(actual) & ~np.isnan(expected)
    return ok

