"""Quality targets against fixed tolerances, on the three built-in data sets and (when
``make bench-data`` has cached it) PyClaw's shock-bubble:

- every animation (all steps in order, one renderer carrying its caches from step to step, the
  harness's 300 x 300 frame) at quality targets of 35, 40 and 45 dB: each frame's predicted and
  measured PSNR against the reference renderer, the share of frames at or above the target, and
  the speed-up over tolerance 0;
- the same animation at fixed tolerances of the three metrics (range, cov: the build's data
  statistics; colour: colour errors under the transfer function), temporal only and both
  tolerances equal: speed-up against error, and for each target the best single fixed
  tolerance whose frames all meet it;
- predicted against measured PSNR of every frame that has a prediction (a scatter plot), and
  how often the prediction is conservative (measured >= predicted - 1 dB).

    python benchmarks/quality.py [--quick]      # results/quality.json, .md and two plots

``run(quick) -> dict`` and ``markdown(results) -> str`` are what the harness calls.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import tspvol  # noqa: E402
from tspvol.quality import mse, over_black, psnr_of_mse  # noqa: E402

import simdata  # noqa: E402
from common import RESULTS, finite_or_str, renderer  # noqa: E402

IMAGE = 300
TARGETS = (35.0, 40.0, 45.0)
#: Fixed tolerances per metric (the same for the spatial and the temporal one in the "both"
#: family, the temporal one alone in the other).
TOLERANCES = {
    "range": [0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2],
    "cov": [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
    "colour": [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
}
QUICK_TOLERANCES = {"range": [0.01, 0.05, 0.2], "cov": [0.02, 0.1, 0.5], "colour": [0.002, 0.01, 0.05]}
FAMILIES = ("temporal", "both")
#: A prediction is conservative when the measured PSNR is at least the predicted one less this.
SLACK_DB = 1.0
#: The fastest fixed tolerances of the first pass that meet a target, timed again in turns with it.
CANDIDATES = 2
#: Rounds of the timing in turns (per step the best).
ROUNDS = 3


def datasets(quick: bool) -> dict[str, np.ndarray]:
    """The built-in sets at their full sizes (quick: small ones) and the shock-bubble when cached."""
    sets = {
        "shock_wave": tspvol.datasets.shock_wave(**({"nx": 128, "ny": 32, "nz": 32, "steps": 8} if quick else {})),
        "delta_wing": tspvol.datasets.delta_wing(**({"nx": 34, "ny": 104, "nz": 25, "steps": 10} if quick else {})),
        "shear_flow": tspvol.datasets.shear_flow(**({"n": 48, "steps": 8} if quick else {})),
    }
    cached = simdata.load()
    if cached is not None and not quick:
        sets["shock_bubble (PyClaw)"] = np.asarray(cached[0])
    return sets


def psnr(frame, reference) -> float:
    return psnr_of_mse(mse(over_black(frame), reference))


def _render(r, t: int, render: dict):
    return r.render(t, render.get("ts", 0.0), render.get("tt", 0.0), error=render.get("error", "data"),
                    target_psnr=render.get("target_psnr"))


def animation(tree, references, **render) -> dict:
    """Every step in order from one fresh renderer: per frame its time, measured PSNR and
    predicted PSNR."""
    r = renderer(tree, IMAGE)
    frames = []
    for t, ref in enumerate(references):
        f = _render(r, t, render)
        frames.append({"t": t, "ms": f.stats["ms"], "psnr": psnr(f, ref), "predicted": f.stats["predicted_psnr"],
                       "mean": f.stats["items_mean"], "data": f.stats["items_data"],
                       "reused": f.stats["images_reused"], "rendered": f.stats["images_rendered"]})
    return {"frames": frames, "ms_total": sum(f["ms"] for f in frames),
            "min_psnr": min(f["psnr"] for f in frames),
            "mean_psnr": psnr_of_mse(float(np.mean([10 ** (-f["psnr"] / 10) for f in frames])))}


def in_turns(runs: dict[str, tuple], steps: int, rounds: int) -> dict[str, float]:
    """The animations of ``runs`` (name: (tree, render keywords)) taking turns step by step, each
    from a fresh renderer every round, the order rotating from step to step; per step the best
    of ``rounds`` rounds; each animation's total (ms)."""
    best = {name: [math.inf] * steps for name in runs}
    names = list(runs)
    for _ in range(rounds):
        rs = {name: renderer(tree, IMAGE) for name, (tree, _) in runs.items()}
        for t in range(steps):
            k = t % len(names)
            for name in names[k:] + names[:k]:
                best[name][t] = min(best[name][t], _render(rs[name], t, runs[name][1]).stats["ms"])
    return {name: sum(ms) for name, ms in best.items()}


def bench_dataset(data: np.ndarray, quick: bool, log) -> dict:
    trees = {m: tspvol.build(data, metric=m, progress=False) for m in ("range", "cov")}
    tree = trees["range"]
    summary = tree.summary()
    r = renderer(tree, IMAGE)
    references = [over_black(r.render_reference(t)).astype(np.float64) for t in range(tree.steps)]
    out: dict = {"shape": list(data.shape), "brick": tree.brick, "steps": tree.steps,
                 "tree_mb": summary["tree_bytes"] / 1e6, "tree_percent": summary["tree_percent_of_data"],
                 "summary_mb": summary["summary_bytes"] / 1e6, "summary_percent": summary["summary_percent_of_data"]}
    # Tolerance 0 twice (first and last), the faster total the baseline: a shared machine only
    # ever adds time.
    exact = animation(tree, references)
    log(f"  exact: {exact['ms_total']:.0f} ms")
    fixed = []
    grid = QUICK_TOLERANCES if quick else TOLERANCES
    for metric, tolerances in grid.items():
        t_ = trees["cov"] if metric == "cov" else tree
        for family in FAMILIES:
            for tol in tolerances:
                run = animation(t_, references, ts=tol if family == "both" else 0.0, tt=tol,
                                error="colour" if metric == "colour" else "data")
                fixed.append({"metric": metric, "family": family, "tol": tol, **run})
        log(f"  fixed {metric}: {len(tolerances) * len(FAMILIES)} animations")
    targets = {}
    for target in TARGETS:
        targets[target] = animation(tree, references, target_psnr=target)
        log(f"  target {target:g} dB: {targets[target]['ms_total']:.0f} ms, min {targets[target]['min_psnr']:.1f} dB")
    again = animation(tree, references)
    base = min(exact["ms_total"], again["ms_total"])
    out["exact_ms_total"] = base
    for run in fixed + list(targets.values()):
        run["speedup"] = base / run["ms_total"]
    out["fixed"] = fixed
    out["targets"] = {}
    for target, run in targets.items():
        meets = [f["psnr"] >= target for f in run["frames"]]
        # The target beside tolerance 0 and the fastest fixed tolerances of the first pass that
        # meet it, timed again in turns: one noisy pass would favour the best of 42 animations.
        candidates = sorted((f for f in fixed if f["min_psnr"] >= target), key=lambda f: -f["speedup"])[:CANDIDATES]
        runs = {"exact": (tree, {}), "target": (tree, {"target_psnr": target})}
        for i, f in enumerate(candidates):
            runs[f"fixed {i}"] = (trees["cov"] if f["metric"] == "cov" else tree,
                                  {"ts": f["tol"] if f["family"] == "both" else 0.0, "tt": f["tol"],
                                   "error": "colour" if f["metric"] == "colour" else "data"})
        totals = in_turns(runs, tree.steps, 1 if quick else ROUNDS)
        run["speedup_first_pass"] = run["speedup"]
        run["speedup"] = totals["exact"] / totals["target"]
        best = None
        for i, f in enumerate(candidates):
            speedup = totals["exact"] / totals[f"fixed {i}"]
            if best is None or speedup > best["speedup"]:
                best = {**{k: f[k] for k in ("metric", "family", "tol", "min_psnr")}, "speedup": speedup,
                        "speedup_first_pass": f["speedup"]}
        its = "none" if best is None else f"{best['speedup']:.2f}x"
        log(f"  target {target:g} dB in turns: {run['speedup']:.2f}x, best fixed {its}")
        out["targets"][str(target)] = {
            **run, "share_at_target": float(np.mean(meets)), "best_fixed": best,
            "best_fixed_by_metric": {
                m: max(([f["speedup"] for f in fixed if f["metric"] == m and f["min_psnr"] >= target]), default=None)
                for m in grid},
        }
    pairs = [(f["predicted"], f["psnr"]) for run in fixed + list(targets.values()) for f in run["frames"]
             if math.isfinite(f["predicted"]) and math.isfinite(f["psnr"])]
    target_pairs = [(f["predicted"], f["psnr"]) for run in targets.values() for f in run["frames"]
                    if math.isfinite(f["predicted"])]
    out["conservative_share"] = float(np.mean([m >= p - SLACK_DB for p, m in pairs])) if pairs else None
    out["conservative_share_targets"] = (float(np.mean([m >= p - SLACK_DB for p, m in target_pairs]))
                                         if target_pairs else None)
    return out


def run(quick: bool = False, log=lambda m: print(m, file=sys.stderr, flush=True)) -> dict:
    results = {"image": IMAGE, "targets": list(TARGETS), "slack_db": SLACK_DB, "quick": quick, "datasets": {}}
    for name, data in datasets(quick).items():
        t0 = time.perf_counter()
        log(f"quality {name} {data.shape}")
        results["datasets"][name] = bench_dataset(data, quick, log)
        log(f"quality {name}: {time.perf_counter() - t0:.0f} s")
    pairs = [(f["predicted"], f["psnr"]) for d in results["datasets"].values()
             for run in d["fixed"] + list(d["targets"].values()) for f in run["frames"]
             if math.isfinite(f["predicted"]) and math.isfinite(f["psnr"])]
    results["conservative_share"] = float(np.mean([m >= p - SLACK_DB for p, m in pairs])) if pairs else None
    return results


def plot(results: dict, directory: Path, prefix: str = "") -> dict[str, str]:
    """The scatter of predicted against measured PSNR and the error-against-speed curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    cap = 80.0
    names = list(results["datasets"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.0), squeeze=False)
    for ax, name in zip(axes[0], names):
        d = results["datasets"][name]
        for label, runs, marker in (("fixed tolerances", d["fixed"], "."), ("targets", list(d["targets"].values()), "o")):
            p = [min(f["predicted"], cap) for r in runs for f in r["frames"] if math.isfinite(f["predicted"])]
            m = [min(f["psnr"], cap) for r in runs for f in r["frames"] if math.isfinite(f["predicted"])]
            ax.scatter(p, m, s=6 if marker == "." else 10, marker=marker, alpha=0.5, label=label)
        ax.plot([10, cap], [10, cap], "k-", lw=0.8)
        ax.plot([10, cap], [10 - SLACK_DB, cap - SLACK_DB], "k:", lw=0.8, label=f"predicted - {SLACK_DB:g} dB")
        ax.set_xlabel("predicted PSNR, dB")
        ax.set_ylabel("measured PSNR, dB")
        ax.set_title(f"{name}: {100 * (d['conservative_share'] or 0):.0f}% conservative", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    scatter = directory / f"{prefix}quality_predicted_vs_measured.png"
    fig.savefig(scatter, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.0), squeeze=False)
    for ax, name in zip(axes[0], names):
        d = results["datasets"][name]
        for metric in ("range", "cov", "colour"):
            for family, style in (("temporal", "--"), ("both", "-")):
                rows = [f for f in d["fixed"] if f["metric"] == metric and f["family"] == family]
                if rows:
                    ax.plot([min(r["min_psnr"], cap) for r in rows], [r["speedup"] for r in rows], style, marker=".",
                            label=f"{metric} ({family})")
        # The first pass's speed-ups, as the curves'.
        tp = [(min(r["min_psnr"], cap), r.get("speedup_first_pass", r["speedup"])) for r in d["targets"].values()]
        ax.plot(*zip(*tp), "k*", ms=9, label="targets 35/40/45 dB")
        ax.set_xlabel("worst frame's PSNR over the animation, dB")
        ax.set_ylabel("speed-up over tolerance 0")
        ax.set_yscale("log")
        ax.invert_xaxis()
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    curves = directory / f"{prefix}quality_error_vs_speed.png"
    fig.savefig(curves, dpi=110)
    plt.close(fig)
    return {"scatter": str(scatter), "curves": str(curves)}


def _fmt(x, digits=1) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def markdown(results: dict) -> str:
    """The section of BENCHMARKS.md."""
    lines = ["## Quality targets", "",
             f"Each animation (every step in order, one renderer, {results['image']} x {results['image']}) rendered "
             "for a PSNR target against the reference renderer, beside fixed tolerances of the data metrics "
             "(range, cov) and of the colour error. Speed-ups are total animation time against tolerance 0. "
             "*best fixed* is the fastest single fixed tolerance (any metric, temporal only or both "
             "tolerances equal) whose every frame meets the target. A first pass renders every animation "
             "once, one after another (the error-against-speed curves, the PSNR of every frame); then, for "
             f"each target, tolerance 0, the target and the {CANDIDATES} fastest fixed tolerances of the "
             "first pass that meet it take turns step by step, each from a fresh renderer, best of "
             f"{ROUNDS} rounds per step: the speed-ups in the table come from that (the last column, the "
             "best of each metric, from the first pass).", ""]
    share = results.get("conservative_share")
    lines += [f"Predictions are conservative (measured >= predicted - {results['slack_db']:g} dB) in "
              f"{_fmt(None if share is None else 100 * share)}% of all frames with a prediction.", ""]
    lines += ["| data set | brick | summaries MB (% of data) | target dB | frames at target | min / mean PSNR | "
              "speed-up | best fixed (metric, family, tol) | its speed-up | best range / cov / colour |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in results["datasets"].items():
        for target, t in d["targets"].items():
            b = t["best_fixed"]
            by = t["best_fixed_by_metric"]
            best = "none" if b is None else f"{b['metric']}, {b['family']}, {b['tol']:g}"
            its = "-" if b is None else f"{b['speedup']:.2f}x"
            per_metric = " / ".join("-" if by[m] is None else f"{by[m]:.2f}x" for m in ("range", "cov", "colour"))
            lines.append(
                f"| {name} | {d['brick']} | {d['summary_mb']:.3f} ({d['summary_percent']:.2f}%) | {float(target):g} | "
                f"{100 * t['share_at_target']:.0f}% | {_fmt(t['min_psnr'])} / {_fmt(t['mean_psnr'])} | "
                f"{t['speedup']:.2f}x | {best} | {its} | {per_metric} |")
    lines.append("")
    for name, d in results["datasets"].items():
        share = d.get("conservative_share_targets")
        lines.append(f"- {name}: {d['shape']}, brick {d['brick']}; tree {d['tree_mb']:.2f} MB "
                     f"({d['tree_percent']:.2f}% of data) of which summaries {d['summary_mb']:.3f} MB "
                     f"({d['summary_percent']:.2f}%); exact animation {d['exact_ms_total']:.0f} ms; target frames "
                     f"conservative {_fmt(None if share is None else 100 * share)}%")
    if "plots" in results:
        lines += ["", f"![predicted against measured PSNR]({results['plots']['scatter']})", "",
                  f"![error against speed]({results['plots']['curves']})"]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small data sizes and few tolerances (a smoke run)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    results = run(args.quick)
    prefix = "quick_" if args.quick else ""
    results["plots"] = {k: str(Path(v).resolve().relative_to(Path.cwd()) if Path(v).resolve().is_relative_to(Path.cwd()) else v)
                        for k, v in plot(results, args.out, prefix).items()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{prefix}quality.json").write_text(json.dumps(finite_or_str(results), indent=1, default=str))
    text = markdown(results)
    (args.out / f"{prefix}quality.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
