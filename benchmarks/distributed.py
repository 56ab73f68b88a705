"""tspvol on a Dask cluster (a LocalCluster on this machine): a 512^3 x 16 float32 series
(8.6 GB) built into a store by this process and by 1 and 2 workers (MB/s); frames at
1024 x 1024 rendered by 1 and 2 workers, as an animation over step ranges and (when the core
has it) sort-last, with the bytes moved per frame (images sent to the client against the brick
bytes the client would otherwise read); then a model, from the measured per-brick and
per-pixel costs, of frame time and network bytes of a 2048^3 x 400 series on 8, 64 and 512
workers.

    python -P benchmarks/distributed.py            # full size (about 15 minutes on 2 cores)
    python -P benchmarks/distributed.py --quick    # 128^3 x 8 at 256 x 256, a smoke run
    python -P benchmarks/distributed.py --n 256 --side 1024   # a reduced size

``run(quick)`` and ``markdown(results)`` are the harness's entry points. The measurements run
in a child process started with ``python -P`` (this folder not on ``sys.path``), since this
module's name would otherwise hide the ``distributed`` package from the cluster's workers. Set
``TSPVOL_SKIP_DISTRIBUTED=1`` to skip it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()


# ----------------------------------------------------------------------------- the harness's side
def run(quick: bool) -> dict:
    """The measurements (in a child process), or ``{"skipped": reason}``."""
    if os.environ.get("TSPVOL_SKIP_DISTRIBUTED"):
        return {"skipped": "TSPVOL_SKIP_DISTRIBUTED is set"}
    try:
        import importlib.util

        if importlib.util.find_spec("dask") is None:
            return {"skipped": "dask.distributed is not installed (pip install 'tspvol[distributed]')"}
    except ImportError:
        return {"skipped": "dask.distributed is not installed"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.json"
        args = [sys.executable, "-P", str(HERE), "--out", str(out)] + (["--quick"] if quick else [])
        done = subprocess.run(args, capture_output=True, text=True)
        if done.returncode != 0:
            return {"skipped": f"the cluster benchmark failed: {done.stderr.strip().splitlines()[-1:]}"}
        return json.loads(out.read_text())


def markdown(results: dict) -> str:
    """The section of BENCHMARKS.md."""
    if "skipped" in results:
        return f"## On a Dask cluster\n\nSkipped: {results['skipped']}.\n"
    r = results
    n, steps, side = r["size"]["n"], r["size"]["steps"], r["size"]["side"]
    lines = [
        "## On a Dask cluster",
        "",
        f"A {n}^3 x {steps} float32 series ({r['size']['gb']:.1f} GB), brick {r['size']['brick']}, on this machine: "
        f"{r['machine']}. **This machine has {r['cores']} cores**: the workers of a LocalCluster share them, so "
        "two workers here show the cost of the cluster's machinery, not a speed-up.",
        "",
        "| build | seconds | MB/s |",
        "|---|---|---|",
    ]
    for b in r["build"]:
        lines.append(f"| {b['how']} | {b['s']:.1f} | {b['mb_s']:.0f} |")
    lines += ["", f"Frames at {side} x {side}, {r['render_steps']} steps, per frame:", "",
              "| render | workers | tolerance | ms per frame | MB to the client | brick MB read |",
              "|---|---|---|---|---|---|"]
    for f in r["render"]:
        lines.append(f"| {f['how']} | {f['workers']} | {f['tt']:g} | {f['ms']:.0f} | {f['sent_mb']:.1f} | "
                     f"{f['brick_mb']:.1f} |")
    m = r["model"]
    lines += ["", f"Model of a {m['n']}^3 x {m['steps']} series (brick {m['brick']}, {m['leaves']} bricks a step, "
              f"{m['side']} x {m['side']} frames, sort-last at tolerance 0), from the measured "
              f"{m['brick_ms']:.2f} ms per brick per core and {m['pixel_ns']:.1f} ns per composited pixel:", "",
              "| workers | bricks per worker | frame ms | MB per frame to the client | brick MB per frame otherwise |",
              "|---|---|---|---|---|"]
    for row in m["rows"]:
        lines.append(f"| {row['workers']} | {row['bricks_per_worker']} | {row['frame_ms']:.0f} | "
                     f"{row['sent_mb']:.0f} | {row['brick_mb']:.0f} |")
    lines += ["", "Assumptions: " + " ".join(m["assumptions"]), ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the child's side
class Field:
    """A reader of a smooth travelling wave over an n^3 grid, computed step by step wherever it
    is read (each worker computes its own steps: nothing is sent from the client)."""

    def __init__(self, n: int, steps: int):
        self.shape = (steps, n, n, n)
        self.dtype = "float32"
        self.description = f"benchmark wave {n}^3 x {steps}"

    def read_step(self, t: int):
        import numpy as np

        steps, n = self.shape[0], self.shape[1]
        axis = np.linspace(0.0, 1.0, n, dtype=np.float32)
        z, y, x = axis[:, None, None], axis[None, :, None], axis[None, None, :]
        front = 0.2 + 0.6 * t / max(steps - 1, 1)
        r = np.sqrt((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2)
        value = 1.0 + np.tanh((front - r) * 30.0) + 0.2 * np.sin(9.0 * x + 5.0 * y) * np.cos(7.0 * z + 0.3 * t)
        return value.astype(np.float32)


def _cluster(workers: int, cores: int):
    from distributed import Client, LocalCluster

    threads = max(1, cores // workers)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, env={"RAYON_NUM_THREADS": str(threads)}, memory_limit=0)
    return cluster, Client(cluster), threads


def measure(n: int, steps: int, side: int, render_steps: int, workdir: str) -> dict:
    import numpy as np

    import tspvol
    from tspvol import _core
    from tspvol import machine

    cores = machine.usable_cores()
    field = Field(n, steps)
    gb = 4 * n**3 * steps / 1e9
    result = {"size": {"n": n, "steps": steps, "side": side, "gb": gb}, "cores": cores,
              "machine": f"{machine.describe()['cpu']}, {cores} usable cores",
              "render_steps": render_steps, "build": [], "render": []}
    path = os.path.join(workdir, "bench.tsp")

    def timed_build(how, client=None):
        shutil.rmtree(path, ignore_errors=True)
        started = time.perf_counter()
        tree = tspvol.build(field, path, progress=False, client=client)
        s = time.perf_counter() - started
        result["build"].append({"how": how, "s": s, "mb_s": gb * 1e3 / s})
        return tree

    tree = timed_build("this process, no cluster")
    result["size"]["brick"] = tree.brick
    leaves = int(tree.nodes()["leaf"].sum())
    tf = tspvol.TransferFunction("viridis", [(1.0, 0.0), (2.0, 0.004), (2.4, 0.02)], range=(0.0, 2.4))
    settings = tspvol.RenderSettings(side, side, tspvol.Camera.orbit(tree, azimuth=30, elevation=20), tf)
    image_mb = side * side * 16 / 1e6
    frames = range(render_steps)

    # This process alone, for the per-brick cost.
    local = tspvol.Renderer(tree, settings, memory_budget="2GB", prefetch=False)
    started = time.perf_counter()
    stats = [local.render(t, 0.0, 0.0).stats for t in frames]
    local_ms = (time.perf_counter() - started) * 1e3 / len(frames)
    result["render"].append({"how": "this process", "workers": 0, "tt": 0.0, "ms": local_ms, "sent_mb": 0.0,
                             "brick_mb": sum(s["bytes_read"] for s in stats) / len(frames) / 1e6})
    bricks_rendered = sum(s["items_data"] for s in stats) / len(frames)
    brick_ms = np.median([s["render_ms"] for s in stats]) * cores / max(bricks_rendered, 1)
    compressed_brick = sum(s["bytes_read"] for s in stats) / max(sum(s["bricks_loaded"] for s in stats), 1)
    del local
    sort_last = hasattr(_core.CoreRenderer, "render_items")
    composite_ns = []
    for workers in (1, 2):
        cluster, client, threads = _cluster(workers, cores)
        try:
            tree = timed_build(f"{workers} worker{'s' if workers > 1 else ''} ({threads} thread{'s' if threads > 1 else ''} each)",
                               client)
            from tspvol.distributed.render import forget_renderers

            for tt in (0.0, 0.01):
                r = tspvol.Renderer(tree, settings, memory_budget="2GB", client=client)
                client.run(forget_renderers)  # every measurement starts with cold caches
                started = time.perf_counter()
                got = list(r.iter_time(frames, 0.0, tt))
                ms = (time.perf_counter() - started) * 1e3 / len(frames)
                result["render"].append({
                    "how": "step ranges", "workers": workers, "tt": tt, "ms": ms, "sent_mb": image_mb,
                    "brick_mb": sum(f.stats["bytes_read"] for f in got) / len(frames) / 1e6})
                if sort_last:
                    r.clear_cache()
                    started = time.perf_counter()
                    got = [r.render(t, 0.0, tt) for t in frames]
                    ms = (time.perf_counter() - started) * 1e3 / len(frames)
                    result["render"].append({
                        "how": "sort-last", "workers": workers, "tt": tt, "ms": ms,
                        "sent_mb": sum(f.stats["bytes_sent"] for f in got) / len(frames) / 1e6,
                        "brick_mb": sum(f.stats["bytes_read"] for f in got) / len(frames) / 1e6})
                    # Per pixel the client composites: the pixels of the runs' images it got.
                    composite_ns.extend(f.stats["composite_ms"] * 1e6 / max(f.stats["bytes_sent"] / 16, 1)
                                        for f in got)
                del r
        finally:
            client.close()
            cluster.close()
    pixel_ns = float(np.median(composite_ns)) if composite_ns else 2.0
    result["model"] = model(brick_ms=float(brick_ms), pixel_ns=pixel_ns, compressed_brick=compressed_brick,
                            measured_brick=tree.brick, composite_measured=bool(composite_ns))
    shutil.rmtree(path, ignore_errors=True)
    return result


def model(brick_ms: float, pixel_ns: float, compressed_brick: float, measured_brick: int,
          composite_measured: bool) -> dict:
    """Frame time and network bytes of sort-last frames of a 2048^3 x 400 series."""
    n, steps, brick, side = 2048, 400, 32, 2048
    leaves = (n // brick) ** 3
    # A brick's cost scales with its voxels (samples per ray through it grow with its side,
    # rays over it with its side squared): measured bricks of side b cost (32 / b)^3 more.
    per_brick = brick_ms * (brick / measured_brick) ** 3
    per_brick_bytes = compressed_brick * (brick / measured_brick) ** 3
    rows = []
    for workers in (8, 64, 512):
        subtrees = 4 * workers
        bricks_per_worker = math.ceil(leaves / workers)
        render_ms = bricks_per_worker * per_brick / 8  # 8 cores a worker
        # Subtrees at the cut are cubes of leaves/subtrees bricks; each covers about
        # (1/subtrees)^(2/3) of the frame (a cube's projection), so the partial images of all
        # subtrees add up to subtrees^(1/3) frames of 16-byte pixels.
        sent_px = side * side * subtrees ** (1 / 3)
        sent_mb = sent_px * 16 / 1e6
        network_ms = sent_mb * 8 / 10e3 * 1e3  # MB -> Mbit over the client's 10 Gb/s link
        composite_ms = sent_px * pixel_ns / 1e6 / 8  # 8 client cores
        rows.append({"workers": workers, "bricks_per_worker": bricks_per_worker,
                     "frame_ms": render_ms + network_ms + composite_ms, "render_ms": render_ms,
                     "network_ms": network_ms, "composite_ms": composite_ms, "sent_mb": sent_mb,
                     "brick_mb": leaves * per_brick_bytes / 1e6})
    assumptions = [
        f"tolerance 0 and no reuse (every brick of a step rendered, {leaves} of them);",
        f"a brick of 32^3 costs ({32}/{measured_brick})^3 times a measured brick of {measured_brick}^3;",
        "workers of 8 cores with the measured speed per core, bricks dealt out evenly;",
        "4 subtrees per worker, each a cube whose partial image covers (1/subtrees)^(2/3) of the frame, "
        "16 bytes a pixel (float32 RGBA);",
        "the client's 10 Gb/s link is the network's bottleneck (it receives every partial image);",
        f"compositing at {pixel_ns:.1f} ns a pixel ({'measured' if composite_measured else 'assumed'}) "
        "on 8 client cores;",
        "the brick bytes are what a client rendering alone would read per frame from the store "
        "(zstd-compressed, at the measured ratio).",
    ]
    return {"n": n, "steps": steps, "brick": brick, "side": side, "leaves": leaves, "brick_ms": per_brick,
            "pixel_ns": pixel_ns, "rows": rows, "assumptions": assumptions}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="128^3 x 8 at 256 x 256")
    parser.add_argument("--n", type=int, default=None, help="grid side (default 512)")
    parser.add_argument("--steps", type=int, default=None, help="steps (default 16)")
    parser.add_argument("--side", type=int, default=None, help="image side in pixels (default 1024)")
    parser.add_argument("--frames", type=int, default=None, help="steps rendered (default: all)")
    parser.add_argument("--out", default=None, help="JSON file to write (default: print)")
    args = parser.parse_args()
    n = args.n or (128 if args.quick else 512)
    steps = args.steps or (8 if args.quick else 16)
    side = args.side or (256 if args.quick else 1024)
    with tempfile.TemporaryDirectory(dir=os.environ.get("TSPVOL_BENCH_DIR")) as workdir:
        result = measure(n, steps, side, min(args.frames or steps, steps), workdir)
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text)
        print(markdown(result))


if __name__ == "__main__":
    main()
