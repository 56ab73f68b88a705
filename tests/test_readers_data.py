"""Readers on real data: missing voxels (NaN, CF fill values, masked arrays) in every family,
Inf refused, the grid and metadata the files state (read back equal to what was written),
the table of formats and options, missing optional packages, and warnings about raw layouts.

Grids here have odd sizes and spacings other than 1 (0.0016, anisotropic), so that an axis
read in the wrong order or a spacing rounded cannot pass.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: F401,I001  (imports tspvol, retrying while the core is rebuilt)
from tspvol import errors as E
from tspvol.readers import FORMATS, METADATA, ArrayReader, Reader, ReaderWarning, open_reader
from reader_helpers import (  # noqa: I001
    NX,
    NY,
    NZ,
    T,
    TIMES,
    assert_reads,
    dataset,
    message,
    needs_vtk,
    needs_xarray,
    netcdf,  # noqa: F401 (a fixture)
    series,
    write_pvd,
    write_steps,
    write_vti,
    xr,
)

SPACING = (0.0016, 0.5, 2.0)  # (sx, sy, sz)
ORIGIN = (-0.25, 1e-3, 7.25)


def holey(dtype=np.float32, **sizes):
    """A series with missing voxels: one in step 0, all of step 1, one in step 2 (T = 3)."""
    data = series(dtype, **sizes)
    data[0, 1, 2, 3] = np.nan
    data[1] = np.nan
    data[2, 0, 0, 0] = np.nan
    return data


def one_line(text: str) -> bool:
    return "\n" not in text.strip()


# =============================================================================== every family
# Each writer stores ``data`` (T, nz, ny, nx) and returns the reader of it and the file that
# holds step 2 (as it should appear in messages).
def _npy(tmp_path, data):
    np.save(tmp_path / "s.npy", data)
    return open_reader(tmp_path / "s.npy"), tmp_path / "s.npy"


def _npy_steps(tmp_path, data):
    paths = write_steps(tmp_path / "steps", data)
    return open_reader(tmp_path / "steps"), paths[2]


def _raw_steps(tmp_path, data):
    (tmp_path / "raw").mkdir()
    for t in range(len(data)):
        data[t].astype(">f4").tofile(tmp_path / "raw" / f"frame{t}.raw")
    return open_reader(tmp_path / "raw", shape=data.shape[1:], dtype=">f4"), tmp_path / "raw" / "frame2.raw"


def _raw_file(tmp_path, data):
    data.tofile(tmp_path / "all.bin")
    return open_reader(tmp_path / "all.bin", shape=data.shape[1:], dtype=data.dtype), tmp_path / "all.bin"


def _netcdf(tmp_path, data):
    dataset(data).to_netcdf(tmp_path / "f.nc")
    return open_reader(tmp_path / "f.nc"), tmp_path / "f.nc"


def _hdf5(tmp_path, data):
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f["rho"] = data
    return open_reader(tmp_path / "f.h5"), tmp_path / "f.h5"


def _zarr_xarray(tmp_path, data):
    pytest.importorskip("zarr")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zarr 3 notes that consolidated metadata is not in its spec
        dataset(data).to_zarr(tmp_path / "f.zarr", mode="w")
    return open_reader(tmp_path / "f.zarr"), tmp_path / "f.zarr"


def _zarr_plain(tmp_path, data):
    zarr = pytest.importorskip("zarr")
    group = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    group.create_array("rho", data=data)
    return open_reader(tmp_path / "g.zarr"), tmp_path / "g.zarr"


def _pvd(tmp_path, data):
    (tmp_path / "v").mkdir()
    for t in range(len(data)):
        write_vti(tmp_path / "v" / f"s_{t}.vti", {"f": data[t]})
    write_pvd(tmp_path / "s.pvd", [(TIMES[t], f"v/s_{t}.vti", 0) for t in range(len(data))])
    return open_reader(tmp_path / "s.pvd"), tmp_path / "v" / "s_2.vti"


def _dataarray(tmp_path, data):
    return open_reader(dataset(data)["rho"]), None


FAMILIES = [
    pytest.param(_npy, id="npy"),
    pytest.param(_npy_steps, id="npy-steps"),
    pytest.param(_raw_steps, id="raw-steps"),
    pytest.param(_raw_file, id="raw-file"),
    pytest.param(_netcdf, id="netcdf", marks=needs_xarray),
    pytest.param(_hdf5, id="hdf5", marks=needs_xarray),
    pytest.param(_zarr_xarray, id="zarr-xarray", marks=needs_xarray),
    pytest.param(_zarr_plain, id="zarr-plain"),
    pytest.param(_pvd, id="vtk", marks=needs_vtk),
    pytest.param(_dataarray, id="dataarray", marks=needs_xarray),
]


@pytest.mark.parametrize("write", FAMILIES)
def test_nan_passes_through_every_family(tmp_path, write):
    data = holey()
    reader, _ = write(tmp_path, data)
    assert_reads(reader, data)  # equal, NaN where the source has NaN
    for t in range(T):
        np.testing.assert_array_equal(np.isnan(reader.read_step(t)), np.isnan(data[t]))
    whole = np.asarray(reader)
    np.testing.assert_array_equal(whole, data)
    assert np.array_equal(whole, data, equal_nan=True)


@pytest.mark.parametrize("write", FAMILIES)
@pytest.mark.parametrize("value, shown", [(np.inf, "+Inf"), (-np.inf, "-Inf")])
def test_inf_is_refused_in_every_family_naming_step_file_and_voxel(tmp_path, write, value, shown):
    data = holey()
    data[2, 1, 2, 0] = value
    data[2, 1, 2, 3] = value
    reader, holder = write(tmp_path, data)
    np.testing.assert_array_equal(reader.read_step(0), data[0])  # the check is per step
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(2)
    text = message(excinfo)
    assert "step 2" in text and "(z, y, x) = (1, 2, 0)" in text and shown in text and "2 infinite" in text
    if holder is not None:
        assert str(holder) in text
    assert one_line(text) and isinstance(excinfo.value, ValueError)


# =============================================================================== fill values, masks
@needs_xarray
@pytest.mark.parametrize("stored", [np.int16, np.int32, np.uint8])
def test_netcdf_integer_fill_value_reads_as_float32_nan(tmp_path, stored):
    data = series(np.int32, offset=1) % 200  # within every stored type's range
    fill = 255 if stored == np.uint8 else -999
    raw = data.astype(stored)
    raw[0, 1, 2, 3] = raw[2, 0, 0, 1] = fill
    ds = xr.Dataset({"q": (("time", "z", "y", "x"), raw)})
    ds.q.encoding["_FillValue"] = stored(fill)
    ds.to_netcdf(tmp_path / "q.nc")
    reader = open_reader(tmp_path / "q.nc")
    expected = raw.astype(np.float32)
    expected[raw == fill] = np.nan
    assert reader.dtype == np.float32
    assert_reads(reader, expected)


@needs_xarray
def test_netcdf_missing_value_attribute_on_floats(tmp_path):
    data = series(np.float64)
    data[1, 1, 1, 1] = -1e30
    ds = xr.Dataset({"p": (("time", "z", "y", "x"), data, {"missing_value": -1e30})})
    ds.to_netcdf(tmp_path / "p.nc")
    expected = data.copy()
    expected[1, 1, 1, 1] = np.nan
    reader = open_reader(tmp_path / "p.nc")
    assert reader.dtype == np.float64
    assert_reads(reader, expected)


@needs_xarray
def test_fill_value_attribute_of_an_xarray_object_in_memory():
    raw = series(np.int16)
    raw[2, 1, 0, 3] = -1
    array = xr.DataArray(raw, dims=("time", "z", "y", "x"), name="q", attrs={"_FillValue": -1, "units": "m"})
    expected = raw.astype(np.float32)
    expected[2, 1, 0, 3] = np.nan
    reader = open_reader(array)
    assert reader.dtype == np.float32 and reader.units == "m"
    assert_reads(reader, expected)


@needs_xarray
@pytest.mark.filterwarnings("ignore:variable 'rho' has multiple fill values")  # xarray says what it decodes
def test_hdf5_fill_value_attributes_become_nan(tmp_path):
    h5py = pytest.importorskip("h5py")
    raw = series(np.int16)
    raw[0, 0, 0, 0] = raw[1, 1, 2, 3] = -32768
    raw[2, 1, 1, 1] = 9999
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f["rho"] = raw
        f["rho"].attrs["_FillValue"] = np.int16(-32768)
        f["rho"].attrs["missing_value"] = np.int16(9999)
    expected = raw.astype(np.float32)
    expected[(raw == -32768) | (raw == 9999)] = np.nan
    assert_reads(open_reader(tmp_path / "f.h5"), expected)  # through xarray
    with h5py.File(tmp_path / "f.h5", "r") as f:
        reader = open_reader(f["rho"])  # the h5py dataset itself, read by the readers' own rule
        assert reader.dtype == np.float32 and reader.name == "rho" and "f.h5" in reader.description
        assert_reads(reader, expected)


def test_zarr_array_fill_value_attributes_become_nan(tmp_path):
    zarr = pytest.importorskip("zarr")
    raw = series(np.float32)
    raw[1, 0, 2, 2] = -9.99e33
    raw[2, 1, 0, 0] = 7.0
    group = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    array = group.create_array("rho", data=raw)
    array.attrs["_FillValue"] = -9.99e33
    array.attrs["missing_value"] = [7.0, 1e20]  # several values; 1e20 is not in the data
    expected = raw.copy()
    expected[1, 0, 2, 2] = expected[2, 1, 0, 0] = np.nan
    reader = open_reader(tmp_path / "g.zarr")
    assert reader.dtype == np.float32
    assert_reads(reader, expected)


@pytest.mark.parametrize("dtype, expected_dtype", [(np.int16, np.float32), (np.uint8, np.float32),
                                                   (np.float64, np.float64), (np.float32, np.float32)])
def test_masked_array_reads_masked_voxels_as_nan(dtype, expected_dtype):
    raw = series(np.int32) % 250
    mask = np.zeros(raw.shape, bool)
    mask[0, 1, 2, 3] = mask[2, 0, 0, 0] = mask[2, 1, 2, 1] = True
    masked = np.ma.masked_array(raw.astype(dtype), mask=mask)
    reader = open_reader(masked)
    assert isinstance(reader, ArrayReader) and reader.dtype == expected_dtype
    expected = raw.astype(expected_dtype)
    expected[mask] = np.nan
    assert_reads(reader, expected)


def test_netcdf4_variable_passed_as_an_array(tmp_path):
    netCDF4 = pytest.importorskip("netCDF4")
    raw = series(np.int16)
    with netCDF4.Dataset(tmp_path / "n.nc", "w") as f:
        for name, n in zip(("time", "z", "y", "x"), raw.shape):
            f.createDimension(name, n)
        v = f.createVariable("rho", "i2", ("time", "z", "y", "x"), fill_value=np.int16(-5))
        v[:] = raw
        v[1, 1, 1, 1] = np.ma.masked  # written as the fill value
        v.units = "kg m-3"
    expected = raw.astype(np.float32)
    expected[1, 1, 1, 1] = np.nan
    with netCDF4.Dataset(tmp_path / "n.nc") as f:
        reader = open_reader(f["rho"])
        assert reader.units == "kg m-3" and reader.name == "rho"
        assert_reads(reader, expected)


# =============================================================================== grid
def _coords(nz, ny, nx):
    return {"x": ORIGIN[0] + SPACING[0] * np.arange(nx), "y": ORIGIN[1] + SPACING[1] * np.arange(ny),
            "z": ORIGIN[2] + SPACING[2] * np.arange(nz)}


def assert_grid(reader, spacing=SPACING, origin=ORIGIN, exact=True):
    if exact:
        assert reader.spacing == spacing and reader.origin == origin
    else:  # a spacing computed from coordinates, (last - first) / (n - 1)
        assert reader.spacing == pytest.approx(spacing, rel=1e-12)
        assert reader.origin == origin


@needs_xarray
def test_netcdf_coordinates_give_small_anisotropic_spacing(tmp_path):
    data = series(np.float32, nz=3, ny=5, nx=7)
    ds = xr.Dataset({"rho": (("time", "z", "y", "x"), data)}, coords={"time": TIMES, **_coords(3, 5, 7)})
    ds.to_netcdf(tmp_path / "g.nc")
    reader = open_reader(tmp_path / "g.nc")
    assert_grid(reader, exact=False)
    assert_reads(reader, data)


@needs_xarray
def test_dataarray_and_dataset_with_var_give_spacing_and_metadata():
    data = series(np.float64, nz=3, ny=5, nx=7)
    attrs = {"units": "m s-1", "long_name": "flow speed"}
    ds = xr.Dataset({"speed": (("time", "z", "y", "x"), data, attrs), "other": (("time", "z", "y", "x"), data)},
                    coords={"time": ("time", TIMES, {"units": "s"}), **_coords(3, 5, 7)})
    for reader in (open_reader(ds["speed"]), open_reader(ds, var="speed")):
        assert_grid(reader, exact=False)
        assert reader.name == "speed" and reader.units == "m s-1" and reader.long_name == "flow speed"
        np.testing.assert_array_equal(reader.times, TIMES)
        assert reader.time_units == "s"
        assert_reads(reader, data)
    tree = tspvol.build(open_reader(ds["speed"]), brick=8, progress=False)  # the build takes the grid
    assert tree.spacing == pytest.approx(SPACING, rel=1e-6) and tree.origin == pytest.approx(ORIGIN, rel=1e-6)


@needs_vtk
def test_vtk_image_data_gives_small_anisotropic_spacing(tmp_path):
    data = series(np.float32, T=1, nz=3, ny=5, nx=7)
    write_vti(tmp_path / "a.vti", {"f": data[0]}, spacing=SPACING, origin=ORIGIN)
    reader = open_reader(tmp_path / "a.vti")
    assert_grid(reader)
    assert reader.name == "f" and reader.units is None and reader.times is None
    assert_reads(reader, data)


@needs_xarray
@pytest.mark.parametrize("attrs, spacing, origin", [
    ({"spacing": SPACING, "origin": ORIGIN}, SPACING, ORIGIN),
    ({"element_size_um": SPACING[::-1]}, SPACING, None),  # z, y, x
    ({"dx": SPACING[0], "dy": SPACING[1], "dz": SPACING[2], "origin": ORIGIN}, SPACING, ORIGIN),
], ids=["spacing-origin", "element_size_um", "dx-dy-dz"])
def test_hdf5_attributes_give_spacing_and_origin(tmp_path, attrs, spacing, origin):
    h5py = pytest.importorskip("h5py")
    data = series(np.float32, nz=3, ny=5, nx=7)
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f["rho"] = data
        f["rho"].attrs.update(attrs)
    reader = open_reader(tmp_path / "a.h5")
    assert reader.spacing == spacing and reader.origin == origin
    assert_reads(reader, data)
    with h5py.File(tmp_path / "a.h5", "r") as f:
        direct = open_reader(f["rho"])
        assert direct.spacing == spacing and direct.origin == origin


@needs_xarray
def test_hdf5_variable_attributes_come_before_the_groups(tmp_path):
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f.attrs["spacing"] = (9.0, 9.0, 9.0)
        f.attrs["origin"] = ORIGIN
        f["rho"] = series()
        f["rho"].attrs["spacing"] = SPACING
        f["q"] = series()
    reader = open_reader(tmp_path / "a.h5", var="rho")
    assert reader.spacing == SPACING and reader.origin == ORIGIN  # origin from the file's attributes
    assert open_reader(tmp_path / "a.h5", var="q").spacing == (9.0, 9.0, 9.0)


@needs_xarray
@pytest.mark.parametrize("bad", [(1.0, 2.0), (1.0, 0.0, 2.0), (1.0, np.nan, 1.0)])
def test_hdf5_unusable_spacing_attribute_warns_and_is_ignored(tmp_path, bad):
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f["rho"] = series()
        f["rho"].attrs["spacing"] = bad
    with pytest.warns(ReaderWarning, match="attribute spacing .* not three positive numbers"):
        reader = open_reader(tmp_path / "a.h5")
    assert reader.spacing is None


# =============================================================================== metadata
@needs_xarray
def test_netcdf_metadata_name_units_times(tmp_path):
    data = series(np.float32)
    ds = xr.Dataset({"temp": (("time", "z", "y", "x"), data, {"units": "K", "long_name": "temperature"})},
                    coords={"time": ("time", TIMES, {"units": "hours"})})
    ds.to_netcdf(tmp_path / "t.nc")
    reader = open_reader(tmp_path / "t.nc")
    meta = reader.metadata()
    assert tuple(meta) == METADATA
    assert meta["name"] == "temp" and meta["units"] == "K" and meta["long_name"] == "temperature"
    np.testing.assert_array_equal(meta["times"], TIMES)
    assert meta["time_units"] == "hours"
    assert meta["spacing"] is None and meta["origin"] is None


@needs_xarray
def test_netcdf_decoded_dates_keep_their_units(tmp_path):
    ds = dataset(coords=False).assign_coords(time=np.array(["2020-01-01", "2020-01-02", "2020-01-04"],
                                                           dtype="datetime64[ns]"))
    ds.time.encoding["units"] = "hours since 2020-01-01"
    ds.to_netcdf(tmp_path / "d.nc")
    reader = open_reader(tmp_path / "d.nc")
    assert reader.times.dtype.kind == "M" and reader.times[2] == np.datetime64("2020-01-04")
    assert reader.time_units == "hours since 2020-01-01"


# Days since 0001-01-01 and the dates they are in each calendar (February has 30 days in 360_day).
CALENDAR_DATES = {
    "noleap": ["0001-01-01T00:00:00", "0001-02-01T00:00:00", "0001-03-01T00:00:00"],
    "360_day": ["0001-01-01T00:00:00", "0001-02-02T00:00:00", "0001-02-30T00:00:00"],
}


@needs_xarray
@pytest.mark.parametrize("calendar", CALENDAR_DATES)
def test_netcdf_dates_of_a_model_calendar_build_and_show(tmp_path, calendar):
    """CF times on a climate model's calendar decode to cftime dates, not datetime64: the store
    records them as seconds since the first date, counted in their calendar, with the dates
    and the calendar the file states; `tspvol info` shows them."""
    from typer.testing import CliRunner

    from tspvol.cli import app

    days = np.array([0.0, 31.0, 59.0])
    ds = dataset(coords=False).assign_coords(
        time=("time", days, {"units": "days since 0001-01-01", "calendar": calendar}))
    ds.to_netcdf(tmp_path / "model.nc")
    tspvol.build(open_reader(tmp_path / "model.nc"), tmp_path / "model.tsp", brick=8, progress=False)
    tree = tspvol.open(tmp_path / "model.tsp")
    np.testing.assert_array_equal(tree.times, days * 86400.0)
    meta = tree.metadata
    assert meta["time_values"] == CALENDAR_DATES[calendar]
    assert meta["time_units"] == "seconds since 0001-01-01T00:00:00" and meta["calendar"] == calendar

    result = CliRunner().invoke(app, ["info", str(tmp_path / "model.nc"), "--brick", "8", "--no-progress"])
    assert result.exit_code == 0, result.output
    shown = " ".join(result.stdout.replace("│", " ").split())  # the table's cells, unwrapped
    assert f"times 0 to 5.0976e+06 (seconds since 0001-01-01T00:00:00, {calendar} calendar)" in shown


def test_times_neither_numbers_nor_dates_fail_before_any_step_is_read(tmp_path):
    """The build records the times first, so times it cannot record refuse the build at once:
    no step read, nothing written."""
    reader = ArrayReader(series(), times=["dawn", "noon", "dusk"])
    read = []
    reader.read_step = lambda t: read.append(t)
    with pytest.raises(E.InputTypeError, match="times must be numbers or dates"):
        tspvol.build(reader, tmp_path / "s.tsp", progress=False)
    assert read == [] and list(tmp_path.iterdir()) == []


@needs_xarray
def test_hdf5_time_dataset_beside_the_variable_gives_times(tmp_path):
    h5py = pytest.importorskip("h5py")
    times = np.array([0.5, 0.75, 1.5])
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f["rho"] = series()
        f["rho"].attrs["units"] = np.bytes_(b"g/cm^3")
        f["rho"].attrs["long_name"] = "density"
        f["Time"] = times
        f["Time"].attrs["units"] = "ms"
        f["other"] = np.arange(T + 1.0)  # one value too many for a time array
    reader = open_reader(tmp_path / "a.h5")
    assert reader.name == "rho" and reader.units == "g/cm^3" and reader.long_name == "density"
    np.testing.assert_array_equal(reader.times, times)
    assert reader.time_units == "ms"
    with h5py.File(tmp_path / "a.h5", "r") as f:
        direct = open_reader(f["rho"])
        np.testing.assert_array_equal(direct.times, times)
        assert direct.time_units == "ms" and direct.units == "g/cm^3"


def test_plain_zarr_group_metadata(tmp_path):
    zarr = pytest.importorskip("zarr")
    group = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    group.attrs["origin"] = list(ORIGIN)
    rho = group.create_array("rho", data=series())
    rho.attrs.update({"units": "Pa", "long_name": "pressure", "element_size_um": list(SPACING[::-1])})
    group.create_array("time", data=TIMES).attrs["units"] = "s"
    meta = open_reader(tmp_path / "g.zarr").metadata()
    np.testing.assert_array_equal(meta.pop("times"), TIMES)
    assert meta == {"name": "rho", "units": "Pa", "long_name": "pressure", "spacing": SPACING, "origin": ORIGIN,
                    "time_units": "s"}


def test_files_without_metadata_say_none(tmp_path):
    np.save(tmp_path / "s.npy", series())
    write_steps(tmp_path / "steps", series())
    for reader in (open_reader(tmp_path / "s.npy"), open_reader(tmp_path / "steps"), open_reader(series())):
        assert reader.metadata() == dict.fromkeys(METADATA)
    given = ArrayReader(series(), name="rho", units="kg", long_name="density", times=TIMES, time_units="s",
                        spacing=SPACING, origin=ORIGIN)
    meta = given.metadata()
    assert meta.pop("times") is given.times
    assert meta == {"name": "rho", "units": "kg", "long_name": "density", "time_units": "s",
                    "spacing": SPACING, "origin": ORIGIN}


@needs_vtk
def test_vtk_metadata(tmp_path):
    (tmp_path / "v").mkdir()
    for t in range(T):
        write_vti(tmp_path / "v" / f"s_{t}.vti", {"p": series()[t]})
    write_pvd(tmp_path / "s.pvd", [(TIMES[t], f"v/s_{t}.vti", 0) for t in range(T)])
    meta = open_reader(tmp_path / "s.pvd").metadata()
    assert meta["name"] == "p" and meta["units"] is None and meta["time_units"] is None
    np.testing.assert_array_equal(meta["times"], TIMES)


# =============================================================================== the table
VALUES = {"var": "rho", "time_dim": "time", "shape": (NZ, NY, NX), "dtype": "float32"}


def test_every_format_refuses_the_options_it_does_not_take(tmp_path):
    # Options are checked before anything is read, so names are enough (no optional package needed).
    for fmt in FORMATS:
        path = tmp_path / f"input{fmt.suffixes[0]}"
        if fmt.suffixes[0] == ".zarr":
            path.mkdir()
        else:
            np.save(tmp_path / "tmp.npy", series())
            os.replace(tmp_path / "tmp.npy", path)
        refused = [k for k in VALUES if k not in fmt.options]
        assert refused, fmt.name
        for name in refused:
            with pytest.raises(E.ParameterError) as excinfo:
                open_reader(path, **{name: VALUES[name]})
            text = message(excinfo)
            assert f"{name}={VALUES[name]!r} does not apply" in text and fmt.name in text and str(path) in text
            assert (f"it takes {' and '.join(fmt.options)}" if fmt.options else "it takes no options") in text
            assert one_line(text)


def test_refusals_name_every_option_and_what_takes_it(tmp_path):
    np.save(tmp_path / "s.npy", series())
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(tmp_path / "s.npy", var="rho", shape=(2, 3, 4))
    text = message(excinfo)
    assert "var='rho', shape=(2, 3, 4) do not apply" in text
    assert "var is for NetCDF, HDF5, Zarr" in text and "shape is for raw file" in text
    series().tofile(tmp_path / "data.bin")
    with pytest.raises(E.ParameterError, match=r"raw file .*data.bin: var='rho' does not apply \(it takes shape and dtype\)"):
        open_reader(tmp_path / "data.bin", shape=(NZ, NY, NX), dtype="float32", var="rho")
    write_steps(tmp_path / "steps", series())
    with pytest.raises(E.ParameterError, match="time_dim='t' does not apply"):
        open_reader(tmp_path / "steps", time_dim="t")
    with pytest.raises(E.ParameterError, match="an array: var='rho' does not apply"):
        open_reader(series(), var="rho")


@needs_xarray
def test_xarray_objects_refuse_raw_options():
    with pytest.raises(E.ParameterError, match=r"xarray Dataset: dtype='f4' does not apply \(it takes var and time_dim\)"):
        open_reader(dataset(), dtype="f4")


@needs_xarray
def test_path_colon_variable(netcdf):
    reader = open_reader(f"{netcdf}:rho")
    assert reader.var == "rho" and reader.name == "rho"
    assert_reads(reader, series(np.int16))
    with pytest.raises(E.ParameterError, match="no variable 'nope'"):
        open_reader(f"{netcdf}:nope")
    with pytest.raises(E.ParameterError, match="given twice"):
        open_reader(f"{netcdf}:rho", var="rho")


@needs_xarray
def test_a_series_of_netcdf_files_is_refused_with_a_way_out(tmp_path):
    for t in range(2):
        dataset().to_netcdf(tmp_path / f"f_{t}.nc")
    with pytest.raises(E.ParameterError, match="NetCDF files are read one at a time.*open_mfdataset"):
        open_reader(str(tmp_path / "f_*.nc"))


def test_messages_name_paths_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    data = series()
    data[2, 1, 0, 1] = np.inf
    write_steps(tmp_path / "steps", data)
    reader = open_reader("steps")
    assert reader.description == "npy series directory steps (3 files)"
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(2)
    assert "(file steps/step_2.npy)" in message(excinfo) and str(tmp_path) not in message(excinfo)
    with pytest.raises(E.StoreNotFoundError) as excinfo:
        open_reader("sub/missing.npy")
    assert "'sub/missing.npy'" in message(excinfo)
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader("steps/step_0.npy", var="rho")
    assert message(excinfo).startswith(".npy file steps/step_0.npy: var='rho'")


# =============================================================================== optional packages
def _without(monkeypatch, *packages):
    """Makes ``importlib.import_module`` fail for ``packages`` as it would were they not installed."""
    real = importlib.import_module

    def import_module(name, package=None):
        if name.split(".")[0] in packages:
            raise ImportError(f"No module named {name!r}")
        return real(name, package)

    monkeypatch.setattr(importlib, "import_module", import_module)


def assert_missing(excinfo, *names):
    text = message(excinfo)
    assert isinstance(excinfo.value, ImportError) and isinstance(excinfo.value, E.TspvolError)
    assert "pip install 'tspvol[io]'" in text and one_line(text)
    for name in names:
        assert name in text


def test_missing_vtk(tmp_path, monkeypatch):
    (tmp_path / "a.vti").write_text("<VTKFile/>")
    _without(monkeypatch, "vtk", "vtkmodules")
    with pytest.raises(E.MissingDependencyError) as excinfo:
        open_reader(tmp_path / "a.vti")
    assert_missing(excinfo, "vtk package", str(tmp_path / "a.vti"))


def test_missing_xarray(tmp_path, monkeypatch):
    for suffix in (".nc", ".h5"):
        (tmp_path / f"a{suffix}").write_bytes(b"")
    monkeypatch.setitem(sys.modules, "xarray", None)
    for suffix, kind in ((".nc", "NetCDF"), (".h5", "HDF5")):
        with pytest.raises(E.MissingDependencyError) as excinfo:
            open_reader(tmp_path / f"a{suffix}")
        assert_missing(excinfo, "xarray package", f"reading {kind}")


@needs_xarray
def test_missing_netcdf_engines_and_h5py(tmp_path, monkeypatch):
    (tmp_path / "a.nc").write_bytes(b"")
    (tmp_path / "a.h5").write_bytes(b"")
    _without(monkeypatch, "netCDF4", "h5netcdf", "h5py")
    with pytest.raises(E.MissingDependencyError) as excinfo:
        open_reader(tmp_path / "a.nc")
    assert_missing(excinfo, "netCDF4 or h5netcdf")
    with pytest.raises(E.MissingDependencyError) as excinfo:
        open_reader(tmp_path / "a.h5")
    assert_missing(excinfo, "h5py package")


def test_a_plain_zarr_group_needs_no_xarray(tmp_path, monkeypatch):
    zarr = pytest.importorskip("zarr")
    zarr.open_group(str(tmp_path / "g.zarr"), mode="w").create_array("rho", data=series())
    monkeypatch.setitem(sys.modules, "xarray", None)
    assert_reads(open_reader(tmp_path / "g.zarr"), series())


def test_import_tspvol_imports_no_optional_package():
    code = ("import sys\n"
            "for m in ('xarray', 'vtk', 'vtkmodules', 'h5py', 'netCDF4', 'h5netcdf'): sys.modules[m] = None\n"
            "import tspvol\n"
            "assert tspvol.readers.open_reader and tspvol.readers.Reader\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


# =============================================================================== raw layout warnings
def _raw(tmp_path, name, data=None):
    data = series() if data is None else data
    data.tofile(tmp_path / name)
    return tmp_path / name


def assert_no_warning(call):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return call()


def test_raw_read_of_a_npy_file_warns(tmp_path):
    np.save(tmp_path / "data.npy", series())
    os.replace(tmp_path / "data.npy", tmp_path / "data.bin")
    with pytest.warns(ReaderWarning, match=r"data.bin: it is a \.npy file \(shape \(3, 2, 3, 4\), dtype float32\).*leave out shape and dtype"):
        with pytest.raises(E.ShapeError):  # its header's bytes do not make whole steps
            open_reader(tmp_path / "data.bin", shape=(NZ, NY, NX), dtype="float32")
    assert_reads(assert_no_warning(lambda: open_reader(tmp_path / "data.bin")), series())  # as .npy


@pytest.mark.parametrize("header, text", [
    ("vol.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementType = MET_FLOAT\nElementDataFile = vol.raw\n"),
    ("vol.nhdr", "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 3 2\nencoding: raw\ndata file: vol.raw\n"),
])
def test_raw_shape_that_reorders_a_sibling_header_warns(tmp_path, header, text):
    path = _raw(tmp_path, "vol.raw")
    (tmp_path / header).write_text(text)
    with pytest.warns(ReaderWarning, match=rf"vol.raw: shape \(nz, ny, nx\) = \(4, 3, 2\) reorders the sizes of its header {header} \(4 x 3 x 2, x first\); did you mean shape=\(2, 3, 4\)"):
        reader = open_reader(path, shape=(4, 3, 2), dtype="float32")
    assert reader.shape == (T, 4, 3, 2)  # read as asked
    with pytest.warns(ReaderWarning, match=r"\(1, 6, 4\) disagrees with the sizes"):
        open_reader(path, shape=(1, 6, 4), dtype="float32")
    assert_reads(assert_no_warning(lambda: open_reader(path, shape=(NZ, NY, NX), dtype="float32")), series())


def test_raw_shape_and_dtype_against_the_file_name(tmp_path):
    path = _raw(tmp_path, "skull_4x3x2_float32.raw")
    with pytest.warns(ReaderWarning, match=r"reorders the sizes 4x3x2 of its name.*did you mean shape=\(2, 3, 4\)"):
        open_reader(path, shape=(4, 3, 2), dtype="float32")
    with pytest.warns(ReaderWarning, match="dtype int32 is given, but its name says float32"):
        open_reader(path, shape=(NZ, NY, NX), dtype="int32")
    assert_reads(assert_no_warning(lambda: open_reader(path, shape=(NZ, NY, NX), dtype="<f4")), series())


def test_raw_step_files_warn_from_the_first_file(tmp_path):
    (tmp_path / "raw").mkdir()
    for t in range(T):
        _raw(tmp_path / "raw", f"f_{t}.raw", series()[t])
    (tmp_path / "raw" / "f_0.mhd").write_text("NDims = 3\nDimSize = 4 3 2\n")
    with pytest.warns(ReaderWarning, match=r"f_0.raw: shape .* reorders"):
        open_reader(str(tmp_path / "raw" / "*.raw"), shape=(4, 3, 2), dtype="float32")


def test_reader_warning_is_a_user_warning():
    assert issubclass(ReaderWarning, UserWarning)
    assert issubclass(E.MissingDependencyError, ImportError) and issubclass(E.MissingDependencyError, E.TspvolError)
    assert "MissingDependencyError" in E.__all__
    assert all(isinstance(getattr(Reader, key, None), (type(None))) for key in METADATA)
