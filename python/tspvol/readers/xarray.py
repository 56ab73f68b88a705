"""NetCDF, HDF5 and Zarr through xarray (and plain Zarr groups through zarr), and xarray
objects made in memory."""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np

from ..errors import InvalidInputError, MissingDependencyError, ParameterError, ShapeError
from .arrays import ArrayReader
from .attributes import (
    TIME_NAMES,
    described,
    fill_values,
    grid_from_attributes,
    missing_dtype,
    time_name,
    with_missing,
)
from .base import IO_EXTRA, Reader, optional_import, text, warn

NETCDF_SUFFIXES = (".nc", ".nc4", ".nc3", ".cdf", ".netcdf")
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5")
ZARR_MARKERS = ("zarr.json", ".zgroup", ".zarray", ".zmetadata")
# The relative tolerance within which coordinate steps count as uniform.
UNIFORM_RTOL = 1e-5


class XarrayReader(Reader):
    """A variable of an xarray Dataset (NetCDF, HDF5, Zarr, or one made in memory), or a
    DataArray, read a step at a time with ``isel`` (see the package docstring for the rules
    on dimensions, coordinates, attributes and missing values)."""

    def __init__(self, dataset: Any, *, var: str | None = None, time_dim: str | None = None,
                 label: str = "dataset", path: str | None = None):
        self._dataset = dataset
        self.path = path
        self.label = label
        array = _choose_variable(dataset, var, label)
        self.var = str(array.name)
        where = f"{label} variable {self.var!r}"
        dims = tuple(str(d) for d in array.dims)
        if array.ndim != 4:
            raise ShapeError(
                f"{where}: expected 4 dimensions (time and three in space), got {array.ndim}: "
                f"({', '.join(dims)}) with shape {tuple(array.shape)}"
            )
        self.time_dim = _time_dimension(dataset, array, time_dim, where)
        spatial = [d for d in dims if d != self.time_dim]
        order = _zyx_order(dataset, spatial)
        self.dims = tuple(order)  # the spatial dimensions as (z, y, x)
        self.description = where
        if order != spatial:
            self.description += f" (dims ({', '.join(dims)}) read as ({self.time_dim}, {', '.join(order)}))"
        self._array = array
        steps = array.sizes[self.time_dim]
        shape = (steps, *(array.sizes[d] for d in order))
        spacing, origin = _grid_from_coords(dataset, list(reversed(order)), where)
        if spacing is None and origin is None:
            sources = [("its", dict(array.attrs))]
            if dataset is not array:
                sources.append(("its group's" if path else "the dataset's", dict(dataset.attrs)))
            spacing, origin = grid_from_attributes(sources, where)
        times, time_units = _time_values(dataset, self.time_dim, steps, exclude=self.var)
        # Decoded from a file, fill values are NaN already (xarray keeps them in `encoding`);
        # an object made in memory may still carry them as attributes.
        self._fills = fill_values(array.attrs)
        dtype = np.dtype(array.dtype)
        if self._fills is not None:
            dtype = missing_dtype(dtype)
        elif _integers_with_fill_value(array) and dtype != np.float32:
            dtype = np.dtype(np.float32)  # integers with a fill value read as float32, as everywhere
        self._cast = dtype != array.dtype
        self._set_series(shape, dtype, spacing=spacing, origin=origin, times=times, time_units=time_units,
                         name=self.var, **described(array.attrs))

    def _read(self, t: int) -> np.ndarray:
        try:
            step = self._array.isel({self.time_dim: t}).transpose(*self.dims).values
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            raise InvalidInputError(f"{self.where(t)}: cannot be read: {exc}") from None
        if self._fills is not None:
            return with_missing(step, self._fills, self.dtype)
        return step.astype(self.dtype) if self._cast else step

    def close(self) -> None:
        close = getattr(self._dataset, "close", None)
        if close is not None:
            close()


def _integers_with_fill_value(array: Any) -> bool:
    """Integers stored with a CF fill value and no scaling (xarray decodes them to float64
    from 32 bits up)."""
    encoding = getattr(array, "encoding", {})
    stored = encoding.get("dtype")
    return (stored is not None and np.dtype(stored).kind in "iu"
            and any(k in encoding for k in ("_FillValue", "missing_value"))
            and not any(k in encoding for k in ("scale_factor", "add_offset")))


def _choose_variable(dataset: Any, var: str | None, label: str):
    xr = optional_import("xarray", f"reading {label}")
    if isinstance(dataset, xr.DataArray):
        if var is not None and var != dataset.name:
            raise ParameterError(f"{label}: var={var!r} given for a DataArray named {dataset.name!r}")
        return dataset if dataset.name is not None else dataset.rename("data")
    variables = {str(k): v for k, v in dataset.data_vars.items()}
    candidates = [k for k, v in variables.items() if v.ndim == 4]

    def listing(names):
        return ", ".join(f"{k!r} ({', '.join(map(str, variables[k].dims))})" for k in names) or "none"

    if var is not None:
        if var not in variables:
            others = [k for k in variables if k not in candidates]
            extra = f"; other variables: {listing(others)}" if others else ""
            raise ParameterError(f"{label}: no variable {var!r}; 4-D variables: {listing(candidates)}{extra}")
        return variables[var]
    if len(candidates) == 1:
        return variables[candidates[0]]
    if not candidates:
        raise ShapeError(
            f"{label}: no 4-D variable (time and three dimensions in space); variables: {listing(list(variables))}"
        )
    raise ParameterError(f"{label}: several 4-D variables, choose one with var=NAME: {listing(candidates)}")


def _time_dimension(dataset: Any, array: Any, time_dim: str | None, where: str) -> str:
    dims = [str(d) for d in array.dims]
    if time_dim is not None:
        if time_dim not in dims:
            raise ParameterError(f"{where}: no dimension {time_dim!r} (time_dim); its dimensions are ({', '.join(dims)})")
        return time_dim

    def timelike(dim: str) -> bool:
        coord = _coordinate(dataset, dim)
        attrs = coord.attrs if coord is not None else {}
        return (dim.lower() in TIME_NAMES or str(attrs.get("axis", "")).upper() == "T"
                or attrs.get("standard_name") == "time"
                or (coord is not None and coord.dtype.kind in "mM"))

    named = [d for d in dims if timelike(d)]
    return named[0] if len(named) == 1 else dims[0]


def _coordinate(dataset: Any, name: str):
    """The coordinate variable ``name``, or None (``coords.get`` would invent an index for a
    dimension without one)."""
    coords = dataset.coords
    return coords[name] if name in coords else None


def _axis_letter(dataset: Any, dim: str) -> str | None:
    if dim.lower() in ("x", "y", "z"):
        return dim.lower()
    coord = _coordinate(dataset, dim)
    if coord is not None:
        axis = str(coord.attrs.get("axis", "")).lower()
        if axis in ("x", "y", "z"):
            return axis
    return None


def _zyx_order(dataset: Any, spatial: list[str]) -> list[str]:
    """The spatial dimensions as (z, y, x): by name or axis attribute when all three say
    which they are, else as stored."""
    letters = [_axis_letter(dataset, d) for d in spatial]
    if sorted(filter(None, letters)) != ["x", "y", "z"]:
        return spatial
    by_letter = dict(zip(letters, spatial))
    return [by_letter["z"], by_letter["y"], by_letter["x"]]


def _grid_from_coords(dataset: Any, xyz: list[str], where: str):
    """``(spacing, origin)`` from uniform 1-D coordinates of the x, y, z dimensions."""
    spacing, origin, found = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], False
    for i, dim in enumerate(xyz):
        coord = _coordinate(dataset, dim)
        if coord is None or coord.ndim != 1 or coord.dims != (dim,) or coord.dtype.kind not in "iuf":
            continue
        values = np.asarray(coord.values, dtype=np.float64)
        if not np.all(np.isfinite(values)):
            continue
        found = True
        origin[i] = float(values[0])
        if values.size < 2:
            continue
        steps = np.diff(values)
        mean_step = (values[-1] - values[0]) / (values.size - 1)
        if mean_step <= 0 or not np.allclose(steps, mean_step, rtol=UNIFORM_RTOL, atol=0.0):
            shape = "decreasing" if mean_step <= 0 else "non-uniform"
            warn(f"{where}: coordinate {dim!r} is {shape}; spacing and origin are left unset (voxel units)")
            return None, None
        spacing[i] = float(mean_step)
    return (tuple(spacing), tuple(origin)) if found else (None, None)


def _time_values(dataset: Any, time_dim: str, steps: int, exclude: str) -> tuple[np.ndarray | None, str | None]:
    """``(times, time_units)``: the coordinate of the time dimension, else the one coordinate
    along it, else a 1-D variable named like time with one value per step (an HDF5 ``time``
    dataset beside the variable, whose dimension has no name)."""
    coords = getattr(dataset, "coords", {})
    if time_dim in coords and coords[time_dim].dims == (time_dim,):
        found = coords[time_dim]
    else:
        along = [c for c in coords.values() if c.dims == (time_dim,)]
        found = along[0] if len(along) == 1 else None
    if found is None and hasattr(dataset, "data_vars"):
        beside = {str(k): v for k, v in dataset.variables.items()
                  if str(k) != exclude and v.ndim == 1 and v.size == steps and v.dtype.kind in "iufM"}
        name = time_name(list(beside))
        found = beside[name] if name is not None else None
    if found is None:
        return None, None
    # CF dates are decoded to datetime64 (cftime dates where datetime64 cannot hold them, kept
    # as they are: the build records both kinds); their units ("days since ...") move to the
    # encoding.
    units = found.attrs.get("units", getattr(found, "encoding", {}).get("units"))
    return np.asarray(found.values), text(units)


# ============================================================================ files
def _netcdf_engine(label: str) -> str:
    for engine, module in (("netcdf4", "netCDF4"), ("h5netcdf", "h5netcdf")):
        try:
            optional_import(module, f"reading {label}")
        except MissingDependencyError:
            continue
        return engine
    raise MissingDependencyError(f"reading {label} needs netCDF4 or h5netcdf, neither of which can be imported: {IO_EXTRA}")


def _split_group(var: str | None) -> tuple[str | None, str | None]:
    if var is not None and "/" in var.strip("/"):
        group, _, name = var.strip("/").rpartition("/")
        return group, name
    return None, var


def open_xarray_file(path: str, *, kind: str, var: str | None = None, time_dim: str | None = None) -> XarrayReader:
    """A NetCDF or HDF5 (``kind``) file at ``path`` (as written); ``var`` may name a group
    (``group/name``)."""
    group, name = _split_group(var)
    label = f"{kind} {path}" + (f" group {group!r}" if group else "")
    xr = optional_import("xarray", f"reading {label}")
    kwargs: dict[str, Any] = {"cache": False, "group": group}
    if kind == "HDF5":
        optional_import("h5py", f"reading {label}")
        optional_import("h5netcdf", f"reading {label}")
        # Plain HDF5 datasets have no dimension scales; "sort" names them phony_dim_N as netCDF does.
        kwargs.update(engine="h5netcdf", phony_dims="sort")
    else:
        kwargs.update(engine=_netcdf_engine(label))
    try:
        dataset = xr.open_dataset(os.path.abspath(path), **kwargs)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"{label}: not readable as {kind}: {_first_line(exc)}") from None
    try:
        return XarrayReader(dataset, var=name, time_dim=time_dim, label=label, path=os.path.abspath(path))
    except Exception:
        dataset.close()
        raise


def open_zarr(path: str, var: str | None = None, time_dim: str | None = None) -> Reader:
    """A Zarr store at ``path`` (as written): through xarray when its arrays have dimension
    names, else a plain group (or array) through zarr."""
    label = f"Zarr {path}"
    path = os.path.abspath(path)
    zarr = optional_import("zarr", f"reading {label}", install="pip install zarr")
    try:
        root = zarr.open(store=path, mode="r")
    except Exception as exc:  # zarr raises several unrelated types for a store it cannot open
        raise InvalidInputError(f"{label}: not readable as Zarr: {_first_line(exc)}") from None
    if isinstance(root, zarr.Array):
        if var is not None or time_dim is not None:
            raise ParameterError(f"{label}: holds a single array (time first); var and time_dim do not apply")
        return ArrayReader(root, description=label.replace("Zarr", "Zarr array", 1))
    if not _has_dimension_names(root):
        return _plain_zarr_group(root, label, var, time_dim)
    xr = optional_import("xarray", f"reading {label}")
    try:
        with warnings.catch_warnings():
            # Stores without consolidated metadata are fine; xarray falls back and says so.
            warnings.filterwarnings("ignore", message=".*consolidated metadata.*")
            dataset = xr.open_zarr(path, chunks=None, consolidated=None)
    except KeyError as exc:
        if "dimension" not in str(exc):
            raise InvalidInputError(f"{label}: not readable as Zarr: {_first_line(exc)}") from None
        return _plain_zarr_group(root, label, var, time_dim)
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"{label}: not readable as Zarr: {_first_line(exc)}") from None
    try:
        return XarrayReader(dataset, var=var, time_dim=time_dim, label=label, path=path)
    except Exception:
        dataset.close()
        raise


def _has_dimension_names(root: Any) -> bool:
    """Whether the group's arrays name their dimensions (Zarr v3 ``dimension_names``, or the
    ``_ARRAY_DIMENSIONS`` attribute xarray writes in v2), so that xarray can open it."""
    for _, array in root.arrays():
        if getattr(getattr(array, "metadata", None), "dimension_names", None) or "_ARRAY_DIMENSIONS" in array.attrs:
            return True
    return False


def _plain_zarr_group(root: Any, label: str, var: str | None, time_dim: str | None) -> Reader:
    """A Zarr group whose arrays have no dimension names (written by zarr, not xarray):
    arrays are (T, nz, ny, nx), time first."""
    if time_dim is not None:
        raise ParameterError(f"{label}: its arrays have no dimension names, so time_dim does not apply (time is first)")
    arrays = {str(k): a for k, a in root.arrays()}
    candidates = [k for k, a in arrays.items() if a.ndim == 4]
    listing = ", ".join(f"{k!r} {arrays[k].shape}" for k in candidates) or "none"
    if var is None:
        if len(candidates) != 1:
            raise ParameterError(f"{label}: choose an array with var=NAME; 4-D arrays: {listing}")
        var = candidates[0]
    if var not in arrays:
        raise ParameterError(f"{label}: no array {var!r}; 4-D arrays: {listing}")
    return ArrayReader(arrays[var], description=f"{label} array {var!r}", name=var, group=root)


def is_zarr_store(path: str) -> bool:
    return os.path.isdir(path) and any(os.path.exists(os.path.join(path, m)) for m in ZARR_MARKERS)


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]
