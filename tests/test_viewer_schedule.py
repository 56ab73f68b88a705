"""The viewer's scheduler: pages are served round robin, foreground frames before error
measurements before render-ahead, one job per page and renderer at a time, and cancelled or
dropped jobs never run."""

from __future__ import annotations

import threading

import pytest

from tspvol.server.schedule import AHEAD, ERROR, FOREGROUND, Scheduler

WAIT = 30  # seconds: only a hang reaches it


@pytest.fixture
def one_worker():
    s = Scheduler(1)
    yield s
    s.close()


def _gate(scheduler: Scheduler) -> threading.Event:
    """Holds the worker(s) until the returned event is set."""
    release = threading.Event()
    started = threading.Event()

    def hold():
        started.set()
        release.wait(WAIT)

    scheduler.submit("gate", "main", FOREGROUND, hold)
    assert started.wait(WAIT)
    return release


def test_pages_are_served_round_robin_by_class(one_worker):
    order = []
    release = _gate(one_worker)
    jobs = []
    for owner, slot, kind, name in [("a", "main", AHEAD, "a-ahead"), ("a", "main", FOREGROUND, "a1"),
                                    ("a", "preview", FOREGROUND, "a2"), ("a", "exact", FOREGROUND, "a3"),
                                    ("b", "main", FOREGROUND, "b1"), ("c", "exact", ERROR, "c-error"),
                                    ("c", "main", FOREGROUND, "c1"), ("b", "preview", FOREGROUND, "b2")]:
        jobs.append(one_worker.submit(owner, slot, kind, lambda name=name: order.append(name)))
    release.set()
    for job in jobs:
        job.future.result(WAIT)
    # foreground a, b, c in turn, then what a and b still have; then errors; then render-ahead
    assert order == ["a1", "b1", "c1", "a2", "b2", "a3", "c-error", "a-ahead"]


def test_one_job_per_page_and_renderer_at_a_time():
    s = Scheduler(2)
    try:
        order = []
        release = threading.Event()
        running = threading.Event()

        def first():
            running.set()
            release.wait(WAIT)
            order.append("a1 done")

        a1 = s.submit("a", "main", FOREGROUND, first)
        assert running.wait(WAIT)
        a2 = s.submit("a", "main", FOREGROUND, lambda: order.append("a2"))  # same renderer: waits
        b1 = s.submit("b", "main", FOREGROUND, lambda: order.append("b1"))  # another page: runs now
        b1.future.result(WAIT)
        assert order == ["b1"] and not a2.future.done()
        release.set()
        a1.future.result(WAIT)
        a2.future.result(WAIT)
        assert order == ["b1", "a1 done", "a2"]
    finally:
        s.close()


def test_cancelled_and_dropped_jobs_never_run(one_worker):
    ran = []
    release = _gate(one_worker)
    cancelled = one_worker.submit("a", "main", FOREGROUND, lambda: ran.append("cancelled"))
    dropped = [one_worker.submit("b", slot, kind, lambda: ran.append("dropped"))
               for slot, kind in (("main", FOREGROUND), ("main", AHEAD), ("exact", ERROR))]
    kept = one_worker.submit("c", "main", FOREGROUND, lambda: ran.append("kept"))
    assert cancelled.cancel()
    assert one_worker.pending("b") == 3
    one_worker.drop("b")
    assert one_worker.pending("b") == 0 and all(j.future.cancelled() for j in dropped)
    release.set()
    kept.future.result(WAIT)
    assert ran == ["kept"] and one_worker.cancelled == 4


def test_a_jobs_error_reaches_its_caller_and_the_worker_goes_on(one_worker):
    def fail():
        raise ValueError("bad view")

    with pytest.raises(ValueError, match="bad view"):
        one_worker.submit("a", "main", FOREGROUND, fail).future.result(WAIT)
    assert one_worker.submit("a", "main", FOREGROUND, lambda: 42).future.result(WAIT) == 42


@pytest.fixture(scope="module")
def tree():
    import tspvol

    tree = tspvol.build(tspvol.datasets.shock_wave(nx=16, ny=8, nz=8, steps=3), brick=8, progress=False)
    # Loads matplotlib as the viewer does when it starts: imported inside a session's first
    # render, it would keep that render's frames (pyparsing stores tracebacks at import).
    tspvol.TransferFunction().resolve(tree)
    return tree


@pytest.mark.parametrize("queued", [True, False])
def test_a_closed_session_is_freed_at_once(one_worker, tree, queued):
    """Nothing keeps a closed session (and its renderers' memory) for the garbage collector:
    not its cancelled render-ahead job, not the worker that ran its last job."""
    import gc
    import weakref

    from tspvol.server.session import Session
    from tspvol.server.view import FrameRequest, View

    gc.disable()
    try:
        session = Session("a", tree, 16 << 20, 1, one_worker)
        request = FrameRequest(View(width=16, height=16))
        one_worker.submit(session, "main", FOREGROUND, lambda: session.render(request)).future.result(WAIT)
        release = _gate(one_worker) if queued else None
        session.render_ahead(request, 2)
        if queued:
            assert one_worker.pending(session) == 1
        else:  # let render-ahead run to its end: the worker's last job was this session's
            while one_worker.pending(session) or session.ahead_rendered < 2:
                one_worker.submit("x", "main", FOREGROUND, lambda: None).future.result(WAIT)
        freed = weakref.ref(session)
        session.close()
        del session
        if release is not None:
            release.set()
        one_worker.submit("x", "main", FOREGROUND, lambda: None).future.result(WAIT)  # the worker is idle
        assert freed() is None
    finally:
        gc.enable()
