"""Parsing of human-written sizes such as ``"512MB"``."""

from __future__ import annotations

import re

from .errors import InputTypeError, ParameterError

_UNITS = {
    "": 1, "b": 1,
    "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
    "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40,
    "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40,
}


def parse_bytes(value: int | str, what: str = "memory_budget") -> int:
    """Bytes from an int or a string like ``"512MB"``, ``"1.5 GiB"`` or ``"300m"``."""
    if isinstance(value, bool):
        raise InputTypeError(f"{what} must be a number of bytes or a string such as '512MB', got {value!r}")
    if isinstance(value, int):
        n = value
    elif isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([A-Za-z]*)\s*", value)
        if not m or m.group(2).lower() not in _UNITS:
            raise ParameterError(f"{what}: cannot read {value!r}; write bytes or a size such as '512MB' or '2GiB'")
        n = int(float(m.group(1)) * _UNITS[m.group(2).lower()])
    else:
        raise InputTypeError(f"{what} must be a number of bytes or a string such as '512MB', got {type(value).__name__}")
    if n <= 0:
        raise ParameterError(f"{what} must be positive, got {value!r}")
    return n
