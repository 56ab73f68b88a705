"""The command line: output equals the Python API, errors are one line, the demo's report is
consistent with itself."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from typer.testing import CliRunner

import tspvol
from tspvol import demo
from tspvol.cli import app
from tspvol.errors import ParameterError, ShapeError, StoreNotFoundError
from tspvol.inputs import load_input

TINY = "shock_wave:64x16x16x4"
runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def tiny_data():
    return tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=4)


# ----------------------------------------------------------------------------- render
# Every render setting away from its default, so that a setting the CLI dropped shows.
RENDER_ARGS = [
    "-t", "2", "--ts", "0.01", "--tt", "0.01", "--width", "48", "--height", "40",
    "--azimuth", "40", "--elevation", "30", "--zoom", "1.2", "--fov", "40",
    "--colormap", "inferno", "--opacity", "1.05:0,3.8:0.2", "--range", "1,3.8", "--scale", "log",
    "--step", "0.7", "--shading", "--background", "0.1,0.2,0.3", "--brick", "16", "--metric", "cov",
]


def _python_renderer(data):
    tree = tspvol.build(data, brick=16, metric="cov", progress=False)
    camera = tspvol.Camera.orbit(tree, azimuth=40, elevation=30, zoom=1.2, fov=40)
    tf = tspvol.TransferFunction("inferno", [(1.05, 0.0), (3.8, 0.2)], range=(1.0, 3.8), scale="log")
    return tspvol.Renderer(tree, 48, 40, camera, tf, step=0.7, shading=True, background=(0.1, 0.2, 0.3))


def test_render_equals_the_python_api(tmp_path, tiny_data):
    out = tmp_path / "cli.png"
    result = invoke("render", TINY, "-o", out, *RENDER_ARGS)
    assert result.exit_code == 0, result.output
    assert len(result.stdout.strip().splitlines()) == 1  # the frame stats in one line
    assert "items mean/data/skipped" in result.stdout

    expected = tmp_path / "python.png"
    _python_renderer(tiny_data).render(2, 0.01, 0.01).save(expected)
    cli_pixels, python_pixels = iio.imread(out), iio.imread(expected)
    assert cli_pixels.shape == (40, 48, 3)
    assert (cli_pixels != [26, 51, 76]).any(axis=-1).mean() > 0.1  # the volume, not just background
    np.testing.assert_array_equal(cli_pixels, python_pixels)


def test_reference_equals_the_reference_renderer(tmp_path, tiny_data):
    out = tmp_path / "cli.png"
    result = invoke("render", TINY, "-o", out, "--reference", *RENDER_ARGS)
    assert result.exit_code == 0, result.output
    assert "reference" in result.stdout

    expected = tmp_path / "python.png"
    _python_renderer(tiny_data).render_reference(2).save(expected)
    np.testing.assert_array_equal(iio.imread(out), iio.imread(expected))


def test_npy_input_renders_like_the_data_set(tmp_path, tiny_data):
    path = tmp_path / "series.npy"
    np.save(path, tiny_data)
    a, b = tmp_path / "npy.png", tmp_path / "dataset.png"
    assert invoke("render", path, "-o", a, "--width", "32", "--height", "24", "-t", "1").exit_code == 0
    assert invoke("render", TINY, "-o", b, "--width", "32", "--height", "24", "-t", "1").exit_code == 0
    np.testing.assert_array_equal(iio.imread(a), iio.imread(b))


# ----------------------------------------------------------------------------- errors
BAD_RENDER_ARGS = {
    "unknown data set": ["no_such_set"],
    "bad sizes": ["shock_wave:64x16"],
    "zero size": ["shock_wave:0x16x16x4"],
    "step out of range": [TINY, "-t", "9"],
    "negative step": [TINY, "-t", "-1"],
    "negative spatial tolerance": [TINY, "--ts", "-0.5"],
    "negative temporal tolerance": [TINY, "--tt", "-1"],
    "opacity out of order": [TINY, "--opacity", "2:0.1,1:0.2"],
    "opacity not pairs": [TINY, "--opacity", "1,2"],
    "unknown colour map": [TINY, "--colormap", "no_such_map"],
    "missing npy": ["/no/such/file.npy"],
    "zero width": [TINY, "--width", "0"],
    "bad range": [TINY, "--range", "3,1"],
    "bad brick": [TINY, "--brick", "12"],
    "unknown option": [TINY, "--no-such-option"],
}


@pytest.mark.parametrize("args", BAD_RENDER_ARGS.values(), ids=BAD_RENDER_ARGS.keys())
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, args):
    result = invoke("render", *args, "-o", tmp_path / "x.png")
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("error: ")
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.output
    assert not (tmp_path / "x.png").exists()


def test_three_d_npy_is_refused(tmp_path):
    path = tmp_path / "volume.npy"
    np.save(path, np.ones((4, 4, 4), dtype=np.float32))
    result = invoke("info", path)
    assert result.exit_code == 2
    assert "array[None]" in result.stderr


def test_console_script_reports_errors_without_traceback(tmp_path):
    script = Path(sys.executable).with_name("tspvol")
    proc = subprocess.run([str(script), "render", "no_such_set", "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: unknown data set")
    assert len(proc.stderr.strip().splitlines()) == 1
    assert proc.stdout == ""


def test_progress_asked_for_shows_in_a_log(tmp_path):
    """`--progress` into a pipe (a batch job's log): the bars are there, redrawn seldom; by
    default a pipe gets none."""
    script = Path(sys.executable).with_name("tspvol")

    def build(*flags: str) -> str:
        proc = subprocess.run([str(script), "build", "shock_wave:64x16x16x40", "-o", str(tmp_path / f"s{len(flags)}.tsp"),
                               *flags], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        return proc.stderr

    shown = build("--progress")
    assert "writing store" in shown and "computing statistics" in shown
    # A few redraws for 40 steps (at the start, the total, the end), not one a step.
    assert shown.count("writing store") < 10
    assert "writing store" not in build()


@pytest.mark.parametrize("command", [[], ["render"], ["info"], ["demo"]])
def test_help_everywhere(command):
    result = invoke(*command, "--help")
    assert result.exit_code == 0
    assert "Usage:" in result.stdout


# ----------------------------------------------------------------------------- inputs
def test_load_input_sizes_follow_the_generators():
    assert load_input("shock_wave:64x16x8x3").shape == (3, 8, 16, 64)
    assert load_input("shear_flow:16x2").shape == (2, 16, 16, 16)
    assert load_input("delta_wing:12x20x10x2").shape == (2, 10, 20, 12)


@pytest.mark.parametrize("spec, error", [
    ("nope", ParameterError), ("shear_flow:16x16x2", ParameterError), ("shock_wave:axbxcxd", ParameterError),
    ("shock_wave:", ParameterError), ("missing.npy", StoreNotFoundError),
])
def test_load_input_errors(spec, error):
    with pytest.raises(error):
        load_input(spec)


@pytest.mark.parametrize("spec", ["ocaen.nc:temperature", "runs/ocaen.h5:rho", "ocaen.zarr:u"])
def test_a_missing_file_with_a_variable_is_reported_missing(tmp_path, monkeypatch, spec):
    """FILE:VAR with no such FILE: the file is named missing (FileNotFoundError, exit code 2),
    not taken for an unknown data set."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match=f"no such file.*'{spec.rpartition(':')[0]}'"):
        load_input(spec)
    result = invoke("build", spec, "-o", tmp_path / "x.tsp")
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("error: no such file") and spec.rpartition(":")[0] in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_load_input_maps_npy_files(tmp_path, tiny_data):
    path = tmp_path / "s.npy"
    np.save(path, tiny_data)
    loaded = load_input(str(path))
    assert isinstance(loaded, np.memmap)
    np.testing.assert_array_equal(loaded, tiny_data)
    np.save(tmp_path / "flat.npy", tiny_data[0, 0])
    with pytest.raises(ShapeError):
        load_input(str(tmp_path / "flat.npy"))


# ----------------------------------------------------------------------------- info
def test_info_prints_the_tree_summary(tiny_data):
    result = invoke("info", TINY, "--brick", "16", "--metric", "cov", "--tol", "0:0.01", "--tol", "0.01:0")
    assert result.exit_code == 0, result.output
    summary = tspvol.build(tiny_data, brick=16, metric="cov", progress=False).summary()
    nodes = re.search(r"nodes\W+(\d+)", result.stdout)
    assert nodes is not None and int(nodes.group(1)) == summary["nodes"]
    assert "ts=0 tt=0.01" in result.stdout and "ts=0.01 tt=0" in result.stdout


# ----------------------------------------------------------------------------- demo
DEMO_W, DEMO_H = 64, 48


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    result = invoke("demo", "--quick", "--out", out, "--width", DEMO_W, "--height", DEMO_H, "--no-progress")
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "report.json").read_text())


def test_demo_writes_every_frame(quick_demo):
    out, report = quick_demo
    steps = report["settings"]["shape"][0]
    assert steps == demo.QUICK_SIZE.steps
    for series in ("tt0", "tt0.01", "reference"):
        frames = sorted((out / "frames" / series).glob("step_*.png"))
        assert len(frames) == steps
        assert iio.imread(frames[0]).shape == (DEMO_H, DEMO_W, 3)
    spatial = list((out / "frames" / "spatial").glob("ts_*_step_*.png"))
    assert len(spatial) == len(report["table3"]["steps"]) * len(demo.SPATIAL_TOLERANCES)
    assert (out / "frames" / "spatial" / "ts_0.05_step_000.png").exists()
    table6 = (out / "report.md").read_text().split("## Table 6")[1].split("##")[0]
    assert sum(line.startswith("| ") for line in table6.splitlines()) == 1 + steps  # header + steps


def test_demo_report_is_consistent(quick_demo):
    _, report = quick_demo
    rows = report["table6"]["rows"]
    assert [r["step"] for r in rows] == list(range(report["settings"]["shape"][0]))
    for r in rows:
        assert r["speedup"] == pytest.approx(r["ms_tt0"] / r["ms_tt001"], abs=1e-3)
        assert float(r["psnr_tt0_db"]) >= 60.0  # tolerance 0 is exact; "inf" reads as inf
        assert r["ssim_tt0"] > 0.999
        for psnr in (r["psnr_db"], r["psnr_tt0_db"]):
            assert psnr == "inf" or isinstance(psnr, float)
    assert rows[0]["images_reused"] == 0
    totals = report["table6"]["totals"]
    assert totals["ms_tt0"] == pytest.approx(sum(r["ms_tt0"] for r in rows), abs=1e-2)

    table3 = report["table3"]["rows"]
    for t in report["table3"]["steps"]:
        by_tol = {r["spatial_tol"]: r for r in table3 if r["step"] == t}
        assert sorted(by_tol) == list(demo.SPATIAL_TOLERANCES)
        for r in by_tol.values():
            assert r["speedup"] == pytest.approx(by_tol[0.0]["ms"] / r["ms"], abs=1e-3)
        assert float(by_tol[0.0]["psnr_db"]) >= 60.0

    t2 = report["table2"]
    assert t2["tree_percent_of_data"] == pytest.approx(100 * t2["tree_mb"] / t2["data_mb"], rel=1e-2)
    assert report["reference"]["frames"] == len(rows)
    assert report["reference"]["samples_per_s_per_core"] > 0
    assert report["machine"]["cores"] >= 1 and report["date"]


def test_demo_movie_has_every_frame(quick_demo):
    out, report = quick_demo
    steps = report["settings"]["shape"][0]
    width, height = demo.movie_frame_size(DEMO_W, DEMO_H)
    count = 0
    for frame in iio.imiter(out / report["files"]["movie"], plugin="FFMPEG"):
        assert frame.shape == (height, width, 3)
        count += 1
    assert count == steps


def test_identical_images_have_infinite_psnr():
    image = np.zeros((16, 16, 4), dtype=np.float32)
    image[4:12, 4:12] = (0.2, 0.5, 0.9, 0.7)
    frame = tspvol.Frame(image, {}, 0)
    psnr, ssim = demo.image_quality(frame, demo.black_rgb(frame))
    assert psnr == float("inf") and ssim == pytest.approx(1.0)
    assert demo._json_psnr(psnr) == "inf"


# ----------------------------------------------------------------------------- one tool
def _one_error_line(result, *words):
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("store") / "tiny.tsp"
    assert invoke("build", TINY, "-o", path, "--brick", "8", "--no-progress").exit_code == 0
    return path


@pytest.mark.parametrize("option", [["--brick", "16"], ["--metric", "cov"], ["--spacing", "1,2,3"], ["--var", "rho"],
                                    ["--shape", "4,4,4"], ["--dtype", "float32"], ["--origin", "0,0,0"]])
@pytest.mark.parametrize("command", ["render", "info", "animate"])
def test_build_options_are_refused_for_a_store(tiny_store, tmp_path, command, option):
    out = {"render": ["-o", tmp_path / "x.png"], "animate": ["-o", tmp_path / "x.mp4"], "info": []}[command]
    result = invoke(command, tiny_store, *out, *option)
    _one_error_line(result, "is a tspvol store", option[0], "only when building")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args,words", [
    (["--step", "0"], ["--step", "must be"]),
    (["--step", "1e-9"], ["--step", "voxel lengths"]),
    (["--zoom", "0"], ["--zoom"]),
    (["--fov", "200"], ["--fov"]),
    (["--range", "3,1"], ["--range"]),
    (["--opacity", "2:0.1,1:0.2"], ["--opacity"]),
    (["--spacing", "0,1,1"], ["spacing"]),
    (["--mode", "max"], ["--mode"]),
])
def test_messages_name_the_options(tmp_path, args, words):
    _one_error_line(invoke("render", TINY, "-o", tmp_path / "x.png", *args), *words)


def test_every_command_takes_the_input_options(tmp_path):
    """--shape/--dtype for raw files work with render, info and serve's option parsing alike,
    and --spacing places the grid (the frame of a stretched grid differs)."""
    raw = tmp_path / "steps"
    raw.mkdir()
    data = tspvol.datasets.shock_wave(nx=32, ny=16, nz=8, steps=3)
    for t in range(3):
        data[t].tofile(raw / f"rho_{t}.raw")
    common = ["--shape", "8,16,32", "--dtype", "float32", "--width", "40", "--height", "30"]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert invoke("render", raw, "-o", a, *common).exit_code == 0
    assert invoke("render", raw, "-o", b, *common, "--spacing", "1,1,3").exit_code == 0
    assert not np.array_equal(iio.imread(a), iio.imread(b))
    result = invoke("info", raw, "--shape", "8,16,32", "--dtype", "float32", "--spacing", "1,1,3")
    assert result.exit_code == 0 and "1, 1, 3 (x, y, z)" in result.stdout


def test_a_raw_shape_that_disagrees_is_warned_about_in_one_line(tmp_path):
    path = tmp_path / "series.raw"
    np.save(path, np.ones((2, 4, 4, 4), np.float32))  # a .npy file read as raw
    (tmp_path / "series.raw.npy").rename(path)
    result = invoke("info", path, "--shape", "4,4,4", "--dtype", "float32")
    warning = [line for line in result.stderr.splitlines() if line.startswith("warning: ")]
    assert len(warning) == 1 and ".npy" in warning[0], result.stderr


def test_a_missing_optional_package_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_vtk(name, *args, **kwargs):
        if name == "vtk" or name.startswith("vtkmodules"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    (tmp_path / "a.vti").write_text("<VTKFile/>")
    monkeypatch.setattr(builtins, "__import__", no_vtk)
    import importlib

    real_module = importlib.import_module

    def no_vtk_module(name, *args, **kwargs):
        if name == "vtk" or name.startswith("vtkmodules"):
            raise ImportError(f"No module named {name!r}")
        return real_module(name, *args, **kwargs)

    monkeypatch.setattr(importlib, "import_module", no_vtk_module)
    _one_error_line(invoke("render", tmp_path / "a.vti", "-o", tmp_path / "x.png"), "pip install 'tspvol[io]'")


def test_a_bug_is_not_a_user_error(monkeypatch, tmp_path):
    """Only tspvol's errors are the user's: anything else shows as a bug with its traceback."""
    import tspvol.cli as cli

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cli, "_tree_of", broken)
    result = invoke("render", TINY, "-o", tmp_path / "x.png")
    assert result.exit_code == 1
    assert "Traceback" in result.stderr and "this is a bug in tspvol" in result.stderr


def test_info_reports_a_store_build_time(tiny_store):
    result = invoke("info", tiny_store, "--tol", "0:0")
    seconds = float(re.search(r"build time\W+([0-9.]+) s \(when the store was built\)", result.stdout).group(1))
    assert seconds > 0
