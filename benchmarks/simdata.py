"""Real simulation output for the benchmarks: PyClaw's 3-D Euler shock-bubble interaction (a
planar Mach ~2 shock hitting a low-density sphere; clawpack's own example
``clawpack.pyclaw.examples.euler_3d.shock_bubble``), solved with Clawpack's finite-volume
wave-propagation method, density saved at every output time.

    python benchmarks/simdata.py [--cells 160 40 40] [--frames 30]   # writes benchmarks/data/

The cache is ``benchmarks/data/shock_bubble.npy``, a ``(T, nz, ny, nx)`` float32 array (x along
the shock's path), with ``shock_bubble.json`` describing how it was made. ``run.py`` runs the
paper's tables on it when it exists.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
CACHE = DATA / "shock_bubble.npy"
META = DATA / "shock_bubble.json"


def load() -> tuple[np.ndarray, dict] | None:
    """The cached series and its description, or None when ``make bench-data`` has not run."""
    if not (CACHE.exists() and META.exists()):
        return None
    return np.load(CACHE, mmap_mode="r"), json.loads(META.read_text())


@contextlib.contextmanager
def _inside(directory: str):
    here = os.getcwd()
    os.chdir(directory)
    try:
        yield
    finally:
        os.chdir(here)


def simulate(cells: tuple[int, int, int], frames: int, tfinal: float) -> tuple[np.ndarray, dict]:
    with tempfile.TemporaryDirectory(prefix="tspvol-claw-") as tmp, _inside(tmp):
        import clawpack  # importing PyClaw opens ./pyclaw.log, hence inside the scratch directory
        from clawpack.pyclaw.examples.euler_3d import shock_bubble

        start = time.perf_counter()
        # Dimensional splitting: about 3.5 times faster than the unsplit scheme here, the same physics.
        claw = shock_bubble.setup(num_cells=cells, tfinal=tfinal, num_output_times=frames, disable_output=True,
                                  dimensional_split=True)
        claw.verbosity = 0
        claw.run()
        seconds = time.perf_counter() - start
    # PyClaw's q[0] is density indexed [x, y, z]; tspvol wants (z, y, x), x fastest.
    series = np.stack([np.ascontiguousarray(f.q[0].transpose(2, 1, 0)) for f in claw.frames]).astype(np.float32)
    meta = {
        "solver": f"clawpack {clawpack.__version__} (PyClaw ClawSolver3D, riemann.euler_3D, dimensional splitting)",
        "problem": "shock_bubble: 3-D Euler, gamma 1.4, shock (p ratio 5) at x = 0.2 hitting a sphere of density 0.1, "
                   "radius 0.2, on [0, 2] x [0, 0.5] x [0, 0.5] (walls at y = 0 and z = 0: a quarter of the bubble)",
        "field": "density",
        "cells_xyz": list(cells), "tfinal": tfinal, "steps": int(series.shape[0]),
        "shape": list(series.shape), "min": float(series.min()), "max": float(series.max()),
        "solve_s": round(seconds, 1), "python": platform.python_version(),
    }
    return series, meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, nargs=3, default=(160, 40, 40), metavar=("NX", "NY", "NZ"))
    ap.add_argument("--frames", type=int, default=30, help="output times after the initial state")
    ap.add_argument("--tfinal", type=float, default=0.6)
    ap.add_argument("--force", action="store_true", help="solve again even if the cache exists")
    args = ap.parse_args()
    if load() is not None and not args.force:
        print(f"{CACHE} exists (--force to solve again)", file=sys.stderr)
        return
    series, meta = simulate(tuple(args.cells), args.frames, args.tfinal)
    DATA.mkdir(parents=True, exist_ok=True)
    tmp = CACHE.with_suffix(".tmp.npy")
    np.save(tmp, series)
    os.replace(tmp, CACHE)
    META.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {CACHE} {series.shape} in {meta['solve_s']} s", file=sys.stderr)


if __name__ == "__main__":
    main()
