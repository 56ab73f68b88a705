"""What the command line accepts as INPUT: a built-in data set, optionally sized, or a ``.npy`` file.

``shock_wave``                 the data set at its default (the paper's) size
``shock_wave:128x32x32x8``     nx x ny x nz x steps, in the order of the generator's arguments
``shear_flow:64x10``           n x steps
``delta_wing:67x209x49x50``    nx x ny x nz x steps
``path/to/series.npy``         a ``(T, nz, ny, nx)`` array, memory-mapped rather than read
"""

from __future__ import annotations

import inspect
import os
import re

import numpy as np

from . import datasets
from .errors import InvalidInputError, ParameterError, ShapeError, StoreNotFoundError

__all__ = ["load_input", "size_names", "describe_inputs"]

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


def load_input(spec: str) -> np.ndarray:
    """The ``(T, nz, ny, nx)`` series that ``spec`` names (see the module docstring)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ParameterError(f"INPUT must be a data set name or a .npy path; known data sets: {describe_inputs()}")
    name, colon, sizes = spec.partition(":")
    if name in datasets.DATASETS:
        if colon and not sizes:
            raise ParameterError(f"{spec!r}: sizes missing after ':'; for example {name}:{_example(name)}")
        return _generate(name, sizes, spec)
    if spec.endswith(".npy") or os.path.exists(spec) or os.sep in spec:
        return _load_npy(spec)
    known = ", ".join(sorted(datasets.DATASETS))
    raise ParameterError(f"unknown data set {name!r}: choose one of {known}, or give a path to a .npy file")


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
    if not os.path.isfile(path):
        raise StoreNotFoundError(f"no such file: {path!r} (INPUT is a data set name or a .npy file)")
    try:
        # Memory-mapped so that only what the build touches is read, and pickles are refused.
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise InvalidInputError(f"{path!r} is not a readable .npy file: {exc}") from None
    if not isinstance(array, np.ndarray):  # an .npz archive opens as a mapping of arrays
        raise InvalidInputError(f"{path!r} holds several arrays (.npz); save one (T, nz, ny, nx) array with np.save")
    if array.ndim != 4:
        hint = "; add a time axis with array[None]" if array.ndim == 3 else ""
        raise ShapeError(f"{path!r}: expected a 4-D (T, nz, ny, nx) array, got shape {array.shape}{hint}")
    return array
