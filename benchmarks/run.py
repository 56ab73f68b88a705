"""The benchmark harness, every figure measured side by side in one run:

- the machine's ceiling (memory bandwidth, a plain compiled ray march) and tspvol's samples per
  second per core (``ceiling.py``);
- tspvol beside VTK (CPU and GPU ray casters) and yt on a 256^3 step and over the shock
  animation, images saved beside ours (``peers.py``; peers from ``make bench-peers``);
- the paper's tables on the three built-in data sets (``tables.py``) and, when
  ``make bench-data`` has cached it, on PyClaw's shock-bubble simulation (``simdata.py``);
- speed-up against image error for both tolerances (``sweep.py``);
- speed where scientists look: sparse and shaded frames, the dense frame, a 512^3 step and
  reused frames, beside VTK (``speed.py``);
- quality targets against fixed tolerances of the three metrics (``quality.py``);
- a build and frames on a Dask cluster of 1 and 2 workers, and a model of larger clusters
  (``distributed.py``; ``--no-distributed`` skips it).

Writes ``benchmarks/results/latest.json`` (and PNGs beside it) and regenerates ``BENCHMARKS.md``.

    python benchmarks/run.py            # full run (paper sizes; about an hour on 2 cores)
    python benchmarks/run.py --quick    # small sizes, no peers, a smoke run (results/quick.*)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import tspvol  # noqa: E402

import ceiling  # noqa: E402
import distributed  # noqa: E402
import peers  # noqa: E402
import quality  # noqa: E402
import report  # noqa: E402
import simdata  # noqa: E402
import speed  # noqa: E402
import sweep  # noqa: E402
import tables  # noqa: E402
import out_of_core  # noqa: E402
import viewer  # noqa: E402
from common import RESULTS, ROOT, cpu_count, finite_or_str, load_average, machine  # noqa: E402


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def limits(bw: dict, single: dict) -> dict:
    """How far the 256^3 frame is from what memory bandwidth allows."""
    read = max(v for k, v in bw.items() if k.startswith("read_gbs_") or k == "numpy_read_gbs")
    read_1 = max(bw.get("read_gbs_1t", 0.0), bw["numpy_read_gbs"])
    volume_bytes = 4 * single["shape"][1] * single["shape"][2] * single["shape"][3]
    floor_ms = volume_bytes / (read * 1e9) * 1e3
    streaming = read_1 * 1e9 / 32 / 1e6  # 8 float32 corners per sample, nothing reused
    ref1 = single["tspvol_reference_1thread"]["msps_per_thread"]
    return {"read_gbs": read, "read_gbs_1core": read_1, "volume_mb": volume_bytes / 1e6, "floor_ms": floor_ms,
            "reference_over_floor": single["tspvol_reference"]["ms"] / floor_ms,
            "streaming_msps_per_core": streaming, "reference_msps_per_core": ref1,
            "reference_fraction_of_streaming": ref1 / streaming}


#: Outputs of the harness itself: changes to them do not make the measured code differ from the commit.
OUTPUTS = ("BENCHMARKS.md", "benchmarks/results/")


def source() -> dict:
    """The commit being measured (``git rev-parse HEAD``) and the tracked files that differ
    from it, outputs of the harness left out; commit None outside a git checkout."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        status = git("status", "--porcelain", "--untracked-files=no").splitlines()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "changed": []}
    changed = [line[3:] for line in status if not line[3:].startswith(OUTPUTS)]
    return {"commit": commit, "changed": changed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small data sizes, no peers (a smoke run, under a minute)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--markdown", type=Path, default=None,
                    help="where to write the report (default BENCHMARKS.md, or results/quick.md with --quick)")
    ap.add_argument("--no-peers", action="store_true", help="skip VTK and yt even if installed")
    ap.add_argument("--no-distributed", action="store_true", help="skip the Dask cluster section (about 15 minutes)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    command = "python benchmarks/run.py" + "".join(
        f" --{flag}" for flag, on in (("quick", args.quick), ("no-peers", args.no_peers),
                                      ("no-distributed", args.no_distributed)) if on)
    results: dict = {"date": dt.date.today().isoformat(), "started": dt.datetime.now().astimezone().isoformat(timespec="minutes"),
                     "source": source(), "machine": machine(), "tspvol": getattr(tspvol, "__version__", "?"),
                     "load_start": load_average(), "quick": args.quick, "datasets": {}}
    cached = simdata.load()

    log("ceiling: memory bandwidth")
    bw = ceiling.bandwidth(128 if args.quick else 512, 3 if args.quick else 5)
    log("peers: one step, then the shock animation")
    only = () if args.no_peers else None
    results["peers"] = peers.run(args.quick, only)
    ran = any(p["ok"] for part in results["peers"].values() for p in part["peers"].values())
    results["commands"] = (["make bench-peers"] if ran else []) + \
                          (["make bench-data"] if cached is not None and not args.quick else []) + [command]
    results["ceiling"] = {"bandwidth": bw, "cores": cpu_count(), "limits": limits(bw, results["peers"]["single"])}

    series = {name: tables.make(name, args.quick) for name in tables.DATASETS}
    for name, spec in tables.DATASETS.items():
        t0 = time.perf_counter()
        results["datasets"][name] = tables.bench(series[name], spec, args.quick)
        log(f"tables {name}: {time.perf_counter() - t0:.1f} s")
    if cached is not None and not args.quick:
        data, meta = cached
        t0 = time.perf_counter()
        results["simulation"] = {"meta": meta, "tables": tables.bench(data, tables.SIMULATION, False)}
        log(f"tables simulation: {time.perf_counter() - t0:.1f} s")

    results["sweep"] = {}
    if cached is not None and not args.quick:
        series["shock_bubble (PyClaw)"] = cached[0]
    for name, data in series.items():
        t0 = time.perf_counter()
        tree = tspvol.build(data, metric="cov", progress=False)
        results["sweep"][name] = sweep.sweep_dataset(tree, tables.IMAGE, sweep.QUICK_TOLERANCES if args.quick else sweep.TOLERANCES,
                                                     1 if args.quick else 3)
        log(f"sweep {name}: {time.perf_counter() - t0:.1f} s")
    plot = args.out / ("quick_error_vs_speed.png" if args.quick else "error_vs_speed.png")
    sweep.plot(results["sweep"], plot)
    results["plot"] = str(plot.resolve())

    log("out of core: Table 9 and a series larger than the budget")
    results["out_of_core"] = out_of_core.main(["--quick"] if args.quick else [])

    log("viewer: playback")
    results["viewer"] = viewer.playback(args.quick)

    log("speed: sparse, shaded, dense, large and reused frames")
    results["speed"] = speed.run(args.quick)
    log("quality: targets against fixed tolerances")
    results["quality"] = quality.run(args.quick, log)
    prefix = "quick_" if args.quick else ""
    results["quality"]["plots"] = {k: str(Path(v).resolve()) for k, v in quality.plot(results["quality"], args.out, prefix).items()}
    if args.no_distributed:
        results["distributed"] = {"skipped": "run with --no-distributed"}
    else:
        log("distributed: a LocalCluster of 1 and 2 workers")
        results["distributed"] = distributed.run(args.quick)

    results["seconds"] = time.perf_counter() - started
    results["load_end"] = load_average()
    out_json = args.out / ("quick.json" if args.quick else "latest.json")
    results["json"] = str(out_json.resolve().relative_to(ROOT)) if out_json.resolve().is_relative_to(ROOT) else str(out_json)
    out_json.write_text(json.dumps(finite_or_str(results), indent=1, default=str))
    md = args.markdown or (args.out / "quick.md" if args.quick else ROOT / "BENCHMARKS.md")
    report.write(results, md)
    log(f"wrote {md} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
