"""Rendering on a cluster, in two ways that both keep the TSP tree's reuse where the images are.

**Sort-last frames** (:class:`ClusterRenderer`, behind ``Renderer(tree, settings, client=)``).
The octree is cut into subtrees (whole octants at the depth where there are a few per worker),
laid along a Morton curve and dealt out to the workers in contiguous runs balanced by brick
count (:func:`ownership`). Each worker keeps one long-lived renderer for the tree (a Dask
actor) with its own brick cache and partial-image cache, so an image reused over time is
reused where it was rendered. Per frame this process runs the traversal (cheap: statistics
only), so the items are exactly the local renderer's; it cuts the items, in visibility order,
into runs of consecutive items that belong to one subtree, or to an item above the cut (a
MEAN ancestor of several subtrees, owned by the owner of its first subtree), and each worker
renders and composites its runs front to back into one premultiplied partial image per run,
cropped to the run's footprint. This process composites the runs in visibility order, with
the core's own compositing, so the frame is the local one to rounding. A settings change is
sent to every worker once.

**Step ranges** (:func:`frames`, behind ``Renderer.iter_time`` with a client and ``tspvol
animate --scheduler``). The steps are cut into contiguous ranges, one run of tasks per worker,
each rendering whole frames with a renderer kept in the worker's state, so each worker keeps
its temporal reuse; a task of a worker that is lost is run again elsewhere (Dask reschedules
it), and the frames come back in order.
"""

from __future__ import annotations

import functools
import threading
import time
from typing import Any, Iterable, Iterator

import numpy as np

from .. import _core
from ..errors import ClusterError, InputTypeError
from .cluster import client_for, split, workers

__all__ = ["ClusterRenderer", "ownership", "frames", "morton", "forget_renderers"]

#: Subtrees per worker the cut aims at (more balance the brick counts better, fewer keep more
#: of a worker's items in one run).
SUBTREES_PER_WORKER = 4
#: Frames per task of an animation (a task's frames come back together).
FRAMES_PER_TASK = 8


# ----------------------------------------------------------------------------- ownership
def morton(x: np.ndarray, y: np.ndarray, z: np.ndarray, bits: int = 21) -> np.ndarray:
    """Morton (Z-order) codes of non-negative integer coordinates, interleaving ``bits`` bits
    of each: nearby boxes get nearby codes."""
    code = np.zeros(len(x), dtype=np.uint64)
    for b in range(bits):
        for axis, v in enumerate((x, y, z)):
            code |= ((np.asarray(v, dtype=np.uint64) >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + axis)
    return code


def ownership(nodes: dict[str, np.ndarray], owners: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The owner (0..owners-1) of every octree node, the subtree (a root's node id) each node
    belongs to (-1 above the cut), and the cut's depth.

    The cut is the shallowest depth with at least ``SUBTREES_PER_WORKER * owners`` subtrees
    (nodes at that depth, and leaves above it); the subtrees, in Morton order of their low
    corners, go to the owners in contiguous runs of about equal brick (leaf) counts. A node
    above the cut is owned by the owner of the first subtree under it in that order."""
    parent = nodes["parent"]
    n = len(parent)
    depth = np.zeros(n, dtype=np.int64)
    for i in range(1, n):  # a parent's id is below its children's
        depth[i] = depth[parent[i]] + 1
    leaf = nodes["leaf"].astype(bool)
    want = SUBTREES_PER_WORKER * owners
    cut = int(depth.max())
    for d in range(int(depth.max()) + 1):
        if np.count_nonzero((depth == d) | (leaf & (depth < d))) >= want:
            cut = d
            break
    is_root = (depth == cut) | (leaf & (depth < cut))
    roots = np.flatnonzero(is_root)
    subtree = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if is_root[i]:
            subtree[i] = i
        elif depth[i] > cut:
            subtree[i] = subtree[parent[i]]
    # Bricks under each root, counted upward from the leaves.
    bricks = np.zeros(n, dtype=np.int64)
    for i in range(n - 1, -1, -1):
        if leaf[i]:
            bricks[i] += 1
        if i > 0:
            bricks[parent[i]] += bricks[i]
    order = roots[np.argsort(morton(nodes["x0"][roots], nodes["y0"][roots], nodes["z0"][roots]), kind="stable")]
    weights = np.cumsum(bricks[order])
    total = weights[-1]
    # Root k goes to the owner whose share of the bricks its middle falls in.
    middle = weights - bricks[order] / 2.0
    root_owner = np.minimum((middle * owners / total).astype(np.int64), owners - 1)
    owner = np.full(n, -1, dtype=np.int64)
    rank = np.full(n, n, dtype=np.int64)  # Morton rank of the first subtree under a node
    for k, r in enumerate(order):
        owner[r] = root_owner[k]
        rank[r] = k
    for i in range(n):
        if subtree[i] >= 0 and not is_root[i]:
            owner[i] = owner[subtree[i]]
    for i in range(n - 1, 0, -1):  # above the cut: the first subtree (in Morton order) under it
        p = parent[i]
        if subtree[p] < 0 and rank[i] < rank[p]:
            rank[p] = rank[i]
            owner[p] = owner[i]
    return owner, subtree, cut


def runs(items: dict[str, np.ndarray], owner: np.ndarray, subtree: np.ndarray) -> list[tuple[int, slice]]:
    """Consecutive items (in visibility order) of one subtree, or one item above the cut each:
    ``(owner, slice of items)``."""
    node = items["node"]
    if len(node) == 0:
        return []
    key = np.where(subtree[node] >= 0, subtree[node], -1 - node)  # above the cut: its own run
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], len(node)]
    return [(int(owner[node[s]]), slice(int(s), int(e))) for s, e in zip(starts, ends)]


# ----------------------------------------------------------------------------- worker side
@functools.lru_cache(maxsize=8)
def _opened(location):
    from ..tree import Tree

    core, _ = _core.CoreTree.open_at(location)
    return Tree(core, path=getattr(location, "url", location), location=location)


class SubtreeRenderer:
    """A worker's long-lived renderer of its subtrees (a Dask actor): its brick cache and
    partial-image cache stay on the worker from frame to frame."""

    def __init__(self, location, settings, memory_budget: int, threads: int | None):
        self.tree = _opened(location)
        self.core = _core.CoreRenderer(self.tree._core, settings, int(memory_budget), threads, False)
        self.settings_changes = 0

    def set_settings(self, settings) -> None:
        self.core.set_settings(settings)
        self.settings_changes += 1

    def render(self, groups: list[tuple[int, dict[str, np.ndarray]]]):
        """Each group's items rendered (or found in the cache) and composited front to back
        into one partial image: ``[(group, x0, y0, pixels)]``, the summed statistics, the
        milliseconds spent and the bytes of the images."""
        started = time.perf_counter()
        out, stats = [], {}
        for g, items in groups:
            x0, y0, pixels, s = self.core.render_items(items["node"], items["a"], items["b"], items["kind"])
            out.append((g, x0, y0, pixels))
            for k, v in s.items():
                stats[k] = stats.get(k, 0) + v
        ms = (time.perf_counter() - started) * 1e3
        return out, stats, ms, sum(p.nbytes for _, _, _, p in out)

    def cache_usage(self) -> tuple[int, int, int]:
        return self.core.cache_usage()

    def clear_cache(self) -> None:
        self.core.clear_cache()

    def changes(self) -> int:
        """Settings changes received (for tests: one per change, none per frame)."""
        return self.settings_changes


# ----------------------------------------------------------------------------- client side
def _location_of(tree):
    location = getattr(tree, "_location", None)
    if location is None:
        raise ClusterError(
            "a tree in memory cannot be rendered on a cluster: build it into a store that every worker reaches "
            "(a shared file system or an object store) and open that"
        )
    return location


class ClusterRenderer:
    """Sort-last rendering of ``tree`` on the workers of ``client`` (see the module's notes).
    ``memory_budget`` and ``threads`` are each worker's."""

    def __init__(self, tree, settings, client, memory_budget: int, threads: int | None):
        self.tree = tree
        self.location = _location_of(tree)
        self.client = client_for(client)
        self.memory_budget, self.threads = int(memory_budget), threads
        self.settings = settings
        self.nodes = tree.nodes()
        self._lock = threading.Lock()
        self._start()

    def _start(self) -> None:
        self.workers = workers(self.client)
        if not self.workers:
            raise ClusterError("the cluster has no workers")
        self.owner, self.subtree, self.cut = ownership(self.nodes, len(self.workers))
        futures = [
            # A worker lost: the scheduler makes its renderer again on another (cold caches).
            self.client.submit(SubtreeRenderer, self.location, self.settings, self.memory_budget, self.threads,
                               actor=True, workers=[w], allow_other_workers=True, pure=False)
            for w in self.workers
        ]
        self.actors = [f.result() for f in futures]

    def set_settings(self, settings) -> None:
        """Sends the settings to every worker once."""
        for f in [a.set_settings(settings) for a in self.actors]:
            f.result()
        self.settings = settings

    def render(self, t: int, spatial_tol: float, temporal_tol: float, composite):
        """``(image, stats)`` of step ``t``; ``composite`` composites the partial images in
        visibility order (the core's compositing, from the client's own renderer)."""
        with self._lock:
            try:
                return self._render(t, spatial_tol, temporal_tol, composite)
            except (OSError, TimeoutError, KeyError, RuntimeError) as exc:
                if isinstance(exc, RuntimeError) and "lost" not in str(exc):
                    raise
                # A worker was lost: deal its subtrees out again to the workers left, once.
                lost = exc
            import logging

            logging.getLogger("tspvol").warning("a worker was lost (%s); dealing its subtrees out again", lost)
            self._start()
            return self._render(t, spatial_tol, temporal_tol, composite)

    def _render(self, t: int, spatial_tol: float, temporal_tol: float, composite):
        started = time.perf_counter()
        items = self.tree.select(t, spatial_tol, temporal_tol, self.settings.camera)
        traverse_ms = (time.perf_counter() - started) * 1e3
        cut = runs(items, self.owner, self.subtree)
        per_owner: dict[int, list] = {}
        for g, (owner, s) in enumerate(cut):
            per_owner.setdefault(owner, []).append((g, {k: np.ascontiguousarray(v[s]) for k, v in items.items()}))
        calls = {o: self.actors[o].render(groups) for o, groups in per_owner.items()}
        render_start = time.perf_counter()
        partials: list = [None] * len(cut)
        stats: dict[str, Any] = {}
        per_worker = {}
        for o, call in calls.items():
            out, s, ms, nbytes = call.result()
            for g, x0, y0, pixels in out:
                partials[g] = (x0, y0, pixels)
            for k, v in s.items():
                stats[k] = stats.get(k, 0) + v
            per_worker[self.workers[o]] = {"ms": ms, "bytes_sent": nbytes, "runs": len(out)}
        wait_ms = (time.perf_counter() - render_start) * 1e3
        composite_start = time.perf_counter()
        image = composite([p for p in partials if p is not None])
        stats["composite_ms"] = (time.perf_counter() - composite_start) * 1e3
        stats["traverse_ms"] = traverse_ms
        stats["render_ms"] = wait_ms
        stats["workers"] = per_worker
        stats["bytes_sent"] = sum(w["bytes_sent"] for w in per_worker.values())
        stats["runs"] = len(cut)
        stats["ms"] = (time.perf_counter() - started) * 1e3
        return image, stats

    def cache_usage(self) -> tuple[int, int, int]:
        used = [f.result() for f in [a.cache_usage() for a in self.actors]]
        return tuple(int(sum(u[i] for u in used)) for i in range(3))  # type: ignore[return-value]

    def clear_cache(self) -> None:
        for f in [a.clear_cache() for a in self.actors]:
            f.result()

    def settings_received(self) -> list[int]:
        """How many settings changes each worker has received."""
        return [f.result() for f in [a.changes() for a in self.actors]]


# ----------------------------------------------------------------------------- step ranges
_RENDERERS: dict = {}
_RENDERERS_LOCK = threading.Lock()


def _worker_renderer(location, settings, memory_budget: int, threads: int | None):
    """The renderer this worker process keeps for ``location`` (made once, its settings
    changed when a task asks for others), with its lock."""
    key = (location, int(memory_budget), threads)
    with _RENDERERS_LOCK:
        held = _RENDERERS.get(key)
        if held is None:
            from ..render import Renderer

            held = (Renderer(_opened(location), settings, memory_budget=memory_budget, threads=threads,
                             prefetch=False), threading.Lock())
            _RENDERERS[key] = held
    return held


def forget_renderers() -> int:
    """Drops the renderers this worker keeps for animations (and so their caches); returns how
    many there were. Run on every worker with ``client.run(forget_renderers)``."""
    with _RENDERERS_LOCK:
        count = len(_RENDERERS)
        _RENDERERS.clear()
    return count


def _render_steps(location, settings, memory_budget, threads, steps, spatial_tol, temporal_tol, cameras=None):
    """On a worker: the frames of ``steps`` in order, as ``(t, image, stats)``, rendered with
    the worker's renderer (``cameras[i]``, when given, is frame i's camera)."""
    renderer, lock = _worker_renderer(location, settings, memory_budget, threads)
    out = []
    with lock:
        if renderer.settings != settings:
            renderer.settings = settings
        for i, t in enumerate(steps):
            if cameras is not None and renderer.camera != cameras[i]:
                renderer.camera = cameras[i]
            frame = renderer.render(int(t), spatial_tol, temporal_tol)
            out.append((int(t), frame.image, frame.stats))
    return out


def frames(tree, settings, client, steps: Iterable[int], spatial_tol: float, temporal_tol: float,
           memory_budget: int, threads: int | None, cameras=None) -> Iterator[tuple[int, np.ndarray, dict]]:
    """``(t, image, stats)`` of every step of ``steps``, in order, rendered on the workers of
    ``client``: the steps cut into one contiguous range per worker, each range sent as tasks of
    ``FRAMES_PER_TASK`` frames to its worker (another takes them if it is lost)."""
    location = _location_of(tree)
    client = client_for(client)
    steps = [int(t) for t in steps]
    if cameras is not None and len(cameras) != len(steps):
        raise InputTypeError("cameras: one camera per step is needed")
    names = workers(client)
    futures = []
    for w, r in zip(names, split(len(steps), len(names))):
        for part in split(len(r), max(1, -(-len(r) // FRAMES_PER_TASK))):
            chosen = [r[i] for i in part]
            futures.append(client.submit(
                _render_steps, location, settings, memory_budget, threads, [steps[i] for i in chosen],
                spatial_tol, temporal_tol, None if cameras is None else [cameras[i] for i in chosen],
                workers=[w], allow_other_workers=True, pure=False, retries=2))
    try:
        for future in futures:
            yield from future.result()
            future.release()
    finally:
        try:
            client.cancel(futures)
        except Exception:  # noqa: BLE001 - the client may be closing
            pass
