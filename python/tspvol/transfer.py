"""Transfer functions: a colour map over a value range and a piecewise-linear opacity."""

from __future__ import annotations

import numbers
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import _core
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


def _points(opacity: Any) -> tuple[tuple[float, float], ...]:
    """The control points as (value, alpha) floats; their values are the core's to check."""
    try:
        pairs = [tuple(p) for p in opacity]
    except TypeError:
        raise InputTypeError(f"opacity must be a list of (value, alpha) pairs, got {opacity!r}") from None
    if any(len(p) != 2 or any(isinstance(x, bool) or not isinstance(x, numbers.Real) for x in p) for p in pairs):
        raise InputTypeError(f"opacity must be a list of (value, alpha) pairs of numbers, got {opacity!r}")
    return tuple((float(v), float(a)) for v, a in pairs)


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
            object.__setattr__(self, "opacity", _points(self.opacity))
        if self.range is not None:
            r = self.range
            if isinstance(r, (str, bytes)) or not hasattr(r, "__iter__"):
                raise InputTypeError(f"range must be (low, high), got {r!r}")
            r = tuple(r)
            if len(r) != 2 or any(isinstance(x, bool) or not isinstance(x, numbers.Real) for x in r):
                raise InputTypeError(f"range must be (low, high), got {self.range!r}")
            object.__setattr__(self, "range", (float(r[0]), float(r[1])))
        if not isinstance(self.scale, str):
            raise InputTypeError(f"scale must be 'linear' or 'log', got {self.scale!r}")
        _core.check_transfer_function(self)

    @classmethod
    def ramp(cls, low: float, high: float, alpha: float, colormap: Any = "viridis", **kwargs) -> "TransferFunction":
        """Opacity 0 at ``low`` rising linearly to ``alpha`` at ``high``, colours over [low, high]."""
        for name, v in (("low", low), ("high", high), ("alpha", alpha)):
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise InputTypeError(f"{name} must be a number, got {v!r}")
        return cls(colormap, [(low, 0.0), (high, alpha)], range=kwargs.pop("range", (low, high)), **kwargs)

    def resolve(self, tree) -> "TransferFunction":
        """This transfer function with the data-dependent defaults chosen for ``tree`` (itself
        when nothing is left out)."""
        if self.opacity is not None:
            return self
        lo, hi = self.range if self.range is not None else tree.value_range
        if hi <= lo:
            hi = lo + 1.0
        opacity = ((lo, 0.0), (hi, min(1.0, 4.0 / max(tree.diagonal, 1e-9))))
        return dataclasses.replace(self, opacity=opacity)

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
