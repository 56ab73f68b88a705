"""Viewer sessions: one renderer per page (browser tab), with its own cache and render-ahead.

A session has three renderers, each behind its own lock so that none waits for another:

- the main one, whose cache holds the partial images that playback and scrubbing reuse;
- a preview one, for the reduced-resolution frames sent while the user drags, so that a drag
  leaves the main renderer alone until the camera (or transfer function) stops changing;
- an exact one (made when first asked), rendering the tolerance-0 frame that a frame's error
  is measured against.

After a frame is served, a background job renders the next steps at the same settings into a
small table of ready frames. It yields to the foreground between frames (a foreground request
waits at most for the one frame in progress) and never changes the renderer's settings, so the
page's latest view always wins.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .. import _units
from ..render import Frame, Renderer
from ..tree import Tree
from .view import MAX_AHEAD, FrameRequest, View

__all__ = ["Session", "SessionPool", "ServedFrame", "encode"]

#: Fractions of a session's budget given to its preview and exact renderers (the main one has
#: the whole budget: only its images are reused from frame to frame).
PREVIEW_BUDGET_FRACTION = 0.125
EXACT_BUDGET_FRACTION = 0.25
MIN_BUDGET = 16 << 20
#: Served frames kept (as 8-bit RGB) per session, to measure their error on request.
RECENT_FRAMES = 4
#: Frames rendered ahead and not yet asked for, kept per session (encoded, and as 8-bit RGB).
READY_FRAMES = MAX_AHEAD + 1

_STAT_KEYS = ("ms", "traverse_ms", "render_ms", "composite_ms", "items_mean", "items_data", "items_skipped",
              "images_reused", "images_rendered", "bricks_loaded", "bytes_read", "samples")


def encode(rgb: np.ndarray, fmt: str, quality: int) -> bytes:
    import imageio.v3 as iio

    if fmt == "png":
        return iio.imwrite("<bytes>", rgb, extension=".png", compress_level=1)
    return iio.imwrite("<bytes>", rgb, extension=".jpeg", quality=quality)


@dataclass
class ServedFrame:
    body: bytes
    meta: dict[str, Any]
    rgb: np.ndarray = field(repr=False)


class _Slot:
    """A renderer made on first use, the view its settings hold, and the lock around both."""

    def __init__(self, tree: Tree, budget: int, threads: int | None):
        self.tree, self.budget, self.threads = tree, budget, threads
        self.renderer: Renderer | None = None
        self.view: View | None = None
        self.lock = threading.Lock()

    def settle(self, view: View) -> dict[str, Any] | None:
        """Gives the renderer ``view``'s settings (the caller holds the lock), all at once;
        returns what changed and how many cached images that dropped, or None when nothing
        changed."""
        if self.renderer is None:
            self.renderer = Renderer(self.tree, view.render_settings(self.tree), memory_budget=self.budget,
                                     threads=self.threads)
            self.view = view
            return None
        changed = view.changed(self.view)
        if not changed:
            return None
        before = self.renderer.cache_usage["entries"]
        self.renderer.settings = view.render_settings(self.tree)  # checked whole, then applied whole
        self.view = view
        # Bricks stay when settings change, so the entries that went are the images.
        return {"changed": changed, "images": max(0, before - self.renderer.cache_usage["entries"])}


class Session:
    """The renderers, ready frames and recent frames of one page."""

    def __init__(self, sid: str, tree: Tree, view: View, budget: int, threads: int | None,
                 background_pool: Executor, times=None):
        self.sid = sid
        self.tree = tree
        self.budget = budget
        self.times = times
        self._pool = background_pool
        self._main = _Slot(tree, budget, threads)
        self._preview = _Slot(tree, max(MIN_BUDGET, int(budget * PREVIEW_BUDGET_FRACTION)), threads)
        self._exact = _Slot(tree, max(MIN_BUDGET, int(budget * EXACT_BUDGET_FRACTION)), threads)
        with self._main.lock:
            self._main.settle(view)  # checks the view's settings now, in the request that made it
        self._state = threading.Lock()  # everything below
        self._foreground = 0  # foreground requests waiting or rendering
        self._ready: OrderedDict[tuple, ServedFrame] = OrderedDict()
        self._recent: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._plan: tuple[FrameRequest, list[int]] | None = None
        self._job = None
        self.closed = False

    @property
    def renderer(self) -> Renderer:
        return self._main.renderer

    # -- foreground ------------------------------------------------------------------------
    def serve(self, request: FrameRequest) -> ServedFrame:
        """The frame ``request`` asks for: from the ready table if render-ahead made it, else
        rendered now (a preview by the preview renderer)."""
        arrived = time.perf_counter()
        if request.preview:
            with self._preview.lock:
                served = self._render(self._preview, request, ahead=False)
        else:
            served = self._serve_main(request)
        served.meta["wait_ms"] = (time.perf_counter() - arrived) * 1000.0
        with self._state:
            self._remember(request, served.rgb)
        return served

    def _serve_main(self, request: FrameRequest) -> ServedFrame:
        key = request.key()
        with self._state:
            self._foreground += 1
            hit = self._ready.pop(key, None)
        try:
            if hit is None:
                with self._main.lock:
                    with self._state:  # made while this request waited for the lock
                        hit = self._ready.pop(key, None)
                    if hit is None:
                        served = self._render(self._main, request, ahead=False)
                        if served.meta["dropped"]:
                            with self._state:
                                self._ready.clear()  # made under the old settings
                        return served
            return ServedFrame(hit.body, dict(hit.meta), hit.rgb)
        finally:
            with self._state:
                self._foreground -= 1

    def _render(self, slot: _Slot, request: FrameRequest, ahead: bool) -> ServedFrame:
        """Renders with ``slot``'s renderer (the caller holds its lock)."""
        view = request.view
        dropped = slot.settle(view)
        frame = slot.renderer.render(view.t, view.spatial_tol, view.temporal_tol)
        clock = time.perf_counter()
        rgb = frame.to_uint8(view.background)
        body = encode(rgb, request.format, request.quality)
        meta = self._meta(frame, request, ahead, slot.budget)
        meta["encode_ms"] = (time.perf_counter() - clock) * 1000.0
        meta["dropped"] = dropped
        return ServedFrame(body, meta, rgb)

    def _meta(self, frame: Frame, request: FrameRequest, ahead: bool, budget: int) -> dict[str, Any]:
        view = request.view
        s = frame.stats
        meta = {k: s.get(k, 0) for k in _STAT_KEYS}
        meta.update(
            t=view.t, time=None if self.times is None else float(self.times[view.t]),
            width=view.width, height=view.height, spatial_tol=view.spatial_tol, temporal_tol=view.temporal_tol,
            exact=view.spatial_tol == 0 and view.temporal_tol == 0, preview=request.preview, ahead=ahead,
            cache_bytes=int(s.get("cache_bytes", 0)), cache_budget=budget,
        )
        return meta

    def _remember(self, request: FrameRequest, rgb: np.ndarray) -> None:
        key = request.key()
        self._recent[key] = rgb
        self._recent.move_to_end(key)
        while len(self._recent) > RECENT_FRAMES:
            self._recent.popitem(last=False)

    # -- render-ahead ----------------------------------------------------------------------
    def render_ahead(self, request: FrameRequest) -> None:
        """Queues the ``request.ahead`` steps after ``request``'s (looping past the last step)
        at the same settings. The previous plan is replaced; one job runs per session."""
        steps = self.tree.steps
        plan = [(request.view.t + k) % steps for k in range(1, min(request.ahead, steps - 1) + 1)]
        with self._state:
            if self.closed:
                return
            self._plan = (request, plan) if plan else None
            if self._plan is not None and self._job is None:
                try:
                    self._job = self._pool.submit(self._ahead_job)
                except RuntimeError:  # the pool is shut down: the server is stopping
                    self._plan = None

    def _next_planned(self) -> FrameRequest | None:
        """The next request of the plan, or None (and the job ends) when the plan is done or a
        foreground request is waiting: that request queues a new plan when it is served."""
        with self._state:
            while not self.closed and self._foreground == 0 and self._plan is not None and self._plan[1]:
                base, steps = self._plan
                req = replace(base, view=replace(base.view, t=steps.pop(0)), ahead=0, preview=False)
                if req.key() not in self._ready:
                    return req
            self._job = None
            return None

    def _ahead_job(self) -> None:
        while True:
            req = self._next_planned()
            if req is None:
                return
            with self._main.lock:
                with self._state:
                    stale = (self._foreground > 0 or self.closed
                             or self._main.view.settings_key() != req.view.settings_key())
                    if stale:
                        self._job = None
                if stale:
                    return
                served = self._render(self._main, req, ahead=True)
            with self._state:
                self._ready[req.key()] = served
                while len(self._ready) > READY_FRAMES:
                    self._ready.popitem(last=False)

    # -- error against the exact frame -----------------------------------------------------
    def error(self, request: FrameRequest) -> dict[str, Any]:
        """The error of the frame ``request`` names against the exact frame (tolerances 0) at
        the same settings, on 8-bit RGB as shown. Rendered by the session's exact renderer,
        so it never waits for, nor holds up, playback."""
        view = request.view
        with self._state:
            approx = self._recent.get(request.key())
        with self._exact.lock:
            self._exact.settle(view)
            renderer = self._exact.renderer
            if approx is None:  # not served lately: render it here as well
                approx = renderer.render(view.t, view.spatial_tol, view.temporal_tol).to_uint8(view.background)
            exact_frame = renderer.render(view.t, 0.0, 0.0)
        exact = exact_frame.to_uint8(view.background)
        diff = (approx.astype(np.float64) - exact.astype(np.float64)) / 255.0
        rmse = float(np.sqrt(np.mean(diff * diff)))
        return {
            "t": view.t, "spatial_tol": view.spatial_tol, "temporal_tol": view.temporal_tol,
            "rmse": rmse, "max_abs": float(np.abs(diff).max()),
            "psnr_db": None if rmse == 0 else 20.0 * math.log10(1.0 / rmse),
            "exact_ms": exact_frame.stats["ms"],
        }

    def close(self) -> None:
        with self._state:
            self.closed = True
            self._plan = None
            self._ready.clear()
            self._recent.clear()


class SessionPool:
    """The sessions by id, least recently used first; at most ``max_sessions`` of them."""

    def __init__(self, tree: Tree, *, budget: int | str, max_sessions: int, threads: int | None,
                 background_pool: Executor, times=None):
        self.tree = tree
        self.budget = _units.parse_bytes(budget, "memory budget")
        self.max_sessions = max_sessions
        self.threads = threads
        self.times = times
        self._pool = background_pool
        self._sessions: OrderedDict[str, Session] = OrderedDict()
        self._lock = threading.Lock()
        self.evicted = 0

    def get(self, sid: str, view: View) -> Session:
        """The session ``sid``, made (with ``view``'s settings) if it is new or was evicted."""
        with self._lock:
            session = self._sessions.get(sid)
            if session is not None:
                self._sessions.move_to_end(sid)
                return session
        # Made outside the lock: a renderer checks its settings and may refuse them.
        session = Session(sid, self.tree, view, self.budget, self.threads, self._pool, self.times)
        with self._lock:
            existing = self._sessions.get(sid)
            if existing is not None:  # another request of the same page made it meanwhile
                self._sessions.move_to_end(sid)
                return existing
            self._sessions[sid] = session
            while len(self._sessions) > self.max_sessions:
                _, old = self._sessions.popitem(last=False)
                old.close()
                self.evicted += 1
        return session

    def __len__(self) -> int:
        with self._lock:
            return len(self._sessions)

    def close(self) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            s.close()
