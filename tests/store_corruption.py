"""Ways to damage a tspvol store, for the corruption fuzzer (``test_store_integrity.py``, and
longer in ``make fuzz``): each takes a random generator, the store's path and a second store
of the same shape built from other data, damages the store in place and returns a one-line
description of what it did.

They are what a hostile but legitimate user does with a shell and zarr-python: swap, copy,
truncate, extend (sparse and large), delete or flip bytes of chunks; put FIFOs, folders and
symbolic links where chunks are; edit every field of every metadata file; rewrite a table with
a valid checksum; bring chunks and tables over from another store.
"""

from __future__ import annotations

import glob
import json
import os
import shutil

import numpy as np

TABLES = ["nodes", "spans", "stats", "padded_range", "brick_hash"]
ARRAYS = TABLES + ["bricks"]


def brick_chunks(path):
    return sorted(glob.glob(os.path.join(path, "bricks", "c", "*", "*", "0", "0", "0")))


RANK = {"nodes": 2, "spans": 2, "stats": 3, "padded_range": 3, "brick_hash": 2}


def table_chunk(path, name):
    return os.path.join(path, name, "c", *["0"] * RANK[name])


def any_chunk(rng, path):
    files = brick_chunks(path)
    if rng.random() < 0.25:
        return table_chunk(path, TABLES[rng.integers(len(TABLES))])
    return files[rng.integers(len(files))]


def _rel(path, f):
    return os.path.relpath(f, path)


def two_different_chunks(rng, path):
    """Two brick chunks that hold different values (two that hold the same are the same brick)."""
    files = brick_chunks(path)
    while True:
        a, b = rng.choice(len(files), 2, replace=False)
        if open(files[a], "rb").read() != open(files[b], "rb").read():
            return files[a], files[b]


# ----------------------------------------------------------------------------- chunk files
def swap_chunks(rng, path, other):
    fa, fb = two_different_chunks(rng, path)
    tmp = fa + ".swap"
    os.rename(fa, tmp)
    os.rename(fb, fa)
    os.rename(tmp, fb)
    return f"swap {_rel(path, fa)} and {_rel(path, fb)}"


def copy_chunk(rng, path, other):
    fa, fb = two_different_chunks(rng, path)
    shutil.copyfile(fa, fb)
    return f"copy {_rel(path, fa)} over {_rel(path, fb)}"


def chunk_from_other_store(rng, path, other):
    f = any_chunk(rng, path)
    shutil.copyfile(os.path.join(other, _rel(path, f)), f)
    return f"{_rel(path, f)} from another store"


def truncate_chunk(rng, path, other):
    f = any_chunk(rng, path)
    size = os.path.getsize(f)
    new = int(rng.integers(0, size))
    os.truncate(f, new)
    return f"truncate {_rel(path, f)} from {size} to {new} bytes"


def extend_chunk(rng, path, other):
    f = any_chunk(rng, path)
    with open(f, "ab") as out:
        out.write(rng.bytes(int(rng.integers(1, 4096))))
    return f"append random bytes to {_rel(path, f)}"


def sparse_chunk(rng, path, other):
    f = any_chunk(rng, path)
    size = int(rng.choice([1 << 30, 8 << 30, 1 << 40]))
    os.truncate(f, size)
    return f"extend {_rel(path, f)} to a sparse {size} bytes"


def delete_chunk(rng, path, other):
    f = any_chunk(rng, path)
    os.remove(f)
    return f"delete {_rel(path, f)}"


def flip_bytes(rng, path, other):
    f = any_chunk(rng, path)
    data = bytearray(open(f, "rb").read())
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(len(data)))
        data[i] ^= int(rng.integers(1, 256))
    open(f, "wb").write(bytes(data))
    return f"flip bytes of {_rel(path, f)}"


def fifo_chunk(rng, path, other):
    f = any_chunk(rng, path)
    os.remove(f)
    os.mkfifo(f)
    return f"a FIFO in place of {_rel(path, f)}"


def folder_chunk(rng, path, other):
    f = any_chunk(rng, path)
    os.remove(f)
    os.mkdir(f)
    return f"a folder in place of {_rel(path, f)}"


def symlink_chunk(rng, path, other):
    files = brick_chunks(path)
    a, b = rng.choice(len(files), 2, replace=False)
    target = files[a] if rng.random() < 0.5 else shutil.copy(files[b], files[b] + ".moved")
    os.remove(files[b])
    os.symlink(target, files[b])
    return f"{_rel(path, files[b])} a symbolic link to {_rel(path, target)}"


# ----------------------------------------------------------------------------- metadata
def _mutations(value, rng):
    """Values to put in place of ``value``: near it, of other types, absurd."""
    pool = [None, True, 0, -1, 1, 2**31, 2**40, 2**62, 2**64, 10**9, 1e300, -1e300, 0.5, "", "x", [], {},
            [0], [1, 2], [2**62, 40, 40, 40], [10**9, 40, 40, 40], [2**40, 40, 40, 40], "NaN", "big"]
    if isinstance(value, bool):
        pool += [not value]
    elif isinstance(value, (int, float)):
        pool += [value + 1, value - 1, value * 2, -value, value + 1e-3]
    elif isinstance(value, str):
        pool += [value + "x", value[:-1], value.upper()]
    elif isinstance(value, list) and value:
        i = int(rng.integers(len(value)))
        for m in _mutations(value[i], rng)[-6:]:
            pool.append(value[:i] + [m] + value[i + 1:])
        pool += [value[:-1], value + value[-1:]]
    return pool


def _leaves(obj, prefix=()):
    """Every (key path, value) inside a JSON object."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, prefix + (i,))


def _edit_json(rng, f, root_keys=()):
    meta = json.load(open(f))
    node = meta
    for k in root_keys:
        node = node[k]
    places = [p for p, _ in _leaves(node) if p]
    place = places[int(rng.integers(len(places)))]
    parent = node
    for k in place[:-1]:
        parent = parent[k]
    old = parent[place[-1]]
    pool = _mutations(old, rng)
    if isinstance(parent, dict) and rng.random() < 0.15:
        del parent[place[-1]]
        what = "delete"
    else:
        parent[place[-1]] = pool[int(rng.integers(len(pool)))]
        what = f"set to {json.dumps(parent[place[-1]])[:40]}"
    json.dump(meta, open(f, "w"))
    return f"{'.'.join(map(str, root_keys + place))} {what}"


def edit_store_metadata(rng, path, other):
    f = os.path.join(path, "zarr.json")
    return "zarr.json: " + _edit_json(rng, f, ("attributes", "tspvol"))


def edit_array_metadata(rng, path, other):
    name = ARRAYS[int(rng.integers(len(ARRAYS)))]
    f = os.path.join(path, name, "zarr.json")
    return f"{name}/zarr.json: " + _edit_json(rng, f)


def flip_endianness(rng, path, other):
    name = ARRAYS[int(rng.integers(len(ARRAYS)))]
    f = os.path.join(path, name, "zarr.json")
    meta = json.load(open(f))
    for codec in meta["codecs"]:
        if codec["name"] == "bytes":
            codec["configuration"] = {"endian": "big"}
    json.dump(meta, open(f, "w"))
    return f"{name}/zarr.json: big endian"


def garble_json(rng, path, other):
    f = os.path.join(path, (ARRAYS + [""])[int(rng.integers(len(ARRAYS) + 1))], "zarr.json")
    data = bytearray(open(f, "rb").read())
    i = int(rng.integers(len(data)))
    data[i:i + int(rng.integers(1, 8))] = rng.bytes(int(rng.integers(0, 8)))
    open(f, "wb").write(bytes(data))
    return f"garble {_rel(path, f)}"


def metadata_from_other_store(rng, path, other):
    name = (ARRAYS + [""])[int(rng.integers(len(ARRAYS) + 1))]
    f = os.path.join(name, "zarr.json")
    shutil.copyfile(os.path.join(other, f), os.path.join(path, f))
    return f"{f} from another store"


def fifo_metadata(rng, path, other):
    f = os.path.join(path, (ARRAYS + [""])[int(rng.integers(len(ARRAYS) + 1))], "zarr.json")
    os.remove(f)
    os.mkfifo(f)
    return f"a FIFO in place of {_rel(path, f)}"


# ----------------------------------------------------------------------------- tables
def rewrite_table(rng, path, other):
    """A table changed through zarr-python: a valid checksum over wrong values."""
    import zarr

    name = TABLES[int(rng.integers(len(TABLES)))]
    array = zarr.open_array(os.path.join(path, name), mode="r+")
    values = array[...]
    flat = values.reshape(-1)
    i = int(rng.integers(flat.size))
    kind = rng.integers(3)
    if kind == 0:
        flat[i] = flat[i] + 1 if values.dtype.kind in "iu" else flat[i] * 1.5 + 0.25
    elif kind == 1:
        flat[:] = np.roll(flat, 1)
    else:
        flat[i] = np.nan if values.dtype.kind == "f" else flat.max() + 7
    array[...] = values
    return f"rewrite {name} with zarr-python (element {i}, edit {kind})"


CORRUPTIONS = [
    swap_chunks, copy_chunk, chunk_from_other_store, truncate_chunk, extend_chunk, sparse_chunk, delete_chunk,
    flip_bytes, fifo_chunk, folder_chunk, symlink_chunk, edit_store_metadata, edit_array_metadata,
    flip_endianness, garble_json, metadata_from_other_store, fifo_metadata, rewrite_table,
]
