"""The renderer and its frames."""

from __future__ import annotations

import math
import numbers
import warnings
from typing import Any, Iterable, Iterator

import numpy as np

from . import _core
from ._checks import flag, real
from ._units import parse_bytes
from .camera import Camera
from .errors import InputTypeError, ParameterError
from .settings import RenderSettings
from .transfer import TransferFunction
from .tree import Tree, _error_kind, _step, _tolerance

__all__ = ["Renderer", "Frame", "DEFAULT_MEMORY_BUDGET"]

#: Bytes a renderer may cache (bricks and partial images together) when not told otherwise.
DEFAULT_MEMORY_BUDGET: int = _core.DEFAULT_MEMORY_BUDGET


class Frame:
    """One rendered image at one step.

    ``image`` is ``(height, width, 4)`` float32 RGBA of the volume alone, straight alpha (alpha
    is the accumulated opacity); ``stats`` holds what the frame cost. The background is applied
    only by :meth:`rgb`, :meth:`save` and notebook display.
    """

    def __init__(self, image: np.ndarray, stats: dict, t: int, background=(0.0, 0.0, 0.0), **info):
        self.image = image
        self.stats = dict(stats)
        self.t = t
        self.background = tuple(float(c) for c in background)
        self.info = info

    @property
    def width(self) -> int:
        return self.image.shape[1]

    @property
    def height(self) -> int:
        return self.image.shape[0]

    def rgb(self, background=None) -> np.ndarray:
        """``(height, width, 3)`` float32 colour over the background."""
        bg = np.asarray(self.background if background is None else background, dtype=np.float32)
        alpha = self.image[..., 3:4]
        return self.image[..., :3] * alpha + bg * (1.0 - alpha)

    def to_uint8(self, background=None) -> np.ndarray:
        return np.clip(np.rint(self.rgb(background) * 255.0), 0, 255).astype(np.uint8)

    #: Image formats ``save`` writes, by file extension.
    FORMATS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")

    def save(self, path, background=None) -> None:
        """Writes the frame over its background as 8-bit RGB, in the format of the path's
        extension (PNG, JPEG, TIFF, BMP or WebP)."""
        import os

        import imageio.v3 as iio

        ext = os.path.splitext(os.fspath(path))[1].lower()
        if ext not in self.FORMATS:
            raise ParameterError(f"cannot save a frame as {ext or 'a file without extension'!r}; use one of {', '.join(self.FORMATS)}")
        iio.imwrite(path, self.to_uint8(background), extension=ext)

    def _repr_png_(self) -> bytes:
        import imageio.v3 as iio

        return iio.imwrite("<bytes>", self.to_uint8(), extension=".png")

    def __repr__(self) -> str:
        s = self.stats
        return (
            f"<tspvol.Frame t={self.t} {self.width}x{self.height} {s.get('ms', 0):.1f} ms "
            f"items mean/data/skipped={s.get('items_mean', 0)}/{s.get('items_data', 0)}/{s.get('items_skipped', 0)} "
            f"reused={s.get('images_reused', 0)}>"
        )


#: The value of a keyword argument left out (None is a value of some: camera=None is the default).
_UNSET: Any = object()


class Renderer:
    """Renders frames of a :class:`Tree` with the TSP algorithm (and, for comparison, with the
    plain reference ray march).

    The frame is described by one :class:`RenderSettings`: ``Renderer(tree, settings)``, or the
    settings' fields as keyword arguments (``Renderer(tree, 300, 300, camera, tf)``), or both
    (the keywords then change the given settings). ``renderer.settings = s`` replaces them all at
    once; the properties ``camera``, ``transfer_function``, ``size``, ``step``, ``shading`` and
    ``background`` change one field the same way. Changing a setting that alters pixels drops
    the reusable partial images.

    Partial images and bricks are cached under one byte budget (``memory_budget``, bytes or a
    string such as ``"512MB"``; None = ``DEFAULT_MEMORY_BUDGET``, 512 MiB). Rendering step t+1
    after step t reuses every cached partial image whose time span covers t+1. ``prefetch``
    (default: on for trees read from a store) reads the bricks of the next and previous steps
    on a background thread while a frame is shown.

    ``client`` (a ``dask.distributed.Client`` or a scheduler address) renders on a cluster
    (:mod:`tspvol.distributed.render`): each worker owns whole subtrees of the octree and keeps
    its own renderer, bricks and partial images for them (``memory_budget`` and ``threads`` are
    then each worker's), frames are composited here from one partial image per run of items,
    and ``iter_time`` gives each worker a contiguous range of steps. The tree must be a store
    every worker reaches. Frames are the local renderer's (to 1e-6 at tolerance 0, the same items
    at any tolerance); ``stats`` are summed over the workers, with ``workers`` (per worker: ``ms``,
    ``bytes_sent``) and ``bytes_sent``.
    """

    def __init__(
        self,
        tree: Tree,
        width: int | RenderSettings = _UNSET,
        height: int = _UNSET,
        camera: Camera | None = _UNSET,
        transfer_function: TransferFunction | None = _UNSET,
        step: float = _UNSET,
        shading: bool = _UNSET,
        background=_UNSET,
        memory_budget: int | str | None = None,
        mode: str = _UNSET,
        *,
        settings: RenderSettings | None = None,
        termination: float = _UNSET,
        threads: int | None = None,
        prefetch: bool | None = None,
        client: Any = None,
    ):
        if not isinstance(tree, Tree):
            raise InputTypeError(f"tree must be a tspvol.Tree, got {type(tree).__name__}")
        if isinstance(width, RenderSettings):
            if settings is not None:
                raise InputTypeError("settings given twice: as the second argument and as settings=")
            settings, width = width, _UNSET
        if settings is not None and not isinstance(settings, RenderSettings):
            raise InputTypeError(f"settings must be a tspvol.RenderSettings, got {type(settings).__name__}")
        given = dict(width=width, height=height, camera=camera, transfer_function=transfer_function, step=step,
                     shading=shading, background=background, mode=mode, termination=termination)
        changes = {k: v for k, v in given.items() if v is not _UNSET}
        base = settings if settings is not None else RenderSettings()
        chosen = base.replace(**changes) if changes else base
        self._tree = tree
        self._settings = chosen.resolve(tree)
        flat = [axis for axis, n in zip("zyx", tree.shape[1:]) if n < 2]
        if flat:
            # DESIGN.md's volume runs from the first voxel centre to the last: none of it along
            # an axis of one voxel.
            warnings.warn(f"the grid has one voxel along {' and '.join(flat)}: the volume between its first and "
                          "last voxel centres has no thickness there, so rays take no samples and frames are "
                          "empty", UserWarning, stacklevel=2)
        budget = DEFAULT_MEMORY_BUDGET if memory_budget is None else parse_bytes(memory_budget)
        if budget > 2**62:
            raise ParameterError(f"memory_budget of {budget} bytes is beyond any machine")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1):
            raise ParameterError(f"threads must be a positive integer or None, got {threads!r}")
        if prefetch is None:
            prefetch = tree.path is not None and client is None
        self._cluster = None
        self._budget, self._threads = budget, None if threads is None else int(threads)
        if client is not None:
            from .distributed.render import ClusterRenderer

            # Here only the reference renderer and the compositing of the workers' images run.
            self._core = _core.CoreRenderer(tree._core, self._settings, 0, self._threads, False)
            self._cluster = ClusterRenderer(tree, self._settings, client, budget, self._threads)
        else:
            self._core = _core.CoreRenderer(tree._core, self._settings, budget, self._threads, bool(prefetch))

    @property
    def client(self):
        """The ``dask.distributed.Client`` frames are rendered with (None: this process)."""
        return None if self._cluster is None else self._cluster.client

    # -- settings ---------------------------------------------------------------------------
    @property
    def settings(self) -> RenderSettings:
        """Every setting of the frames, with the camera and transfer function as chosen for
        the tree."""
        return self._settings

    @settings.setter
    def settings(self, settings: RenderSettings) -> None:
        if not isinstance(settings, RenderSettings):
            raise InputTypeError(f"settings must be a tspvol.RenderSettings, got {type(settings).__name__}")
        resolved = settings.resolve(self._tree)
        self._core.set_settings(resolved)  # checks everything first, then applies it all
        if self._cluster is not None:
            self._cluster.set_settings(resolved)  # once to every worker
        self._settings = resolved

    def _change(self, **changes) -> None:
        self.settings = self._settings.replace(**changes)

    @property
    def tree(self) -> Tree:
        return self._tree

    @property
    def camera(self) -> Camera:
        return self._settings.camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise InputTypeError(f"camera must be a tspvol.Camera, got {type(camera).__name__}")
        self._change(camera=camera)

    @property
    def transfer_function(self) -> TransferFunction:
        return self._settings.transfer_function

    @transfer_function.setter
    def transfer_function(self, tf: TransferFunction) -> None:
        if not isinstance(tf, TransferFunction):
            raise InputTypeError(f"transfer_function must be a tspvol.TransferFunction, got {type(tf).__name__}")
        self._change(transfer_function=tf)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self._settings.width, self._settings.height

    @size.setter
    def size(self, wh: tuple[int, int]) -> None:
        if isinstance(wh, (str, bytes)) or not hasattr(wh, "__len__") or len(wh) != 2:
            raise InputTypeError(f"size must be (width, height), got {wh!r}")
        w, h = wh
        self._change(width=w, height=h)

    @property
    def width(self) -> int:
        return self._settings.width

    @property
    def height(self) -> int:
        return self._settings.height

    @property
    def step(self) -> float:
        """Sample step along rays."""
        return self._settings.step

    @step.setter
    def step(self, step: float) -> None:
        self._change(step=step)

    @property
    def shading(self) -> bool:
        return self._settings.shading

    @shading.setter
    def shading(self, on: bool) -> None:
        self._change(shading=on)

    @property
    def background(self) -> tuple[float, float, float]:
        """The colour frames are shown and saved over (the image itself has straight alpha)."""
        return self._settings.background

    @background.setter
    def background(self, colour) -> None:
        self._change(background=colour)

    @property
    def prefetch(self) -> bool:
        """Whether a background thread reads the bricks of the neighbouring steps (t + 1 and
        t - 1 at the last frame's tolerances) while a frame is shown. On by default for trees
        read from a store."""
        return self._core.prefetch

    @prefetch.setter
    def prefetch(self, on: bool) -> None:
        self._core.prefetch = bool(on)

    @property
    def bricks_prefetched(self) -> int:
        """Bricks read ahead so far."""
        return self._core.bricks_prefetched

    @property
    def threads(self) -> int:
        """Threads a frame is rendered with."""
        return self._core.threads()

    @property
    def cache_usage(self) -> dict[str, int]:
        """Bytes used and allowed by the cache, and its entry count (summed over the workers of
        a cluster)."""
        used, budget, entries = (self._cluster or self._core).cache_usage()
        return {"bytes": used, "budget": budget, "entries": entries}

    def clear_cache(self) -> None:
        (self._cluster or self._core).clear_cache()

    def cancel(self) -> None:
        """Stops the frames this renderer is rendering now on other threads (of this process):
        each raises KeyboardInterrupt within a few rays and keeps nothing half-made in the
        cache; the renderer renders on as before. (Ctrl-C stops a frame the same way.)"""
        self._core.cancel()

    # -- rendering --------------------------------------------------------------------------
    def render(self, t: int, spatial_tol: float = 0.0, temporal_tol: float = 0.0, *, error: str = "data",
               target_psnr: float | None = None, target_ms: float | None = None, measure: bool = False) -> Frame:
        """The frame at step ``t``.

        With tolerances (0 and 0 render the exact image), the traversal of DESIGN.md compares
        them with the build's statistics (``error="data"``, the tree's metric) or with the
        colour errors under this renderer's transfer function (``error="colour"``: RMS
        premultiplied RGBA per unit length, see :meth:`Tree.colour_errors`).

        With a target instead, each part of the volume is drawn as its data, its mean or a
        cached image of an earlier step, chosen from the colour errors and the screen
        footprints: ``target_psnr`` (dB) the cheapest frame whose predicted PSNR against the
        exact frame is at least that (``inf``: the exact frame), ``target_ms`` the best
        predicted quality the time budget allows (from the costs measured on earlier frames).
        Both need a tree with value summaries (a store of format version 2) and
        ``mode="composite"``.

        ``frame.stats["predicted_psnr"]`` is the predicted PSNR (dB) of frames that ask for
        colour errors (a target, or ``error="colour"``; NaN for tolerances against the data,
        a version 1 store, or MIP); with ``measure=True`` the reference frame is
        rendered too and ``frame.stats["measured_psnr"]`` is the PSNR against it (over black,
        as :func:`tspvol.quality.psnr`)."""
        ts = _tolerance(spatial_tol, "spatial_tol")
        tt = _tolerance(temporal_tol, "temporal_tol")
        colour = _error_kind(error) == "colour"
        psnr, ms = _targets(target_psnr, target_ms, ts, tt)
        if self._cluster is not None:
            _cluster_quality(colour, psnr, ms)
            step = _step(t)
            if not 0 <= step < self._tree.steps:  # the core's own error, before any worker is asked
                self._core.render(step, ts, tt)
            image, stats = self._cluster.render(step, ts, tt, self._core.composite)
        else:
            image, stats = self._core.render(_step(t), ts, tt, colour, psnr, ms)
        frame = Frame(image, stats, int(t), self.background, spatial_tol=ts, temporal_tol=tt, error=error,
                      target_psnr=psnr, target_ms=ms)
        if flag(measure, "measure"):
            from .quality import over_black, psnr as psnr_of

            reference = self.render_reference(t)
            frame.stats["measured_psnr"] = psnr_of(over_black(reference), over_black(frame))
            frame.stats["reference_ms"] = reference.stats["ms"]
        return frame

    def render_reference(self, t: int) -> Frame:
        """The frame at step ``t`` from the reference renderer: one plain ray march through the
        whole grid, no tree, bricks, cache or partial images."""
        image, stats = self._core.render_reference(_step(t))
        return Frame(image, stats, int(t), self.background, reference=True)

    def iter_time(self, steps: Iterable[int] | None = None, spatial_tol: float = 0.0, temporal_tol: float = 0.0,
                  **quality) -> Iterator[Frame]:
        """Frames over ``steps`` (default: every step), reusing cached partial images;
        ``quality`` takes :meth:`render`'s keywords (``error``, ``target_psnr``,
        ``target_ms``, ``measure``)."""
        if steps is None:
            steps = range(self._tree.steps)
        elif isinstance(steps, (str, bytes)) or not hasattr(steps, "__iter__"):
            raise InputTypeError(f"steps must be an iterable of step numbers or None, got {steps!r}")
        unknown = set(quality) - {"error", "target_psnr", "target_ms", "measure"}
        if unknown:
            raise InputTypeError(f"iter_time() got unexpected keyword arguments {sorted(unknown)}")
        ts = _tolerance(spatial_tol, "spatial_tol")
        tt = _tolerance(temporal_tol, "temporal_tol")
        _error_kind(quality.get("error", "data"))
        _targets(quality.get("target_psnr"), quality.get("target_ms"), ts, tt)
        return self._frames(steps, spatial_tol, temporal_tol, quality=quality)

    def _frames(self, steps, spatial_tol, temporal_tol, cameras=None, quality=None) -> Iterator[Frame]:
        """Frames over ``steps`` (``quality``: :meth:`render`'s keywords); on a cluster,
        contiguous ranges of the steps per worker (``cameras``, when given, is each frame's
        camera)."""
        quality = quality or {}
        if self._cluster is None:
            for i, t in enumerate(steps):
                if cameras is not None:
                    self.camera = cameras[i]
                yield self.render(t, spatial_tol, temporal_tol, **quality)
            return
        from .distributed.render import frames

        ts = _tolerance(spatial_tol, "spatial_tol")
        tt = _tolerance(temporal_tol, "temporal_tol")
        psnr, ms = _targets(quality.get("target_psnr"), quality.get("target_ms"), ts, tt)
        _cluster_quality(_error_kind(quality.get("error", "data")) == "colour", psnr, ms)
        steps = [_step(t) for t in steps]
        for t in steps:
            if not 0 <= t < self._tree.steps:
                self._core.render(t, spatial_tol, temporal_tol)  # the core's error
        for t, image, stats in frames(self._tree, self._settings, self._cluster.client, steps, spatial_tol,
                                      temporal_tol, self._budget, self._threads, cameras):
            yield Frame(image, stats, t, self.background, spatial_tol=spatial_tol, temporal_tol=temporal_tol)


def _cluster_quality(colour: bool, psnr: float | None, ms: float | None) -> None:
    """Refuses what a renderer on a cluster does not do: colour errors and quality targets
    (its workers traverse with the build's statistics)."""
    if colour or psnr is not None or ms is not None:
        raise ParameterError("a renderer on a cluster compares tolerances with the build's statistics "
                             "(error=\"data\"); colour errors and quality targets need a local renderer")


def _targets(target_psnr: Any, target_ms: Any, ts: float, tt: float) -> tuple[float | None, float | None]:
    """The targets, checked: each None or a number (a PSNR above 0 dB, inf for the exact frame;
    a time above 0), not both, and not beside tolerances."""
    psnr = None if target_psnr is None else real(target_psnr, "target_psnr")
    ms = None if target_ms is None else real(target_ms, "target_ms")
    if psnr is not None and not psnr > 0:
        raise ParameterError(f"target_psnr must be a PSNR in dB above 0 (inf: the exact frame), got {psnr}")
    if ms is not None and not (0 < ms < math.inf):
        raise ParameterError(f"target_ms must be a time in milliseconds above 0, got {ms}")
    if psnr is not None and ms is not None:
        raise ParameterError("give target_psnr or target_ms, not both")
    if (psnr is not None or ms is not None) and (ts != 0 or tt != 0):
        raise ParameterError("give tolerances (spatial_tol, temporal_tol) or a target (target_psnr, target_ms), not both")
    return psnr, ms
