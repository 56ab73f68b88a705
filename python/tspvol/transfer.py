"""Transfer functions: a colour map over a value range and a piecewise-linear opacity."""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .errors import InputTypeError, ParameterError

__all__ = ["TransferFunction", "colormap_table", "colormap_names"]

#: Colour maps offered first in interfaces (any matplotlib name works).
RECOMMENDED_COLORMAPS = ("viridis", "plasma", "inferno", "magma", "cividis", "gray", "turbo", "coolwarm")


def colormap_names() -> list[str]:
    import matplotlib

    return sorted(matplotlib.colormaps)


def colormap_table(colormap: Any, entries: int = 256) -> np.ndarray:
    """The ``(entries, 3)`` float32 RGB table of a matplotlib colour map name (``"gray"`` and
    ``"grey"`` both work), or an ``(n, 3)`` array of RGB values in [0, 1] used as given."""
    if isinstance(colormap, str):
        import matplotlib

        try:
            cmap = matplotlib.colormaps[colormap]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(colormap, list(matplotlib.colormaps), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else f"; try one of {', '.join(RECOMMENDED_COLORMAPS)}"
            raise ParameterError(f"unknown colour map {colormap!r}{hint}") from None
        return np.ascontiguousarray(cmap(np.linspace(0.0, 1.0, entries))[:, :3], dtype=np.float32)
    table = np.asarray(colormap)
    if table.dtype.kind not in "iuf" or table.ndim != 2 or table.shape[1] != 3 or table.shape[0] < 2:
        raise InputTypeError("colormap must be a matplotlib name or an (n >= 2, 3) array of RGB values in [0, 1]")
    return np.ascontiguousarray(table, dtype=np.float32)


def _points(opacity: Any) -> list[tuple[float, float]]:
    try:
        pts = [(float(v), float(a)) for v, a in opacity]
    except (TypeError, ValueError):
        raise InputTypeError(f"opacity must be a list of (value, alpha) pairs, got {opacity!r}") from None
    return pts


def _check_points(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The checks the core makes, made when the transfer function is written down."""
    import math

    if not points:
        raise ParameterError("transfer function: opacity needs at least one (value, alpha) point")
    for i, (v, a) in enumerate(points):
        if not math.isfinite(v) or not 0.0 <= a <= 1.0:
            raise ParameterError(
                f"transfer function: opacity point {i} = ({v}, {a}): the value must be finite and alpha in [0, 1]"
            )
        if i and v < points[i - 1][0]:
            raise ParameterError(
                "transfer function: opacity points must be in ascending order of value: "
                f"point {i} ({v}) comes after {points[i - 1][0]}"
            )
    return points


@dataclass(frozen=True)
class TransferFunction:
    """Colour from ``colormap`` over ``range`` (None = the data's range; clamped), mapped
    linearly or on a ``"log"`` scale; opacity from (value, alpha per unit world length) control
    points in ascending order of value, linear between them and clamped beyond the ends.

    With ``opacity=None`` the opacity ramps linearly from 0 at the low end of the colour range
    to ``4 / d`` at the high end, where d is the volume's diagonal in world units, so that a
    ray through the whole volume at the highest value is about 98% opaque.
    """

    colormap: Any = "viridis"
    opacity: Sequence[tuple[float, float]] | None = None
    range: tuple[float, float] | None = None
    scale: str = "linear"
    _table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_table", colormap_table(self.colormap))
        if self.opacity is not None:
            object.__setattr__(self, "opacity", tuple(_check_points(_points(self.opacity))))
        if self.range is not None:
            try:
                lo, hi = (float(v) for v in self.range)
            except (TypeError, ValueError):
                raise InputTypeError(f"range must be (low, high), got {self.range!r}") from None
            if not lo < hi:
                raise ParameterError(f"transfer function range must have low < high, got ({lo}, {hi})")
            object.__setattr__(self, "range", (lo, hi))
        if self.scale not in ("linear", "log"):
            raise ParameterError(f"unknown scale {self.scale!r}; choose 'linear' or 'log'")
        if self.scale == "log" and self.range is not None and self.range[0] <= 0:
            raise ParameterError("transfer function: a log scale needs a range with low > 0")

    @classmethod
    def ramp(cls, low: float, high: float, alpha: float, colormap: Any = "viridis", **kwargs) -> "TransferFunction":
        """Opacity 0 at ``low`` rising linearly to ``alpha`` at ``high``, colours over [low, high]."""
        for name, v in (("low", low), ("high", high), ("alpha", alpha)):
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise InputTypeError(f"{name} must be a number, got {v!r}")
        return cls(colormap, [(low, 0.0), (high, alpha)], range=kwargs.pop("range", (low, high)), **kwargs)

    def resolved_opacity(self, value_range: tuple[float, float], diagonal: float) -> list[tuple[float, float]]:
        """The control points, with the documented default when ``opacity`` is None."""
        if self.opacity is not None:
            return list(self.opacity)
        lo, hi = self.range if self.range is not None else value_range
        if hi <= lo:
            hi = lo + 1.0
        return [(lo, 0.0), (hi, min(1.0, 4.0 / max(diagonal, 1e-9)))]

    @property
    def table(self) -> np.ndarray:
        """The ``(n, 3)`` colour table."""
        return self._table

    def colors(self, values: np.ndarray, value_range: tuple[float, float]) -> np.ndarray:
        """RGB of ``values`` (for colour bars and legends)."""
        lo, hi = self.range if self.range is not None else value_range
        v = np.asarray(values, dtype=np.float64)
        if self.scale == "log":
            u = (np.log(np.maximum(v, 1e-300)) - np.log(lo)) / (np.log(hi) - np.log(lo))
        else:
            u = (v - lo) / (hi - lo) if hi > lo else np.full_like(v, 0.5)
        u = np.clip(u, 0.0, 1.0) * (len(self._table) - 1)
        i = np.minimum(u.astype(int), len(self._table) - 2)
        t = (u - i)[..., None]
        return (1 - t) * self._table[i] + t * self._table[i + 1]
