"""tspvol beside other volume renderers, on the same volume, transfer function, image size,
camera and sample distance, in one run.

Two comparisons:

- one step of a 256^3 field at 512 x 512, several cameras half a degree apart so that nobody
  reuses an image: ms per frame (median), against tspvol's reference renderer and
  ``Renderer.render`` at tolerance 0;
- the built-in shock animation at 512 x 512, a fixed camera: a peer renders every frame from
  scratch, tspvol's TSP renderer reuses partial images over time.

Each peer runs in a process of its own (``peer_worker.py``) and is asked for one frame at a
time: the renderers take turns frame by frame (the order rotating), so that a change in the
machine's load touches them all alike. Every frame's wall time and process CPU time are kept.
A peer that is not installed, or that fails, is reported as such and the rest goes on.
"""

from __future__ import annotations

import ctypes.util
import importlib.util
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import tspvol
from tspvol.quality import over_black

import ceiling
from process import JsonLinesProcess, ProcessFailed
from common import (RESULTS, ROOT, STEP, Look, camera, camera_json, cpu_count, load_average, look_for, median,
                    msps_per_core, quality, renderer, rotated, save_png, take_turns)

WORKER = Path(__file__).resolve().parent / "peer_worker.py"
PEERS = {
    "vtk_cpu": "VTK vtkFixedPointVolumeRayCastMapper (CPU)",
    "vtk_gpu": "VTK vtkGPUVolumeRayCastMapper (software OpenGL)",
    "yt": "yt volume rendering (plane-parallel lens)",
}
SIZE = 512
PEER_TIMEOUT_S = 300  # for one frame, or for a peer to start


def opengl_window() -> str | None:
    """The off-screen VTK window class this machine can run: OSMesa, else EGL."""
    if os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"):
        return os.environ["VTK_DEFAULT_OPENGL_WINDOW"]
    if ctypes.util.find_library("OSMesa"):
        return "vtkOSOpenGLRenderWindow"
    if ctypes.util.find_library("EGL"):
        return "vtkEGLRenderWindow"
    return None


def unavailable(name: str) -> str | None:
    """Why a peer cannot run here, or None."""
    module = "yt" if name == "yt" else "vtkmodules"
    if importlib.util.find_spec(module) is None:
        return f"{'yt' if name == 'yt' else 'vtk'} is not installed (make bench-peers)"
    if name != "yt" and opengl_window() is None:
        return "no off-screen OpenGL (libOSMesa or libEGL; make bench-peers)"
    return None


def vtk_env() -> dict[str, str]:
    """What a VTK process needs in its environment: the off-screen window this machine runs."""
    window = opengl_window()
    return {"VTK_DEFAULT_OPENGL_WINDOW": window} if window else {}


class Peer:
    """A peer renderer's process, asked for one frame at a time; once it fails, it answers None
    and keeps the error."""

    def __init__(self, name: str, data_path: Path, look: Look, size: int, work: Path):
        self.name = name
        self.error: str | None = None
        spec_path = work / f"{name}.json"
        spec_path.write_text(json.dumps({"renderer": name, "data": str(data_path), "width": size, "height": size,
                                         "look": look.to_json(), "step": STEP}))
        self.process = JsonLinesProcess([str(WORKER), str(spec_path)], work, name, PEER_TIMEOUT_S, vtk_env())

    def ask(self, request: dict) -> dict | None:
        """The answer, or None once the peer has failed (its error kept)."""
        if self.error:
            return None
        try:
            return self.process.ask(request)
        except (ProcessFailed, OSError) as e:
            self.error = str(e)
            self.process.close()
            return None

    def finish(self) -> dict:
        info = self.ask({"finish": True}) or {}
        self.process.close()
        return info


def start_peers(data_path: Path, look: Look, size: int, work: Path, only) -> tuple[dict, dict]:
    """(running peers, errors of those that are not)."""
    running, errors = {}, {}
    for name in PEERS:
        why = "skipped (--quick or --no-peers)" if only is not None and name not in only else unavailable(name)
        if why is None:
            try:
                running[name] = Peer(name, data_path, look, size, work)
            except (ProcessFailed, OSError) as e:
                why = str(e)
        if why is not None:
            errors[name] = {"ok": False, "error": why}
    return running, errors


def timed(fn) -> tuple[float, float, object]:
    """(wall ms, process CPU ms, result) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3, out


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def montage(entries: list[tuple[str, Path]], path: Path, title: str) -> str:
    """The images side by side with their renderers' names, for the eye."""
    import imageio.v3 as iio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = [(label, p) for label, p in entries if p.exists()]
    fig, axes = plt.subplots(1, len(entries), figsize=(3.2 * len(entries), 3.6), squeeze=False)
    for ax, (label, p) in zip(axes[0], entries):
        ax.imshow(iio.imread(p))
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100, facecolor="white")
    plt.close(fig)
    return _rel(path)


def _finish_peers(running: dict, errors: dict, log: dict, keep: dict, reference: dict[str, np.ndarray], tag: str) -> dict:
    """Each peer's report: times of its counted frames, threads, and its kept images saved as
    PNG beside ours with their error against tspvol's reference image of the same frame."""
    out = dict(errors)
    for name, peer in running.items():
        info = peer.finish()
        if peer.error:
            out[name] = {"ok": False, "error": peer.error}
            print(f"  {tag} {name}: {peer.error}", file=sys.stderr)
            continue
        frames = log[name]
        ms = [f["ms"] for f in frames]
        report = {"ok": True, **info, "ms": median(ms), "mean_ms": float(np.mean(ms)),
                  "cpu_ms": median([f["cpu_ms"] for f in frames]), "mean_cpu_ms": float(np.mean([f["cpu_ms"] for f in frames])),
                  "frames_timed": len(frames), "frames": frames, "images": {}}
        for key, path in keep.items():
            npy = Path(str(path).format(name=name))
            if npy.exists():
                rgb = np.load(npy)
                png = RESULTS / "peers" / f"{tag}_{key}_{name}.png"
                save_png(png, rgb)
                report["images"][key] = {"png": _rel(png), **quality(rgb, reference[key])}
        out[name] = report
        print(f"  {tag} {name}: {report['ms']:.0f} ms/frame", file=sys.stderr)
    return out


# ----------------------------------------------------------------------------- one step, 256^3
def single_volume(n: int, size: int, repeats: int, work: Path, only=None) -> dict:
    """One step of ``shear_flow(n)``; frames at azimuths 25, 25.5, ... so that no renderer reuses
    an image, after a first frame at azimuth 24 for set-up (brick paging, TF tables, shader
    compilation, min-max volumes, brick trees) that is not counted. Also timed in the same
    rounds: tspvol on one thread, and the plain C ray march of ``ceiling.py``."""
    data = tspvol.datasets.shear_flow(n=n, steps=1)
    tree = tspvol.build(data, progress=False)
    look = look_for(tree)
    azimuths = [25.0 + 0.5 * k for k in range(repeats)]
    cams = [camera(tree, azimuth=24.0)] + [camera(tree, azimuth=a) for a in azimuths]
    lo = look.opacity[0][0]
    out: dict = {"dataset": f"shear_flow(n={n}, steps=1)", "shape": list(data.shape), "size": size, "azimuths": azimuths,
                 "warmup_azimuth": 24.0, "value_range": list(tree.value_range),
                 "visible_fraction": float(np.mean(data[0] > lo)), "load_before": load_average()}

    data_path = work / "volume.npy"
    np.save(data_path, data)
    running, errors = start_peers(data_path, look, size, work, only)

    parallel = renderer(tree, size, cams[0])
    serial = renderer(tree, size, cams[0], threads=1)
    log: dict[str, list] = {}
    kept: dict[str, object] = {}

    def tspvol_task(name, r, reference):
        def task(i):
            r.camera = cams[i]  # a new camera drops every reusable image
            ms, cpu, frame = timed(lambda: r.render_reference(0) if reference else r.render(0))
            if i:
                log.setdefault(name, []).append({"ms": ms, "cpu_ms": cpu, "samples": frame.stats["samples"],
                                                 "images_reused": frame.stats["images_reused"]})
            if i == 1:
                kept[name] = frame
        return task

    def march_task(name, build, threads):
        def task(i):
            if i == 0:
                return  # nothing to set up
            m = ceiling.march(data[0], look, cams[i], size, STEP, threads, 1, build=build)
            if m is None:
                return
            log.setdefault(name, []).append({"ms": m["ms"], "cpu_ms": None, "samples": m["samples"],
                                             "compile": m["compile"]})
            if i == 1:
                kept[name] = m["image"]
        return task

    def peer_task(name, peer):
        def task(i):
            keep = str(work / f"base_{name}.npy") if i == 1 else None
            answer = peer.ask({"t": 0, "camera": camera_json(cams[i]), "keep": keep})
            if answer is not None and i:
                log.setdefault(name, []).append(answer)
        return task

    tasks = {"tspvol_reference": tspvol_task("tspvol_reference", parallel, True),
             "tspvol_render": tspvol_task("tspvol_render", parallel, False),
             "tspvol_reference_1thread": tspvol_task("tspvol_reference_1thread", serial, True),
             "tspvol_render_1thread": tspvol_task("tspvol_render_1thread", serial, False)}
    for build in ceiling.BUILDS:
        if ceiling.kernels(build) is not None:
            for threads in sorted({1, cpu_count()}):
                tasks[f"march_{build}_{threads}"] = march_task(f"march_{build}_{threads}", build, threads)
    tasks.update({name: peer_task(name, peer) for name, peer in running.items()})
    take_turns(tasks, len(cams))

    tag = f"volume{n}"
    reference = {"base": over_black(kept["tspvol_reference"])}
    pngs = {"reference": RESULTS / "peers" / f"{tag}_base_tspvol_reference.png",
            "render": RESULTS / "peers" / f"{tag}_base_tspvol_render.png"}
    save_png(pngs["reference"], reference["base"])
    save_png(pngs["render"], over_black(kept["tspvol_render"]))
    out["images"] = {k: _rel(v) for k, v in pngs.items()}

    def summary(name, threads):
        frames = log[name]
        ms = median([f["ms"] for f in frames])
        cpu = [f["cpu_ms"] for f in frames if f["cpu_ms"] is not None]
        samples = frames[0]["samples"]
        return {"ms": ms, "cpu_ms": median(cpu) if cpu else None, "threads": threads, "samples": samples,
                "msps_per_thread": msps_per_core(samples, ms, threads), "frames": frames}

    out["tspvol_reference"] = summary("tspvol_reference", parallel.threads)
    out["tspvol_render"] = {**summary("tspvol_render", parallel.threads),
                            **quality(over_black(kept["tspvol_render"]), reference["base"]),
                            "images_reused": sum(f["images_reused"] for f in log["tspvol_render"])}
    out["tspvol_reference_1thread"] = summary("tspvol_reference_1thread", 1)
    out["tspvol_render_1thread"] = summary("tspvol_render_1thread", 1)
    out["march"] = [{**summary(name, int(name.split("_")[2])), "build": name.split("_")[1],
                     "compile": log[name][0]["compile"], **quality(kept[name][..., :3], reference["base"])}
                    for name in tasks if name.startswith("march_")]

    out["peers"] = _finish_peers(running, errors, log, {"base": work / "base_{name}.npy"}, reference, tag)
    out["montage"] = montage([("tspvol reference", pngs["reference"]), ("tspvol render, tol 0", pngs["render"])]
                             + [(name, ROOT / p["images"]["base"]["png"]) for name, p in out["peers"].items()
                                if p.get("images", {}).get("base")],
                             RESULTS / "peers" / f"{tag}_montage.png", f"{out['dataset']}, {size} x {size}, azimuth {azimuths[0]:g}")
    out["load_after"] = load_average()
    return out


# ----------------------------------------------------------------------------- the shock animation
def animation(size: int, steps_stride: int, temporal_tol: float, work: Path, quick: bool, only=None) -> dict:
    """The built-in shock (paper size unless quick), one camera. tspvol renders every step
    three ways, each with a fresh renderer stepping through time: reference, TSP at tolerance
    0, TSP at the paper's temporal tolerance. Peers keep nothing between steps, so their time
    per frame does not depend on which: they render every ``steps_stride``-th step (and the
    middle one, whose images are kept), after an uncounted frame of another step. All take
    turns step by step."""
    data = tspvol.datasets.shock_wave(**({"nx": 128, "ny": 32, "nz": 32, "steps": 8} if quick else {}))
    tree = tspvol.build(data, metric="cov", progress=False)
    look = look_for(tree)
    cam = camera(tree)
    steps = tree.steps
    keep_t = steps // 2
    timed_steps = sorted(set(range(0, steps, steps_stride)) | {keep_t})
    warm_t = next((t for t in range(steps) if t not in timed_steps), timed_steps[-1])
    out: dict = {"dataset": "shock_wave()" if not quick else "shock_wave(128x32x32, 8 steps)", "shape": list(data.shape),
                 "size": size, "temporal_tol": temporal_tol, "metric": "cov", "peer_steps": timed_steps, "keep_t": keep_t,
                 "load_before": load_average()}

    data_path = work / "shock.npy"
    np.save(data_path, data)
    running, errors = start_peers(data_path, look, size, work, only)
    for peer in running.values():
        peer.ask({"t": warm_t, "camera": camera_json(cam)})

    runs = {"tspvol_reference": (renderer(tree, size, cam), None),
            "tspvol_render_tt0": (renderer(tree, size, cam), 0.0),
            "tspvol_render": (renderer(tree, size, cam), temporal_tol)}
    log: dict[str, list] = {name: [] for name in list(runs) + list(running)}
    frames: dict[str, dict] = {name: {} for name in runs}
    for t in range(steps):
        order = list(runs) + (list(running) if t in timed_steps else [])
        for name in rotated(order, t):
            if name in runs:
                r, tt = runs[name]
                ms, cpu, f = timed(lambda: r.render_reference(t) if tt is None else r.render(t, 0.0, tt))
                log[name].append({"t": t, "ms": ms, "cpu_ms": cpu, "images_reused": f.stats["images_reused"]})
                frames[name][t] = over_black(f)
            else:
                keep = str(work / f"shock_{name}.npy") if t == keep_t else None
                answer = running[name].ask({"t": t, "camera": camera_json(cam), "keep": keep})
                if answer is not None:
                    log[name].append({"t": t, **answer})

    references = frames["tspvol_reference"]
    for name, (r, tt) in runs.items():
        entries = log[name]
        d = {"ms_per_step": [e["ms"] for e in entries], "mean_ms": float(np.mean([e["ms"] for e in entries])),
             "mean_cpu_ms": float(np.mean([e["cpu_ms"] for e in entries])), "threads": r.threads,
             "images_reused": sum(e["images_reused"] for e in entries)}
        if tt is not None:
            q = [quality(frames[name][t], references[t]) for t in range(steps)]
            psnrs = [x["psnr"] for x in q]
            d.update(temporal_tol=tt, min_psnr=float(min(psnrs)), median_psnr=median(psnrs), psnr_per_step=psnrs,
                     min_ssim=float(min(x["ssim"] for x in q)))
        out[name] = d

    tag = "quick_shock" if quick else "shock"  # a smoke run never overwrites the images BENCHMARKS.md shows
    reference_png = RESULTS / "peers" / f"{tag}_t{keep_t}_tspvol_reference.png"
    render_png = RESULTS / "peers" / f"{tag}_t{keep_t}_tspvol_render_tt{temporal_tol:g}.png"
    save_png(reference_png, references[keep_t])
    save_png(render_png, frames["tspvol_render"][keep_t])
    out["images"] = {"reference": _rel(reference_png), "render": _rel(render_png)}
    out["peers"] = _finish_peers(running, errors, log, {f"t{keep_t}": work / "shock_{name}.npy"},
                                 {f"t{keep_t}": references[keep_t]}, tag)
    out["montage"] = montage([("tspvol reference", reference_png), (f"tspvol render, tt {temporal_tol:g}", render_png)]
                             + [(name, ROOT / p["images"][f"t{keep_t}"]["png"]) for name, p in out["peers"].items()
                                if p.get("images", {}).get(f"t{keep_t}")],
                             RESULTS / "peers" / f"{tag}_montage.png", f"{out['dataset']}, step {keep_t}, {size} x {size}")
    out["load_after"] = load_average()
    return out


def run(quick: bool, only=None) -> dict:
    """Both comparisons; ``quick`` uses a 64^3 volume, the small shock, 256 x 256 and no peers."""
    with tempfile.TemporaryDirectory(prefix="tspvol-peers-") as tmp:
        work = Path(tmp)
        if quick:
            return {"single": single_volume(64, 256, 3, work, only=()), "animation": animation(256, 1, 0.01, work, True, only=())}
        return {"single": single_volume(256, SIZE, 5, work, only), "animation": animation(SIZE, 3, 0.01, work, False, only)}
