"""Building a TSP tree and reading its tables."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from . import _core
from .errors import InputTypeError, ShapeError, StoreError

__all__ = ["Tree", "build", "open"]


def _as_series(data: Any) -> np.ndarray:
    """The input as a C-contiguous float32 ``(T, nz, ny, nx)`` array, or a typed error."""
    if isinstance(data, (str, bytes)):
        raise InputTypeError("data must be a (T, nz, ny, nx) array; to read files use a reader")
    try:
        array = np.asarray(data)
    except Exception as exc:  # an object numpy cannot turn into an array
        raise InputTypeError(f"data must be array-like, got {type(data).__name__}: {exc}") from None
    if array.dtype.kind not in "iuf":
        raise InputTypeError(
            f"data must hold integers or floats, got dtype {array.dtype}; convert it first"
        )
    if array.ndim != 4:
        raise ShapeError(f"data must be 4-D (T, nz, ny, nx), got {array.ndim}-D with shape {array.shape}")
    if 0 in array.shape:
        raise ShapeError(f"data has an empty axis: shape {array.shape} (T, nz, ny, nx)")
    return np.ascontiguousarray(array, dtype=np.float32)


def _vector3(value: Any, what: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except TypeError:
        raise InputTypeError(f"{what} must be three numbers (x, y, z), got {value!r}") from None
    if len(v) != 3:
        raise InputTypeError(f"{what} must be three numbers (x, y, z), got {len(v)}")
    return v  # type: ignore[return-value]


def _progress_bar(enabled: bool, description: str):
    """A tqdm bar fed by the core's (done, total) callback; None when disabled."""
    if not enabled:
        return None, None
    from tqdm.auto import tqdm

    bar = tqdm(total=0, desc=description, unit="brick", leave=False)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()

    return bar, update


class Tree:
    """A built TSP tree: an octree over the grid whose every node holds a binary time tree of
    statistics (mean, spatial error, temporal error, min, max per node and time span).

    Made by :func:`build`; rendered with :class:`tspvol.Renderer`.
    """

    def __init__(self, core: _core.CoreTree):
        self._core = core

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(T, nz, ny, nx)``."""
        return tuple(self._core.shape)

    @property
    def steps(self) -> int:
        return self.shape[0]

    @property
    def brick(self) -> int:
        """Largest leaf extent per axis, in voxels."""
        return self._core.brick

    @property
    def metric(self) -> str:
        """``"range"`` or ``"cov"``."""
        return self._core.metric

    @property
    def spacing(self) -> tuple[float, float, float]:
        """World size of a voxel step along x, y, z."""
        return tuple(self._core.spacing)

    @property
    def origin(self) -> tuple[float, float, float]:
        return tuple(self._core.origin)

    @property
    def value_range(self) -> tuple[float, float]:
        """Minimum and maximum over the whole series."""
        return tuple(self._core.value_range)

    @property
    def nbytes(self) -> int:
        """Bytes of the tree's own tables (skeleton and statistics), not of the voxels."""
        return self._core.nbytes

    @property
    def data_nbytes(self) -> int:
        """Bytes of the series as float32."""
        return int(np.prod(self.shape)) * 4

    def nodes(self) -> dict[str, np.ndarray]:
        """One row per octree node: ``node, parent (-1 for the root), leaf, x0, x1, y0, y1, z0,
        z1`` (voxel bounds, end exclusive)."""
        return dict(self._core.nodes())

    def stats(self) -> dict[str, np.ndarray]:
        """One row per (node, span): ``node, a, b, mean, spatial_error, temporal_error, min,
        max`` (span ``[a, b]`` inclusive)."""
        return dict(self._core.stats())

    def select(self, t: int, spatial_tol: float = 0.0, temporal_tol: float = 0.0, camera=None) -> dict[str, np.ndarray]:
        """The items the traversal picks at step ``t``: arrays ``node, a, b, kind`` (0 = MEAN,
        1 = DATA), depth first; children in ascending id, or front to back for ``camera``."""
        from .camera import Camera

        if camera is not None and not isinstance(camera, Camera):
            raise InputTypeError(f"camera must be a tspvol.Camera, got {type(camera).__name__}")
        return dict(
            self._core.select(
                _step(t), _tolerance(spatial_tol, "spatial_tol"), _tolerance(temporal_tol, "temporal_tol"),
                None if camera is None else camera._core_args(),
            )
        )

    def summary(self) -> dict[str, Any]:
        """Facts about the tree, as shown by ``tspvol info``."""
        nodes = self.nodes()
        return {
            "shape": self.shape,
            "brick": self.brick,
            "metric": self.metric,
            "spacing": self.spacing,
            "value_range": self.value_range,
            "nodes": int(len(nodes["node"])),
            "leaves": int(nodes["leaf"].sum()),
            "spans_per_node": 2 * self.steps - 1,
            "tree_bytes": self.nbytes,
            "data_bytes": self.data_nbytes,
            "tree_percent_of_data": 100.0 * self.nbytes / self.data_nbytes,
        }

    def __repr__(self) -> str:
        s = self.summary()
        return (
            f"<tspvol.Tree shape={s['shape']} brick={s['brick']} metric={s['metric']!r} "
            f"nodes={s['nodes']} leaves={s['leaves']} ({s['tree_percent_of_data']:.2f}% of data)>"
        )


def _step(t: Any) -> int:
    if isinstance(t, bool) or not isinstance(t, numbers.Integral):
        raise InputTypeError(f"step t must be an integer, got {t!r}")
    if abs(int(t)) > 2**62:
        from .errors import StepOutOfRangeError

        raise StepOutOfRangeError(f"step {t} is out of range")
    return int(t)


def _tolerance(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{what} must be a number, got {value!r}")
    return float(value)


def build(
    data: Any,
    path: str | None = None,
    *,
    brick: int = 32,
    metric: str = "range",
    spacing: Any = None,
    origin: Any = None,
    progress: bool = True,
) -> Tree:
    """Builds a TSP tree from a ``(T, nz, ny, nx)`` array of any integer or float dtype.

    Values are computed in float32, statistics in float64. ``brick`` is the largest leaf
    extent per axis (a power of two from 8 to 128), ``metric`` is ``"range"`` (errors as a
    fraction of the data range; the default) or ``"cov"`` (the paper's coefficient of
    variation). ``spacing`` and ``origin`` place voxel (i, j, k) at ``origin + (i, j, k) *
    spacing`` in world units.
    """
    if path is not None:
        raise StoreError("writing a tree to a store on disk is not available in this version; pass path=None")
    if isinstance(brick, bool) or not isinstance(brick, numbers.Integral):
        raise InputTypeError(f"brick must be an integer, got {brick!r}")
    if not 8 <= brick <= 128:
        from .errors import ParameterError

        raise ParameterError(f"brick: must be a power of two from 8 to 128, got {brick}")
    if not isinstance(metric, str):
        raise InputTypeError(f"metric must be a string, got {metric!r}")
    series = _as_series(data)
    spacing = (1.0, 1.0, 1.0) if spacing is None else _vector3(spacing, "spacing")
    origin = (0.0, 0.0, 0.0) if origin is None else _vector3(origin, "origin")
    bar, update = _progress_bar(progress, "building TSP tree")
    try:
        core = _core.CoreTree.build(series, int(brick), metric, spacing, origin, update)
    finally:
        if bar is not None:
            bar.close()
    return Tree(core)


def open(path: str) -> Tree:  # noqa: A001 - the public name DESIGN.md fixes
    """Opens a tree stored on disk."""
    import os

    from .errors import StoreNotFoundError

    if not os.path.exists(path):
        raise StoreNotFoundError(f"no tspvol store at {path!r}")
    raise StoreError(f"{path!r}: reading stores is not available in this version")
