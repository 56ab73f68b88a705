"""Steps in files of their own (``.npy`` or raw), raw files holding every step, and the order
of numbered step files."""

from __future__ import annotations

import os
import re
from typing import Any, Sequence

import numpy as np

from ..errors import InputTypeError, InvalidInputError, ParameterError, ShapeError, StoreNotFoundError
from .arrays import ArrayReader, has_npy_magic, npy_header
from .base import Reader, numeric_dtype, shown, warn


class StepFilesReader(Reader):
    """One file per step: ``.npy`` files holding ``(nz, ny, nx)``, or raw files of the given
    ``shape`` ``(nz, ny, nx)`` and ``dtype`` (any byte order, e.g. ``">f4"``).

    The files are read in the order given (:func:`open_reader` sorts directories and globs
    in natural order and checks the numbering). Every file's shape and dtype (from the .npy
    headers, or the raw files' sizes) are checked before anything is read, and each again
    as it is read. ``files`` holds the absolute paths; messages name them as given."""

    def __init__(self, files: Sequence[str | os.PathLike], *, kind: str = "npy", shape=None, dtype=None,
                 description: str | None = None):
        if kind not in ("npy", "raw"):
            raise ParameterError(f"kind must be 'npy' or 'raw', got {kind!r}")
        self._shown = [shown(f) for f in files]
        self.description = description or f"{kind} series of {len(self._shown)} files"
        if not self._shown:
            raise StoreNotFoundError(f"{self.description}: no step files")
        self.files = [os.path.abspath(f) for f in self._shown]
        self.kind = kind
        for t, path in enumerate(self.files):
            if not os.path.isfile(path):
                raise StoreNotFoundError(f"{self._where_file(t)}: no such file")
        if kind == "npy":
            if shape is not None or dtype is not None:
                raise ParameterError(f"{self.description}: shape and dtype apply to raw files only; .npy files carry their own")
            step_shape, step_dtype = self._check_npy_headers()
        else:
            step_shape, step_dtype = raw_layout(shape, dtype, self._shown[0])
            self._raw_dtype = step_dtype  # as stored, byte order included
            warn_raw_layout(self.files[0], self._shown[0], step_shape, step_dtype)
            self._check_raw_sizes(step_shape, step_dtype)
        self._set_series((len(self.files), *step_shape), step_dtype)

    def _where_file(self, t: int) -> str:
        return f"step {t} (file {self._shown[t]}) of {self.description}"

    def _step_source(self, t: int) -> str | None:
        return f"file {self._shown[t]}"

    def _check_npy_headers(self) -> tuple[tuple[int, ...], np.dtype]:
        first_shape = first_dtype = None
        for t, path in enumerate(self.files):
            where = self._where_file(t)
            shape, _, dtype = npy_header(path, where)
            if len(shape) != 3:
                raise ShapeError(f"{where}: a step file holds one (nz, ny, nx) step, got shape {shape}")
            if dtype.kind not in "iuf":
                raise InputTypeError(f"{where}: dtype {dtype} is not numeric (tspvol reads integers or floats)")
            if first_shape is None:
                first_shape, first_dtype = shape, dtype
            elif shape != first_shape:
                raise ShapeError(f"{where}: shape {shape}, but step 0 ({self._shown[0]}) has {first_shape}")
            elif dtype.newbyteorder("=") != first_dtype.newbyteorder("="):
                raise InputTypeError(f"{where}: dtype {dtype}, but step 0 ({self._shown[0]}) has {first_dtype}")
        return first_shape, first_dtype

    def _check_raw_sizes(self, shape: tuple[int, int, int], dtype: np.dtype) -> None:
        expected = int(np.prod(shape)) * dtype.itemsize
        for t, path in enumerate(self.files):
            size = os.path.getsize(path)
            if size != expected:
                raise ShapeError(
                    f"{self._where_file(t)}: {size} bytes, but shape {shape} of {dtype} needs {expected}"
                    f"{_raw_size_hint(size, dtype)}"
                )

    def _read(self, t: int) -> np.ndarray:
        path = self.files[t]
        where = self._where_file(t)
        if not os.path.isfile(path):
            raise StoreNotFoundError(f"{where}: no such file (it was there when the series was opened)")
        try:
            if self.kind == "npy":
                return np.load(path, allow_pickle=False)
            count = int(np.prod(self.shape[1:]))
            data = np.fromfile(path, dtype=self._raw_dtype, count=count)
        except (ValueError, OSError) as exc:
            raise InvalidInputError(f"{where}: cannot be read: {exc}") from None
        if data.size != count:
            raise ShapeError(f"{where}: {data.size} values, expected {count} = {self.shape[1:]}")
        return data.reshape(self.shape[1:])


# ============================================================================ raw layout
def raw_layout(shape: Any, dtype: Any, path: str, ranks: tuple[int, ...] = (3,)) -> tuple[tuple[int, ...], np.dtype]:
    """The user's raw ``shape`` and ``dtype``, validated (``path`` as written, for messages)."""
    want = " or ".join("(nz, ny, nx)" if r == 3 else "(T, nz, ny, nx)" for r in ranks)
    missing = [name for name, value in (("shape", shape), ("dtype", dtype)) if value is None]
    if missing:
        raise ParameterError(
            f"raw file {path}: give {' and '.join(missing)} to read it "
            f"(shape={want} of the stored array, x fastest, and dtype such as 'float32' or '<u2')"
        )
    try:
        shape = tuple(int(n) for n in shape)
    except (TypeError, ValueError):
        raise ParameterError(f"raw file {path}: shape must be integers (nz, ny, nx), got {shape!r}") from None
    if len(shape) not in ranks or min(shape) < 1:
        raise ParameterError(f"raw file {path}: shape must be {want} of positive integers, got {shape}")
    return shape, numeric_dtype(dtype, f"raw file {path}", invalid=ParameterError)


def _raw_size_hint(size: int, dtype: np.dtype) -> str:
    if size % dtype.itemsize:
        return f" (not a whole number of {dtype} values)"
    return f" (the file holds {size // dtype.itemsize} values of {dtype})"


def raw_file(path: str | os.PathLike, shape: Any, dtype: Any) -> ArrayReader:
    """One raw file holding every step: ``shape`` is ``(T, nz, ny, nx)``, or ``(nz, ny, nx)``
    with T taken from the file's size."""
    given = shown(path)
    path = os.path.abspath(given)
    shape, stored = raw_layout(shape, dtype, given, ranks=(3, 4))
    warn_raw_layout(path, given, shape[-3:], stored)
    size = os.path.getsize(path)
    step_bytes = int(np.prod(shape[-3:])) * stored.itemsize
    if len(shape) == 3:
        if size == 0 or size % step_bytes:
            raise ShapeError(
                f"raw file {given}: {size} bytes is not a whole number of steps of shape {shape} "
                f"of {stored} ({step_bytes} bytes each){_raw_size_hint(size, stored)}"
            )
        shape = (size // step_bytes, *shape)
    elif size != shape[0] * step_bytes:
        raise ShapeError(
            f"raw file {given}: {size} bytes, but shape {shape} of {stored} needs {shape[0] * step_bytes}"
            f"{_raw_size_hint(size, stored)}"
        )
    array = np.memmap(path, dtype=stored, mode="r", shape=shape)
    return ArrayReader(array, description=f"raw file {given} ({stored}, {' x '.join(map(str, shape[1:]))} per step)")


# ----------------------------------------------------------------------------- layout hints
# A run of three sizes in a file name, e.g. "skull_256x256x256_uint8.raw" (nx x ny x nz).
_SIZES_IN_NAME = re.compile(r"(?<![0-9])(\d+)[x×](\d+)[x×](\d+)(?![0-9])", re.IGNORECASE)
_DTYPE_WORDS = ("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
                "float16", "float32", "float64")


def warn_raw_layout(path: str, given: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    """Warns when what the file says disagrees with the raw ``shape`` ``(nz, ny, nx)`` and
    ``dtype`` given for it: a ``.npy`` header at its start, a sibling MetaImage (``.mhd``)
    or NRRD (``.nhdr``) header with other sizes, or sizes and a dtype in its name that the
    given ones reorder or contradict."""
    shape = tuple(shape)
    if has_npy_magic(path):
        try:
            npy_shape, _, npy_dtype = npy_header(path, given)
            what = f" (shape {npy_shape}, dtype {npy_dtype})"
        except (InputTypeError, InvalidInputError):
            what = ""
        warn(f"raw file {given}: it is a .npy file{what}, whose header would be read as data; "
             f"leave out shape and dtype to read it as .npy")
        return
    for header, sizes in _sidecar_sizes(path):
        expected = tuple(reversed(sizes))
        if expected != shape:
            reordered = "reorders" if sorted(expected) == sorted(shape) else "disagrees with"
            warn(f"raw file {given}: shape (nz, ny, nx) = {shape} {reordered} the sizes of its header "
                 f"{os.path.basename(header)} ({' x '.join(map(str, sizes))}, x first); did you mean shape={expected}?")
        return
    name = os.path.basename(given)
    match = _SIZES_IN_NAME.search(name)
    if match:
        expected = tuple(int(n) for n in reversed(match.groups()))
        if expected != shape and sorted(expected) == sorted(shape):
            warn(f"raw file {given}: shape (nz, ny, nx) = {shape} reorders the sizes {match.group()} of its "
                 f"name, which usually reads nx x ny x nz; did you mean shape={expected}?")
    words = [w for w in re.split(r"[^a-z0-9]+", name.lower()) if w in _DTYPE_WORDS]
    if len(words) == 1 and np.dtype(words[0]) != dtype.newbyteorder("="):
        warn(f"raw file {given}: dtype {dtype} is given, but its name says {words[0]}")


def _sidecar_sizes(path: str) -> list[tuple[str, tuple[int, int, int]]]:
    """``(header, (nx, ny, nz))`` from a MetaImage ``.mhd`` or detached NRRD ``.nhdr`` header
    named like the raw file (``vol.raw`` beside ``vol.mhd``)."""
    stem = os.path.splitext(path)[0]
    found = []
    for suffix, key in ((".mhd", r"DimSize\s*="), (".nhdr", r"sizes\s*:")):
        header = stem + suffix
        if not os.path.isfile(header):
            continue
        try:
            with open(header, "r", encoding="latin-1") as f:
                content = f.read(64 * 1024)
        except OSError:
            continue
        match = re.search(rf"^\s*{key}\s*([0-9 \t]+)$", content, re.MULTILINE | re.IGNORECASE)
        sizes = match.group(1).split() if match else []
        if len(sizes) >= 3:
            found.append((header, tuple(int(n) for n in sizes[:3])))
    return found


# ============================================================================ numbering
_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> list:
    """Sort key putting ``step_2`` before ``step_10``: digit runs compare as numbers."""
    parts = _DIGITS.split(name)
    return [int(p) if i % 2 else p for i, p in enumerate(parts)]


def _numbering(path: str) -> tuple[str, str, int | None, int]:
    """``(prefix, suffix, number, digits)``: the path split around its last run of digits."""
    runs = list(_DIGITS.finditer(path))
    if not runs:
        return path, "", None, 0
    last = runs[-1]
    return path[: last.start()], path[last.end():], int(last.group()), len(last.group())


def order_step_files(files: Sequence[str], where: str) -> list[str]:
    """The files of one numbered series in natural order (as given, absolute or not); refuses
    several series mixed together, a number that appears twice, and a number missing from the
    sequence."""
    files = sorted((shown(f) for f in files), key=natural_key)
    numbered = [_numbering(f) for f in files]
    series: dict[str, list] = {}  # shown pattern -> [file count, glob]
    for prefix, suffix, number, _ in numbered:
        pattern = prefix + "#" + suffix if number is not None else prefix
        series.setdefault(pattern, [0, prefix + "*" + suffix if number is not None else prefix])[0] += 1
    if len(series) > 1:
        listed = ", ".join(f"{os.path.basename(k)} ({n} files)" for k, (n, _) in sorted(series.items())[:6])
        hint = max(series.values(), key=lambda v: v[0])[1]
        raise ParameterError(
            f"{where}: the files form several series: {listed}; select one with a glob such as {hint!r}"
        )
    if len(files) < 2 or numbered[0][2] is None:
        return files
    pairs = list(zip(numbered, numbered[1:]))
    for (fa, fb), ((_, _, a, _), (_, _, b, _)) in zip(zip(files, files[1:]), pairs):
        if a == b:
            raise InvalidInputError(
                f"{where}: {os.path.basename(fa)} and {os.path.basename(fb)} have the same step number {a}"
            )
    stride = min(b[2] - a[2] for a, b in pairs)
    for (prefix, suffix, a, digits), (_, _, b, _) in pairs:
        gap = b - a
        # A difference that is not a multiple of the stride is irregular output (adaptive time
        # steps numbered by iteration), not a missing file.
        if gap > stride and gap % stride == 0:
            def name(n: int) -> str:
                return os.path.basename(prefix + str(n).zfill(digits) + suffix)

            missing = [name(n) for n in range(a + stride, b, stride)]
            listed = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            raise InvalidInputError(
                f"{where}: step files missing from the numbered sequence: {listed} "
                f"(between {name(a)} and {name(b)}); pass the files as a list to read them anyway"
            )
    return files
