"""What tspvol promises about a store (docs/store.md, "What tspvol promises"), tested as a
hostile but legitimate user would:

* corruption fuzzer: seeded random damage (``store_corruption.py``: chunks swapped, copied,
  truncated, extended sparse to GBs, deleted, replaced by FIFOs, folders and symbolic links;
  every metadata field and table edited, tables rewritten with valid checksums, files from
  another store) -- every outcome is a typed ``tspvol.errors`` error, or frames and steps equal
  to those of the undamaged store, value for value. ``TSPVOL_FUZZ_CASES`` (``make fuzz``) runs
  more cases than CI's;
* crash consistency: ``tspvol build`` killed with SIGKILL at random moments, and at the moments
  that matter (chunks half written, metadata written, between the two renames), leaves the
  old store, the new store, or nothing that opens (with the old store beside it, which
  ``verify --repair`` puts back); the next build succeeds and leaves nothing behind;
* soak: thousands of frames with random settings under a small memory budget keep the cache
  within its budget and the process's memory flat;
* ``tspvol verify``: exit 0 and "sound" for a sound store, 1 and one line per damaged file
  otherwise, 2 for a missing store or bad arguments; ``--repair`` removes or restores what
  killed builds left.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001
import store_corruption as damage
from tspvol import _core
from tspvol import errors as E

BRICK = 8
FRAMES = [(0, 0.0, 0.0), (2, 0.0, 0.0), (3, 0.0, 0.02), (1, 0.01, 0.01)]
SIZE = (24, 20)


def series(seed, T=4, nz=9, ny=10, nx=21):
    return tspvol.datasets.shock_wave(nx=nx, ny=ny, nz=nz, steps=T, seed=seed)


def renderer(tree):
    tf = tspvol.TransferFunction(opacity=[(0.0, 0.05), (2.0, 0.3), (4.0, 0.5)])
    return tspvol.Renderer(tree, *SIZE, transfer_function=tf, prefetch=False)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A store, a second one of the same shape from other data, and the undamaged store's
    frames and steps."""
    root = tmp_path_factory.mktemp("pristine")
    data = series(0)
    path, other = str(root / "a.tsp"), str(root / "b.tsp")
    tspvol.build(data, path, brick=BRICK, progress=False)
    tspvol.build(series(1) * 1.5 + 0.25, other, brick=BRICK, progress=False)
    tree = tspvol.open(path)
    r = renderer(tree)
    frames = {f: r.render(f[0], f[1], f[2]).image for f in FRAMES}
    assert all(np.any(img[..., 3] > 0.05) for img in frames.values())  # frames that show something
    return path, other, data, frames


def outcome(path, data, frames):
    """'refused' when the store does not open, else the number of frames and steps that
    failed with a typed error; everything else that reads must equal the undamaged store."""
    try:
        tree = tspvol.open(path)
    except E.TspvolError:
        return "refused"
    failed = 0
    r = renderer(tree)
    for f, expected in frames.items():
        try:
            image = r.render(f[0], f[1], f[2]).image
        except E.TspvolError:
            failed += 1
            continue
        assert np.array_equal(image, expected), f"frame {f} differs"
    for t in range(data.shape[0]):
        try:
            step = tree.read_step(t)
        except E.TspvolError:
            failed += 1
            continue
        assert np.array_equal(step, data[t]), f"step {t} differs"
    return failed


def fuzz_cases():
    return int(os.environ.get("TSPVOL_FUZZ_CASES", "90"))


def test_every_damaged_store_fails_with_a_typed_error_or_reads_exactly(pristine, tmp_path):
    path, other, data, frames = pristine
    rng = np.random.default_rng(20240611)
    seen = {c.__name__: [0, 0] for c in damage.CORRUPTIONS}  # cases, cases found
    for case in range(fuzz_cases()):
        corrupt = damage.CORRUPTIONS[case % len(damage.CORRUPTIONS)]
        copy = str(tmp_path / f"case{case}.tsp")
        shutil.copytree(path, copy, symlinks=True)
        what = corrupt(rng, copy, other)
        try:
            result = outcome(copy, data, frames)
        except AssertionError as exc:
            raise AssertionError(f"case {case} ({what}): {exc}") from None
        except Exception as exc:  # noqa: BLE001 - anything but a typed error is a finding
            raise AssertionError(f"case {case} ({what}): {type(exc).__name__}: {exc}") from None
        seen[corrupt.__name__][0] += 1
        seen[corrupt.__name__][1] += result == "refused" or result > 0
        shutil.rmtree(copy)
    print("\ncorruption fuzzer (cases, found):", json.dumps(seen))
    # Damage that changes what a chunk or table holds is always found. Edits of an array's
    # metadata may leave the meaning alone (its dimension names), and a file from the other
    # store may be the same (its `nodes` and `spans` tables): then the reads were exact above.
    for name in ["swap_chunks", "copy_chunk", "truncate_chunk", "sparse_chunk",
                 "delete_chunk", "flip_bytes", "fifo_chunk", "folder_chunk", "flip_endianness",
                 "rewrite_table", "fifo_metadata", "edit_store_metadata"]:
        cases, found = seen[name]
        assert found == cases, (name, seen[name])


@pytest.mark.parametrize("pair", range(20))
def test_a_chunk_in_another_place_names_its_leaf_step_and_file(pristine, tmp_path, pair):
    path, other, data, frames = pristine
    copy = str(tmp_path / "s.tsp")
    shutil.copytree(path, copy)
    rng = np.random.default_rng(pair)
    files = damage.brick_chunks(copy)
    a, b = rng.choice(len(files), 2, replace=False)
    while open(files[a], "rb").read() == open(files[b], "rb").read():  # the same values: the same brick
        a, b = rng.choice(len(files), 2, replace=False)
    if pair % 2:
        shutil.copyfile(files[a], files[b])
    else:
        os.rename(files[a], files[b] + ".x")
        os.rename(files[b], files[a])
        os.rename(files[b] + ".x", files[b])
    tree = tspvol.open(copy)
    leaf, t = (int(p) for p in os.path.relpath(files[b], copy).split(os.sep)[2:4])
    with pytest.raises(E.StoreError, match=rf"leaf {leaf} at step {t} \(chunk bricks/c/{leaf}/{t}/0/0/0\) is not the chunk"):
        tree._core.read_brick(leaf, t)


# --------------------------------------------------------------------------- crash consistency
BUILD_SCRIPT = "import sys; from tspvol.cli import main; main(sys.argv[1:])"


def _build_process(npy, target):
    return subprocess.Popen([sys.executable, "-c", BUILD_SCRIPT, "build", npy, "-o", target, "--brick", str(BRICK),
                             "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _state(target, datasets):
    """Which of ``datasets`` the store at ``target`` holds (its index), or None when nothing
    at ``target`` opens."""
    try:
        tree = tspvol.open(target)
    except (E.StoreNotFoundError, E.StoreError):
        return None
    steps = np.stack([tree.read_step(t) for t in range(tree.shape[0])])
    matches = [i for i, d in enumerate(datasets) if d.shape == steps.shape and np.array_equal(d, steps)]
    assert len(matches) == 1, "the store at the target is neither the old nor the new one"
    problems, _, _ = _core.verify_store(target)
    assert all("no longer runs" in p for p in problems), problems
    return matches[0]


def _wait_for(condition, proc, limit=60.0):
    clock = time.monotonic()
    while not condition() and proc.poll() is None and time.monotonic() - clock < limit:
        time.sleep(0.001)


def test_a_build_killed_anywhere_leaves_the_old_store_the_new_one_or_nothing(tmp_path):
    datasets = [series(s, T=5, nz=9, ny=10, nx=21) for s in (2, 3)]
    npys = []
    for i, d in enumerate(datasets):
        npys.append(str(tmp_path / f"in{i}.npy"))
        np.save(npys[-1], d)
    target = str(tmp_path / "s.tsp")
    clock = time.monotonic()
    proc = _build_process(npys[0], target)
    assert proc.wait() == 0, proc.stderr.read().decode()
    full = time.monotonic() - clock
    rng = np.random.default_rng(7)
    held = 0  # the dataset the store holds
    moments = ["any", "bricks", "metadata", "moved aside"]
    kills = {m: 0 for m in moments}
    states = {"old": 0, "new": 0, "none": 0}
    for i in range(20):
        new = 1 - held
        proc = _build_process(npys[new], target)
        partial = f"{target}.partial-{proc.pid}"
        moment = moments[i % len(moments)]
        if moment == "any":
            time.sleep(rng.uniform(0.0, full))
        elif moment == "bricks":
            _wait_for(lambda: len(glob.glob(f"{partial}/bricks/c/*/*")) > int(rng.integers(1, 40)), proc)
        elif moment == "metadata":
            _wait_for(lambda: os.path.exists(f"{partial}/zarr.json"), proc)
        else:
            _wait_for(lambda: os.path.exists(f"{target}.old-{proc.pid}"), proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills[moment] += 1
        state = _state(target, datasets)
        if state is None:
            states["none"] += 1
            # Between the two renames: the old store is beside the target, and repair puts it back.
            if glob.glob(f"{target}.old-{proc.pid}"):
                done = _core.repair_store(target)
                assert done and done[0].startswith("restored"), done
                assert _state(target, datasets) == held
        else:
            states["old" if state == held else "new"] += 1
            held = state
        # The next build succeeds, and what the killed one left is gone.
        build = datasets[1 - held]
        tspvol.build(build, target, brick=BRICK, progress=False)
        held = 1 - held
        assert _state(target, datasets) == held
        assert not glob.glob(f"{target}.partial-*") and not glob.glob(f"{target}.old-*")
    print(f"\nbuild killed {sum(kills.values())} times ({kills}); left {states}; a full build takes {full:.2f} s")
    assert states["old"] > 0 and states["new"] + states["none"] > 0


# --------------------------------------------------------------------------- soak
def _rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_a_long_session_under_a_small_budget_stays_within_it_and_flat(tmp_path):
    data = series(4, T=8, nz=19, ny=17, nx=29)
    path = str(tmp_path / "soak.tsp")
    tree = tspvol.build(data, path, brick=BRICK, progress=False)
    tree = tspvol.open(path)
    brick_bytes = (BRICK + 3) ** 3 * 4
    budget = 6 * brick_bytes + 4 * SIZE[0] * SIZE[1] * 16
    r = tspvol.Renderer(tree, *SIZE, memory_budget=budget)
    rng = np.random.default_rng(11)
    frames, rss = 2000, []
    for i in range(frames):
        if i % 50 == 0:
            camera = tspvol.Camera.orbit(tree, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                                         zoom=float(rng.uniform(0.7, 1.5)), fov=None if rng.random() < 0.5 else 40.0)
            r.settings = r.settings.replace(camera=camera, shading=bool(rng.random() < 0.5),
                                            step=float(rng.choice([0.5, 0.8, 1.0])))
        frame = r.render(int(rng.integers(data.shape[0])), float(rng.choice([0.0, 0.01, 0.05])),
                         float(rng.choice([0.0, 0.01, 0.1])))
        usage = r.cache_usage
        assert usage["bytes"] <= budget, (i, usage)
        assert frame.image.shape == (SIZE[1], SIZE[0], 4)
        if i % 20 == 0:
            rss.append(_rss_bytes())
    late = rss[len(rss) // 2:]
    spread = max(late) - min(late)
    print(f"\nsoak: {frames} frames, budget {budget} bytes, RSS over the last half {min(late) / 1e6:.1f} to "
          f"{max(late) / 1e6:.1f} MB")
    assert spread < 4e6, f"RSS grew by {spread / 1e6:.1f} MB over the last {len(late) * 20} frames"


# --------------------------------------------------------------------------- tspvol verify
def _cli(*args):
    run = subprocess.run([sys.executable, "-c", BUILD_SCRIPT, *args], capture_output=True, text=True)
    return run.returncode, run.stdout, run.stderr


def test_verify_reports_each_damaged_file_and_repair_tidies(pristine, tmp_path):
    path, other, data, frames = pristine
    copy = str(tmp_path / "s.tsp")
    shutil.copytree(path, copy)
    code, out, err = _cli("verify", copy)
    assert code == 0 and out.strip().endswith("sound"), (out, err)
    files = damage.brick_chunks(copy)
    shutil.copyfile(files[0], files[5])
    os.remove(files[7])
    code, out, err = _cli("verify", copy)
    lines = out.strip().splitlines()
    assert code == 1, (out, err)
    assert len(lines) == 3 and lines[-1].endswith("2 problems")
    assert os.path.relpath(files[5], copy) in lines[0] and "content hash" in lines[0]
    assert os.path.relpath(files[7], copy) in lines[1] and "missing" in lines[1]
    # A table rewritten with a valid checksum: the store does not open, the line names the file.
    shutil.rmtree(copy)
    shutil.copytree(path, copy)
    damage.rewrite_table(np.random.default_rng(0), copy, other)
    code, out, _ = _cli("verify", copy)
    assert code == 1 and "does not open" in out and "/c/0" in out.splitlines()[0]
    # Nothing there, or a bad option: exit 2.
    assert _cli("verify", str(tmp_path / "none.tsp"))[0] == 2
    assert _cli("verify", copy, "--no-such-option")[0] == 2
    # Leftovers of dead builds: reported; --repair puts a moved-aside store back and removes the rest.
    shutil.rmtree(copy)
    dead = subprocess.Popen(["true"])
    dead.wait()
    shutil.copytree(path, f"{copy}.old-{dead.pid}")
    os.makedirs(f"{copy}.partial-{dead.pid}/bricks")
    code, out, err = _cli("verify", copy)
    assert code == 2 and "--repair" in err
    code, out, err = _cli("verify", copy, "--repair")
    assert code == 0 and out.startswith("restored") and "removed" in out and out.strip().endswith("sound"), (out, err)
    assert os.listdir(tmp_path) == ["s.tsp"]
    assert np.array_equal(tspvol.open(copy).read_step(1), data[1])
