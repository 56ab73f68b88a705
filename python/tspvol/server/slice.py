"""Axis-aligned slices through one step of the data, drawn with a transfer function's colour
map and range: the page shows one beside the volume to help choose the transfer function.

=========  ===========================================================  ==============
name       meaning                                                      default
=========  ===========================================================  ==============
t          time step, 0 to T-1                                          0
axis       the axis the plane is normal to: ``x``, ``y`` or ``z``       z
index      the plane's voxel index along ``axis``                       the middle one
cmap       matplotlib colour map name                                   viridis
range      colour range ``low,high``; empty: the default transfer       (see range)
           function's range (quantiles of the data)
scale      colour scale, ``linear`` or ``log``                          linear
=========  ===========================================================  ==============

The image's columns run along the first of the two other axes (in x, y, z order) and its rows
along the second, upwards (the last row is voxel 0): axis z gives x across and y up, axis y x
across and z up, axis x y across and z up. Missing voxels (NaN) are drawn in neutral grey.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..errors import ParameterError, StepOutOfRangeError
from ..transfer import TransferFunction
from ..tree import Tree

__all__ = ["SliceRequest", "parse_slice_request", "slice_image", "StepReader", "SLICE_KEYS", "MISSING_GREY"]

SLICE_KEYS = ("t", "axis", "index", "cmap", "range", "scale")
AXES = ("x", "y", "z")
#: The colour of a missing voxel.
MISSING_GREY = (128, 128, 128)
_INTEGER = re.compile(r"\s*[+-]?[0-9]{1,12}\s*")


@dataclass(frozen=True)
class SliceRequest:
    t: int
    axis: str
    index: int
    transfer_function: TransferFunction  # resolved: its range is the one drawn

    @property
    def plane_axes(self) -> tuple[str, str]:
        """The image's horizontal and vertical axes."""
        across, up = (a for a in AXES if a != self.axis)
        return across, up


def _integer(params: Mapping[str, str], name: str, what: str, default: int, low: int, high: int,
             error=ParameterError) -> int:
    text = params.get(name)
    if text is None or text.strip() == "":
        return default
    if not _INTEGER.fullmatch(text):
        raise ParameterError(f"{name}: {what} must be an integer, got {text!r}")
    value = int(text)
    if not low <= value <= high:
        raise error(f"{name}: {what} {value} is out of range: 0 to {high}")
    return value


def parse_slice_request(params: Mapping[str, str], tree: Tree) -> SliceRequest:
    unknown = sorted(set(params) - set(SLICE_KEYS))
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r}; known: {', '.join(SLICE_KEYS)}")
    T, nz, ny, nx = tree.shape
    t = _integer(params, "t", "the step", 0, 0, T - 1, StepOutOfRangeError)
    axis = (params.get("axis") or "z").strip().lower()
    if axis not in AXES:
        raise ParameterError(f"axis: choose x, y or z, got {axis!r}")
    n = {"x": nx, "y": ny, "z": nz}[axis]
    index = _integer(params, "index", f"the {axis} index", n // 2, 0, n - 1)
    value_range = None
    text = params.get("range")
    if text is not None and text.strip() != "":
        parts = text.split(",")
        try:
            value_range = tuple(float(p) for p in parts)
        except ValueError:
            value_range = ()
        if len(value_range) != 2 or not all(np.isfinite(value_range)):
            raise ParameterError(f"range: expected two numbers low,high, got {text!r}")
    scale = (params.get("scale") or "linear").strip()
    if scale not in ("linear", "log"):
        raise ParameterError(f"scale: choose linear or log, got {scale!r}")
    tf = TransferFunction((params.get("cmap") or "viridis").strip(), None, range=value_range, scale=scale)
    return SliceRequest(t, axis, index, tf.resolve(tree))


def slice_values(volume: np.ndarray, axis: str, index: int) -> np.ndarray:
    """The plane of a ``(nz, ny, nx)`` step as the image shows it (rows upwards)."""
    plane = {"z": lambda: volume[index], "y": lambda: volume[:, index, :], "x": lambda: volume[:, :, index]}[axis]()
    return plane[::-1]


def slice_image(volume: np.ndarray, request: SliceRequest) -> np.ndarray:
    """The slice as 8-bit RGB: the colour map over the range, missing voxels grey."""
    values = slice_values(volume, request.axis, request.index).astype(np.float64)
    missing = np.isnan(values)
    tf = request.transfer_function
    lo, hi = tf.range
    rgb = tf.colors(np.where(missing, lo, values), (lo, hi))
    out = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    out[missing] = MISSING_GREY
    return out


def describe(request: SliceRequest, tree: Tree) -> dict[str, Any]:
    """What the image shows: step, plane, its world position, the axes and the colour range."""
    a = "xyz".index(request.axis)
    across, up = request.plane_axes
    return {"t": request.t, "axis": request.axis, "index": request.index,
            "position": tree.origin[a] + request.index * tree.spacing[a],
            "across": across, "up": up, "range": list(request.transfer_function.range),
            "scale": request.transfer_function.scale}


class StepReader:
    """The last step read through the tree (a slider moving across planes reads it once)."""

    def __init__(self, tree: Tree):
        self.tree = tree
        self._lock = threading.Lock()
        self._step: tuple[int, np.ndarray] | None = None

    def read(self, t: int) -> np.ndarray:
        with self._lock:
            if self._step is None or self._step[0] != t:
                self._step = (t, self.tree.read_step(t))
            return self._step[1]
