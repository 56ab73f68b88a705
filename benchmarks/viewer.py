"""Playback in the viewer: frames per second that `tspvol serve` delivers while a client plays
the built-in shock at 384 x 384, asking for the next step as soon as a frame arrives (the
page's upper bound; the page then paces to its fps setting)."""

from __future__ import annotations

import json
import time

import httpx

import tspvol
from tspvol.server import create_app, running

SIZE = 384


def playback(quick: bool, loops: int = 2) -> dict:
    data = tspvol.datasets.shock_wave(**({"nx": 128, "ny": 32, "nz": 32, "steps": 8} if quick else {}))
    tree = tspvol.build(data, metric="cov", progress=False)
    steps = tree.steps
    out: dict = {"size": SIZE, "steps": steps, "shape": list(tree.shape), "loops": []}
    with running(create_app(tree, data=data, title="shock_wave")) as url, httpx.Client(base_url=url, timeout=60) as client:
        for tt in (0.01, 0.0):
            for loop in range(loops + 1):  # the first loop fills the caches
                start = time.perf_counter()
                ms, reused, ahead = [], 0, 0
                for t in range(steps):
                    r = client.get(f"/api/frame?sid=bench{int(tt * 100)}&t={t}&tt={tt}&w={SIZE}&h={SIZE}&ahead=4")
                    r.raise_for_status()
                    meta = json.loads(r.headers["x-tspvol-frame"])
                    ms.append(meta["ms"])
                    reused += meta["images_reused"]
                    ahead += bool(meta.get("ahead"))
                seconds = time.perf_counter() - start
                out["loops"].append({"temporal_tol": tt, "loop": loop, "warm": loop > 0, "fps": steps / seconds,
                                     "mean_core_ms": sum(ms) / steps, "images_reused": reused, "rendered_ahead": ahead})
    warm = [l for l in out["loops"] if l["warm"] and l["temporal_tol"] == 0.01]
    out["warm_fps"] = min(l["fps"] for l in warm)
    out["exact_fps"] = min(l["fps"] for l in out["loops"] if l["warm"] and l["temporal_tol"] == 0.0)
    return out


def markdown(v: dict) -> list[str]:
    lines = [f"## The viewer: playback at {v['size']} x {v['size']}", "",
             f"`tspvol serve` on the built-in shock ({v['shape'][3]} x {v['shape'][2]} x {v['shape'][1]}, {v['steps']} steps, "
             "metric cov), one client asking for step t + 1 as soon as step t arrives, render-ahead 4 steps, JPEG frames "
             "over HTTP on loopback. The first loop fills the caches; the floor is 10 frames per second once warm.", "",
             "| temporal tol | loop | frames/s | core ms per frame | images reused | frames rendered ahead |",
             "|---|---|---|---|---|---|"]
    for l in v["loops"]:
        lines.append(f"| {l['temporal_tol']:g} | {'warm' if l['warm'] else 'cold'} {l['loop']} | {l['fps']:.1f} | "
                     f"{l['mean_core_ms']:.1f} | {l['images_reused']} | {l['rendered_ahead']} / {v['steps']} |")
    lines += ["", f"Warm playback at temporal tolerance 0.01: **{v['warm_fps']:.1f} frames/s** (exact frames, tolerance 0: "
              f"{v['exact_fps']:.1f} frames/s).", ""]
    return lines


if __name__ == "__main__":
    print(json.dumps(playback(False), indent=1))
