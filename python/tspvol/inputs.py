"""What the command line accepts as INPUT: a built-in data set, optionally sized, or files.

``shock_wave``                 the data set at its default (the paper's) size
``shock_wave:128x32x32x8``     nx x ny x nz x steps, in the order of the generator's arguments
``shear_flow:64x10``           n x steps
``delta_wing:67x209x49x50``    nx x ny x nz x steps
``path/to/series.npy``         a ``(T, nz, ny, nx)`` array, memory-mapped rather than read
``path/to/data.nc``            any input :func:`tspvol.readers.open_reader` reads: NetCDF, HDF5,
                               Zarr, a ``.pvd`` or ``.vti`` files, a directory or glob of
                               per-step ``.npy`` (or raw) files
``path/to/data.nc:rho``        the same with the variable (or VTK array) named after a colon

A name with a path separator, a glob or the ending of a file format (``.npy``, ``.nc``, ...)
is a path, before a ``:VAR`` too, whether or not it exists: a misspelt file is reported as
missing (``FileNotFoundError``), not as an unknown data set.
"""

from __future__ import annotations

import glob
import inspect
import os
import re
from typing import Any

import numpy as np

from . import datasets, readers
from .errors import ParameterError

__all__ = ["load_input", "size_names", "describe_inputs", "FILE_INPUTS"]

# For help texts: the files INPUT may name besides the data sets.
FILE_INPUTS = (
    "a .npy file holding a (T, nz, ny, nx) array; NetCDF, HDF5 or Zarr (PATH:VAR names the variable); "
    "a VTK .pvd or .vti; or a directory or glob of per-step .npy files"
)
# File name endings that make an INPUT a path even before it is found to exist.
_FILE_SUFFIXES = (".npy", ".nc", ".nc4", ".nc3", ".cdf", ".netcdf", ".h5", ".hdf5", ".hdf", ".he5",
                  ".zarr", ".pvd", ".vti")

# Generator arguments that are not sizes; they keep their defaults on the command line.
_NOT_SIZES = ("seed",)


def size_names(name: str) -> list[str]:
    """The generator's size arguments in signature order, e.g. ``["n", "steps"]`` for shear_flow."""
    params = inspect.signature(datasets.DATASETS[name]).parameters
    return [p for p in params if p not in _NOT_SIZES]


def describe_inputs() -> str:
    """The data sets with their size syntax, for help texts and error messages."""
    return ", ".join(f"{name}[:{_syntax(name)}]" for name in sorted(datasets.DATASETS))


def _syntax(name: str) -> str:
    """The size syntax of a data set, e.g. ``NxSTEPS``; upper case so that the x separators show."""
    return "x".join(n.upper() for n in size_names(name))


def load_input(spec: str, *, var: str | None = None, time_dim: str | None = None,
               shape: Any = None, dtype: Any = None):
    """The ``(T, nz, ny, nx)`` series that ``spec`` names (see the module docstring): an array
    for a data set or a ``.npy`` file (memory-mapped), else a :class:`tspvol.readers.Reader`,
    which has ``shape`` and converts to an array. The keywords are
    :func:`tspvol.readers.open_reader`'s."""
    if not isinstance(spec, str) or not spec.strip():
        raise ParameterError(f"INPUT must be a data set name or a path; known data sets: {describe_inputs()}")
    options = {"var": var, "time_dim": time_dim, "shape": shape, "dtype": dtype}
    name, colon, sizes = spec.partition(":")
    if name in datasets.DATASETS:
        given = [k for k, v in options.items() if v is not None]
        if given:
            raise ParameterError(f"{spec!r}: {', '.join(given)} apply to files, not to the data set {name}")
        if colon and not sizes:
            raise ParameterError(f"{spec!r}: sizes missing after ':'; for example {name}:{_example(name)}")
        return _generate(name, sizes, spec)
    if _looks_like_path(spec) or _names_a_variable(spec):
        if spec.endswith(".npy") and not glob.has_magic(spec) and all(v is None for v in options.values()):
            return _load_npy(spec)
        return readers.open_reader(spec, **options)
    known = ", ".join(sorted(datasets.DATASETS))
    raise ParameterError(f"unknown data set {name!r}: choose one of {known}, or give a path to a .npy file or another input file")


def _looks_like_path(spec: str) -> bool:
    return (os.path.exists(spec) or os.sep in spec or glob.has_magic(spec)
            or spec.lower().rstrip(os.sep).endswith(_FILE_SUFFIXES))


def _names_a_variable(spec: str) -> bool:
    """``data.nc:rho``, a path and a variable (``open_reader`` splits them): a path there or
    not, so that a misspelt file is reported missing rather than as an unknown data set."""
    path, colon, var = spec.rpartition(":")
    return bool(colon and var and _looks_like_path(path))


def _generate(name: str, sizes: str, spec: str) -> np.ndarray:
    kwargs = _parse_sizes(name, sizes, spec) if sizes else {}
    return datasets.load(name, **kwargs)


def _parse_sizes(name: str, sizes: str, spec: str) -> dict[str, int]:
    names = size_names(name)
    syntax = _syntax(name)
    parts = sizes.lower().split("x")
    if len(parts) != len(names):
        raise ParameterError(
            f"{spec!r}: {name} takes {len(names)} sizes {syntax}, got {len(parts)}; for example {name}:{_example(name)}"
        )
    values = {}
    for what, text in zip(names, parts):
        if not re.fullmatch(r"[0-9]+", text.strip()) or int(text) < 1:
            raise ParameterError(f"{spec!r}: {what} must be a positive integer, got {text!r} (sizes are {syntax})")
        values[what] = int(text)
    return values


def _example(name: str) -> str:
    """The generator's default sizes written in the INPUT syntax."""
    params = inspect.signature(datasets.DATASETS[name]).parameters
    return "x".join(str(params[p].default) for p in size_names(name))


def _load_npy(path: str) -> np.ndarray:
    """The memory map of a ``.npy`` file, checked by :class:`tspvol.readers.NpyReader` (header,
    shape, dtype): only what the build touches is read, and pickles are refused."""
    return readers.NpyReader(path).array
