"""Movies of 8-bit RGB frames, MP4 (H.264 through imageio-ffmpeg's bundled ffmpeg) or GIF,
written at exactly the frames' size and moved into place only when complete.

MP4 is written with ``macro_block_size=1`` (no padding to multiples of 16), in yuv420p when
both sides are even and yuv444p otherwise (4:2:0 needs even sides; pad the frames to even
sides where players without 4:4:4 support matter). A GIF stores two identical consecutive
frames once, with their durations summed (Pillow's encoder does this).

>>> import numpy as np
>>> from tspvol.movie import write_movie
>>> frames = [np.full((20, 30, 3), 40 * i, dtype=np.uint8) for i in range(3)]
>>> write_movie("/tmp/tspvol-doctest-movie.gif", frames, fps=5)
3
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Iterable

import numpy as np

from .errors import ParameterError

__all__ = ["MovieWriter", "write_movie", "check_movie_path", "MOVIE_FORMATS", "MP4_QUALITY"]

MOVIE_FORMATS = (".mp4", ".gif")
#: Quality of the H.264 encoding on imageio-ffmpeg's scale of 0 to 10.
MP4_QUALITY = 8


def check_movie_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path if a movie can be written there (a .mp4 or .gif name in an existing
    directory), else a ParameterError naming it."""
    path = Path(path)
    if path.suffix.lower() not in MOVIE_FORMATS:
        raise ParameterError(f"the movie is written as MP4 or GIF; give a .mp4 or .gif file name, got {str(path)!r}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"directory {str(parent)!r} does not exist")
    return path


class MovieWriter:
    """Frames of ``width`` x ``height`` appended one by one to ``path`` (MP4 streamed through
    ffmpeg, GIF encoded at :meth:`close`), written under a hidden temporary name beside it and
    moved into place by :meth:`close`; :meth:`abort` removes the partial file. Also a context
    manager (aborts on an exception)."""

    def __init__(self, path: str | os.PathLike, fps: float, width: int, height: int):
        self.path = check_movie_path(path)
        # A name of its own: two runs writing the same movie each write their own partial file.
        self.partial = self.path.with_name(f".{self.path.stem}.partial-{os.getpid()}-{secrets.token_hex(4)}{self.path.suffix}")
        self.fps = float(fps)
        self.size = (int(width), int(height))
        self.kind = self.path.suffix.lower()
        self.frames = 0
        self._gif: list[np.ndarray] = []
        self._writer = None
        if self.kind == ".mp4":
            import imageio.v2 as iio2

            even = width % 2 == 0 and height % 2 == 0
            self._writer = iio2.get_writer(
                self.partial, format="FFMPEG", mode="I", fps=self.fps, codec="libx264", quality=MP4_QUALITY,
                pixelformat="yuv420p" if even else "yuv444p", macro_block_size=1, ffmpeg_log_level="error",
            )

    def append(self, rgb: np.ndarray) -> None:
        """One (height, width, 3) uint8 frame."""
        rgb = np.asarray(rgb)
        width, height = self.size
        if rgb.shape != (height, width, 3) or rgb.dtype != np.uint8:
            raise ParameterError(f"movie frames must be ({height}, {width}, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if self._writer is not None:
            self._writer.append_data(rgb)
        else:
            self._gif.append(rgb)
        self.frames += 1

    def close(self) -> Path:
        """Finishes the file and moves it into place; returns its path."""
        if self._writer is not None:
            self._writer.close()
        else:
            import imageio.v3 as iio

            if not self._gif:
                raise ParameterError("a movie needs at least one frame")
            iio.imwrite(self.partial, np.stack(self._gif), extension=".gif",
                        duration=max(1, round(1000.0 / self.fps)), loop=0)
        os.replace(self.partial, self.path)
        return self.path

    def abort(self) -> None:
        try:
            if self._writer is not None:
                self._writer.close()
        except Exception:  # already failing: keep the first error
            pass
        if self.partial.exists():
            self.partial.unlink()

    def __enter__(self) -> "MovieWriter":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def write_movie(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Writes every (height, width, 3) uint8 frame of ``frames`` (all of one size) to ``path``;
    returns the number of frames."""
    frames = iter(frames)
    try:
        first = np.asarray(next(frames))
    except StopIteration:
        raise ParameterError("a movie needs at least one frame") from None
    with MovieWriter(path, fps, first.shape[1], first.shape[0]) as writer:
        writer.append(first)
        for rgb in frames:
            writer.append(rgb)
    return writer.frames
