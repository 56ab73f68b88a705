"""The benchmark harness: the paper's tables on the built-in data sets, throughput of both
renderers, all measured side by side in one run. Writes ``benchmarks/results/latest.json`` and
regenerates ``BENCHMARKS.md``.

    python benchmarks/run.py            # full run (paper sizes)
    python benchmarks/run.py --quick    # small sizes, a smoke run
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import tspvol
from tspvol.demo import black_rgb, image_quality

ROOT = Path(__file__).resolve().parent.parent
IMAGE = 300  # the paper's image size
REPEATS = 3

# Per data set: constructor arguments (full, quick), the paper's spatial tolerances (Tables
# 3-5), temporal tolerance (Tables 6-8) and the steps its tables list.
DATASETS = {
    "shock_wave": {
        "full": {}, "quick": {"nx": 128, "ny": 32, "nz": 32, "steps": 8},
        "spatial": [0.0, 0.01, 0.05, 0.08], "temporal": 0.01, "steps": [0, 7, 14, 21, 28],
        "paper_table2": {"mb": 18.3, "percent": 7.3, "build_s": 116},
        "paper_spatial_speedup": [1, 2.99, 3.11, 3.67],
        "paper_temporal_speedup": [1, 4.74, 6.84, 6.90, 6.50],
    },
    "delta_wing": {
        "full": {}, "quick": {"nx": 34, "ny": 104, "nz": 25, "steps": 10},
        "spatial": [0.0, 0.005, 0.02, 0.03], "temporal": 0.001, "steps": [0, 12, 24, 36, 48],
        "paper_table2": {"mb": 0.53, "percent": 0.39, "build_s": 59},
        "paper_spatial_speedup": [1, 1.47, 3.59, 3.61],
        "paper_temporal_speedup": [1, 2.5, 5.4, 5.4, 3.1],
    },
    "shear_flow": {
        "full": {}, "quick": {"n": 48, "steps": 8},
        "spatial": [0.0, 0.7, 0.9, 0.95], "temporal": 0.8, "steps": [0, 9, 18, 27, 36],
        "paper_table2": {"mb": 20.01, "percent": 5.9, "build_s": 156},
        "paper_spatial_speedup": [1, 1.56, 2.15, 2.39],
        "paper_temporal_speedup": [1, 4.3, 3.9, 2.5, 5.1],
    },
}


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def transfer_function(tree: tspvol.Tree) -> tspvol.TransferFunction:
    """Semi-transparent: opacity rises from 0 just above the minimum to 3 / diagonal at the
    maximum, so that few rays saturate."""
    lo, hi = tree.value_range
    _, nz, ny, nx = tree.shape
    diagonal = math.sqrt((nx - 1) ** 2 + (ny - 1) ** 2 + (nz - 1) ** 2)
    return tspvol.TransferFunction("viridis", [(lo + 0.02 * (hi - lo), 0.0), (hi, 3.0 / diagonal)])


def renderer(tree, **kw) -> tspvol.Renderer:
    camera = tspvol.Camera.orbit(tree, azimuth=25, elevation=20)
    return tspvol.Renderer(tree, IMAGE, IMAGE, camera, transfer_function(tree), **kw)


def timed_cold(r: tspvol.Renderer, t: int, ts: float, tt: float) -> tspvol.Frame:
    """The frame with the median time of REPEATS renders from an empty cache."""
    frames = []
    for _ in range(REPEATS):
        r.clear_cache()
        frames.append(r.render(t, ts, tt))
    return sorted(frames, key=lambda f: f.stats["ms"])[len(frames) // 2]


def per_core(samples: int, ms: float) -> float:
    return samples / (ms / 1e3) / os.cpu_count() / 1e6


def bench_dataset(name: str, spec: dict, quick: bool) -> dict:
    make = tspvol.datasets.DATASETS[name]
    data = make(**spec["quick" if quick else "full"])
    out: dict = {"shape": list(data.shape)}

    # Table 2: tree size and build time.
    builds = {}
    for brick in (16, 32):
        start = time.perf_counter()
        tree = tspvol.build(data, brick=brick, metric="cov", progress=False)
        seconds = time.perf_counter() - start
        builds[brick] = {
            "tree_mb": tree.nbytes / 1e6, "percent_of_data": 100.0 * tree.nbytes / tree.data_nbytes,
            "build_s": seconds, "build_mb_per_s": tree.data_nbytes / 1e6 / seconds,
            "nodes": tree.summary()["nodes"], "leaves": tree.summary()["leaves"],
        }
    out["table2"] = builds
    tree = tspvol.build(data, brick=32, metric="cov", progress=False)
    steps = tree.steps
    r = renderer(tree)
    references = {}

    def reference(t):
        if t not in references:
            references[t] = black_rgb(r.render_reference(t))
        return references[t]

    # Throughput: reference ray march and the TSP renderer at tolerance 0, same frame.
    t_mid = steps // 2
    ref_frames = [r.render_reference(t_mid) for _ in range(REPEATS)]
    ref = sorted(ref_frames, key=lambda f: f.stats["ms"])[REPEATS // 2]
    tsp = timed_cold(r, t_mid, 0.0, 0.0)
    out["throughput"] = {
        "reference_ms": ref.stats["ms"], "reference_msps_per_core": per_core(ref.stats["samples"], ref.stats["ms"]),
        "tsp_ms": tsp.stats["ms"], "tsp_msps_per_core": per_core(tsp.stats["samples"], tsp.stats["ms"]),
        "tsp_over_reference_speed": ref.stats["ms"] / tsp.stats["ms"],
        "max_abs_diff": float(np.abs(tsp.image - ref.image).max()),
    }

    # Tables 3-5: one step at four spatial tolerances.
    rows = []
    base_ms = None
    for ts in spec["spatial"]:
        f = timed_cold(r, 0, ts, 0.0)
        base_ms = base_ms or f.stats["ms"]
        psnr, ssim = image_quality(f, reference(0))
        rows.append({"spatial_tol": ts, "ms": f.stats["ms"], "speedup": base_ms / f.stats["ms"], "psnr": psnr, "ssim": ssim,
                     **{k: f.stats[k] for k in ("items_mean", "items_data", "items_skipped", "samples")}})
    out["spatial"] = rows

    # Tables 6-8: every step in order at tolerance 0 and at the temporal tolerance, each with a
    # renderer of its own (warm cache over time), interleaved so both see the same machine.
    exact, coherent = renderer(tree), renderer(tree)
    rows = []
    for t in range(steps):
        f0 = exact.render(t, 0.0, 0.0)
        f1 = coherent.render(t, 0.0, spec["temporal"])
        psnr, ssim = image_quality(f1, reference(t)) if t in spec["steps"] or quick else (None, None)
        rows.append({"t": t, "ms_tt0": f0.stats["ms"], "ms": f1.stats["ms"], "speedup": f0.stats["ms"] / f1.stats["ms"],
                     "images_reused": f1.stats["images_reused"], "images_rendered": f1.stats["images_rendered"],
                     "psnr": psnr, "ssim": ssim})
    out["temporal"] = {"temporal_tol": spec["temporal"], "rows": rows,
                       "mean_speedup_after_step0": statistics.mean(r_["speedup"] for r_ in rows[1:]) if steps > 1 else None}
    return out


def fmt_psnr(p) -> str:
    return "-" if p is None else ("inf" if math.isinf(p) else f"{p:.1f}")


def write_markdown(results: dict, path: Path) -> None:
    m = results["machine"]
    lines = [
        "# Benchmarks",
        "",
        f"Measured {results['date']} on {m['cpu']}, {m['cores']} cores, Python {m['python']}, with "
        f"`{results['command']}`. Every ratio below comes from timings taken side by side in that one "
        "run; images are 300 x 300 (the paper's size), camera `Camera.orbit(tree, azimuth=25, elevation=20)`, "
        "orthographic, step 0.5, no shading, a semi-transparent transfer function (opacity from 0 just above "
        "the minimum to 3 / diagonal per unit length at the maximum, viridis). Image error is against the "
        "reference renderer (a monolithic ray march of the same step): PSNR over black, and SSIM "
        "(scikit-image). The paper's figures (SGI Onyx2, 195 MHz R10000, 1999) are quoted for shape, "
        "not compared.",
        "",
    ]
    for name, d in results["datasets"].items():
        spec = DATASETS[name]
        shape = d["shape"]
        lines += [f"## {name} ({shape[3]} x {shape[2]} x {shape[1]}, {shape[0]} steps)", ""]
        lines += ["**Tree (paper Table 2)**, metric cov:", "",
                  "| brick | nodes | leaves | tree MB | % of data | build s | build MB/s |", "|---|---|---|---|---|---|---|"]
        for brick, b in d["table2"].items():
            lines.append(f"| {brick} | {b['nodes']} | {b['leaves']} | {b['tree_mb']:.3f} | {b['percent_of_data']:.3f}% | "
                         f"{b['build_s']:.2f} | {b['build_mb_per_s']:.0f} |")
        p = spec["paper_table2"]
        lines += ["", f"Paper: {p['mb']} MB, {p['percent']}% of data, {p['build_s']} s (16^3 blocks).", ""]
        th = d["throughput"]
        lines += ["**Throughput** (step %d, tolerance 0):" % (shape[0] // 2), "",
                  "| renderer | ms | M samples/s/core |", "|---|---|---|",
                  f"| reference (monolithic) | {th['reference_ms']:.1f} | {th['reference_msps_per_core']:.1f} |",
                  f"| TSP `Renderer.render`, cold cache | {th['tsp_ms']:.1f} | {th['tsp_msps_per_core']:.1f} |",
                  "", f"TSP / reference speed: {th['tsp_over_reference_speed']:.2f}x; max |difference| {th['max_abs_diff']:.1e}.", ""]
        lines += ["**One step at four spatial tolerances (paper Tables 3-5)**, step 0, cold cache:", "",
                  "| spatial tol | ms | speed-up | paper speed-up | PSNR dB | SSIM | MEAN / DATA / skipped |", "|---|---|---|---|---|---|---|"]
        for row, paper in zip(d["spatial"], spec["paper_spatial_speedup"]):
            lines.append(f"| {row['spatial_tol']} | {row['ms']:.1f} | {row['speedup']:.2f} | {paper} | {fmt_psnr(row['psnr'])} | "
                         f"{row['ssim']:.4f} | {row['items_mean']} / {row['items_data']} / {row['items_skipped']} |")
        tmp = d["temporal"]
        lines += ["", f"**Stepping through time at temporal tolerance {tmp['temporal_tol']} (paper Tables 6-8)**, "
                  "spatial tolerance 0, warm cache:", "",
                  "| step | ms at tt=0 | ms | speed-up | paper speed-up | images reused / rendered | PSNR dB | SSIM |",
                  "|---|---|---|---|---|---|---|---|"]
        paper = dict(zip(spec["steps"], spec["paper_temporal_speedup"]))
        for row in tmp["rows"]:
            if row["t"] in paper or row["psnr"] is not None:
                lines.append(f"| {row['t']} | {row['ms_tt0']:.1f} | {row['ms']:.1f} | {row['speedup']:.2f} | {paper.get(row['t'], '-')} | "
                             f"{row['images_reused']} / {row['images_rendered']} | {fmt_psnr(row['psnr'])} | "
                             f"{'-' if row['ssim'] is None else format(row['ssim'], '.4f')} |")
        if tmp["mean_speedup_after_step0"]:
            lines += ["", f"Mean speed-up over steps 1 to {shape[0] - 1}: {tmp['mean_speedup_after_step0']:.2f}x."]
        lines.append("")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small data sizes (a smoke run)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--markdown", type=Path, default=None, help="where to write the report (default BENCHMARKS.md, or results/ with --quick)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = {"date": dt.date.today().isoformat(), "machine": machine(),
               "command": "python benchmarks/run.py" + (" --quick" if args.quick else ""), "datasets": {}}
    for name, spec in DATASETS.items():
        started = time.perf_counter()
        results["datasets"][name] = bench_dataset(name, spec, args.quick)
        print(f"{name}: {time.perf_counter() - started:.1f} s", file=sys.stderr)
    (args.out / ("quick.json" if args.quick else "latest.json")).write_text(json.dumps(results, indent=1, default=str))
    md = args.markdown or (args.out / "quick.md" if args.quick else ROOT / "BENCHMARKS.md")
    write_markdown(results, md)
    print(f"wrote {md}", file=sys.stderr)


if __name__ == "__main__":
    main()
