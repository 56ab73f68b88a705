"""The ``Host`` header check: the viewer answers only requests that name the address it listens
on, so that a web page elsewhere cannot reach it through a name of its own that resolves to this
machine (DNS rebinding).

Accepted: ``127.0.0.1``, ``localhost`` and ``[::1]``, the address the connection came in on, the
name the server was started with (``--host``), and any names given, each with the port the
server listens on (a Host without a port means port 80). Anything else gets 421 Misdirected
Request.
"""

from __future__ import annotations

import ipaddress
import json
import socket
from typing import Iterable

__all__ = ["AllowedHosts", "HostCheck", "LOOPBACK_NAMES", "split_host"]

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
_WILDCARDS = ("0.0.0.0", "::", "[::]", "")


def _name(host: str) -> str:
    """A host as the Host header writes it: lower case, IPv6 literals in brackets."""
    host = host.strip().lower().rstrip(".")
    if ":" in host and not host.startswith("["):
        host = f"[{ipaddress.ip_address(host).compressed}]" if _is_ip(host) else host
    return host


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text.strip("[]"))
    except ValueError:
        return False
    return True


def split_host(header: str) -> tuple[str, int] | None:
    """``(name, port)`` of a Host header value, or None when it is malformed."""
    header = header.strip()
    if header.startswith("["):
        end = header.find("]")
        if end < 0:
            return None
        name, rest = header[: end + 1], header[end + 1:]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else ""
        if not _is_ip(name):
            return None
        name = f"[{ipaddress.ip_address(name.strip('[]')).compressed}]"
    else:
        name, _, port_text = header.partition(":")
    if port_text == "":
        port = 80
    elif port_text.isdigit() and len(port_text) <= 5:
        port = int(port_text)
    else:
        return None
    return (_name(name), port) if name else None


class AllowedHosts:
    """The names a Host header may give; more can be added once the address is known."""

    def __init__(self, names: Iterable[str] = ()):
        self.names = set(LOOPBACK_NAMES)
        self.allow(*names)

    def allow(self, *names: str) -> None:
        """Accepts ``names`` too (the address the server was started with). A wildcard address
        (0.0.0.0, ::) adds this machine's host name."""
        for name in names:
            if name is None:
                continue
            if name.strip() in _WILDCARDS:
                self.names.add(_name(socket.gethostname()))
            else:
                self.names.add(_name(name))

    def accepts(self, header: str | None, server: tuple | None) -> bool:
        if header is None:
            return False
        parsed = split_host(header)
        if parsed is None:
            return False
        name, port = parsed
        if server is None:  # not served over a socket (an in-process test client): names only
            return name in self.names
        local, local_port = server[0], server[1]
        return port == local_port and (name in self.names or (_is_ip(name) and name == _name(str(local))))


class HostCheck:
    """ASGI middleware refusing requests whose Host header names another server."""

    def __init__(self, app, allowed: AllowedHosts):
        self.app, self.allowed = app, allowed

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        raw = headers.get(b"host")
        header = raw.decode("latin-1") if raw is not None else None
        if self.allowed.accepts(header, scope.get("server")):
            return await self.app(scope, receive, send)
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        body = json.dumps({"error": f"Host {header!r} is not an address this server listens on; open it as "
                                    f"http://127.0.0.1:PORT/ or http://localhost:PORT/ (or the --host it was "
                                    f"started with)"}).encode()
        await send({"type": "http.response.start", "status": 421,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
