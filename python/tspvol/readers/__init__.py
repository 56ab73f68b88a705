"""Readers: a time series stored in files, read one step at a time.

Every reader follows :class:`Reader`: ``shape`` ``(T, nz, ny, nx)`` (x fastest), ``dtype``,
a ``description`` naming what is read, the metadata below, and ``read_step(t)``, which reads
step ``t`` alone and returns a C-contiguous ``(nz, ny, nx)`` array of ``dtype`` (in native
byte order). :func:`open_reader` picks the reader for a path, a glob, a list of files, an
xarray object or an array, by the table :data:`FORMATS`:

======================================  ==================================================
``series.npy``                          one ``(T, nz, ny, nx)`` array, memory-mapped
``steps/`` or ``"steps/rho_*.npy"``     per-step ``.npy`` files ``(nz, ny, nx)``, in natural
                                        order (``rho_2`` before ``rho_10``)
``steps/`` or ``"steps/*.raw"``         per-step raw files, with ``shape=(nz, ny, nx)`` and
                                        ``dtype``; one raw file holds all steps
``data.nc``, ``data.h5``, ``data.zarr`` NetCDF, HDF5 and Zarr through xarray, ``var=NAME``
``"data.nc:rho"``                       the same, the variable named after a colon
``series.pvd``, ``[a.vti, b.vti]``      VTK image data (point data array ``var``)
an xarray ``Dataset`` or ``DataArray``  :class:`XarrayReader` (a Dataset with ``var``)
an array (numpy, memmap, zarr, h5py)    :class:`ArrayReader`, indexed one step at a time
======================================  ==================================================

The options are ``var`` (NetCDF, HDF5, Zarr, VTK, xarray objects), ``time_dim`` (NetCDF,
HDF5, Zarr, xarray objects), ``shape`` and ``dtype`` (raw files); an option the input does
not take is refused, naming it. A package that a format needs and that is not installed
(xarray, netCDF4 or h5netcdf, h5py, vtk) raises :class:`tspvol.errors.MissingDependencyError`
(``pip install 'tspvol[io]'``); they are imported only when such an input is opened.

Metadata: every reader has these attributes (``metadata()`` returns them as a dict), None
where the input does not say:

==============  ==================================================================
``name``        the variable (NetCDF, HDF5, Zarr, xarray), the point data array (VTK),
                the dataset's or array's own name (h5py, zarr); None for ``.npy``,
                raw files and numpy arrays
``long_name``   the ``long_name`` attribute
``units``       the ``units`` attribute
``spacing``     ``(sx, sy, sz)``: uniform coordinates (xarray), the image data (VTK),
                else the grid attributes below
``origin``      ``(x0, y0, z0)``, the position of voxel (0, 0, 0), from the same places
``times``       one value per step: the time coordinate (xarray; datetime64 for CF
                dates, cftime dates where datetime64 cannot hold them: calendars such as
                noleap and 360_day, years beyond 1678 to 2262), the ``timestep``
                attributes of a ``.pvd``, or a 1-D array named like time beside the
                variable (HDF5, Zarr group)
``time_units``  the ``units`` attribute of that time coordinate or array (for decoded
                CF dates the units they were stored in, e.g. ``days since 2000-01-01``)
==============  ==================================================================

Grid attributes, read when no coordinate gives the grid (HDF5 datasets, zarr and netCDF
variables without coordinates, h5py and zarr arrays), on the variable first and then on its
group: ``spacing`` (three numbers, x y z), else ``element_size_um`` (three numbers, z y x,
as ImageJ and ilastik write it), else ``dx``, ``dy`` and ``dz`` together; ``origin`` (three
numbers, x y z). An attribute that is not three finite numbers (positive for spacing) is
ignored with a warning.

Missing voxels: NaN is a legal value and means a missing voxel (land in an ocean model, a
solid body in a flow). Values equal to a CF ``_FillValue`` or ``missing_value`` (decoded by
xarray, and applied by the readers to h5py, zarr and netCDF4 arrays carrying those
attributes) and the masked voxels of a numpy masked array read as NaN; integer data with a
fill value then reads as float32.

Step files in a directory or a glob are numbered by the last run of digits in their names;
a number missing from the sequence (``step_0, step_1, step_3``) is refused, and so is a
directory that holds several series (``rho_*.npy`` beside ``p_*.npy``). The numbers may
advance by any constant stride (``out_0000, out_0010, ...``); a list of files is read in
the order given. A raw shape or dtype that disagrees with what the file says (a ``.npy``
header at its start, the sizes of a sibling ``.mhd`` or ``.nhdr`` header, sizes such as
``256x128x64`` or a dtype such as ``uint8`` in its name, read nx x ny x nz) is warned about.

NetCDF / HDF5 / Zarr: the variable is ``var`` (chosen automatically when the file has
exactly one 4-D variable; otherwise the error lists the candidates; ``group/name`` opens a
group). The time dimension is ``time_dim``, or else the one dimension named like time
(``time``, ``t``, ``step``, ...; or with ``axis="T"`` / ``standard_name="time"``), or else
the first. The other three are (z, y, x) in the order stored, except that dimensions named
``x``, ``y`` and ``z`` (or with ``axis`` attributes X, Y, Z) are transposed into (z, y, x)
whatever their stored order (the description then says so). Uniform 1-D coordinates give
``spacing`` and ``origin`` (an axis without a coordinate counts as spacing 1 from 0; a
non-uniform or decreasing coordinate gives ``None`` and a warning). Values are decoded the
CF way (``scale_factor``, ``_FillValue``), so ``dtype`` is the decoded one. A Zarr group
whose arrays have no dimension names is read with zarr: its arrays are time first.

VTK: ``.vti`` files (``vtkXMLImageDataReader``), from a ``.pvd`` collection (whose
``timestep`` attributes give ``times``, sorted) or a list or glob of files. The array is the
point data array ``var``, by default the active scalars or the only array. ``spacing`` and
``origin`` come from the image data (the origin moved to the first point of the extent).

Every step is checked as it is read: its shape against ``shape``, its dtype, and +/-Inf,
which is refused naming the step, the file and the first bad voxel ``(z, y, x)``. Messages
name paths as they were given. Warnings are :class:`ReaderWarning`.
"""

from __future__ import annotations

import glob as globlib
import os
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, Sequence

from ..errors import InvalidInputError, ParameterError, StoreNotFoundError
from .arrays import ArrayReader, NpyReader, has_npy_magic
from .attributes import TIME_NAMES
from .base import METADATA, Reader, ReaderWarning, shown
from .stepfiles import StepFilesReader, natural_key, order_step_files, raw_file
from .vtk import VtiSeriesReader, read_pvd
from .xarray import (
    HDF5_SUFFIXES,
    NETCDF_SUFFIXES,
    UNIFORM_RTOL,
    ZARR_MARKERS,
    XarrayReader,
    is_zarr_store,
    open_xarray_file,
    open_zarr,
)

__all__ = [
    "Reader",
    "ReaderWarning",
    "ArrayReader",
    "NpyReader",
    "StepFilesReader",
    "XarrayReader",
    "VtiSeriesReader",
    "Format",
    "FORMATS",
    "METADATA",
    "open_reader",
    "natural_key",
    "order_step_files",
    "read_pvd",
    "NETCDF_SUFFIXES",
    "HDF5_SUFFIXES",
    "ZARR_MARKERS",
    "TIME_NAMES",
    "UNIFORM_RTOL",
]

# ============================================================================ the table
@dataclass(frozen=True)
class Format:
    """One kind of input file: its name in messages, the name endings that select it, the
    :func:`open_reader` options it takes (passed to the openers by name), and its openers:
    ``open(path, **options)`` for one path (as the user wrote it), ``open_steps(files,
    description=..., **options)`` for step files (None when a series of such files is not
    read)."""

    name: str
    suffixes: tuple[str, ...]
    options: tuple[str, ...]
    open: Callable[..., Reader]
    open_steps: Callable[..., Reader] | None = None


def _npz(path: str) -> Reader:
    raise InvalidInputError(f"{path}: an .npz archive holds several arrays; save one (T, nz, ny, nx) array with np.save")


def _pvd(path: str, var: str | None = None) -> Reader:
    files, times = read_pvd(path)
    return VtiSeriesReader(files, var=var, times=times, description=f"VTK series {path}")


FORMATS: tuple[Format, ...] = (
    Format(".npy file", (".npy",), (), NpyReader, partial(StepFilesReader, kind="npy")),
    Format("NetCDF", NETCDF_SUFFIXES, ("var", "time_dim"), partial(open_xarray_file, kind="NetCDF")),
    Format("HDF5", HDF5_SUFFIXES, ("var", "time_dim"), partial(open_xarray_file, kind="HDF5")),
    Format("Zarr", (".zarr",), ("var", "time_dim"), open_zarr),
    Format("VTK collection", (".pvd",), ("var",), _pvd),
    Format("VTK file", (".vti",), ("var",),
           lambda path, var=None: VtiSeriesReader([path], var=var, description=f"VTK file {path}"), VtiSeriesReader),
    Format(".npz archive", (".npz",), (), _npz),
)
# Files of any other name, given shape and dtype.
RAW = Format("raw file", (), ("shape", "dtype"), raw_file, partial(StepFilesReader, kind="raw"))
_BY_SUFFIX = {suffix: f for f in FORMATS for suffix in f.suffixes}
_NPY = _BY_SUFFIX[".npy"]


# ============================================================================ open_reader
def open_reader(spec: Any, *, var: str | None = None, time_dim: str | None = None,
                shape: Sequence[int] | None = None, dtype: Any = None) -> Reader:
    """The reader for ``spec``: a path (file, directory, glob; ``PATH:VAR`` names the
    variable), a list of step files, an xarray Dataset (with ``var``) or DataArray, an array,
    or a reader (returned as it is).

    ``var`` names the variable (NetCDF, HDF5, Zarr, xarray) or point data array (VTK);
    ``time_dim`` the time dimension (NetCDF, HDF5, Zarr, xarray); ``shape`` ``(nz, ny, nx)``
    and ``dtype`` describe raw files. An option that the input does not take is refused."""
    options = {"var": var, "time_dim": time_dim, "shape": shape, "dtype": dtype}
    if isinstance(spec, Reader):
        _options_for(options, (), spec.description)
        return spec
    if _is_xarray(spec):
        label = f"xarray {type(spec).__name__}"
        return XarrayReader(spec, **_options_for(options, ("var", "time_dim"), label), label=label)
    if isinstance(spec, (str, os.PathLike)):
        path, options["var"] = _split_variable(shown(spec), var)
        return _open_path(path, options)
    if isinstance(spec, (list, tuple)) and spec and all(isinstance(s, (str, os.PathLike)) for s in spec):
        files = [shown(s) for s in spec]
        return _open_files(files, options, f"list of {len(files)} files", ordered=True)
    _options_for(options, (), "an array")
    return ArrayReader(spec)


def _split_variable(spec: str, var: str | None) -> tuple[str, str | None]:
    """``("data.nc", "rho")`` for ``data.nc:rho`` when ``data.nc`` exists, is a glob or is named
    like a file of a format that has variables (missing, it is then the file reported), and the
    whole does not exist; else ``spec`` and ``var`` as they are."""
    if os.path.exists(spec) or ":" not in spec:
        return spec, var
    path, _, name = spec.rpartition(":")
    has_variables = "var" in getattr(_BY_SUFFIX.get(os.path.splitext(path)[1].lower()), "options", ())
    if not name or not (os.path.exists(path) or globlib.has_magic(path) or has_variables):
        return spec, var
    if var is not None:
        raise ParameterError(f"{spec!r}: the variable is given twice (after ':' and as var={var!r})")
    return path, name


def _open_path(path: str, options: dict) -> Reader:
    if not os.path.exists(path) and globlib.has_magic(path):
        files = [f for f in globlib.glob(path) if os.path.isfile(f)]
        if not files:
            raise StoreNotFoundError(f"no files match {path!r}")
        return _open_files(files, options, f"glob {path}", ordered=False)
    if os.path.isdir(path):
        if is_zarr_store(path) or path.rstrip(os.sep).lower().endswith(".zarr"):
            return _open_as(_BY_SUFFIX[".zarr"], path, options)
        return _open_directory(path, options)
    if not os.path.exists(path):
        raise StoreNotFoundError(f"no such file or directory: {path!r}")
    return _open_as(_format_of(path, options), path, options)


def _format_of(path: str, options: dict) -> Format:
    """The format of one file: by its name, else raw when shape or dtype is given, else .npy
    when it holds a .npy header."""
    found = _BY_SUFFIX.get(os.path.splitext(path)[1].lower())
    if found is not None:
        return found
    if options["shape"] is not None or options["dtype"] is not None:
        return RAW
    if has_npy_magic(path):
        return _NPY
    named = ", ".join(f"{f.name} ({', '.join(f.suffixes)})" for f in FORMATS if f is not _BY_SUFFIX[".npz"])
    raise ParameterError(
        f"{path}: unknown format; tspvol reads {named} and raw files given shape=(nz, ny, nx) and dtype"
    )


def _open_as(fmt: Format, path: str, options: dict) -> Reader:
    return fmt.open(path, **_options_for(options, fmt.options, f"{fmt.name} {path}"))


def _open_directory(path: str, options: dict) -> Reader:
    entries = [os.path.join(path, n) for n in sorted(os.listdir(path))
               if not n.startswith(".") and os.path.isfile(os.path.join(path, n))]
    where = f"directory {path}"
    by_format = {f: [e for e in entries if _BY_SUFFIX.get(os.path.splitext(e)[1].lower()) is f]
                 for f in FORMATS if f.open_steps is not None}
    present = [f for f, files in by_format.items() if files]
    if len(present) > 1:
        kinds = " and ".join(f"{f.suffixes[0]}" for f in present)
        raise ParameterError(
            f"{where}: holds both {kinds} files; select one series with a glob such as "
            f"{os.path.join(path, '*' + present[0].suffixes[0])!r}"
        )
    if present:
        return _open_files(by_format[present[0]], options, where, ordered=False)
    if not entries:
        raise StoreNotFoundError(f"{where}: no step files in it")
    return _open_files(entries, options, where, ordered=False)


def _open_files(files: list[str], options: dict, where: str, *, ordered: bool) -> Reader:
    """Step files of one format (.npy, .vti, or raw); natural order and numbering checked
    unless ``ordered``."""
    suffixes = sorted({os.path.splitext(f)[1].lower() for f in files})
    formats = {_BY_SUFFIX.get(s, RAW) for s in suffixes}
    single = [f for f in formats if f is not RAW and f.open_steps is None]
    if single:
        raise ParameterError(
            f"{where}: {single[0].name} files are read one at a time, not as a series of steps"
            f"{'; open them with xarray.open_mfdataset and pass the Dataset' if single[0].name in ('NetCDF', 'HDF5') else ''}"
        )
    if len(formats) > 1:
        raise ParameterError(f"{where}: mixes files of types {', '.join(s or '(none)' for s in suffixes)}")
    fmt = formats.pop()
    if fmt is RAW and len(suffixes) > 1 and not ordered:
        raise ParameterError(
            f"{where}: raw step files of several types {', '.join(s or '(none)' for s in suffixes)}; "
            f"select one series with a glob"
        )
    if not ordered:
        files = order_step_files(files, where)
    kind = {"VTK file": "VTK", ".npy file": "npy"}.get(fmt.name, "raw")
    description = f"{kind} series ({where})" if ordered else f"{kind} series {where} ({len(files)} files)"
    return fmt.open_steps(files, description=description, **_options_for(options, fmt.options, description))


def _option_use(name: str) -> str:
    users = [f.name for f in FORMATS + (RAW,) if name in f.options]
    if name in ("var", "time_dim"):
        users.append("xarray objects")
    return ", ".join(users[:-1]) + " and " + users[-1] if len(users) > 1 else users[0]


def _options_for(options: dict, allowed: Sequence[str], what: str) -> dict:
    """The ``allowed`` options (None when not given); the others given are refused, naming
    them and what takes them."""
    refused = {k: v for k, v in options.items() if v is not None and k not in allowed}
    if refused:
        listing = ", ".join(f"{k}={v!r}" for k, v in refused.items())
        takes = f"it takes {' and '.join(allowed)}" if allowed else "it takes no options"
        uses = "; ".join(f"{k} is for {_option_use(k)}" for k in refused)
        verb = "does" if len(refused) == 1 else "do"
        raise ParameterError(f"{what}: {listing} {verb} not apply ({takes}); {uses}")
    return {k: options[k] for k in allowed}


def _is_xarray(obj: Any) -> bool:
    return type(obj).__module__.split(".")[0] == "xarray" and type(obj).__name__ in ("Dataset", "DataArray")
