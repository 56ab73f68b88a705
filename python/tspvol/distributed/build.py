"""A build spread over a cluster's workers, giving the same store as a local build.

The work comes in two waves, as the TSP tree's statistics need all steps of a leaf at once:

1. steps across workers: each task reads a contiguous range of steps of the input (a reader's
   ``read_step``, a dask array's blocks computed on the cluster, or an array's steps sent from
   here), cuts them into bricks and writes their chunks straight into the store's place, and
   returns the content hash of every brick and the range of its values;
2. leaves across workers: each task reads its leaves' chunks back (checked against those
   hashes) and computes their statistics over every time span, with the same per-leaf code as
   a local build (``tsp::build::leaf_statistics``);

then this process merges the leaves upward (Chan's formulas, the local build's merge) and writes
the tables and, last, the metadata. The statistics are the local build's to the bit, and so are
the chunks. The store appears only when complete: a folder build writes into
``<path>.partial-<pid>`` beside the target and renames it, an object store build writes the
group's ``zarr.json`` last; a failed or interrupted build removes what it wrote.
"""

from __future__ import annotations

import json
import threading
import time
from contextlib import contextmanager
from typing import Any

import numpy as np

from .. import _core
from .. import tree as _tree
from .._checks import flag, integer, reals
from ..errors import InputTypeError, ParameterError, ShapeError
from .cluster import client_for, split, workers

__all__ = ["build"]

#: Tasks per worker in each wave (a few, so that a slow or lost worker's share is small).
TASKS_PER_WORKER = 4


def build(
    data: Any,
    path,
    *,
    client,
    brick: int | None = None,
    metric: str = "range",
    spacing: Any = None,
    origin: Any = None,
    progress: bool = True,
    storage_options: dict | None = None,
):
    """``tspvol.build(data, path, client=client, ...)``: see :func:`tspvol.build`."""
    brick = None if brick is None else integer(brick, "brick")
    if not isinstance(metric, str):
        raise InputTypeError(f"metric must be a string, got {metric!r}")
    progress = flag(progress, "progress")
    if path is None:
        raise ParameterError(
            "path: a build on a cluster writes a store that every worker reaches; give a path on a shared "
            "file system or an object store URL (s3://bucket/run.tsp)"
        )
    client = client_for(client)
    if _tree._is_xarray(data):
        from ..readers import open_reader

        data = open_reader(data)
    if _tree._is_reader(data):
        spacing = spacing if spacing is not None else getattr(data, "spacing", None)
        origin = origin if origin is not None else getattr(data, "origin", None)
    spacing = (1.0, 1.0, 1.0) if spacing is None else reals(spacing, 3, "spacing")
    origin = (0.0, 0.0, 0.0) if origin is None else reals(origin, 3, "origin")
    reader, shape = _tree._series_shape(data)
    if brick is None:
        brick = _core.default_brick((shape[3], shape[2], shape[1]))
    elif not 0 < brick <= 2**16:
        raise ParameterError(f"brick: must be a power of two from 8 to 128, got {brick}")
    target = _tree._location(path, storage_options)
    # Before any step is read or written: times that cannot be recorded fail the build here.
    attributes = _tree._attributes(reader, data)
    series = (tuple(int(n) for n in shape), int(brick), metric, tuple(spacing), tuple(origin))
    parts = _core.CorePartsBuild(target, *series)
    futures: list = []
    partial = None
    try:
        partial = parts.partial()
        count = len(workers(client))
        steps = split(shape[0], count * TASKS_PER_WORKER)
        with _tree._progress_bar(progress, "writing store", "step") as update:
            futures = [client.submit(_write_steps, partial, series, _steps_of(client, reader, data, r), r.start, r.stop,
                                     pure=False) for r in steps]
            written = _gather(client, futures, update, shape[0], lambda result: len(result[1]))
        leaves = parts.leaves
        hashes = np.zeros((leaves, shape[0]), dtype=np.uint64)
        ranges = []
        for start, step_hashes, value_range in written:
            hashes[:, start:start + len(step_hashes)] = np.asarray(step_hashes, dtype=np.uint64).T
            ranges.append(value_range)
        lo = min(r[0] for r in ranges)
        hi = max(r[1] for r in ranges)
        groups = split(leaves, count * TASKS_PER_WORKER)
        with _tree._progress_bar(progress, "computing statistics", "brick") as update:
            futures = [client.submit(_leaf_statistics, partial, series, list(g), hashes[g.start:g.stop].ravel(),
                                     (lo, hi), pure=False) for g in groups]
            stats = _gather(client, futures, update, leaves, lambda result: len(result[1]))
        per_leaf = [values for _, group in sorted(stats, key=lambda s: s[0]) for values in group]
        attributes["built_by_workers"] = count
        core, meta = parts.finish(ranges, hashes.ravel(), per_leaf, json.dumps(attributes))
    except BaseException:
        _cancel(client, futures, partial)
        parts.abort()
        raise
    return _tree.Tree(core, path=_tree._shown(target), metadata=json.loads(meta), location=target)


def _gather(client, futures, update, total: int, size) -> list:
    """The futures' results as they complete, feeding the progress bar; the first failure
    raises (after the others are cancelled by the caller)."""
    from distributed import as_completed

    results, done = [], 0
    for future in as_completed(futures, loop=client.loop):
        result = future.result()
        results.append(result)
        done += size(result)
        if update is not None:
            update(done, total)
    return results


def _cancel(client, futures, partial) -> None:
    """Cancels the tasks and waits (up to ``CANCEL_WAIT_S``) until no worker runs one that
    writes at ``partial``: a cancelled task that has started runs to its end, and one writing
    after the build's place is removed would make it again."""
    if not futures:
        return
    try:
        client.cancel(futures)
        deadline = time.monotonic() + CANCEL_WAIT_S
        while time.monotonic() < deadline and any(client.run(_writing_at, _key(partial)).values()):
            time.sleep(0.02)
    except Exception:  # noqa: BLE001 - best effort while failing already
        pass


#: How long a failed build waits for its running tasks before it removes what they wrote.
CANCEL_WAIT_S = 30.0

#: Per place a build writes (``_key``), the tasks of this process writing there.
_WRITING: dict[str, int] = {}
_WRITING_LOCK = threading.Lock()


def _key(partial) -> str:
    return repr(partial)


@contextmanager
def _writes_at(partial):
    """Counts a task of this process as writing at ``partial`` while it runs."""
    key = _key(partial)
    with _WRITING_LOCK:
        _WRITING[key] = _WRITING.get(key, 0) + 1
    try:
        yield
    finally:
        with _WRITING_LOCK:
            _WRITING[key] -= 1
            if _WRITING[key] == 0:
                del _WRITING[key]


def _writing_at(key: str) -> int:
    """On a worker (``client.run``): the tasks of its process writing at ``key``."""
    with _WRITING_LOCK:
        return _WRITING.get(key, 0)


class _Steps:
    """Steps ``start..stop`` of the input as a worker reads them: a reader's (pickled to the
    worker, which reads its own steps), or an array block already on the cluster."""

    def __init__(self, reader=None, block=None):
        self.reader, self.block = reader, block

    def read(self, t: int, start: int) -> np.ndarray:
        if self.block is not None:
            return self.block[t - start]
        return self.reader.read_step(t)


def _steps_of(client, reader, data, r: range):
    """What the task of steps ``r`` reads: a dask array's slice (a dependency the cluster
    computes), an in-memory array's slice (sent once, scattered), or the reader itself."""
    if _is_dask(data):
        return data[r.start:r.stop]
    if isinstance(reader, _tree._ArraySteps):
        return client.scatter(np.asarray(reader.array[r.start:r.stop]), hash=False)
    return _Steps(reader=reader)


def _is_dask(data) -> bool:
    return type(data).__module__.startswith("dask.") and hasattr(data, "dask")


def _write_steps(partial, series, steps, start: int, stop: int):
    """On a worker: writes the chunks of steps ``start..stop``; returns (start, the content
    hashes of each step's bricks, the steps' value range)."""
    source = steps if isinstance(steps, _Steps) else _Steps(block=steps)
    with _writes_at(partial):
        writer = _core.CoreStepWriter(partial, *series)
        hashes = []
        for t in range(start, stop):
            values = _tree._float32(source.read(t, start))
            if not values.flags.aligned:  # a buffer as it came off the network
                values = values.copy()
            if values.shape != tuple(series[0][1:]):
                raise ShapeError(f"step {t} has shape {values.shape}, the series has (nz, ny, nx) = "
                                 f"{tuple(series[0][1:])}")
            hashes.append(writer.write_step(t, values))
        return start, hashes, writer.value_range


def _leaf_statistics(partial, series, leaves: list[int], hashes: np.ndarray, value_range):
    """On a worker: the statistics of ``leaves`` from their chunks (float64 arrays, exact)."""
    return leaves[0], _core.leaf_statistics(partial, *series, leaves, hashes, value_range)
