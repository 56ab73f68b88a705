"""The distribution of a series' values: a histogram for the viewer's opacity editor, and the
quantiles that the default transfer function is chosen from.

Both count the same voxels, missing ones (NaN) left out: a small series whole, a large one at
a few evenly spaced steps, on a regular lattice of its voxels, so that the first frame of a
large store is not held up by reading it all. The quantiles are exact over those voxels rather
than read from the histogram's bins, which lose them in a heavy-tailed field (one 1e30 voxel
puts every other value into the first of 4096 bins over the range).
"""

from __future__ import annotations

import math
from typing import Any, Iterator, Sequence

import numpy as np

from .errors import TspvolError

__all__ = ["value_histogram", "value_quantiles", "DEFAULT_BINS"]

#: Bins of the histogram counted by default (the viewer shows fewer).
DEFAULT_BINS = 4096
#: Voxels counted at most; more are sampled on a regular lattice.
SAMPLE_VOXELS = 4_000_000
#: Voxels read at most: a series up to this size is read whole, a larger one at as many
#: evenly spaced steps (at most MAX_STEPS) as this allows, at least one.
READ_VOXELS = 64_000_000
MAX_STEPS = 8


def _steps_to_read(tree) -> list[int]:
    T = tree.steps
    step_voxels = int(np.prod(tree.shape[1:]))
    if T * step_voxels <= READ_VOXELS:
        return list(range(T))
    n = min(T, MAX_STEPS, max(1, READ_VOXELS // step_voxels))
    return sorted(set(np.linspace(0, T - 1, n).round().astype(int).tolist()))


def _lattice(tree) -> tuple[list[int], int]:
    """The steps read and the stride, per axis, of the lattice of their voxels counted."""
    chosen = _steps_to_read(tree)
    step_voxels = int(np.prod(tree.shape[1:]))
    stride = max(1, math.ceil((len(chosen) * step_voxels / SAMPLE_VOXELS) ** (1.0 / 3.0)))
    return chosen, stride


def _counted(read, chosen: list[int], stride: int) -> Iterator[np.ndarray]:
    """The lattice's voxels of each chosen step, NaN included."""
    for t in chosen:
        yield np.asarray(read(t))[::stride, ::stride, ::stride]


def _source(tree, chosen: list[int], stride: int) -> str:
    which = "every step" if len(chosen) == tree.steps else f"{len(chosen)} of {tree.steps} steps"
    return f"data, {which}" + ("" if stride == 1 else f", every {stride}th voxel per axis")


def _edges(tree, bins: int) -> np.ndarray:
    lo, hi = (float(v) for v in tree.value_range)
    if not math.isfinite(lo) or not math.isfinite(hi):  # every voxel missing
        lo, hi = 0.0, 1.0
    if not hi > lo:
        hi = lo + 1.0
    return np.linspace(lo, hi, bins + 1)


def value_histogram(tree, data=None, bins: int = DEFAULT_BINS) -> dict[str, Any]:
    """Counts of the finite values over the data range: ``edges`` (``bins + 1``), ``counts``
    and ``source`` (what was counted). From ``data`` (the series the tree was built from) when
    given, else from the steps read through the tree's bricks; without readable voxels, from the
    leaf bricks' per-step statistics (each brick's voxels spread evenly over its [min, max])."""
    edges = _edges(tree, bins)
    chosen, stride = _lattice(tree)
    read = (lambda t: data[t]) if data is not None else tree.read_step
    try:
        # np.histogram leaves out values outside the edges, NaN among them.
        counts = sum(np.histogram(values, bins=edges)[0] for values in _counted(read, chosen, stride))
    except (TspvolError, OSError):  # a store whose bricks cannot be read: use the statistics
        return {"edges": edges.tolist(), "counts": [int(c) for c in _from_stats(tree, edges)],
                "source": "brick statistics"}
    return {"edges": edges.tolist(), "counts": [int(c) for c in counts], "source": _source(tree, chosen, stride)}


def value_quantiles(tree, qs: Sequence[float]) -> dict[str, Any]:
    """The quantiles ``qs`` of the finite values (``"values"``) and of the values above 0
    (``"positive"``, for a log scale), each None where there are none, and ``source``. Exact
    over the voxels the histogram counts, read through the tree's bricks (numpy's linear
    interpolation between order statistics); when the bricks cannot be read, interpolated
    within the bins of the histogram of the leaf bricks' statistics."""
    chosen, stride = _lattice(tree)
    try:
        values = np.concatenate([v[~np.isnan(v)] for v in _counted(tree.read_step, chosen, stride)])
    except (TspvolError, OSError):  # a store whose bricks cannot be read: use the statistics
        edges = _edges(tree, DEFAULT_BINS)
        counts = _from_stats(tree, edges)
        return {"values": _binned_quantiles(edges, counts, qs),
                "positive": _binned_quantiles(edges, np.where(edges[:-1] > 0, counts, 0), qs),
                "source": "brick statistics"}

    def exact(v: np.ndarray) -> list[float] | None:
        return [float(q) for q in np.quantile(v, qs)] if v.size else None

    return {"values": exact(values), "positive": exact(values[values > 0]), "source": _source(tree, chosen, stride)}


def _from_stats(tree, edges: np.ndarray) -> np.ndarray:
    nodes, stats = tree.nodes(), tree.stats()
    bins = len(edges) - 1
    leaf = nodes["leaf"][stats["node"]] & (stats["a"] == stats["b"]) & np.isfinite(stats["mean"])
    ids = stats["node"][leaf]
    size = ((nodes["x1"] - nodes["x0"]) * (nodes["y1"] - nodes["y0"]) * (nodes["z1"] - nodes["z0"]))[ids]
    vmin, vmax = stats["min"][leaf], stats["max"][leaf]
    width = np.maximum(vmax - vmin, 1e-300)
    overlap = np.clip(np.minimum(vmax[:, None], edges[None, 1:]) - np.maximum(vmin[:, None], edges[None, :-1]), 0, None)
    constant = np.clip(np.searchsorted(edges, vmin, side="right") - 1, 0, bins - 1)[:, None] == np.arange(bins)[None, :]
    share = np.where((vmax - vmin)[:, None] > 0, overlap / width[:, None], constant)
    return np.rint((share * size[:, None]).sum(axis=0)).astype(np.int64)


def _binned_quantiles(edges: np.ndarray, counts: np.ndarray, qs: Sequence[float]) -> list[float] | None:
    """Values below which the fractions ``qs`` of the counts lie, interpolated linearly
    within a bin; None when nothing was counted."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    if total <= 0:
        return None
    cumulative = np.concatenate([[0.0], np.cumsum(counts)]) / total
    return [float(np.interp(q, cumulative, edges)) for q in qs]
