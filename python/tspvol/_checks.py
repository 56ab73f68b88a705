"""The type checks of the Python API, written once: every public function takes its numbers
through these, so a wrong type is an ``InputTypeError`` naming the parameter (never a bare
``TypeError`` from ``float()``). What values are allowed is the core's to say."""

from __future__ import annotations

import numbers
from typing import Any

from .errors import InputTypeError

__all__ = ["integer", "real", "reals", "flag"]


def integer(value: Any, what: str) -> int:
    """An integer (numpy's included, bool not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{what} must be an integer, got {value!r}")
    return int(value)


def real(value: Any, what: str) -> float:
    """A real number (numpy's included, bool not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{what} must be a number, got {value!r}")
    return float(value)


def reals(value: Any, count: int, what: str, form: str = "(x, y, z)") -> tuple[float, ...]:
    """``count`` real numbers from any sequence (a tuple, a list, a numpy array)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise InputTypeError(f"{what} must be {count} numbers {form}, got {value!r}")
    v = tuple(value)
    if len(v) != count or any(isinstance(x, bool) or not isinstance(x, numbers.Real) for x in v):
        raise InputTypeError(f"{what} must be {count} numbers {form}, got {value!r}")
    return tuple(float(x) for x in v)


def flag(value: Any, what: str) -> bool:
    """True or False (numpy's bool included; not a string such as "no", nor a number)."""
    if type(value).__name__ == "bool_":  # numpy.bool_
        value = bool(value)
    if not isinstance(value, bool):
        raise InputTypeError(f"{what} must be True or False, got {value!r}")
    return value
