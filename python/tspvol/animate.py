"""Animations: frames over a range of steps written as an MP4 or GIF, optionally orbiting the
camera, with a colour bar, the step (and physical time) and an axes triad burnt in
(:mod:`tspvol.annotate`), and one row of statistics per frame in a CSV file beside the movie.

>>> import tspvol
>>> from tspvol.animate import animate
>>> tree = tspvol.build(tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=4), brick=16, progress=False)
>>> movie = animate(tspvol.Renderer(tree, 64, 48), "/tmp/tspvol-doctest.gif", temporal_tol=0.01)
>>> movie.frames, movie.width, movie.height
(4, 64, 48)

The movie has exactly the rendered frame size (:mod:`tspvol.movie`: MP4 with
``macro_block_size=1``, yuv420p when both sides are even and yuv444p otherwise; a GIF stores
two identical consecutive frames once, with their durations summed).
"""

from __future__ import annotations

import csv
import math
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .annotate import Annotation, burn_in
from .camera import Camera
from .errors import InputTypeError, ParameterError, StepOutOfRangeError
from .movie import MOVIE_FORMATS, MovieWriter, check_movie_path
from .render import Frame, Renderer

__all__ = ["animate", "Animation", "parse_steps", "orbit_camera", "stats_path_for", "burn_in", "MOVIE_FORMATS",
           "STATS_COLUMNS"]

STATS_COLUMNS = (
    "frame", "step", "time", "orbit_deg", "ms", "traverse_ms", "render_ms", "composite_ms",
    "items_mean", "items_data", "items_skipped", "images_reused", "images_rendered",
    "bricks_loaded", "bytes_read", "samples", "predicted_psnr",
)


@dataclass
class Animation:
    """What :func:`animate` wrote."""

    path: Path
    stats_path: Path | None
    frames: int
    width: int
    height: int
    fps: float
    rows: list[dict[str, Any]] = field(repr=False, default_factory=list)

    @property
    def render_s(self) -> float:
        """Seconds spent rendering (the sum of the frames' ``ms``)."""
        return sum(r["ms"] for r in self.rows) / 1000.0


# ----------------------------------------------------------------------------- steps and camera
def parse_steps(text: str, steps: int) -> range:
    """Steps written as Python slices over ``[0, steps)``: ``"0:30"`` (steps 0 to 29),
    ``"5:"``, ``":10"``, ``"0:30:2"``, ``":"``; a single ``"7"`` is that step alone."""
    if not isinstance(text, str):
        raise InputTypeError(f"steps must be a string such as '0:30', got {text!r}")
    parts = [p.strip() for p in text.split(":")]
    try:
        numbers = [None if p == "" else int(p) for p in parts]
    except ValueError:
        numbers = None
    if numbers is None or not 1 <= len(numbers) <= 3:
        raise ParameterError(f"steps: expected START:STOP[:STRIDE] such as '0:30', or one step, got {text!r}")
    if len(numbers) == 1:
        if numbers[0] is None:
            raise ParameterError(f"steps: expected START:STOP[:STRIDE] such as '0:30', got {text!r}")
        numbers = [numbers[0], numbers[0] + 1]
    start, stop = (0 if numbers[0] is None else numbers[0]), (steps if numbers[1] is None else numbers[1])
    stride = 1 if len(numbers) < 3 or numbers[2] is None else numbers[2]
    if stride < 1:
        raise ParameterError(f"steps: the stride must be >= 1, got {stride}")
    if not 0 <= start < steps or not start < stop <= steps:
        raise StepOutOfRangeError(
            f"steps {text!r} are out of range: the series has steps 0 to {steps - 1} (STOP is exclusive, at most {steps})")
    return range(start, stop, stride)


def orbit_camera(camera: Camera, degrees: float) -> Camera:
    """``camera`` turned by ``degrees`` about the vertical (+y) axis through its look-at point:
    for a camera from :meth:`Camera.orbit` the same as adding ``degrees`` to its azimuth."""
    angle = math.radians(degrees)
    c, s = math.cos(angle), math.sin(angle)

    def turn(v):
        x, y, z = v
        return (x * c + z * s, y, -x * s + z * c)

    offset = tuple(p - q for p, q in zip(camera.position, camera.look_at))
    position = tuple(a + b for a, b in zip(turn(offset), camera.look_at))
    return Camera(position, camera.look_at, turn(camera.up), fov=camera.fov, height=camera.height)


def stats_path_for(movie: str | os.PathLike) -> Path:
    """The statistics CSV beside a movie: ``out.mp4`` -> ``out.stats.csv``."""
    p = Path(movie)
    return p.with_name(p.stem + ".stats.csv")


# The command line checks the movie's name before it builds a tree.
_check_movie_path = check_movie_path


# ----------------------------------------------------------------------------- the animation

def animate(
    renderer: Renderer,
    path: str | os.PathLike,
    steps: Iterable[int] | str | None = None,
    *,
    spatial_tol: float = 0.0,
    temporal_tol: float = 0.0,
    quality: dict | None = None,
    orbit: float | None = None,
    fps: float = 10.0,
    colorbar: bool = True,
    label: bool = True,
    axes: bool = True,
    times: Sequence[float] | None = None,
    name: str | None = None,
    units: str | None = None,
    stats: bool | str | os.PathLike = True,
    progress: bool = False,
    reference: bool = False,
) -> Animation:
    """Renders ``steps`` (default: every step; a string such as ``"0:30"`` is read by
    :func:`parse_steps`) with ``renderer`` and writes the movie ``path`` (``.mp4`` or ``.gif``)
    at ``fps`` frames per second, each frame rendered with the tolerances and ``quality``, the
    other keywords of :meth:`Renderer.render` (``error``, ``target_psnr``, ``target_ms``).

    ``orbit`` turns the camera by that many degrees about the vertical axis over the movie
    (frame i of n at ``orbit * i / n``, so 360 loops without a repeated frame); the renderer's
    camera is restored afterwards. ``colorbar``, ``label`` and ``axes`` burn in the colour bar
    (titled with ``name`` and ``units``), the step (with ``times[t]``, the physical time) and
    the axes triad, laid out as :mod:`tspvol.annotate` says; ``times``, ``name`` and ``units``
    default to the tree's (:attr:`Tree.times`, its metadata). ``stats`` True writes one row per
    frame to :func:`stats_path_for` ``(path)``, a path writes it there, False writes none.
    ``reference`` renders every frame with the reference renderer (no tree) instead.
    """
    path = check_movie_path(path)
    if not isinstance(renderer, Renderer):
        raise InputTypeError(f"renderer must be a tspvol.Renderer, got {type(renderer).__name__}")
    total = renderer.tree.steps
    if steps is None:
        steps = range(total)
    elif isinstance(steps, str):
        steps = parse_steps(steps, total)
    steps = list(steps)
    for t in steps:
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise InputTypeError(f"steps must be integers, got {t!r}")
        if not 0 <= t < total:
            raise StepOutOfRangeError(f"step {t} is out of range: the series has steps 0 to {total - 1}")
    if not steps:
        raise ParameterError("steps: no steps to animate")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 240:
        raise ParameterError(f"fps must be a number in (0, 240], got {fps!r}")
    if orbit is not None and (isinstance(orbit, bool) or not isinstance(orbit, (int, float)) or not math.isfinite(orbit)):
        raise ParameterError(f"orbit must be a finite number of degrees, got {orbit!r}")
    if times is None:
        times = renderer.tree.times
    if times is not None and len(times) != total:
        raise ParameterError(f"times: {len(times)} values for a series of {total} steps")
    stats_path = None if stats is False else (stats_path_for(path) if stats is True else Path(stats))
    if stats_path is not None and stats_path.resolve() == path.resolve():
        raise ParameterError("the statistics CSV cannot be the movie itself")

    width, height = renderer.size
    labels = Annotation.for_renderer(renderer, colorbar=colorbar, label=label, axes=axes, times=times,
                                     name=name, units=units)
    camera = renderer.camera
    writer = MovieWriter(path, float(fps), width, height)
    rows: list[dict[str, Any]] = []
    bar = _bar(len(steps), progress)
    angles = [0.0 if not orbit else orbit * i / len(steps) for i in range(len(steps))]
    cameras = [orbit_camera(camera, d) for d in angles] if orbit else None
    # On a cluster the steps go out in contiguous ranges, one per worker (Renderer.iter_time).
    clustered = renderer.client is not None and not reference
    rendered = renderer._frames(steps, spatial_tol, temporal_tol, cameras, quality) if clustered else None
    try:
        for i, t in enumerate(steps):
            degrees = angles[i]
            if clustered:
                frame = next(rendered)
            else:
                if orbit:
                    renderer.camera = cameras[i]
                if reference:
                    frame = renderer.render_reference(int(t))
                else:
                    frame = renderer.render(int(t), spatial_tol, temporal_tol, **(quality or {}))
            writer.append(labels.draw(frame.to_uint8(), frame.t, camera if cameras is None else cameras[i]))
            rows.append(_row(i, frame, degrees, times))
            if bar is not None:
                bar.update(1)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    finally:
        if rendered is not None:
            rendered.close()
        if bar is not None:
            bar.close()
        if orbit and not clustered:
            renderer.camera = camera
    if stats_path is not None:
        _write_stats(stats_path, rows)
    return Animation(path, stats_path, len(rows), width, height, float(fps), rows)


def _bar(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    from .tree import progress_pace

    return tqdm(total=total, desc="animating", unit="frame", **progress_pace())


def _row(i: int, frame: Frame, degrees: float, times) -> dict[str, Any]:
    s = frame.stats
    row = {"frame": i, "step": frame.t, "time": "" if times is None else times[frame.t], "orbit_deg": round(degrees, 6)}
    for k in STATS_COLUMNS[4:]:
        row[k] = s.get(k, 0)
    return row


def _write_stats(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}-{secrets.token_hex(4)}")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=STATS_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)
