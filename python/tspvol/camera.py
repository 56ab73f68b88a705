"""Cameras: orthographic (``fov=None``) or perspective (vertical field of view in degrees)."""

from __future__ import annotations

from dataclasses import dataclass

from . import _core
from ._checks import real, reals
from ._defaults import DEFAULT_AZIMUTH, DEFAULT_ELEVATION, DEFAULT_ZOOM
from .errors import InputTypeError

__all__ = ["Camera"]


@dataclass(frozen=True)
class Camera:
    """A camera in world units (voxel (i, j, k) at ``origin + (i, j, k) * spacing``).

    ``fov=None`` is orthographic with a view ``height`` in world units (None frames the volume
    with the box's diagonal); otherwise ``fov`` is the vertical field of view in degrees. Image x
    points along forward x up, row 0 is the top.
    """

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float | None = None
    height: float | None = None

    def __post_init__(self) -> None:
        for name in ("position", "look_at", "up"):
            object.__setattr__(self, name, reals(getattr(self, name), 3, f"camera {name}"))
        for name in ("fov", "height"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, real(v, f"camera {name}"))
        _core.check_camera(self)

    @property
    def perspective(self) -> bool:
        return self.fov is not None

    @classmethod
    def orbit(cls, tree, azimuth: float = DEFAULT_AZIMUTH, elevation: float = DEFAULT_ELEVATION,
              zoom: float = DEFAULT_ZOOM, fov: float | None = None) -> "Camera":
        """A camera framing the whole volume of ``tree``, looking at the grid's centre from the
        direction (cos(el) sin(az), sin(el), cos(el) cos(az)); azimuth 0 is on the +z side."""
        core = getattr(tree, "_core", None)
        if core is None:
            raise InputTypeError(f"Camera.orbit needs a tspvol.Tree, got {type(tree).__name__}")
        position, look_at, up, height = core.orbit(
            real(azimuth, "azimuth"), real(elevation, "elevation"), real(zoom, "zoom"),
            None if fov is None else real(fov, "fov"))
        return cls(tuple(position), tuple(look_at), tuple(up), fov=fov, height=height)
