"""The viewer's web application: a static page and a small JSON and image API.

``GET /``                 the page (``static/index.html``; everything it loads is served here)
``GET /api/info``         the data set: shape, steps, box, value range, physical times,
                          histogram, colour maps, defaults (the transfer function chosen from
                          the data), the automatic transfer functions and limits
``GET /api/colormap``     ``?name=viridis&n=64``: a colour map's colours, for the colour bar
``GET /api/frame``        a frame as JPEG or PNG; its statistics in the ``X-Tspvol-Frame``
                          header (JSON). Parameters: see :mod:`tspvol.server.view`
``GET /api/error``        the same parameters: the frame's error against the exact frame, JSON
``GET /api/slice``        a plane through one step as PNG (:mod:`tspvol.server.slice`); what it
                          shows in the ``X-Tspvol-Slice`` header (JSON)
``POST /api/close``       ``?sid=``: the page is closing; its session is freed at once
``GET /api/status``       sessions held and waiting, evictions, refusals, frames served

A malformed request gets status 400 (404 for an unknown path) and a JSON body
``{"error": "..."}`` that names the parameter; a frame over the sample budget gets 413 (the
body also gives ``samples`` and ``max_samples``); a page that finds every session busy waits up
to ``queue_timeout`` seconds and then gets 503 with ``Retry-After``. A request whose ``Host``
header names another server gets 421 (:mod:`tspvol.server.hosts`). The server keeps serving.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from functools import partial
from typing import Any, Callable

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..errors import ParameterError, TspvolError
from ..histogram import value_histogram
from ..settings import MODES
from ..transfer import RECOMMENDED_COLORMAPS, TransferFunction, colormap_names, colormap_table
from ..tree import Tree
from . import slice as slices
from .hosts import AllowedHosts, HostCheck
from .schedule import ERROR, FOREGROUND, Job, Scheduler
from .session import DEFAULT_IDLE_TIMEOUT, Session, SessionPool, Stopped, encode
from .view import (DEFAULT_MAX_SAMPLES, MAX_AHEAD, FrameRequest, Limits, SampleBudgetError, View, check_known,
                   check_samples, parse_frame_request)

__all__ = ["create_app", "Viewer", "histogram", "STATIC_DIR", "Busy"]

STATIC_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "static")
DEFAULT_SESSION_BUDGET = "256MB"
DEFAULT_MAX_SESSIONS = 8
#: Seconds a new page waits for a session before it gets 503.
DEFAULT_QUEUE_TIMEOUT = 2.0
HISTOGRAM_BINS = 128
#: Render-ahead may take this fraction of max_samples in all: frames of more than half the
#: budget get none.
AHEAD_BUDGET_FRACTION = 0.5
#: How often a waiting request checks that its client is still there (seconds).
DISCONNECT_POLL_S = 0.05


class Busy(Exception):
    """Every session is in use: the page may retry after ``retry_after`` seconds (HTTP 503)."""

    def __init__(self, message: str, retry_after: int):
        super().__init__(message)
        self.retry_after = retry_after


class ClientGone(Exception):
    """The client closed the connection while its request waited."""


def histogram(tree: Tree, data=None, bins: int = HISTOGRAM_BINS) -> dict[str, Any]:
    """The histogram of values for the opacity editor (:func:`tspvol.histogram.value_histogram`)."""
    return value_histogram(tree, data, bins)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _single(params) -> dict[str, str]:
    """Query parameters as a dict; a parameter given twice is an error rather than a guess."""
    out: dict[str, str] = {}
    for key, value in params.multi_items():
        if key in out:
            raise ParameterError(f"{key}: given more than once")
        out[key] = value
    return out


def _points(tf: TransferFunction) -> dict[str, str]:
    """A resolved transfer function's opacity and range as the page's parameters."""
    return {"op": ",".join(f"{v:.6g}:{a:.6g}" for v, a in tf.opacity), "range": "%.6g,%.6g" % tf.range}


def _positive_int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"{what} must be a positive integer, got {value!r}")
    return value


def _positive(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0 or not math.isfinite(value):
        raise ParameterError(f"{what} must be a number >= 0 seconds, got {value!r}")
    return float(value)


class Viewer:
    """What the application serves: one tree, its sessions, and the workers renders run on."""

    def __init__(self, tree: Tree, *, data=None, title: str | None = None, times=None,
                 memory_budget: int | str = DEFAULT_SESSION_BUDGET, max_sessions: int = DEFAULT_MAX_SESSIONS,
                 max_side: int = 2048, threads: int | None = None, workers: int = 4,
                 max_samples: int = DEFAULT_MAX_SAMPLES, queue_timeout: float = DEFAULT_QUEUE_TIMEOUT,
                 idle_timeout: float = DEFAULT_IDLE_TIMEOUT, client=None):
        if not isinstance(tree, Tree):
            raise TypeError(f"the viewer needs a tspvol.Tree, got {type(tree).__name__}")
        _positive_int(max_sessions, "max_sessions")
        _positive_int(workers, "workers")
        _positive_int(max_samples, "max_samples")
        self.queue_timeout = _positive(queue_timeout, "queue_timeout")
        if times is not None:
            times = [float(x) for x in times]
            if len(times) != tree.steps:
                raise ParameterError(f"times: {len(times)} values for a series of {tree.steps} steps")
        self.tree = tree
        self.title = title or "tspvol"
        self.times = times
        # The step is in voxel lengths: the longest ray has diagonal / voxel length of them.
        self.ray_voxels = tree.diagonal / min(tree.spacing)
        self.limits = Limits(steps=tree.steps, max_side=max_side, min_step=0.05,
                             max_step=max(1.0, self.ray_voxels / 2), max_samples=max_samples)
        self.histogram = histogram(tree, data)
        self.default_tf = TransferFunction().resolve(tree)
        encode(np.zeros((8, 8, 3), np.uint8), "jpeg", 85)  # loads the encoder before the first frame
        self.scheduler = Scheduler(workers)
        # Each renderer gets a thread pool of its own: renders of different pages then share
        # the cores evenly (in one shared pool, a big frame's tasks run before a small one's).
        threads = threads if threads is not None else len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        self.sessions = SessionPool(tree, budget=memory_budget, max_sessions=max_sessions, threads=threads,
                                    scheduler=self.scheduler, times=times, idle_timeout=_positive(idle_timeout, "idle_timeout"),
                                    client=client)
        self.slices = slices.StepReader(tree)
        self.slice_pool = ThreadPoolExecutor(1, thread_name_prefix="tspvol-slice")
        self.counts = {"frames": 0, "refused_busy": 0, "refused_samples": 0, "cancelled": 0, "ahead_dropped": 0}
        self._count = threading.Lock()

    def count(self, name: str) -> None:
        with self._count:
            self.counts[name] += 1

    def auto(self) -> dict[str, Any]:
        """The transfer functions chosen from the data, per colour scale (None where the data
        allows none: a log scale over values <= 0)."""
        out: dict[str, Any] = {"linear": _points(self.default_tf)}
        try:
            out["log"] = _points(TransferFunction(scale="log").resolve(self.tree))
        except TspvolError:
            out["log"] = None
        return out

    def info(self) -> dict[str, Any]:
        tree = self.tree
        default = View(step=self.limits.default_step)
        lo, hi = tree.bounds
        return _json_safe({
            "title": self.title,
            "shape": list(tree.shape),
            "steps": tree.steps,
            "brick": tree.brick,
            "metric": tree.metric,
            "spacing": list(tree.spacing),
            "origin": list(tree.origin),
            "bounds": [list(lo), list(hi)],
            "diagonal": tree.diagonal,
            "value_range": list(tree.value_range),
            "times": self.times,
            "histogram": self.histogram,
            "colormaps": list(RECOMMENDED_COLORMAPS),
            "all_colormaps": colormap_names(),
            "modes": list(MODES),
            "defaults": {**default.query(), **_points(self.default_tf)},
            "auto": self.auto(),
            "limits": {"max_side": self.limits.max_side, "min_side": self.limits.min_side,
                       "min_step": self.limits.min_step, "max_step": self.limits.max_step, "max_ahead": MAX_AHEAD,
                       "max_samples": self.limits.max_samples},
            # Quality targets and colour errors need the value summaries of a store of format
            # version 2, and a local renderer (a cluster's workers traverse with the statistics).
            "targets": self.sessions.targets_missing() is None,
            "targets_missing": self.sessions.targets_missing(),
            "memory_budget": self.sessions.budget,
            "max_sessions": self.sessions.max_sessions,
        })

    def status(self) -> dict[str, Any]:
        with self._count:
            counts = dict(self.counts)
        return {"sessions": len(self.sessions), "max_sessions": self.sessions.max_sessions,
                "waiting": self.sessions.waiting, "evicted": self.sessions.evicted,
                "evicted_idle_min_s": self.sessions.evicted_idle_min, "idle_timeout_s": self.sessions.idle_timeout,
                "queued_jobs": self.scheduler.pending(), "running_jobs": self.scheduler.running(),
                "jobs_cancelled": self.scheduler.cancelled,
                **counts, "session_list": self.sessions.describe()}

    def ahead_for(self, request: FrameRequest, samples: int) -> int:
        """Render-ahead granted to a frame of ``samples`` estimated samples: as many frames as
        fit in AHEAD_BUDGET_FRACTION of the sample budget, at most what was asked."""
        if request.ahead == 0:
            return 0
        granted = min(request.ahead, int(AHEAD_BUDGET_FRACTION * self.limits.max_samples // max(samples, 1)))
        if granted < request.ahead:
            self.count("ahead_dropped")
        return granted

    def render_slice(self, request: slices.SliceRequest) -> tuple[bytes, dict[str, Any]]:
        rgb = slices.slice_image(self.slices.read(request.t), request)
        return encode(rgb, "png", 0), slices.describe(request, self.tree)

    def close(self) -> None:
        self.sessions.close()
        self.scheduler.close()
        self.slice_pool.shutdown(wait=False, cancel_futures=True)


def create_app(tree: Tree, *, data=None, title: str | None = None, times=None,
               memory_budget: int | str = DEFAULT_SESSION_BUDGET, max_sessions: int = DEFAULT_MAX_SESSIONS,
               max_side: int = 2048, threads: int | None = None, workers: int = 4,
               on_ready: Callable[[], None] | None = None, max_samples: int = DEFAULT_MAX_SAMPLES,
               queue_timeout: float = DEFAULT_QUEUE_TIMEOUT, idle_timeout: float = DEFAULT_IDLE_TIMEOUT,
               allowed_hosts=(), client=None):
    """The viewer application for ``tree``.

    ``data`` (the series the tree was built from, optional) gives the page an exact histogram;
    ``times`` the physical time of each step. Each page (session) gets its own renderers with a
    cache of ``memory_budget`` bytes; at most ``max_sessions`` are kept. A session is kept while
    its page is active; one idle for ``idle_timeout`` seconds makes way for a new page, which
    otherwise waits up to ``queue_timeout`` seconds and then gets 503. ``workers`` renders run
    at once, shared round robin between pages; ``threads`` is each renderer's thread count
    (default: every core). ``max_side`` bounds the image size a request may ask for and
    ``max_samples`` a frame's estimated samples. ``allowed_hosts``: host names the Host header
    may give besides the loopback ones (:mod:`tspvol.server.hosts`). ``on_ready`` is called once
    the application has started. ``client`` (a ``dask.distributed.Client``) renders every
    page's frames on that cluster (``tspvol.Renderer(..., client=)``; ``memory_budget`` and
    ``threads`` are then each worker's).
    """
    viewer = Viewer(tree, data=data, title=title, times=times, memory_budget=memory_budget,
                    max_sessions=max_sessions, max_side=max_side, threads=threads, workers=workers,
                    max_samples=max_samples, queue_timeout=queue_timeout, idle_timeout=idle_timeout,
                    client=client)

    @asynccontextmanager
    async def lifespan(app):
        if on_ready is not None:
            on_ready()
        try:
            yield
        finally:
            viewer.close()

    app = FastAPI(title="tspvol viewer", lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None)
    app.state.viewer = viewer
    app.state.hosts = AllowedHosts(allowed_hosts)
    app.add_middleware(HostCheck, allowed=app.state.hosts)

    @app.exception_handler(SampleBudgetError)
    async def too_many_samples(request: Request, exc: SampleBudgetError):
        viewer.count("refused_samples")
        return JSONResponse({"error": str(exc), "samples": exc.samples, "max_samples": exc.limit}, status_code=413)

    @app.exception_handler(Busy)
    async def busy(request: Request, exc: Busy):
        viewer.count("refused_busy")
        return JSONResponse({"error": str(exc), "retry_after": exc.retry_after}, status_code=503,
                            headers={"Retry-After": str(exc.retry_after)})

    @app.exception_handler(ClientGone)
    async def gone(request: Request, exc: ClientGone):  # nobody reads it
        return Response(status_code=499)

    @app.exception_handler(TspvolError)
    @app.exception_handler(ValueError)
    @app.exception_handler(TypeError)
    async def bad_request(request: Request, exc: Exception):
        return JSONResponse({"error": " ".join(str(exc).split())}, status_code=400)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        return JSONResponse({"error": str(exc.detail)}, status_code=exc.status_code)

    @app.exception_handler(Exception)
    async def server_error(request: Request, exc: Exception):  # a bug: say so, keep serving
        return JSONResponse({"error": f"internal error: {type(exc).__name__}: {exc}"}, status_code=500)

    no_store = {"Cache-Control": "no-store"}

    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(os.path.join(STATIC_DIR, "index.html"), headers={"Cache-Control": "no-cache"})

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon():
        return Response(status_code=204)

    @app.get("/api/info")
    async def info(request: Request):
        check_known(request.query_params, ())
        return JSONResponse(viewer.info())

    @app.get("/api/status")
    async def status(request: Request):
        return JSONResponse(_json_safe(viewer.status()), headers=no_store)

    @app.get("/api/colormap")
    async def colormap(request: Request):
        params = _single(request.query_params)
        check_known(params, ("name", "n"))
        name = params.get("name", "viridis")
        n_text = params.get("n", "64")
        if not n_text.isdigit() or not 2 <= int(n_text) <= 1024:
            raise ParameterError(f"n: the number of colours must be 2 to 1024, got {n_text!r}")
        table = np.clip(np.rint(colormap_table(name, int(n_text)) * 255), 0, 255).astype(int)
        return JSONResponse({"name": name, "colors": ["#%02x%02x%02x" % tuple(c) for c in table]})

    def _request(request: Request) -> tuple[FrameRequest, int]:
        """The frame request, checked whole (its settings by the core, its cost against the
        budget) before it touches a session."""
        req = parse_frame_request(_single(request.query_params), viewer.limits)
        req.view.render_settings(tree)
        return req, check_samples(req.view, tree, viewer.limits)

    async def admit(request: Request, sid: str) -> Session:
        """The page's session; a new page waits for one up to queue_timeout."""
        deadline = time.monotonic() + viewer.queue_timeout
        try:
            while True:
                session = viewer.sessions.admit(sid)
                if session is not None:
                    return session
                if time.monotonic() >= deadline:
                    retry = viewer.sessions.retry_after()
                    raise Busy(f"every session is in use ({viewer.sessions.max_sessions} pages are active); "
                               f"try again in {retry} s", retry)
                if await request.is_disconnected():
                    raise ClientGone()
                await asyncio.sleep(DISCONNECT_POLL_S)
        finally:
            viewer.sessions.leave(sid)

    async def wait(request: Request, job: Job, session: Session):
        """``job``'s result; if the client goes away first, the job is cancelled (dropped if it
        has not started, its render stopped if it has) along with the session's render-ahead."""
        future = asyncio.wrap_future(job.future)
        while True:
            done, _ = await asyncio.wait({future}, timeout=DISCONNECT_POLL_S)
            if done:
                break
            if await request.is_disconnected():
                if not job.cancel():  # started: stop its render, so it costs no more CPU
                    session.stop(job.slot)
                session.cancel_ahead()
                viewer.count("cancelled")
                raise ClientGone()
        if future.cancelled():  # the session was closed or the server is stopping
            raise Busy("the page's session was closed; try again", 1)
        try:
            return future.result()
        except Stopped:  # stopped for a request of the same renderer whose client went away
            raise Busy("the frame was stopped; try again", 1) from None

    @app.get("/api/frame")
    async def frame(request: Request):
        arrived = time.perf_counter()
        req, samples = _request(request)
        ahead = viewer.ahead_for(req, samples)
        session = await admit(request, req.session)
        try:
            first = session.frames == 0
            served = session.ready(req)
            if served is None:
                job = viewer.scheduler.submit(session, session.slot_for(req), FOREGROUND, partial(session.render, req))
                served = await wait(request, job, session)
            session.served(req, served)
            if ahead and not await request.is_disconnected():
                session.render_ahead(req, ahead)
        finally:
            viewer.sessions.release(session)
        viewer.count("frames")
        meta = {**served.meta, "wait_ms": (time.perf_counter() - arrived) * 1000.0, "samples_estimate": samples, "max_samples": viewer.limits.max_samples,
                "ahead_granted": ahead, "new_session": first}
        media = "image/png" if req.format == "png" else "image/jpeg"
        header = json.dumps(_json_safe(meta), separators=(",", ":"))
        return Response(served.body, media_type=media, headers={"X-Tspvol-Frame": header, **no_store})

    @app.get("/api/error")
    async def error(request: Request):
        req, _ = _request(request)
        v = req.view
        if v.exact:
            return JSONResponse({"t": v.t, "spatial_tol": 0.0, "temporal_tol": 0.0, "rmse": 0.0, "max_abs": 0.0,
                                 "psnr_db": None, "exact_ms": 0.0}, headers=no_store)
        session = await admit(request, req.session)
        try:
            job = viewer.scheduler.submit(session, "exact", ERROR, partial(session.error, req))
            result = await wait(request, job, session)
        finally:
            viewer.sessions.release(session)
        return JSONResponse(_json_safe(result), headers=no_store)

    @app.get("/api/slice")
    async def slice_(request: Request):
        req = slices.parse_slice_request(_single(request.query_params), tree)
        body, meta = await asyncio.get_running_loop().run_in_executor(viewer.slice_pool, viewer.render_slice, req)
        header = json.dumps(_json_safe(meta), separators=(",", ":"))
        return Response(body, media_type="image/png", headers={"X-Tspvol-Slice": header, **no_store})

    @app.post("/api/close")
    async def close(request: Request):
        params = _single(request.query_params)
        check_known(params, ("sid",))
        closed = viewer.sessions.close_session(params.get("sid", ""))
        return JSONResponse({"closed": closed}, headers=no_store)

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
