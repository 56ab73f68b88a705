"""The reader interface, the checks every step goes through, and the helpers all readers share."""

from __future__ import annotations

import abc
import importlib
import math
import numbers
import os
import warnings
from typing import Any, Iterator, Sequence

import numpy as np

from ..errors import (
    InputTypeError,
    MissingDependencyError,
    NonFiniteError,
    ParameterError,
    ShapeError,
    StepOutOfRangeError,
    StoreNotFoundError,
)

# What to install for the readers of simulation formats (pyproject's optional dependencies).
IO_EXTRA = "pip install 'tspvol[io]'"
# The attributes every reader has, None where the input does not say (see the package docstring).
METADATA = ("name", "long_name", "units", "spacing", "origin", "times", "time_units")


class ReaderWarning(UserWarning):
    """An input that is read, but perhaps not as meant (a raw shape that reorders the one a
    header states, a non-uniform coordinate, an attribute that cannot be used)."""


def warn(message: str) -> None:
    warnings.warn(message, ReaderWarning, stacklevel=3)


# ============================================================================ the interface
class Reader(abc.ABC):
    """A ``(T, nz, ny, nx)`` time series that is read one step at a time.

    Subclasses set the attributes in their constructor (after validating the whole input
    they can see cheaply) and implement :meth:`_read`; :meth:`read_step` checks every step
    the same way for all of them. A reader converts to a numpy array (``np.asarray(reader)``
    reads every step), so :func:`tspvol.build` accepts one wherever it accepts an array.
    """

    shape: tuple[int, int, int, int]
    dtype: np.dtype
    description: str = "series"
    name: str | None = None
    long_name: str | None = None
    units: str | None = None
    spacing: tuple[float, float, float] | None = None
    origin: tuple[float, float, float] | None = None
    times: np.ndarray | None = None
    time_units: str | None = None

    # ------------------------------------------------------------------ public
    def read_step(self, t: int) -> np.ndarray:
        """Step ``t`` as a C-contiguous ``(nz, ny, nx)`` array of ``dtype``; NaN marks a
        missing voxel.

        Reads that step alone. The array may be a read-only view of the source (memory-mapped
        files, arrays): copy it before writing to it."""
        t = self._step_index(t)
        step = self._read(t)
        return self._checked(step, t)

    def metadata(self) -> dict[str, Any]:
        """``name``, ``long_name``, ``units``, ``spacing``, ``origin``, ``times`` and
        ``time_units`` as a dict (None where the input does not say)."""
        return {key: getattr(self, key) for key in METADATA}

    def __len__(self) -> int:
        return self.shape[0]

    def __iter__(self) -> Iterator[np.ndarray]:
        """The steps in order, each read as it is reached."""
        for t in range(len(self)):
            yield self.read_step(t)

    @property
    def ndim(self) -> int:
        return 4

    @property
    def nbytes(self) -> int:
        """Bytes of the whole series in ``dtype``."""
        return int(np.prod(self.shape)) * self.dtype.itemsize

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        """Every step stacked into one ``(T, nz, ny, nx)`` array (always a new array)."""
        if copy is False:
            raise ValueError(f"{self.description}: reading the steps into an array always copies")
        # Filled step by step in the requested dtype, so that only one whole copy exists.
        out = np.empty(self.shape, dtype=self.dtype if dtype is None else dtype)
        for t in range(len(self)):
            out[t] = self.read_step(t)
        return out

    def close(self) -> None:
        """Releases open files; reading afterwards is undefined."""

    def __enter__(self) -> "Reader":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __repr__(self) -> str:
        T, nz, ny, nx = self.shape
        return f"<{type(self).__name__} {self.description}: {T} steps of {nz} x {ny} x {nx} {self.dtype}>"

    # ------------------------------------------------------------------ for subclasses
    @abc.abstractmethod
    def _read(self, t: int) -> np.ndarray:
        """Step ``t`` (already range-checked) as the source gives it."""

    def _step_source(self, t: int) -> str | None:
        """The file that holds step ``t`` when the steps are in separate files."""
        return None

    def where(self, t: int) -> str:
        """``step t of DESCRIPTION`` (with the step's own file), for messages."""
        source = self._step_source(t)
        return f"step {t} ({source}) of {self.description}" if source else f"step {t} of {self.description}"

    def _set_series(self, shape: Sequence[int], dtype: Any, *, spacing=None, origin=None, times=None,
                    time_units=None, name=None, long_name=None, units=None) -> None:
        """Validates and sets the attributes every reader has."""
        shape = tuple(int(n) for n in shape)
        if len(shape) != 4:
            raise ShapeError(f"{self.description}: expected (T, nz, ny, nx), got shape {shape}")
        if 0 in shape:
            raise ShapeError(f"{self.description}: the series has an empty axis, shape {shape} (T, nz, ny, nx)")
        self.shape = shape  # type: ignore[assignment]
        self.dtype = numeric_dtype(dtype, self.description).newbyteorder("=")
        self.spacing = None if spacing is None else vector3(spacing, "spacing", self.description, positive=True)
        self.origin = None if origin is None else vector3(origin, "origin", self.description)
        if times is not None:
            times = np.asarray(times)
            if times.shape != (shape[0],):
                raise ShapeError(f"{self.description}: {times.size} times for {shape[0]} steps")
        self.times = times
        self.time_units = text(time_units)
        self.name, self.long_name, self.units = text(name), text(long_name), text(units)

    def _step_index(self, t: Any) -> int:
        if isinstance(t, bool) or not isinstance(t, numbers.Integral):
            raise InputTypeError(f"{self.description}: step must be an integer, got {t!r}")
        if not 0 <= t < self.shape[0]:
            raise StepOutOfRangeError(
                f"step {t} is out of range: {self.description} has steps 0 to {self.shape[0] - 1}"
            )
        return int(t)

    def _checked(self, step: Any, t: int) -> np.ndarray:
        step = np.asarray(step)
        if step.shape != self.shape[1:]:
            raise ShapeError(
                f"{self.where(t)}: shape {step.shape}, expected (nz, ny, nx) = {self.shape[1:]} as in step 0"
            )
        if step.dtype.kind not in "iuf":
            raise InputTypeError(f"{self.where(t)}: dtype {step.dtype} is not numeric (tspvol reads integers or floats)")
        if step.dtype.newbyteorder("=") != self.dtype:
            raise InputTypeError(f"{self.where(t)}: dtype {step.dtype}, expected {self.dtype} as in step 0")
        if not step.dtype.isnative:
            step = step.astype(self.dtype)
        step = np.ascontiguousarray(step)
        check_no_inf(step, self.where(t))
        return step


def check_no_inf(step: np.ndarray, where: str) -> None:
    """Refuses +/-Inf naming the first one (z, y, x); NaN is a missing voxel and passes."""
    if step.dtype.kind != "f" or step.size == 0:
        return
    # fmax/fmin skip NaN and allocate nothing: two passes tell whether any value is infinite,
    # and only then is a mask made to find the first one.
    if not (math.isinf(np.fmax.reduce(step, axis=None)) or math.isinf(np.fmin.reduce(step, axis=None))):
        return
    bad = np.isinf(step)
    count = int(np.count_nonzero(bad))
    flat = int(np.argmax(bad.reshape(-1)))
    z, y, x = np.unravel_index(flat, step.shape)
    value = "+Inf" if step.reshape(-1)[flat] > 0 else "-Inf"
    more = f" ({count} infinite voxels in the step)" if count > 1 else ""
    raise NonFiniteError(
        f"{where}: {value} at voxel (z, y, x) = ({z}, {y}, {x}){more}; tspvol reads finite values, "
        f"with NaN for a missing voxel (e.g. np.where(np.isinf(a), np.nan, a))"
    )


# ============================================================================ shared helpers
def numeric_dtype(dtype: Any, where: str, invalid: type[Exception] = InputTypeError) -> np.dtype:
    """``dtype`` checked to be numeric, byte order as given; ``invalid`` is raised for what is no
    dtype at all (a wrong type for an array's dtype, a bad parameter where the user spelt it out)."""
    try:
        dtype = np.dtype(dtype)
    except TypeError as exc:
        raise invalid(f"{where}: {dtype!r} is not a dtype: {exc}") from None
    if dtype.kind not in "iuf":
        raise InputTypeError(f"{where}: dtype {dtype} is not numeric (tspvol reads integers or floats)")
    return dtype


def vector3(value: Any, what: str, where: str, positive: bool = False) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: {what} must be three numbers (x, y, z), got {value!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v) or (positive and min(v) <= 0):
        kind = "positive numbers" if positive else "finite numbers"
        raise ParameterError(f"{where}: {what} must be three {kind} (x, y, z), got {value!r}")
    return v  # type: ignore[return-value]


def text(value: Any) -> str | None:
    """An attribute as a ``str``: bytes decoded, a one-element array unwrapped; None stays None."""
    if value is None:
        return None
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(-1)[0]
    if isinstance(value, (bytes, np.bytes_)):
        value = bytes(value).decode("utf-8", errors="replace")
    value = str(value).strip()
    return value or None


def shown(path: Any) -> str:
    """A path as the user wrote it, for messages."""
    return os.fspath(path)


def existing_file(path: Any, what: str) -> str:
    """``path`` made absolute, refused naming it as written when there is no such file."""
    given = shown(path)
    path = os.path.abspath(given)
    if not os.path.isfile(path):
        raise StoreNotFoundError(f"no such file: {given!r} ({what})")
    return path


def optional_import(module: str, purpose: str, *, package: str | None = None, install: str = IO_EXTRA):
    """``module``, or a :class:`MissingDependencyError` saying what ``purpose`` needs and what to
    install. Imported only when an input needs it, so ``import tspvol`` does not need the
    optional packages."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        package = package or module.split(".")[0]
        reason = (str(exc).splitlines() or [""])[0][:200]
        raise MissingDependencyError(
            f"{purpose} needs the {package} package, which cannot be imported ({reason}): {install}"
        ) from exc
