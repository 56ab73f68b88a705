"""The viewer's web application: a static page and a small JSON and image API.

``GET /``                 the page (``static/index.html``; everything it loads is served here)
``GET /api/info``         the data set: shape, steps, value range, physical times, histogram,
                          colour maps, defaults and limits
``GET /api/colormap``     ``?name=viridis&n=64``: a colour map's colours, for the colour bar
``GET /api/frame``        a frame as JPEG or PNG; its statistics in the ``X-Tspvol-Frame``
                          header (JSON). Parameters: see :mod:`tspvol.server.view`
``GET /api/error``        the same parameters: the frame's error against the exact frame, JSON
``GET /api/status``       sessions held, frames served

A malformed request gets status 400 (404 for an unknown path) and a JSON body
``{"error": "..."}`` that names the parameter; the server keeps serving.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from typing import Any, Callable

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..errors import ParameterError, TspvolError
from ..transfer import RECOMMENDED_COLORMAPS, colormap_names, colormap_table
from ..histogram import value_histogram
from ..tree import Tree
from .session import SessionPool, encode
from .view import MAX_AHEAD, FrameRequest, Limits, View, check_known, parse_frame_request

__all__ = ["create_app", "Viewer", "histogram", "STATIC_DIR"]

STATIC_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "static")
DEFAULT_SESSION_BUDGET = "256MB"
DEFAULT_MAX_SESSIONS = 8
HISTOGRAM_BINS = 128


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


class Viewer:
    """What the application serves: one tree, its sessions, and the thread pools renders run in."""

    def __init__(self, tree: Tree, *, data=None, title: str | None = None, times=None,
                 memory_budget: int | str = DEFAULT_SESSION_BUDGET, max_sessions: int = DEFAULT_MAX_SESSIONS,
                 max_side: int = 2048, threads: int | None = None, workers: int = 4):
        if not isinstance(tree, Tree):
            raise TypeError(f"the viewer needs a tspvol.Tree, got {type(tree).__name__}")
        if isinstance(max_sessions, bool) or not isinstance(max_sessions, int) or max_sessions < 1:
            raise ParameterError(f"max_sessions must be a positive integer, got {max_sessions!r}")
        if times is not None:
            times = [float(x) for x in times]
            if len(times) != tree.steps:
                raise ParameterError(f"times: {len(times)} values for a series of {tree.steps} steps")
        self.tree = tree
        self.title = title or "tspvol"
        self.times = times
        spacing = min(tree.spacing)
        diagonal = tree.diagonal
        self.limits = Limits(steps=tree.steps, max_side=max_side, min_step=0.05 * spacing,
                             max_step=max(spacing, diagonal / 2), default_step=0.5 * spacing)
        self.histogram = histogram(tree, data)
        encode(np.zeros((8, 8, 3), np.uint8), "jpeg", 85)  # loads the encoder before the first frame
        # Foreground renders, background renders (render-ahead) and exact frames for the error
        # each have their own threads, so that neither kind of background work delays a frame.
        self.foreground = ThreadPoolExecutor(workers, thread_name_prefix="tspvol-frame")
        self.background = ThreadPoolExecutor(2, thread_name_prefix="tspvol-ahead")
        self.exact = ThreadPoolExecutor(1, thread_name_prefix="tspvol-exact")
        self.sessions = SessionPool(tree, budget=memory_budget, max_sessions=max_sessions, threads=threads,
                                    background_pool=self.background, times=times)
        self.frames = 0
        self._count = threading.Lock()

    def info(self) -> dict[str, Any]:
        tree = self.tree
        default = View(step=self.limits.default_step)
        tf = default.transfer_function().resolve(tree)
        return _json_safe({
            "title": self.title,
            "shape": list(tree.shape),
            "steps": tree.steps,
            "brick": tree.brick,
            "metric": tree.metric,
            "spacing": list(tree.spacing),
            "value_range": list(tree.value_range),
            "times": self.times,
            "histogram": self.histogram,
            "colormaps": list(RECOMMENDED_COLORMAPS),
            "all_colormaps": colormap_names(),
            "defaults": {**default.query(), "op": ",".join(f"{v:.6g}:{a:.6g}" for v, a in
                                                          tf.opacity)},
            "limits": {"max_side": self.limits.max_side, "min_side": self.limits.min_side,
                       "min_step": self.limits.min_step, "max_step": self.limits.max_step, "max_ahead": MAX_AHEAD},
            "memory_budget": self.sessions.budget,
            "max_sessions": self.sessions.max_sessions,
        })

    def status(self) -> dict[str, Any]:
        return {"sessions": len(self.sessions), "max_sessions": self.sessions.max_sessions,
                "evicted": self.sessions.evicted, "frames": self.frames}

    def serve_frame(self, request: FrameRequest):
        session = self.sessions.get(request.session, request.view)
        served = session.serve(request)
        if request.ahead:
            session.render_ahead(request)
        with self._count:
            self.frames += 1
        return served

    def frame_error(self, request: FrameRequest) -> dict[str, Any]:
        v = request.view
        if v.spatial_tol == 0 and v.temporal_tol == 0:
            return {"t": v.t, "spatial_tol": 0.0, "temporal_tol": 0.0, "rmse": 0.0, "max_abs": 0.0,
                    "psnr_db": None, "exact_ms": 0.0}
        return self.sessions.get(request.session, v).error(request)

    def close(self) -> None:
        self.sessions.close()
        for pool in (self.foreground, self.background, self.exact):
            pool.shutdown(wait=False, cancel_futures=True)


def create_app(tree: Tree, *, data=None, title: str | None = None, times=None,
               memory_budget: int | str = DEFAULT_SESSION_BUDGET, max_sessions: int = DEFAULT_MAX_SESSIONS,
               max_side: int = 2048, threads: int | None = None, workers: int = 4,
               on_ready: Callable[[], None] | None = None):
    """The viewer application for ``tree``.

    ``data`` (the series the tree was built from, optional) gives the page an exact histogram;
    ``times`` the physical time of each step. Each page (session) gets its own renderer with a
    cache of ``memory_budget`` bytes; at most ``max_sessions`` are kept, least recently used
    dropped first. ``max_side`` bounds the image size a request may ask for. ``on_ready`` is
    called once the application has started.
    """
    viewer = Viewer(tree, data=data, title=title, times=times, memory_budget=memory_budget,
                    max_sessions=max_sessions, max_side=max_side, threads=threads, workers=workers)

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
        return JSONResponse(viewer.status(), headers=no_store)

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

    def _request(request: Request) -> FrameRequest:
        return parse_frame_request(_single(request.query_params), viewer.limits)

    @app.get("/api/frame")
    async def frame(request: Request):
        req = _request(request)
        served = await asyncio.get_running_loop().run_in_executor(viewer.foreground, viewer.serve_frame, req)
        media = "image/png" if req.format == "png" else "image/jpeg"
        header = json.dumps(_json_safe(served.meta), separators=(",", ":"))
        return Response(served.body, media_type=media, headers={"X-Tspvol-Frame": header, **no_store})

    @app.get("/api/error")
    async def error(request: Request):
        req = _request(request)
        result = await asyncio.get_running_loop().run_in_executor(viewer.exact, viewer.frame_error, req)
        return JSONResponse(_json_safe(result), headers=no_store)

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
