"""Every exception tspvol raises.

Input errors subclass :class:`ValueError` (a step out of range also subclasses
:class:`IndexError`), wrong argument types subclass :class:`TypeError`, a missing
store subclasses :class:`FileNotFoundError` and a missing optional package
:class:`ImportError`, so ordinary ``except ValueError`` code keeps working.  The Rust core reports a typed error kind; the binding maps each
kind onto one class here and nowhere else.
"""

from __future__ import annotations

__all__ = [
    "TspvolError",
    "InvalidInputError",
    "ShapeError",
    "NonFiniteError",
    "ParameterError",
    "StepOutOfRangeError",
    "CameraError",
    "InputTypeError",
    "StoreNotFoundError",
    "StoreError",
    "MissingDependencyError",
    "ClusterError",
]


class TspvolError(Exception):
    """Base class of every tspvol error."""


class InvalidInputError(TspvolError, ValueError):
    """An argument or input value that tspvol cannot accept."""


class ShapeError(InvalidInputError):
    """An array of the wrong rank, or with an empty axis."""


class NonFiniteError(InvalidInputError):
    """NaN or Inf in the input; the message names the step and the first bad voxel."""


class ParameterError(InvalidInputError):
    """A setting out of its domain: metric, brick size, tolerance, image size, transfer function."""


class StepOutOfRangeError(InvalidInputError, IndexError):
    """A time step outside ``[0, T-1]``."""


class CameraError(InvalidInputError):
    """A camera that cannot see the volume (degenerate, or inside/behind it when orthographic)."""


class InputTypeError(TspvolError, TypeError):
    """An argument of the wrong type (for example a non-numeric array)."""


class StoreNotFoundError(TspvolError, FileNotFoundError):
    """A store or input file that does not exist."""


class StoreError(InvalidInputError):
    """A store that is incomplete, corrupted or of an unknown format."""


class MissingDependencyError(TspvolError, ImportError):
    """An optional package that reading an input needs (xarray, netCDF4/h5netcdf, h5py, vtk)
    cannot be imported; the message names the extra to install."""


class ClusterError(InvalidInputError):
    """A Dask scheduler that cannot be reached (a bad address, nothing listening, no workers),
    or a cluster that cannot do what was asked (a store its workers cannot reach)."""
