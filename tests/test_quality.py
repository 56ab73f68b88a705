"""tspvol.quality (image error shared by the demo, the benchmarks and the viewer), tspvol.movie
and tspvol.machine, against independent computations."""

from __future__ import annotations

import math
import os

import imageio.v3 as iio
import numpy as np
import pytest

import tspvol
from tspvol import machine, quality
from tspvol.errors import InputTypeError, ParameterError
from tspvol.movie import MovieWriter, check_movie_path, write_movie


def random_pair(shape=(17, 23, 3), seed=0):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 256, size=shape, dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-20, 21, size=shape), 0, 255).astype(np.uint8)
    return a, b


# --------------------------------------------------------------------------- PSNR
def test_psnr_of_identical_images_is_infinite():
    a, _ = random_pair()
    assert quality.psnr(a, a) == math.inf
    assert quality.psnr(a / 255.0, a / 255.0) == math.inf
    assert quality.psnr_of_mse(0.0) == math.inf


def test_psnr_is_the_closed_form_on_both_scales():
    a, b = random_pair()
    mse = np.mean(((a.astype(np.float64) - b) / 255.0) ** 2)
    want = 10.0 * math.log10(1.0 / mse)
    assert quality.psnr(a, b) == pytest.approx(want, rel=1e-12)
    assert quality.psnr(a / 255.0, b / 255.0) == pytest.approx(want, rel=1e-12)  # float on the unit scale
    assert quality.psnr(a, b / 255.0) == pytest.approx(want, rel=1e-12)  # mixed dtypes
    assert quality.psnr(b, a) == quality.psnr(a, b)
    # One channel of one pixel fully off in a 4 x 4 RGB image: MSE = 1/48.
    z = np.zeros((4, 4, 3), dtype=np.uint8)
    one = z.copy()
    one[1, 2, 0] = 255
    assert quality.psnr(z, one) == pytest.approx(10.0 * math.log10(48.0), rel=1e-12)


def test_psnr_is_reached_from_the_package_as_the_readme_writes_it():
    """`tspvol.quality.psnr` after a plain `import tspvol` (a fresh interpreter)."""
    import subprocess
    import sys

    code = ("import numpy as np, tspvol; z = np.zeros((4, 4, 3), np.uint8); o = z.copy(); o[1, 2, 0] = 255; "
            "print(repr(tspvol.quality.psnr(z, o)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert float(out) == pytest.approx(10.0 * math.log10(48.0), rel=1e-12)


def test_psnr_agrees_with_scikit_image():
    from skimage.metrics import peak_signal_noise_ratio

    a, b = random_pair(seed=3)
    fa, fb = a.astype(np.float32) / 255, b.astype(np.float32) / 255
    assert quality.psnr(fa, fb) == pytest.approx(peak_signal_noise_ratio(fa, fb, data_range=1.0), rel=1e-6)


def test_images_that_cannot_be_compared_are_refused():
    a, _ = random_pair()
    with pytest.raises(ParameterError, match="different shapes"):
        quality.psnr(a, a[:-1])
    with pytest.raises(InputTypeError, match="uint8 or float"):
        quality.psnr(a.astype(np.int16), a.astype(np.int16))
    with pytest.raises(ParameterError, match="at least 7 x 7"):
        quality.ssim(a[:5, :5], a[:5, :5])


# --------------------------------------------------------------------------- SSIM, FLIP, frames
def test_ssim_is_one_for_identical_images_and_less_for_noise():
    a, b = random_pair(seed=1)
    assert quality.ssim(a, a) == pytest.approx(1.0)
    assert quality.ssim(a, b) < 0.99
    assert quality.ssim(a, b) == pytest.approx(quality.ssim(a / 255.0, b / 255.0), rel=1e-12)


def test_flip_is_none_without_flip_evaluator_else_zero_for_identical():
    a, b = random_pair(seed=2)
    try:
        import flip_evaluator  # noqa: F401
    except ImportError:
        assert quality.flip(a, b) is None
    else:
        assert quality.flip(a, a) == pytest.approx(0.0, abs=1e-7)
        assert quality.flip(a, b) > 0.0


def test_compare_and_over_black():
    image = np.zeros((12, 10, 4), dtype=np.float32)
    image[2:6, 3:7] = (0.2, 0.4, 0.8, 0.5)
    frame = tspvol.Frame(image, {}, 0, background=(1.0, 1.0, 1.0))
    rgb = quality.over_black(frame)  # not over the frame's own (white) background
    np.testing.assert_allclose(rgb[3, 4], (0.1, 0.2, 0.4), atol=1e-7)
    assert rgb[0, 0].tolist() == [0.0, 0.0, 0.0]
    ref = np.zeros_like(rgb)
    result = quality.compare(ref, rgb)
    assert set(result) == {"psnr", "ssim", "flip", "max_abs"}
    assert result["max_abs"] == pytest.approx(0.4)
    assert result["psnr"] == pytest.approx(10 * math.log10(1 / np.mean(rgb.astype(np.float64) ** 2)))


# --------------------------------------------------------------------------- movies
@pytest.mark.parametrize("suffix, size", [(".mp4", (31, 17)), (".gif", (31, 17)), (".mp4", (32, 18))])
def test_movies_keep_their_exact_size_and_frame_count(tmp_path, suffix, size):
    w, h = size
    frames = [np.full((h, w, 3), 30 * i, dtype=np.uint8) for i in range(4)]
    path = tmp_path / f"m{suffix}"
    assert write_movie(path, frames, fps=5) == 4
    read = [f for f in iio.imiter(path, **({"plugin": "FFMPEG"} if suffix == ".mp4" else {}))]
    assert len(read) == 4 and {f.shape[:2] for f in read} == {(h, w)}
    assert abs(int(read[3][..., :3].mean()) - 90) <= 3  # the frames in order
    assert not list(tmp_path.glob(".*partial*"))


def test_a_failed_movie_leaves_nothing(tmp_path):
    path = tmp_path / "m.mp4"
    with pytest.raises(ParameterError, match=r"\(10, 12, 3\) uint8"):
        with MovieWriter(path, 5, 12, 10) as writer:
            writer.append(np.zeros((10, 12, 3), dtype=np.uint8))
            writer.append(np.zeros((10, 13, 3), dtype=np.uint8))
    assert not path.exists() and not list(tmp_path.glob(".*partial*"))
    with pytest.raises(ParameterError, match="give a .mp4 or .gif"):
        check_movie_path(tmp_path / "m.avi")
    with pytest.raises(ParameterError, match="does not exist"):
        check_movie_path(tmp_path / "missing" / "m.gif")


def test_two_writers_of_one_movie_keep_apart(tmp_path):
    """Two runs writing the same movie at once: each writes a partial file of its own, and the
    movie in place is whole, the one closed last."""
    path = tmp_path / "m.mp4"  # written while frames come, not at the end as a GIF
    a, b = MovieWriter(path, 5, 16, 16), MovieWriter(path, 5, 16, 16)
    assert a.partial != b.partial and a.partial.parent == path.parent
    for i in range(3):
        a.append(np.full((16, 16, 3), 40 * i, dtype=np.uint8))
        b.append(np.full((16, 16, 3), 200, dtype=np.uint8))
    b.append(np.full((16, 16, 3), 10, dtype=np.uint8))
    a.close()
    assert len(iio.imread(path, index=None)) == 3
    b.close()
    assert len(iio.imread(path, index=None)) == 4
    assert not list(tmp_path.glob(".*partial*"))


# --------------------------------------------------------------------------- the machine
def test_machine_description():
    d = machine.describe()
    assert {"cpu", "cores", "usable_cores", "load", "platform", "python", "numpy"} <= set(d)
    assert d["cores"] == os.cpu_count()
    if hasattr(os, "sched_getaffinity"):
        assert d["usable_cores"] == len(os.sched_getaffinity(0))
    assert 1 <= d["usable_cores"] <= d["cores"]
    assert d["load"] is None or d["load"] >= 0.0
    assert d["cpu"] and d["numpy"] == np.__version__
