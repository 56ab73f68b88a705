"""VTK XML image data: ``.vti`` files, one per step, and ``.pvd`` collections of them."""

from __future__ import annotations

import contextlib
import os
import re
import types
from typing import Sequence

import numpy as np

from ..errors import InputTypeError, InvalidInputError, ParameterError, ShapeError, StoreNotFoundError
from .base import Reader, optional_import, shown, warn

_VTK_MODULES = ("vtkCommonCore", "vtkCommonDataModel", "vtkCommonExecutionModel", "vtkIOXML")


def _vtk(purpose: str) -> types.SimpleNamespace:
    """The VTK classes the readers use, from the vtkmodules they live in (cheaper to import
    than all of ``vtk``)."""
    names: dict = {}
    for module in _VTK_MODULES:
        names.update(vars(optional_import(f"vtkmodules.{module}", purpose, package="vtk")))
    names["numpy_support"] = optional_import("vtkmodules.util.numpy_support", purpose, package="vtk")
    return types.SimpleNamespace(**names)


class VtiSeriesReader(Reader):
    """VTK XML image data (``.vti``), one file per step, point data array ``var`` (by default
    the active scalars, or the only array). ``times`` as given (from a ``.pvd``).

    The first file's header fixes shape, dtype, spacing and origin; every other file is
    checked against it when its step is read."""

    def __init__(self, files: Sequence[str | os.PathLike], *, var: str | None = None, times=None,
                 description: str | None = None):
        self._shown = [shown(f) for f in files]
        self.description = description or f"VTK series of {len(self._shown)} .vti files"
        if not self._shown:
            raise ShapeError(f"{self.description}: no data sets")
        self.files = [os.path.abspath(f) for f in self._shown]
        for t, path in enumerate(self.files):
            if not path.lower().endswith(".vti"):
                raise InvalidInputError(
                    f"step {t} (file {self._shown[t]}) of {self.description}: only VTK image data (.vti) is read"
                )
            if not os.path.isfile(path):
                raise StoreNotFoundError(f"step {t} (file {self._shown[t]}) of {self.description}: no such file")
        self._vtk = _vtk(f"reading {self.description}")
        header = _vti_header(self._vtk, self.files[0], f"step 0 (file {self._shown[0]}) of {self.description}")
        self.var = _choose_vtk_array(header, var, self._shown[0])
        info = header["arrays"][self.var]
        self.description += f" array {self.var!r}"
        where0 = self.where(0)
        if info["components"] != 1:
            raise ShapeError(f"{where0}: array {self.var!r} has {info['components']} components; tspvol reads scalars")
        if info["dtype"] is None:
            raise InputTypeError(f"{where0}: array {self.var!r} is not numeric (VTK type {info['vtk_type']})")
        self._grid = header["grid"]
        nx, ny, nz = header["dims"]
        self._set_series((len(self.files), nz, ny, nx), info["dtype"], spacing=header["spacing"],
                         origin=header["origin"], times=times, name=self.var)

    def _step_source(self, t: int) -> str | None:
        return f"file {self._shown[t]}"

    def _read(self, t: int) -> np.ndarray:
        vtk = self._vtk
        where = self.where(t)
        path = self.files[t]
        if not os.path.isfile(path):
            raise StoreNotFoundError(f"{where}: no such file (it was there when the series was opened)")
        reader, errors = _vti_reader(vtk, path)
        with _quiet_vtk(vtk) as printed:
            reader.UpdateInformation()
        _raise_vtk_errors(printed() + errors, where)
        selection = reader.GetPointDataArraySelection()
        if not selection.ArrayExists(self.var):
            names = [selection.GetArrayName(i) for i in range(selection.GetNumberOfArrays())]
            raise ParameterError(f"{where}: no point data array {self.var!r}; arrays: {', '.join(map(repr, names)) or 'none'}")
        selection.DisableAllArrays()  # read the one array this step needs, not the others
        selection.EnableArray(self.var)
        with _quiet_vtk(vtk) as printed:
            reader.Update()
        _raise_vtk_errors(printed() + errors, where)
        image = reader.GetOutput()
        grid = _vtk_grid(image.GetExtent(), image.GetSpacing(), image.GetOrigin())
        if grid["dims"] != self._grid["dims"]:
            nx, ny, nz = grid["dims"]
            raise ShapeError(f"{where}: shape ({nz}, {ny}, {nx}), expected (nz, ny, nx) = {self.shape[1:]} as in step 0")
        if not (np.allclose(grid["spacing"], self._grid["spacing"], rtol=1e-6)
                and np.allclose(grid["origin"], self._grid["origin"], rtol=1e-6, atol=1e-9)):
            raise InvalidInputError(
                f"{where}: spacing {grid['spacing']} and origin {grid['origin']} differ from step 0's "
                f"{self._grid['spacing']} and {self._grid['origin']}; tspvol reads a fixed grid"
            )
        array = image.GetPointData().GetArray(self.var)
        if array is None:
            raise InputTypeError(f"{where}: point data {self.var!r} is not a numeric array")
        if array.GetNumberOfComponents() != 1:
            raise ShapeError(f"{where}: array {self.var!r} has {array.GetNumberOfComponents()} components; tspvol reads scalars")
        # Copied: the VTK array is freed with its reader. VTK stores x fastest, as (nz, ny, nx).
        values = np.array(vtk.numpy_support.vtk_to_numpy(array), copy=True)
        return values.reshape(self.shape[1:]) if values.size == np.prod(self.shape[1:]) else values


def _vti_reader(vtk: types.SimpleNamespace, path: str):
    """A vtkXMLImageDataReader whose own errors are collected instead of printed."""
    reader = vtk.vtkXMLImageDataReader()
    errors: list[str] = []

    def collect(obj, event, *args):  # VTK passes the message as call data when asked below
        errors.append(str(args[0]) if args else event)

    collect.CallDataType = vtk.VTK_STRING  # type: ignore[attr-defined]
    reader.AddObserver(vtk.vtkCommand.ErrorEvent, collect)
    reader.SetFileName(path)
    return reader, errors


@contextlib.contextmanager
def _quiet_vtk(vtk: types.SimpleNamespace):
    """Collects what VTK would print (its XML parser and executive report errors of their own
    on stderr) while a file is read; yields a function returning the collected error texts."""
    previous = vtk.vtkOutputWindow.GetInstance()
    window = vtk.vtkStringOutputWindow()
    cutoff = vtk.vtkLogger.GetCurrentVerbosityCutoff()
    vtk.vtkOutputWindow.SetInstance(window)
    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)
    try:
        yield lambda: [m.strip() for m in window.GetOutput().split("ERROR:")[1:] if m.strip()]
    finally:
        vtk.vtkOutputWindow.SetInstance(previous)
        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.ConvertToVerbosity(cutoff))


def _raise_vtk_errors(errors: list[str], where: str) -> None:
    if errors:
        # "ERROR: In vtkXMLParser.cxx, line 364\nvtkXMLDataParser (0x...): the message"
        first = re.sub(r"^(ERROR:)?\s*In \S+, line \d+\s+\S+ \(0x[0-9a-fA-F]+\):\s*", "", errors[0].strip())
        first = " ".join(first.split())
        raise InvalidInputError(f"{where}: VTK cannot read it: {first[:300]}")


def _vtk_grid(extent, spacing, origin) -> dict:
    i0, i1, j0, j1, k0, k1 = extent
    spacing = tuple(float(s) for s in spacing)
    # Point (i, j, k) of the extent lies at origin + (i, j, k) * spacing; voxel 0 is the extent's first point.
    first = tuple(float(o) + lo * s for o, lo, s in zip(origin, (i0, j0, k0), spacing))
    return {"dims": (i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), "spacing": spacing, "origin": first}


def _vti_header(vtk: types.SimpleNamespace, path: str, where: str) -> dict:
    """Extent, spacing, origin and point arrays of a .vti file, from its header only."""
    reader, errors = _vti_reader(vtk, path)
    with _quiet_vtk(vtk) as printed:
        reader.UpdateInformation()
    _raise_vtk_errors(printed() + errors, where)
    info = reader.GetOutputInformation(0)
    sdd, obj = vtk.vtkStreamingDemandDrivenPipeline, vtk.vtkDataObject
    grid = _vtk_grid(info.Get(sdd.WHOLE_EXTENT()), info.Get(obj.SPACING()), info.Get(obj.ORIGIN()))
    direction = info.Get(obj.DIRECTION()) if info.Has(obj.DIRECTION()) else None
    if direction is not None and not np.allclose(direction, np.eye(3).reshape(-1)):
        warn(f"{where}: the image has a direction matrix {tuple(direction)}; it is read axis-aligned")
    typemap = vtk.numpy_support.get_vtk_to_numpy_typemap()
    arrays, active = {}, None
    vector = info.Get(obj.POINT_DATA_VECTOR())
    for i in range(vector.GetNumberOfInformationObjects() if vector is not None else 0):
        field = vector.GetInformationObject(i)
        name = field.Get(obj.FIELD_NAME())
        vtk_type = field.Get(obj.FIELD_ARRAY_TYPE())
        arrays[name] = {"vtk_type": vtk_type, "components": field.Get(obj.FIELD_NUMBER_OF_COMPONENTS()),
                        "dtype": typemap.get(vtk_type)}
        if field.Get(obj.FIELD_ACTIVE_ATTRIBUTE()) & (1 << vtk.vtkDataSetAttributes.SCALARS):
            active = name
    cells = reader.GetNumberOfCellArrays()
    return {"grid": grid, "dims": grid["dims"], "spacing": grid["spacing"], "origin": grid["origin"],
            "arrays": arrays, "active": active,
            "cell_arrays": [reader.GetCellArrayName(i) for i in range(cells)]}


def _choose_vtk_array(header: dict, var: str | None, path: str) -> str:
    arrays = header["arrays"]
    listing = ", ".join(map(repr, arrays)) or "none"
    cells = f" (cell data arrays, which tspvol does not read: {', '.join(map(repr, header['cell_arrays']))})" \
        if header["cell_arrays"] else ""
    if var is not None:
        if var not in arrays:
            raise ParameterError(f"VTK file {path}: no point data array {var!r}; point arrays: {listing}{cells}")
        return var
    if header["active"] is not None:
        return header["active"]
    if len(arrays) == 1:
        return next(iter(arrays))
    if not arrays:
        raise InvalidInputError(f"VTK file {path}: no point data arrays{cells}")
    raise ParameterError(f"VTK file {path}: no active scalars; choose a point data array with var=NAME: {listing}")


def read_pvd(path: str | os.PathLike) -> tuple[list[str], np.ndarray | None]:
    """The data set files of a ``.pvd`` collection (joined to its folder as written) and their
    times, sorted by time (in file order when some data set has no ``timestep``)."""
    import xml.etree.ElementTree as ET

    path = shown(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InvalidInputError(f"VTK collection {path}: not readable XML: {exc}") from None
    if root.tag != "VTKFile" or root.get("type") != "Collection":
        raise InvalidInputError(f"VTK collection {path}: not a .pvd collection (VTKFile type='Collection')")
    entries = []
    for i, node in enumerate(root.iter("DataSet")):
        name = node.get("file")
        if not name:
            raise InvalidInputError(f"VTK collection {path}: data set {i} has no file attribute")
        step = node.get("timestep")
        try:
            time = float(step) if step is not None else None
        except ValueError:
            raise InvalidInputError(f"VTK collection {path}: data set {name!r} has timestep {step!r}, not a number") from None
        entries.append((time, node.get("part", "0"), os.path.join(os.path.dirname(path), name)))
    if not entries:
        raise ShapeError(f"VTK collection {path}: no data sets")
    parts = sorted({part for _, part, _ in entries})
    if len(parts) > 1:
        raise InvalidInputError(
            f"VTK collection {path}: several parts per time step ({', '.join(parts)}); tspvol reads one image per step"
        )
    if any(time is None for time, _, _ in entries):
        return [f for _, _, f in entries], None
    entries.sort(key=lambda e: e[0])  # stable: equal times keep file order
    return [f for _, _, f in entries], np.array([time for time, _, _ in entries], dtype=np.float64)
