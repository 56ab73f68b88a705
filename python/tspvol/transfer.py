"""Transfer functions: a colour map over a value range and a piecewise-linear opacity."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import _core
from ._checks import real, reals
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


def mean_chord(tree) -> float:
    """The mean length of the chords of the grid's box, 4 V / S (Cauchy), in world units: how
    far a ray through the volume travels on average, whatever its shape (2/3 of a side for a
    cube; for a flat ocean basin, a few times its depth rather than its width)."""
    lo, hi = tree.bounds
    a, b, c = (max(h - l, s) for l, h, s in zip(lo, hi, tree.spacing))
    return 4.0 * a * b * c / (2.0 * (a * b + b * c + c * a))


def default_range(tree, positive: bool = False) -> tuple[float, float]:
    """The values the default opacity ramps over: DEFAULT_RAMP's quantiles of ``tree``'s
    values (of its values above 0 when ``positive``, for a log scale), read once per tree.

    Where the two coincide at v, at least three quarters of the values equal v (a plateau):
    the ramp then runs from v to the largest value, so that what rises out of the plateau
    shows; to v from the smallest value when v is the largest, so that the plateau itself
    shows; and it is (v, v) when every value is v (constant data, see ``resolve``)."""
    from .histogram import value_quantiles

    found = getattr(tree, "_default_quantiles", None)
    if found is None:
        found = value_quantiles(tree, (0.0, *DEFAULT_RAMP, 1.0))
        tree._default_quantiles = found
    quantiles = found["positive" if positive else "values"]
    if quantiles is None:
        if positive:
            raise ParameterError("transfer function: a log scale needs values > 0 and the data has none; "
                                 "give a range with low > 0")
        return 0.0, 1.0  # every voxel missing: nothing is drawn whatever the ramp
    smallest, lo, hi, largest = quantiles
    if hi > lo:
        return lo, hi
    if largest > lo:
        return lo, largest
    return smallest, lo


def _constant(value: float, log: bool) -> tuple[float, float]:
    """A colour range centred on ``value``, which then takes the middle of the colour map as
    the core colours data of a range of zero width (half a unit either side, on the log of the
    value for a log scale; for large values a width that their rounding keeps)."""
    if log:
        return value * math.exp(-0.5), value * math.exp(0.5)
    half = max(0.5, abs(value) * 1e-3)
    return value - half, value + half


def _points(opacity: Any) -> tuple[tuple[float, float], ...]:
    """The control points as (value, alpha) floats; their values are the core's to check."""
    try:
        pairs = [tuple(p) for p in opacity]
    except TypeError:
        raise InputTypeError(f"opacity must be a list of (value, alpha) pairs, got {opacity!r}") from None
    if any(len(p) != 2 for p in pairs):
        raise InputTypeError(f"opacity must be a list of (value, alpha) pairs of numbers, got {opacity!r}")
    return tuple(reals(p, 2, "an opacity point", "(value, alpha)") for p in pairs)


#: The default transfer function (``opacity=None``): an opacity ramp from the DEFAULT_RAMP[0]
#: quantile of the data's values (alpha 0) to the DEFAULT_RAMP[1] quantile (alpha
#: DEFAULT_RAMP_OPACITY over the box's mean chord in voxel lengths, per voxel length), constant
#: above, with the colour map over the same values.
DEFAULT_RAMP = (0.25, 0.995)
DEFAULT_RAMP_OPACITY = 12.0


@dataclass(frozen=True)
class TransferFunction:
    """Colour from ``colormap`` over ``range`` (clamped), mapped linearly or on a ``"log"``
    scale; opacity from (value, alpha) control points in ascending order of value, linear
    between them and clamped beyond the ends, alpha being the opacity of a slab ``unit`` world
    units thick (None: one voxel length, the smallest voxel spacing).

    Left out, the opacity and the range are chosen from the data's values so that a first
    frame shows structure: opacity 0 at the 25th percentile of the (finite) values rising
    linearly to the 99.5th percentile and constant above, the top alpha being 12 over the
    box's mean chord length in voxel lengths (a ray of average length through values at or
    above the 99.5th percentile is 1 - e^-12 opaque), and the colour map over that interval.
    Where the two percentiles are one value (a plateau), the ramp runs from it to the largest
    value, or from the smallest to it when it is the largest; constant data is drawn at the
    top alpha in the middle of the colour map. With opacity points given and no range, the
    colour map spans the data's range.
    """

    colormap: Any = "viridis"
    opacity: Sequence[tuple[float, float]] | None = None
    range: tuple[float, float] | None = None
    scale: str = "linear"
    unit: float | None = None
    _table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_table", colormap_table(self.colormap))
        if self.opacity is not None:
            object.__setattr__(self, "opacity", _points(self.opacity))
        if self.range is not None:
            object.__setattr__(self, "range", reals(self.range, 2, "range", "(low, high)"))
        if not isinstance(self.scale, str):
            raise InputTypeError(f"scale must be 'linear' or 'log', got {self.scale!r}")
        if self.unit is not None:
            object.__setattr__(self, "unit", real(self.unit, "unit (a length in world units)"))
        _core.check_transfer_function(self)

    @classmethod
    def ramp(cls, low: float, high: float, alpha: float, colormap: Any = "viridis", **kwargs) -> "TransferFunction":
        """Opacity 0 at ``low`` rising linearly to ``alpha`` at ``high``, colours over [low, high]."""
        low, high, alpha = real(low, "low"), real(high, "high"), real(alpha, "alpha")
        return cls(colormap, [(low, 0.0), (high, alpha)], range=kwargs.pop("range", (low, high)), **kwargs)

    def resolve(self, tree) -> "TransferFunction":
        """This transfer function with what was left out chosen for ``tree`` (itself when
        nothing was)."""
        if self.opacity is not None:
            return self
        lo, hi = self.range if self.range is not None else default_range(tree, positive=self.scale == "log")
        alpha = min(1.0, DEFAULT_RAMP_OPACITY / max(mean_chord(tree) / min(tree.spacing), 1.0))
        if hi > lo:
            return dataclasses.replace(self, opacity=((lo, 0.0), (hi, alpha)), range=(lo, hi))
        # Constant data: a ramp that starts at its value would hide it all; the top alpha everywhere.
        lo, hi = _constant(lo, log=self.scale == "log")
        return dataclasses.replace(self, opacity=((lo, alpha), (hi, alpha)), range=(lo, hi))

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
