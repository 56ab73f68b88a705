"""Speed where scientists look: sparse transfer functions, shading, 512^3 steps and reused frames,
tspvol's ``Renderer.render`` side by side with VTK's fixed-point CPU ray caster
(``vtkFixedPointVolumeRayCastMapper``, in a process of its own: ``speed_vtk.py``).

Every comparison has the renderers take turns frame by frame (the order alternating), a new
camera per frame, and two threads each; every figure has its image error beside it (against
tspvol's reference renderer, RGB over black). The parts:

1. ``sparse``: a smooth 256^3 field at 512 x 512, orthographic, sample distance 1 voxel, an
   opacity that is zero over the lowest fifth of the value range and ramps linearly above it;
2. ``shaded``: the same frame with Blinn-Phong shading in both renderers, and on the dense frame
   tspvol's shaded samples per second against its unshaded ones;
3. ``dense``: the frame of BENCHMARKS.md (shear_flow 256^3, 512 x 512, step 0.5, 99.8% of the
   voxels visible), and samples per second per core;
4. ``large``: one 512^3 step at 1024 x 1024, perspective (fov 30), shaded, the sparse transfer
   function, read from a store by a process of its own whose peak resident memory is reported
   against the step's padded bricks;
5. ``reuse``: the built-in shock at 300 x 300 (brick 16, metric cov) stepped through time at
   temporal tolerance 0.01 against tolerance 0, both with warm caches, in turns, best of three
   rounds; and PyClaw's shock-bubble when ``make bench-data`` has cached it.

``run(quick)`` returns the results as a dict, ``markdown(results)`` writes them as a report
section. Alone: ``python benchmarks/speed.py [--quick] [--only sparse,dense,...] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import tspvol
from tspvol.demo import black_rgb

from peers import unavailable, vtk_env
from process import JsonLinesProcess

HERE = Path(__file__).resolve().parent
VTK_WORKER = HERE / "speed_vtk.py"
SHOCK_BUBBLE = HERE / "data" / "shock_bubble.npy"
THREADS = 2
TIMEOUT_S = 600
PARTS = ("sparse", "shaded", "dense", "large", "reuse")


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- data and looks
def smooth(n: int) -> np.ndarray:
    """The smooth field of the core's ``profile_render`` example, 2 + sin(x/20) cos(0.07 y) +
    sin(0.04 z + 0.05 x) / 2 at 256^3 (frequencies scaled by 256 / n): values 0.5 to 3.5."""
    s = 256.0 / n
    x = np.arange(n, dtype=np.float32) * np.float32(s)
    out = np.empty((n, n, n), np.float32)
    sx, cy = np.sin(x * 0.05), np.cos(x * 0.07)
    for z in range(n):
        out[z] = 2.0 + sx[None, :] * cy[:, None] + 0.5 * np.sin(x[z] * 0.04 + x * 0.05)[None, :]
    return out


def sparse(n: int) -> np.ndarray:
    """The smooth field's structure: ((f - 0.5) / 3)^4, values 0 to 1, 80% of the voxels in the
    lowest fifth of the range (so the sparse opacity hides them) and about a quarter of the
    image covered."""
    f = smooth(n)
    np.subtract(f, 0.5, out=f)
    np.multiply(f, 1.0 / 3.0, out=f)
    np.square(f, out=f)
    np.square(f, out=f)
    return f


def viridis() -> np.ndarray:
    return tspvol.transfer.colormap_table("viridis")


def sparse_look(lo: float, hi: float) -> dict:
    """Zero opacity over the lowest fifth of [lo, hi], then a linear ramp to 0.1 per voxel."""
    return {"table": viridis().tolist(), "range": [lo, hi], "opacity": [[lo + 0.2 * (hi - lo), 0.0], [hi, 0.1]]}


def dense_look(lo: float, hi: float, shape) -> dict:
    """BENCHMARKS.md's: opacity from 0 just above the minimum to 3 / diagonal at the maximum."""
    diagonal = math.sqrt(sum((n - 1) ** 2 for n in shape[-3:]))
    return {"table": viridis().tolist(), "range": [lo, hi], "opacity": [[lo + 0.02 * (hi - lo), 0.0], [hi, 3.0 / diagonal]]}


def transfer(look: dict) -> tspvol.TransferFunction:
    return tspvol.TransferFunction(np.asarray(look["table"]), [tuple(p) for p in look["opacity"]], range=tuple(look["range"]))


def camera_json(c: tspvol.Camera) -> dict:
    return {"position": list(c.position), "look_at": list(c.look_at), "up": list(c.up), "height": c.height, "fov": c.fov}


def psnr(rgb: np.ndarray, reference: np.ndarray) -> float:
    err = float(np.mean((np.clip(rgb, 0, 1) - np.clip(reference, 0, 1)) ** 2))
    return math.inf if err == 0 else 10.0 * math.log10(1.0 / err)


def error(rgb: np.ndarray, reference: np.ndarray) -> dict:
    return {"psnr": psnr(rgb, reference), "max_abs": float(np.abs(np.clip(rgb, 0, 1) - np.clip(reference, 0, 1)).max())}


def peak_rss_mb() -> float:
    """This process's peak resident memory in MiB: ``VmHWM``, the high-water mark of its own
    address space. (``getrusage``'s ``ru_maxrss`` is kept across ``exec``, so a worker started
    by a large parent would report the parent's size at the fork.)"""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ----------------------------------------------------------------------------- processes
def vtk_missing() -> str | None:
    """Why VTK's CPU ray caster cannot run here, or None (as the peers' section decides)."""
    return unavailable("vtk_cpu")


def start_vtk(data: Path, look: dict, size: int, step: float, shading: bool, work: Path,
              name: str) -> JsonLinesProcess:
    spec = work / f"{name}.json"
    spec.write_text(json.dumps({"data": str(data), "width": size, "height": size, "look": look, "step": step,
                                "shading": shading, "threads": THREADS}))
    return JsonLinesProcess([str(VTK_WORKER), str(spec)], work, name, TIMEOUT_S, vtk_env())


def tspvol_worker_main(spec_path: str) -> None:
    """``speed.py --worker SPEC``: tspvol's side of the large frame, alone in its process so that
    its peak resident memory is its own: opens the store, renders one frame per request, reports
    the peak before the reference frame (which assembles the whole step) is drawn."""
    spec = json.loads(Path(spec_path).read_text())
    tree = tspvol.open(spec["store"])
    look = spec["look"]
    r = tspvol.Renderer(tree, spec["size"], spec["size"], transfer_function=transfer(look), step=spec["step"],
                        shading=spec["shading"], memory_budget=spec["memory_budget"], threads=THREADS, prefetch=False)
    reply({"ready": True, "rss_mb": peak_rss_mb()})
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("finish"):
            reply({"peak_rss_mb": peak_rss_mb(), "cache": r.cache_usage})
            return
        c = request["camera"]
        r.camera = tspvol.Camera(tuple(c["position"]), tuple(c["look_at"]), tuple(c["up"]), fov=c["fov"], height=c["height"])
        if request.get("reference"):
            np.save(request["reference"], black_rgb(r.render_reference(0)))
            reply({"peak_rss_mb": peak_rss_mb()})
            continue
        wall, cpu = time.perf_counter(), time.process_time()
        f = r.render(0)
        ms, cpu_ms = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
        if request.get("keep"):
            np.save(request["keep"], black_rgb(f))
        reply({"ms": ms, "cpu_ms": cpu_ms, "stats": f.stats, "peak_rss_mb": peak_rss_mb()})


def reply(message: dict) -> None:
    sys.stdout.write("\n@@ " + json.dumps(message) + "\n")
    sys.stdout.flush()


# ----------------------------------------------------------------------------- side by side
def timed(r: tspvol.Renderer, t: int = 0, ts: float = 0.0, tt: float = 0.0) -> tuple[tspvol.Frame, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    f = r.render(t, ts, tt)
    return f, (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3


def coverage(frame: tspvol.Frame) -> dict:
    a = frame.image[..., 3]
    return {"alpha_above_1_255": float((a > 1 / 255).mean()), "alpha_above_half": float((a > 0.5).mean())}


def side_by_side(tree: tspvol.Tree, data_path: Path | None, look: dict, size: int, step: float, shading: bool,
                 azimuths: list[float], work: Path, name: str, fov: float | None = None) -> dict:
    """tspvol and VTK on the same frames, in turns; medians; the first frame's images against
    tspvol's reference."""
    tf = transfer(look)
    cams = [tspvol.Camera.orbit(tree, azimuth=a, elevation=20.0, fov=fov) for a in azimuths]
    warm = tspvol.Camera.orbit(tree, azimuth=azimuths[0] - 1.0, elevation=20.0, fov=fov)
    r = tspvol.Renderer(tree, size, size, warm, tf, step=step, shading=shading, threads=THREADS, memory_budget="2GB")
    out: dict = {"size": size, "step": step, "shading": shading, "frames": len(cams), "fov": fov}
    vtk = None
    why = vtk_missing() if data_path is not None else "no data file"
    if why is None:
        try:
            vtk = start_vtk(data_path, look, size, step, shading, work, f"{name}_vtk")
            vtk.ask({"camera": camera_json(warm)})  # VTK's min-max blocks and gradients: uncounted
        except RuntimeError as e:
            why, vtk = str(e), None
    out["vtk_missing"] = why
    r.render(0)  # bricks paged in, tables built: uncounted
    rows = []
    for i, cam in enumerate(cams):
        keep = i == 0
        def ours():
            r.camera = cam
            f, ms, cpu = timed(r)
            if keep:
                out["tspvol_rgb"] = black_rgb(f)
                out["coverage"] = coverage(f)
            return {"ms": ms, "cpu_ms": cpu, "samples": f.stats["samples"],
                    "samples_skipped": f.stats.get("samples_skipped", 0), "stats": f.stats}
        def theirs():
            if vtk is None:
                return None
            path = str(work / f"{name}_vtk_{i}.npy") if keep else None
            a = vtk.ask({"camera": camera_json(cam), "keep": path})
            if keep:
                out["vtk_rgb"] = np.load(path)
            return a
        first, second = (ours, theirs) if i % 2 == 0 else (theirs, ours)
        a, b = first(), second()
        row = {"tspvol": a, "vtk": b} if i % 2 == 0 else {"tspvol": b, "vtk": a}
        rows.append(row)
    if vtk is not None:
        out["vtk_info"] = vtk.finish()
    r.camera = cams[0]
    ref = black_rgb(r.render_reference(0))
    out["tspvol"] = summary([row["tspvol"] for row in rows])
    out["tspvol"]["error"] = error(out.pop("tspvol_rgb"), ref)
    out["tspvol"]["samples"] = rows[0]["tspvol"]["samples"]
    out["tspvol"]["samples_skipped"] = rows[0]["tspvol"]["samples_skipped"]
    out["tspvol"]["msps_per_core"] = (rows[0]["tspvol"]["samples"] + rows[0]["tspvol"]["samples_skipped"]) \
        / out["tspvol"]["ms"] / 1e3 / THREADS
    if vtk is not None:
        out["vtk"] = summary([row["vtk"] for row in rows])
        out["vtk"]["error"] = error(out.pop("vtk_rgb"), ref)
        out["ratio"] = out["vtk"]["ms"] / out["tspvol"]["ms"]
    return out


def summary(rows: list[dict]) -> dict:
    return {"ms": statistics.median(r["ms"] for r in rows), "cpu_ms": statistics.median(r["cpu_ms"] for r in rows),
            "all_ms": [round(r["ms"], 2) for r in rows]}


def rates(tree: tspvol.Tree, look: dict, size: int, step: float, azimuths: list[float]) -> dict:
    """tspvol alone on the dense frame, shaded and not in turns: samples per second per core."""
    tf = transfer(look)
    r = {sh: tspvol.Renderer(tree, size, size, tspvol.Camera.orbit(tree, azimuth=azimuths[0] - 1), tf, step=step,
                             shading=sh, threads=THREADS, memory_budget="2GB") for sh in (False, True)}
    for x in r.values():
        x.render(0)
    ms = {False: [], True: []}
    samples = {}
    for a in azimuths:
        for sh in (False, True):
            r[sh].camera = tspvol.Camera.orbit(tree, azimuth=a)
            f, t, _ = timed(r[sh])
            ms[sh].append(t)
            samples[sh] = f.stats["samples"] + f.stats.get("samples_skipped", 0)
    m = {sh: samples[sh] / statistics.median(ms[sh]) / 1e3 / THREADS for sh in (False, True)}
    return {"unshaded_msps_per_core": m[False], "shaded_msps_per_core": m[True], "shaded_over_unshaded": m[True] / m[False],
            "unshaded_ms": statistics.median(ms[False]), "shaded_ms": statistics.median(ms[True])}


def one_thread_rate(tree: tspvol.Tree, look: dict, size: int, step: float, azimuths: list[float]) -> dict:
    r = tspvol.Renderer(tree, size, size, tspvol.Camera.orbit(tree, azimuth=azimuths[0] - 1), transfer(look), step=step,
                        threads=1, memory_budget="2GB")
    r.render(0)
    best, samples = math.inf, 0
    for a in azimuths:
        r.camera = tspvol.Camera.orbit(tree, azimuth=a)
        f, t, _ = timed(r)
        best, samples = min(best, t), f.stats["samples"] + f.stats.get("samples_skipped", 0)
    return {"ms": best, "msps": samples / best / 1e3}


# ----------------------------------------------------------------------------- the parts
def part_sparse(quick: bool, work: Path, shaded: bool) -> dict:
    n, size = (96, 192) if quick else (256, 512)
    data = sparse(n)[None]
    path = work / "sparse.npy"
    np.save(path, data)
    tree = tspvol.build(data, progress=False)
    lo, hi = tree.value_range
    look = sparse_look(float(lo), float(hi))
    azimuths = [25.0 + 0.5 * i for i in range(3 if quick else 7)]
    name = "shaded" if shaded else "sparse"
    out = side_by_side(tree, path, look, size, 1.0, shaded, azimuths, work, name)
    out["shape"] = list(data.shape)
    if shaded:
        dense = tspvol.datasets.shear_flow(n=64 if quick else 256, steps=1)
        dtree = tspvol.build(dense, progress=False)
        dlo, dhi = dtree.value_range
        out["dense_rates"] = rates(dtree, dense_look(float(dlo), float(dhi), dense.shape), size, 0.5, azimuths[:3 if quick else 5])
    return out


def part_dense(quick: bool, work: Path) -> dict:
    n, size = (64, 192) if quick else (256, 512)
    data = tspvol.datasets.shear_flow(n=n, steps=1)
    path = work / "dense.npy"
    np.save(path, data)
    tree = tspvol.build(data, progress=False)
    lo, hi = tree.value_range
    look = dense_look(float(lo), float(hi), data.shape)
    azimuths = [25.0 + 0.5 * i for i in range(3 if quick else 5)]
    out = side_by_side(tree, path, look, size, 0.5, False, azimuths, work, "dense")
    out["shape"] = list(data.shape)
    out["one_thread"] = one_thread_rate(tree, look, size, 0.5, azimuths[:3])
    return out


def part_large(quick: bool, work: Path) -> dict:
    n, size = (128, 256) if quick else (512, 1024)
    data = sparse(n)[None]
    path = work / "large.npy"
    np.save(path, data)
    store = work / "large.tspvol"
    tree = tspvol.build(data, store, progress=False)
    lo, hi = (float(v) for v in tree.value_range)
    raw_mb = data.nbytes / 2**20
    del data
    leaves = tree.summary()["leaves"]
    b = tree.brick
    padded_mb = leaves * (b + 3) ** 3 * 4 / 2**20  # whole bricks of side b plus ghosts
    look = sparse_look(lo, hi)
    fov = 30.0
    azimuths = [25.0 + 0.5 * i for i in range(2 if quick else 3)]
    cams = [tspvol.Camera.orbit(tree, azimuth=a, elevation=20.0, fov=fov) for a in azimuths]
    warm = tspvol.Camera.orbit(tree, azimuth=azimuths[0] - 1.0, elevation=20.0, fov=fov)
    budget = int(1.2 * padded_mb * 2**20)
    spec = work / "large_tspvol.json"
    spec.write_text(json.dumps({"store": str(store), "look": look, "size": size, "step": 1.0, "shading": True,
                                "memory_budget": budget}))
    out: dict = {"shape": [1, n, n, n], "size": size, "fov": fov, "step": 1.0, "shading": True, "raw_mb": raw_mb,
                 "padded_mb": padded_mb, "memory_budget_mb": budget / 2**20, "frames": len(cams)}
    ours = JsonLinesProcess([str(Path(__file__).resolve()), "--worker", str(spec)], work, "large_tspvol", TIMEOUT_S)
    why = vtk_missing()
    vtk = None
    if why is None:
        try:
            vtk = start_vtk(path, look, size, 1.0, True, work, "large_vtk")
            vtk.ask({"camera": camera_json(warm)})
        except RuntimeError as e:
            why, vtk = str(e), None
    out["vtk_missing"] = why
    first = ours.ask({"camera": camera_json(warm)})
    out["first_frame_ms"] = first["ms"]
    rows = []
    for i, cam in enumerate(cams):
        keep = i == 0
        def a():
            return ours.ask({"camera": camera_json(cam), "keep": str(work / "large_ours.npy") if keep else None})
        def v():
            return vtk.ask({"camera": camera_json(cam), "keep": str(work / "large_vtk.npy") if keep else None}) if vtk else None
        if i % 2 == 0:
            x, y = a(), v()
        else:
            y, x = v(), a()
        rows.append({"tspvol": x, "vtk": y})
    peak = rows[-1]["tspvol"]["peak_rss_mb"]
    ref_path = work / "large_ref.npy"
    ours.ask({"camera": camera_json(cams[0]), "reference": str(ref_path)})
    ours.finish()
    ref = np.load(ref_path)
    out["tspvol"] = summary(rows and [r["tspvol"] for r in rows])
    out["tspvol"]["error"] = error(np.load(work / "large_ours.npy"), ref)
    out["tspvol"]["stats"] = rows[0]["tspvol"]["stats"]
    out["tspvol"]["peak_rss_mb"] = peak
    out["peak_over_padded"] = peak / padded_mb
    out["peak_over_raw"] = peak / raw_mb
    if vtk is not None:
        out["vtk_info"] = vtk.finish()
        out["vtk"] = summary([r["vtk"] for r in rows])
        out["vtk"]["error"] = error(np.load(work / "large_vtk.npy"), ref)
        out["ratio"] = out["vtk"]["ms"] / out["tspvol"]["ms"]
    shutil.rmtree(store, ignore_errors=True)
    return out


def reuse(data: np.ndarray, size: int, tt: float, rounds: int) -> dict:
    """Every step at tolerance 0 and at ``tt``, each renderer with warm caches (its bricks paged
    in by a pass at another camera, whose images are then dropped), in turns; per step the best
    of ``rounds`` rounds."""
    tree = tspvol.build(data, brick=16, metric="cov", progress=False)
    lo, hi = (float(v) for v in tree.value_range)
    look = dense_look(lo, hi, data.shape)
    tf = transfer(look)
    cam = tspvol.Camera.orbit(tree, azimuth=25.0, elevation=20.0)
    steps = tree.steps
    best = {0.0: [math.inf] * steps, tt: [math.inf] * steps}
    core = {0.0: [math.inf] * steps, tt: [math.inf] * steps}
    reused = [0] * steps
    worst = math.inf
    for rnd in range(rounds):
        r = {}
        for tol in (0.0, tt):
            x = tspvol.Renderer(tree, size, size, tspvol.Camera.orbit(tree, azimuth=24.0), tf, step=0.5, threads=THREADS)
            for t in range(steps):
                x.render(t)
            x.camera = cam  # images of the other camera dropped, bricks kept
            r[tol] = x
        for t in range(steps):
            order = (0.0, tt) if t % 2 == 0 else (tt, 0.0)
            for tol in order:
                f, ms, _ = timed(r[tol], t, 0.0, tol)
                best[tol][t] = min(best[tol][t], ms)
                core[tol][t] = min(core[tol][t], f.stats["ms"])
                if tol == tt:
                    reused[t] = f.stats["images_reused"]
                    if rnd == 0:
                        worst = min(worst, psnr(black_rgb(f), black_rgb(r[tol].render_reference(t))))
    speedup = [best[0.0][t] / best[tt][t] for t in range(steps)]
    core_speedup = [core[0.0][t] / core[tt][t] for t in range(steps)]
    return {"shape": list(data.shape), "size": size, "temporal_tol": tt, "rounds": rounds, "leaves": tree.summary()["leaves"],
            "ms_tt0": best[0.0], "ms": best[tt], "core_ms_tt0": core[0.0], "core_ms": core[tt], "images_reused": reused,
            "mean_speedup": statistics.mean(speedup[1:]), "core_mean_speedup": statistics.mean(core_speedup[1:]),
            "total_speedup": sum(best[0.0][1:]) / sum(best[tt][1:]), "worst_psnr": worst}


def part_reuse(quick: bool) -> dict:
    out = {}
    shock = tspvol.datasets.shock_wave(**({"nx": 128, "ny": 32, "nz": 32, "steps": 8} if quick else {}))
    out["shock_wave"] = reuse(shock, 300, 0.01, 1 if quick else 3)
    if SHOCK_BUBBLE.exists():
        out["shock_bubble"] = reuse(np.load(SHOCK_BUBBLE), 300, 0.01, 1 if quick else 3)
    else:
        out["shock_bubble"] = None
    return out


def run(quick: bool, only=PARTS) -> dict:
    results: dict = {"quick": quick, "threads": THREADS, "load_start": os.getloadavg()[0], "seconds": {}}
    with tempfile.TemporaryDirectory(prefix="tspvol-speed-") as tmp:
        work = Path(tmp)
        for part in only:
            log(f"speed: {part}")
            started = time.perf_counter()
            if part == "sparse":
                results[part] = part_sparse(quick, work, shaded=False)
            elif part == "shaded":
                results[part] = part_sparse(quick, work, shaded=True)
            elif part == "dense":
                results[part] = part_dense(quick, work)
            elif part == "large":
                results[part] = part_large(quick, work)
            elif part == "reuse":
                results[part] = part_reuse(quick)
            results["seconds"][part] = time.perf_counter() - started
    results["load_end"] = os.getloadavg()[0]
    return results


# ----------------------------------------------------------------------------- the report
def _db(x) -> str:
    return "inf" if x is None or (isinstance(x, float) and math.isinf(x)) or x == "inf" else f"{x:.1f}"


def _pair(d: dict, goal: float) -> list[str]:
    t = d["tspvol"]
    lines = [f"| tspvol `Renderer.render`, tolerance 0 | {t['ms']:.0f} | {t['cpu_ms']:.0f} | 1.00 | "
             f"{_db(t['error']['psnr'])} ({t['error']['max_abs']:.1e}) |"]
    if d.get("vtk"):
        v = d["vtk"]
        lines.append(f"| VTK vtkFixedPointVolumeRayCastMapper | {v['ms']:.0f} | {v['cpu_ms']:.0f} | {d['ratio']:.2f} | "
                     f"{_db(v['error']['psnr'])} |")
        verdict = "met" if d["ratio"] >= goal else "not met"
        lines.append("")
        lines.append(f"VTK / tspvol: **{d['ratio']:.2f}x** (goal {goal:g}x: {verdict}).")
    else:
        lines.append(f"| VTK | - | - | - | {d.get('vtk_missing')} |")
    return lines


def markdown(results: dict) -> str:
    head = "| renderer | ms per frame (median) | CPU ms | its time / tspvol's | PSNR dB against the reference (max abs) |"
    rule = "|---|---|---|---|---|"
    out = ["## Speed where scientists look", "",
           f"tspvol against VTK's fixed-point CPU ray caster, {results['threads']} threads each, renderers taking turns "
           "frame by frame with a new camera per frame (medians); image error against tspvol's reference renderer "
           f"(RGB over black). Load average {results['load_start']:.1f} at the start, {results['load_end']:.1f} at the end.", ""]
    if "sparse" in results:
        d = results["sparse"]
        out += [f"**Sparse frame**: the smooth field's structure ((f - 0.5) / 3)^4, {d['shape'][-1]}^3, {d['size']} x "
                f"{d['size']}, orthographic, sample distance 1 voxel, opacity zero over the lowest fifth of the range, "
                f"then linear to 0.1 per voxel; {100 * d['coverage']['alpha_above_1_255']:.0f}% of the image has alpha above "
                f"1/255, {100 * d['coverage']['alpha_above_half']:.0f}% above 1/2; tspvol interpolated "
                f"{d['tspvol']['samples'] / 1e6:.1f} M samples and skipped {d['tspvol']['samples_skipped'] / 1e6:.1f} M.", "",
                head, rule, *_pair(d, 6.0), ""]
    if "shaded" in results:
        d = results["shaded"]
        out += ["**Shaded frame**: the same with Blinn-Phong shading (ambient 0.3, diffuse 0.7, specular 0.25, power 24) "
                "in both.", "", head, rule, *_pair(d, 8.0), ""]
        dr = d["dense_rates"]
        out += [f"On the dense frame tspvol takes {dr['shaded_msps_per_core']:.1f} M samples/s per core shaded and "
                f"{dr['unshaded_msps_per_core']:.1f} unshaded: **{100 * dr['shaded_over_unshaded']:.0f}%** (goal 70%).", ""]
    if "dense" in results:
        d = results["dense"]
        out += [f"**Dense frame** (BENCHMARKS.md's: shear_flow {d['shape'][-1]}^3, {d['size']} x {d['size']}, step 0.5):",
                "", head, rule, *_pair(d, 4.0), "",
                f"tspvol: **{d['tspvol']['msps_per_core']:.1f} M samples/s per core** on {results['threads']} threads "
                f"(goal 130), {d['one_thread']['msps']:.1f} on one.", ""]
    if "large" in results:
        d = results["large"]
        out += [f"**A {d['shape'][-1]}^3 step** at {d['size']} x {d['size']}, perspective (fov {d['fov']:g}), shaded, the "
                f"sparse transfer function, tspvol reading a store in a process of its own (memory budget "
                f"{d['memory_budget_mb']:.0f} MiB; first frame, paging every brick in, {d['first_frame_ms']:.0f} ms):", "",
                head, rule, *_pair(d, 8.0), "",
                f"tspvol's peak resident memory {d['tspvol']['peak_rss_mb']:.0f} MiB: **{d['peak_over_padded']:.2f}** times "
                f"the step's padded bricks ({d['padded_mb']:.0f} MiB; goal at most 1.5), {d['peak_over_raw']:.2f} times its "
                f"raw voxels ({d['raw_mb']:.0f} MiB).", ""]
    if "reuse" in results:
        out += ["**Reused frames**: every step at temporal tolerance 0.01 against tolerance 0 (brick 16, metric cov, "
                "300 x 300), both with warm caches, in turns, per step the best of three rounds:", "",
                "| series | leaves | mean speed-up, steps 1 on (wall) | (core ms) | whole series | worst frame dB |",
                "|---|---|---|---|---|---|"]
        for name, d in results["reuse"].items():
            if d is None:
                out.append(f"| {name} | - | not cached (make bench-data) | | | |")
                continue
            out.append(f"| {name} {d['shape']} | {d['leaves']} | **{d['mean_speedup']:.2f}x** | {d['core_mean_speedup']:.2f}x | "
                       f"{d['total_speedup']:.2f}x | {_db(d['worst_psnr'])} |")
        out.append("")
    return "\n".join(out)


def jsonable(x):
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--worker":
        tspvol_worker_main(sys.argv[2])
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, a smoke run")
    ap.add_argument("--only", default=",".join(PARTS), help=f"parts to run, of {','.join(PARTS)}")
    ap.add_argument("--json", type=Path, default=None, help="where to write the results")
    args = ap.parse_args()
    only = [p for p in args.only.split(",") if p]
    unknown = set(only) - set(PARTS)
    if unknown:
        ap.error(f"unknown parts {sorted(unknown)}")
    results = run(args.quick, only)
    if args.json:
        args.json.write_text(json.dumps(jsonable(results), indent=1))
    print(markdown(results))


if __name__ == "__main__":
    main()
