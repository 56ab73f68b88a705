"""Building a TSP tree and reading its tables."""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

from . import _core
from ._checks import flag, integer, real, reals
from .errors import InputTypeError, ParameterError, ShapeError

__all__ = ["Tree", "build", "open"]


def _float32(array) -> np.ndarray:
    """float32, C order. Values beyond float32's range become infinite, which the build then
    refuses naming the step and voxel; numpy's own overflow warning would only repeat that."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(array, dtype=np.float32)


def progress_pace() -> dict:
    """How often a progress bar redraws: as tqdm does on a terminal, every 30 s into a log or a
    pipe (a batch job's log then gets a line now and then, not thousands)."""
    return {} if sys.stderr.isatty() else {"mininterval": 30.0, "maxinterval": 60.0}


@contextlib.contextmanager
def _progress_bar(enabled: bool, description: str, unit: str):
    """A tqdm bar fed by (done, total) calls, from Python or from the core; yields None when
    disabled."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    bar = tqdm(total=0, desc=description, unit=unit, leave=False, **progress_pace())

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
            bar.refresh()
        bar.update(done - bar.n)  # redrawn at the bar's pace (progress_pace)

    try:
        yield update
    finally:
        bar.close()


class Tree:
    """A built TSP tree: an octree over the grid whose every node holds a binary time tree of
    statistics (mean, spatial error, temporal error, min, max per node and time span).

    Made by :func:`build`; rendered with :class:`tspvol.Renderer`.
    """

    def __init__(self, core: _core.CoreTree, path: str | None = None, metadata: dict | None = None, location=None):
        self._core = core
        self._path = path
        self._metadata = metadata or {}
        # Where the store is, as the core takes it: the path, or an object store (a URL).
        self._location = path if location is None else location

    @property
    def path(self) -> str | None:
        """The store the tree was opened from or written to: a path or a URL (None when in
        memory)."""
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
        step, each read through the tree's bricks when computed (from the store's chunks, or
        the bricks held in memory). The array of a store can be sent to other processes (a
        distributed cluster): each opens the store itself."""
        import dask.array as da

        layout = self._core.brick_layout()
        T, *grid = self.shape
        # The leaves tile the grid on a lattice: their low corners and the grid's end are the
        # block edges along each axis.
        edges = [np.unique(np.r_[layout[f"{a}0"], n]) for a, n in zip("zyx", grid)]
        blocks = {}
        for leaf in range(len(layout["x0"])):
            at = tuple(int(np.searchsorted(e, layout[f"{a}0"][leaf])) for a, e in zip("zyx", edges))
            first = [int(layout[f"o{a}"][leaf]) for a in "zyx"]
            size = [int(layout[f"{a}1"][leaf] - layout[f"{a}0"][leaf]) for a in "zyx"]
            blocks[at] = (leaf, tuple(slice(o, o + n) for o, n in zip(first, size)))
        chunks = ((1,) * T, *(tuple(np.diff(e).tolist()) for e in edges))
        read = _BrickBlocks(self._core, self._location, blocks)
        return da.map_blocks(read, chunks=chunks, dtype=np.float32, meta=np.empty((0, 0, 0, 0), np.float32))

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

    @property
    def summary_nbytes(self) -> int:
        """Bytes of the value summaries that colour errors come from (0 for a store of format
        version 1, which has none)."""
        return self._core.summary_nbytes

    def summaries(self) -> dict[str, Any]:
        """The value summaries of every (leaf, span) (docs/design.md, "Colour error"):
        ``bins`` and ``levels`` of the value lattice; ``leaf_node`` (the node of each leaf);
        ``level`` and ``first`` ``(leaves, spans)``, where each (leaf, span)'s bins sit on the
        lattice; ``counts`` ``(leaves, spans, bins + 1)`` uint16 (``ceil(fraction * 65535)``
        of its values in each bin, then of its missing ones); ``deviation`` ``(leaves, inner
        spans, bins + 1, 2)`` uint16 (per bin of the voxels' temporal means: the fraction of
        the leaf's voxels and ``ceil(sqrt(rms / (max - min)) * 65535)`` of their RMS deviation;
        then the fraction of voxels missing at some steps only). Spans in preorder, as in
        :meth:`stats`. A store of format version 1 has none: an error says to rebuild it."""
        return dict(self._core.summaries())

    def colour_errors(self, transfer_function=None, step: float = 0.5) -> dict[str, np.ndarray]:
        """The colour errors of every (node, span) under ``transfer_function`` (None: the
        default one chosen for the data) for samples ``step`` voxel lengths apart, rows as in
        :meth:`stats`: ``spatial`` (drawing the node as its mean over the span) and
        ``temporal`` (reusing one step's image over the span), each ``(rows, 4)`` RMS
        premultiplied RGBA per unit length of the transfer function, and ``spatial_error`` and
        ``temporal_error``, their largest channel (what the traversal compares with the
        tolerances for ``error="colour"``)."""
        tf = _transfer_function(self, transfer_function)
        out = dict(self._core.colour_stats(tf, real(step, "step")))
        stats = self.stats()
        out = {"node": stats["node"], "a": stats["a"], "b": stats["b"], **out}
        out["spatial_error"] = out["spatial"].max(axis=1)
        out["temporal_error"] = out["temporal"].max(axis=1)
        return out

    def select(self, t: int, spatial_tol: float = 0.0, temporal_tol: float = 0.0, camera=None, *,
               error: str = "data", transfer_function=None, step: float = 0.5) -> dict[str, np.ndarray]:
        """The items the traversal picks at step ``t``: arrays ``node, a, b, kind`` (0 = MEAN,
        1 = DATA), depth first; children in ascending id, or front to back for ``camera``.

        ``error="data"`` compares the tolerances with the build's statistics (its metric);
        ``error="colour"`` with the colour errors under ``transfer_function`` (None: the
        default one) for samples ``step`` voxel lengths apart (see :meth:`colour_errors`)."""
        from .camera import Camera

        if camera is not None and not isinstance(camera, Camera):
            raise InputTypeError(f"camera must be a tspvol.Camera, got {type(camera).__name__}")
        colour = _error_kind(error) == "colour"
        if transfer_function is not None and not colour:
            raise ParameterError("transfer_function is used by error='colour' only")
        tf = _transfer_function(self, transfer_function) if colour else None
        return dict(
            self._core.select(
                _step(t), _tolerance(spatial_tol, "spatial_tol"), _tolerance(temporal_tol, "temporal_tol"),
                camera, tf, real(step, "step"),
            )
        )

    def summary(self) -> dict[str, Any]:
        """Facts about the tree, as shown by ``tspvol info``: its shape, grid, values and what the
        input said about them (name, units, times; None where it did not), and its size."""
        nodes = self.nodes()
        meta = self._metadata
        root = self.stats()
        whole = (root["node"] == 0) & (root["a"] == 0) & (root["b"] == self.steps - 1)
        root_error = float(root["spatial_error"][whole][0])
        root_mean = float(root["mean"][whole][0])
        return {
            "shape": self.shape,
            "brick": self.brick,
            "metric": self.metric,
            "spacing": self.spacing,
            "origin": self.origin,
            "value_range": self.value_range,
            "name": meta.get("name"),
            "long_name": meta.get("long_name"),
            "units": meta.get("units"),
            "times": None if self.times is None else (float(self.times[0]), float(self.times[-1])),
            "time_units": meta.get("time_units"),
            "calendar": meta.get("calendar"),
            "source": meta.get("source"),
            # DESIGN.md: the root's spatial error is +inf exactly when some voxel is missing.
            "missing_voxels": "all" if math.isnan(root_mean) else ("some" if math.isinf(root_error) else "none"),
            "build_seconds": meta.get("build_seconds"),
            "nodes": int(len(nodes["node"])),
            "leaves": int(nodes["leaf"].sum()),
            "spans_per_node": 2 * self.steps - 1,
            "tree_bytes": self.nbytes,
            "data_bytes": self.data_nbytes,
            "tree_percent_of_data": 100.0 * self.nbytes / self.data_nbytes,
            # The value summaries of the colour error, part of tree_bytes (0 in a version 1 store).
            "summary_bytes": self.summary_nbytes,
            "summary_percent_of_data": 100.0 * self.summary_nbytes / self.data_nbytes,
            "format_version": meta.get("format_version", _core.FORMAT_VERSION),
        }

    def __repr__(self) -> str:
        s = self.summary()
        return (
            f"<tspvol.Tree shape={s['shape']} brick={s['brick']} metric={s['metric']!r} "
            f"nodes={s['nodes']} leaves={s['leaves']} ({s['tree_percent_of_data']:.2f}% of data)>"
        )


class _BrickBlocks:
    """The blocks of ``Tree.to_dask``: block (t, z, y, x) is the own voxels of one leaf's brick
    at step t, read through the core. Pickled, it is the store's path and the block table; a
    process that unpickles it opens the store once."""

    def __init__(self, core, path, blocks):
        self._core, self._path, self._blocks = core, path, blocks

    def __call__(self, block_info=None):
        t, *at = block_info[None]["chunk-location"]
        leaf, own = self._blocks[tuple(at)]
        return self._core.read_brick(leaf, t)[own][np.newaxis]

    def __getstate__(self):
        if self._path is None:
            raise InputTypeError(
                "the dask array of a tree built in memory cannot leave its process; build the tree with a path"
            )
        return {"path": self._path, "blocks": self._blocks}

    def __setstate__(self, state):
        self._path, self._blocks = state["path"], state["blocks"]
        self._core = _opened(self._path)


@functools.lru_cache(maxsize=8)
def _opened(location):
    """The core tree of the store at ``location`` (a path or an object store), opened once per
    process."""
    return _core.CoreTree.open_at(location)[0]


#: The kinds of error a traversal can compare tolerances with (``error=``).
ERRORS = ("data", "colour")


def _error_kind(error: Any) -> str:
    """``"data"`` or ``"colour"`` (``"color"`` is taken too)."""
    if error == "color":
        return "colour"
    if not isinstance(error, str) or error not in ERRORS:
        raise ParameterError(f"error must be 'data' (the build's statistics) or 'colour', got {error!r}")
    return error


def _transfer_function(tree: "Tree", tf: Any):
    """``tf`` (None: the default) chosen for ``tree``."""
    from .transfer import TransferFunction

    if tf is None:
        tf = TransferFunction()
    if not isinstance(tf, TransferFunction):
        raise InputTypeError(f"transfer_function must be a tspvol.TransferFunction, got {type(tf).__name__}")
    return tf.resolve(tree)


def _step(t: Any) -> int:
    t = integer(t, "step t")
    if abs(t) > 2**62:
        from .errors import StepOutOfRangeError

        raise StepOutOfRangeError(f"step {t} is out of range")
    return t


def _tolerance(value: Any, what: str) -> float:
    return real(value, what)


def _is_reader(data: Any) -> bool:
    return hasattr(data, "read_step") and hasattr(data, "shape")


def _is_xarray(data: Any) -> bool:
    return type(data).__module__.startswith("xarray.") and type(data).__name__ in ("DataArray", "Dataset")


def build(
    data: Any,
    path: str | os.PathLike | None = None,
    *,
    brick: int | None = None,
    metric: str = "range",
    spacing: Any = None,
    origin: Any = None,
    progress: bool = True,
    storage_options: dict | None = None,
    client: Any = None,
) -> Tree:
    """Builds a TSP tree from a ``(T, nz, ny, nx)`` array of any integer or float dtype, or
    from a reader (``tspvol.readers.open_reader``) that yields one step at a time.

    Values are computed in float32, statistics in float64; NaN marks a missing voxel (land in
    an ocean model, a solid body in a flow), +-Inf is refused. ``brick`` is the largest leaf
    extent per axis (a power of two from 8 to 128; None: the largest of 32, 16 and 8 that gives
    at least 64 leaves), ``metric`` is ``"range"`` (errors as a fraction of the data range;
    the default) or ``"cov"`` (the paper's coefficient of variation). ``spacing`` and
    ``origin`` place voxel (i, j, k) at ``origin + (i, j, k) * spacing`` in world units (a
    reader's own spacing and origin, or an xarray object's coordinates, are used when not
    given).

    The input is read one step at a time (an array or memory map step by step, a reader
    through ``read_step``) and cut into the leaves' padded bricks. With ``path`` None the tree
    keeps those bricks in memory: they are its only copy of the voxels (about 1.3 times the
    float32 data at ``brick=32``), so the input may be dropped once the tree is built. With
    ``path``, the tree and its bricks are written to a store there (Zarr v3; see
    ``docs/store.md``); the store appears at ``path`` only once complete, and a failed build
    leaves nothing behind.

    ``path`` may be a URL of an object store (``s3://bucket/run.tsp``, read and written
    through fsspec with ``storage_options``, else the environment's settings): there the old
    store is removed first and the new one opens only once its last key is written.

    ``client`` (a ``dask.distributed.Client``, or a scheduler address) spreads the build over
    a cluster's workers (:mod:`tspvol.distributed`): they read the steps, write the chunks
    and compute each leaf's statistics; this process merges them into the same tree, chunk
    for chunk and statistic for statistic. ``path`` must then be a place every worker
    reaches (a shared file system or an object store).
    """
    if client is not None:
        from .distributed.build import build as distributed_build

        return distributed_build(data, path, client=client, brick=brick, metric=metric, spacing=spacing,
                                 origin=origin, progress=progress, storage_options=storage_options)
    brick = None if brick is None else integer(brick, "brick")
    if not isinstance(metric, str):
        raise InputTypeError(f"metric must be a string, got {metric!r}")
    progress = flag(progress, "progress")
    if _is_xarray(data):  # an xarray object: read (with its coordinates) like a file
        from .readers import open_reader

        data = open_reader(data)
    if _is_reader(data):
        spacing = spacing if spacing is not None else getattr(data, "spacing", None)
        origin = origin if origin is not None else getattr(data, "origin", None)
    spacing = (1.0, 1.0, 1.0) if spacing is None else reals(spacing, 3, "spacing")
    origin = (0.0, 0.0, 0.0) if origin is None else reals(origin, 3, "origin")
    reader, shape = _series_shape(data)
    if brick is None:
        brick = _core.default_brick((shape[3], shape[2], shape[1]))
    elif not 0 < brick <= 2**16:  # beyond what usize conversion takes; the core checks the rest
        raise ParameterError(f"brick: must be a power of two from 8 to 128, got {brick}")
    target = _location(path, storage_options)
    # Before any step is read or written: times that cannot be recorded fail the build here.
    attributes = _attributes(reader, data)
    # The core checks the target, writes a store atomically (docs/store.md) or keeps the
    # bricks in memory; this side reads the input one step at a time.
    writer = _core.CoreTreeWriter(target, shape, int(brick), metric, spacing, origin)
    try:
        with _progress_bar(progress, "cutting bricks" if target is None else "writing store", "step") as update:
            for t in range(shape[0]):
                writer.write_step(t, _float32(reader.read_step(t)))
                if update is not None:
                    update(t + 1, shape[0])
        with _progress_bar(progress, "building TSP tree" if target is None else "computing statistics", "brick") as update:
            core, meta = writer.finish(json.dumps(attributes), update)
    except BaseException:
        # Ctrl-C, a bad step, a full disk: nothing half-written stays behind.
        writer.abort()
        raise
    return Tree(core, path=_shown(target), metadata=json.loads(meta) if target is not None else attributes,
                location=target)


def _location(path, storage_options):
    """The core's place for a store at ``path``: a normalised path, an object store for a URL,
    or None (in memory)."""
    if path is None:
        if storage_options:
            raise InputTypeError("storage_options apply to a store at a URL (s3://...); no path was given")
        return None
    from .distributed.storage import ObjectStore, location

    if not isinstance(path, (str, os.PathLike, ObjectStore)):
        raise InputTypeError(f"path must be a string, an os.PathLike or None, got {type(path).__name__}")
    return location(path, storage_options)


def _shown(location) -> str | None:
    """The path or URL of a store's place."""
    return getattr(location, "url", location)


def _attributes(reader, data) -> dict:
    """What a store records about its input, beside the format's own fields."""
    attributes = {
        "dtype": str(np.dtype(getattr(reader, "dtype", np.float32))),
        "source": getattr(reader, "description", type(data).__name__),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "tspvol_version": _version(),
    }
    times = getattr(reader, "times", None)
    if times is not None:
        attributes.update(_time_attributes(np.asarray(times), attributes["source"]))
    for key in ("name", "long_name", "units", "time_units"):
        value = getattr(reader, key, None)
        if value is not None and key not in attributes:
            attributes[key] = str(value)
    return attributes


def _time_attributes(values: np.ndarray, source: str) -> dict:
    """``times`` as numbers. Dates become seconds since the first (``time_units`` says which),
    and are kept as ISO 8601 text in ``time_values``: numpy's datetime64, and cftime's dates,
    which xarray decodes CF times to where datetime64 cannot hold them (the noleap and 360_day
    calendars of climate models, years beyond 1678 to 2262); their differences are taken in
    their own calendar, which ``calendar`` names."""
    if values.size == 0:
        raise InputTypeError(f"{source}: the time coordinate has no values")
    if np.issubdtype(values.dtype, np.datetime64):
        dates = [str(v) for v in values]
        seconds = (values - values[0]) / np.timedelta64(1, "s")
        return {"time_values": dates, "time_units": f"seconds since {dates[0]}", "times": [float(s) for s in seconds]}
    try:
        if values.dtype == object and all(hasattr(v, "calendar") for v in values):  # cftime dates
            first = values[0]
            dates = [v.isoformat() for v in values]
            return {"time_values": dates, "time_units": f"seconds since {dates[0]}", "calendar": str(first.calendar),
                    "times": [(v - first).total_seconds() for v in values]}
        return {"times": [float(v) for v in values]}
    except (TypeError, ValueError, AttributeError):
        raise InputTypeError(f"{source}: times must be numbers or dates, got {values.ravel()[:3].tolist()!r}"
                             + (" ..." if values.size > 3 else "")) from None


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
            try:
                data = np.asarray(data)
            except Exception as exc:  # an object numpy cannot turn into an array
                raise InputTypeError(f"data must be array-like, got {type(data).__name__}: {exc}") from None
        if np.dtype(data.dtype).kind not in "iuf":
            raise InputTypeError(f"data must hold integers or floats, got dtype {data.dtype}; convert it first")
        data = _ArraySteps(data)
        shape = data.shape
    if len(shape) != 4:
        raise ShapeError(f"data must be 4-D (T, nz, ny, nx), got shape {shape}")
    if 0 in shape:
        raise ShapeError(f"data has an empty axis: shape {shape} (T, nz, ny, nx)")
    return data, shape  # type: ignore[return-value]


def _version() -> str:
    from . import __version__

    return __version__



def open(path: str | os.PathLike, *, storage_options: dict | None = None) -> Tree:  # noqa: A001 - the public name DESIGN.md fixes
    """Opens a tree stored by ``build(data, path)``: at a path, or at a URL of an object store
    (``s3://bucket/run.tsp``, with fsspec's ``storage_options``)."""
    from .distributed.storage import ObjectStore

    if not isinstance(path, (str, os.PathLike, ObjectStore)):
        raise InputTypeError(f"path must be a string or os.PathLike, got {type(path).__name__}")
    target = _location(path, storage_options)
    core, meta = _core.CoreTree.open_at(target)
    return Tree(core, path=_shown(target), metadata=json.loads(meta), location=target)
