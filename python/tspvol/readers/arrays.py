"""Arrays as readers: in memory, memory-mapped, lazy (zarr, h5py, dask), and one ``.npy`` file."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import InputTypeError, InvalidInputError, ShapeError
from .attributes import (
    attributes,
    described,
    fill_values,
    grid_from_attributes,
    has_attributes,
    missing_dtype,
    times_beside,
    with_missing,
)
from .base import Reader, existing_file, numeric_dtype, shown


class ArrayReader(Reader):
    """An in-memory or lazy array ``(T, nz, ny, nx)``: numpy (masked arrays too), memmap, or
    anything with ``shape``, ``dtype`` and indexing (zarr, h5py, netCDF4, dask); ``array[t]``
    is all that a step reads. Steps of a numpy array are read-only views.

    The keywords give the metadata (see the package docstring). Left out, they come from the
    array's own attributes when it has them (h5py, zarr, netCDF4): ``units``, ``long_name``,
    the grid attributes, and its name; and from ``group`` (an h5py dataset's parent by
    default), whose grid attributes and ``time`` array count too. Masked voxels and values
    equal to a ``_FillValue``/``missing_value`` attribute read as NaN (integers then as float32).
    """

    def __init__(self, array: Any, *, description: str | None = None, spacing=None, origin=None, times=None,
                 time_units=None, name=None, long_name=None, units=None, group: Any = None):
        self.description = description or "array"
        if not lazy_array(array):
            if isinstance(array, (str, bytes, os.PathLike)):
                raise InputTypeError(f"ArrayReader takes an array, got the path {array!r}; use open_reader for files")
            try:
                array = np.asarray(array)
            except Exception as exc:  # an object numpy cannot turn into an array
                raise InputTypeError(f"{self.description}: not array-like ({type(array).__name__}): {exc}") from None
        if description is None:
            self.description = _describe(array)
        shape = tuple(array.shape)
        if len(shape) != 4:
            hint = "; add a time axis with array[None]" if len(shape) == 3 else ""
            raise ShapeError(f"{self.description}: expected a 4-D (T, nz, ny, nx) array, got shape {shape}{hint}")
        self._array = array
        dtype = numeric_dtype(array.dtype, self.description)
        attrs = attributes(array)
        if group is None and type(array).__module__.split(".")[0] == "h5py":
            group = getattr(array, "parent", None)
        # Missing voxels need a float dtype: a masked array's, or one with fill value attributes.
        self._fills = fill_values(attrs)
        self._missing = np.ma.isMaskedArray(array) or self._fills is not None
        if self._missing:
            dtype = missing_dtype(dtype)
        meta = described(attrs)
        if has_attributes(array) and name is None:
            name = os.path.basename(str(getattr(array, "name", "") or "").rstrip("/")) or None
        if spacing is None or origin is None:
            sources = [("its", attrs)] + ([("its group's", attributes(group))] if group is not None else [])
            found_spacing, found_origin = grid_from_attributes(sources, self.description)
            spacing = found_spacing if spacing is None else spacing
            origin = found_origin if origin is None else origin
        if times is None and group is not None:
            times, found_units = times_beside(group, shape[0], exclude=name)
            time_units = found_units if time_units is None else time_units
        self._set_series(shape, dtype, spacing=spacing, origin=origin, times=times, time_units=time_units,
                         name=name, long_name=long_name if long_name is not None else meta["long_name"],
                         units=units if units is not None else meta["units"])

    @property
    def array(self) -> Any:
        """The array read from (a memory map for ``.npy`` and raw files)."""
        return self._array

    def _read(self, t: int) -> np.ndarray:
        step = self._array[t]
        if self._missing or np.ma.isMaskedArray(step):
            if self.dtype.kind != "f" and np.ma.is_masked(step):
                raise InvalidInputError(
                    f"{self.where(t)}: has masked voxels, but the array's dtype {self.dtype} cannot hold NaN"
                )
            return with_missing(step, self._fills, self.dtype)
        step = np.asarray(step)
        if isinstance(self._array, np.ndarray) and step.flags.writeable:
            step = step.view()
            step.flags.writeable = False  # a view of the caller's array: reading must not change it
        return step


def _describe(array: Any) -> str:
    if type(array).__module__.split(".")[0] == "h5py" and hasattr(array, "file"):
        return f"HDF5 dataset {array.name!r} in {array.file.filename}"
    return f"{type(array).__name__} array"


def lazy_array(obj: Any) -> bool:
    """An array-like to index step by step rather than convert whole."""
    return (not isinstance(obj, (list, tuple, str, bytes)) and hasattr(obj, "shape")
            and hasattr(obj, "dtype") and hasattr(obj, "__getitem__"))


class NpyReader(ArrayReader):
    """One ``.npy`` file holding ``(T, nz, ny, nx)``, memory-mapped."""

    def __init__(self, path: str | os.PathLike):
        given = shown(path)
        path = existing_file(path, "a .npy file")
        description = f".npy file {given}"
        shape, _, dtype = npy_header(path, description)
        if len(shape) != 4:
            hint = "; a single step? save it as array[None]" if len(shape) == 3 else ""
            raise ShapeError(f"{description}: expected a 4-D (T, nz, ny, nx) array, got shape {shape}{hint}")
        numeric_dtype(dtype, description)
        if 0 in shape:
            raise ShapeError(f"{description}: the series has an empty axis, shape {shape} (T, nz, ny, nx)")
        try:
            array = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise InvalidInputError(f"{description}: not readable as .npy: {exc}") from None
        self.path = path
        super().__init__(array, description=description)


def npy_header(path: str, where: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` from a .npy header, without reading the data."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                header = np.lib.format.read_array_header_1_0(f)
            else:
                header = np.lib.format.read_array_header_2_0(f)
    except ValueError as exc:
        if "pickle" in str(exc).lower() or "object" in str(exc).lower():
            raise InputTypeError(f"{where}: holds Python objects, not numbers") from None
        raise InvalidInputError(f"{where}: not a .npy file ({exc}); an .npz archive? save one array with np.save") from None
    except OSError as exc:
        raise InvalidInputError(f"{where}: cannot be read: {exc}") from None
    shape, fortran, dtype = header
    return tuple(int(n) for n in shape), bool(fortran), np.dtype(dtype)


def has_npy_magic(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(6) == b"\x93NUMPY"
    except OSError:
        return False
