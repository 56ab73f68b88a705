"""The viewer under more pages than sessions, on loopback: 16 clients x 20 frames against 4
sessions. Every answer is a frame or the documented 503 (with Retry-After); a page's session is
kept for as long as it keeps asking (each client starts one session, ever); only sessions idle
for the idle timeout are evicted; the sessions held never exceed the limit; memory stays within
what the sessions' budgets allow, and a session that ends is freed at once (no reference cycle
keeps its renderers for the garbage collector). Bounded in requests and time; it stops by
itself."""

from __future__ import annotations

import gc
import json
import threading
import time
import weakref

import httpx
import pytest

import tspvol
from tspvol.server import create_app, running
from tspvol.server.session import EXACT_BUDGET_FRACTION, MIN_BUDGET, PREVIEW_BUDGET_FRACTION, READY_BUDGET_FRACTION

CLIENTS = 16
FRAMES = 20
SESSIONS = 4
BUDGET = 32 << 20
IDLE_TIMEOUT = 1.0
DEADLINE_S = 240  # only a hang reaches it
RETRY_S = 0.25    # clients retry sooner than Retry-After (allowed: they only get 503 again)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


@pytest.fixture(scope="module")
def tree():
    data = tspvol.datasets.shock_wave(nx=64, ny=32, nz=32, steps=8)
    return tspvol.build(data, brick=16, progress=False)


def test_more_pages_than_sessions(tree):
    app = create_app(tree, max_sessions=SESSIONS, memory_budget=BUDGET, idle_timeout=IDLE_TIMEOUT, queue_timeout=0.5)
    results: dict[int, list] = {i: [] for i in range(CLIENTS)}
    statuses: list[int] = []
    held: list[int] = []
    made: dict[str, weakref.ref] = {}
    lock = threading.Lock()
    stop = threading.Event()
    with running(app) as url:
        with httpx.Client(base_url=url) as c:  # warm: libraries loaded before memory is measured
            assert c.get("/api/frame?sid=warm&w=32&h=32&ahead=0").status_code == 200
            assert c.post("/api/close?sid=warm").json()["closed"]
        rss_before = _rss_bytes()

        def client(i: int) -> None:
            tolerance = "&tt=0.05" if i % 2 else ""
            with httpx.Client(base_url=url, timeout=60) as c:
                done = 0
                while done < FRAMES and not stop.is_set():
                    started = time.perf_counter()
                    r = c.get(f"/api/frame?sid=c{i}&t={done % 8}&w=96&h=80&ahead=2{tolerance}")
                    elapsed = time.perf_counter() - started
                    with lock:
                        statuses.append(r.status_code)
                    if r.status_code == 503:
                        assert int(r.headers["retry-after"]) >= 1
                        assert "every session is in use" in r.json()["error"]
                        time.sleep(RETRY_S)
                        continue
                    assert r.status_code == 200, r.text
                    meta = json.loads(r.headers["x-tspvol-frame"])
                    results[i].append((elapsed, meta["new_session"], meta["t"]))
                    if tolerance and done % 5 == 4:  # the page measures its frames' error
                        e = c.get(f"/api/error?sid=c{i}&t={done % 8}&w=96&h=80{tolerance}")
                        with lock:
                            statuses.append(e.status_code)
                        assert e.status_code == 200, e.text
                        assert e.json()["psnr_db"] is None or e.json()["psnr_db"] > 10
                    done += 1
                if i % 2:
                    c.post(f"/api/close?sid=c{i}")  # a page that closes; the others just stop

        def monitor() -> None:
            with httpx.Client(base_url=url) as c:
                while not stop.wait(0.1):
                    s = c.get("/api/status").json()
                    with lock:
                        held.append(s["sessions"])
                        for session in app.state.viewer.sessions.held():
                            made.setdefault(id(session), weakref.ref(session))

        gc.disable()  # sessions must go by reference counting alone
        threads = [threading.Thread(target=client, args=(i,), daemon=True) for i in range(CLIENTS)]
        watcher = threading.Thread(target=monitor, daemon=True)
        started = time.perf_counter()
        watcher.start()
        for t in threads:
            t.start()
        for t in threads:
            t.join(max(0.0, DEADLINE_S - (time.perf_counter() - started)))
        wall = time.perf_counter() - started
        stop.set()
        watcher.join(10)
        assert not any(t.is_alive() for t in threads), "the clients did not finish"
        status = httpx.get(url + "api/status").json()
        rss_growth = _rss_bytes() - rss_before
        for i in range(0, CLIENTS, 2):  # the pages that did not close
            httpx.post(url + f"api/close?sid=c{i}")
        assert httpx.get(url + "api/status").json()["sessions"] == 0
        for _ in range(100):  # a worker may still finish a render-ahead frame of a closed session
            if all(ref() is None for ref in made.values()):
                break
            time.sleep(0.05)
        gc.enable()
        assert len(made) >= SESSIONS and all(ref() is None for ref in made.values())

    # every client got all its frames; nothing but frames and the documented 503
    assert all(len(r) == FRAMES for r in results.values())
    assert set(statuses) <= {200, 503}
    # a page that keeps asking keeps its session: one new session per client, at its first frame
    for i, frames in results.items():
        assert [new for _, new, _ in frames] == [True] + [False] * (FRAMES - 1), i
    # only sessions idle for the timeout made way; never more sessions than allowed
    assert status["evicted"] <= CLIENTS // 2
    assert status["evicted"] == 0 or status["evicted_idle_min_s"] >= IDLE_TIMEOUT
    assert max(held) <= SESSIONS and status["sessions"] <= SESSIONS
    # memory: what the sessions' budgets allow (renderers, ready frames), not what 16 would
    per_session = BUDGET + max(MIN_BUDGET, BUDGET * PREVIEW_BUDGET_FRACTION) + \
        max(MIN_BUDGET, BUDGET * EXACT_BUDGET_FRACTION) + max(MIN_BUDGET, BUDGET * READY_BUDGET_FRACTION)
    assert rss_growth < SESSIONS * per_session
    latencies = sorted(e for r in results.values() for e, _, _ in r)
    print(f"\nload: {CLIENTS} clients x {FRAMES} frames, {SESSIONS} sessions: {len(statuses)} requests, "
          f"{statuses.count(503)} x 503, {status['evicted']} evicted (idle >= {status['evicted_idle_min_s']}), "
          f"p50 {1000 * latencies[len(latencies) // 2]:.0f} ms, p95 {1000 * latencies[int(0.95 * len(latencies))]:.0f} ms, "
          f"wall {wall:.1f} s, RSS +{rss_growth / 2**20:.0f} MB")
