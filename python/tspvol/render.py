"""The renderer and its frames."""

from __future__ import annotations

import math
import numbers
from typing import Any, Iterable, Iterator

import numpy as np

from . import _core
from ._units import parse_bytes
from .camera import Camera
from .errors import InputTypeError, ParameterError
from .transfer import TransferFunction
from .tree import Tree, _step, _tolerance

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


#: Largest image side the renderer accepts.
MAX_IMAGE_SIDE = 16384


def _size(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{what} must be an integer number of pixels, got {value!r}")
    if not 1 <= value <= MAX_IMAGE_SIDE:
        raise ParameterError(f"image size: {what} must be 1 to {MAX_IMAGE_SIDE} pixels, got {value}")
    return int(value)


class Renderer:
    """Renders frames of a :class:`Tree` with the TSP algorithm (and, for comparison, with the
    plain reference ray march).

    Partial images and bricks are cached under one byte budget (``memory_budget``, bytes or a
    string such as ``"512MB"``; None = ``DEFAULT_MEMORY_BUDGET``, 512 MiB). Rendering step t+1
    after step t reuses every cached partial image whose time span covers t+1. Changing a
    setting that alters pixels (camera, size, transfer function, step, shading) drops the
    reusable images. ``prefetch`` (default: on for trees read from a store) reads the bricks of
    the next and previous steps on a background thread while a frame is shown.
    """

    def __init__(
        self,
        tree: Tree,
        width: int = 512,
        height: int = 512,
        camera: Camera | None = None,
        transfer_function: TransferFunction | None = None,
        step: float = 0.5,
        shading: bool = False,
        background=(0.0, 0.0, 0.0),
        memory_budget: int | str | None = None,
        *,
        threads: int | None = None,
        termination: float = _core.DEFAULT_TERMINATION,
        prefetch: bool | None = None,
    ):
        if not isinstance(tree, Tree):
            raise InputTypeError(f"tree must be a tspvol.Tree, got {type(tree).__name__}")
        self._tree = tree
        self._width = _size(width, "width")
        self._height = _size(height, "height")
        self._camera = self._check_camera(camera if camera is not None else Camera.orbit(tree))
        self._tf = self._check_tf(transfer_function if transfer_function is not None else TransferFunction())
        self._step = _tolerance(step, "step")
        self._shading = bool(shading)
        self._termination = _tolerance(termination, "termination")
        self.background = self._check_background(background)
        budget = DEFAULT_MEMORY_BUDGET if memory_budget is None else parse_bytes(memory_budget)
        if budget > 2**62:
            raise ParameterError(f"memory_budget of {budget} bytes is beyond any machine")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1):
            raise ParameterError(f"threads must be a positive integer or None, got {threads!r}")
        if prefetch is None:
            prefetch = tree.path is not None
        self._core = _core.CoreRenderer(
            tree._core, self._settings(), budget, None if threads is None else int(threads), bool(prefetch)
        )

    # -- settings ---------------------------------------------------------------------------
    @staticmethod
    def _check_camera(camera: Any) -> Camera:
        if not isinstance(camera, Camera):
            raise InputTypeError(f"camera must be a tspvol.Camera, got {type(camera).__name__}")
        return camera

    @staticmethod
    def _check_tf(tf: Any) -> TransferFunction:
        if not isinstance(tf, TransferFunction):
            raise InputTypeError(f"transfer_function must be a tspvol.TransferFunction, got {type(tf).__name__}")
        return tf

    @staticmethod
    def _check_background(bg: Any) -> tuple[float, float, float]:
        try:
            c = tuple(float(v) for v in bg)
        except (TypeError, ValueError):
            raise InputTypeError(f"background must be an RGB triple, got {bg!r}") from None
        if len(c) != 3 or not all(0.0 <= v <= 1.0 for v in c):
            raise ParameterError(f"background must be three values in [0, 1], got {bg!r}")
        return c  # type: ignore[return-value]

    def _diagonal(self) -> float:
        t = self._tree
        _, nz, ny, nx = t.shape
        return math.sqrt(sum(((n - 1) * s) ** 2 for n, s in zip((nx, ny, nz), t.spacing)))

    def _settings(self) -> tuple:
        tf = self._tf
        opacity = tf.resolved_opacity(self._tree.value_range, self._diagonal())
        return (
            self._width, self._height, self._camera._core_args(), tf.table, tf.range, tf.scale,
            opacity, self._step, self._shading, self._termination,
        )

    def _apply(self, **changes) -> None:
        old = {k: getattr(self, "_" + k) for k in changes}
        for k, v in changes.items():
            setattr(self, "_" + k, v)
        try:
            self._core.set_settings(self._settings())
        except Exception:
            for k, v in old.items():
                setattr(self, "_" + k, v)
            raise

    @property
    def tree(self) -> Tree:
        return self._tree

    @property
    def camera(self) -> Camera:
        return self._camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        self._apply(camera=self._check_camera(camera))

    @property
    def transfer_function(self) -> TransferFunction:
        return self._tf

    @transfer_function.setter
    def transfer_function(self, tf: TransferFunction) -> None:
        self._apply(tf=self._check_tf(tf))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self._width, self._height

    @size.setter
    def size(self, wh: tuple[int, int]) -> None:
        w, h = wh
        self._apply(width=_size(w, "width"), height=_size(h, "height"))

    @property
    def width(self) -> int:
        return self._width

    @property
    def height(self) -> int:
        return self._height

    @property
    def step(self) -> float:
        """Sample step along rays, in world units."""
        return self._step

    @step.setter
    def step(self, step: float) -> None:
        self._apply(step=_tolerance(step, "step"))

    @property
    def shading(self) -> bool:
        return self._shading

    @shading.setter
    def shading(self, on: bool) -> None:
        self._apply(shading=bool(on))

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
        """Bytes used and allowed by the cache, and its entry count."""
        used, budget, entries = self._core.cache_usage()
        return {"bytes": used, "budget": budget, "entries": entries}

    def clear_cache(self) -> None:
        self._core.clear_cache()

    # -- rendering --------------------------------------------------------------------------
    def render(self, t: int, spatial_tol: float = 0.0, temporal_tol: float = 0.0) -> Frame:
        """The frame at step ``t`` with the given tolerances (0 and 0 render the exact image)."""
        ts = _tolerance(spatial_tol, "spatial_tol")
        tt = _tolerance(temporal_tol, "temporal_tol")
        image, stats = self._core.render(_step(t), ts, tt)
        return Frame(image, stats, int(t), self.background, spatial_tol=ts, temporal_tol=tt)

    def render_reference(self, t: int) -> Frame:
        """The frame at step ``t`` from the reference renderer: one plain ray march through the
        whole grid, no tree, bricks, cache or partial images."""
        image, stats = self._core.render_reference(_step(t))
        return Frame(image, stats, int(t), self.background, reference=True)

    def iter_time(self, steps: Iterable[int] | None = None, spatial_tol: float = 0.0, temporal_tol: float = 0.0) -> Iterator[Frame]:
        """Frames over ``steps`` (default: every step), reusing cached partial images."""
        for t in range(self._tree.steps) if steps is None else steps:
            yield self.render(t, spatial_tol, temporal_tol)
