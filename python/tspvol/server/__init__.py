"""The browser viewer: ``tspvol serve``, or from Python::

    import tspvol
    from tspvol.server import create_app, run, running

    tree = tspvol.build(tspvol.datasets.shock_wave(), progress=False)
    run(create_app(tree), port=8000)            # blocks; Ctrl-C stops it

    with running(create_app(tree)) as url:      # in a background thread (notebooks, tests)
        print(url)

Frames are rendered by the Rust core on a few worker threads shared fairly between pages (the
core releases the GIL; see :mod:`tspvol.server.schedule`); each page gets its own renderer and
cache (see :mod:`tspvol.server.session`). The server answers only requests whose ``Host``
names the address it listens on (:mod:`tspvol.server.hosts`).
"""

from __future__ import annotations

import errno
import socket
import threading
from contextlib import contextmanager
from typing import Iterator

from ..errors import ParameterError
from .app import DEFAULT_MAX_SESSIONS, DEFAULT_SESSION_BUDGET, Viewer, create_app

__all__ = ["create_app", "run", "running", "bind", "Viewer", "DEFAULT_SESSION_BUDGET", "DEFAULT_MAX_SESSIONS"]

#: Seconds the server waits for open requests when told to stop.
GRACEFUL_SHUTDOWN_S = 2


class _Listening(socket.socket):
    """A listening socket that remembers the host it was asked for (the Host header check
    accepts that name)."""

    requested_host: str | None = None


def _allow(app, sock: socket.socket) -> None:
    """Tells ``app``'s Host check the address ``sock`` listens on."""
    hosts = getattr(getattr(app, "state", None), "hosts", None)
    if hosts is not None:
        hosts.allow(getattr(sock, "requested_host", None), str(sock.getsockname()[0]))


def bind(host: str = "127.0.0.1", port: int = 8000) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: any free port), or a ParameterError
    that says why not (in use, not an address of this machine)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ParameterError(f"port must be 0 to 65535, got {port!r}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ParameterError(f"host {host!r}: {exc.strerror}") from None
    family, kind, proto, _, address = infos[0]
    # The protocol must be given: asyncio turns Nagle's algorithm off (TCP_NODELAY) only on
    # sockets whose proto is IPPROTO_TCP, and with it on, each response waits ~40 ms for the
    # client's delayed ACK.
    sock = _Listening(family, kind, proto or socket.IPPROTO_TCP)
    sock.requested_host = host
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        reason = "is in use; choose another with --port" if exc.errno == errno.EADDRINUSE else f"cannot be opened: {exc.strerror}"
        raise ParameterError(f"port {port} on {host} {reason}") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def _server(app, sock: socket.socket, log_level: str = "warning"):
    import uvicorn

    config = uvicorn.Config(app, log_level=log_level, access_log=False, lifespan="on",
                            timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S)
    return uvicorn.Server(config)


def address(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{port}/"


def run(app, host: str = "127.0.0.1", port: int = 8000, *, sock: socket.socket | None = None,
        log_level: str = "warning") -> None:
    """Serves ``app`` until Ctrl-C (or SIGTERM); returns once every session is closed."""
    import signal

    sock = sock if sock is not None else bind(host, port)
    _allow(app, sock)
    server = _server(app, sock, log_level)
    previous = signal.getsignal(signal.SIGTERM)

    def stop(signum, frame):  # uvicorn re-raises the signal after its shutdown: end quietly
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, stop)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, previous)


@contextmanager
def running(app, host: str = "127.0.0.1", port: int = 0, timeout: float = 30.0) -> Iterator[str]:
    """Serves ``app`` in a background thread for the ``with`` block; yields its URL."""
    sock = bind(host, port)
    _allow(app, sock)
    server = _server(app, sock)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="tspvol-server", daemon=True)
    thread.start()
    try:
        for _ in range(int(timeout * 100)):
            if server.started or not thread.is_alive():
                break
            threading.Event().wait(0.01)
        if not server.started:
            raise RuntimeError("the viewer server did not start")
        yield address(sock)
    finally:
        server.should_exit = True
        thread.join(timeout)
        sock.close()
