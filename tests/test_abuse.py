"""Files and inputs made to kill the process: each case once made tspvol abort, panic, hang
or allocate gigabytes. Each runs in a child process under a 4 GB address-space limit
(``RLIMIT_AS``), so an allocation sized by what a file claims fails the child rather than
the machine, and a hang is caught by the child's time limit; the child reports the exception
it got, which must be a ``tspvol.errors`` class named in the case.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001
import store_corruption as damage

LIMIT = 4 << 30

CHILD = textwrap.dedent("""
    import json, resource, sys
    resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
    import numpy as np
    import tspvol
    from tspvol import errors as E
    try:
        {code}
        print(json.dumps({{"error": None}}))
    except E.TspvolError as exc:
        print(json.dumps({{"error": type(exc).__name__, "message": str(exc)}}))
""")


def in_child(code, timeout=120):
    """Runs ``code`` (statements) in a child under the memory limit; its typed error, if any."""
    script = CHILD.format(limit=LIMIT, code=textwrap.indent(textwrap.dedent(code), " " * 4).strip())
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, f"the child died ({run.returncode}): {run.stderr[-2000:]}"
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("abuse") / "s.tsp")
    tspvol.build(tspvol.datasets.shock_wave(nx=40, ny=40, nz=40, steps=3), path, brick=32, progress=False)
    return path


def copy(store, tmp_path):
    path = str(tmp_path / "s.tsp")
    shutil.copytree(store, path)
    return path


def edit_meta(path, **fields):
    f = os.path.join(path, "zarr.json")
    meta = json.load(open(f))
    meta["attributes"]["tspvol"].update(fields)
    json.dump(meta, open(f, "w"))


@pytest.mark.parametrize("shape", [[2**62, 40, 40, 40], [10**9, 40, 40, 40], [2**40, 40, 40, 40],
                                   [3, 2**40, 2**40, 40], [3, 2**31, 2**31, 2**31], [10**6, 40, 40, 40]])
def test_an_absurd_shape_attribute_is_refused_before_it_sizes_anything(store, tmp_path, shape):
    path = copy(store, tmp_path)
    edit_meta(path, shape=shape)
    got = in_child(f"tspvol.open({path!r})")
    assert got["error"] == "StoreError" and "metadata" in got["message"], got


def test_a_shape_lie_told_by_every_metadata_file_is_refused_by_the_data(store, tmp_path):
    """A million steps written into the store's and every array's metadata: the tables' chunks
    do not decode to that size, and what was allocated for it stays small."""
    path = copy(store, tmp_path)
    steps = 10**6
    edit_meta(path, shape=[steps, 40, 40, 40])
    for name, shape in [("spans", [2 * steps - 1, 2]), ("padded_range", [8, steps, 2]), ("brick_hash", [8, steps]),
                        ("bricks", [8, steps, 35, 35, 35])]:
        f = os.path.join(path, name, "zarr.json")
        meta = json.load(open(f))
        meta["shape"] = shape
        json.dump(meta, open(f, "w"))
    f = os.path.join(path, "stats", "zarr.json")
    meta = json.load(open(f))
    meta["shape"] = [meta["shape"][0], 2 * steps - 1, 5]
    meta["chunk_grid"]["configuration"]["chunk_shape"] = meta["shape"]
    json.dump(meta, open(f, "w"))
    got = in_child(f"tspvol.open({path!r})")
    assert got["error"] == "StoreError", got


@pytest.mark.parametrize("size", [8 << 30, 1 << 40])
def test_a_chunk_extended_to_a_huge_sparse_file_is_refused_unread(store, tmp_path, size):
    path = copy(store, tmp_path)
    os.truncate(damage.brick_chunks(path)[3], size)
    got = in_child(f"""
        tree = tspvol.open({path!r})
        tree.read_step(0)
    """)
    assert got["error"] == "StoreError" and f"is {size} bytes long" in got["message"], got


@pytest.mark.parametrize("what", ["brick chunk", "table chunk", "array metadata", "store metadata"])
def test_a_fifo_in_place_of_a_file_is_refused_without_waiting(store, tmp_path, what):
    path = copy(store, tmp_path)
    f = {"brick chunk": damage.brick_chunks(path)[0], "table chunk": damage.table_chunk(path, "stats"),
         "array metadata": os.path.join(path, "bricks", "zarr.json"),
         "store metadata": os.path.join(path, "zarr.json")}[what]
    os.remove(f)
    os.mkfifo(f)
    got = in_child(f"""
        tree = tspvol.open({path!r})
        tspvol.Renderer(tree, 16, 16).render(0)
    """, timeout=60)
    assert got["error"] == "StoreError" and "FIFO" in got["message"], got


def test_a_symbolic_link_in_place_of_a_chunk_is_refused(store, tmp_path):
    path = copy(store, tmp_path)
    files = damage.brick_chunks(path)
    moved = files[2] + ".elsewhere"
    os.rename(files[2], moved)
    os.symlink(moved, files[2])  # even to the very bytes it held
    tree = tspvol.open(path)
    with pytest.raises(tspvol.errors.StoreError, match="symbolic link"):
        tree.read_step(int(files[2].split(os.sep)[-4]))  # .../bricks/c/<leaf>/<t>/0/0/0
    # The store itself may be reached through a link.
    link = str(tmp_path / "link.tsp")
    os.symlink(store, link)
    assert np.array_equal(tspvol.open(link).read_step(1), tspvol.open(store).read_step(1))


def test_a_flipped_endianness_is_refused_at_open(store, tmp_path):
    path = copy(store, tmp_path)
    damage.flip_endianness(np.random.default_rng(5), path, None)
    with pytest.raises(tspvol.errors.StoreError, match='"codecs"'):
        tspvol.open(path)


def test_a_padded_range_rewritten_with_a_valid_checksum_is_refused_at_open(store, tmp_path):
    import zarr

    path = copy(store, tmp_path)
    array = zarr.open_array(os.path.join(path, "padded_range"), mode="r+")
    ranges = array[...]
    ranges[:, :, :] = [100.0, 101.0]  # every brick invisible under any transfer function of the data
    array[...] = ranges
    with pytest.raises(tspvol.errors.StoreError, match="padded_range/c/0/0/0 was rewritten"):
        tspvol.open(path)


@pytest.mark.parametrize("path, brick, error", [(None, None, "ParameterError"), ("s.tsp", 8, "ShapeError")])
def test_building_a_broadcast_array_of_absurd_size_is_a_typed_error(tmp_path, path, brick, error):
    target = None if path is None else str(tmp_path / path)
    got = in_child(f"""
        data = np.broadcast_to(np.float32(1), (2, 65536, 65536, 1))
        tspvol.build(data, {target!r}, brick={brick!r}, progress=False)
    """)
    assert got["error"] == error, got
    assert not os.path.exists(str(tmp_path / "s.tsp"))
