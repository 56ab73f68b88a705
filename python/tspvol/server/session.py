"""Viewer sessions: one renderer per page (browser tab), with its own cache and render-ahead,
and the pool that admits pages into a bounded number of sessions.

A session has three renderers (*slots*), made on first use:

- the main one, whose cache holds the partial images that playback and scrubbing reuse;
- a preview one, for the reduced-resolution frames sent while the user drags, so that a drag
  leaves the main renderer alone until the camera (or transfer function) stops changing;
- an exact one, rendering the tolerance-0 frame that a frame's error is measured against.

Renders run as jobs of the :class:`~tspvol.server.schedule.Scheduler` (one job per slot at a
time, so no lock is ever waited for). After a frame is served, render-ahead renders the next
steps at the same settings, one frame per job, into a small table of ready frames; each of its
jobs yields to every foreground frame, and it never changes the renderer's settings, so the
page's latest view always wins.

The pool keeps at most ``max_sessions``. A page whose session is not held waits for a slot: it
gets one when a session has been idle (no request in flight, none for ``idle_timeout``
seconds; the one idle longest goes first) or is closed by its page; pages wait first come, first
served. A session with a request in flight, or one active lately, is never evicted.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import threading
import time
import weakref
from collections import OrderedDict, deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .. import _units, quality
from ..render import Frame, Renderer
from ..tree import Tree
from .schedule import AHEAD, Job, Scheduler
from .view import FrameRequest, View

__all__ = ["Session", "SessionPool", "ServedFrame", "Stopped", "encode", "psnr"]

#: Fractions of a session's budget given to its preview and exact renderers (the main one has
#: the whole budget: only its images are reused from frame to frame), and to its ready frames.
PREVIEW_BUDGET_FRACTION = 0.125
EXACT_BUDGET_FRACTION = 0.25
READY_BUDGET_FRACTION = 0.125
MIN_BUDGET = 16 << 20
#: Served frames kept (as 8-bit RGB) per session, to measure their error on request.
RECENT_FRAMES = 2
#: Seconds without a request after which a session may make way for a new page.
DEFAULT_IDLE_TIMEOUT = 10.0
#: A waiting page is told to retry within this many seconds: a page may close at any moment.
MAX_RETRY_AFTER_S = 2

_STAT_KEYS = ("ms", "traverse_ms", "render_ms", "composite_ms", "items_mean", "items_data", "items_skipped",
              "images_reused", "images_rendered", "bricks_loaded", "bytes_read", "samples", "predicted_psnr",
              "planned_ms")


class Stopped(Exception):
    """A render stopped by ``Session.stop`` (its renderer's KeyboardInterrupt, which a worker
    thread only gets from a cancel: signals go to the main thread)."""


class _Trimmer:
    """Gives freed memory back to the system a moment after a session is freed. glibc keeps
    what a thread frees in that thread's arena, and each renderer's threads have their own, so
    without this the memory of closed sessions stays counted against the process (on Linux;
    elsewhere it does nothing)."""

    DELAY_S = 0.5

    def __init__(self):
        name = ctypes.util.find_library("c")
        try:
            self._trim = ctypes.CDLL(name).malloc_trim if name else None
        except (OSError, AttributeError):
            self._trim = None
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def soon(self) -> None:
        if self._trim is None:
            return
        with self._lock:
            if self._timer is None:
                self._timer = threading.Timer(self.DELAY_S, self._run)
                self._timer.daemon = True
                self._timer.start()

    def _run(self) -> None:
        with self._lock:
            self._timer = None
        self._trim(0)


_trimmer = _Trimmer()


def encode(rgb: np.ndarray, fmt: str, quality: int) -> bytes:
    import imageio.v3 as iio

    if fmt == "png":
        return iio.imwrite("<bytes>", rgb, extension=".png", compress_level=1)
    return iio.imwrite("<bytes>", rgb, extension=".jpeg", quality=quality)


def psnr(approx: np.ndarray, exact: np.ndarray) -> dict[str, float | None]:
    """RMSE, largest difference and PSNR (dB, None when equal) of two 8-bit images, on [0, 1]
    (:mod:`tspvol.quality`'s conventions)."""
    error = quality.mse(approx, exact)
    db = quality.psnr_of_mse(error)
    return {"rmse": math.sqrt(error), "max_abs": quality.max_abs(approx, exact),
            "psnr_db": None if math.isinf(db) else db}


@dataclass
class ServedFrame:
    body: bytes
    meta: dict[str, Any]
    rgb: np.ndarray = field(repr=False)

    @property
    def nbytes(self) -> int:
        return len(self.body) + self.rgb.nbytes


class _Slot:
    """A renderer made on first use and the view its settings hold. The scheduler runs one job
    per slot at a time; the lock only guards against a caller outside it."""

    def __init__(self, tree: Tree, budget: int, threads: int | None, client=None):
        self.tree, self.budget, self.threads, self.client = tree, budget, threads, client
        self.renderer: Renderer | None = None
        self.view: View | None = None
        self.lock = threading.Lock()

    def settle(self, view: View) -> dict[str, Any] | None:
        """Gives the renderer ``view``'s settings (the caller holds the lock), all at once;
        returns what changed and how many cached images that dropped, or None when nothing
        changed."""
        if self.renderer is None:
            self.renderer = Renderer(self.tree, view.render_settings(self.tree), memory_budget=self.budget,
                                     threads=self.threads, client=self.client)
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

    def __init__(self, sid: str, tree: Tree, budget: int, threads: int | None, scheduler: Scheduler, times=None,
                 client=None):
        self.sid = sid
        self.tree = tree
        self.client = client
        self.budget = budget
        self.times = times
        self._scheduler = scheduler
        self._slots = {
            "main": _Slot(tree, budget, threads, client),
            "preview": _Slot(tree, max(MIN_BUDGET, int(budget * PREVIEW_BUDGET_FRACTION)), threads, client),
            "exact": _Slot(tree, max(MIN_BUDGET, int(budget * EXACT_BUDGET_FRACTION)), threads, client),
        }
        self._ready_budget = max(MIN_BUDGET, int(budget * READY_BUDGET_FRACTION))
        self._state = threading.Lock()  # everything below
        self._ready: OrderedDict[tuple, ServedFrame] = OrderedDict()
        self._recent: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._errors: OrderedDict[tuple, dict[str, Any]] = OrderedDict()
        self._plan: tuple[FrameRequest, deque[int]] | None = None
        self._ahead_job: Job | None = None
        # activity, for the pool: requests in flight and the end of the last one
        self.inflight = 0
        self.last_active = time.monotonic()
        self.frames = 0  # frames served
        self.ahead_rendered = 0
        self.closed = False
        weakref.finalize(self, _trimmer.soon)

    @property
    def renderer(self) -> Renderer | None:
        return self._slots["main"].renderer

    # -- foreground ------------------------------------------------------------------------
    def slot_for(self, request: FrameRequest) -> str:
        return "preview" if request.preview else "main"

    def ready(self, request: FrameRequest) -> ServedFrame | None:
        """The frame render-ahead made for ``request``, if any (taken from the table)."""
        if request.preview:
            return None
        with self._state:
            hit = self._ready.pop(request.key(), None)
        if hit is None:
            return None
        return ServedFrame(hit.body, dict(hit.meta), hit.rgb)

    def render(self, request: FrameRequest) -> ServedFrame:
        """Renders the frame ``request`` asks for (a job of its slot)."""
        slot = self._slots[self.slot_for(request)]
        with slot.lock:
            served = self._render(slot, request, ahead=False)
        if served.meta["dropped"] and not request.preview:
            with self._state:
                self._ready.clear()  # made under the old settings
        return served

    def stop(self, slot: str) -> None:
        """Stops the frame ``slot``'s renderer is rendering now, if any (its client went away):
        the job raises KeyboardInterrupt, which nobody reads."""
        renderer = self._slots[slot].renderer
        if renderer is not None:
            renderer.cancel()

    def served(self, request: FrameRequest, frame: ServedFrame) -> None:
        """Notes that ``frame`` was sent for ``request``: kept to measure its error."""
        key = request.key()
        with self._state:
            self.frames += 1
            self._recent[key] = frame.rgb
            self._recent.move_to_end(key)
            while len(self._recent) > RECENT_FRAMES:
                self._recent.popitem(last=False)

    def targets(self, view: View) -> bool:
        """Whether quality targets and colour errors work for ``view``: ``targets_missing``
        finds nothing against them and the mode is composite."""
        return targets_missing(self.tree, self.client) is None and view.mode == "composite"

    def _render(self, slot: _Slot, request: FrameRequest, ahead: bool) -> ServedFrame:
        """Renders with ``slot``'s renderer (the caller holds its lock)."""
        view = request.view
        dropped = slot.settle(view)
        try:
            frame = slot.renderer.render(view.t, **view.quality(request.preview, self.targets(view)))
        except KeyboardInterrupt:
            raise Stopped() from None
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
            psnr=view.psnr, error=view.error, targets=self.targets(view),
            drag_ms=view.drag_ms if request.preview and view.psnr is not None and self.targets(view) else None,
            exact=view.exact or (view.psnr is not None and not self.targets(view)), preview=request.preview,
            ahead=ahead,
            mode=view.mode, cache_bytes=int(s.get("cache_bytes", 0)), cache_budget=budget,
        )
        return meta

    # -- render-ahead ----------------------------------------------------------------------
    def render_ahead(self, request: FrameRequest, count: int) -> None:
        """Plans the ``count`` steps after ``request``'s (looping past the last step) at the same
        settings, replacing the previous plan; one job is queued at a time."""
        steps = self.tree.steps
        plan = deque((request.view.t + k) % steps for k in range(1, min(count, steps - 1) + 1))
        base = replace(request, ahead=0, preview=False)
        with self._state:
            if self.closed:
                return
            self._plan = (base, plan) if plan else None
            if self._plan is None or (self._ahead_job is not None and not self._ahead_job.future.done()):
                return
            self._ahead_job = self._scheduler.submit(self, "main", AHEAD, self._ahead_step)

    def cancel_ahead(self) -> None:
        """Drops the plan (its page went away): no further frame is rendered for it."""
        with self._state:
            self._plan = None
            job, self._ahead_job = self._ahead_job, None
        if job is not None:
            job.cancel()

    def _next_planned(self) -> FrameRequest | None:
        with self._state:
            while not self.closed and self._plan is not None and self._plan[1]:
                base, steps = self._plan
                req = replace(base, view=replace(base.view, t=steps.popleft()))
                if req.key() not in self._ready:
                    return req
            return None

    def _ahead_step(self) -> None:
        """One frame of the plan (a job of the main slot), then the next job if more remain."""
        req = self._next_planned()
        slot = self._slots["main"]
        if req is not None:
            with slot.lock:
                # A foreground frame changed the settings since: the plan is for a view gone.
                if slot.view is not None and slot.view.settings_key() == req.view.settings_key():
                    served = self._render(slot, req, ahead=True)
                else:
                    served = None
            with self._state:
                if served is None:
                    self._plan = None
                else:
                    self.ahead_rendered += 1
                    self._ready[req.key()] = served
                    while len(self._ready) > 1 and sum(f.nbytes for f in self._ready.values()) > self._ready_budget:
                        self._ready.popitem(last=False)
        with self._state:
            more = not self.closed and self._plan is not None and bool(self._plan[1])
            self._ahead_job = self._scheduler.submit(self, "main", AHEAD, self._ahead_step) if more else None

    # -- error against the exact frame -----------------------------------------------------
    def error(self, request: FrameRequest) -> dict[str, Any]:
        """The error of the frame ``request`` names against the exact frame (tolerances 0) at
        the same settings, on 8-bit RGB as shown (a job of the exact slot, so it never waits
        for, nor holds up, playback)."""
        view = request.view
        key = request.key()
        with self._state:
            known = self._errors.get(key)
            approx = self._recent.get(key)
        if known is not None:
            return dict(known)
        slot = self._slots["exact"]
        with slot.lock:
            slot.settle(view)
            renderer = slot.renderer
            if approx is None:  # not served lately: render it here as well
                approx = renderer.render(view.t, **view.quality(False, self.targets(view))).to_uint8(view.background)
            exact_frame = renderer.render(view.t, 0.0, 0.0)
        result = {"t": view.t, "spatial_tol": view.spatial_tol, "temporal_tol": view.temporal_tol, "psnr": view.psnr,
                  **psnr(approx, exact_frame.to_uint8(view.background)), "exact_ms": exact_frame.stats["ms"]}
        with self._state:
            self._errors[key] = result
            while len(self._errors) > 16:
                self._errors.popitem(last=False)
        return dict(result)

    def close(self) -> None:
        """Ends the session. Nothing refers to it afterwards but a job still running, so its
        renderers and their caches are freed as soon as that ends (a reference cycle would
        keep them, native memory and all, until the garbage collector's next full pass)."""
        with self._state:
            self.closed = True
            self._plan = None
            self._ahead_job = None  # the job refers back to this session
            self._ready.clear()
            self._recent.clear()
            self._errors.clear()
        self._scheduler.drop(self)

    def describe(self, now: float) -> dict[str, Any]:
        return {"sid": self.sid, "frames": self.frames, "ahead_rendered": self.ahead_rendered,
                "inflight": self.inflight, "idle_s": 0.0 if self.inflight else round(now - self.last_active, 3)}


def targets_missing(tree: Tree, client) -> str | None:
    """What quality targets and colour errors lack here, in the page's words, or None: the
    value summaries of a store of format version 2, and a renderer in this process (a
    cluster's workers traverse with the build's statistics)."""
    if tree.summary_nbytes == 0:
        return "needs a rebuilt store"
    if client is not None:
        return "not on a cluster"
    return None


class SessionPool:
    """The sessions by id; at most ``max_sessions`` of them, and the pages waiting for one.

    :meth:`admit` is called for every request: it returns the page's session (marked busy until
    :meth:`release`), or None when the page must wait (call again later, or :meth:`leave`)."""

    def __init__(self, tree: Tree, *, budget: int | str, max_sessions: int, threads: int | None,
                 scheduler: Scheduler, times=None, idle_timeout: float = DEFAULT_IDLE_TIMEOUT, client=None):
        self.tree = tree
        self.client = client
        self.budget = _units.parse_bytes(budget, "memory budget")
        self.max_sessions = max_sessions
        self.idle_timeout = idle_timeout
        self.threads = threads
        self.times = times
        self._scheduler = scheduler
        self._sessions: dict[str, Session] = {}
        self._waiting: deque[str] = deque()
        self._lock = threading.Lock()
        self.evicted = 0
        #: The shortest idle time of an evicted session (seconds): never below idle_timeout.
        self.evicted_idle_min: float | None = None

    def targets_missing(self) -> str | None:
        return targets_missing(self.tree, self.client)

    def admit(self, sid: str) -> Session | None:
        now = time.monotonic()
        with self._lock:
            session = self._sessions.get(sid)
            if session is None:
                if self._waiting and self._waiting[0] != sid:  # others came first
                    if sid not in self._waiting:
                        self._waiting.append(sid)
                    return None
                if len(self._sessions) >= self.max_sessions and not self._evict(now):
                    if not self._waiting:
                        self._waiting.append(sid)
                    return None
                if self._waiting:
                    self._waiting.popleft()
                session = Session(sid, self.tree, self.budget, self.threads, self._scheduler, self.times,
                                  client=self.client)
                self._sessions[sid] = session
            session.inflight += 1
            return session

    def _evict(self, now: float) -> bool:
        """Closes the session idle longest, if one has been idle long enough (lock held)."""
        idle = [s for s in self._sessions.values() if s.inflight == 0 and now - s.last_active >= self.idle_timeout]
        if not idle:
            return False
        victim = min(idle, key=lambda s: s.last_active)
        del self._sessions[victim.sid]
        victim.close()
        self.evicted += 1
        waited = now - victim.last_active
        self.evicted_idle_min = waited if self.evicted_idle_min is None else min(self.evicted_idle_min, waited)
        return True

    def release(self, session: Session) -> None:
        with self._lock:
            session.inflight -= 1
            session.last_active = time.monotonic()

    def leave(self, sid: str) -> None:
        """``sid`` stops waiting for a session."""
        with self._lock:
            try:
                self._waiting.remove(sid)
            except ValueError:
                pass

    def retry_after(self) -> int:
        """Seconds until a session may next make way: 1 to MAX_RETRY_AFTER_S."""
        now = time.monotonic()
        with self._lock:
            waits = [self.idle_timeout - (now - s.last_active) for s in self._sessions.values() if s.inflight == 0]
        return max(1, min(MAX_RETRY_AFTER_S, math.ceil(min(waits, default=self.idle_timeout))))

    def close_session(self, sid: str) -> bool:
        """Ends ``sid``'s session (its page went away); False if there was none."""
        with self._lock:
            session = self._sessions.pop(sid, None)
        if session is None:
            return False
        session.close()
        return True

    @property
    def waiting(self) -> int:
        with self._lock:
            return len(self._waiting)

    def held(self) -> list[Session]:
        """The sessions held now."""
        with self._lock:
            return list(self._sessions.values())

    def describe(self) -> list[dict[str, Any]]:
        now = time.monotonic()
        with self._lock:
            return [s.describe(now) for s in self._sessions.values()]

    def __len__(self) -> int:
        with self._lock:
            return len(self._sessions)

    def close(self) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            s.close()
