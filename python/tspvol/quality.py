"""Image quality: how far one image is from another, measured the same way by the demo, the
benchmarks and the viewer.

Convention for every function here: an image is ``(height, width)`` or ``(height, width, C)``;
8-bit images (``uint8``) are read as ``value / 255`` and float images as they are, so both are
on a scale where 1 is full intensity and the data range is 1. The two images must have the same
shape (their dtypes may differ). Errors are computed in float64.

- :func:`psnr`: peak signal-to-noise ratio in dB, ``10 log10(1 / MSE)``; ``inf`` for identical
  images (scikit-image's ``peak_signal_noise_ratio`` with ``data_range=1``).
- :func:`ssim`: structural similarity (scikit-image, data range 1, colour channels last).
- :func:`flip`: mean LDR-FLIP (NVIDIA's perceptual difference, 0 for identical images), or None
  when the optional ``flip-evaluator`` package is not installed.
- :func:`compare`: all of them at once, with the largest absolute difference.
- :func:`over_black`: a :class:`tspvol.Frame` as the float RGB image these compare (the frame
  over black, in [0, 1]).

>>> import numpy as np
>>> from tspvol import quality
>>> a = np.zeros((4, 4, 3), dtype=np.uint8)
>>> quality.psnr(a, a)
inf
>>> b = a.copy(); b[0, 0, 0] = 255
>>> round(quality.psnr(a, b), 2)   # one channel of 48 fully off: MSE = 1/48
16.81
>>> quality.psnr(a, b) == quality.psnr(a / 255.0, b / 255.0)
True
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputTypeError, ParameterError

__all__ = ["unit_float", "over_black", "mse", "max_abs", "psnr_of_mse", "psnr", "ssim", "flip", "compare"]


def unit_float(image) -> np.ndarray:
    """``image`` as float64 on the scale where 1 is full intensity: uint8 divided by 255,
    floats unchanged."""
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    if not np.issubdtype(a.dtype, np.floating):
        raise InputTypeError(f"an image must be uint8 or float, got dtype {a.dtype}")
    return a.astype(np.float64, copy=False)


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = unit_float(a), unit_float(b)
    if a.shape != b.shape:
        raise ParameterError(f"images of different shapes cannot be compared: {a.shape} and {b.shape}")
    if a.ndim not in (2, 3):
        raise ParameterError(f"an image must be (height, width) or (height, width, channels), got shape {a.shape}")
    return a, b


def over_black(frame) -> np.ndarray:
    """A :class:`tspvol.Frame` over black as float32 RGB clipped to [0, 1]: the image the
    metrics compare, whatever background the frame is shown over."""
    return np.clip(frame.rgb((0.0, 0.0, 0.0)), 0.0, 1.0)


def mse(a, b) -> float:
    """Mean squared difference over every pixel and channel."""
    a, b = _pair(a, b)
    return float(np.mean((a - b) ** 2))


def max_abs(a, b) -> float:
    """The largest difference of any pixel's channel."""
    a, b = _pair(a, b)
    return float(np.abs(a - b).max())


def psnr_of_mse(mean_squared_error: float) -> float:
    """PSNR in dB for a mean squared error on the unit scale: ``inf`` when it is 0 (so that a
    PSNR over many frames can be taken from their mean MSE)."""
    return math.inf if mean_squared_error == 0 else 10.0 * math.log10(1.0 / mean_squared_error)


def psnr(a, b) -> float:
    """Peak signal-to-noise ratio of ``b`` against ``a`` in dB (symmetric), data range 1 on the
    unit scale (uint8 / 255); ``inf`` when the images are identical."""
    return psnr_of_mse(mse(a, b))


def ssim(a, b) -> float:
    """Structural similarity (scikit-image, data range 1, 7 x 7 windows, channels last); both
    sides must be at least 7 pixels."""
    from skimage.metrics import structural_similarity

    a, b = _pair(a, b)
    if min(a.shape[:2]) < 7:
        raise ParameterError(f"SSIM needs images of at least 7 x 7 pixels, got {a.shape[1]} x {a.shape[0]}")
    return float(structural_similarity(a, b, data_range=1.0, channel_axis=-1 if a.ndim == 3 else None))


def flip(a, b) -> float | None:
    """Mean LDR-FLIP of ``b`` against the reference ``a`` (both sRGB RGB on the unit scale,
    clipped to [0, 1]; NVIDIA's default 67 pixels per degree), or None when the optional
    ``flip-evaluator`` package is not installed."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    a, b = _pair(a, b)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ParameterError(f"FLIP compares RGB images, got shape {a.shape}")
    ref = np.ascontiguousarray(np.clip(a, 0.0, 1.0), dtype=np.float32)
    test = np.ascontiguousarray(np.clip(b, 0.0, 1.0), dtype=np.float32)
    return float(flip_evaluator.evaluate(ref, test, "LDR")[1])


def compare(reference, image) -> dict:
    """``psnr``, ``ssim``, ``flip`` (None without flip-evaluator) and ``max_abs`` (the largest
    absolute difference on the unit scale) of ``image`` against ``reference``."""
    a, b = _pair(reference, image)
    return {"psnr": psnr(a, b), "ssim": ssim(a, b), "flip": flip(a, b), "max_abs": max_abs(a, b)}
