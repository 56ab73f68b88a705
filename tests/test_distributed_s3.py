"""Stores in an S3-compatible object store: a moto server on loopback, started for this module
and stopped after it, with dummy keys.

Built into S3 by a cluster and by this process, a store has the local store's chunks byte for
byte and its statistics to the bit; it renders from S3 (here and on the workers) the local
frames. The store's guarantees hold there too: an old store is removed before a new build
writes (nothing half-written opens, a failed build leaves no key), keys of anything else are
never overwritten, and a chunk changed in the bucket is found when read.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tspvol
from tspvol.errors import NonFiniteError, ParameterError, StoreError, StoreNotFoundError

pytest.importorskip("distributed")
s3fs = pytest.importorskip("s3fs")

BUCKET = "tspvol-test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def s3():
    """The storage options of a moto S3 server on loopback with an empty bucket."""
    server = Path(sys.executable).with_name("moto_server")
    if not server.exists():
        pytest.skip("moto[server] is not installed")
    port = _free_port()
    proc = subprocess.Popen([str(server), "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):  # at most 30 s for the server to listen
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        else:
            pytest.fail("the moto server did not start")
        options = {"endpoint_url": url, "key": "testing", "secret": "testing",
                   "client_kwargs": {"region_name": "us-east-1"}}
        import boto3  # moto's own dependency

        boto3.client("s3", endpoint_url=url, aws_access_key_id="testing", aws_secret_access_key="testing",
                     region_name="us-east-1").create_bucket(Bucket=BUCKET)
        yield options
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def series(steps=5):
    data = tspvol.datasets.shock_wave(nx=27, ny=13, nz=10, steps=steps).astype(np.float32)
    data[:, :2, :3, :4] = np.nan
    return data


def keys(s3, url: str) -> dict[str, bytes]:
    fs = s3fs.S3FileSystem(**s3)
    fs.invalidate_cache()
    root = url[len("s3://"):]
    return {p[len(root) + 1:]: fs.cat_file(p) for p in fs.find(root)}


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def same_stats(a, b) -> None:
    sa, sb = a.stats(), b.stats()
    for k in sa:
        assert np.array_equal(sa[k], sb[k], equal_nan=True), k


def test_a_store_built_into_s3_round_trips_and_renders(s3, client, tmp_path):
    data = series()
    local = tspvol.build(data, tmp_path / "local.tsp", brick=8, spacing=(1.0, 0.5, 2.0), progress=False)
    want = files(tmp_path / "local.tsp")
    del want["zarr.json"]
    for url, on in [(f"s3://{BUCKET}/here.tsp", None), (f"s3://{BUCKET}/cluster.tsp", client)]:
        built = tspvol.build(data, url, brick=8, spacing=(1.0, 0.5, 2.0), progress=False, storage_options=s3,
                             client=on)
        assert built.path == url
        same_stats(built, local)
        got = keys(s3, url)
        assert "zarr.json" in got
        del got["zarr.json"]
        assert got == want, url
        opened = tspvol.open(url, storage_options=s3)
        same_stats(opened, local)
        for t in range(data.shape[0]):
            np.testing.assert_array_equal(opened.read_step(t), data[t])

    tree = tspvol.open(f"s3://{BUCKET}/cluster.tsp", storage_options=s3)
    settings = tspvol.RenderSettings(40, 32, tspvol.Camera.orbit(tree, azimuth=20), None)
    exact = [tspvol.Renderer(local, settings).render(t, 0.0, 0.02) for t in range(5)]
    here = tspvol.Renderer(tree, settings)
    clustered = tspvol.Renderer(tree, settings, client=client)
    on_workers = list(clustered.iter_time(range(5), 0.0, 0.02))
    for t in range(5):
        np.testing.assert_allclose(here.render(t, 0.0, 0.02).image, exact[t].image, atol=1e-6, rtol=0)
        np.testing.assert_allclose(on_workers[t].image, exact[t].image, atol=1e-6, rtol=0)
        # Sort-last: each worker reads its subtrees' bricks from S3.
        np.testing.assert_allclose(clustered.render(t, 0.0, 0.02).image, exact[t].image, atol=1e-6, rtol=0)


def test_what_a_store_promises_holds_in_s3(s3, client, tmp_path):
    url = f"s3://{BUCKET}/kept.tsp"
    data = series(steps=4)
    tspvol.build(data, url, brick=8, progress=False, storage_options=s3)
    bad = data.copy()
    bad[3, 4, 5, 6] = np.inf
    # A new build removes the old store first: failed, it leaves no key, and nothing opens.
    for on in (None, client):
        tspvol.build(data, url, brick=8, progress=False, storage_options=s3)
        with pytest.raises(NonFiniteError, match="step 3"):
            tspvol.build(bad, url, brick=8, progress=False, storage_options=s3, client=on)
        assert keys(s3, url) == {}
        with pytest.raises(StoreNotFoundError):
            tspvol.open(url, storage_options=s3)
    # Keys of anything else are never overwritten.
    fs = s3fs.S3FileSystem(**s3)
    fs.pipe_file(f"{BUCKET}/notes/readme.txt", b"keep")
    with pytest.raises(ParameterError, match="not a tspvol store"):
        tspvol.build(data, f"s3://{BUCKET}/notes", brick=8, progress=False, storage_options=s3)
    assert fs.cat_file(f"{BUCKET}/notes/readme.txt") == b"keep"
    # A chunk changed in the bucket is found when read; one moved to another place too.
    tspvol.build(data, url, brick=8, progress=False, storage_options=s3)
    tree = tspvol.open(url, storage_options=s3)
    chunk = f"{BUCKET}/kept.tsp/bricks/c/1/2/0/0/0"
    original = fs.cat_file(chunk)
    fs.pipe_file(chunk, original[:-1] + bytes([original[-1] ^ 0xFF]))
    with pytest.raises(StoreError, match="leaf 1 at step 2.*corrupted"):
        tspvol.open(url, storage_options=s3).read_step(2)
    fs.pipe_file(chunk, fs.cat_file(f"{BUCKET}/kept.tsp/bricks/c/1/3/0/0/0"))
    with pytest.raises(StoreError, match="content hash"):
        tree.read_step(2)
    fs.rm(f"{BUCKET}/kept.tsp/zarr.json")
    with pytest.raises(StoreError, match="not a complete tspvol store"):
        tspvol.open(url, storage_options=s3)


def test_the_command_line_builds_into_and_reads_from_s3(s3, tmp_path):
    env = {**os.environ, "AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
           "AWS_DEFAULT_REGION": "us-east-1", "AWS_ENDPOINT_URL": s3["endpoint_url"], "PYTHONWARNINGS": "ignore"}
    url = f"s3://{BUCKET}/cli.tsp"
    run = lambda *args: subprocess.run([sys.executable, "-m", "tspvol.cli", *args], capture_output=True, text=True,
                                       env=env, timeout=120)
    done = run("build", "shock_wave:24x12x10x3", "-o", url, "--brick", "8")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"wrote {url}: 3 steps")
    done = run("render", url, "-o", str(tmp_path / "f.png"), "--width", "32", "--height", "24")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "f.png").stat().st_size > 0
    local = tspvol.build(tspvol.datasets.shock_wave(nx=24, ny=12, nz=10, steps=3), brick=8, progress=False)
    same_stats(tspvol.open(url, storage_options=s3), local)
