"""Ctrl-C stops long work of the core: a frame, a reference frame and a build (in memory and
into a store) raise KeyboardInterrupt soon after SIGINT, and leave the renderer usable (its
next frame is the reference renderer's) and no store (nor a partial folder) behind.

Each test starts work that would take far longer than the test, sends SIGINT to this process
from a timer thread, and bounds how long the call took to return after it: a bound, not a
benchmark (the machine may be shared), hence generous.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001  (imports tspvol, retrying while the core is rebuilt)

DELAY = 0.3  # seconds from the start of the call to SIGINT
BOUND = 3.0  # seconds from SIGINT to the call's return, at most

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGINT") or os.name != "posix", reason="needs POSIX signals")


def interrupted(call):
    """Runs `call` with SIGINT sent DELAY seconds in; asserts it raised KeyboardInterrupt and
    returns the seconds from the signal to the return."""
    sent = []

    def send():
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(DELAY, send)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            call()
            # Work that ended before the signal: wait for it, so that it lands here.
            time.sleep(10)
        returned = time.perf_counter()
    finally:
        timer.cancel()
        timer.join()
    assert sent, "the call returned before the signal"
    after = returned - sent[0]
    assert after < BOUND, f"returned {after:.2f} s after SIGINT"
    return after


def field(n=64, steps=2):
    """A smooth field with structure everywhere (no transparent brick to skip)."""
    z, y, x = np.meshgrid(*(np.linspace(0, 3, n, dtype=np.float32),) * 3, indexing="ij")
    return np.stack([np.sin(x + 0.3 * t) * np.cos(y) + 0.5 * np.sin(z) for t in range(steps)]).astype(np.float32)


@pytest.fixture(scope="module")
def tree():
    return tspvol.build(field(), progress=False)


def slow_renderer(tree):
    """Frames at the core's smallest step: billions of samples, minutes of work."""
    tf = tspvol.TransferFunction(opacity=[(-1.5, 0.0), (1.5, 0.02)])
    return tspvol.Renderer(tree, 256, 256, transfer_function=tf, step=2.0**-16, threads=2, prefetch=False)


def assert_usable(renderer):
    """The renderer renders again: at an ordinary step, the reference renderer's frame."""
    renderer.step = 0.5
    frame = renderer.render(0)
    reference = renderer.render_reference(0)
    assert np.abs(frame.image - reference.image).max() < 1e-5
    assert frame.image[..., 3].max() > 0.05  # not blank


def test_ctrl_c_stops_a_frame(tree):
    renderer = slow_renderer(tree)
    after = interrupted(lambda: renderer.render(0))
    print(f"render returned {after * 1e3:.0f} ms after SIGINT")
    # An approximate frame (which keeps frames and images for reuse) stops as well.
    interrupted(lambda: renderer.render(1, 0.05, 0.05))
    assert_usable(renderer)


def test_ctrl_c_stops_a_reference_frame(tree):
    renderer = slow_renderer(tree)
    after = interrupted(lambda: renderer.render_reference(0))
    print(f"render_reference returned {after * 1e3:.0f} ms after SIGINT")
    assert_usable(renderer)


def test_cancel_from_another_thread_stops_a_frame(tree):
    renderer = slow_renderer(tree)
    threading.Timer(DELAY, renderer._core.cancel).start()
    started = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        renderer.render(0)
    assert time.perf_counter() - started < DELAY + BOUND
    assert_usable(renderer)


def big_series():
    """Steps that take a while to cut into bricks and far longer to build in all."""
    rng = np.random.default_rng(0)
    return rng.random((48, 96, 96, 96), dtype=np.float32)


def test_ctrl_c_stops_a_build_in_memory():
    data = big_series()
    after = interrupted(lambda: tspvol.build(data, brick=8, progress=False))
    print(f"build in memory returned {after * 1e3:.0f} ms after SIGINT")


def test_ctrl_c_stops_a_build_into_a_store(tmp_path):
    data = big_series()
    path = tmp_path / "run.tsp"
    after = interrupted(lambda: tspvol.build(data, path, brick=8, progress=False))
    print(f"build into a store returned {after * 1e3:.0f} ms after SIGINT")
    assert not path.exists()
    assert [p.name for p in tmp_path.iterdir()] == []
    with pytest.raises(tspvol.errors.StoreNotFoundError):
        tspvol.open(path)


def test_ctrl_c_stops_the_statistics_of_a_build(monkeypatch):
    """SIGINT while `finish` computes the statistics (the longest part of a build that does not
    read input)."""
    data = big_series()[:24]
    real = tspvol.tree._core.CoreTreeWriter

    class SignalAtFinish:
        def __init__(self, *args):
            self.writer = real(*args)

        def write_step(self, t, values):
            self.writer.write_step(t, values)

        def finish(self, *args):
            threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
            started = time.perf_counter()
            try:
                return self.writer.finish(*args)
            finally:
                self.took = time.perf_counter() - started

        def abort(self):
            self.writer.abort()

    made = []
    monkeypatch.setattr(tspvol.tree._core, "CoreTreeWriter", lambda *a: made.append(SignalAtFinish(*a)) or made[-1])
    with pytest.raises(KeyboardInterrupt):
        tspvol.build(data, brick=8, progress=False)
        time.sleep(10)
    assert made and hasattr(made[0], "took"), "the signal came before the statistics"
    assert made[0].took < BOUND


def test_ctrl_c_after_the_new_store_is_in_place_lets_the_build_finish(tmp_path):
    """Ctrl-C while a rebuild removes the store it replaced (the new one already in place,
    which cannot be taken back): the build finishes and says so, exit 0, the new store there;
    before, it raised with the new store in place."""
    import glob
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = str(Path(sys.executable).with_name("tspvol"))
    store = tmp_path / "s.tsp"
    subprocess.run([script, "build", "shock_wave", "-o", str(store)], check=True, capture_output=True)
    created = lambda: json.loads((store / "zarr.json").read_text())["attributes"]["tspvol"]["created"]  # noqa: E731
    before = created()
    time.sleep(1.1)  # `created` is to the second
    p = subprocess.Popen([script, "build", "shock_wave", "-o", str(store)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    seen = False
    while not seen and p.poll() is None:
        seen = bool(glob.glob(f"{store}.old-*"))
        time.sleep(0.002)
    if seen:
        p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    if not seen:
        pytest.skip("the replaced store was gone before it could be interrupted")
    assert p.returncode == 0, err
    assert out.startswith(f"wrote {store}") and created() != before
    assert glob.glob(f"{store}*") == [str(store)]
