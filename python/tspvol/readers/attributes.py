"""What readers take from attributes: CF fill values (which become NaN), units and names, the
grid (``spacing``, ``origin``, ``element_size_um``, ``dx``/``dy``/``dz``) and a ``time`` array
beside the variable. The rules are listed in the package docstring."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .base import text, warn

# CF attributes whose values mark a missing voxel.
FILL_ATTRIBUTES = ("_FillValue", "missing_value")
# Names taken for a time dimension or a time array (compared in lower case).
TIME_NAMES = ("time", "times", "t", "step", "steps", "timestep", "timesteps", "time_step", "frame")


def attributes(obj: Any) -> dict[str, Any]:
    """The attributes of an h5py or zarr array or group, an xarray object (``.attrs``) or a
    netCDF4 variable (``ncattrs()``); empty for anything else."""
    attrs = getattr(obj, "attrs", None)
    if isinstance(attrs, Mapping) or hasattr(attrs, "keys"):
        try:
            return {str(k): attrs[k] for k in attrs.keys()}
        except Exception:  # an attribute the library cannot decode is left out with the rest
            return {}
    ncattrs = getattr(obj, "ncattrs", None)
    if callable(ncattrs):
        return {str(k): obj.getncattr(k) for k in ncattrs()}
    return {}


def has_attributes(obj: Any) -> bool:
    return hasattr(obj, "attrs") or callable(getattr(obj, "ncattrs", None))


# ============================================================================ missing voxels
def fill_values(attrs: Mapping[str, Any]) -> np.ndarray | None:
    """The values that ``_FillValue`` and ``missing_value`` (each one value or several) mark as
    missing, or None when neither is there."""
    values = []
    for key in FILL_ATTRIBUTES:
        if key in attrs and attrs[key] is not None:
            try:
                values.extend(np.asarray(attrs[key], dtype=np.float64).reshape(-1).tolist())
            except (TypeError, ValueError):
                warn(f"attribute {key}={attrs[key]!r} is not a number; it is ignored")
    return np.array(values, dtype=np.float64) if values else None


def missing_dtype(dtype: np.dtype) -> np.dtype:
    """The dtype of data that may hold missing voxels: floats keep theirs, integers become float32."""
    dtype = np.dtype(dtype)
    return dtype.newbyteorder("=") if dtype.kind == "f" else np.dtype(np.float32)


def with_missing(step: Any, fills: np.ndarray | None, dtype: np.dtype) -> np.ndarray:
    """``step`` in the float ``dtype`` with its masked voxels (a numpy masked array) and the
    voxels equal to a fill value as NaN; the step itself when there is nothing to change."""
    mask = np.ma.getmaskarray(step) if np.ma.isMaskedArray(step) else None
    data = np.asarray(np.ma.getdata(step))
    if fills is not None:
        for fill in _representable(fills, data.dtype):
            equal = data == fill
            mask = equal if mask is None else (mask | equal)
    if mask is None or not mask.any():
        return data.astype(dtype, copy=False)
    out = data.astype(dtype, copy=True)
    out[mask] = np.nan
    return out


def _representable(fills: np.ndarray, dtype: np.dtype) -> list:
    """The fill values that ``dtype`` can hold, in it (an integer array never equals 1e20)."""
    fills = fills[~np.isnan(fills)]
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        fills = fills[(fills == np.round(fills)) & (fills >= info.min) & (fills <= info.max)]
    return [dtype.type(f) for f in fills]


# ============================================================================ grid
def grid_from_attributes(sources: list[tuple[str, Mapping[str, Any]]], where: str):
    """``(spacing, origin)`` (x, y, z), each None unless an attribute gives it.

    ``sources`` are ``(what, attrs)``, the variable's own first, then its group's; for each
    quantity the first source that has it wins. Spacing: ``spacing`` (x, y, z), else
    ``element_size_um`` (z, y, x), else ``dx``, ``dy`` and ``dz`` together. Origin: ``origin``
    (x, y, z). An attribute that is not three finite numbers (positive for spacing) is ignored
    with a warning."""
    spacing = origin = None
    for what, attrs in sources:
        if spacing is None:
            spacing = _spacing(attrs, f"{where}: {what}")
        if origin is None and "origin" in attrs:
            origin = _three(attrs["origin"], f"{where}: {what} attribute origin", positive=False)
    return spacing, origin


def _spacing(attrs: Mapping[str, Any], where: str):
    if "spacing" in attrs:
        return _three(attrs["spacing"], f"{where} attribute spacing", positive=True)
    if "element_size_um" in attrs:
        zyx = _three(attrs["element_size_um"], f"{where} attribute element_size_um", positive=True)
        return None if zyx is None else zyx[::-1]
    if all(k in attrs for k in ("dx", "dy", "dz")):
        return _three([attrs["dx"], attrs["dy"], attrs["dz"]], f"{where} attributes dx, dy, dz", positive=True)
    return None


def _three(value: Any, where: str, *, positive: bool):
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        v = np.array([])
    if v.size != 3 or not np.all(np.isfinite(v)) or (positive and np.any(v <= 0)):
        kind = "positive numbers" if positive else "finite numbers"
        warn(f"{where} is {_short(value)}, not three {kind}; it is ignored")
        return None
    return tuple(float(x) for x in v)


def _short(value: Any) -> str:
    shown = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return shown if len(shown) <= 60 else shown[:57] + "..."


# ============================================================================ names, units, times
def described(attrs: Mapping[str, Any]) -> dict[str, str | None]:
    """``long_name`` and ``units`` from CF attributes."""
    return {"long_name": text(attrs.get("long_name")), "units": text(attrs.get("units"))}


def time_name(names: list[str]) -> str | None:
    """The one of ``names`` that names time (the first by :data:`TIME_NAMES`' order), or None."""
    lowered = {n.lower(): n for n in names}
    return next((lowered[t] for t in TIME_NAMES if t in lowered), None)


def times_beside(group: Any, steps: int, exclude: str | None = None) -> tuple[np.ndarray | None, str | None]:
    """``(times, units)`` from a 1-D numeric array named like time (``time``, ``t``, ...) with
    ``steps`` values in ``group`` (an h5py or zarr group), or ``(None, None)``."""
    try:
        names = [str(k) for k in group.keys() if str(k) != exclude]
    except Exception:  # not a group
        return None, None
    name = time_name(names)
    if name is None:
        return None, None
    try:
        array = group[name]
    except Exception:
        return None, None
    shape = tuple(getattr(array, "shape", ()))
    kind = np.dtype(getattr(array, "dtype", object)).kind
    if shape != (steps,) or kind not in "iufM":
        return None, None
    return np.asarray(array[...]), text(attributes(array).get("units"))
