"""The on-disk store (``tspvol.build(data, path)``, ``tspvol.open``; the format is described
in ``docs/store.md``).

* round trip: a store's tables equal the in-memory tree's exactly, and frames rendered from
  the store are bit-equal to frames rendered from memory;
* the format: zarr-python alone puts the field back together exactly (the snippet of
  ``docs/store.md``, run in a process that never imports tspvol), the bricks hold the
  documented ghost voxels (so do the bricks of a tree in memory, by the layout the core
  reports), the metadata is all there, ``Tree.to_dask`` is the same array;
* atomic writes: a build killed with SIGKILL, a bad step, a KeyboardInterrupt from a reader
  leave no store at the target; rebuilding replaces a store; other folders are refused; what
  killed builds leave beside the target is removed by the next build, unless their process
  still runs;
* damage: a corrupted or missing brick chunk fails the frame that needs it (naming the leaf
  and step) and no other; a truncated or edited store (a metadata field, an array's data type
  or endianness, an absurd shape) fails ``open`` naming what is wrong (more in
  ``test_store_integrity.py`` and ``test_abuse.py``);
* out of core: a renderer with a budget of a few bricks renders the same frames while its
  cache stays within the budget; bricks loaded and bytes read are what the selection
  implies (a DATA item over [a, b] reads step a's brick only, a MEAN item reads nothing).

Data are tiny and of odd sizes (several short bricks); expected values come from numpy on
the input array, from the chunk files on disk and from ``Tree.select``.
"""

from __future__ import annotations

import glob
import inspect
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001  (imports tspvol, retrying while the core is rebuilt)
from tspvol import errors as E
from tspvol.readers import ArrayReader

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BRICK = 8
SIDE = BRICK + 3  # a chunk holds the largest padded brick: one ghost voxel below, two above
MEAN, DATA = 0, 1
WIDTH, HEIGHT = 40, 32

# The reassembly shown in docs/store.md, verbatim: zarr-python and numpy only.
READ_FIELD = '''\
import numpy as np
import zarr


def read_field(path):
    """The (T, nz, ny, nx) float32 series in a tspvol store, and its metadata."""
    group = zarr.open_group(path, mode="r")
    meta = group.attrs["tspvol"]
    field = np.empty(meta["shape"], dtype=np.float32)
    bricks = group["bricks"]  # [leaf, t, z, y, x], one ghost voxel before each own box
    for node, parent, leaf, x0, x1, y0, y1, z0, z1 in group["nodes"][:]:
        if leaf >= 0:
            field[:, z0:z1, y0:y1, x0:x1] = bricks[leaf, :, 1:1 + z1 - z0, 1:1 + y1 - y0, 1:1 + x1 - x0]
    return field, meta
'''


# --------------------------------------------------------------------------- helpers
def series(T=6, nz=11, ny=13, nx=37, seed=0):
    """A shock sweeping along x: a static region ahead of the front, so a nonzero temporal
    tolerance selects DATA items over spans wider than one step."""
    return tspvol.datasets.shock_wave(nx=nx, ny=ny, nz=nz, steps=T, seed=seed)


def build(data, path=None, **kw):
    kw.setdefault("brick", BRICK)
    return tspvol.build(data, None if path is None else str(path), progress=False, **kw)


def leftovers(path):
    """Partial or replaced folders that a build of ``path`` may leave beside it."""
    return sorted(glob.glob(f"{path}.partial-*") + glob.glob(f"{path}.old-*"))


def opacity_everywhere():
    """Opacity positive over every value the shock holds: no item is ever skipped."""
    return tspvol.TransferFunction(opacity=[(0.0, 0.05), (2.0, 0.2), (4.0, 0.4)])


def renderer(tree, prefetch=False, **kw):
    """A small renderer; read-ahead off unless asked for, so that counts are per frame."""
    kw.setdefault("transfer_function", opacity_everywhere())
    if "prefetch" in inspect.signature(tspvol.Renderer.__init__).parameters:
        kw["prefetch"] = prefetch
    elif prefetch:
        pytest.skip("this Renderer has no prefetch option")
    return tspvol.Renderer(tree, WIDTH, HEIGHT, **kw)


def leaf_index(tree):
    """node id -> leaf index (its rank among leaf nodes in nodes() order)."""
    nodes = tree.nodes()
    leaves = nodes["node"][nodes["leaf"]]
    return {int(n): i for i, n in enumerate(leaves)}


def data_bricks(tree, t, ts, tt, visible=None):
    """The distinct (leaf, a) of the DATA items selected at step t (``visible(node, a)``
    filters out the skipped ones)."""
    sel = tree.select(t, ts, tt)
    leaf = leaf_index(tree)
    out = set()
    for n, a, k in zip(sel["node"], sel["a"], sel["kind"]):
        if int(k) == DATA and (visible is None or visible(int(n), int(a))):
            out.add((leaf[int(n)], int(a)))
    return out


def chunk(path, leaf, t):
    return os.path.join(path, "bricks", "c", str(leaf), str(t), "0", "0", "0")


def assert_tables_equal(a, b):
    for table in ("nodes", "stats"):
        ta, tb = getattr(a, table)(), getattr(b, table)()
        assert ta.keys() == tb.keys()
        for k in ta:
            assert ta[k].dtype == tb[k].dtype, (table, k)
            assert np.array_equal(ta[k], tb[k]), (table, k)
    assert (a.shape, a.brick, a.metric, a.spacing, a.origin, a.value_range) == (
        b.shape, b.brick, b.metric, b.spacing, b.origin, b.value_range)


@pytest.fixture(scope="module")
def shock():
    return series()


@pytest.fixture(scope="module")
def shock_store(shock, tmp_path_factory):
    """(data, in-memory tree, path) of a store that tests only read."""
    path = str(tmp_path_factory.mktemp("store") / "shock.tsp")
    build(shock, path, metric="cov")
    return shock, build(shock, metric="cov"), path


def copy_store(shock_store, tmp_path):
    """A private copy of the module's store, to damage."""
    path = str(tmp_path / "copy.tsp")
    shutil.copytree(shock_store[2], path)
    return path


# --------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("metric", ["range", "cov"])
@pytest.mark.parametrize("dims", [(5, 11, 13, 37), (1, 9, 8, 17), (7, 3, 20, 9)])
def test_store_tables_equal_the_in_memory_tree(tmp_path, metric, dims):
    T, nz, ny, nx = dims
    data = series(T, nz, ny, nx, seed=T)
    kw = dict(metric=metric, spacing=(1.0, 0.5, 2.0), origin=(3.0, -1.0, 0.25))
    memory = build(data, **kw)
    path = tmp_path / "tree.tsp"
    written = build(data, path, **kw)
    opened = tspvol.open(path)
    assert written.path == opened.path == str(path)
    assert memory.path is None
    for tree in (written, opened):
        assert_tables_equal(tree, memory)
        assert tree.shape == data.shape
    assert opened.value_range == (float(data.min()), float(data.max()))
    for t in range(T):
        assert np.array_equal(opened.read_step(t), data[t])


@pytest.mark.parametrize("case", ["zero background", "all zeros", "one step"])
def test_chunks_equal_to_the_fill_value_are_stored_too(tmp_path, case):
    """Zarr leaves out a chunk equal to the fill value (0) unless told to store it: a brick of
    zeros, a table of zeros (the spans of one step: [0, 0]; the stats of a zero field) must
    still be written, or the store does not open or render."""
    data = series(3, 9, 10, 21).copy()
    if case == "zero background":
        data[:, :, :, :16] = 0.0  # leaves x in [0, 8) and [8, 16): padded bricks all zero at x <= 9
    elif case == "all zeros":
        data[:] = 0.0
    else:
        data = data[:1]
    path = tmp_path / "zeros.tsp"
    build(np.ones_like(data[:, :, :, :5]), path)  # a good store there first
    build(data, path)
    tree = tspvol.open(path)
    assert_tables_equal(tree, build(data))
    assert np.array_equal(tree.to_dask().compute(), data)
    for t in range(data.shape[0]):
        assert np.array_equal(renderer(tree).render(t).image, renderer(build(data)).render(t).image)


def test_frames_from_the_store_are_bit_equal_to_frames_from_memory(shock_store):
    data, memory, path = shock_store
    stored = tspvol.open(path)
    for settings in ({}, {"shading": True, "camera": tspvol.Camera.orbit(memory, azimuth=120, elevation=-30, fov=40)}):
        from_memory, from_store = renderer(memory, **settings), renderer(stored, **settings)
        wider = 0
        for ts, tt in ((0.0, 0.0), (0.0, 0.01), (0.02, 0.01)):
            for t in range(data.shape[0]):
                sel = stored.select(t, ts, tt)
                wider += int(np.sum((sel["kind"] == DATA) & (sel["a"] < sel["b"])))
                a, b = from_memory.render(t, ts, tt), from_store.render(t, ts, tt)
                assert np.array_equal(a.image, b.image), (settings, ts, tt, t)
                assert a.image[..., 3].max() > 0.05
        assert wider > 0, "the tolerances must select DATA items over spans wider than one step"
        for t in range(data.shape[0]):
            assert np.array_equal(from_memory.render_reference(t).image, from_store.render_reference(t).image)


# --------------------------------------------------------------------------- the format
def read_with_zarr_alone(path, tmp_path):
    """Runs the docs' snippet in a fresh interpreter, checking that tspvol is never imported."""
    script = READ_FIELD + textwrap.dedent(f"""
        import json, sys
        field, meta = read_field({str(path)!r})
        np.save({str(tmp_path / "field.npy")!r}, field)
        with open({str(tmp_path / "meta.json")!r}, "w") as f:
            json.dump(dict(meta), f)
        assert not any(m == "tspvol" or m.startswith("tspvol.") for m in sys.modules), "tspvol was imported"
    """)
    subprocess.run([sys.executable, "-c", script], check=True, cwd=str(tmp_path), timeout=120)
    with open(tmp_path / "meta.json") as f:
        return np.load(tmp_path / "field.npy"), json.load(f)


@pytest.mark.parametrize("dtype", ["float32", "int16", "float64"])
def test_zarr_python_alone_reads_the_field_back(tmp_path, dtype):
    base = series(4, 9, 10, 21)
    if dtype == "int16":
        data = np.round((base - 2.0) * 9000).astype(np.int16)
    elif dtype == "float64":
        data = base.astype(np.float64) * np.pi + 1e-9  # not representable in float32
    else:
        data = base
    path = tmp_path / "s.tsp"
    build(data, path, metric="range", spacing=(0.5, 1.0, 2.0))
    field, meta = read_with_zarr_alone(path, tmp_path)
    expected = data.astype(np.float32)
    assert field.dtype == np.float32 and field.shape == data.shape
    assert np.array_equal(field, expected)
    assert meta["format"] == "tspvol" and meta["format_version"] == 2 and meta["complete"] is True
    assert meta["shape"] == list(data.shape)
    assert meta["spacing"] == [0.5, 1.0, 2.0] and meta["origin"] == [0.0, 0.0, 0.0]
    assert meta["brick"] == BRICK and meta["metric"] == "range" and meta["dtype"] == dtype
    assert meta["value_range"] == [float(expected.min()), float(expected.max())]
    assert isinstance(meta["source"], str) and dtype in meta["source"]
    tree = tspvol.open(path)
    lazy = tree.to_dask()
    assert lazy.shape == data.shape and lazy.dtype == np.float32
    edges = [tuple(np.diff(np.r_[0:n:BRICK, n]).tolist()) for n in data.shape[1:]]
    assert lazy.chunks == ((1,) * data.shape[0], *edges)  # one block per brick and step
    assert np.array_equal(lazy.compute(), expected)
    in_memory = build(data).to_dask()
    assert in_memory.chunks == lazy.chunks
    assert np.array_equal(in_memory.compute(), expected)


def test_the_dask_array_of_a_store_computes_in_another_process(shock_store, tmp_path):
    """Pickled (as a distributed scheduler sends it), the array names its store; a process
    that unpickles it opens the store and reads the same voxels. One of a tree in memory
    refuses to be pickled rather than copy its voxels."""
    import pickle

    data, memory, path = shock_store
    with open(tmp_path / "lazy.pkl", "wb") as f:
        pickle.dump(tspvol.open(path).to_dask()[1:3], f)
    script = textwrap.dedent(f"""
        import pickle
        import numpy as np
        with open({str(tmp_path / "lazy.pkl")!r}, "rb") as f:
            lazy = pickle.load(f)
        np.save({str(tmp_path / "steps.npy")!r}, lazy.compute())
    """)
    subprocess.run([sys.executable, "-c", script], check=True, cwd=str(tmp_path), timeout=120)
    assert np.array_equal(np.load(tmp_path / "steps.npy"), data[1:3])
    with pytest.raises(E.InputTypeError, match="in memory"):
        pickle.dumps(memory.to_dask())


def test_the_docs_show_the_tested_snippet():
    with open(os.path.join(ROOT, "docs", "store.md")) as f:
        assert READ_FIELD in f.read()


def test_bricks_tables_and_ghosts_follow_the_documented_layout(shock_store):
    """bricks[leaf, t, k, j, i] = voxel (x0 - 1 + i, y0 - 1 + j, z0 - 1 + k) of step t, the
    grid's edge repeated beyond it, zeros past a short brick's padded extent; the tables
    hold the tree's nodes and stats."""
    import zarr

    data, memory, path = shock_store
    group = zarr.open_group(path, mode="r")
    T, nz, ny, nx = data.shape
    nodes = memory.nodes()
    leaves = np.flatnonzero(nodes["leaf"])
    bricks = group["bricks"]
    assert bricks.shape == (len(leaves), T, SIDE, SIDE, SIDE) and bricks.chunks == (1, 1, SIDE, SIDE, SIDE)
    assert bricks.dtype == np.float32
    padded = np.pad(data, ((0, 0), (1, 2), (1, 2), (1, 2)), mode="edge")  # index shift of 1
    ranges = group["padded_range"][:]
    for leaf, n in enumerate(leaves):
        x0, x1, y0, y1, z0, z1 = (int(nodes[c][n]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        got = bricks[leaf]
        want = padded[:, z0:z1 + 3, y0:y1 + 3, x0:x1 + 3]  # voxels z0 - 1 .. z1 + 1
        dz, dy, dx = want.shape[1:]
        assert np.array_equal(got[:, :dz, :dy, :dx], want), leaf
        rest = got.copy()
        rest[:, :dz, :dy, :dx] = 0
        assert not rest.any(), leaf
        assert np.array_equal(ranges[leaf], np.stack([want.min(axis=(1, 2, 3)), want.max(axis=(1, 2, 3))], axis=1))
    table = group["nodes"][:]
    leaf_col = np.full(len(nodes["node"]), -1)
    leaf_col[leaves] = np.arange(len(leaves))
    assert np.array_equal(table, np.stack([nodes["node"], nodes["parent"], leaf_col] + [nodes[c] for c in ("x0", "x1", "y0", "y1", "z0", "z1")], axis=1))
    s = memory.stats()
    spans = group["spans"][:]
    S = 2 * T - 1
    assert np.array_equal(spans, np.stack([s["a"][:S], s["b"][:S]], axis=1))
    stats = group["stats"][:]
    assert stats.shape == (len(nodes["node"]), S, 5)
    for i, c in enumerate(("mean", "spatial_error", "temporal_error", "min", "max")):
        assert np.array_equal(stats[..., i].ravel(), s[c])


def test_the_bricks_of_a_tree_in_memory_follow_the_same_layout(shock_store):
    """The layout the core reports (each leaf's own box and the index of its first own voxel
    in the brick) is the documented one, and the bricks a tree holds in memory follow it like
    the store's chunks."""
    data, memory, _ = shock_store
    nodes = memory.nodes()
    leaves = np.flatnonzero(nodes["leaf"])
    layout = memory._core.brick_layout()
    for c in ("x0", "x1", "y0", "y1", "z0", "z1"):
        assert np.array_equal(layout[c], nodes[c][leaves]), c
    for c in ("ox", "oy", "oz"):
        assert np.all(layout[c] == 1), c  # one ghost voxel below (docs/store.md)
    padded = np.pad(data, ((0, 0), (1, 2), (1, 2), (1, 2)), mode="edge")
    for leaf in range(len(leaves)):
        x0, x1, y0, y1, z0, z1 = (int(layout[c][leaf]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        for t in (0, data.shape[0] - 1):
            assert np.array_equal(memory._core.read_brick(leaf, t), padded[t, z0:z1 + 3, y0:y1 + 3, x0:x1 + 3]), (leaf, t)
    for bad in ((len(leaves), 0), (-1, 0)):
        with pytest.raises(E.ParameterError, match="leaf"):
            memory._core.read_brick(*bad)
    with pytest.raises(E.StepOutOfRangeError):
        memory._core.read_brick(0, data.shape[0])


# --------------------------------------------------------------------------- atomic writes
KILLED_BUILD = """
import sys, time
import numpy as np
import tspvol

class Slow:
    shape = (40, 40, 40, 40)
    dtype = np.dtype(np.float32)
    description = "a slow synthetic series"

    def read_step(self, t):
        time.sleep(0.1)
        z, y, x = np.meshgrid(*(np.arange(n, dtype=np.float32) for n in self.shape[1:]), indexing="ij")
        return np.sin(0.2 * x + 0.1 * t) + 0.01 * y + 0.001 * z

tspvol.build(Slow(), sys.argv[1], brick=8, progress=False)
print("finished")
"""


def test_a_build_killed_midway_leaves_no_store(tmp_path):
    path = str(tmp_path / "big.tsp")
    proc = subprocess.Popen([sys.executable, "-c", KILLED_BUILD, path], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = f"{path}.partial-{proc.pid}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(glob.glob(os.path.join(partial, "bricks", "c", "*", "*", "0", "0", "0"))) >= 250:  # two steps
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"the build ended before it could be killed: {proc.communicate()}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not os.path.exists(path)
    assert os.path.isdir(partial)
    with pytest.raises(E.StoreNotFoundError):
        tspvol.open(path)
    with pytest.raises(E.StoreError, match="not a complete tspvol store"):
        tspvol.open(partial)
    data = series(3, 9, 10, 21)
    tree = build(data, path)
    assert leftovers(path) == []
    assert_tables_equal(tspvol.open(path), tree)


def test_a_second_build_of_the_same_path_leaves_the_first_alone(tmp_path):
    """Stale partial folders are those of dead builds: a build that is still running keeps
    its own, finishes, and the path then holds a complete store."""
    path = str(tmp_path / "shared.tsp")
    script = KILLED_BUILD.replace("(40, 40, 40, 40)", "(12, 24, 24, 24)")
    proc = subprocess.Popen([sys.executable, "-c", script, path], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = f"{path}.partial-{proc.pid}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and not glob.glob(os.path.join(partial, "bricks", "c", "*")):
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()
        build(series(2, 9, 10, 21), path)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0 and "finished" in out, err[-2000:]
    assert tspvol.open(path).shape == (12, 24, 24, 24)
    assert leftovers(path) == []


def test_a_store_left_aside_by_a_killed_build_is_removed_once_a_new_one_is_in_place(tmp_path):
    """A build killed between its two renames leaves the previous store as
    ``<path>.old-<pid>``; the next build removes it after its own store is in place, and
    leaves those of processes that still run."""
    path = str(tmp_path / "s.tsp")
    build(series(2, 9, 10, 21), path)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    shutil.copytree(path, f"{path}.old-{dead.pid}")
    os.makedirs(f"{path}.old-{os.getppid()}")  # a live process (pytest's parent)
    data = series(3, 9, 10, 21, seed=5)
    build(data, path)
    assert leftovers(path) == [f"{path}.old-{os.getppid()}"]
    assert np.array_equal(tspvol.open(path).read_step(2), data[2])


class InfAtStep2:
    shape = (4, 9, 10, 21)
    dtype = np.dtype(np.float32)
    description = "a series with Inf at step 2"

    def read_step(self, t):
        step = series(4, 9, 10, 21)[t].copy()
        if t == 2:
            step[1, 1, 1] = np.nan  # a missing voxel, which is a value
            step[3, 4, 5] = np.inf
        return step


class InterruptedAt:
    shape = (4, 9, 10, 21)
    dtype = np.dtype(np.float32)

    def __init__(self, t, error):
        self.t, self.error = t, error

    def read_step(self, t):
        if t == self.t:
            raise self.error
        return series(4, 9, 10, 21)[t]


def _inf_array():
    data = series(4, 9, 10, 21).copy()
    data[2, 1, 1, 1] = np.nan
    data[2, 3, 4, 5] = -np.inf
    return data


@pytest.mark.parametrize("source", [InfAtStep2, lambda: ArrayReader(_inf_array()), _inf_array], ids=["reader", "ArrayReader", "array"])
def test_a_bad_step_leaves_nothing(tmp_path, source):
    path = tmp_path / "bad.tsp"
    with pytest.raises(E.NonFiniteError, match=r"step 2\b") as err:
        build(source(), path)
    assert "(3, 4, 5)" in str(err.value) or "z=3, y=4, x=5" in str(err.value)
    assert not path.exists()
    assert leftovers(path) == []
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("error", [KeyboardInterrupt(), OSError("disk went away"), MemoryError()], ids=lambda e: type(e).__name__)
def test_an_exception_from_a_reader_leaves_nothing(tmp_path, error):
    path = tmp_path / "interrupted.tsp"
    with pytest.raises(type(error)):
        build(InterruptedAt(2, error), path)
    assert os.listdir(tmp_path) == []


def test_a_step_of_the_wrong_shape_leaves_nothing(tmp_path):
    class Short(InterruptedAt):
        def read_step(self, t):
            return series(4, 9, 10, 21)[t][:, :, :20] if t == 1 else series(4, 9, 10, 21)[t]

    with pytest.raises(E.ShapeError):
        build(Short(0, None), tmp_path / "short.tsp")
    assert os.listdir(tmp_path) == []


def test_rebuilding_replaces_a_store_and_a_failed_rebuild_keeps_it(tmp_path):
    path = tmp_path / "s.tsp"
    first = series(3, 9, 10, 21, seed=1)
    build(first, path, metric="cov")
    second = series(5, 11, 8, 19, seed=2)
    build(second, path, metric="range")
    tree = tspvol.open(path)
    assert tree.shape == second.shape and tree.metric == "range"
    assert np.array_equal(tree.to_dask().compute(), second)
    assert_tables_equal(tree, build(second))
    assert leftovers(path) == []
    with pytest.raises(E.NonFiniteError):
        build(InfAtStep2(), path)
    assert_tables_equal(tspvol.open(path), build(second))
    assert leftovers(path) == []
    assert sorted(os.listdir(tmp_path)) == ["s.tsp"]


def test_a_path_with_a_trailing_slash_is_the_same_store(tmp_path):
    data = series(2, 9, 10, 21)
    path = str(tmp_path / "s.tsp") + os.sep
    build(data[:, :, :, :11], path)
    build(data, path)  # replacing the store named with a slash
    assert tspvol.open(path).shape == tspvol.open(path.rstrip(os.sep)).shape == data.shape
    assert sorted(os.listdir(tmp_path)) == ["s.tsp"]


def test_a_tree_open_while_its_store_is_replaced_never_reads_the_new_bricks(tmp_path):
    """A tree keeps reading the voxels its statistics describe, or fails: it never renders the
    bricks of another series that was written to its path since it was opened."""
    data = series(3, 9, 10, 21)
    path = tmp_path / "s.tsp"
    build(data, path)
    old = tspvol.open(path)
    r = renderer(old)
    build(data[:, :, :, ::-1] * 2.0, path)  # the same grid, other values
    for read in (lambda: old.read_step(1), lambda: r.render(1).image):
        try:
            got = read()
        except E.StoreError:
            continue
        if got.ndim == 3:
            assert np.array_equal(got, data[1])
        else:
            assert np.array_equal(got, renderer(build(data)).render(1).image)


def test_only_stores_and_empty_folders_are_overwritten(tmp_path):
    data = series(2, 9, 10, 21)
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep me")
    with pytest.raises(E.ParameterError, match="not a tspvol store"):
        build(data, folder)
    assert os.listdir(folder) == ["notes.txt"] and (folder / "notes.txt").read_text() == "keep me"
    afile = tmp_path / "afile.tsp"
    afile.write_text("x")
    with pytest.raises(E.ParameterError):
        build(data, afile)
    assert afile.read_text() == "x"
    import zarr

    other = tmp_path / "other.zarr"
    zarr.open_group(str(other), mode="w").attrs["x"] = 1
    with pytest.raises(E.ParameterError):
        build(data, other)
    assert json.loads((other / "zarr.json").read_text())["attributes"] == {"x": 1}
    empty = tmp_path / "empty"
    empty.mkdir()
    build(data, empty)
    assert tspvol.open(empty).shape == data.shape
    with pytest.raises(E.StoreNotFoundError):
        build(data, tmp_path / "no" / "such" / "folder.tsp")
    assert isinstance(E.StoreNotFoundError("x"), FileNotFoundError)


# --------------------------------------------------------------------------- damage
def test_a_corrupted_or_missing_brick_fails_only_the_frames_that_need_it(shock_store, tmp_path):
    data, memory, _ = shock_store
    path = copy_store(shock_store, tmp_path)
    leaf, bad = 3, 2
    target = chunk(path, leaf, bad)
    original = open(target, "rb").read()
    damaged = bytearray(original)
    damaged[len(damaged) // 2] ^= 0xFF
    open(target, "wb").write(bytes(damaged))
    tree = tspvol.open(path)  # bricks are checked when read, not when opened
    r, ref = renderer(tree), renderer(memory)
    with pytest.raises(E.StoreError, match=rf"leaf {leaf} at step {bad}\b.*corrupted"):
        r.render(bad)
    with pytest.raises(E.StoreError, match="corrupted"):
        tree.read_step(bad)
    with pytest.raises(E.StoreError, match=rf"leaf {leaf} at step {bad}\b.*corrupted"):
        tree.to_dask()[bad].compute()
    assert np.array_equal(tree.to_dask()[bad - 1].compute(), data[bad - 1])
    with pytest.raises(E.StoreError, match="corrupted"):
        r.render_reference(bad)
    for t in range(data.shape[0]):
        if t != bad:
            assert np.array_equal(r.render(t).image, ref.render(t).image)
    os.remove(target)
    with pytest.raises(E.StoreError, match=rf"leaf {leaf} at step {bad}\b.*missing"):
        renderer(tree).render(bad)
    with pytest.raises(E.StoreError, match="missing"):
        tree.read_step(bad)
    open(target, "wb").write(original)  # an error is not cached: the repaired brick renders
    assert np.array_equal(r.render(bad).image, ref.render(bad).image)


def _edit_meta(key, value):
    def edit(path):
        f = os.path.join(path, "zarr.json")
        meta = json.load(open(f))
        if value is None:
            del meta["attributes"]["tspvol"][key]
        else:
            meta["attributes"]["tspvol"][key] = value
        json.dump(meta, open(f, "w"))
    return edit


def _remove(*parts):
    return lambda path: os.remove(os.path.join(path, *parts))


def _truncate(*parts):
    def cut(path):
        f = os.path.join(path, *parts)
        data = open(f, "rb").read()
        open(f, "wb").write(data[: len(data) // 2])
    return cut


DAMAGE = {
    "stats data deleted": (_remove("stats", "c", "0", "0", "0"), E.StoreError, ["/stats", "missing"]),
    "stats data truncated": (_truncate("stats", "c", "0", "0", "0"), E.StoreError, ["/stats", "corrupted"]),
    "stats metadata deleted": (_remove("stats", "zarr.json"), E.StoreError, ["/stats"]),
    "nodes data deleted": (_remove("nodes", "c", "0", "0"), E.StoreError, ["/nodes", "missing"]),
    "bricks metadata deleted": (_remove("bricks", "zarr.json"), E.StoreError, ["bricks"]),
    "zarr.json deleted": (_remove("zarr.json"), E.StoreError, ["not a complete tspvol store"]),
    "zarr.json garbled": (lambda p: open(os.path.join(p, "zarr.json"), "w").write("{garbage"), E.StoreError, ["zarr.json"]),
    "wrong nx": (_edit_meta("shape", [6, 11, 13, 38]), E.StoreError, ["nodes", "metadata"]),
    "wrong T": (_edit_meta("shape", [7, 11, 13, 37]), E.StoreError, ["/spans", "metadata"]),
    "shape of rank 3": (_edit_meta("shape", [11, 13, 37]), E.StoreError, ['"shape"']),
    "wrong brick": (_edit_meta("brick", 16), E.StoreError, ["/nodes", "metadata"]),
    "newer format_version": (_edit_meta("format_version", 3), E.StoreError, ["format version 3"]),
    "no format_version": (_edit_meta("format_version", None), E.StoreError, ["format_version"]),
    "complete false": (_edit_meta("complete", False), E.StoreError, ["not marked complete"]),
    "complete absent": (_edit_meta("complete", None), E.StoreError, ["not marked complete"]),
    "unknown metric": (_edit_meta("metric", "l2"), E.StoreError, ["metric"]),
    "not tspvol": (_edit_meta("format", "other"), E.StoreError, ['"format"']),
    "no value_range": (_edit_meta("value_range", None), E.StoreError, ["value_range"]),
    "edited value_range": (_edit_meta("value_range", [0.5, 9.0]), E.StoreError, ["value_range", "disagrees"]),
    "edited spacing": (_edit_meta("spacing", [1.0, 1.0, 2.0]), E.StoreError, ["zarr.json", "edited"]),
    "hashes deleted": (_edit_meta("hashes", None), E.StoreError, ["hashes", "brick_hash"]),
    "huge shape": (_edit_meta("shape", [2**21, 11, 13, 37]), E.StoreError, ["metadata", "steps"]),
    "bricks big endian": (lambda p: _edit_array(p, "bricks", lambda m: m["codecs"][0].update(configuration={"endian": "big"})),
                          E.StoreError, ["bricks/zarr.json", "codecs"]),
    "stats as float32": (lambda p: _edit_array(p, "stats", lambda m: m.update(data_type="float32")),
                         E.StoreError, ["stats/zarr.json", "data_type"]),
}


def _edit_array(path, name, edit):
    f = os.path.join(path, name, "zarr.json")
    meta = json.load(open(f))
    edit(meta)
    json.dump(meta, open(f, "w"))


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_store_does_not_open(shock_store, tmp_path, case):
    damage, error, words = DAMAGE[case]
    path = copy_store(shock_store, tmp_path)
    damage(path)
    with pytest.raises(error) as err:
        tspvol.open(path)
    for w in words:
        assert w in str(err.value), (case, str(err.value))
    assert path in str(err.value)


def test_a_missing_store_is_a_file_not_found_error(tmp_path):
    with pytest.raises(E.StoreNotFoundError) as err:
        tspvol.open(tmp_path / "nothing.tsp")
    assert isinstance(err.value, FileNotFoundError) and "nothing.tsp" in str(err.value)
    with pytest.raises(E.StoreError, match="not a complete tspvol store"):
        tspvol.open(tmp_path)  # a folder, but no store


# --------------------------------------------------------------------------- out of core
def brick_bytes():
    return SIDE**3 * 4


@pytest.mark.parametrize("budget", [4 * brick_bytes() + 4096, 1000], ids=["four bricks", "less than a brick"])
@pytest.mark.parametrize("prefetch", [False, True], ids=["demand", "prefetch"])
def test_a_small_memory_budget_renders_the_same_frames_within_budget(shock_store, budget, prefetch):
    data, _, path = shock_store
    tree = tspvol.open(path)
    unlimited = renderer(tree)
    small = renderer(tree, memory_budget=budget, prefetch=prefetch)
    assert small.cache_usage["budget"] == budget
    T = data.shape[0]
    order = list(range(T)) + list(reversed(range(T))) + [2, 2, 4, 1]
    expected = {}
    loaded = 0
    for ts, tt in ((0.0, 0.0), (0.0, 0.01)):
        for t in order:
            if (ts, tt, t) not in expected:
                expected[ts, tt, t] = unlimited.render(t, ts, tt).image
            frame = small.render(t, ts, tt)
            assert np.array_equal(frame.image, expected[ts, tt, t]), (ts, tt, t)
            assert small.cache_usage["bytes"] <= budget
            s = frame.stats
            for k in ("bricks_loaded", "bytes_read", "cache_hits", "stall_ms"):
                assert k in s and s[k] >= 0, k
            loaded += s["bricks_loaded"]
            assert (s["bytes_read"] > 0) == (s["bricks_loaded"] > 0)
    if not prefetch:  # bricks are evicted and read again: far more loads than distinct bricks
        assert loaded > 2 * len(leaf_index(tree)) * T


def test_bytes_read_are_the_chunk_files_of_the_selected_data_bricks(shock_store):
    data, _, path = shock_store
    tree = tspvol.open(path)
    for ts, tt in ((0.0, 0.0), (0.0, 0.01), (0.02, 0.01)):
        for t in range(data.shape[0]):
            need = data_bricks(tree, t, ts, tt)
            frame = renderer(tree).render(t, ts, tt)  # a cold cache
            s = frame.stats
            assert s["items_skipped"] == 0
            assert s["bricks_loaded"] == len(need), (ts, tt, t)
            assert s["bytes_read"] == sum(os.path.getsize(chunk(path, leaf, a)) for leaf, a in need)
            assert s["cache_hits"] == 0
            assert s["stall_ms"] > 0 if need else s["stall_ms"] == 0


@pytest.mark.skipif(not os.path.exists("/proc/self/io"), reason="needs Linux's per-process I/O counters")
def test_each_brick_is_read_from_disk_once(tmp_path):
    """The bytes a cold frame reads through the file system (``rchar``) are the bytes_read
    it reports: each chunk file is read once."""
    data = series(2, 40, 40, 64)
    path = tmp_path / "io.tsp"
    build(data, path, brick=32)
    tree = tspvol.open(path)
    r = renderer(tree)

    def rchar():
        with open("/proc/self/io") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("rchar"))

    before = rchar()
    s = r.render(1).stats
    read = rchar() - before
    assert s["bytes_read"] > 100_000
    assert read <= 1.1 * s["bytes_read"] + 65536, (read, s["bytes_read"])


def test_a_warm_cache_reads_only_the_new_bricks(shock_store):
    """Frames in order: step t + 1 loads the (leaf, a) it needs that step t did not (a DATA
    image or brick of (node, a) is reused), and a repeated frame loads nothing."""
    data, _, path = shock_store
    tree = tspvol.open(path)
    tt = 0.01
    r = renderer(tree)
    before = set()
    for t in range(data.shape[0]):
        need = data_bricks(tree, t, 0.0, tt)
        s = r.render(t, 0.0, tt).stats
        assert s["bricks_loaded"] == len(need - before), t
        assert s["bytes_read"] == sum(os.path.getsize(chunk(path, leaf, a)) for leaf, a in need - before)
        before |= need
        again = r.render(t, 0.0, tt).stats
        assert again["bricks_loaded"] == 0 and again["bytes_read"] == 0
        assert again["images_reused"] == again["cache_hits"] == again["items_mean"] + again["items_data"]


def test_a_data_item_reads_only_its_first_step_and_a_mean_item_nothing(shock_store, tmp_path):
    data, memory, _ = shock_store
    path = copy_store(shock_store, tmp_path)
    tree = tspvol.open(path)
    t, ts, tt = data.shape[0] - 1, 0.0, 0.01
    sel = tree.select(t, ts, tt)
    assert np.any((sel["kind"] == DATA) & (sel["a"] < t)), "some DATA items must span earlier steps"
    need = data_bricks(tree, t, ts, tt)
    # Every other chunk goes: the frame still renders, so it read nothing else.
    for f in glob.glob(os.path.join(path, "bricks", "c", "*", "*", "0", "0", "0")):
        leaf, step = (int(p) for p in f.split(os.sep)[-5:-3])
        if (leaf, step) not in need:
            os.remove(f)
    frame = renderer(tree).render(t, ts, tt)
    assert np.array_equal(frame.image, renderer(memory).render(t, ts, tt).image)
    assert frame.stats["bricks_loaded"] == len(need)
    # Only MEAN items: nothing is read, even with no chunk left at all.
    shutil.rmtree(os.path.join(path, "bricks", "c"))
    for ts_ in (np.inf, 1e9):
        sel = tree.select(t, ts_, tt)
        assert set(sel["kind"].tolist()) == {MEAN}
        s = renderer(tree).render(t, ts_, tt).stats
        assert s["items_mean"] >= 1
        assert s["bricks_loaded"] == s["bytes_read"] == 0


def test_skipped_data_items_read_no_brick(shock_store):
    """With an opacity that is zero up to a threshold, DATA items whose padded brick (own
    voxels and one ghost layer each side, from the input array) lies below it are skipped and
    their bricks are not read."""
    data, _, path = shock_store
    tree = tspvol.open(path)
    threshold = 3.0  # above the uncompressed gas (about 2.6), below the shocked gas (3.7)
    tf = tspvol.TransferFunction(opacity=[(threshold, 0.0), (4.0, 0.3)])
    nodes = tree.nodes()
    _, nz, ny, nx = data.shape

    def visible(n, a):
        x0, x1, y0, y1, z0, z1 = (int(nodes[c][n]) for c in ("x0", "x1", "y0", "y1", "z0", "z1"))
        block = data[a, max(z0 - 1, 0):min(z1 + 2, nz), max(y0 - 1, 0):min(y1 + 2, ny), max(x0 - 1, 0):min(x1 + 2, nx)]
        return bool(block.max() > threshold)

    skipped_some = False
    for t in range(data.shape[0]):
        need = data_bricks(tree, t, 0.0, 0.01, visible)
        every = data_bricks(tree, t, 0.0, 0.01)
        skipped_some |= len(need) < len(every)
        s = renderer(tree, transfer_function=tf).render(t, 0.0, 0.01).stats
        assert s["bricks_loaded"] == len(need), t
        assert s["bytes_read"] == sum(os.path.getsize(chunk(path, leaf, a)) for leaf, a in need)
    assert skipped_some
