"""``tspvol animate`` and :func:`tspvol.animate.animate`: movies read back with the requested
frame count and size, the statistics CSV beside them, the orbit, the burnt-in labels."""

from __future__ import annotations

import csv

import imageio.v3 as iio
import numpy as np
import pytest
from typer.testing import CliRunner

import tspvol
from tspvol.animate import animate, orbit_camera, parse_steps, stats_path_for
from tspvol.cli import app
from tspvol.errors import ParameterError, StepOutOfRangeError

TINY = "shock_wave:64x16x16x6"
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def mp4_frames(path) -> list[np.ndarray]:
    # iterated: the reader reports an MP4's length as infinite
    return [f for f in iio.imiter(path, plugin="FFMPEG")]


@pytest.fixture(scope="module")
def tree():
    return tspvol.build(tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=6), brick=16, progress=False)


@pytest.mark.parametrize("width, height", [(96, 64), (101, 75)], ids=["even", "odd"])
def test_mp4_keeps_the_frame_count_and_size(tmp_path, width, height):
    out = tmp_path / "shock.mp4"
    result = invoke("animate", TINY, "-o", out, "--steps", "1:6", "--width", width, "--height", height,
                    "--tt", "0.01", "--brick", "16", "--no-progress")
    assert result.exit_code == 0, result.output
    frames = mp4_frames(out)
    assert len(frames) == 5
    assert {f.shape for f in frames} == {(height, width, 3)}  # not padded to multiples of 16
    assert f"5 frames {width}x{height}" in result.stdout

    rows = list(csv.DictReader(open(tmp_path / "shock.stats.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5]
    assert [int(r["frame"]) for r in rows] == [0, 1, 2, 3, 4]
    for r in rows:
        assert float(r["ms"]) > 0
        assert int(r["items_mean"]) + int(r["items_data"]) + int(r["items_skipped"]) > 0
    assert sum(int(r["images_reused"]) for r in rows) > 0  # tt = 0.01 reuses images across steps


def test_gif_frames_and_a_stats_path(tmp_path):
    out = tmp_path / "shock.gif"
    stats = tmp_path / "elsewhere.csv"
    result = invoke("animate", TINY, "-o", out, "--steps", "0:6:2", "--width", 60, "--height", 44,
                    "--stats", stats, "--brick", "16", "--fps", "5")
    assert result.exit_code == 0, result.output
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (3, 44, 60)
    assert [int(r["step"]) for r in csv.DictReader(open(stats))] == [0, 2, 4]
    assert not (tmp_path / "shock.stats.csv").exists()
    assert not list(tmp_path.glob(".*partial*"))


def test_every_render_option_reaches_the_movie(tmp_path, tree):
    """The movie's frame is the Python API's frame with the same settings (up to the GIF
    palette)."""
    out = tmp_path / "options.gif"
    args = ["--steps", "2:3", "--width", 48, "--height", 40, "--azimuth", 40, "--elevation", 30, "--zoom", 1.2,
            "--fov", 40, "--colormap", "gray", "--opacity", "1.05:0,3.8:0.2", "--range", "1,3.8",
            "--step", 0.7, "--shading", "--background", "0.2,0.2,0.2", "--brick", 16, "--no-label", "--no-colorbar", "--no-axes"]
    assert invoke("animate", TINY, "-o", out, *args).exit_code == 0
    movie = iio.imread(out, index=None)[0][..., :3].astype(int)
    camera = tspvol.Camera.orbit(tree, azimuth=40, elevation=30, zoom=1.2, fov=40)
    tf = tspvol.TransferFunction("gray", [(1.05, 0.0), (3.8, 0.2)], range=(1.0, 3.8))
    r = tspvol.Renderer(tree, 48, 40, camera, tf, step=0.7, shading=True, background=(0.2, 0.2, 0.2))
    want = r.render(2).to_uint8().astype(int)
    assert np.abs(movie - want).max() <= 8  # GIF palette quantisation of a grey image


def test_reference_frames_equal_exact_tree_frames(tmp_path):
    out = tmp_path / "ref.mp4"
    args = ["--steps", "0:3", "--width", 64, "--height", 48, "--brick", 16, "--no-label", "--no-colorbar"]
    assert invoke("animate", TINY, "-o", out, *args, "--reference").exit_code == 0
    assert invoke("animate", TINY, "-o", tmp_path / "tree.mp4", *args).exit_code == 0
    rows = list(csv.DictReader(open(tmp_path / "ref.stats.csv")))
    assert all(int(r["images_rendered"]) == 0 and int(r["samples"]) > 0 for r in rows)  # no tree, no images
    a, b = mp4_frames(out), mp4_frames(tmp_path / "tree.mp4")
    assert len(a) == len(b) == 3
    assert max(np.abs(x.astype(int) - y).max() for x, y in zip(a, b)) <= 2  # same pixels, up to encoding


def test_orbit_turns_the_camera(tmp_path, tree):
    out = tmp_path / "orbit.mp4"
    r = tspvol.Renderer(tree, 64, 48)
    before = r.camera
    movie = animate(r, out, [3, 3, 3, 3], orbit=360, label=False, colorbar=False, axes=False)
    assert r.camera == before  # restored
    assert [row["orbit_deg"] for row in movie.rows] == [0, 90, 180, 270]
    frames = mp4_frames(out)
    assert len(frames) == 4
    # the same step from four sides: every frame differs from the first
    assert all(np.abs(f.astype(int) - frames[0]).mean() > 2 for f in frames[1:])
    # frame 2 is the view from azimuth 30 + 180
    far = tspvol.Renderer(tree, 64, 48, tspvol.Camera.orbit(tree, azimuth=210)).render(3).to_uint8()
    assert np.abs(frames[2].astype(int) - far).mean() < 2


def test_orbit_camera_adds_to_the_azimuth(tree):
    for az, turn in ((30, 45), (-10, 200), (0, -90)):
        a = orbit_camera(tspvol.Camera.orbit(tree, azimuth=az, elevation=25), turn)
        b = tspvol.Camera.orbit(tree, azimuth=az + turn, elevation=25)
        assert np.allclose(a.position, b.position) and np.allclose(a.up, b.up) and a.height == b.height


def test_the_label_and_colour_bar_are_burnt_in(tmp_path, tree):
    r = tspvol.Renderer(tree, 96, 64, transfer_function=tspvol.TransferFunction("viridis"))
    plain = animate(r, tmp_path / "plain.gif", "4", label=False, colorbar=False, axes=False, stats=False)
    assert plain.stats_path is None and not (tmp_path / "plain.stats.csv").exists()
    marked = animate(r, tmp_path / "marked.gif", "4", times=[0.1 * t for t in range(6)])
    a = iio.imread(tmp_path / "plain.gif", index=None)[0][..., :3].astype(int)
    b = iio.imread(tmp_path / "marked.gif", index=None)[0][..., :3].astype(int)
    changed = np.abs(a - b).sum(axis=2) > 30
    assert changed[:16, :48].any()  # the step label, top left
    bar = changed[:, -12:]  # the colour bar, at the right
    assert bar.sum() > 0.2 * 64 * 3
    assert marked.frames == 1 and (marked.width, marked.height) == (96, 64)


def test_the_axes_triad_is_burnt_in_unless_turned_off(tmp_path):
    args = ["--steps", "2:3", "--width", 160, "--height", 120, "--brick", 16, "--no-label", "--no-colorbar"]
    assert invoke("animate", TINY, "-o", tmp_path / "axes.gif", *args).exit_code == 0
    assert invoke("animate", TINY, "-o", tmp_path / "plain.gif", *args, "--no-axes").exit_code == 0
    a = iio.imread(tmp_path / "axes.gif", index=None)[0][..., :3].astype(int)
    b = iio.imread(tmp_path / "plain.gif", index=None)[0][..., :3].astype(int)
    changed = np.abs(a - b).sum(axis=2) > 60
    assert changed[-40:, :40].sum() > 30  # the triad, bottom left
    assert changed[:60, :].mean() < 0.01  # and nothing else (up to the GIF palette)


def test_parse_steps():
    assert parse_steps("0:30", 30) == range(0, 30)
    assert parse_steps(":", 5) == range(5)
    assert parse_steps("2:", 5) == range(2, 5)
    assert parse_steps(":3", 5) == range(0, 3)
    assert parse_steps("0:5:2", 5) == range(0, 5, 2)
    assert parse_steps("4", 5) == range(4, 5)
    with pytest.raises(StepOutOfRangeError, match="steps 0 to 4"):
        parse_steps("0:6", 5)
    with pytest.raises(StepOutOfRangeError):
        parse_steps("5", 5)
    with pytest.raises(ParameterError, match="stride must be >= 1"):
        parse_steps("0:5:0", 5)
    with pytest.raises(ParameterError, match="START:STOP"):
        parse_steps("a:b", 5)
    assert stats_path_for("out/movie.mp4").as_posix() == "out/movie.stats.csv"


@pytest.mark.parametrize("args, message", [
    (["-o", "{tmp}/movie.avi"], "give a .mp4 or .gif file name"),
    (["-o", "{tmp}/missing/movie.mp4"], "does not exist"),
    (["-o", "{tmp}/m.mp4", "--steps", "0:9"], "steps '0:9' are out of range: the series has steps 0 to 5"),
    (["-o", "{tmp}/m.mp4", "--steps", "x"], "expected START:STOP[:STRIDE]"),
    (["-o", "{tmp}/m.mp4", "--colormap", "nope"], "unknown colour map 'nope'"),
    (["-o", "{tmp}/m.mp4", "--stats", "{tmp}/m.mp4"], "cannot be the movie itself"),
])
def test_bad_arguments_are_one_error_line(tmp_path, args, message):
    result = invoke("animate", TINY, *[a.format(tmp=tmp_path) for a in args], "--brick", "16")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob(".*partial*"))
