"""A view of the data as the page asks for it: parsed and checked once from the query string.

Every frame request carries the whole view (step, tolerances, camera, transfer function, mode,
image size), so a request never depends on what another tab or an earlier request set. The same
names make up the page's URL, so that a link reopens the same view.

=========  ===========================================================  ==============
name       meaning                                                      default
=========  ===========================================================  ==============
t          time step, 0 to T-1                                          0
psnr       quality target in dB (``inf``: exact; empty: the tolerances  (empty)
           decide); needs value summaries and composite mode, else the
           frame is exact
ms         time budget in ms of the frames sent while the user drags    60
           (with a quality target)
ts, tt     spatial and temporal tolerance (>= 0; 0 and 0 are exact)     0, 0
err        what the tolerances are compared with: ``data`` (the build's  data
           statistics) or ``colour``
az, el     camera azimuth and elevation in degrees (Camera.orbit)       30, 20
zoom       zoom factor (1 frames the whole volume)                      1
fov        vertical field of view in degrees; empty for orthographic    (orthographic)
cmap       matplotlib colour map name                                   viridis
op         opacity points ``value:alpha,value:alpha,...`` (alpha per    (chosen from the
           voxel length)                                                data's values)
range      colour range ``low,high``; empty: the default ramp's range   (see op)
           without ``op``, the data range with it
scale      colour scale, ``linear`` or ``log``                          linear
w, h       image width and height in pixels                             384, 384
step       sample step along rays, in voxel lengths (the smallest       0.5
           voxel spacing), so data in metres renders as on a unit grid
shading    gradient shading, 0 or 1                                     0
mode       ``composite`` or ``mip`` (maximum intensity projection)      composite
bg         background ``r,g,b`` in [0, 1]                               0,0,0
=========  ===========================================================  ==============

Frame requests add ``sid`` (the page's session id), ``fmt`` (``jpeg`` or ``png``), ``q`` (JPEG
quality), ``ahead`` (how many following steps to render ahead) and ``preview`` (1 while the
user drags: the page asks for a smaller image and ahead=0).

A frame's cost is bounded before it is rendered: :func:`estimated_samples` (about the pixels
times the samples along their rays) must not exceed ``Limits.max_samples``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping

from .._defaults import DEFAULT_AZIMUTH, DEFAULT_COLORMAP, DEFAULT_ELEVATION, DEFAULT_STEP, DEFAULT_ZOOM
from ..camera import Camera
from ..errors import ParameterError, StepOutOfRangeError
from ..settings import MODES, RenderSettings
from ..transfer import TransferFunction

__all__ = ["View", "FrameRequest", "parse_view", "parse_frame_request", "VIEW_KEYS", "REQUEST_KEYS", "Limits",
           "estimated_samples", "SampleBudgetError"]

VIEW_KEYS = ("t", "psnr", "ms", "ts", "tt", "err", "az", "el", "zoom", "fov", "cmap", "op", "range", "scale", "w", "h",
             "step", "shading", "mode", "bg")
REQUEST_KEYS = ("sid", "fmt", "q", "ahead", "preview")

#: Exact frames unless the page turns a tolerance on (and then it shows their measured error).
DEFAULT_TEMPORAL_TOL = 0.0
#: The time budget of the frames sent while the user drags, with a quality target.
DEFAULT_DRAG_MS = 60.0
DEFAULT_SIZE = 384
MAX_AHEAD = 8
_SESSION_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


#: Samples a frame may take at most (estimated before rendering): about a second of the
#: core's ray march on two cores.
DEFAULT_MAX_SAMPLES = 256_000_000


class SampleBudgetError(ParameterError):
    """A frame would take more samples than a request may (HTTP 413)."""

    def __init__(self, message: str, samples: int, limit: int):
        super().__init__(message)
        self.samples, self.limit = samples, limit


@dataclass(frozen=True)
class Limits:
    """What a request may ask for. ``max_side`` bounds each image side, ``min_step`` and
    ``max_step`` the sample step in voxel lengths, ``max_samples`` a frame's estimated samples
    (a huge image or a tiny step would make one frame take minutes and hold the server);
    ``default_step`` is the step of a view that names none."""

    steps: int
    max_side: int = 2048
    min_side: int = 8
    min_step: float = 0.05
    max_step: float = 64.0
    default_step: float = DEFAULT_STEP
    max_samples: int = DEFAULT_MAX_SAMPLES


@dataclass(frozen=True)
class View:
    t: int = 0
    spatial_tol: float = 0.0
    temporal_tol: float = DEFAULT_TEMPORAL_TOL
    azimuth: float = DEFAULT_AZIMUTH
    elevation: float = DEFAULT_ELEVATION
    zoom: float = DEFAULT_ZOOM
    fov: float | None = None
    colormap: str = DEFAULT_COLORMAP
    opacity: tuple[tuple[float, float], ...] | None = None
    range: tuple[float, float] | None = None
    scale: str = "linear"
    width: int = DEFAULT_SIZE
    height: int = DEFAULT_SIZE
    step: float = DEFAULT_STEP
    shading: bool = False
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mode: str = "composite"
    psnr: float | None = None
    error: str = "data"
    drag_ms: float = DEFAULT_DRAG_MS

    @property
    def exact(self) -> bool:
        """Whether the frame is the exact one (a quality target of inf, or tolerances 0)."""
        if self.psnr is not None:
            return math.isinf(self.psnr)
        return self.spatial_tol == 0 and self.temporal_tol == 0

    def quality(self, preview: bool, targets: bool) -> dict[str, Any]:
        """The keywords of ``Renderer.render`` for this view: the quality target (while the
        user drags, the time budget instead), or the tolerances. Without ``targets`` (a tree
        without value summaries, MIP, a cluster) a target gives the exact frame and the
        tolerances compare with the build's statistics."""
        if self.psnr is not None:
            if not targets or math.isinf(self.psnr):
                return {}
            return {"target_ms": self.drag_ms} if preview else {"target_psnr": self.psnr}
        return {"spatial_tol": self.spatial_tol, "temporal_tol": self.temporal_tol,
                "error": self.error if targets else "data"}

    # The parts of the view that the renderer's settings hold, by the name the page shows.
    def camera_key(self) -> tuple:
        return (self.azimuth, self.elevation, self.zoom, self.fov)

    def transfer_key(self) -> tuple:
        return (self.colormap, self.opacity, self.range, self.scale)

    def settings_key(self) -> tuple:
        """Everything that changes the renderer's pixels (not the step or the tolerances)."""
        return (self.camera_key(), self.transfer_key(), (self.width, self.height), self.step, self.shading, self.mode)

    def changed(self, other: "View | None") -> list[str]:
        """Which renderer settings differ from ``other``, as words for the page."""
        if other is None:
            return []
        names = []
        if self.camera_key() != other.camera_key():
            names.append("camera")
        if self.transfer_key() != other.transfer_key():
            names.append("transfer function")
        if (self.width, self.height) != (other.width, other.height):
            names.append("image size")
        if self.step != other.step:
            names.append("sample step")
        if self.shading != other.shading:
            names.append("shading")
        if self.mode != other.mode:
            names.append("mode")
        return names

    def camera(self, tree) -> Camera:
        return Camera.orbit(tree, azimuth=self.azimuth, elevation=self.elevation, zoom=self.zoom, fov=self.fov)

    def transfer_function(self) -> TransferFunction:
        return TransferFunction(self.colormap, self.opacity, range=self.range, scale=self.scale)

    def render_settings(self, tree) -> RenderSettings:
        """The renderer's settings for this view of ``tree``."""
        return RenderSettings(self.width, self.height, self.camera(tree), self.transfer_function(), step=self.step,
                              shading=self.shading, background=self.background, mode=self.mode)

    def query(self) -> dict[str, str]:
        """The view as query parameters (the inverse of :func:`parse_view`)."""
        q = {
            "t": str(self.t), "ts": _num(self.spatial_tol), "tt": _num(self.temporal_tol),
            "err": self.error, "ms": _num(self.drag_ms),
            "az": _num(self.azimuth), "el": _num(self.elevation), "zoom": _num(self.zoom),
            "cmap": self.colormap, "scale": self.scale, "w": str(self.width), "h": str(self.height),
            "step": _num(self.step), "shading": "1" if self.shading else "0", "mode": self.mode,
            "bg": ",".join(_num(c) for c in self.background),
        }
        if self.psnr is not None:
            q["psnr"] = "inf" if math.isinf(self.psnr) else _num(self.psnr)
        if self.fov is not None:
            q["fov"] = _num(self.fov)
        if self.opacity is not None:
            q["op"] = ",".join(f"{_num(v)}:{_num(a)}" for v, a in self.opacity)
        if self.range is not None:
            q["range"] = f"{_num(self.range[0])},{_num(self.range[1])}"
        return q


@dataclass(frozen=True)
class FrameRequest:
    view: View
    session: str = "default"
    format: str = "jpeg"
    quality: int = 85
    ahead: int = 2
    preview: bool = False

    def key(self) -> tuple:
        """A frame's identity: the same key gives the same bytes."""
        v = self.view
        return (v.settings_key(), v.t, v.spatial_tol, v.temporal_tol, v.error, v.psnr, v.background, self.format,
                self.quality)


def _num(x: float) -> str:
    return f"{x:.10g}"


# ----------------------------------------------------------------------------- parsing
def _number(params: Mapping[str, str], name: str, default: float, what: str, *, low=None, high=None,
            low_open=False, allow_inf=False) -> float:
    text = params.get(name)
    if text is None or text.strip() == "":
        return default
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"{name}: {what} must be a number, got {text!r}") from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ParameterError(f"{name}: {what} must be a finite number, got {text!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ParameterError(f"{name}: {what} must be {'>' if low_open else '>='} {low:g}, got {text}")
    if high is not None and value > high:
        raise ParameterError(f"{name}: {what} must be <= {high:g}, got {text}")
    return value


def _integer(params: Mapping[str, str], name: str, default: int, what: str, low: int, high: int,
             unit: str = "") -> int:
    text = params.get(name)
    if text is None or text.strip() == "":
        return default
    if not re.fullmatch(r"\s*[+-]?[0-9]{1,12}\s*", text):
        raise ParameterError(f"{name}: {what} must be an integer, got {text!r}")
    value = int(text)
    if not low <= value <= high:
        raise ParameterError(f"{name}: {what} must be {low} to {high}{unit}, got {value}")
    return value


def _flag(params: Mapping[str, str], name: str, default: bool) -> bool:
    text = params.get(name)
    if text is None or text.strip() == "":
        return default
    t = text.strip().lower()
    if t in ("1", "true", "on", "yes"):
        return True
    if t in ("0", "false", "off", "no"):
        return False
    raise ParameterError(f"{name}: expected 0 or 1, got {text!r}")


def _numbers(text: str, name: str, what: str) -> list[float]:
    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise ParameterError(f"{name}: {what}, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(f"{name}: {what} (finite numbers), got {text!r}")
    return values


def _opacity(text: str | None) -> tuple[tuple[float, float], ...] | None:
    if text is None or text.strip() == "":
        return None
    points = []
    for part in text.split(","):
        v, colon, a = part.partition(":")
        try:
            point = (float(v), float(a)) if colon else None
        except ValueError:
            point = None
        if point is None:
            raise ParameterError(f"op: opacity points must be value:alpha pairs separated by commas such as "
                                 f"'1.05:0,3.8:0.03', got {part.strip()!r}")
        points.append(point)
    if len(points) > 64:
        raise ParameterError(f"op: at most 64 opacity points, got {len(points)}")
    return tuple(points)


def parse_view(params: Mapping[str, str], limits: Limits) -> View:
    """The view a query string describes; every bad value raises a ParameterError naming the
    parameter. Checks that need the tree (the camera, the colour range against the data) are
    left to the renderer, whose errors are just as specific."""
    steps = limits.steps
    text_t = params.get("t")
    t = 0
    if text_t is not None and text_t.strip() != "":
        if not re.fullmatch(r"\s*[+-]?[0-9]{1,12}\s*", text_t):
            raise ParameterError(f"t: the step must be an integer, got {text_t!r}")
        t = int(text_t)
        if not 0 <= t < steps:
            raise StepOutOfRangeError(f"t: step {t} is out of range: the series has steps 0 to {steps - 1}")
    ts = _number(params, "ts", 0.0, "the spatial tolerance", low=0.0, allow_inf=True)
    tt = _number(params, "tt", DEFAULT_TEMPORAL_TOL, "the temporal tolerance", low=0.0, allow_inf=True)
    psnr_text = params.get("psnr")
    psnr = None
    if psnr_text is not None and psnr_text.strip() not in ("", "none"):
        psnr = math.inf if psnr_text.strip() == "exact" else _number(
            params, "psnr", 0.0, "the quality target (dB)", low=0.0, low_open=True, allow_inf=True)
        if ts != 0 or tt != 0:
            raise ParameterError("psnr: a quality target replaces the tolerances; leave ts and tt at 0 (or psnr empty)")
    drag_ms = _number(params, "ms", DEFAULT_DRAG_MS, "the time budget while dragging (ms)", low=1.0, high=10000.0)
    error = (params.get("err") or "data").strip()
    if error == "color":
        error = "colour"
    if error not in ("data", "colour"):
        raise ParameterError(f"err: choose data or colour, got {error!r}")
    az = _number(params, "az", DEFAULT_AZIMUTH, "the azimuth (degrees)", low=-1e6, high=1e6)
    el = _number(params, "el", DEFAULT_ELEVATION, "the elevation (degrees)", low=-90.0, high=90.0)
    zoom = _number(params, "zoom", DEFAULT_ZOOM, "the zoom factor", low=0.01, high=1000.0)
    fov_text = params.get("fov")
    fov = None
    if fov_text is not None and fov_text.strip() not in ("", "none", "ortho"):
        fov = _number(params, "fov", 0.0, "the field of view (degrees)", low=0.0, low_open=True, high=179.0)
    colormap = (params.get("cmap") or DEFAULT_COLORMAP).strip()
    opacity = _opacity(params.get("op"))
    range_text = params.get("range")
    value_range = None
    if range_text is not None and range_text.strip() != "":
        lo_hi = _numbers(range_text, "range", "expected two numbers low,high")
        if len(lo_hi) != 2:
            raise ParameterError(f"range: expected two numbers low,high, got {range_text!r}")
        value_range = (lo_hi[0], lo_hi[1])
    scale = (params.get("scale") or "linear").strip()
    if scale not in ("linear", "log"):
        raise ParameterError(f"scale: choose linear or log, got {scale!r}")
    width = _integer(params, "w", DEFAULT_SIZE, "image size: the width", limits.min_side, limits.max_side, " pixels")
    height = _integer(params, "h", DEFAULT_SIZE, "image size: the height", limits.min_side, limits.max_side, " pixels")
    step = _number(params, "step", limits.default_step, "the sample step (voxel lengths)", low=limits.min_step,
                   high=limits.max_step)
    shading = _flag(params, "shading", False)
    mode = (params.get("mode") or "composite").strip()
    if mode not in MODES:
        raise ParameterError(f"mode: choose {' or '.join(MODES)}, got {mode!r}")
    bg_text = params.get("bg")
    background = (0.0, 0.0, 0.0)
    if bg_text is not None and bg_text.strip() != "":
        rgb = _numbers(bg_text, "bg", "expected r,g,b with components in [0, 1]")
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise ParameterError(f"bg: expected r,g,b with components in [0, 1], got {bg_text!r}")
        background = (rgb[0], rgb[1], rgb[2])
    view = View(t, ts, tt, az, el, zoom, fov, colormap, opacity, value_range, scale, width, height, step, shading,
                background, mode, psnr, error, drag_ms)
    # The transfer function checks the colour map, the points and the range now, with messages
    # that name them ("unknown colour map 'virdis'; did you mean viridis?").
    view.transfer_function()
    return view


def parse_frame_request(params: Mapping[str, str], limits: Limits) -> FrameRequest:
    unknown = sorted(set(params) - set(VIEW_KEYS) - set(REQUEST_KEYS))
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; known: {', '.join(VIEW_KEYS + REQUEST_KEYS)}")
    view = parse_view(params, limits)
    session = params.get("sid") or "default"
    if not _SESSION_ID.fullmatch(session):
        raise ParameterError("sid: a session id is 1 to 64 letters, digits, '-' or '_'")
    fmt = (params.get("fmt") or "jpeg").strip().lower()
    if fmt == "jpg":
        fmt = "jpeg"
    if fmt not in ("jpeg", "png"):
        raise ParameterError(f"fmt: choose jpeg or png, got {fmt!r}")
    quality = _integer(params, "q", 85, "the JPEG quality", 1, 100)
    ahead = _integer(params, "ahead", 2, "the number of steps to render ahead", 0, MAX_AHEAD)
    preview = _flag(params, "preview", False)
    return FrameRequest(view, session, fmt, quality, 0 if preview else ahead, preview)


def estimated_samples(view: View, tree) -> int:
    """About how many samples ``view``'s frame of ``tree`` takes: the box's volume over the
    volume one sample stands for (a pixel's footprint at the box's centre times the step),
    at most every pixel's ray running the box's diagonal. For an orthographic view of the whole
    box whose rays neither stop early nor skip empty space it is the count the core reports
    (to a fraction of a percent); zoomed in, it is above it (part of the box is outside the
    image); a perspective view's near side takes a few percent more."""
    voxel = min(tree.spacing)
    dt = view.step * voxel
    pixels = view.width * view.height
    longest = pixels * (tree.diagonal / dt)
    lo, hi = tree.bounds
    volume = math.prod(max(b - a, voxel) for a, b in zip(lo, hi))
    half_angle = None if view.fov is None else math.radians(view.fov) / 2
    if half_angle is None:
        view_height = tree.diagonal / view.zoom
    else:  # the view's height at the box's centre (Camera.orbit's distance)
        distance = 0.5 * tree.diagonal / math.sin(half_angle) / view.zoom
        view_height = 2 * distance * math.tan(half_angle)
    pixel = view_height / view.height
    return int(min(longest, volume / (pixel * pixel * dt)))


def check_samples(view: View, tree, limits: Limits) -> int:
    """``view``'s estimated samples, or a SampleBudgetError when they exceed the limit."""
    samples = estimated_samples(view, tree)
    if samples > limits.max_samples:
        raise SampleBudgetError(
            f"w, h, step: a {view.width} x {view.height} frame at step {view.step:g} would take about "
            f"{_count(samples)} samples; the limit is {_count(limits.max_samples)} samples a frame (max_samples): "
            f"ask for a smaller image, a larger step or a lower zoom", samples, limits.max_samples)
    return samples


def _count(n: int) -> str:
    for unit, size in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if n >= size:
            return f"{n / size:.3g}{unit}"
    return str(n)


def check_known(params: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; known: {', '.join(allowed)}")
