"""tspvol on a Dask cluster: a LocalCluster on loopback (two worker processes of one thread
each, started once for the module), against the same work done in this process.

- a build on the cluster gives the local build's statistics to the bit and its chunk files
  byte for byte (from an array, a dask array and a reader; odd sizes, spacing, missing voxels);
  a build that fails on a worker leaves nothing that opens;
- animations over step ranges per worker give the local frames, at tolerance 0 and above, also
  when a worker is killed in the middle, and under a budget too small for the bricks;
- sort-last frames (subtrees owned by workers) give the local frames and the same items and
  reuse counts summed over the workers;
- bad and silent scheduler addresses are refused with exit code 2.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tspvol
from tspvol.errors import ClusterError, NonFiniteError

pytest.importorskip("distributed")

from tspvol.distributed.render import ownership, runs  # noqa: E402


def series(steps=6, nx=29, ny=14, nz=11, missing=True):
    data = tspvol.datasets.shock_wave(nx=nx, ny=ny, nz=nz, steps=steps).astype(np.float32)
    if missing:
        data[:, :3, :4, :5] = np.nan  # a missing corner (land), in every step
        data[2, 5, 6, 7] = np.nan  # and one voxel at one step only
    return data


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def same_stats(a, b) -> None:
    sa, sb = a.stats(), b.stats()
    for k in sa:
        assert np.array_equal(sa[k], sb[k], equal_nan=True), k


class StepReader:
    """A reader as tspvol.readers make them: the workers read their steps themselves."""

    def __init__(self, data, fail_at=None):
        self.data, self.fail_at = data, fail_at
        self.shape, self.dtype = data.shape, data.dtype
        self.description = "test reader"
        self.spacing = (0.5, 1.0, 2.0)

    def read_step(self, t):
        if t == self.fail_at:
            raise OSError(f"step {t} cannot be read")
        return self.data[t]


def test_a_build_on_the_cluster_equals_the_local_build_chunk_for_chunk(client, tmp_path):
    data = series()
    local = tspvol.build(data, tmp_path / "local.tsp", brick=8, spacing=(0.5, 1.0, 2.0), progress=False)
    inputs = {
        "array": data,
        "dask": __import__("dask.array").array.from_array(data, chunks=(2, 7, -1, -1)),
        "reader": StepReader(data),
    }
    for name, source in inputs.items():
        built = tspvol.build(source, tmp_path / f"{name}.tsp", brick=8, spacing=(0.5, 1.0, 2.0), client=client,
                             progress=False)
        same_stats(built, local)
        reopened = tspvol.open(tmp_path / f"{name}.tsp")
        same_stats(reopened, local)
        assert reopened.metadata["built_by_workers"] == 2
        a, b = files(tmp_path / "local.tsp"), files(tmp_path / f"{name}.tsp")
        del a["zarr.json"], b["zarr.json"]  # the metadata says when and how it was built
        assert a == b, name
        assert sum(k.startswith("bricks/c/") for k in a) == len(local.nodes()["node"][local.nodes()["leaf"]]) * 6
    for t in range(6):
        np.testing.assert_array_equal(reopened.read_step(t), data[t])


class LateReader(StepReader):
    """Step ``slow_at`` is read slowly and step ``fail_at`` fails once that read has begun, so
    that a task is still writing when the build fails."""

    def __init__(self, data, fail_at, slow_at, signal):
        super().__init__(data, fail_at)
        self.slow_at, self.signal = slow_at, str(signal)

    def read_step(self, t):
        if t == self.slow_at:
            Path(self.signal).touch()
            time.sleep(1.5)
            Path(self.signal + ".done").touch()
        elif t == self.fail_at:
            deadline = time.monotonic() + 20
            while not Path(self.signal).exists() and time.monotonic() < deadline:
                time.sleep(0.01)
        return super().read_step(t)


def test_a_failed_build_waits_for_the_tasks_still_writing(client, tmp_path):
    """The task writing step 4 runs on after step 3 failed: the build raises, and removes its
    partial folder, only once that task has ended (a write racing the removal could leave the
    folder behind), and nothing is left."""
    store = tmp_path / "store"
    store.mkdir()
    reader = LateReader(series(steps=5), fail_at=3, slow_at=4, signal=tmp_path / "slow-read-begun")
    with pytest.raises(OSError, match="step 3 cannot be read"):
        tspvol.build(reader, store / "s.tsp", brick=8, client=client, progress=False)
    assert (tmp_path / "slow-read-begun").exists(), "the slow read ran beside the failing one"
    assert (tmp_path / "slow-read-begun.done").exists(), "the build did not wait for the task still running"
    assert os.listdir(store) == []


def test_a_failed_build_on_the_cluster_leaves_nothing(client, tmp_path):
    data = series(steps=5)
    target = tmp_path / "s.tsp"
    with pytest.raises(OSError, match="step 3 cannot be read"):
        tspvol.build(StepReader(data, fail_at=3), target, brick=8, client=client, progress=False)
    bad = data.copy()
    bad[4, 1, 2, 3] = np.inf
    with pytest.raises(NonFiniteError, match="step 4"):
        tspvol.build(bad, target, brick=8, client=client, progress=False)
    assert os.listdir(tmp_path) == []
    # A store that was there stays as it was.
    tspvol.build(data, target, brick=8, client=client, progress=False)
    with pytest.raises(NonFiniteError):
        tspvol.build(bad, target, brick=8, client=client, progress=False)
    assert sorted(os.listdir(tmp_path)) == ["s.tsp"]
    assert tspvol.open(target).shape == data.shape


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("stores") / "run.tsp"
    tspvol.build(series(steps=8, nx=33, ny=17, nz=15), path, brick=8, spacing=(1.0, 0.75, 1.5), progress=False)
    return tspvol.open(path)


def settings_for(tree, **changes):
    tf = tspvol.TransferFunction("viridis", [(0.2, 0.0), (0.9, 0.08), (1.6, 0.2)], range=(0.0, 1.6))
    return tspvol.RenderSettings(48, 40, tspvol.Camera.orbit(tree, azimuth=35, elevation=25), tf, **changes)


def local_frames(tree, settings, steps, ts, tt, budget=None):
    r = tspvol.Renderer(tree, settings, memory_budget=budget)
    return [r.render(t, ts, tt) for t in steps]


@pytest.mark.parametrize("ts, tt", [(0.0, 0.0), (0.05, 0.02)])
def test_an_animation_over_step_ranges_equals_the_local_one(client, store, ts, tt):
    settings = settings_for(store)
    want = local_frames(store, settings, range(8), ts, tt)
    r = tspvol.Renderer(store, settings, client=client)
    got = list(r.iter_time(range(8), ts, tt))
    assert [f.t for f in got] == list(range(8))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
        for k in ("items_mean", "items_data", "items_skipped"):
            assert g.stats[k] == w.stats[k]
    if tt > 0:
        # Each worker's range starts cold and then reuses what its steps share.
        assert sum(f.stats["images_reused"] for f in got) > 0


def test_a_worker_killed_in_the_middle_of_an_animation_still_gives_every_frame(client, store, monkeypatch):
    from tspvol.distributed import render as cluster_render

    monkeypatch.setattr(cluster_render, "FRAMES_PER_TASK", 2)
    settings = settings_for(store)
    want = local_frames(store, settings, range(8), 0.0, 0.01)
    frames = tspvol.Renderer(store, settings, client=client).iter_time(range(8), 0.0, 0.01)
    got = [next(frames)]
    victim = sorted(client.scheduler_info()["workers"])[-1]
    client.run(os._exit, 1, workers=[victim], on_error="ignore")  # the nanny starts another; its tasks go elsewhere
    got.extend(frames)
    assert [f.t for f in got] == list(range(8))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
    client.wait_for_workers(2, timeout=60)


def test_a_worker_whose_budget_is_too_small_for_its_bricks_pages(client, store):
    settings = settings_for(store)
    want = local_frames(store, settings, range(8), 0.0, 0.0)
    # Room for a few padded 11^3 bricks at a time: each frame reads its bricks again.
    budget = 6 * 11**3 * 4
    got = list(tspvol.Renderer(store, settings, client=client, memory_budget=budget).iter_time(range(8)))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
        assert g.stats["cache_bytes"] <= budget
    leaves = int(store.nodes()["leaf"].sum())
    assert sum(f.stats["bricks_loaded"] for f in got) >= 8 * 0.5 * leaves


def test_the_octree_is_dealt_out_in_whole_subtrees_balanced_by_bricks(store):
    nodes = store.nodes()
    for owners in (1, 2, 3):
        owner, subtree, cut = ownership(nodes, owners)
        assert set(owner) == set(range(owners))
        leaf = nodes["leaf"]
        counts = np.bincount(owner[leaf], minlength=owners)
        assert counts.max() - counts.min() <= max(counts) // 2 + 1  # near balance at this size
        # A subtree's nodes share its root's owner; children of an inner node below the cut too.
        below = subtree >= 0
        assert np.array_equal(owner[below], owner[subtree[below]])
    items = store.select(3, 0.0, 0.0, settings_for(store).camera)
    owner, subtree, _ = ownership(nodes, 2)
    cut = runs(items, owner, subtree)
    covered = np.concatenate([np.arange(len(items["node"]))[s] for _, s in cut])
    assert np.array_equal(covered, np.arange(len(items["node"])))  # in order, every item once
    for o, s in cut:
        assert len(set(subtree[items["node"][s]])) == 1 and set(owner[items["node"][s]]) == {o}


def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "tspvol.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.mark.parametrize("command, address, words", [
    ("build", "tcp://127.0.0.1:1", "cannot reach tcp://127.0.0.1:1"),
    ("render", "127.0.0.1", "not an address"),
    ("animate", "foo://127.0.0.1:1", "unknown scheme"),
])
def test_bad_and_unreachable_schedulers_exit_2_with_one_line(command, address, words, tmp_path):
    out = {"build": "s.tsp", "render": "f.png", "animate": "m.gif"}[command]
    done = _cli(command, "shock_wave:16x8x8x2", "-o", str(tmp_path / out), "--scheduler", address)
    assert done.returncode == 2, done.stderr
    assert words in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


def test_the_api_refuses_what_a_cluster_cannot_do(client, store):
    with pytest.raises(ClusterError, match="cannot reach"):
        tspvol.build(series(steps=3), "/tmp/never.tsp", client="tcp://127.0.0.1:1")
    memory = tspvol.build(series(steps=3), brick=8, progress=False)
    with pytest.raises(ClusterError, match="in memory"):
        tspvol.Renderer(memory, settings_for(memory), client=client)
    with pytest.raises(tspvol.errors.ParameterError, match="path"):
        tspvol.build(series(steps=3), None, client=client)


@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_sort_last_frames_equal_local_frames_at_tolerance_0(client, store, mode):
    settings = settings_for(store, mode=mode, shading=(mode == "composite"))
    want = local_frames(store, settings, range(0, 8, 3), 0.0, 0.0)
    r = tspvol.Renderer(store, settings, client=client)
    for w in want:
        g = r.render(w.t, 0.0, 0.0)
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
        for k in ("items_mean", "items_data", "items_skipped", "images_rendered", "samples"):
            assert g.stats[k] == w.stats[k], k
        assert set(g.stats["workers"]) == set(client.scheduler_info()["workers"])
        assert g.stats["bytes_sent"] == sum(v["bytes_sent"] for v in g.stats["workers"].values()) > 0


def test_sort_last_over_an_animation_selects_and_reuses_as_the_local_renderer(client, store):
    settings = settings_for(store)
    local = tspvol.Renderer(store, settings)
    r = tspvol.Renderer(store, settings, client=client)
    for ts, tt in [(0.03, 0.02), (0.0, 0.05)]:
        local.clear_cache()
        r.clear_cache()
        for t in range(8):
            w, g = local.render(t, ts, tt), r.render(t, ts, tt)
            np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
            for k in ("items_mean", "items_data", "items_skipped", "images_reused", "images_rendered"):
                assert g.stats[k] == w.stats[k], (t, k)
    assert sum(local.render(t, 0.0, 0.05).stats["images_reused"] for t in range(8)) > 0
    # A settings change reaches each worker once, whatever the frames after it.
    before = r._cluster.settings_received()
    r.camera = tspvol.Camera.orbit(store, azimuth=80, elevation=10)
    local.camera = r.camera
    for t in range(3):
        np.testing.assert_allclose(r.render(t).image, local.render(t).image, atol=1e-6, rtol=0)
    assert [a - b for a, b in zip(r._cluster.settings_received(), before)] == [1, 1]


def test_sort_last_frames_stay_right_when_a_worker_is_lost(client, store):
    settings = settings_for(store)
    want = local_frames(store, settings, range(6), 0.0, 0.02)
    r = tspvol.Renderer(store, settings, client=client)
    got = [r.render(t, 0.0, 0.02) for t in range(2)]
    victim = sorted(client.scheduler_info()["workers"])[0]
    client.run(os._exit, 1, workers=[victim], on_error="ignore")
    got.extend(r.render(t, 0.0, 0.02) for t in range(2, 6))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
    client.wait_for_workers(2, timeout=60)


def test_sort_last_pages_under_a_small_budget_per_worker(client, store):
    settings = settings_for(store)
    budget = 6 * 11**3 * 4
    r = tspvol.Renderer(store, settings, client=client, memory_budget=budget)
    want = local_frames(store, settings, range(4), 0.0, 0.0)
    for w in want:
        g = r.render(w.t)
        np.testing.assert_allclose(g.image, w.image, atol=1e-6, rtol=0)
    used, allowed, _ = r._cluster.cache_usage()
    assert allowed == 2 * budget and used <= allowed


def test_the_command_line_builds_and_animates_on_the_cluster(client, tmp_path):
    address = client.scheduler.address
    spec, options = "shock_wave:40x12x10x5", ["--brick", "8"]
    done = _cli("build", spec, "-o", str(tmp_path / "c.tsp"), *options, "--scheduler", address, "--no-progress")
    assert done.returncode == 0, done.stderr
    local = tspvol.build(tspvol.datasets.shock_wave(nx=40, ny=12, nz=10, steps=5), tmp_path / "l.tsp", brick=8,
                         progress=False)
    same_stats(tspvol.open(tmp_path / "c.tsp"), local)
    movie = ["-o", None, "--width", "40", "--height", "30", "--tt", "0.01", "--no-colorbar", "--no-progress"]
    for name, extra in [("c.gif", ["--scheduler", address]), ("l.gif", [])]:
        movie[1] = str(tmp_path / name)
        done = _cli("animate", str(tmp_path / "c.tsp"), *movie, *extra)
        assert done.returncode == 0, done.stderr
        assert done.stdout.startswith("5 frames 40x30")
    import imageio.v3 as iio

    assert np.array_equal(iio.imread(tmp_path / "c.gif"), iio.imread(tmp_path / "l.gif"))
    for name, extra in [("c.png", ["--scheduler", address]), ("l.png", [])]:  # one frame, sort-last
        done = _cli("render", str(tmp_path / "c.tsp"), "-o", str(tmp_path / name), "-t", "3", "--width", "40",
                    "--height", "30", *extra)
        assert done.returncode == 0, done.stderr
    assert np.array_equal(iio.imread(tmp_path / "c.png"), iio.imread(tmp_path / "l.png"))
    csv = [(tmp_path / n).read_text().splitlines() for n in ("c.stats.csv", "l.stats.csv")]
    items = [[row.split(",")[8:11] for row in rows[1:]] for rows in csv]
    assert items[0] == items[1]


def test_the_viewer_renders_through_the_cluster(client, store):
    import httpx
    import imageio.v3 as iio

    from tspvol.server import create_app, running
    from tspvol.server.view import VIEW_KEYS, Limits, parse_view

    query = "w=48&h=40&t=5&tt=0.01&az=50&op=0.2:0,1.6:0.2&range=0,1.6"
    with running(create_app(store, client=client, max_sessions=2)) as url:
        with httpx.Client(base_url=url, timeout=60) as c:
            r = c.get(f"/api/frame?sid=cluster&{query}&fmt=png&ahead=0")
            # Quality targets need a local renderer: the page is told so, and a target asked
            # for all the same gives the exact frame (as in MIP), not an error.
            info = c.get("/api/info").json()
            exact = c.get("/api/frame?sid=cluster&w=48&h=40&t=5&psnr=40&az=50&fmt=png&ahead=0")
            plain = c.get("/api/frame?sid=cluster&w=48&h=40&t=5&az=50&fmt=png&ahead=0")
            colour = c.get("/api/frame?sid=cluster&w=48&h=40&t=5&az=50&tt=0.01&err=colour&fmt=png&ahead=0")
            data = c.get("/api/frame?sid=cluster&w=48&h=40&t=5&az=50&tt=0.01&fmt=png&ahead=0")
    assert r.status_code == 200, r.text
    assert store.summary_nbytes > 0 and info["targets"] is False and info["targets_missing"] == "not on a cluster"
    assert colour.status_code == 200, colour.text  # the build's statistics decide, as the page shows
    assert np.array_equal(iio.imread(colour.content), iio.imread(data.content))
    assert exact.status_code == 200, exact.text
    assert np.array_equal(iio.imread(exact.content), iio.imread(plain.content))
    params = dict(p.split("=", 1) for p in query.split("&"))
    v = parse_view({k: x for k, x in params.items() if k in VIEW_KEYS}, Limits(steps=store.steps))
    local = tspvol.Renderer(store, v.width, v.height, v.camera(store), v.transfer_function(), step=v.step,
                            shading=v.shading, mode=v.mode)
    want = local.render(v.t, v.spatial_tol, v.temporal_tol).to_uint8(v.background)
    assert np.array_equal(iio.imread(r.content), want)
