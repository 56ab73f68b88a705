import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # tests/ importable (oracle.py)

import pytest  # noqa: E402


@pytest.fixture(scope="module")
def client():
    """A Dask client of a LocalCluster of two one-thread worker processes on loopback, for the
    tests of one module, stopped after them (the tests that use it skip without distributed)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None, env={"RAYON_NUM_THREADS": "1"})
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
