"""The input readers (``tspvol.readers``): every format read back step by step equals what
was written (dtype and values), with the shape, spacing, origin and times the file states;
every bad input gives its typed error, and the message names the file and the step.

Files are made in ``tmp_path`` with tiny arrays whose every voxel of every step differs, so
a step read from the wrong place, in the wrong order or transposed cannot pass.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: F401,I001  (imports tspvol, retrying while the core is rebuilt)
from tspvol import errors as E
from tspvol.inputs import load_input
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
    vti_series,  # noqa: F401 (a fixture)
    write_pvd,
    write_steps,
    write_vti,
    xr,
)
from tspvol.readers import (
    ArrayReader,
    NpyReader,
    Reader,
    StepFilesReader,
    VtiSeriesReader,
    XarrayReader,
    natural_key,
    open_reader,
)

# =============================================================================== arrays
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int16, np.uint8, np.int64, np.float16])
def test_array_reader_reads_every_step(dtype):
    data = series(dtype)
    reader = ArrayReader(data)
    assert_reads(reader, data)
    assert reader.spacing is None and reader.origin is None and reader.times is None
    assert open_reader(data).shape == data.shape


def test_array_reader_metadata_and_conversion():
    data = series(np.int16)
    reader = ArrayReader(data, spacing=(0.5, 1, 2), origin=(1, 2, 3), times=[0.0, 0.5, 1.5],
                         description="test data")
    assert reader.spacing == (0.5, 1.0, 2.0)
    assert reader.origin == (1.0, 2.0, 3.0)
    np.testing.assert_array_equal(reader.times, [0.0, 0.5, 1.5])
    assert reader.description == "test data"
    whole = np.asarray(reader)
    assert whole.dtype == np.int16 and np.array_equal(whole, data)
    assert all(np.array_equal(step, data[t]) for t, step in enumerate(reader))
    assert "test data" in repr(reader)


def test_array_reader_steps_are_read_only_views():
    data = series()
    step = ArrayReader(data).read_step(1)
    assert not step.flags.writeable
    assert np.shares_memory(step, data)
    with pytest.raises(ValueError):
        step[0, 0, 0] = -1
    assert data.flags.writeable  # the caller's array is untouched


def test_array_reader_over_memmap(tmp_path):
    data = series(np.uint16)
    path = tmp_path / "m.dat"
    data.tofile(path)
    mm = np.memmap(path, dtype=np.uint16, mode="r", shape=data.shape)
    assert_reads(ArrayReader(mm), data)


class CountingArray:
    """An array-like that records which indices were asked for (a lazy store's stand-in)."""

    def __init__(self, data):
        self._data, self.keys = data, []
        self.shape, self.dtype = data.shape, data.dtype

    def __getitem__(self, key):
        self.keys.append(key)
        return self._data[key]


def test_array_reader_reads_only_the_step_asked_for():
    data = series()
    lazy = CountingArray(data)
    reader = open_reader(lazy)
    assert lazy.keys == []
    assert np.array_equal(reader.read_step(2), data[2])
    assert lazy.keys == [2]


@pytest.mark.parametrize("bad, error, words", [
    (series()[0], E.ShapeError, ["4-D", "array[None]"]),
    (np.zeros((2, 3)), E.ShapeError, ["4-D"]),
    (np.zeros((0, 2, 2, 2)), E.ShapeError, ["empty"]),
    (np.zeros((2, 2, 2, 2), dtype=bool), E.InputTypeError, ["bool", "not numeric"]),
    (np.zeros((2, 2, 2, 2), dtype=complex), E.InputTypeError, ["complex128"]),
    (np.full((2, 2, 2, 2), "a"), E.InputTypeError, ["not numeric"]),
    (np.empty((2, 2, 2, 2), dtype=object), E.InputTypeError, ["object"]),
])
def test_array_reader_refuses_bad_arrays(bad, error, words):
    with pytest.raises(error) as excinfo:
        ArrayReader(bad)
    for word in words:
        assert word in message(excinfo)


@pytest.mark.parametrize("value, shown", [(np.inf, "+Inf"), (-np.inf, "-Inf")])
def test_array_reader_refuses_inf_naming_step_and_voxel(value, shown):
    data = series()
    data[1, 1, 2, 0] = value
    data[1, 1, 2, 3] = value
    data[1, 0, 0, 1] = np.nan  # a missing voxel before them is not what is reported
    reader = ArrayReader(data, description="my data")
    assert np.array_equal(reader.read_step(0), data[0])  # the check is per step
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(1)
    text = message(excinfo)
    assert "step 1 of my data" in text
    assert "(z, y, x) = (1, 2, 0)" in text and shown in text and "2 infinite" in text
    assert isinstance(excinfo.value, ValueError)


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_array_reader_passes_nan_through_as_missing(dtype):
    data = series(dtype)
    data[1, 1, 2, 0] = np.nan
    data[2] = np.nan  # a step with no value at all
    reader = ArrayReader(data)
    assert reader.dtype == np.dtype(dtype)
    assert_reads(reader, data)
    assert np.isnan(reader.read_step(1)[1, 2, 0]) and np.count_nonzero(np.isnan(reader.read_step(1))) == 1


def test_step_index_is_checked():
    reader = ArrayReader(series())
    with pytest.raises(E.StepOutOfRangeError, match="steps 0 to 2"):
        reader.read_step(3)
    with pytest.raises(IndexError):
        reader.read_step(-1)
    for bad in (1.0, True, "1"):
        with pytest.raises(E.InputTypeError):
            reader.read_step(bad)
    assert np.array_equal(reader.read_step(np.int64(2)), series()[2])


@pytest.mark.parametrize("kwargs", [{"spacing": (1, 0, 1)}, {"spacing": (1, 2)}, {"origin": (0, 0, np.nan)}])
def test_array_reader_refuses_bad_geometry(kwargs):
    with pytest.raises(E.ParameterError):
        ArrayReader(series(), **kwargs)


def test_array_reader_refuses_wrong_number_of_times():
    with pytest.raises(E.ShapeError, match="2 times for 3 steps"):
        ArrayReader(series(), times=[0, 1])


# =============================================================================== one .npy
@pytest.mark.parametrize("dtype", [np.float32, ">f8", "<i2", ">u2"])
def test_npy_file_reads_back(tmp_path, dtype):
    data = series(dtype)
    path = tmp_path / "series.npy"
    np.save(path, data)
    reader = open_reader(path)
    assert isinstance(reader, NpyReader)
    assert isinstance(reader._array, np.memmap)
    assert str(path) in reader.description
    assert_reads(reader, data)


def test_npy_file_under_another_name_is_recognised(tmp_path):
    data = series()
    path = tmp_path / "series.data"
    with open(path, "wb") as f:
        np.save(f, data)
    assert_reads(open_reader(path), data)


def test_npy_file_refusals(tmp_path):
    np.save(tmp_path / "flat.npy", series()[0])
    with pytest.raises(E.ShapeError) as excinfo:
        open_reader(tmp_path / "flat.npy")
    assert "flat.npy" in message(excinfo) and "(2, 3, 4)" in message(excinfo)

    np.save(tmp_path / "text.npy", np.full((2, 2, 2, 2), "ab"))
    with pytest.raises(E.InputTypeError, match="text.npy.*not numeric"):
        open_reader(tmp_path / "text.npy")

    np.save(tmp_path / "objects.npy", np.empty((2, 2, 2, 2), dtype=object), allow_pickle=True)
    with pytest.raises(E.InputTypeError, match="objects.npy"):
        open_reader(tmp_path / "objects.npy")

    with pytest.raises(E.StoreNotFoundError) as excinfo:
        open_reader(tmp_path / "missing.npy")
    assert "missing.npy" in message(excinfo) and isinstance(excinfo.value, FileNotFoundError)

    np.savez(tmp_path / "two.npz", a=series(), b=series())
    with pytest.raises(E.InvalidInputError, match="npz"):
        open_reader(tmp_path / "two.npz")


def test_npy_file_inf_names_file_step_and_voxel_and_nan_passes(tmp_path):
    data = series(np.float64)
    data[1, 1, 0, 2] = np.nan
    data[2, 0, 1, 3] = -np.inf
    path = tmp_path / "bad.npy"
    np.save(path, data)
    reader = open_reader(path)
    np.testing.assert_array_equal(reader.read_step(1), data[1])  # NaN where the file has NaN
    assert np.isnan(reader.read_step(1)[1, 0, 2])
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(2)
    text = message(excinfo)
    assert "step 2" in text and str(path) in text and "(0, 1, 3)" in text and "-Inf" in text


# =============================================================================== step files
def test_natural_key_orders_numbers_as_numbers():
    names = ["step_10.npy", "step_2.npy", "step_1.npy", "step_0.npy"]
    assert sorted(names, key=natural_key) == ["step_0.npy", "step_1.npy", "step_2.npy", "step_10.npy"]


def test_npy_directory_in_natural_order(tmp_path):
    data = series(np.int16, T=12)
    d = tmp_path / "steps"
    write_steps(d, data, order=[5, 11, 0, 3, 10, 1, 2, 4, 9, 6, 8, 7])
    (d / "notes.txt").write_text("not a step")  # other files in the directory are ignored
    reader = open_reader(d)
    assert isinstance(reader, StepFilesReader)
    assert [os.path.basename(f) for f in reader.files][:4] == ["step_0.npy", "step_1.npy", "step_2.npy", "step_3.npy"]
    assert os.path.basename(reader.files[10]) == "step_10.npy"
    assert_reads(reader, data)
    assert reader.spacing is None and reader.times is None


def test_npy_glob_and_list(tmp_path):
    data = series()
    paths = write_steps(tmp_path / "s", data, name="rho_{}.npy")
    write_steps(tmp_path / "s", data + 0.5, name="p_{}.npy")
    assert_reads(open_reader(str(tmp_path / "s" / "rho_*.npy")), data)
    assert_reads(open_reader(str(tmp_path / "s" / "p_*.npy")), data + 0.5)
    # A list is read in the order given.
    listed = open_reader([paths[2], paths[0], paths[1]])
    assert_reads(listed, data[[2, 0, 1]])


def test_npy_series_with_zero_padding_and_a_stride(tmp_path):
    data = series()
    d = tmp_path / "out"
    d.mkdir()
    for t in range(T):
        np.save(d / f"out_{10 * t:04d}.npy", data[t])
    assert_reads(open_reader(d), data)


def test_npy_series_refuses_a_gap_naming_it(tmp_path):
    data = series(T=4)
    d = tmp_path / "gap"
    write_steps(d, data, order=[0, 1, 3])
    with pytest.raises(E.InvalidInputError) as excinfo:
        open_reader(d)
    text = message(excinfo)
    assert "step_2.npy" in text and "missing" in text and "between step_1.npy and step_3.npy" in text
    # Given as a list the files are read as they are.
    assert len(open_reader(sorted(d.glob("*.npy")))) == 3


def test_npy_series_refuses_padded_gaps(tmp_path):
    d = tmp_path / "padded"
    d.mkdir()
    for n in (0, 10, 20, 40):
        np.save(d / f"t{n:03d}.npy", series()[0])
    with pytest.raises(E.InvalidInputError, match="t030.npy"):
        open_reader(d)


def test_npy_series_refuses_two_series_in_one_directory(tmp_path):
    d = tmp_path / "two"
    write_steps(d, series(), name="rho_{}.npy")
    write_steps(d, series(), name="p_{}.npy")
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(d)
    text = message(excinfo)
    assert "rho_#.npy (3 files)" in text and "p_#.npy (3 files)" in text and "glob" in text


def test_npy_series_refuses_the_same_number_twice(tmp_path):
    d = tmp_path / "twice"
    d.mkdir()
    np.save(d / "s_1.npy", series()[0])
    np.save(d / "s_01.npy", series()[0])
    with pytest.raises(E.InvalidInputError, match="same step number 1"):
        open_reader(d)


def test_npy_series_refuses_mismatched_shapes_up_front(tmp_path):
    d = tmp_path / "shapes"
    write_steps(d, series(T=4))
    np.save(d / "step_2.npy", series(nx=5)[2])
    with pytest.raises(E.ShapeError) as excinfo:
        open_reader(d)
    text = message(excinfo)
    assert "step 2" in text and str(d / "step_2.npy") in text and "(2, 3, 5)" in text and "(2, 3, 4)" in text


def test_npy_series_refuses_wrong_rank_and_dtype(tmp_path):
    d = tmp_path / "rank"
    write_steps(d, series())
    np.save(d / "step_1.npy", series())
    with pytest.raises(E.ShapeError, match=r"step 1 .*step_1.npy.*one \(nz, ny, nx\) step"):
        open_reader(d)
    d = tmp_path / "dtype"
    write_steps(d, series())
    np.save(d / "step_2.npy", series(np.float64)[2])
    with pytest.raises(E.InputTypeError, match=r"step 2 .*step_2.npy.*float64"):
        open_reader(d)
    d = tmp_path / "text"
    write_steps(d, np.full((2, 2, 2, 2), "x"))
    with pytest.raises(E.InputTypeError, match="step 0 .*step_0.npy.*not numeric"):
        open_reader(d)


def test_npy_series_checks_each_file_as_it_is_read(tmp_path):
    data = series()
    d = tmp_path / "changing"
    paths = write_steps(d, data)
    reader = open_reader(d)
    os.remove(paths[1])
    np.save(paths[2], series(nx=7)[2])
    assert np.array_equal(reader.read_step(0), data[0])  # reads only its own file
    with pytest.raises(E.StoreNotFoundError) as excinfo:
        reader.read_step(1)
    assert "step 1" in message(excinfo) and str(paths[1]) in message(excinfo)
    with pytest.raises(E.ShapeError) as excinfo:
        reader.read_step(2)
    assert "step 2" in message(excinfo) and str(paths[2]) in message(excinfo)


def test_npy_series_inf_names_file_step_and_voxel_and_nan_passes(tmp_path):
    data = series()
    data[1, 0, 2, 1] = np.nan
    data[2, 1, 0, 3] = np.inf
    d = tmp_path / "nan"
    write_steps(d, data)
    reader = open_reader(d)
    np.testing.assert_array_equal(reader.read_step(1), data[1])
    assert np.isnan(reader.read_step(1)[0, 2, 1])
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(2)
    text = message(excinfo)
    assert "step 2" in text and str(d / "step_2.npy") in text and "(1, 0, 3)" in text


def test_step_series_missing_inputs(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(E.StoreNotFoundError, match="no step files"):
        open_reader(tmp_path / "empty")
    with pytest.raises(E.StoreNotFoundError, match="no files match"):
        open_reader(str(tmp_path / "nothing_*.npy"))
    np.save(tmp_path / "here.npy", series()[0])
    with pytest.raises(E.StoreNotFoundError, match="step 1 .*gone.npy"):
        StepFilesReader([tmp_path / "here.npy", tmp_path / "gone.npy"])


# =============================================================================== raw files
@pytest.mark.parametrize("dtype", ["<u2", ">f4", "float64", "i1"])
def test_raw_directory_reads_back(tmp_path, dtype):
    data = series(dtype)
    d = tmp_path / "raw"
    d.mkdir()
    for t in range(T):
        data[t].tofile(d / f"frame{t}.raw")
    reader = open_reader(d, shape=(NZ, NY, NX), dtype=dtype)
    assert isinstance(reader, StepFilesReader)
    assert_reads(reader, data)
    assert_reads(open_reader(str(d / "frame*.raw"), shape=[NZ, NY, NX], dtype=np.dtype(dtype)), data)


def test_raw_needs_shape_and_dtype(tmp_path):
    d = tmp_path / "raw"
    d.mkdir()
    for t in range(T):
        series()[t].tofile(d / f"frame{t}.raw")
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(d)
    text = message(excinfo)
    assert "shape and dtype" in text and "frame0.raw" in text
    with pytest.raises(E.ParameterError, match="give dtype"):
        open_reader(d, shape=(NZ, NY, NX))
    with pytest.raises(E.ParameterError, match="give shape"):
        open_reader(str(d / "*.raw"), dtype="float32")
    with pytest.raises(E.ParameterError, match="shape must be"):
        open_reader(d, shape=(NY, NX), dtype="float32")
    with pytest.raises(E.InputTypeError, match="not numeric"):
        open_reader(d, shape=(NZ, NY, NX), dtype="U2")
    with pytest.raises(E.ParameterError, match="not a dtype"):
        open_reader(d, shape=(NZ, NY, NX), dtype="float33")


def test_raw_refuses_wrong_file_sizes(tmp_path):
    d = tmp_path / "raw"
    d.mkdir()
    data = series()
    for t in range(T):
        data[t].tofile(d / f"frame{t}.raw")
    series(nx=5)[1].tofile(d / "frame1.raw")
    with pytest.raises(E.ShapeError) as excinfo:
        open_reader(d, shape=(NZ, NY, NX), dtype="float32")
    text = message(excinfo)
    assert "step 1" in text and str(d / "frame1.raw") in text and "120 bytes" in text and "96" in text


def test_one_raw_file_holding_every_step(tmp_path):
    data = series(">i2")
    path = tmp_path / "all.bin"
    data.tofile(path)
    reader = open_reader(path, shape=(NZ, NY, NX), dtype=">i2")  # T from the file's size
    assert_reads(reader, data)
    assert_reads(open_reader(path, shape=data.shape, dtype=">i2"), data)
    with pytest.raises(E.ShapeError, match="all.bin.*whole number of steps"):
        open_reader(path, shape=(NZ, NY, NX + 1), dtype=">i2")
    with pytest.raises(E.ShapeError, match="all.bin"):
        open_reader(path, shape=(4, NZ, NY, NX), dtype=">i2")
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(path)
    assert "all.bin" in message(excinfo) and "shape=(nz, ny, nx) and dtype" in message(excinfo)


# =============================================================================== NetCDF

@needs_xarray
def test_netcdf_reads_back_with_grid_and_times(netcdf):
    reader = open_reader(netcdf)  # the one 4-D variable is chosen
    assert isinstance(reader, XarrayReader)
    assert reader.var == "rho"
    assert_reads(reader, series(np.int16))
    assert reader.spacing == (0.5, 2.0, 0.25)
    assert reader.origin == (10.0, -1.0, 3.0)
    np.testing.assert_array_equal(reader.times, TIMES)
    assert reader.description == f"NetCDF {netcdf} variable 'rho'"
    reader.close()


@needs_xarray
def test_netcdf_reads_one_step_at_a_time(netcdf, monkeypatch):
    from xarray.backends import netCDF4_

    sizes = []
    original = netCDF4_.NetCDF4ArrayWrapper.__getitem__

    def recording(self, key):
        out = original(self, key)
        sizes.append(np.asarray(out).size)
        return out

    monkeypatch.setattr(netCDF4_.NetCDF4ArrayWrapper, "__getitem__", recording)
    reader = open_reader(netcdf, var="rho")
    sizes.clear()
    step = reader.read_step(1)
    assert np.array_equal(step, series(np.int16)[1])
    assert sizes and max(sizes) <= NZ * NY * NX


@needs_xarray
def test_netcdf_float_variable_by_name_and_no_coordinates(tmp_path):
    path = tmp_path / "two.nc"
    data = series(np.float32)
    dataset(data, name="p", coords=False, extra={"q": (("time", "z", "y", "x"), data * 2)}).to_netcdf(path)
    reader = open_reader(path, var="q")
    assert_reads(reader, data * 2)
    assert reader.spacing is None and reader.origin is None and reader.times is None
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(path)
    text = message(excinfo)
    assert str(path) in text and "'p'" in text and "'q'" in text and "var=" in text


@needs_xarray
def test_netcdf_unknown_variable_lists_candidates(netcdf):
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(netcdf, var="density")
    text = message(excinfo)
    assert "'density'" in text and "'rho' (time, z, y, x)" in text and "'mask' (y, x)" in text and str(netcdf) in text


@needs_xarray
def test_netcdf_wrong_rank_and_no_candidates(netcdf, tmp_path):
    with pytest.raises(E.ShapeError, match=r"variable 'mask'.*\(y, x\)"):
        open_reader(netcdf, var="mask")
    path = tmp_path / "flat.nc"
    xr.Dataset({"a": (("y", "x"), np.zeros((2, 2)))}).to_netcdf(path)
    with pytest.raises(E.ShapeError, match="no 4-D variable"):
        open_reader(path)


@needs_xarray
def test_netcdf_transposes_dims_named_x_y_z(tmp_path):
    data = series(np.float32)
    path = tmp_path / "xyz.nc"
    dataset(data.transpose(0, 3, 2, 1), dims=("time", "x", "y", "z")).to_netcdf(path)
    reader = open_reader(path)
    assert_reads(reader, data)
    assert reader.spacing == (0.5, 2.0, 0.25) and reader.origin == (10.0, -1.0, 3.0)
    assert "read as (time, z, y, x)" in reader.description


@needs_xarray
def test_netcdf_time_dimension_named_or_found(tmp_path):
    data = series(np.float32)
    stored = np.moveaxis(data, 0, -1)  # (z, y, x, step)
    path = tmp_path / "last.nc"
    xr.Dataset({"v": (("z", "y", "x", "n"), stored)}, coords={"n": TIMES}).to_netcdf(path)
    reader = open_reader(path, time_dim="n")
    assert_reads(reader, data)
    np.testing.assert_array_equal(reader.times, TIMES)
    path2 = tmp_path / "named.nc"
    xr.Dataset({"v": (("z", "y", "x", "time"), stored)}).to_netcdf(path2)
    assert_reads(open_reader(path2), data)  # the dimension called time is time
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(path, time_dim="t")
    assert "'t'" in message(excinfo) and "(z, y, x, n)" in message(excinfo)


@needs_xarray
def test_netcdf_decoded_times(tmp_path):
    path = tmp_path / "dates.nc"
    ds = dataset(coords=False)
    ds = ds.assign_coords(time=np.array(["2020-01-01", "2020-01-02", "2020-01-04"], dtype="datetime64[ns]"))
    ds.to_netcdf(path)
    reader = open_reader(path)
    assert reader.times.dtype.kind == "M"
    assert reader.times[2] == np.datetime64("2020-01-04")


@needs_xarray
def test_netcdf_non_uniform_coordinate_warns_and_leaves_grid_unset(tmp_path):
    path = tmp_path / "stretched.nc"
    ds = dataset().assign_coords(x=np.array([0.0, 1.0, 3.0, 7.0]))
    ds.to_netcdf(path)
    with pytest.warns(UserWarning, match="'x' is non-uniform"):
        reader = open_reader(path)
    assert reader.spacing is None and reader.origin is None
    assert_reads(reader, series(np.int16))


@needs_xarray
def test_netcdf_non_numeric_variable(tmp_path):
    path = tmp_path / "flags.nc"
    dataset(series() > 1000, name="flag").to_netcdf(path)
    with pytest.raises(E.InputTypeError) as excinfo:
        open_reader(path)
    assert "bool" in message(excinfo) and str(path) in message(excinfo) and "'flag'" in message(excinfo)


@needs_xarray
def test_netcdf_inf_names_file_step_and_voxel_and_nan_passes(tmp_path):
    data = series(np.float32)
    data[1, 0, 1, 2] = np.inf
    data[2, 1, 1, 1] = np.nan
    path = tmp_path / "holes.nc"
    dataset(data).to_netcdf(path)
    reader = open_reader(path)
    assert np.array_equal(reader.read_step(0), data[0])
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(1)
    text = message(excinfo)
    assert "step 1 of NetCDF" in text and str(path) in text and "(0, 1, 2)" in text
    np.testing.assert_array_equal(reader.read_step(2), data[2])
    assert np.isnan(reader.read_step(2)[1, 1, 1])


@needs_xarray
def test_netcdf_missing_and_unreadable(tmp_path):
    with pytest.raises(E.StoreNotFoundError, match="nope.nc"):
        open_reader(tmp_path / "nope.nc")
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"not a netcdf file at all")
    with pytest.raises(E.InvalidInputError, match="bad.nc.*not readable as NetCDF"):
        open_reader(bad)


@needs_xarray
def test_xarray_objects_in_memory():
    data = series(np.float32)
    ds = dataset(data)
    assert_reads(open_reader(ds), data)
    reader = open_reader(ds["rho"])
    assert_reads(reader, data)
    assert reader.spacing == (0.5, 2.0, 0.25)


# =============================================================================== HDF5
@needs_xarray
def test_hdf5_plain_datasets(tmp_path):
    h5py = pytest.importorskip("h5py")
    data = series(np.float64)
    path = tmp_path / "sim.h5"
    with h5py.File(path, "w") as f:
        f["rho"] = data
        f["fields/q"] = series(np.int32, offset=7)
        f["meta"] = np.arange(3)
    reader = open_reader(path)  # rho is the only 4-D dataset at the root
    assert reader.description == f"HDF5 {path} variable 'rho'"
    assert_reads(reader, data)
    assert reader.spacing is None and reader.times is None
    in_group = open_reader(path, var="fields/q")
    assert_reads(in_group, series(np.int32, offset=7))
    assert "group 'fields'" in in_group.description
    with pytest.raises(E.ParameterError, match="no variable 'p'.*'rho'"):
        open_reader(path, var="p")


@needs_xarray
def test_hdf5_written_as_netcdf4_keeps_coordinates(tmp_path):
    path = tmp_path / "flow.h5"
    dataset().to_netcdf(path, engine="h5netcdf")
    reader = open_reader(path)
    assert_reads(reader, series(np.int16))
    assert reader.spacing == (0.5, 2.0, 0.25)
    np.testing.assert_array_equal(reader.times, TIMES)


# =============================================================================== Zarr
@needs_xarray
def test_zarr_written_by_xarray(tmp_path):
    pytest.importorskip("zarr")
    path = tmp_path / "flow.zarr"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zarr 3 notes that consolidated metadata is not in its spec
        dataset(series(np.float32)).to_zarr(path, mode="w")
    reader = open_reader(path)
    assert reader.description == f"Zarr {path} variable 'rho'"
    assert_reads(reader, series(np.float32))
    assert reader.spacing == (0.5, 2.0, 0.25) and reader.origin == (10.0, -1.0, 3.0)
    np.testing.assert_array_equal(reader.times, TIMES)
    with pytest.raises(E.ParameterError, match="'nope'"):
        open_reader(path, var="nope")


@needs_xarray
def test_zarr_written_by_zarr(tmp_path):
    zarr = pytest.importorskip("zarr")
    data = series(np.uint16)
    zarr.save_array(str(tmp_path / "a.zarr"), data)
    reader = open_reader(tmp_path / "a.zarr")
    assert_reads(reader, data)
    group = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    group.create_array("rho", data=data)
    group.create_array("other", data=np.zeros(3))
    reader = open_reader(tmp_path / "g.zarr")
    assert "array 'rho'" in reader.description
    assert_reads(reader, data)


# =============================================================================== VTK


@needs_vtk
def test_pvd_reads_back_with_grid_and_times(vti_series):
    root, rho, p = vti_series
    reader = open_reader(root / "flow.pvd")
    assert isinstance(reader, VtiSeriesReader)
    assert reader.var == "rho"  # the active scalars
    assert_reads(reader, rho)
    assert reader.spacing == (0.5, 2.0, 0.25) and reader.origin == (10.0, -1.0, 3.0)
    np.testing.assert_array_equal(reader.times, TIMES)
    assert reader.description == f"VTK series {root / 'flow.pvd'} array 'rho'"
    assert_reads(open_reader(root / "flow.pvd", var="p"), p)


@needs_vtk
def test_vti_list_glob_and_directory(vti_series):
    root, rho, p = vti_series
    files = [root / "vtk" / f"flow_{t}.vti" for t in range(T)]
    assert_reads(open_reader(files, var="p"), p)
    assert_reads(open_reader(str(root / "vtk" / "*.vti")), rho)
    reader = open_reader(root / "vtk")
    assert_reads(reader, rho)
    assert reader.times is None
    single = open_reader(files[1])
    assert single.shape == (1, NZ, NY, NX) and np.array_equal(single.read_step(0), rho[1])


@needs_vtk
def test_vti_extent_start_moves_the_origin(tmp_path):
    data = series(np.float32, T=1)
    write_vti(tmp_path / "a.vti", {"f": data[0]}, spacing=(0.5, 1.0, 2.0), origin=(1.0, 1.0, 1.0), start=(2, 0, 1))
    reader = open_reader(tmp_path / "a.vti")
    assert reader.var == "f"  # the only array
    assert reader.origin == (2.0, 1.0, 3.0)
    assert_reads(reader, data)


@needs_vtk
def test_vti_choice_of_array(vti_series, tmp_path):
    root, _, _ = vti_series
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(root / "flow.pvd", var="density")
    assert "'density'" in message(excinfo) and "'rho'" in message(excinfo) and "'p'" in message(excinfo)
    write_vti(tmp_path / "two.vti", {"a": series()[0], "b": series()[0]})
    with pytest.raises(E.ParameterError, match="var=NAME: 'a', 'b'"):
        open_reader(tmp_path / "two.vti")
    write_vti(tmp_path / "vec.vti", {"v": np.zeros((NZ, NY, NX, 3), np.float32)})
    with pytest.raises(E.ShapeError, match="3 components"):
        open_reader(tmp_path / "vec.vti")


@needs_vtk
def test_vti_mismatched_step_shape_names_file_and_step(tmp_path):
    d = tmp_path / "v"
    d.mkdir()
    write_vti(d / "s_0.vti", {"f": series()[0]})
    write_vti(d / "s_1.vti", {"f": series(nx=5)[1]})
    reader = open_reader(d)
    assert np.array_equal(reader.read_step(0), series()[0])
    with pytest.raises(E.ShapeError) as excinfo:
        reader.read_step(1)
    text = message(excinfo)
    assert "step 1" in text and str(d / "s_1.vti") in text and "(2, 3, 5)" in text


@needs_vtk
def test_vti_moved_grid_is_refused(tmp_path):
    write_vti(tmp_path / "s_0.vti", {"f": series()[0]}, spacing=(1, 1, 1))
    write_vti(tmp_path / "s_1.vti", {"f": series()[1]}, spacing=(2, 1, 1))
    reader = open_reader(str(tmp_path / "s_*.vti"))
    with pytest.raises(E.InvalidInputError, match="step 1 .*s_1.vti.*spacing"):
        reader.read_step(1)


@needs_vtk
def test_vti_nan_names_file_step_and_voxel(tmp_path):
    data = series(np.float32)
    data[2, 1, 2, 3] = np.inf
    files = []
    for t in range(T):
        files.append(tmp_path / f"s_{t}.vti")
        write_vti(files[-1], {"f": data[t]})
    reader = open_reader(files)
    with pytest.raises(E.NonFiniteError) as excinfo:
        reader.read_step(2)
    text = message(excinfo)
    assert "step 2" in text and str(files[2]) in text and "(1, 2, 3)" in text and "+Inf" in text


@needs_vtk
def test_pvd_refusals(vti_series, tmp_path):
    root, _, _ = vti_series
    write_pvd(root / "gap.pvd", [(0, "vtk/flow_0.vti", 0), (1, "vtk/missing.vti", 0)])
    with pytest.raises(E.StoreNotFoundError) as excinfo:
        open_reader(root / "gap.pvd")
    assert "step 1" in message(excinfo) and "missing.vti" in message(excinfo)
    write_pvd(root / "parts.pvd", [(0, "vtk/flow_0.vti", 0), (0, "vtk/flow_1.vti", 1)])
    with pytest.raises(E.InvalidInputError, match="several parts"):
        open_reader(root / "parts.pvd")
    (root / "broken.pvd").write_text("<VTKFile type='Collection'><Collection>")
    with pytest.raises(E.InvalidInputError, match="broken.pvd"):
        open_reader(root / "broken.pvd")
    with pytest.raises(E.StoreNotFoundError, match="none.pvd"):
        open_reader(root / "none.pvd")


# =============================================================================== open_reader
@needs_xarray
def test_open_reader_passes_readers_through_and_refuses_options_that_do_not_apply(tmp_path, netcdf):
    reader = ArrayReader(series())
    assert open_reader(reader) is reader
    with pytest.raises(E.ParameterError, match="var"):
        open_reader(reader, var="rho")
    np.save(tmp_path / "s.npy", series())
    with pytest.raises(E.ParameterError, match=r"var='rho' does not apply"):
        open_reader(tmp_path / "s.npy", var="rho")
    with pytest.raises(E.ParameterError, match="shape"):
        open_reader(netcdf, shape=(2, 3, 4))
    with pytest.raises(E.ParameterError, match="time_dim"):
        open_reader(series(), time_dim="t")


def test_open_reader_unknown_format(tmp_path):
    path = tmp_path / "data.xyz"
    path.write_bytes(b"\0" * 16)
    with pytest.raises(E.ParameterError) as excinfo:
        open_reader(path)
    assert "unknown format" in message(excinfo) and "shape=(nz, ny, nx) and dtype" in message(excinfo)


def test_open_reader_missing_paths(tmp_path):
    for name in ("nothing.h5", "nothing.zarr", "nothing.pvd", "nothing", "nothing.vti"):
        with pytest.raises(E.StoreNotFoundError) as excinfo:
            open_reader(tmp_path / name)
        assert name in message(excinfo) and isinstance(excinfo.value, FileNotFoundError)


# =============================================================================== load_input and build
@needs_xarray
def test_load_input_opens_the_new_formats(netcdf, tmp_path):
    reader = load_input(str(netcdf))
    assert isinstance(reader, Reader) and reader.shape == (T, NZ, NY, NX)
    by_colon = load_input(f"{netcdf}:rho")
    assert by_colon.var == "rho"
    with pytest.raises(E.ParameterError, match="'nope'"):
        load_input(f"{netcdf}:nope")
    d = tmp_path / "steps"
    write_steps(d, series())
    assert load_input(str(d)).shape == (T, NZ, NY, NX)
    assert load_input(str(d / "step_*.npy")).shape == (T, NZ, NY, NX)
    np.save(tmp_path / "s.npy", series())
    assert isinstance(load_input(str(tmp_path / "s.npy")), np.memmap)  # as before


def test_build_accepts_a_reader(tmp_path):
    data = series(np.float32, T=2, nz=8, ny=9, nx=10)
    write_steps(tmp_path / "s", data)
    reader = open_reader(tmp_path / "s")
    from_reader = tspvol.build(reader, brick=8, progress=False)
    from_array = tspvol.build(data, brick=8, progress=False)
    assert from_reader.shape == from_array.shape
    for key, values in from_array.stats().items():
        np.testing.assert_array_equal(from_reader.stats()[key], values)


@needs_vtk
def test_unreadable_vti_is_refused_quietly(tmp_path, capfd):
    path = tmp_path / "bad.vti"
    path.write_text("garbage")
    with pytest.raises(E.InvalidInputError) as excinfo:
        open_reader(path)
    assert str(path) in message(excinfo) and "step 0" in message(excinfo) and "syntax error" in message(excinfo)
    assert capfd.readouterr().err == ""  # VTK's own error printing is collected into the message


@needs_xarray
def test_cli_reads_a_netcdf_input(netcdf):
    from typer.testing import CliRunner

    from tspvol.cli import app

    result = CliRunner().invoke(app, ["info", f"{netcdf}:rho", "--brick", "8", "--no-progress", "--tol", "0:0"])
    assert result.exit_code == 0, result.output
    assert "3 steps x 2 x 3 x 4" in result.stdout
    result = CliRunner().invoke(app, ["info", f"{netcdf}:nope", "--no-progress"])
    assert result.exit_code == 2 and "no variable 'nope'" in result.output
