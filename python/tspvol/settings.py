"""Render settings: everything that decides a frame's pixels, as one frozen, picklable value.

A :class:`RenderSettings` is written down once (its types checked here, its values by the core,
which gives the errors) and handed whole to a :class:`tspvol.Renderer`: ``Renderer(tree,
settings)`` or ``renderer.settings = settings`` apply every change at once. The command line,
the viewer, the demo and the benchmarks all describe their frames with it, and the defaults
they share are the constants below.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


from . import _core
from ._checks import flag, integer, real, reals
from ._defaults import (
    DEFAULT_AZIMUTH,
    DEFAULT_BACKGROUND,
    DEFAULT_ELEVATION,
    DEFAULT_HEIGHT,
    DEFAULT_STEP,
    DEFAULT_TERMINATION,
    DEFAULT_WIDTH,
    DEFAULT_ZOOM,
)
from .camera import Camera
from .errors import InputTypeError, ParameterError
from .transfer import TransferFunction

__all__ = [
    "RenderSettings",
    "DEFAULT_WIDTH",
    "DEFAULT_HEIGHT",
    "DEFAULT_AZIMUTH",
    "DEFAULT_ELEVATION",
    "DEFAULT_ZOOM",
    "DEFAULT_STEP",
    "DEFAULT_TERMINATION",
    "DEFAULT_BACKGROUND",
    "MODES",
]

#: Rendering modes: front-to-back compositing, or maximum intensity projection.
MODES = ("composite", "mip")


def _colour(value: Any, what: str) -> tuple[float, float, float]:
    c = reals(value, 3, what, "(r, g, b)")
    if not all(0.0 <= v <= 1.0 for v in c):
        raise ParameterError(f"{what} must be three values in [0, 1], got {value!r}")
    return c  # type: ignore[return-value]


@dataclass(frozen=True)
class RenderSettings:
    """Every setting of a frame: image size in pixels, camera (None: ``Camera.orbit`` of the
    tree with the default azimuth and elevation), transfer function (None: the default chosen
    from the data), sample ``step`` in voxel lengths (the smallest voxel spacing; 0.5 takes two
    samples per voxel whatever the units of the data), gradient ``shading``, the ``background``
    the frame is shown over, the accumulated opacity at which a ray stops (``termination``) and
    the ``mode``: ``"composite"`` (front-to-back compositing) or ``"mip"`` (maximum intensity
    projection: the largest value along each ray, coloured by the colour map, opaque where the
    opacity function is above zero there).

    Frozen and picklable; :meth:`replace` gives a copy with some fields changed.
    """

    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    camera: Camera | None = None
    transfer_function: TransferFunction | None = None
    step: float = DEFAULT_STEP
    shading: bool = False
    background: tuple[float, float, float] = DEFAULT_BACKGROUND
    termination: float = DEFAULT_TERMINATION
    mode: str = "composite"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "width", integer(self.width, "width"))
        set_(self, "height", integer(self.height, "height"))
        if self.camera is not None and not isinstance(self.camera, Camera):
            raise InputTypeError(f"camera must be a tspvol.Camera or None, got {type(self.camera).__name__}")
        if self.transfer_function is not None and not isinstance(self.transfer_function, TransferFunction):
            raise InputTypeError(
                f"transfer_function must be a tspvol.TransferFunction or None, got {type(self.transfer_function).__name__}")
        set_(self, "step", real(self.step, "step"))
        set_(self, "shading", flag(self.shading, "shading"))
        set_(self, "background", _colour(self.background, "background"))
        set_(self, "termination", real(self.termination, "termination"))
        if not isinstance(self.mode, str):
            raise InputTypeError(f"mode must be 'composite' or 'mip', got {self.mode!r}")
        _core.check_settings(self)

    def replace(self, **changes: Any) -> "RenderSettings":
        """A copy with ``changes`` applied (and checked)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise InputTypeError(f"RenderSettings has no setting {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def resolve(self, tree) -> "RenderSettings":
        """These settings with the camera and transfer function chosen for ``tree`` where they
        are left out."""
        camera = self.camera if self.camera is not None else Camera.orbit(tree)
        tf = (self.transfer_function if self.transfer_function is not None else TransferFunction()).resolve(tree)
        if camera is self.camera and tf is self.transfer_function:
            return self
        return dataclasses.replace(self, camera=camera, transfer_function=tf)
