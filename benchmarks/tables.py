"""The paper's tables (Shen, Chiang and Ma 1999, section 4) on one time series: tree size and
build time (Table 2), throughput of both renderers, one step at four spatial tolerances
(Tables 3-5) and every step at a temporal tolerance (Tables 6-8)."""

from __future__ import annotations

import statistics
import time

import numpy as np

import tspvol
from tspvol.quality import over_black

from common import fastest, frame_quality, msps_per_core, renderer, rotated, take_turns

IMAGE = 300  # the paper's image size
#: Every timed figure of the tables is the best of this many rounds.
ROUNDS = 3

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

# Simulation output (benchmarks/data, made by `make bench-data`): the shock wave's tolerances,
# since it is a shock-driven flow of the same kind; every fifth step listed.
SIMULATION = {"spatial": [0.0, 0.01, 0.05, 0.08], "temporal": 0.01}


def make(name: str, quick: bool) -> np.ndarray:
    spec = DATASETS[name]
    return tspvol.datasets.DATASETS[name](**spec["quick" if quick else "full"])


def bench(data: np.ndarray, spec: dict, quick: bool) -> dict:
    """Every table for one ``(T, nz, ny, nx)`` series; ``spec`` gives the tolerances and the
    steps to list (default every fifth)."""
    out: dict = {"shape": list(data.shape), "rounds": ROUNDS}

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
    listed = spec.get("steps") or list(range(0, steps, 5))
    r = renderer(tree, IMAGE)
    references = {}

    def reference(t):
        if t not in references:
            references[t] = over_black(r.render_reference(t))
        return references[t]

    out["throughput"] = throughput(tree, steps // 2)
    out["spatial"] = spatial(tree, spec["spatial"], reference)
    out["temporal"] = temporal(tree, spec["temporal"], listed if not quick else list(range(steps)), reference)
    return out


def throughput(tree: tspvol.Tree, t: int) -> dict:
    """The reference ray march and the TSP renderer at tolerance 0 on the same frame, taking
    turns (the order rotating by round), each from a fresh renderer every round; best of
    ROUNDS."""
    frames: dict[str, list] = {"reference": [], "tsp": []}
    tasks = {"reference": lambda i: frames["reference"].append(renderer(tree, IMAGE).render_reference(t)),
             "tsp": lambda i: frames["tsp"].append(renderer(tree, IMAGE).render(t, 0.0, 0.0))}
    take_turns(tasks, ROUNDS)
    ref, tsp = fastest(frames["reference"]), fastest(frames["tsp"])
    threads = renderer(tree, IMAGE).threads
    return {
        "step": t, "threads": threads,
        "reference_ms": ref.stats["ms"], "reference_msps_per_core": msps_per_core(ref.stats["samples"], ref.stats["ms"], threads),
        "tsp_ms": tsp.stats["ms"], "tsp_msps_per_core": msps_per_core(tsp.stats["samples"], tsp.stats["ms"], threads),
        "tsp_over_reference_speed": ref.stats["ms"] / tsp.stats["ms"],
        "max_abs_diff": float(np.abs(tsp.image - ref.image).max()),
        **{"tsp_" + k: v for k, v in frame_quality(tsp, over_black(ref)).items()},
    }


def spatial(tree: tspvol.Tree, tolerances: list[float], reference) -> list[dict]:
    """Tables 3-5: step 0 at each spatial tolerance (tt = 0), cold: every render from a fresh
    renderer (no partial image or brick cached). In each of ROUNDS rounds every tolerance
    renders once, the order rotating by round; each tolerance's time is its best round."""
    frames: dict[float, list] = {ts: [] for ts in tolerances}
    tasks = {ts: (lambda i, ts=ts: frames[ts].append(renderer(tree, IMAGE).render(0, ts, 0.0))) for ts in tolerances}
    take_turns(tasks, ROUNDS)
    rows = []
    base_ms = fastest(frames[tolerances[0]]).stats["ms"]
    for ts in tolerances:
        f = fastest(frames[ts])
        q = frame_quality(f, reference(0))
        rows.append({"spatial_tol": ts, "ms": f.stats["ms"], "speedup": base_ms / f.stats["ms"], "psnr": q["psnr"],
                     "ssim": q["ssim"], "flip": q["flip"],
                     **{k: f.stats[k] for k in ("items_mean", "items_data", "items_skipped", "samples")}})
    return rows


#: How the renderers of Tables 6-8 are warmed, for the report.
TEMPORAL_WARMING = (
    "each of the two renderers (tt=0 and the temporal tolerance) is made fresh, with empty caches, at the start "
    "of each round and warmed only by the round itself: it renders steps 0, 1, ..., T-1 in order, its partial "
    "images and bricks carried from step to step as in an animation. At every step the two take turns, the "
    "order alternating from step to step and from round to round; each step's time is the best of the rounds")


def temporal(tree: tspvol.Tree, tt: float, listed: list[int], reference) -> dict:
    """Tables 6-8: every step in order at tolerance 0 and at ``tt`` (ts = 0), warmed as
    TEMPORAL_WARMING says, over ROUNDS rounds; image error for the ``listed`` steps."""
    series = {"tt0": 0.0, "tt": tt}
    steps = tree.steps
    best: list[dict] = [{} for _ in range(steps)]
    for i in range(ROUNDS):
        renderers = {name: renderer(tree, IMAGE) for name in series}
        for t in range(steps):
            for name in rotated(list(series), t + i):
                f = renderers[name].render(t, 0.0, series[name])
                if name not in best[t] or f.stats["ms"] < best[t][name].stats["ms"]:
                    best[t][name] = f  # the pixels and counts are the same in every round
    rows = []
    for t, b in enumerate(best):
        f0, f1 = b["tt0"], b["tt"]
        q = frame_quality(f1, reference(t)) if t in listed else {"psnr": None, "ssim": None, "flip": None}
        rows.append({"t": t, "ms_tt0": f0.stats["ms"], "ms": f1.stats["ms"], "speedup": f0.stats["ms"] / f1.stats["ms"],
                     "images_reused": f1.stats["images_reused"], "images_rendered": f1.stats["images_rendered"],
                     "psnr": q["psnr"], "ssim": q["ssim"], "flip": q["flip"]})
    ratios = [r_["speedup"] for r_ in rows]
    return {"temporal_tol": tt, "listed": listed, "rows": rows, "rounds": ROUNDS, "warming": TEMPORAL_WARMING,
            "ms_tt0_total": sum(r_["ms_tt0"] for r_ in rows), "ms_total": sum(r_["ms"] for r_ in rows),
            "total_speedup": sum(r_["ms_tt0"] for r_ in rows) / sum(r_["ms"] for r_ in rows),
            "mean_speedup": statistics.mean(ratios),
            "mean_speedup_after_step0": statistics.mean(ratios[1:]) if steps > 1 else None,
            "speedup_step0": ratios[0],
            "min_psnr_listed": min(r_["psnr"] for r_ in rows if r_["psnr"] is not None)}
