"""What every part of the harness shares: the frame settings (transfer function, camera, size,
sample step) every renderer is given, timing helpers, and the machine's description and image
error from tspvol's own modules (``tspvol.machine``, ``tspvol.quality``)."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import tspvol
from tspvol import machine as _machine
from tspvol import quality as _quality
from tspvol.quality import over_black

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

AZIMUTH, ELEVATION = 25.0, 20.0
STEP = 0.5  # sample distance along rays, world units, for every renderer


machine = _machine.describe
cpu_count = _machine.usable_cores
load_average = _machine.load_average


@dataclass(frozen=True)
class Look:
    """A transfer function written out so that any renderer can be given the same one: the
    colour table over ``range`` and the opacity points (value, alpha per unit world length)."""

    table: np.ndarray
    range: tuple[float, float]
    opacity: tuple[tuple[float, float], ...]

    def tspvol(self) -> tspvol.TransferFunction:
        return tspvol.TransferFunction(self.table, list(self.opacity), range=self.range)

    def to_json(self) -> dict:
        return {"table": self.table.tolist(), "range": list(self.range), "opacity": [list(p) for p in self.opacity]}


def look_for(tree: tspvol.Tree) -> Look:
    """Viridis over the data range; opacity rising from 0 just above the minimum to 3 / diagonal
    per unit length at the maximum (the grid box's diagonal in world units), so that few rays
    saturate."""
    lo, hi = tree.value_range
    table = tspvol.transfer.colormap_table("viridis")
    return Look(table, (float(lo), float(hi)), ((lo + 0.02 * (hi - lo), 0.0), (float(hi), 3.0 / tree.diagonal)))


def camera(tree: tspvol.Tree, azimuth: float = AZIMUTH, elevation: float = ELEVATION) -> tspvol.Camera:
    return tspvol.Camera.orbit(tree, azimuth=azimuth, elevation=elevation)


def camera_json(c: tspvol.Camera) -> dict:
    return {"position": list(c.position), "look_at": list(c.look_at), "up": list(c.up), "height": c.height}


def settings(tree: tspvol.Tree, size: int, cam: tspvol.Camera | None = None) -> tspvol.RenderSettings:
    """The frame every renderer of the harness draws: ``size`` x ``size``, the orbit camera at
    AZIMUTH and ELEVATION (or ``cam``), :func:`look_for`'s transfer function, step STEP, no
    shading."""
    return tspvol.RenderSettings(size, size, camera=cam if cam is not None else camera(tree),
                                 transfer_function=look_for(tree).tspvol(), step=STEP)


def renderer(tree: tspvol.Tree, size: int, cam: tspvol.Camera | None = None, **kw) -> tspvol.Renderer:
    """A fresh renderer (empty caches) of :func:`settings`; ``kw`` such as threads or
    memory_budget."""
    return tspvol.Renderer(tree, settings(tree, size, cam), **kw)


def median(values) -> float:
    return float(statistics.median(values))


def median_frame(frames: list[tspvol.Frame]) -> tspvol.Frame:
    return sorted(frames, key=lambda f: f.stats["ms"])[len(frames) // 2]


def fastest(frames: list[tspvol.Frame]) -> tspvol.Frame:
    """The frame of the shortest time: noise on a shared machine only ever adds time."""
    return min(frames, key=lambda f: f.stats["ms"])


def rotated(names: list, k: int) -> list:
    """``names`` starting at the ``k``-th (modulo their number): the order in which renderers
    take turns at round or step ``k``, so that none always goes first."""
    k %= len(names)
    return names[k:] + names[:k]


def take_turns(tasks: dict, rounds: int) -> None:
    """Calls every task once per round (``task(round)``), the order rotating by one each round."""
    for i in range(rounds):
        for name in rotated(list(tasks), i):
            tasks[name](i)


def msps_per_core(samples: int, ms: float, threads: int) -> float:
    """Millions of samples per second per thread."""
    return samples / (ms / 1e3) / threads / 1e6


def quality(rgb: np.ndarray, reference_rgb: np.ndarray) -> dict:
    """``tspvol.quality.compare`` of an RGB image over black (a peer's may leave [0, 1]: it is
    clipped, as a display would) against the reference: psnr (dB, inf when identical), ssim,
    flip (mean LDR-FLIP, None without the flip-evaluator package) and max_abs."""
    rgb = np.clip(np.asarray(rgb, dtype=np.float32), 0.0, 1.0)
    return _quality.compare(reference_rgb, rgb)


def fmt_flip(f) -> str:
    return "-" if f is None else f"{f:.4f}"


def frame_quality(frame: tspvol.Frame, reference_rgb: np.ndarray) -> dict:
    return quality(over_black(frame), reference_rgb)


def save_png(path: Path, rgb: np.ndarray) -> None:
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.clip(np.rint(np.clip(rgb, 0, 1) * 255), 0, 255).astype(np.uint8))


def fmt_psnr(p) -> str:
    if p is None:
        return "-"
    p = float(p)
    return "inf" if math.isinf(p) else f"{p:.1f}"


def finite_or_str(x):
    """JSON has no infinity."""
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    if isinstance(x, dict):
        return {k: finite_or_str(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_str(v) for v in x]
    return x
