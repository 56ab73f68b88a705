"""Cameras: orthographic (``fov=None``) or perspective (vertical field of view in degrees)."""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

from . import _core
from ._defaults import DEFAULT_AZIMUTH, DEFAULT_ELEVATION, DEFAULT_ZOOM
from .errors import InputTypeError

__all__ = ["Camera"]


def _vec(value: Any, what: str) -> tuple[float, float, float]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise InputTypeError(f"camera {what} must be three numbers, got {value!r}")
    v = tuple(value)
    if len(v) != 3 or any(isinstance(x, bool) or not isinstance(x, numbers.Real) for x in v):
        raise InputTypeError(f"camera {what} must be three numbers, got {value!r}")
    return tuple(float(x) for x in v)  # type: ignore[return-value]


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{what} must be a number, got {value!r}")
    return float(value)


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
        object.__setattr__(self, "position", _vec(self.position, "position"))
        object.__setattr__(self, "look_at", _vec(self.look_at, "look_at"))
        object.__setattr__(self, "up", _vec(self.up, "up"))
        for name in ("fov", "height"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _number(v, f"camera {name}"))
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
            _number(azimuth, "azimuth"), _number(elevation, "elevation"), _number(zoom, "zoom"),
            None if fov is None else _number(fov, "fov"))
        return cls(tuple(position), tuple(look_at), tuple(up), fov=fov, height=height)
