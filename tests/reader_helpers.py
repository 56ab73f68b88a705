"""Helpers of the reader tests: tiny series whose every voxel of every step differs, and the
files they are written to (step files, NetCDF datasets, VTK image data)."""

from __future__ import annotations

import numpy as np
import pytest

from tspvol.readers import Reader

try:  # the readers of simulation formats are the optional extra tspvol[io]
    import xarray as xr
except ImportError:  # pragma: no cover
    xr = None
try:
    import vtk
except ImportError:  # pragma: no cover
    vtk = None
needs_xarray = pytest.mark.skipif(xr is None, reason="xarray is not installed (pip install 'tspvol[io]')")
needs_vtk = pytest.mark.skipif(vtk is None, reason="vtk is not installed (pip install 'tspvol[io]')")

T, NZ, NY, NX = 3, 2, 3, 4


def series(dtype=np.float32, T=T, nz=NZ, ny=NY, nx=NX, offset=0):
    """(T, nz, ny, nx), every value distinct: 1000 t + 100 z + 10 y + x (+ offset)."""
    t, z, y, x = np.meshgrid(*(np.arange(n) for n in (T, nz, ny, nx)), indexing="ij")
    return (1000 * t + 100 * z + 10 * y + x + offset).astype(dtype)


def assert_reads(reader, data):
    """The reader gives ``data`` back step by step, exactly (NaN where ``data`` has NaN), as
    C-contiguous source-dtype arrays."""
    assert isinstance(reader, Reader)
    assert reader.shape == data.shape
    assert len(reader) == data.shape[0]
    assert reader.dtype == data.dtype.newbyteorder("=")
    for t in range(data.shape[0]):
        step = reader.read_step(t)
        assert type(step) is np.ndarray
        assert step.shape == data.shape[1:]
        assert step.dtype == data.dtype.newbyteorder("=")
        assert step.dtype.isnative
        assert step.flags.c_contiguous
        np.testing.assert_array_equal(step, data[t], strict=False)
        assert np.array_equal(step, data[t], equal_nan=data.dtype.kind == "f")


def message(excinfo) -> str:
    return str(excinfo.value)


def write_steps(directory, data, name="step_{}.npy", order=None):
    directory.mkdir(exist_ok=True)
    paths = []
    for t in order if order is not None else range(len(data)):
        path = directory / name.format(t)
        np.save(path, data[t])
        paths.append(path)
    return paths


XS = 10.0 + 0.5 * np.arange(NX)
YS = -1.0 + 2.0 * np.arange(NY)
ZS = 3.0 + 0.25 * np.arange(NZ)
TIMES = np.array([0.0, 0.1, 0.25])


def dataset(data=None, name="rho", dims=("time", "z", "y", "x"), coords=True, extra=None):
    data = series(np.int16) if data is None else data
    variables = {name: (dims, data)}
    variables.update(extra or {})
    c = {"time": TIMES, "x": XS, "y": YS, "z": ZS} if coords else {}
    return xr.Dataset(variables, coords={k: v for k, v in c.items() if k in dims})


@pytest.fixture
def netcdf(tmp_path):
    path = tmp_path / "flow.nc"
    extra = {"mask": (("y", "x"), np.ones((NY, NX), np.int8))}
    dataset(extra=extra).to_netcdf(path, engine="netcdf4")
    return path


def write_vti(path, arrays, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), active=None, start=(0, 0, 0)):
    """A .vti file whose point data are ``arrays`` (name -> (nz, ny, nx) or (nz, ny, nx, c))."""
    from vtk.util import numpy_support

    first = next(iter(arrays.values()))
    nz, ny, nx = first.shape[:3]
    image = vtk.vtkImageData()
    image.SetExtent(start[0], start[0] + nx - 1, start[1], start[1] + ny - 1, start[2], start[2] + nz - 1)
    image.SetSpacing(*spacing)
    image.SetOrigin(*origin)
    for name, values in arrays.items():
        flat = values.reshape(nz * ny * nx, -1) if values.ndim == 4 else values.reshape(-1)
        array = numpy_support.numpy_to_vtk(np.ascontiguousarray(flat), deep=True)
        array.SetName(name)
        image.GetPointData().AddArray(array)
    if active is not None:
        image.GetPointData().SetActiveScalars(active)
    writer = vtk.vtkXMLImageDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(image)
    assert writer.Write() == 1


def write_pvd(path, entries):
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    lines += [f'    <DataSet timestep="{t}" part="{part}" file="{f}"/>' for t, f, part in entries]
    lines += ["  </Collection>", "</VTKFile>"]
    path.write_text("\n".join(lines))


@pytest.fixture
def vti_series(tmp_path):
    d = tmp_path / "vtk"
    d.mkdir()
    rho, p = series(np.int16), series(np.float64, offset=0.5)
    for t in range(T):
        write_vti(d / f"flow_{t}.vti", {"rho": rho[t], "p": p[t]}, spacing=(0.5, 2.0, 0.25),
                  origin=(10.0, -1.0, 3.0), active="rho")
    # Listed out of time order: the reader sorts by timestep.
    write_pvd(tmp_path / "flow.pvd", [(TIMES[2], "vtk/flow_2.vti", 0), (TIMES[0], "vtk/flow_0.vti", 0),
                                      (TIMES[1], "vtk/flow_1.vti", 0)])
    return tmp_path, rho, p
