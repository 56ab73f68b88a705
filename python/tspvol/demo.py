"""The demo: the paper's shock-wave experiments (Tables 2, 3 and 6) repeated on the synthetic
shock wave, with image quality measured against the reference renderer.

``run(out_dir)`` builds the tree, renders the animation at temporal tolerance 0 and 0.01 and
with the reference renderer, renders two steps at the paper's four spatial tolerances, and
writes the frames, a side-by-side MP4 and ``report.md`` / ``report.json``.
"""

from __future__ import annotations

import datetime
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, datasets, machine, quality
from .annotate import text_strip
from .camera import Camera
from .errors import InputTypeError, ParameterError
from .movie import write_movie
from .render import Frame, Renderer
from .settings import RenderSettings
from .transfer import TransferFunction
from .tree import Tree, build

__all__ = ["run", "locations", "PAPER", "SPATIAL_TOLERANCES", "TEMPORAL_TOLERANCE"]

#: The paper's shock-wave figures (SGI Onyx2, 195 MHz R10000, 300 x 300 images).
PAPER = {
    "table2": {"tree_mb": 18.3, "tree_percent_of_data": 7.3, "build_s": 116.0, "brick": 16},
    "table3": {"spatial_tol": [0.0, 0.01, 0.05, 0.08], "seconds": [7.32, 2.45, 2.35, 1.99],
               "speedup": [1.0, 2.99, 3.11, 3.67]},
    "table6": {"step": [0, 7, 14, 21, 28], "seconds": [7.87, 1.66, 1.15, 1.14, 1.21],
               "speedup": [1.0, 4.74, 6.84, 6.90, 6.50]},
}
SPATIAL_TOLERANCES = (0.0, 0.01, 0.05, 0.08)
TEMPORAL_TOLERANCE = 0.01
METRIC = "cov"  # the paper's coefficient of variation, so that tolerances mean what they meant there

# A three-quarter view from above the +z side: the shock's long x axis runs across the image
# and the top face shows the rippled interface. Orthographic, as the paper's figures.
CAMERA = {"azimuth": 25.0, "elevation": 20.0, "zoom": 1.0, "fov": None}
SAMPLE_STEP = 0.5
# Light gas (about 1.0) is transparent, so that the interface and the shocked gas behind the
# front stand out; the alpha at the top (per unit length) keeps the thickest rays below ~90%
# opacity, so the image stays semi-transparent and colour differences stay readable.
OPACITY = ((1.05, 0.0), (3.8, 0.03))
COLOR_RANGE = (1.0, 3.8)
COLORMAP = "viridis"
# Timed renders are repeated and the fastest kept: one render takes tens of milliseconds, where
# scheduling noise on a shared machine is visible, and noise only ever adds time. A spatial
# render repeats from an empty cache; an animation repeats as a whole with fresh renderers.
SPATIAL_REPEATS = 3
ANIMATION_REPEATS = 2
MOVIE_FPS = 10
MIN_IMAGE_SIZE = 16
MOVIE_LABEL_HEIGHT = 24


@dataclass(frozen=True)
class DemoSize:
    nx: int
    ny: int
    nz: int
    steps: int
    brick: int


PAPER_SIZE = DemoSize(nx=512, ny=64, nz=64, steps=30, brick=32)
QUICK_SIZE = DemoSize(nx=128, ny=32, nz=32, steps=8, brick=16)


def transfer_function() -> TransferFunction:
    return TransferFunction(COLORMAP, OPACITY, range=COLOR_RANGE)


# ----------------------------------------------------------------------------- the run
def run(out_dir, width: int = 300, height: int = 300, quick: bool = False, progress: bool = True) -> dict:
    """Runs the demo into ``out_dir`` and returns the report (the content of report.json)."""
    started = time.perf_counter()
    _check_image_size(width, height)
    out = Path(out_dir)
    size = QUICK_SIZE if quick else PAPER_SIZE
    timings: dict[str, float] = {}

    clock = time.perf_counter()
    data = datasets.shock_wave(nx=size.nx, ny=size.ny, nz=size.nz, steps=size.steps)
    timings["generate_s"] = time.perf_counter() - clock

    clock = time.perf_counter()
    tree = build(data, brick=size.brick, metric=METRIC, progress=progress)
    build_s = time.perf_counter() - clock
    timings["build_s"] = build_s
    del data  # not needed after the build; frees the memory for the renderers

    threads = machine.usable_cores()
    scene = _Scene(tree, width, height, threads)
    dirs = _make_dirs(out)
    middle = tree.steps // 2
    spatial_steps = [0] if middle == 0 else [0, middle]
    total_frames = (tree.steps * (3 + 2 * (ANIMATION_REPEATS - 1))
                    + len(spatial_steps) * len(SPATIAL_TOLERANCES) * SPATIAL_REPEATS)
    bar = _progress_bar(total_frames, progress)
    try:
        animation = _render_animation(scene, dirs, bar, timings)
        spatial = _render_spatial(scene, spatial_steps, animation["reference_rgb"], dirs, bar, timings)
    finally:
        bar.close()

    clock = time.perf_counter()
    movie = out / "tt0.01_vs_tt0.mp4"
    _write_movie(movie, animation["movie_left"], animation["movie_right"])
    timings["write_mp4_s"] = time.perf_counter() - clock

    report = _report(tree, scene, size, quick, build_s, animation["rows"], spatial, animation["reference_stats"])
    report["files"] = _files(out, dirs, movie)
    timings["total_s"] = time.perf_counter() - started
    report["timings_s"] = {k: round(v, 3) for k, v in timings.items()}
    _write_reports(out, report)
    return report


def _check_image_size(width: int, height: int) -> None:
    for what, n in (("width", width), ("height", height)):
        if isinstance(n, bool) or not isinstance(n, int):
            raise InputTypeError(f"demo {what} must be an integer number of pixels, got {n!r}")
        if n < MIN_IMAGE_SIZE:
            # SSIM compares 7 x 7 windows; smaller images have no meaningful score.
            raise ParameterError(f"demo {what} must be at least {MIN_IMAGE_SIZE} pixels, got {n}")


class _Scene:
    """The fixed view of the demo: one settings value that every renderer made from it has."""

    def __init__(self, tree: Tree, width: int, height: int, threads: int):
        self.tree = tree
        self.threads = threads
        self.settings = RenderSettings(width, height, camera=Camera.orbit(tree, **CAMERA),
                                       transfer_function=transfer_function(), step=SAMPLE_STEP)

    def renderer(self) -> Renderer:
        """A fresh renderer (empty cache) so that each timed series starts cold."""
        return Renderer(self.tree, self.settings, threads=self.threads)


def _make_dirs(out: Path) -> dict[str, Path]:
    dirs = {
        "tt0": out / "frames" / "tt0",
        "tt": out / "frames" / f"tt{TEMPORAL_TOLERANCE:g}",
        "reference": out / "frames" / "reference",
        "spatial": out / "frames" / "spatial",
    }
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    return dirs


def _progress_bar(total: int, enabled: bool):
    from tqdm.auto import tqdm

    from .tree import progress_pace

    return tqdm(total=total, desc="rendering frames", unit="frame", file=sys.stderr, disable=not enabled, leave=False,
                **progress_pace())


def _render_animation(scene: _Scene, dirs: dict[str, Path], bar, timings: dict[str, float]) -> dict[str, Any]:
    """Every step with the reference renderer and at tt = 0 and tt = 0.01 (ts = 0).

    The renderers advance together, step by step, taking turns in an order that rotates from
    step to step (no series always goes first), so that the series see the same machine
    conditions at each step; each keeps its own cache. The first pass writes the frames; the
    others only time the TSP series again."""
    reference, exact, fast = scene.renderer(), scene.renderer(), scene.renderer()
    series = {"reference": lambda t: reference.render_reference(t), "tt0": lambda t: exact.render(t, 0.0, 0.0),
              "tt": lambda t: fast.render(t, 0.0, TEMPORAL_TOLERANCE)}
    rows, reference_rgb, reference_stats = [], {}, []
    left, right = [], []
    for t in range(scene.tree.steps):
        frames = {key: series[key](t) for key in _rotated(list(series), t)}
        ref, f0, f1 = frames["reference"], frames["tt0"], frames["tt"]
        bar.update(3)

        clock = time.perf_counter()
        name = f"step_{t:03d}.png"
        for frame, key in ((ref, "reference"), (f0, "tt0"), (f1, "tt")):
            frame.save(dirs[key] / name)
        timings["write_png_s"] = timings.get("write_png_s", 0.0) + time.perf_counter() - clock

        clock = time.perf_counter()
        ref_rgb = black_rgb(ref)
        if t == 0 or t == scene.tree.steps // 2:
            reference_rgb[t] = ref_rgb
        q0 = image_quality(f0, ref_rgb)
        q1 = image_quality(f1, ref_rgb)
        timings["metrics_s"] = timings.get("metrics_s", 0.0) + time.perf_counter() - clock

        rows.append(_table6_row(t, f0, f1, q0, q1))
        reference_stats.append(ref.stats)
        left.append(f1.to_uint8((0, 0, 0)))
        right.append(f0.to_uint8((0, 0, 0)))
    render_s = sum(r["ms_tt0"] + r["ms_tt001"] + s["ms"] for r, s in zip(rows, reference_stats)) / 1e3
    for _ in range(ANIMATION_REPEATS - 1):
        render_s += _time_animation_again(scene, rows, bar)
    for row in rows:
        _round_times(row)
    timings["render_animation_s"] = render_s
    return {"rows": rows, "reference_rgb": reference_rgb, "reference_stats": reference_stats,
            "movie_left": left, "movie_right": right}


def _time_animation_again(scene: _Scene, rows: list[dict], bar) -> float:
    """Both TSP series once more from fresh renderers, keeping each step's fastest time;
    returns the seconds spent rendering."""
    exact, fast = scene.renderer(), scene.renderer()
    spent = 0.0
    for row in rows:
        t = row["step"]
        series = {"tt0": lambda: exact.render(t, 0.0, 0.0), "tt": lambda: fast.render(t, 0.0, TEMPORAL_TOLERANCE)}
        ms = {key: series[key]().stats["ms"] for key in _rotated(list(series), t + 1)}
        ms0, ms1 = ms["tt0"], ms["tt"]
        bar.update(2)
        row["ms_tt0"] = min(row["ms_tt0"], ms0)
        row["ms_tt001"] = min(row["ms_tt001"], ms1)
        spent += (ms0 + ms1) / 1e3
    return spent


def _rotated(keys: list, k: int) -> list:
    """``keys`` starting at the ``k``-th (modulo their number): the order renderers take turns
    in at step ``k``."""
    k %= len(keys)
    return keys[k:] + keys[:k]


def _round_times(row: dict) -> None:
    row["ms_tt0"], row["ms_tt001"] = round(row["ms_tt0"], 3), round(row["ms_tt001"], 3)
    # From the rounded times, so that the file is consistent with itself.
    row["speedup"] = _ratio(row["ms_tt0"], row["ms_tt001"])


def _ratio(a: float, b: float):
    """a / b to three decimals, None if b rounded to 0 ms (JSON has no infinity)."""
    return round(a / b, 3) if b > 0 else None


def _table6_row(t: int, exact: Frame, fast: Frame, q_exact, q_fast) -> dict[str, Any]:
    s = fast.stats
    return {
        "step": t,
        "ms_tt0": exact.stats["ms"],
        "ms_tt001": s["ms"],
        "speedup": None,  # set by _round_times once every pass is timed
        "images_reused": s["images_reused"],
        "images_rendered": s["images_rendered"],
        "bricks_loaded": s["bricks_loaded"],
        "items_data": s["items_data"],
        "items_mean": s["items_mean"],
        "items_skipped": s["items_skipped"],
        "psnr_db": _json_psnr(q_fast[0]),
        "ssim": round(q_fast[1], 6),
        "psnr_tt0_db": _json_psnr(q_exact[0]),
        "ssim_tt0": round(q_exact[1], 6),
        "paper_speedup": _paper_table6_speedup(t),
    }


def _paper_table6_speedup(t: int):
    paper = PAPER["table6"]
    return paper["speedup"][paper["step"].index(t)] if t in paper["step"] else None


def _render_spatial(scene: _Scene, steps: list[int], reference_rgb: dict, dirs, bar, timings) -> list[dict]:
    """Steps 0 and T // 2 at the paper's spatial tolerances (tt = 0), each timed from an empty
    cache so that no tolerance profits from partial images another one left behind."""
    rows = []
    render_s = 0.0
    for t in steps:
        renderer = scene.renderer()
        baseline_ms = None
        for ts in SPATIAL_TOLERANCES:
            frames = []
            for _ in range(SPATIAL_REPEATS):
                renderer.clear_cache()
                frames.append(renderer.render(t, ts, 0.0))
                bar.update(1)
            render_s += sum(f.stats["ms"] for f in frames) / 1e3
            frame = frames[-1]
            ms = round(min(f.stats["ms"] for f in frames), 3)
            baseline_ms = ms if ts == 0.0 else baseline_ms
            frame.save(dirs["spatial"] / f"ts_{ts:g}_step_{t:03d}.png")
            clock = time.perf_counter()
            psnr, ssim = image_quality(frame, reference_rgb[t])
            timings["metrics_s"] = timings.get("metrics_s", 0.0) + time.perf_counter() - clock
            rows.append({
                "step": t,
                "spatial_tol": ts,
                "ms": ms,
                "speedup": _ratio(baseline_ms, ms),
                "psnr_db": _json_psnr(psnr),
                "ssim": round(ssim, 6),
                "items_mean": frame.stats["items_mean"],
                "items_data": frame.stats["items_data"],
                "items_skipped": frame.stats["items_skipped"],
                "paper_speedup": PAPER["table3"]["speedup"][SPATIAL_TOLERANCES.index(ts)],
            })
    timings["render_spatial_s"] = render_s
    return rows


# ----------------------------------------------------------------------------- image quality
#: The frame over black as float RGB in [0, 1], the image the metrics compare.
black_rgb = quality.over_black


def image_quality(frame: Frame, reference_rgb: np.ndarray) -> tuple[float, float]:
    """(PSNR in dB, SSIM) of ``frame`` against the reference image (:mod:`tspvol.quality`);
    PSNR is inf when identical."""
    rgb = black_rgb(frame)
    return quality.psnr(reference_rgb, rgb), quality.ssim(reference_rgb, rgb)


def _json_psnr(psnr: float):
    """JSON has no infinity: identical images are written as the string "inf" (float("inf")
    reads it back)."""
    return "inf" if math.isinf(psnr) else round(psnr, 3)


def psnr_text(psnr) -> str:
    """A PSNR as written in report.json, for reading: one decimal, or inf."""
    return "inf" if psnr == "inf" else f"{psnr:.1f}"


def ratio_text(ratio) -> str:
    """A speed-up as written in report.json, for reading; n/a where a time rounded to 0."""
    return "n/a" if ratio is None else f"{ratio:.2f}"


# ----------------------------------------------------------------------------- the movie
def _write_movie(path: Path, left: list[np.ndarray], right: list[np.ndarray]) -> None:
    """tt = 0.01 (left) beside tt = 0 (right), under a label strip, at MOVIE_FPS."""
    # Padded to even sides (_movie_frame), so that the MP4 is yuv420p, which every player reads.
    write_movie(path, (_movie_frame(t, a, b) for t, (a, b) in enumerate(zip(left, right))), MOVIE_FPS)


def movie_frame_size(width: int, height: int) -> tuple[int, int]:
    """(width, height) of the MP4's frames for renders of width x height."""
    return _even(2 * width), _even(height + MOVIE_LABEL_HEIGHT)


def _even(n: int) -> int:
    return n + (n % 2)


def _movie_frame(t: int, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    height, width = left.shape[:2]
    labels = text_strip(
        [(0.25, f"TSP tree, tt = {TEMPORAL_TOLERANCE:g}   step {t}"), (0.75, f"exact, tt = 0   step {t}")],
        2 * width, MOVIE_LABEL_HEIGHT,
    )
    frame = np.concatenate([labels, np.concatenate([left, right], axis=1)], axis=0)
    out_w, out_h = movie_frame_size(width, height)
    return np.pad(frame, ((0, out_h - frame.shape[0]), (0, out_w - frame.shape[1]), (0, 0)))


# ----------------------------------------------------------------------------- the report
def _report(tree: Tree, scene: _Scene, size: DemoSize, quick: bool, build_s: float,
            table6: list[dict], table3: list[dict], reference_stats: list[dict]) -> dict:
    summary = tree.summary()
    return {
        "tspvol_version": __version__,
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": machine.describe(),
        "settings": _settings(tree, scene, size, quick),
        "table2": {
            "tree_mb": round(summary["tree_bytes"] / 1e6, 4),
            "data_mb": round(summary["data_bytes"] / 1e6, 3),
            "tree_percent_of_data": round(summary["tree_percent_of_data"], 4),
            "build_s": round(build_s, 3),
            "nodes": summary["nodes"],
            "leaves": summary["leaves"],
            "spans_per_node": summary["spans_per_node"],
            "paper": PAPER["table2"],
        },
        "table3": {"steps": sorted({r["step"] for r in table3}), "temporal_tol": 0.0, "rows": table3,
                   "paper": PAPER["table3"]},
        "table6": {"temporal_tol": TEMPORAL_TOLERANCE, "spatial_tol": 0.0, "steps": len(table6),
                   "rows": table6, "totals": _table6_totals(table6), "paper": PAPER["table6"]},
        "reference": _reference_throughput(reference_stats, scene.threads),
    }


def _settings(tree: Tree, scene: _Scene, size: DemoSize, quick: bool) -> dict:
    s = scene.settings
    tf = s.transfer_function
    return {
        "dataset": "shock_wave",
        "quick": quick,
        "shape": list(tree.shape),
        "size": asdict(size),
        "brick": tree.brick,
        "metric": tree.metric,
        "width": s.width,
        "height": s.height,
        "camera": {**CAMERA, "position": list(s.camera.position), "look_at": list(s.camera.look_at)},
        "transfer_function": {"colormap": tf.colormap, "opacity": [list(p) for p in tf.opacity],
                              "range": list(tf.range), "scale": tf.scale},
        "sample_step": s.step,
        "shading": s.shading,
        "threads": scene.threads,
        "spatial_repeats": SPATIAL_REPEATS,
        "animation_repeats": ANIMATION_REPEATS,
    }


def _table6_totals(rows: list[dict]) -> dict:
    ms0 = sum(r["ms_tt0"] for r in rows)
    ms1 = sum(r["ms_tt001"] for r in rows)
    later = [r["speedup"] for r in rows[1:]] or [rows[0]["speedup"]]
    return {
        "ms_tt0": round(ms0, 3),
        "ms_tt001": round(ms1, 3),
        "speedup": _ratio(ms0, ms1),
        "speedup_min_after_step0": min(later, key=_none_last),
        "speedup_max_after_step0": max(later, key=_none_first),
        "psnr_min_db": min((r["psnr_db"] for r in rows), key=float),
        "ssim_min": min(r["ssim"] for r in rows),
        "images_reused": sum(r["images_reused"] for r in rows),
        "images_rendered": sum(r["images_rendered"] for r in rows),
    }


def _none_last(x):
    return math.inf if x is None else x


def _none_first(x):
    return -math.inf if x is None else x


def _reference_throughput(stats: list[dict], threads: int) -> dict:
    samples = sum(s["samples"] for s in stats)
    seconds = sum(s["ms"] for s in stats) / 1e3
    return {
        "frames": len(stats),
        "ms_mean": round(1e3 * seconds / len(stats), 3),
        "samples": samples,
        "threads": threads,
        "samples_per_s_per_core": round(samples / seconds / threads) if seconds > 0 else None,
    }


def _files(out: Path, dirs: dict[str, Path], movie: Path) -> dict:
    rel = lambda p: str(p.relative_to(out))  # noqa: E731
    return {
        "frames_tt0": rel(dirs["tt0"]),
        "frames_tt001": rel(dirs["tt"]),
        "frames_reference": rel(dirs["reference"]),
        "frames_spatial": rel(dirs["spatial"]),
        "movie": rel(movie),
        "report_md": "report.md",
        "report_json": "report.json",
    }


def locations(out_dir) -> str:
    """Where a finished demo in ``out_dir`` put its frames, movie and report (from its
    report.json), one line each."""
    out = Path(out_dir)
    files = json.loads((out / "report.json").read_text())["files"]
    frames = ", ".join(files[k] for k in ("frames_tt0", "frames_tt001", "frames_reference", "frames_spatial"))
    return "\n".join([f"frames: {frames} (in {out})", f"movie:  {out / files['movie']}",
                      f"report: {out / files['report_md']} and {out / files['report_json']}"])


def _write_reports(out: Path, report: dict) -> None:
    (out / "report.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    (out / "report.md").write_text(markdown(report))


def markdown(report: dict) -> str:
    """The report laid out like the paper's Tables 2, 3 and 6."""
    s, m = report["settings"], report["machine"]
    T, nz, ny, nx = s["shape"]
    lines = [
        "# tspvol demo: the shock wave",
        "",
        f"tspvol {report['tspvol_version']}, {report['date']}, {m['cpu']} ({m['usable_cores']} of {m['cores']} cores usable), "
        f"Python {m['python']}, {m['platform']}.",
        "",
        f"Data: `shock_wave` {nx} x {ny} x {nz}, {T} steps{' (quick size)' if s['quick'] else ' (the paper size)'}; "
        f"brick {s['brick']}, metric `{s['metric']}`. Images {s['width']} x {s['height']}, orthographic camera at "
        f"azimuth {s['camera']['azimuth']:g}, elevation {s['camera']['elevation']:g}; colour map `{s['transfer_function']['colormap']}` "
        f"over {s['transfer_function']['range']}, opacity {s['transfer_function']['opacity']} (alpha per unit length), "
        f"sample step {s['sample_step']}, no shading, {s['threads']} render threads.",
        "",
        f"Whole demo: {report['timings_s']['total_s']:.1f} s.",
        "",
    ]
    lines += _md_table2(report["table2"])
    lines += _md_table3(report["table3"])
    lines += _md_table6(report["table6"], T)
    lines += _md_reference(report["reference"])
    lines += _md_timings(report["timings_s"])
    lines += _md_notes()
    return "\n".join(lines) + "\n"


def _md_table2(t2: dict) -> list[str]:
    p = t2["paper"]
    return [
        "## Table 2: the TSP tree",
        "",
        "| | tree size (MB) | % of data | build (s) | nodes | leaves | spans per node |",
        "|---|---:|---:|---:|---:|---:|---:|",
        f"| ours | {t2['tree_mb']:.3f} | {t2['tree_percent_of_data']:.3f}% | {t2['build_s']:.2f} | {t2['nodes']} | "
        f"{t2['leaves']} | {t2['spans_per_node']} |",
        f"| paper | {p['tree_mb']} | {p['tree_percent_of_data']}% | {p['build_s']:g} | | | |",
        "",
        f"Data: {t2['data_mb']:.1f} MB as float32. The paper's tree had blocks down to {p['brick']}^3.",
        "",
    ]


def _md_table3(t3: dict) -> list[str]:
    lines = [
        "## Table 3: spatial tolerances, one step (temporal tolerance 0)",
        "",
        "| step | spatial tol | ms | speed-up | paper speed-up | PSNR (dB) | SSIM | items mean / data / skipped |",
        "|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in t3["rows"]:
        lines.append(
            f"| {r['step']} | {r['spatial_tol']:g} | {r['ms']:.1f} | {ratio_text(r['speedup'])} | {r['paper_speedup']:.2f} | "
            f"{psnr_text(r['psnr_db'])} | {r['ssim']:.4f} | {r['items_mean']} / {r['items_data']} / {r['items_skipped']} |"
        )
    paper_ms = ", ".join(f"{s * 1e3:g}" for s in t3["paper"]["seconds"])
    lines += ["", f"Paper (one step, 300 x 300): {paper_ms} ms. Each of our times is the fastest of "
              f"{SPATIAL_REPEATS} renders from an empty cache.", ""]
    return lines


def _md_table6(t6: dict, steps: int) -> list[str]:
    tt = t6["temporal_tol"]
    lines = [
        f"## Table 6: the animation, temporal tolerance {tt:g} (spatial tolerance 0)",
        "",
        f"| step | ms, tt=0 | ms, tt={tt:g} | speed-up | paper speed-up | images reused / rendered | "
        f"PSNR tt={tt:g} (dB) | SSIM tt={tt:g} | PSNR tt=0 (dB) |",
        "|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in t6["rows"]:
        paper = f"{r['paper_speedup']:.2f}" if r["paper_speedup"] is not None and steps == 30 else ""
        lines.append(
            f"| {r['step']} | {r['ms_tt0']:.1f} | {r['ms_tt001']:.1f} | {ratio_text(r['speedup'])} | {paper} | "
            f"{r['images_reused']} / {r['images_rendered']} | {psnr_text(r['psnr_db'])} | {r['ssim']:.4f} | "
            f"{psnr_text(r['psnr_tt0_db'])} |"
        )
    tot = t6["totals"]
    p = t6["paper"]
    lines += [
        "",
        f"Whole animation: {tot['ms_tt0']:.0f} ms at tt=0, {tot['ms_tt001']:.0f} ms at tt={tt:g}, speed-up "
        f"{ratio_text(tot['speedup'])}; after step 0 the per-step speed-up runs from {ratio_text(tot['speedup_min_after_step0'])} to "
        f"{ratio_text(tot['speedup_max_after_step0'])}. Lowest PSNR {psnr_text(tot['psnr_min_db'])} dB, lowest SSIM "
        f"{tot['ssim_min']:.4f}.",
        "",
        f"Paper, steps {', '.join(map(str, p['step']))}: {', '.join(f'{s:g}' for s in p['seconds'])} s, speed-ups "
        f"{', '.join(f'{s:.2f}' for s in p['speedup'])}. The paper divides by the time of the full render of step 0; "
        f"our speed-up divides the same step's time at tt=0 by its time at tt={tt:g}. Each time is the fastest "
        f"of {ANIMATION_REPEATS} runs of the whole animation, each from fresh renderers, the series taking turns "
        "at every step in an order that rotates from step to step (none always first).",
        "",
    ]
    return lines


def _md_reference(ref: dict) -> list[str]:
    rate = ref["samples_per_s_per_core"]
    rate_text = f"{rate / 1e6:.2f} million" if rate is not None else "n/a"
    return [
        "## Reference renderer",
        "",
        f"{ref['frames']} frames, {ref['ms_mean']:.1f} ms each on average, {ref['samples']} samples in all: "
        f"{rate_text} samples per second per core ({ref['threads']} threads).",
        "",
    ]


def _md_timings(timings: dict) -> list[str]:
    names = {
        "generate_s": "generate the data", "build_s": "build the tree",
        "render_animation_s": f"render the animation (3 series, TSP ones {ANIMATION_REPEATS} times; sum of frame times)",
        "render_spatial_s": "render the spatial tolerances (all repeats)",
        "metrics_s": "PSNR and SSIM", "write_png_s": "write PNG frames", "write_mp4_s": "write the MP4",
        "total_s": "whole demo",
    }
    lines = ["## Where the time goes", "", "| part | s |", "|---|---:|"]
    lines += [f"| {names.get(k, k)} | {v:.2f} |" for k, v in timings.items()]
    return lines + [""]


def _md_notes() -> list[str]:
    return [
        "## Notes",
        "",
        "- PSNR and SSIM compare each frame with the reference renderer's frame of the same step, as RGB over "
        "black in [0, 1] (`tspvol.quality`: PSNR 10 log10(1 / MSE), SSIM from scikit-image, data range 1). A PSNR "
        "of inf means identical images; report.json "
        'writes it as the string "inf".',
        "- At tolerance 0 the TSP renderer is exact: it differs from the reference renderer only by float rounding.",
        "- The tree stores five statistics per (node, time span) and no voxels, which is why its size is a small "
        "fraction of the data.",
        "- Times are wall-clock times of single renders on this machine; the paper's are from a 195 MHz MIPS "
        "R10000, so compare speed-ups, not times.",
        "",
    ]
