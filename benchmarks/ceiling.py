"""The machine's limits, measured in the same run as the renderers: memory bandwidth (numpy,
and STREAM-like C kernels on one core and on all), and a plain compiled ray march doing the
work of one reference frame, so that tspvol's samples per second per core can be read
against what this CPU gives a simple loop.

The C kernels are compiled twice: ``baseline`` (``-O3``, no ``-march``: SSE2 on x86-64, as a
portable wheel is built) and ``native`` (``-O3 -march=native``: every vector extension of
this CPU, AVX2 and FMA included, which tspvol's eight-lane march picks at run time), so that
"tspvol against plain C" can be read against a compiler given the same instructions."""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from common import Look, cpu_count, median

SOURCE = Path(__file__).resolve().parent / "kernels.c"
#: The builds of kernels.c, by name: the flags beside -O3 -fopenmp.
BUILDS = {"baseline": [], "native": ["-march=native"]}
_LIBS: dict = {}


def compiler() -> str | None:
    return next((c for c in (os.environ.get("CC"), "cc", "gcc", "clang") if c and shutil.which(c)), None)


def kernels(build: str = "baseline"):
    """The kernels compiled as ``build`` (a key of BUILDS) through ctypes, or None when there is
    no C compiler with OpenMP (or it refuses the flags). ``lib.command`` is how it was built."""
    if build in _LIBS:
        return _LIBS[build] or None
    cc = compiler()
    _LIBS[build] = False
    if cc is None:
        return None
    with tempfile.TemporaryDirectory(prefix="tspvol-kernels-") as tmp:
        out = Path(tmp) / "kernels.so"
        flags = ["-O3", *BUILDS[build], "-fopenmp"]
        cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(out), str(SOURCE), "-lm"]
        if subprocess.run(cmd, capture_output=True).returncode != 0:
            return None
        lib = ctypes.CDLL(str(out))  # mapped: the file may go
    i64, c_int, dbl, ptr = ctypes.c_int64, ctypes.c_int, ctypes.c_double, ctypes.c_void_p
    lib.stream_read.argtypes, lib.stream_read.restype = [ptr, i64, c_int], dbl
    lib.stream_copy.argtypes = [ptr, ptr, i64, c_int]
    lib.stream_triad.argtypes = [ptr, ptr, ptr, dbl, i64, c_int]
    lib.march.argtypes = [ptr, c_int, c_int, c_int, ptr, c_int, dbl, dbl, ptr, dbl, dbl, dbl, c_int, c_int, dbl, ptr, c_int]
    lib.march.restype = i64
    lib.command = " ".join([cc, *flags])
    _LIBS[build] = lib
    return lib


def _best_seconds(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def bandwidth(mb: int = 512, repeats: int = 5) -> dict:
    """GB/s (1e9 bytes) of reading, copying and triad over arrays of ``mb`` MB each; copy counts
    read plus write, triad two reads and a write, as STREAM does (write-allocate traffic is not
    counted, so these are lower bounds of the traffic the memory system moved)."""
    n = mb * 1_000_000 // 8
    a = np.ones(n)
    b = np.full(n, 2.0)
    c = np.empty(n)
    nbytes = a.nbytes
    out = {"array_mb": mb, "numpy_copy_gbs": 2 * nbytes / _best_seconds(lambda: np.copyto(c, a), repeats) / 1e9,
           "numpy_read_gbs": nbytes / _best_seconds(lambda: a.sum(), repeats) / 1e9}
    lib = kernels()
    if lib is None:
        out["c_kernels"] = "not run: no C compiler with OpenMP"
        return out
    out["c_compile"] = lib.command
    pa, pb, pc = (x.ctypes.data for x in (a, b, c))
    for threads in sorted({1, cpu_count()}):
        out[f"read_gbs_{threads}t"] = nbytes / _best_seconds(lambda: lib.stream_read(pa, n, threads), repeats) / 1e9
        out[f"copy_gbs_{threads}t"] = 2 * nbytes / _best_seconds(lambda: lib.stream_copy(pc, pa, n, threads), repeats) / 1e9
        out[f"triad_gbs_{threads}t"] = 3 * nbytes / _best_seconds(lambda: lib.stream_triad(pc, pa, pb, 3.0, n, threads), repeats) / 1e9
    return out


def classification_table(look: Look, step: float, entries: int = 4096) -> np.ndarray:
    """(entries, 4) float32: colour premultiplied by the step-corrected opacity, alpha, over the
    colour range, as tspvol classifies a sample (opacity linear between its points and clamped,
    1 - (1 - alpha)^step, colour map interpolated linearly)."""
    lo, hi = look.range
    values = np.linspace(lo, hi, entries)
    pts = np.array(look.opacity, dtype=np.float64)
    alpha = np.interp(values, pts[:, 0], pts[:, 1])
    alpha = 1.0 - (1.0 - alpha) ** step
    where = (values - lo) / (hi - lo) * (len(look.table) - 1)
    rgb = np.stack([np.interp(where, np.arange(len(look.table)), look.table[:, k]) for k in range(3)], axis=1)
    return np.ascontiguousarray(np.concatenate([rgb * alpha[:, None], alpha[:, None]], axis=1), dtype=np.float32)


def march(volume: np.ndarray, look: Look, camera, size: int, step: float, threads: int, repeats: int,
          termination: float = 0.999999, build: str = "baseline") -> dict | None:
    """Median ms, samples and image of the plain C ray march (compiled as ``build``) of one
    step ``volume`` (nz, ny, nx)."""
    lib = kernels(build)
    if lib is None:
        return None
    vol = np.ascontiguousarray(volume, dtype=np.float32)
    nz, ny, nx = vol.shape
    table = classification_table(look, step)
    pos = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, camera.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    cam = np.ascontiguousarray(np.concatenate([pos, right, up, forward]))
    image = np.zeros((size, size, 4), dtype=np.float32)
    half = camera.height / 2.0
    times, samples = [], 0
    for _ in range(repeats):
        start = time.perf_counter()
        samples = lib.march(vol.ctypes.data, nx, ny, nz, table.ctypes.data, len(table), look.range[0], look.range[1],
                            cam.ctypes.data, half, half, step, size, size, termination, image.ctypes.data, threads)
        times.append((time.perf_counter() - start) * 1e3)
    return {"ms": median(times), "samples": int(samples), "threads": threads, "image": image, "build": build,
            "compile": lib.command}
