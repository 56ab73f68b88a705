"""BENCHMARKS.md from one run's results (and nothing else: every ratio in it is computed from
timings of that run)."""

from __future__ import annotations

import os
from pathlib import Path

from common import ROOT, fmt_flip, fmt_psnr
from peers import PEERS
from tables import DATASETS
import distributed
import out_of_core
import quality
import speed
import viewer

DIFFERENCES = [
    ("sample placement",
     "global along each ray: sample k at t = k * 0.5 from the image plane, kept where it falls in the closed box "
     "[0, n-1]^3; the TSP renderer takes exactly the reference's samples",
     "0.5 apart on a grid that starts at the near clipping plane (global along the ray like tspvol's, with "
     "another origin); positions in fixed point",
     "0.5 apart from where the ray enters the bounding box (its rasterised front face); no jitter",
     "`num_samples` evenly spaced samples in every cell a ray crosses, so the spacing varies along a ray; the "
     "integer closest to step 0.5 is taken (mean spacing in the table)"),
    ("interpolation",
     "trilinear in float32 on the voxel values (fused multiply-adds, rounded once each)",
     "trilinear on values quantised to 15-bit fixed point (scalar shifted and scaled to the table range)",
     "trilinear by the OpenGL texture unit (llvmpipe) on a float texture",
     "values averaged to cell vertices first (each vertex the mean of the 8 cells around it), then trilinear: "
     "a slightly smoothed field"),
    ("opacity per sample",
     "1 - (1 - alpha)^0.5 with alpha per unit length",
     "the same correction (unit distance 1), tabulated in fixed point",
     "the same correction, baked into the opacity table for the sample distance",
     "linear, alpha * dt (alpha per unit length times the ray length in the TF, dt the sample's fraction of the "
     "ray): equal to first order at these small opacities"),
    ("classification",
     "opacity evaluated exactly, colour map interpolated (256 entries)",
     "lookup tables indexed by the 15-bit value",
     "1-D textures (table lookup with linear filtering)",
     "table of 4096 bins, linear inside a bin, zero outside its bounds"),
    ("compositing and termination",
     "front to back, premultiplied, float32; rays stop at opacity 0.999999",
     "front to back in 15-bit fixed point; rays stop at a fixed opacity threshold; 4^3 min-max blocks skip "
     "transparent space",
     "front to back in the fragment shader (float); rays stop at opacity 1 - 1/255",
     "back to front (`rgba = c dt + (1 - a dt) rgba`) in float64; no early termination"),
    ("shading", "off (all renderers)", "off", "off", "off"),
    ("output", "float32 RGBA, straight alpha; compared over black",
     "8-bit RGB of the window, read back", "8-bit RGB of the window, read back", "float64 RGBA over black"),
]


def _source(source: dict) -> str:
    """The commit the run measured, as the report's first words say it."""
    if not source.get("commit"):
        return "a tree that is not a git checkout (commit unknown)"
    text = f"commit `{source['commit'][:10]}`"
    if source.get("changed"):
        shown = ", ".join(f"`{f}`" for f in source["changed"][:5]) + (", ..." if len(source["changed"]) > 5 else "")
        text += f" **with uncommitted changes** to {shown}"
    return text


def _ratio(a, b) -> str:
    return "-" if not a or not b else f"{a / b:.2f}"


_BASE = ROOT  # the directory of the page being written: links are relative to it


def _link(path: str) -> str:
    """``path`` (absolute, or relative to the repository) as a link from the page."""
    return os.path.relpath(ROOT / path, _BASE)


def _img(path: str) -> str:
    return f"[png]({_link(path)})"


def _visible(fraction: float) -> str:
    pct = 100 * fraction
    if pct >= 95:
        return f"{pct:.0f}% of the voxels have non-zero opacity: there is next to no empty space to skip."
    return f"{pct:.0f}% of the voxels have non-zero opacity; the other {100 - pct:.0f}% is space a renderer may skip."


def _cpu(ms) -> str:
    return "-" if ms is None else f"{ms:.0f}"


def _peer_rows(single: dict) -> list[str]:
    ref, tsp = single["tspvol_reference"], single["tspvol_render"]
    lines = ["| renderer | threads | ms per frame (median) | CPU ms per frame | its time / tspvol reference | "
             "its time / tspvol `render` | PSNR dB against tspvol's reference | SSIM | FLIP | image |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines.append(f"| tspvol reference renderer | {ref['threads']} | {ref['ms']:.0f} | {_cpu(ref['cpu_ms'])} | 1.00 | "
                 f"{_ratio(ref['ms'], tsp['ms'])} | (itself) | | | {_img(single['images']['reference'])} |")
    lines.append(f"| tspvol `Renderer.render`, tolerance 0 | {tsp['threads']} | {tsp['ms']:.0f} | {_cpu(tsp['cpu_ms'])} | "
                 f"{_ratio(tsp['ms'], ref['ms'])} | 1.00 | {fmt_psnr(tsp['psnr'])} | {tsp['ssim']:.4f} | "
                 f"{fmt_flip(tsp.get('flip'))} | {_img(single['images']['render'])} |")
    for name, p in single["peers"].items():
        if not p["ok"]:
            lines.append(f"| {PEERS[name]} | - | not run: {p['error']} | | | | | | | |")
            continue
        im = p.get("images", {}).get("base", {})
        extra = f" (num_samples {p['num_samples']}, mean step {p['mean_step']:.2f})" if name == "yt" else ""
        lines.append(f"| {PEERS[name]}{extra} | {p['threads']} | {p['ms']:.0f} | {_cpu(p['cpu_ms'])} | {_ratio(p['ms'], ref['ms'])} | "
                     f"{_ratio(p['ms'], tsp['ms'])} | {fmt_psnr(im.get('psnr'))} | {im.get('ssim', float('nan')):.4f} | "
                     f"{fmt_flip(im.get('flip'))} | {_img(im['png']) if im else '-'} |")
    return lines


def _goal(single: dict) -> list[str]:
    cpu = single["peers"].get("vtk_cpu", {})
    tsp = single["tspvol_render"]
    if not cpu.get("ok"):
        return [f"- Goal (`Renderer.render` at tolerance 0 at least 2x faster than VTK's CPU ray caster): not measured, "
                f"VTK did not run: {cpu.get('error', 'not installed')}."] + _throughput_goal(single)
    ratio = cpu["ms"] / tsp["ms"]
    verdict = "met" if ratio >= 2.0 else "not met"
    return [f"- **Goal: `Renderer.render` at tolerance 0 at least 2x faster than VTK's CPU ray caster** "
            f"({single['shape'][3]}^3, {single['size']} x {single['size']}): VTK {cpu['ms']:.0f} ms, tspvol "
            f"{tsp['ms']:.0f} ms (medians, taking turns frame by frame), ratio **{ratio:.2f}x**: {verdict} "
            f"(in CPU time {cpu['cpu_ms']:.0f} ms against {tsp['cpu_ms']:.0f} ms, {cpu['cpu_ms'] / tsp['cpu_ms']:.2f}x). "
            f"Image error: tspvol's frame against its "
            f"reference {fmt_psnr(tsp['psnr'])} dB (max |difference| {tsp['max_abs']:.1e}); VTK's against the same "
            f"reference {fmt_psnr(cpu['images']['base']['psnr'])} dB."] + _throughput_goal(single)


def _throughput_goal(single: dict) -> list[str]:
    one, all_ = single["tspvol_render_1thread"], single["tspvol_render"]
    verdict = "met" if min(one["msps_per_thread"], all_["msps_per_thread"]) >= 100 else "not met"
    return [f"- **Goal: at least 100 M samples per second per core** (the same frame): `Renderer.render` takes "
            f"{one['msps_per_thread']:.1f} M samples/s on one thread and {all_['msps_per_thread']:.1f} per thread on "
            f"{all_['threads']}: {verdict}."]


def _animation(anim: dict) -> list[str]:
    steps = anim["shape"][0]
    ref, exact, fast = anim["tspvol_reference"], anim["tspvol_render_tt0"], anim["tspvol_render"]
    lines = [f"| renderer | threads | ms per frame (mean) | CPU ms per frame | its time / tspvol reference | "
             f"its time / tspvol tt=0 | its time / tspvol tt={anim['temporal_tol']:g} | image error | image |",
             "|---|---|---|---|---|---|---|---|---|"]

    def row(label, d, threads, err, img):
        m = d["mean_ms"]
        return (f"| {label} | {threads} | {m:.0f} | {_cpu(d['mean_cpu_ms'])} | {_ratio(m, ref['mean_ms'])} | "
                f"{_ratio(m, exact['mean_ms'])} | {_ratio(m, fast['mean_ms'])} | {err} | {img} |")

    k = anim["keep_t"]
    lines.append(row("tspvol reference renderer (every step)", ref, ref["threads"], "(itself)", _img(anim["images"]["reference"])))
    lines.append(row("tspvol `Renderer.render`, tt=0, warm cache (every step)", exact, exact["threads"],
                     f"worst frame {fmt_psnr(exact['min_psnr'])} dB", "-"))
    lines.append(row(f"tspvol `Renderer.render`, tt={anim['temporal_tol']:g}, warm cache (every step)", fast, fast["threads"],
                     f"worst frame {fmt_psnr(fast['min_psnr'])} dB, median {fmt_psnr(fast['median_psnr'])} dB over the {steps} steps",
                     _img(anim["images"]["render"])))
    for name, p in anim["peers"].items():
        if not p["ok"]:
            lines.append(f"| {PEERS[name]} | - | not run: {p['error']} | | | | | | |")
            continue
        im = p.get("images", {}).get(f"t{k}", {})
        lines.append(row(f"{PEERS[name]} ({len(anim['peer_steps'])} steps)", p, p["threads"],
                         f"{fmt_psnr(im.get('psnr'))} dB at step {k}", _img(im["png"]) if im else "-"))
    return lines


def _ceiling(ceil: dict, single: dict) -> list[str]:
    bw = ceil["bandwidth"]
    cores = ceil["cores"]
    lines = ["| memory bandwidth, GB/s (arrays of %d MB) | 1 thread | %d threads |" % (bw["array_mb"], cores), "|---|---|---|"]
    if "read_gbs_1t" in bw:
        for k, label in (("read", "read (sum)"), ("copy", "copy"), ("triad", "triad a = b + s c")):
            lines.append(f"| C kernel, {label} | {bw[f'{k}_gbs_1t']:.1f} | {bw[f'{k}_gbs_{cores}t']:.1f} |")
    else:
        lines.append(f"| C kernels | {bw['c_kernels']} | |")
    lines.append(f"| numpy `copyto` (read + write) | {bw['numpy_copy_gbs']:.1f} | - |")
    lines.append(f"| numpy `sum` (read) | {bw['numpy_read_gbs']:.1f} | - |")
    lines.append("")
    s = single
    n = s["shape"][3]
    lines += [f"Samples per second on the {n}^3 frame above ({s['size']} x {s['size']}, "
              f"{s['tspvol_reference']['samples'] / 1e6:.1f} M samples):", "",
              "| renderer | threads | ms | M samples/s per thread |", "|---|---|---|---|"]
    for key, label in (("tspvol_reference_1thread", "tspvol reference"), ("tspvol_reference", "tspvol reference"),
                       ("tspvol_render_1thread", "tspvol `Renderer.render`"), ("tspvol_render", "tspvol `Renderer.render`")):
        d = s[key]
        lines.append(f"| {label} | {d['threads']} | {d['ms']:.0f} | {d['msps_per_thread']:.1f} |")
    for d in s.get("march", []):
        lines.append(f"| plain C ray march, same samples, {d.get('build', 'baseline')} build (`{d.get('compile', 'cc')}`) | "
                     f"{d['threads']} | {d['ms']:.0f} | {d['msps_per_thread']:.1f} |")
    lim = ceil["limits"]
    lines += ["", f"- The frame's compulsory traffic, the {lim['volume_mb']:.0f} MB volume read once, takes "
              f"{lim['floor_ms']:.1f} ms at {lim['read_gbs']:.1f} GB/s: tspvol's reference frame takes "
              f"{lim['reference_over_floor']:.0f} times that, so it is bound by computation per sample, not by memory.",
              f"- A loop fetching every sample's 8 float32 corners from memory (32 bytes, no cache reuse) would run at "
              f"{lim['streaming_msps_per_core']:.0f} M samples/s per core at that bandwidth; tspvol's reference renderer "
              f"runs at {lim['reference_msps_per_core']:.1f} on one thread ({100 * lim['reference_fraction_of_streaming']:.1f}% of it)."]
    one_thread = [d for d in s.get("march", []) if d["threads"] == 1]
    if one_thread:
        m1 = one_thread[0]
        ref1, tsp1 = s["tspvol_reference_1thread"]["msps_per_thread"], s["tspvol_render_1thread"]["msps_per_thread"]
        speeds = "; ".join(f"against the {d.get('build', 'baseline')} build (`{d.get('compile', 'cc')}`) the reference "
                           f"renderer runs at {ref1 / d['msps_per_thread']:.2f} and `Renderer.render` at "
                           f"{tsp1 / d['msps_per_thread']:.2f} times its speed" for d in one_thread)
        lines.append(f"- The plain C ray march takes {m1['samples'] / 1e6:.2f} M samples (tspvol "
                     f"{s['tspvol_reference']['samples'] / 1e6:.2f} M) and its image is {fmt_psnr(m1['psnr'])} dB from "
                     f"tspvol's reference, so it does the same work. It is compiled twice: baseline (no `-march`: SSE2, "
                     f"as a portable wheel is built) and native (`-march=native`: the AVX2 and FMA that tspvol's "
                     f"eight-lane march selects at run time), so the native build is the like-for-like comparison. "
                     f"On one thread, {speeds}.")
    return lines


def _sweep(sweep: dict) -> list[str]:
    lines = []
    for name, d in sweep.items():
        lines += [f"**{name}** ({d['size']} x {d['size']}; spatial at step {d['step']}, cold cache, median of 3; temporal over all "
                  f"{d['steps']} steps with a fresh renderer, PSNR from the mean squared error over every frame, and the worst frame):", "",
                  "| tolerance | spatial: speed-up | PSNR dB | MEAN / DATA items | temporal: speed-up | PSNR dB | worst frame dB | images reused |",
                  "|---|---|---|---|---|---|---|---|"]
        for s, t in zip(d["spatial"], d["temporal"]):
            lines.append(f"| {s['tol']:g} | {s['speedup']:.2f} | {fmt_psnr(s['psnr'])} | {s['items_mean']} / {s['items_data']} | "
                         f"{t['speedup']:.2f} | {fmt_psnr(t['psnr'])} | {fmt_psnr(t['min_psnr'])} | {t['images_reused']} |")
        lines.append("")
    return lines


def _tables(name: str, d: dict, spec: dict | None) -> list[str]:
    shape = d["shape"]
    spec = spec or {}
    lines = ["**Tree (paper Table 2)**, metric cov:", "",
             "| brick | nodes | leaves | tree MB | % of data | build s | build MB/s |", "|---|---|---|---|---|---|---|"]
    for brick, b in d["table2"].items():
        lines.append(f"| {brick} | {b['nodes']} | {b['leaves']} | {b['tree_mb']:.3f} | {b['percent_of_data']:.3f}% | "
                     f"{b['build_s']:.2f} | {b['build_mb_per_s']:.0f} |")
    if "paper_table2" in spec:
        p = spec["paper_table2"]
        lines += ["", f"Paper: {p['mb']} MB, {p['percent']}% of data, {p['build_s']} s (16^3 blocks)."]
    th = d["throughput"]
    rounds = d.get("rounds", 3)
    lines += ["", f"**Throughput** (step {th['step']}, tolerance 0, {th['threads']} threads; the two take turns, "
              f"each from a fresh renderer every round, best of {rounds} rounds):", "",
              "| renderer | ms | M samples/s/thread |", "|---|---|---|",
              f"| reference (monolithic) | {th['reference_ms']:.1f} | {th['reference_msps_per_core']:.1f} |",
              f"| TSP `Renderer.render`, fresh renderer (cold caches) | {th['tsp_ms']:.1f} | {th['tsp_msps_per_core']:.1f} |",
              "", f"TSP / reference speed: {th['tsp_over_reference_speed']:.2f}x; image error {fmt_psnr(th['tsp_psnr'])} dB, "
              f"max |difference| {th['max_abs_diff']:.1e}.", ""]
    paper_s = spec.get("paper_spatial_speedup", [None] * len(d["spatial"]))
    lines += [f"**One step at four spatial tolerances (paper Tables 3-5)**, step 0, every render from a fresh renderer "
              f"(cold caches); the tolerances take turns, the order rotating by round, best of {rounds} rounds:", "",
              "| spatial tol | ms | speed-up | paper speed-up | PSNR dB | SSIM | FLIP | MEAN / DATA / skipped |",
              "|---|---|---|---|---|---|---|---|"]
    for row, paper in zip(d["spatial"], paper_s):
        lines.append(f"| {row['spatial_tol']} | {row['ms']:.1f} | {row['speedup']:.2f} | {paper if paper is not None else '-'} | "
                     f"{fmt_psnr(row['psnr'])} | {row['ssim']:.4f} | {fmt_flip(row.get('flip'))} | "
                     f"{row['items_mean']} / {row['items_data']} / {row['items_skipped']} |")
    tmp = d["temporal"]
    warming = tmp.get("warming", "warm cache")
    lines += ["", f"**Stepping through time at temporal tolerance {tmp['temporal_tol']} (paper Tables 6-8)**, "
              f"spatial tolerance 0, {tmp.get('rounds', rounds)} rounds: {warming}.", "",
              "| step | ms at tt=0 | ms | speed-up | paper speed-up | images reused / rendered | PSNR dB | SSIM | FLIP |",
              "|---|---|---|---|---|---|---|---|---|"]
    paper = dict(zip(spec.get("steps", []), spec.get("paper_temporal_speedup", [])))
    for row in tmp["rows"]:
        if row["psnr"] is not None:
            lines.append(f"| {row['t']} | {row['ms_tt0']:.1f} | {row['ms']:.1f} | {row['speedup']:.2f} | {paper.get(row['t'], '-')} | "
                         f"{row['images_reused']} / {row['images_rendered']} | {fmt_psnr(row['psnr'])} | {row['ssim']:.4f} | "
                         f"{fmt_flip(row.get('flip'))} |")
    if "ms_total" in tmp:
        lines.append(f"| all {shape[0]} steps | {tmp['ms_tt0_total']:.1f} | {tmp['ms_total']:.1f} | "
                     f"{tmp['total_speedup']:.2f} (ratio of totals) | | | | | |")
        lines += ["", f"Speed-up of the whole series, as the ratio of total times: **{tmp['total_speedup']:.2f}x**; mean "
                  f"of the per-step ratios {tmp['mean_speedup']:.2f}x"
                  + (f" (steps 1 to {shape[0] - 1}: {tmp['mean_speedup_after_step0']:.2f}x)" if tmp["mean_speedup_after_step0"] else "")
                  + f". At step 0 both renderers do the same work (no image to reuse yet), so its ratio, "
                  f"{tmp['speedup_step0']:.2f}, is the measurement's own error. Worst listed frame "
                  f"{fmt_psnr(tmp['min_psnr_listed'])} dB."]
    lines.append("")
    return lines


# Instructions for one frame of `cargo run --release --example profile_render -p tspvol-core -- 1`
# (256 x 128 x 128, 512 x 512, 22.2 M samples, tolerance 0, one thread), counted with
# `valgrind --tool=callgrind` after each change: counts repeat exactly, whatever the machine's
# load, unlike times on a shared machine. The build of the tree (~0.7 G) is in every count.
# From the eight-lane march on, each entry also has its frame's M samples/s on one thread, the
# best of three rounds in which the builds of all those steps took turns (one run, minutes).
# (change, the commit that holds it (the early changes landed several to a commit), G instructions,
# M samples/s or None). History: measured at those commits, never by a run of the harness.
OPTIMISATIONS = [
    ("first version: libm floorf, saturating float-to-int casts, per-sample binary search over "
     "the opacity points, step correction from a table over alpha", "3d018f7", 9.36, None),
    ("cell index by integer conversion instead of `floorf` (a libm call on baseline x86-64); "
     "value-indexed classification table", "f20841a", 6.98, None),
    ("unchecked float-to-int conversions in the sampler and the tables", "f20841a", 4.99, None),
    ("exact per-sample classification instead of the value table (the table was off by up to "
     "0.4 per channel on log scales and wide opacity ranges); trilinear weights instead of nested "
     "lerps; branch-free opacity segments", "3cd1ab3", 6.79, None),
    ("truncation for the non-negative positions; opacity points counted in a fixed-length array", "16402bc", 6.30, None),
    ("four rays at a time in the brick march (positions and interpolation four wide)", "16402bc", 6.10, None),
    ("cell offsets in float arithmetic (no four-wide integer multiply on baseline x86-64)", "16402bc", 5.94, None),
    ("a four-point fast path for the opacity count", "16402bc", 5.81, None),
    ("sample runs per box from truncated slab estimates with one sample of slack (no libm floor/ceil; "
     "the exact walk on the float32 positions is unchanged)", "ae0514d", 5.68, 34.8),
    ("eight rays at once in AVX2 (chosen at run time): positions, trilinear, opacity, step correction, "
     "colour and compositing eight wide, bit-identical to the scalar march; x-neighbour pairs and "
     "16-byte colour rows by scalar loads (faster than `vgatherdps` here)", "620c0ac", 2.61, 70.0),
    ("the sample runs of eight rays at once (f32 slab estimate, exact walks eight wide)", "43bc619", 2.35, 76.6),
    ("cell offsets through memory into scalar loads; fixed counts for two and four opacity points", "79dff50", 2.28, 80.5),
    ("one wrapped base offset instead of three subtractions per sample", "e70a8c1", 2.27, 82.2),
    ("tiles of 4 x 2 rays instead of rows of eight (fewer idle lanes)", "f5fb8ef", 2.20, 86.6),
    ("step correction 1 - sqrt(1 - alpha) for the default step 1/2 (exact, and cheaper than the table)", "8ebce89", 2.06, 90.8),
    ("the eye (perspective) or direction (orthographic) computed once per view, not per ray", "cfc9e9c", 2.04, 91.4),
    ("samples where no lane shows skip colour and compositing; shaded frames in the eight-lane march "
     "(the skip, side by side with and without it in another run: 5% slower on this frame, where every "
     "sample shows; 24% faster with the opacity ramp moved so that about 60% of the voxels are "
     "transparent)", "325ace9", 2.01, None),
]


# The second series, on the frame `profile_render` now draws (the peer frame's shape: 256^3, 512 x 512,
# 44.6 M samples, a 256-entry colour table, bricks resident, a new camera each frame): each build's
# M samples/s on one thread, all builds taking turns in the same rounds of one run (best of the rounds):
# (change, commit, M samples/s). History, like the first series.
OPTIMISATIONS_2 = [
    ("the eight-lane march as the first series left it", "aa3127e", 85.0),
    ("each lane walks its own run from its own first sample (lanes start together); the classifier's "
     "constants as vector locals set up once per packet (inside the loop they were reloaded at every step "
     "behind a pointer, on the sample's dependency chain); colour-row offsets scaled before they go through "
     "memory", "cc5889f", 91.4),
    ("the colour tables' addresses with the other constants", "c6937f3", 92.5),
    ("half a sample of slack in the packets' slab estimates instead of two (each walk a step shorter)", "0190773", 93.7),
    ("fused multiply-adds for positions, the x lerps, the opacity segment, the colour lerp and compositing, "
     "in both marches alike (bit-identical; the scalar march compiled for FMA at run time)", "a5f6838", 98.5),
    ("straight alpha in place and in parallel", "a4d453a", 99.8),
    ("`View::ray` affine in the pixel's indices (no divisions per ray)", "2dd737d", 100.5),
    ("the colour map's position as one fused multiply-add", "4f09b9b", 102.8),
    ("partial images composited a pixel to a 128-bit register", "54ef893", 103.3),
]


def _optimisations() -> list[str]:
    lines = ["## Optimisation log (history)", "",
             "**These figures are history, not figures of this run**: each was measured at the commit named beside "
             "it, in runs before this one (so they are not stamped with this page's commit, and the code has changed "
             "since). They are kept to show what each change bought; this run's figures are the sections above.", "",
             "Instructions for one frame of the core's `profile_render` example as it was then (256 x 128 x 128 grid, 512 x 512, "
             "22.2 M samples, tolerance 0, one thread), counted with `valgrind --tool=callgrind` after each change; "
             "instruction counts repeat exactly whatever the machine's load, unlike times here. Every step keeps the "
             "tolerance-0 image equal to the reference renderer's within DESIGN.md's 1e-5 per channel (partial images "
             "composite in another order than one ray march; the summary gives this run's largest difference); since "
             "the eight-lane march, each brick's samples are the scalar march's bit for bit. From the last scalar step on, the table also gives the frame's M samples/s on one "
             "thread: all those builds took turns in three rounds of one run (best of the three; the rounds agreed "
             "within 0.3), so these are side-by-side figures.", "",
             "| change | commit | G instructions | per sample | M samples/s, 1 thread |", "|---|---|---|---|---|"]
    for change, commit, g, msps in OPTIMISATIONS:
        lines.append(f"| {change} | `{commit}` | {g:.2f} | {g * 1e9 / 22.17e6:.0f} | {'' if msps is None else f'{msps:.1f}'} |")
    lines += ["", "Per sample counts include the tree's build. Shaded frames take the same "
              "eight-lane march (gradient and Blinn-Phong eight wide, `529037c`): the shaded `profile_render` frame went "
              "from 12.6 to 34.5 M samples/s on one thread (runs minutes apart); on the peer-shaped frame below, the "
              "gradient written as a closure inside the march (`973a870`; as a function of its own it was not inlined) "
              "took shaded frames from 39.3 to 43.9 M samples/s (side by side, best of two rounds).", ""]
    if OPTIMISATIONS_2:
        lines += ["Then on the frame `profile_render` draws now, shaped like the peer frame above (a smooth 256^3 "
                  "field, 512 x 512, 44.6 M samples, a 256-entry colour table, the same kind of opacity ramp, "
                  "bricks resident and a new camera every frame): each commit's build, all of them taking turns in "
                  "three rounds of one run (best of the three), so side by side. Each step keeps the eight-lane and "
                  "the scalar march bit-identical.", "",
                  "| change | commit | M samples/s, 1 thread |", "|---|---|---|"]
        for change, commit, msps in OPTIMISATIONS_2:
            lines.append(f"| {change} | `{commit}` | {msps:.1f} |")
        lines.append("")
    return lines


def write(results: dict, path: Path) -> None:
    global _BASE
    _BASE = path.resolve().parent
    m = results["machine"]
    sizes = "small sizes (a smoke run)" if results["quick"] else "the paper's sizes"
    source = results.get("source") or {}
    single, anim = results["peers"]["single"], results["peers"]["animation"]
    cmds = " then ".join(f"`{c}`" for c in results["commands"])
    lines = [
        "# Benchmarks",
        "",
        f"Generated by `benchmarks/run.py` from {_source(source)}, on {results.get('started', results['date'])}: "
        f"{m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), "
        f"Python {m['python']}, {m['platform']}. Commands: {cmds}. The run took {results['seconds']:.0f} s; the "
        f"1-minute load average was {results['load_start']:.1f} at its start and {results['load_end']:.1f} at its end "
        "(other work on the machine slows every renderer alike; all timings in a ratio come from this one run, "
        f"taken minutes apart at most). Raw figures: `{results['json']}`.",
        "",
        "Image error is always against tspvol's reference renderer (a monolithic ray march of the same step with the "
        "same camera and transfer function), over black: PSNR in dB (inf when identical), SSIM (scikit-image) and mean LDR-FLIP (NVIDIA's "
        "`flip-evaluator`, 0 when identical, '-' when it is not installed). "
        "Every renderer is given the same volume, transfer function (viridis over the data range; opacity from 0 just "
        "above the minimum to 3 / diagonal per unit length at the maximum, linear between, so few rays saturate), "
        "orthographic camera (`Camera.orbit(tree, azimuth, elevation=20)`), image size and sample distance 0.5; no "
        "shading.",
        "",
        "## Summary",
        "",
        f"Every figure of this summary comes from this run, of {_source(source)}.",
        "",
    ]
    lines += _goal(single)
    fast = anim["tspvol_render"]
    others = "".join(f"; {PEERS[k].split(' (')[0]} {p['mean_ms']:.0f} ms" for k, p in anim["peers"].items() if p["ok"])
    lines.append(f"- The shock animation at {anim['size']} x {anim['size']}: tspvol's TSP renderer at temporal tolerance "
                 f"{anim['temporal_tol']:g} averages {fast['mean_ms']:.0f} ms per frame (worst frame "
                 f"{fmt_psnr(fast['min_psnr'])} dB), its reference renderer {anim['tspvol_reference']['mean_ms']:.0f} ms"
                 f"{others}.")
    lim = results["ceiling"]["limits"]
    lines.append(f"- Ceiling: {lim['read_gbs']:.1f} GB/s read bandwidth; tspvol's reference renderer takes "
                 f"{lim['reference_msps_per_core']:.1f} M samples/s on one core, `Renderer.render` "
                 f"{single['tspvol_render_1thread']['msps_per_thread']:.1f}; a frame is "
                 f"{lim['reference_over_floor']:.0f} times the time to read its volume once.")
    lines.append(f"- Error against speed for both tolerances: [plot]({_link(results['plot'])}) and tables below.")
    lines.append("")

    lines += [f"## Side by side with VTK and yt: one step of a {single['shape'][3]}^3 field", "",
              f"`tspvol.datasets.{single['dataset']}` (speed, values {single['value_range'][0]:.2f} to "
              f"{single['value_range'][1]:.2f}), {single['size']} x {single['size']}, azimuth "
              f"{single['azimuths'][0]:g} to {single['azimuths'][-1]:g} in steps of 0.5 degrees so that no renderer reuses "
              f"an image; each renderer first draws one uncounted frame at azimuth {single['warmup_azimuth']:g} (brick "
              "paging, tables, shader compilation, VTK's min-max volume, yt's brick tree). Median of "
              f"{len(single['azimuths'])} frames. The renderers take turns frame by frame (peers in processes of their "
              "own, idle while another renders), so that changes in the machine's load touch them alike; times include "
              "handing back the pixels; CPU time is the rendering process's, all its threads. "
              + _visible(single["visible_fraction"]) + " Images of the first frame, side by side: "
              f"[montage]({_link(single['montage'])}).", ""]
    lines += _peer_rows(single)
    lines += ["", "What the renderers compute differently (why their images are close, not equal):", "",
              "| | tspvol (both renderers) | VTK fixed-point CPU | VTK GPU (llvmpipe) | yt |", "|---|---|---|---|---|"]
    for row in DIFFERENCES:
        lines.append("| " + " | ".join(row) + " |")
    gpu = single["peers"].get("vtk_gpu", {})
    if gpu.get("ok"):
        lines += ["", f"The GPU mapper ran under software OpenGL: {gpu.get('window')}, {gpu.get('gl_renderer', 'unknown renderer')}, "
                  "VTK " + gpu.get("version", "?") + "."]
    lines.append("")

    lines += [f"## Side by side over an animation: the built-in shock", "",
              f"`tspvol.datasets.{anim['dataset']}` ({anim['shape'][3]} x {anim['shape'][2]} x {anim['shape'][1]}, "
              f"{anim['shape'][0]} steps), {anim['size']} x {anim['size']}, one camera. tspvol renders every step with a "
              f"fresh renderer stepping through time (tree metric {anim['metric']}, spatial tolerance 0); the TSP "
              "renderer reuses partial images over the time spans the tree allows. A peer keeps nothing between steps, "
              f"so it renders steps {', '.join(map(str, anim['peer_steps']))} (after one uncounted frame of another step) "
              "and its mean stands for every frame. All renderers take turns step by step. Images "
              f"of step {anim['keep_t']}: [montage]({_link(anim['montage'])}).", ""]
    lines += _animation(anim)
    lines.append("")

    lines += ["## The ceiling", "", "Measured in the same run, right before the renderers.", ""]
    lines += _ceiling(results["ceiling"], single)
    lines.append("")

    lines += ["## Error against speed", "",
              f"Both tolerances swept (metric cov, the paper's) on each data set at {sizes} and the paper's image size; "
              "speed-ups are against tolerance 0 in the same sweep.", "",
              f"![speed-up against PSNR]({_link(results['plot'])})", ""]
    lines += _sweep(results["sweep"])

    lines += _optimisations()
    if "out_of_core" in results:
        lines += out_of_core.markdown(results["out_of_core"])
    if "viewer" in results:
        lines += viewer.markdown(results["viewer"])
    if "speed" in results:
        lines += speed.markdown(results["speed"]).splitlines() + [""]
    if "quality" in results:
        q = dict(results["quality"])
        q["plots"] = {k: _link(v) for k, v in q.get("plots", {}).items()}
        lines += quality.markdown(q).splitlines() + [""]
    if "distributed" in results:
        lines += distributed.markdown(results["distributed"]).splitlines() + [""]

    lines += ["## The paper's tables", "",
              f"Shen, Chiang and Ma (1999), section 4, on the built-in data sets at {sizes}, 300 x 300 (the paper's "
              "image size), azimuth 25. The paper's figures (SGI Onyx2, 195 MHz R10000, 1999) are quoted for shape, not "
              "compared.", ""]
    for name, d in results["datasets"].items():
        shape = d["shape"]
        lines += [f"### {name} ({shape[3]} x {shape[2]} x {shape[1]}, {shape[0]} steps)", ""]
        lines += _tables(name, d, DATASETS.get(name))
    sim = results.get("simulation")
    lines += ["## Simulation output: PyClaw shock-bubble", ""]
    if sim is None:
        lines += ["Not run: `make bench-data` has not made `benchmarks/data/shock_bubble.npy`.", ""]
    else:
        meta = sim["meta"]
        lines += [f"{meta['problem']}; {meta['field']} from {meta['solver']}, {meta['cells_xyz'][0]} x {meta['cells_xyz'][1]} x "
                  f"{meta['cells_xyz'][2]} cells, {meta['steps']} output times to t = {meta['tfinal']} (solved in "
                  f"{meta['solve_s']} s by `make bench-data`, cached in `benchmarks/data/`). Tolerances as for the shock wave.", ""]
        lines += _tables("simulation", sim["tables"], None)

    lines += ["## Reproducing", "",
              "```",
              "make bench-peers   # optional: VTK and yt into .venv, libosmesa6 if missing",
              "make bench-data    # optional: the PyClaw shock-bubble series into benchmarks/data/",
              "make bench         # python benchmarks/run.py: this page and benchmarks/results/",
              "python benchmarks/run.py --quick   # a smoke run in under a minute, no peers; writes benchmarks/results/quick.*",
              "```", ""]
    path.write_text("\n".join(lines) + "\n")
