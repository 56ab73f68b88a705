"""Error against speed: both tolerances swept on each data set, every point's speed-up taken
beside its own tolerance-0 baseline in the same run and paired with its image error."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import tspvol
from tspvol.quality import mse, over_black, psnr_of_mse

from common import median_frame, renderer

# Coefficient-of-variation tolerances (the paper's metric): a log grid from 0.001 that takes in
# the paper's values (0.001 to 0.95).
TOLERANCES = [0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 0.8, 0.95]
QUICK_TOLERANCES = [0.0, 0.01, 0.1, 0.8]


def sweep_dataset(tree: tspvol.Tree, size: int, tolerances: list[float], repeats: int) -> dict:
    """Both sweeps on one tree. The tolerances take turns (frame by frame, the order rotating) so
    that a drift in the machine's load does not favour one end of the curve."""
    steps = tree.steps
    t_mid = steps // 2
    r = renderer(tree, size)
    references = [over_black(r.render_reference(t)).astype(np.float64) for t in range(steps)]
    n = len(tolerances)

    # Spatial: one step, cold cache, the median of `repeats` frames per tolerance.
    frames: list[list] = [[] for _ in tolerances]
    for i in range(repeats * n):
        k = (i // n + i) % n  # every tolerance once per round, starting one further each round
        r.clear_cache()
        frames[k].append(r.render(t_mid, tolerances[k], 0.0))
    spatial = []
    for ts, fs in zip(tolerances, frames):
        f = median_frame(fs)
        spatial.append({"tol": ts, "ms": f.stats["ms"], "psnr": psnr_of_mse(mse(over_black(f), references[t_mid])),
                        "items_mean": f.stats["items_mean"], "items_data": f.stats["items_data"]})
    for row in spatial:
        row["speedup"] = spatial[0]["ms"] / row["ms"]

    # Temporal: every step in order, one renderer per tolerance, all advancing together.
    renderers = [renderer(tree, size, memory_budget="256MB") for _ in tolerances]
    totals, errors, reused = [0.0] * n, [[] for _ in tolerances], [0] * n
    for t in range(steps):
        for j in range(n):
            k = (t + j) % n
            f = renderers[k].render(t, 0.0, tolerances[k])
            totals[k] += f.stats["ms"]
            reused[k] += f.stats["images_reused"]
            errors[k].append(mse(over_black(f), references[t]))
    temporal = [{"tol": tt, "ms_total": total, "ms_per_step": total / steps, "psnr": psnr_of_mse(float(np.mean(err))),
                 "min_psnr": psnr_of_mse(max(err)), "images_reused": used}
                for tt, total, err, used in zip(tolerances, totals, errors, reused)]
    for row in temporal:
        row["speedup"] = temporal[0]["ms_total"] / row["ms_total"]
    return {"step": t_mid, "steps": steps, "size": size, "spatial": spatial, "temporal": temporal}


PSNR_CAP = 100.0  # images closer than this to the reference are drawn at the cap


def plot(results: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=False)
    for ax, kind, title in ((axes[0], "spatial", "spatial tolerance (one step, cold cache)"),
                            (axes[1], "temporal", "temporal tolerance (every step in order)")):
        for name, d in results.items():
            rows = d[kind]
            x = [min(r["psnr"], PSNR_CAP) for r in rows]
            y = [r["speedup"] for r in rows]
            (line,) = ax.plot(x, y, marker="o", ms=4, label=name)
            last = None
            for r, xi, yi in zip(rows, x, y):
                if r["tol"] and (last is None or abs(xi - last) > 4):
                    ax.annotate(f"{r['tol']:g}", (xi, yi), textcoords="offset points", xytext=(3, 3), fontsize=7,
                                color=line.get_color())
                    last = xi
        ax.set_xlabel(f"PSNR against the reference renderer, dB (>= {PSNR_CAP:g} drawn at {PSNR_CAP:g})")
        ax.set_ylabel("speed-up over tolerance 0 (log scale)")
        ax.set_yscale("log")
        ax.set_yticks([0.5, 1, 2, 5, 10, 20, 50])
        ax.get_yaxis().set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.get_yaxis().set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(title, fontsize=10)
        ax.invert_xaxis()
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("tspvol: speed-up against image error (labels: tolerance, metric cov)", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
