"""Fair scheduling of the viewer's renders: a fixed number of worker threads serve the sessions'
jobs round robin, so that one page's expensive requests cannot hold up another page's frames.

Each job belongs to a session and to one of its renderers (its *slot*) and has a class:
foreground frames first, then error measurements, then render-ahead. A worker takes the first
class that has a runnable job, and within it the next session after the one it served last
(round robin); a job is runnable when no other job of the same session and slot is running, so a
worker never waits for a renderer's lock and a session never has more than one render per
renderer in flight. A cancelled job that has not started is dropped.
"""

from __future__ import annotations

import threading
from collections import deque
from concurrent.futures import Future
from typing import Any, Callable, Hashable

__all__ = ["Scheduler", "Job", "FOREGROUND", "ERROR", "AHEAD"]

#: Job classes, served in this order.
FOREGROUND, ERROR, AHEAD = 0, 1, 2
_CLASSES = (FOREGROUND, ERROR, AHEAD)


class Job:
    """One call to run on a worker; ``future`` holds its result. ``cancel()`` drops it if it has
    not started (a started render is stopped through its renderer: ``Session.stop``)."""

    __slots__ = ("owner", "slot", "kind", "fn", "future")

    def __init__(self, owner: Hashable, slot: str, kind: int, fn: Callable[[], Any]):
        self.owner, self.slot, self.kind, self.fn = owner, slot, kind, fn
        self.future: Future = Future()

    def cancel(self) -> bool:
        return self.future.cancel()


class Scheduler:
    """``workers`` threads running the jobs :meth:`submit` queues, fairly between owners."""

    def __init__(self, workers: int, name: str = "tspvol-render"):
        if workers < 1:
            raise ValueError("a scheduler needs at least one worker")
        self._queues: list[dict[Hashable, deque[Job]]] = [{} for _ in _CLASSES]
        self._order: list[deque[Hashable]] = [deque() for _ in _CLASSES]  # owners with queued jobs
        self._running: set[tuple[Hashable, str]] = set()
        self._cond = threading.Condition()
        self._stopping = False
        self.cancelled = 0
        self._threads = [threading.Thread(target=self._work, name=f"{name}-{i}", daemon=True) for i in range(workers)]
        for t in self._threads:
            t.start()

    def submit(self, owner: Hashable, slot: str, kind: int, fn: Callable[[], Any]) -> Job:
        job = Job(owner, slot, kind, fn)
        with self._cond:
            if self._stopping:
                job.future.cancel()
                return job
            queues = self._queues[kind]
            if owner not in queues:
                queues[owner] = deque()
                self._order[kind].append(owner)
            queues[owner].append(job)
            self._cond.notify()
        return job

    def pending(self, owner: Hashable | None = None, kind: int | None = None) -> int:
        """Jobs queued and not yet started (of ``owner``, of class ``kind``)."""
        with self._cond:
            kinds = _CLASSES if kind is None else (kind,)
            return sum(len(q) for k in kinds for o, q in self._queues[k].items() if owner is None or o == owner)

    def running(self) -> int:
        """Jobs running now."""
        with self._cond:
            return len(self._running)

    def drop(self, owner: Hashable) -> None:
        """Cancels every queued job of ``owner`` (a session that ended)."""
        with self._cond:
            for kind in _CLASSES:
                for job in self._queues[kind].pop(owner, ()):
                    if job.future.cancel():
                        self.cancelled += 1
                if owner in self._order[kind]:
                    self._order[kind].remove(owner)

    def _take(self) -> Job | None:
        """The next runnable job (the caller holds the lock), or None."""
        for kind in _CLASSES:
            order, queues = self._order[kind], self._queues[kind]
            for _ in range(len(order)):
                owner = order[0]
                order.rotate(-1)  # served or not, the next owner comes first next time
                queue = queues[owner]
                while queue and queue[0].future.cancelled():
                    queue.popleft()
                    self.cancelled += 1
                if queue and (owner, queue[0].slot) not in self._running:
                    job = queue.popleft()
                    if not queue:
                        del queues[owner]
                        order.remove(owner)
                    return job
                if not queue:
                    del queues[owner]
                    order.remove(owner)
        return None

    def _work(self) -> None:
        while True:
            with self._cond:
                job = self._take()
                while job is None:
                    if self._stopping:
                        return
                    self._cond.wait()
                    job = self._take()
                if not job.future.set_running_or_notify_cancel():
                    self.cancelled += 1
                    job = None
                    continue
                key = (job.owner, job.slot)
                self._running.add(key)
            result = None
            try:
                result = job.fn()
            except BaseException as exc:  # handed to whoever waits for the job
                job.future.set_exception(exc)
            else:
                job.future.set_result(result)
            finally:
                with self._cond:
                    self._running.discard(key)
                    self._cond.notify_all()  # a job of the same slot may now run
                # An idle worker holds nothing of the session it served last.
                job = result = key = None

    def close(self) -> None:
        """Cancels what is queued and stops the workers after their current job."""
        with self._cond:
            self._stopping = True
            for kind in _CLASSES:
                for queue in self._queues[kind].values():
                    for job in queue:
                        job.future.cancel()
                self._queues[kind].clear()
                self._order[kind].clear()
            self._cond.notify_all()
