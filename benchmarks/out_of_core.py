"""Out-of-core rendering from a store on disk.

    python benchmarks/out_of_core.py            # the full run (about 5-10 minutes on 2 cores)
    python benchmarks/out_of_core.py --quick    # small sizes, a smoke run

Three measurements, printed as JSON and written to ``benchmarks/results/out_of_core.json``:

(a) The paper's Table 9 (Shen, Chiang and Ma 1999, section 3.4): the 1024 x 128 x 128 shock with
    4 steps, 32^3 bricks, metric ``cov``, written to a store and rendered (300 x 300) at steps
    0..3 in order at temporal tolerance 0.01 from that store, reading bricks on demand: bricks
    loaded per step, as a count and a percentage of all leaves, and render time.
(b) Build throughput of (a): MB/s of raw float32 input, building the store and building in
    memory.
(c) A series larger than the renderer's memory budget (256^3 x 64 float32, 4 GiB, or 256^3 x 32
    when the disk is short), produced step by step by a reader that synthesises each step (the
    series is never in memory), written to a store in the temporary folder, then rendered over
    every step with ``memory_budget="512MB"`` in child processes whose peak resident memory is
    measured (``/usr/bin/time -v`` when present, and ``getrusage``): peak RSS against the
    budget + 300 MB, and the time each frame waited on brick reads (``stall_ms``), with and
    without read-ahead (``prefetch``), frames back to back and at a display interval. The
    store's pages are dropped from the page cache (``posix_fadvise(DONTNEED)``) before each
    child, so its reads come from the disk.
"""

from __future__ import annotations

import argparse
import glob
import inspect
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import load_average, machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "out_of_core.json"
IMAGE = 300
BUDGET = "512MB"
RSS_ALLOWANCE = 300 * 10**6  # what a Python process with numpy and tspvol may add to the budget


def _tspvol():
    import tspvol

    return tspvol


def has_prefetch() -> bool:
    return "prefetch" in inspect.signature(_tspvol().Renderer.__init__).parameters


def renderer(tree, prefetch: bool | None, **kw):
    """A renderer of IMAGE x IMAGE frames with the default camera and transfer function."""
    tspvol = _tspvol()
    if has_prefetch():
        kw["prefetch"] = bool(prefetch)
    return tspvol.Renderer(tree, tspvol.RenderSettings(IMAGE, IMAGE), **kw)


def du(path: str) -> int:
    return sum(os.path.getsize(f) for f in glob.glob(os.path.join(path, "**"), recursive=True) if os.path.isfile(f))


def drop_from_page_cache(path: str) -> float:
    """Writes the store's files back and drops their pages from the page cache (this store's
    files only); returns the seconds it took."""
    start = time.perf_counter()
    for f in glob.glob(os.path.join(path, "**"), recursive=True):
        if os.path.isfile(f):
            fd = os.open(f, os.O_RDONLY)
            try:
                os.fdatasync(fd)
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            finally:
                os.close(fd)
    return time.perf_counter() - start


# ============================================================================ (a) and (b)
def table9(workdir: str, quick: bool) -> dict:
    tspvol = _tspvol()
    size = dict(nx=256, ny=32, nz=32, steps=4) if quick else dict(nx=1024, ny=128, nz=128, steps=4)
    data = tspvol.datasets.shock_wave(**size)
    raw_mb = data.nbytes / 1e6
    path = os.path.join(workdir, "shock.tsp")

    start = time.perf_counter()
    memory_tree = tspvol.build(data, brick=32, metric="cov", progress=False)
    memory_s = time.perf_counter() - start
    start = time.perf_counter()
    tspvol.build(data, path, brick=32, metric="cov", progress=False)
    store_s = time.perf_counter() - start
    del memory_tree

    tree = tspvol.open(path)
    leaves = int(tree.nodes()["leaf"].sum())
    tt = 0.01
    r = renderer(tree, prefetch=False)
    rows = []
    for t in range(tree.steps):
        wall = time.perf_counter()
        frame = r.render(t, 0.0, tt)
        wall = (time.perf_counter() - wall) * 1e3
        s = frame.stats
        sel = tree.select(t, 0.0, tt)
        rows.append({
            "step": t,
            "bricks_loaded": s["bricks_loaded"],
            "percent_of_leaves": 100.0 * s["bricks_loaded"] / leaves,
            "bytes_read": s["bytes_read"],
            "items_data": s["items_data"], "items_mean": s["items_mean"], "items_skipped": s["items_skipped"],
            "data_items_over_wider_spans": int(np.sum((sel["kind"] == 1) & (sel["a"] < sel["b"]))),
            "images_reused": s["images_reused"],
            "render_ms": s["ms"], "wall_ms": wall, "stall_ms": s["stall_ms"],
        })
    return {
        "shape": list(tree.shape), "brick": 32, "metric": "cov", "spatial_tol": 0.0, "temporal_tol": tt,
        "image": [IMAGE, IMAGE], "leaves": leaves, "store_mb": du(path) / 1e6,
        "steps": rows,
        "build": {
            "raw_input_mb": raw_mb,
            "store_s": store_s, "store_mb_per_s": raw_mb / store_s,
            "memory_s": memory_s, "memory_mb_per_s": raw_mb / memory_s,
        },
    }


# ============================================================================ (c)
class Synthetic:
    """A (T, n, n, n) float32 series made one step at a time: a static, smoothly varying
    background and a blob that travels along x (so a temporal tolerance selects long spans
    away from it). Only the static background (one step's size) is kept."""

    def __init__(self, steps: int, n: int):
        self.shape = (steps, n, n, n)
        self.dtype = np.dtype(np.float32)
        self.description = f"synthetic travelling blob {n}^3 x {steps}"
        c = np.arange(n, dtype=np.float32)
        self._x = c
        base = 1.0 + 0.3 * np.sin(0.05 * c)[None, None, :] * np.cos(0.04 * c)[None, :, None]
        self._base = (base + (0.1 / n) * c[:, None, None]).astype(np.float32)
        r2 = (c[None, :] - n / 2) ** 2 + (c[:, None] - n / 2) ** 2
        self._yz = np.exp(-r2 / (2 * (n / 6) ** 2)).astype(np.float32)

    def read_step(self, t: int) -> np.ndarray:
        steps, n = self.shape[0], self.shape[3]
        centre = 0.12 * n + (0.76 * n) * t / max(steps - 1, 1)
        px = np.exp(-(((self._x - centre) / (0.05 * n)) ** 2)).astype(np.float32)
        return self._base + 1.5 * self._yz[:, :, None] * px[None, None, :]


def child_build(path: str, steps: int, n: int) -> dict:
    tspvol = _tspvol()
    start = time.perf_counter()
    tspvol.build(Synthetic(steps, n), path, brick=32, metric="range", progress=False)
    return {"build_s": time.perf_counter() - start,
            "peak_rss_self_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3}


def child_render(path: str, prefetch: bool, interval: float, tt: float) -> dict:
    tspvol = _tspvol()
    tree = tspvol.open(path)
    r = renderer(tree, prefetch=prefetch, memory_budget=BUDGET)
    frames = []
    over_budget = 0
    for t in range(tree.steps):
        frame = r.render(t, 0.0, tt)
        s = frame.stats
        usage = r.cache_usage
        over_budget += usage["bytes"] > usage["budget"]
        frames.append({k: s[k] for k in ("ms", "stall_ms", "bricks_loaded", "bytes_read", "cache_hits",
                                          "items_data", "items_mean", "items_skipped", "images_reused")}
                      | {"cache_bytes": usage["bytes"]})
        if interval:
            time.sleep(interval)
    out = {"frames": frames, "budget_bytes": r.cache_usage["budget"], "frames_over_budget": over_budget,
           "bricks_prefetched": getattr(r, "bricks_prefetched", 0) if prefetch else 0,
           "peak_rss_self_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3}
    del r
    return out


def run_child(args: list[str]) -> tuple[dict, float | None, float]:
    """Runs this script as a child; returns its JSON, its peak RSS in MB from /usr/bin/time -v
    (None without it) and the wall time."""
    cmd = [sys.executable, os.path.abspath(__file__)] + args
    timed = os.path.exists("/usr/bin/time")
    if timed:
        cmd = ["/usr/bin/time", "-v"] + cmd
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{proc.stderr[-4000:]}")
    rss = None
    if timed:
        for line in proc.stderr.splitlines():
            if "Maximum resident set size" in line:
                rss = int(line.rsplit(":", 1)[1]) / 1e3  # kB -> MB
    return json.loads(proc.stdout.strip().splitlines()[-1]), rss, wall


def summary(values: list[float]) -> dict:
    return {"mean": statistics.fmean(values), "median": statistics.median(values), "max": max(values),
            "total": sum(values)}


def larger_than_budget(workdir: str, quick: bool) -> dict:
    n, steps = (96, 12) if quick else (256, 64)
    raw = n**3 * 4 * steps
    free = shutil.disk_usage(workdir).free
    # The store holds padded bricks ((35/32)^3 = 1.31 x raw) before compression; keep a margin.
    note = None
    if not quick and free < 2.0 * raw:
        steps //= 2
        raw //= 2
        note = f"scaled down to {n}^3 x {steps}: {free / 1e9:.1f} GB free in {workdir}"
        if free < 2.0 * raw:
            return {"skipped": f"only {free / 1e9:.1f} GB free in {workdir}; need {2.0 * raw / 1e9:.1f} GB"}
    path = os.path.join(workdir, "series.tsp")
    result: dict = {"shape": [steps, n, n, n], "raw_gb": raw / 2**30, "raw_bytes": raw, "free_disk_gb": free / 1e9,
                    "brick": 32, "metric": "range", "memory_budget": BUDGET, "note": note}

    built, rss, wall = run_child(["--child", "build", path, str(steps), str(n)])
    result["build"] = built | {"peak_rss_mb": rss, "raw_mb_per_s": raw / 1e6 / built["build_s"],
                               "store_gb": du(path) / 1e9, "step_mb": n**3 * 4 / 1e6}
    after_build = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1e3

    tt = 0.01
    prefetch_modes = [False, True] if has_prefetch() else [False]
    runs = []
    budget = 512 * 10**6
    for interval in (0.0, 0.1):
        for prefetch in prefetch_modes:
            evict_s = drop_from_page_cache(path)
            out, rss, wall = run_child(["--child", "render", path, str(int(prefetch)), str(interval), str(tt)])
            frames = out.pop("frames")
            stall = [f["stall_ms"] for f in frames]
            runs.append({
                "prefetch": prefetch, "display_interval_s": interval, "temporal_tol": tt,
                "page_cache_evict_s": evict_s, "wall_s": wall,
                "peak_rss_mb": rss, "peak_rss_self_mb": out["peak_rss_self_mb"],
                "rss_limit_mb": (budget + RSS_ALLOWANCE) / 1e6,
                "within_limit": (rss if rss is not None else out["peak_rss_self_mb"]) * 1e6 <= budget + RSS_ALLOWANCE,
                "frames_over_budget": out["frames_over_budget"], "bricks_prefetched": out["bricks_prefetched"],
                # stall_ms: time waiting on brick reads, summed over the threads that waited
                "stall_ms": summary(stall), "stall_ms_per_frame": stall,
                "frame_ms": summary([f["ms"] for f in frames]),
                "bricks_loaded_total": sum(f["bricks_loaded"] for f in frames),
                "bytes_read_total": sum(f["bytes_read"] for f in frames),
                "max_cache_bytes": max(f["cache_bytes"] for f in frames),
                "frames": frames,
            })
    result["renders"] = runs
    result["rusage_children_max_rss_mb"] = {
        "after_build": after_build,
        "after_renders": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1e3,
        "note": "the largest of any child so far, which counts a child's memory between fork and exec as "
                "well (the parent's own resident pages): an upper bound; peak_rss_mb (/usr/bin/time -v) "
                "and peak_rss_self_mb are the child's own peaks",
    }
    return result


def headline(result: dict) -> dict:
    """The figures worth reading first."""
    t9 = result["table9"]
    out = {
        "table9_bricks_loaded": [s["bricks_loaded"] for s in t9["steps"]],
        "table9_percent_of_leaves": [round(s["percent_of_leaves"], 1) for s in t9["steps"]],
        "table9_render_ms": [round(s["render_ms"], 1) for s in t9["steps"]],
        "table9_build_store_mb_per_s": round(t9["build"]["store_mb_per_s"], 1),
        "table9_build_memory_mb_per_s": round(t9["build"]["memory_mb_per_s"], 1),
    }
    big = result["larger_than_budget"]
    if "renders" in big:
        out["series"] = big["shape"]
        out["series_build_mb_per_s"] = round(big["build"]["raw_mb_per_s"], 1)
        out["series_build_peak_rss_mb"] = big["build"]["peak_rss_mb"]
        out["renders"] = [
            {"prefetch": r["prefetch"], "display_interval_s": r["display_interval_s"],
             "peak_rss_mb": r["peak_rss_mb"], "rss_limit_mb": r["rss_limit_mb"], "within_limit": r["within_limit"],
             "stall_ms_mean": round(r["stall_ms"]["mean"], 1), "stall_ms_median": round(r["stall_ms"]["median"], 1),
             "stall_ms_max": round(r["stall_ms"]["max"], 1), "frame_ms_mean": round(r["frame_ms"]["mean"], 1)}
            for r in big["renders"]
        ]
    return out


# ============================================================================ main
def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a smoke run")
    parser.add_argument("--workdir", default=None, help="where the stores go (default: a new folder in the temporary folder)")
    parser.add_argument("--keep", action="store_true", help="keep the stores")
    parser.add_argument("--output", default=None, help="the JSON file to write (default: benchmarks/results/out_of_core.json, or out_of_core_quick.json with --quick)")
    args = parser.parse_args(argv)

    tspvol = _tspvol()
    workdir = args.workdir or tempfile.mkdtemp(prefix="tspvol-out-of-core-")
    os.makedirs(workdir, exist_ok=True)
    started = time.perf_counter()
    result = {"date": time.strftime("%Y-%m-%d"), "machine": machine() | {"load_average_start": load_average()}, "tspvol": tspvol.__version__,
              "quick": args.quick, "workdir": workdir, "prefetch_option": has_prefetch()}
    try:
        result["table9"] = table9(workdir, args.quick)
        shutil.rmtree(os.path.join(workdir, "shock.tsp"), ignore_errors=True)
        result["larger_than_budget"] = larger_than_budget(workdir, args.quick)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    result["total_s"] = time.perf_counter() - started
    result = {"headline": headline(result)} | result
    text = json.dumps(result, indent=1)
    args.output = args.output or str(RESULTS.with_name("out_of_core_quick.json") if args.quick else RESULTS)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as f:
        f.write(text + "\n")
    return result


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        kind, rest = sys.argv[2], sys.argv[3:]
        if kind == "build":
            out = child_build(rest[0], int(rest[1]), int(rest[2]))
        else:
            out = child_render(rest[0], bool(int(rest[1])), float(rest[2]), float(rest[3]))
        print(json.dumps(out))
    else:
        print(json.dumps(main(), indent=1))


def _size(image) -> str:
    w, h = image if isinstance(image, (list, tuple)) else (image, image)
    return f"{w} x {h}"


def markdown(result: dict) -> list[str]:
    """The out-of-core section of BENCHMARKS.md."""
    h = result["headline"]
    t9 = result["table9"]
    shape = t9["shape"]
    lines = ["## Out of core: bricks from a store under a memory budget", "",
             f"**The paper's Table 9**: a {shape[3]} x {shape[2]} x {shape[1]} shock, {shape[0]} steps, "
             f"{t9['brick']}^3 bricks ({t9['leaves']} leaves), metric {t9['metric']}, temporal tolerance "
             f"{t9['temporal_tol']:g}, written to a store and rendered in order from it ({_size(t9['image'])}, "
             "read-ahead off, cold cache):", "",
             "| step | " + " | ".join(str(i) for i in range(len(h["table9_bricks_loaded"]))) + " |",
             "|---|" + "---|" * len(h["table9_bricks_loaded"]),
             "| bricks loaded | " + " | ".join(str(b) for b in h["table9_bricks_loaded"]) + " |",
             "| % of leaves | " + " | ".join(f"{p:.1f}%" for p in h["table9_percent_of_leaves"]) + " |",
             "| render ms | " + " | ".join(f"{m:.0f}" for m in h["table9_render_ms"]) + " |",
             "| paper: bricks (%) | 561 (100%) | 73 (13.0%) | 75 (13.3%) | 72 (12.8%) |", "",
             "Step 2 starts the time span [2, 3]: the binary time tree makes every brick whose data changed over "
             "[0, 3] load again there (a DATA item over [a, b] is drawn from step a).", "",
             f"Build throughput for that series: {h['table9_build_store_mb_per_s']:.0f} MB/s of raw float32 into a "
             f"store, {h['table9_build_memory_mb_per_s']:.0f} MB/s in memory.", ""]
    if "renders" in h:
        big = result["larger_than_budget"]
        s = h["series"]
        lines += [f"**A series larger than memory**: {s[3]} x {s[2]} x {s[1]} x {s[0]} steps float32 "
                  f"({big['raw_gb']:.1f} GB), synthesised step by step by a reader and built into a store at "
                  f"{h['series_build_mb_per_s']:.0f} MB/s (peak RSS of the build {h['series_build_peak_rss_mb']:.0f} MB), "
                  f"then rendered over all steps in a process of its own with `memory_budget=\"{big['memory_budget']}\"` "
                  "(the store's pages dropped from the page cache first; peak RSS from `/usr/bin/time -v`; stall is "
                  "the time workers waited on brick reads, summed over workers):", "",
                  "| read-ahead | between frames | peak RSS MB (limit) | stall ms/frame mean / median / max | frame ms mean |",
                  "|---|---|---|---|---|"]
        for r in h["renders"]:
            lines.append(f"| {'on' if r['prefetch'] else 'off'} | {r['display_interval_s']:g} s | "
                         f"{r['peak_rss_mb']:.0f} ({r['rss_limit_mb']:.0f}) | {r['stall_ms_mean']:.1f} / "
                         f"{r['stall_ms_median']:.1f} / {r['stall_ms_max']:.0f} | {r['frame_ms_mean']:.1f} |")
        lines.append("")
    return lines
