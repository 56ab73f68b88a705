"""Building a TSP tree and reading its tables."""

from __future__ import annotations

import json
import numbers
import os
import shutil
import time
from typing import Any

import numpy as np

from . import _core
from .errors import InputTypeError, ParameterError, ShapeError, StoreError, StoreNotFoundError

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
    return _float32(array)


def _float32(array) -> np.ndarray:
    """float32, C order. Values beyond float32's range become infinite, which the build then
    refuses naming the step and voxel; numpy's own overflow warning would only repeat that."""
    with np.errstate(over="ignore", invalid="ignore"):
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

    def __init__(self, core: _core.CoreTree, path: str | None = None, metadata: dict | None = None, array: np.ndarray | None = None):
        self._core = core
        self._path = path
        self._metadata = metadata or {}
        self._array = array

    @property
    def path(self) -> str | None:
        """The store the tree was opened from or written to (None when in memory)."""
        return self._path

    @property
    def metadata(self) -> dict:
        """The store's metadata (format version, shape, source, ...); empty when in memory."""
        return dict(self._metadata)

    @property
    def times(self) -> np.ndarray | None:
        """Physical time of each step, when the source had it."""
        t = self._metadata.get("times")
        return None if t is None else np.asarray(t, dtype=np.float64)

    def read_step(self, t: int) -> np.ndarray:
        """The float32 voxels of step t as ``(nz, ny, nx)``, read through the tree's bricks."""
        return self._core.read_step(_step(t))

    def to_dask(self):
        """The series as a lazy ``(T, nz, ny, nx)`` float32 dask array, one block per brick and
        step (from the store's bricks, or the in-memory array)."""
        import dask.array as da

        if self._path is None:
            source = self._array if self._array is not None else np.stack([self.read_step(t) for t in range(self.steps)])
            return da.from_array(source, chunks=(1,) + (self.brick,) * 3)
        import zarr

        bricks = da.from_zarr(zarr.open_array(os.path.join(self._path, "bricks"), mode="r"))
        nodes = self.nodes()
        leaves = np.flatnonzero(nodes["leaf"])
        b = self.brick
        blocks: dict[tuple[int, int, int], Any] = {}
        for leaf, n in enumerate(leaves):
            x0, x1, y0, y1, z0, z1 = (int(nodes[k][n]) for k in ("x0", "x1", "y0", "y1", "z0", "z1"))
            blocks[(z0 // b, y0 // b, x0 // b)] = bricks[leaf, :, 1:1 + z1 - z0, 1:1 + y1 - y0, 1:1 + x1 - x0]
        kz, ky, kx = (max(k[i] for k in blocks) + 1 for i in range(3))
        return da.block([[[blocks[(z, y, x)] for x in range(kx)] for y in range(ky)] for z in range(kz)])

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
    def bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The grid's box in world units, ``((x0, y0, z0), (x1, y1, z1))``: from the first to
        the last voxel centre."""
        lo, hi = self._core.bounds
        return tuple(lo), tuple(hi)  # type: ignore[return-value]

    @property
    def diagonal(self) -> float:
        """Length of the grid box's diagonal in world units (at least one voxel step, so that a
        flat grid can still be framed)."""
        return self._core.diagonal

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
                camera,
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


def _is_reader(data: Any) -> bool:
    return hasattr(data, "read_step") and hasattr(data, "shape")


def build(
    data: Any,
    path: str | os.PathLike | None = None,
    *,
    brick: int = 32,
    metric: str = "range",
    spacing: Any = None,
    origin: Any = None,
    progress: bool = True,
) -> Tree:
    """Builds a TSP tree from a ``(T, nz, ny, nx)`` array of any integer or float dtype, or
    from a reader (``tspvol.readers.open_reader``) that yields one step at a time.

    Values are computed in float32, statistics in float64. ``brick`` is the largest leaf
    extent per axis (a power of two from 8 to 128), ``metric`` is ``"range"`` (errors as a
    fraction of the data range; the default) or ``"cov"`` (the paper's coefficient of
    variation). ``spacing`` and ``origin`` place voxel (i, j, k) at ``origin + (i, j, k) *
    spacing`` in world units (a reader's own spacing and origin are used when not given).

    With ``path``, the tree and its bricks are written to a store there (Zarr v3; see
    ``docs/store.md``), reading the input one step at a time; the store appears at ``path``
    only once complete, and a failed build leaves nothing behind.
    """
    if isinstance(brick, bool) or not isinstance(brick, numbers.Integral):
        raise InputTypeError(f"brick must be an integer, got {brick!r}")
    if not 8 <= brick <= 128:
        raise ParameterError(f"brick: must be a power of two from 8 to 128, got {brick}")
    if not isinstance(metric, str):
        raise InputTypeError(f"metric must be a string, got {metric!r}")
    if metric not in ("range", "cov"):
        raise ParameterError(f'metric: unknown metric {metric!r}; choose "range" or "cov"')
    if _is_reader(data):
        spacing = spacing if spacing is not None else getattr(data, "spacing", None)
        origin = origin if origin is not None else getattr(data, "origin", None)
    spacing = (1.0, 1.0, 1.0) if spacing is None else _vector3(spacing, "spacing")
    origin = (0.0, 0.0, 0.0) if origin is None else _vector3(origin, "origin")
    if path is not None:
        return _build_store(data, os.path.normpath(os.fspath(path)), brick, metric, spacing, origin, progress)
    if _is_reader(data):
        data = np.stack([np.asarray(data.read_step(t)) for t in range(data.shape[0])])
    series = _as_series(data)
    bar, update = _progress_bar(progress, "building TSP tree")
    try:
        core = _core.CoreTree.build(series, int(brick), metric, spacing, origin, update)
    finally:
        if bar is not None:
            bar.close()
    return Tree(core, array=series)


class _ArraySteps:
    """An array seen as a reader: one step at a time, so a memory map is read step by step."""

    def __init__(self, array: np.ndarray):
        self.array = array
        self.shape = tuple(array.shape)
        self.dtype = array.dtype
        self.description = f"array of shape {self.shape} and dtype {array.dtype}"
        self.times = None

    def read_step(self, t: int) -> np.ndarray:
        return self.array[t]


def _series_shape(data: Any) -> tuple[Any, tuple[int, int, int, int]]:
    if _is_reader(data):
        shape = tuple(int(n) for n in data.shape)
    else:
        if isinstance(data, (str, bytes)):
            raise InputTypeError("data must be a (T, nz, ny, nx) array or a reader; to read files use tspvol.readers.open_reader")
        if not hasattr(data, "shape") or not hasattr(data, "dtype"):
            data = np.asarray(data)
        if np.dtype(data.dtype).kind not in "iuf":
            raise InputTypeError(f"data must hold integers or floats, got dtype {data.dtype}; convert it first")
        data = _ArraySteps(data)
        shape = data.shape
    if len(shape) != 4:
        raise ShapeError(f"data must be 4-D (T, nz, ny, nx), got shape {shape}")
    if 0 in shape:
        raise ShapeError(f"data has an empty axis: shape {shape} (T, nz, ny, nx)")
    return data, shape  # type: ignore[return-value]


def _is_store(path: str) -> bool:
    try:
        with builtins_open(os.path.join(path, "zarr.json")) as f:
            return "tspvol" in json.load(f).get("attributes", {})
    except (OSError, ValueError):
        return False


def _build_store(data, path, brick, metric, spacing, origin, progress) -> Tree:
    reader, shape = _series_shape(data)
    if os.path.exists(path) and not _is_store(path) and (not os.path.isdir(path) or os.listdir(path)):
        raise ParameterError(f"{path!r} exists and is not a tspvol store; not overwriting it")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise StoreNotFoundError(f"cannot write {path!r}: the folder {parent!r} does not exist")
    # Builds killed earlier (kill -9) leave their partial folders; they are never valid stores.
    # A partial folder of a build that is still running is left alone.
    base = os.path.basename(os.path.abspath(path))
    for name in os.listdir(parent):
        if name.startswith(base + ".partial-") and not _process_alive(name.rsplit("-", 1)[-1]):
            shutil.rmtree(os.path.join(parent, name), ignore_errors=True)
    partial = os.path.join(parent, f"{base}.partial-{os.getpid()}")
    bar, update = _progress_bar(progress, "writing store")
    if bar is not None:
        bar.unit = "step"
    try:
        writer = _core.CoreStoreWriter(partial, shape, int(brick), metric, spacing, origin)
        for t in range(shape[0]):
            step = _float32(reader.read_step(t))
            writer.write_step(t, step)
            if update is not None:
                update(t + 1, shape[0])
        if bar is not None:
            bar.close()
        bar, update = _progress_bar(progress, "computing statistics")
        attributes = {
            "dtype": str(np.dtype(getattr(reader, "dtype", np.float32))),
            "source": getattr(reader, "description", type(data).__name__),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "tspvol_version": _version(),
        }
        times = getattr(reader, "times", None)
        if times is not None:
            attributes["times"] = [float(v) for v in np.asarray(times)]
        writer.finish(json.dumps(attributes), update)
        # Opened (and so checked) before it replaces anything at the target path.
        _core.CoreTree.open(partial)
        _replace(partial, path)
    except BaseException:
        # Ctrl-C, a bad step, a full disk: nothing half-written stays behind.
        shutil.rmtree(partial, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return open(path)


def _process_alive(pid: str) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return int(pid) != 0


def _replace(partial: str, path: str) -> None:
    """Moves the finished store into place; an old store there is removed only afterwards."""
    old = None
    if os.path.exists(path):
        old = f"{path}.old-{os.getpid()}"
        os.rename(path, old)
    os.rename(partial, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _version() -> str:
    from . import __version__

    return __version__


builtins_open = open


def open(path: str | os.PathLike) -> Tree:  # noqa: A001 - the public name DESIGN.md fixes
    """Opens a tree stored on disk by ``build(data, path)``."""
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"path must be a string or os.PathLike, got {type(path).__name__}")
    path = os.path.normpath(os.fspath(path))
    core, meta = _core.CoreTree.open(path)
    return Tree(core, path=path, metadata=json.loads(meta))
