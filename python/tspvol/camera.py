"""Cameras: orthographic (``fov=None``) or perspective (vertical field of view in degrees)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import CameraError, InputTypeError

__all__ = ["Camera"]


def _vec(value: Any, what: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise InputTypeError(f"camera {what} must be three numbers, got {value!r}") from None
    if len(v) != 3:
        raise InputTypeError(f"camera {what} must be three numbers, got {len(v)}")
    if not all(math.isfinite(x) for x in v):
        raise CameraError(f"camera {what} must be finite, got {v}")
    return v  # type: ignore[return-value]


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
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise InputTypeError(f"camera {name} must be a number or None, got {v!r}")
                object.__setattr__(self, name, float(v))
        if self.fov is not None and not (0.0 < self.fov < 180.0):
            raise CameraError(f"camera fov must be in (0, 180) degrees, got {self.fov}")
        if self.height is not None and not (math.isfinite(self.height) and self.height > 0):
            raise CameraError(f"camera height must be finite and > 0, got {self.height}")

    @property
    def perspective(self) -> bool:
        return self.fov is not None

    @classmethod
    def orbit(cls, tree, azimuth: float = 30.0, elevation: float = 20.0, zoom: float = 1.0, fov: float | None = None) -> "Camera":
        """A camera framing the whole volume of ``tree``, looking at the grid's centre from the
        direction (cos(el) sin(az), sin(el), cos(el) cos(az)); azimuth 0 is on the +z side."""
        core = getattr(tree, "_core", None)
        if core is None:
            raise InputTypeError(f"Camera.orbit needs a tspvol.Tree, got {type(tree).__name__}")
        position, look_at, up, height = core.orbit(float(azimuth), float(elevation), float(zoom), None if fov is None else float(fov))
        return cls(tuple(position), tuple(look_at), tuple(up), fov=fov, height=height)

    def _core_args(self):
        return (self.position, self.look_at, self.up, self.fov, self.height)
