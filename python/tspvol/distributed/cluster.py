"""Reaching a Dask cluster: a ``dask.distributed.Client``, or a scheduler address that a client
is made for, with a short connect timeout and an error that says what is wrong."""

from __future__ import annotations

from typing import Any

from ..errors import ClusterError, InputTypeError, MissingDependencyError

__all__ = ["CONNECT_TIMEOUT", "client_for", "workers", "split"]

#: Seconds to wait for a scheduler to answer (or for a first worker to join it).
CONNECT_TIMEOUT = 5.0


def _distributed():
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError(
            "a cluster needs dask.distributed: pip install 'tspvol[distributed]'"
        ) from None
    return distributed


def client_for(client: Any, timeout: float = CONNECT_TIMEOUT):
    """``client`` itself when it is a ``dask.distributed.Client``, else a client connected to
    the scheduler at that address (``tcp://host:port`` or ``host:port``). Refuses, as a
    :class:`~tspvol.errors.ClusterError` naming the address, one that is malformed, does not
    answer within ``timeout`` seconds, or has no worker by then."""
    distributed = _distributed()
    if isinstance(client, distributed.Client):
        made = client
    elif isinstance(client, str):
        address = client.strip()
        if not address or any(c.isspace() for c in address):
            raise ClusterError(f"scheduler: {client!r} is not an address such as tcp://127.0.0.1:8786")
        _probe(address, timeout)
        try:
            made = distributed.Client(address, timeout=f"{timeout}s")
        except Exception as exc:  # noqa: BLE001 - whatever answered, it is not a scheduler we can use
            reason = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise ClusterError(
                f"scheduler: {address} did not answer as a Dask scheduler within {timeout:g} s ({reason}); start one "
                "with 'dask scheduler' and workers with 'dask worker ADDRESS'"
            ) from None
    else:
        raise InputTypeError(
            f"client must be a dask.distributed.Client or a scheduler address, got {type(client).__name__}"
        )
    if not workers(made):
        try:
            made.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"scheduler {made.scheduler.address}: no worker joined within {timeout:g} s") from exc
    return made


def _probe(address: str, timeout: float) -> None:
    """Refuses at once an address that is malformed, or a TCP address where nothing listens."""
    import socket

    from distributed.comm.addressing import normalize_address, parse_address, parse_host_port

    hint = "start one with 'dask scheduler' and workers with 'dask worker ADDRESS'"
    try:
        scheme, where = parse_address(normalize_address(address))
        from distributed.comm.registry import backends

        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r}; known: {', '.join(sorted(backends))}")
        host, port = parse_host_port(where) if scheme in ("tcp", "tls") else (None, None)
    except (ValueError, TypeError) as exc:
        raise ClusterError(f"scheduler: {address!r} is not an address such as tcp://127.0.0.1:8786 ({exc})") from None
    if host is None:
        return
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ClusterError(f"scheduler: cannot reach {address} within {timeout:g} s ({exc}); {hint}") from None


def workers(client) -> list[str]:
    """The addresses of the cluster's workers, sorted (a stable order for owning work)."""
    return sorted(client.scheduler_info(n_workers=-1)["workers"]) if _takes_n_workers(client) else sorted(
        client.scheduler_info()["workers"])


def _takes_n_workers(client) -> bool:
    import inspect

    try:
        return "n_workers" in inspect.signature(client.scheduler_info).parameters
    except (TypeError, ValueError):  # pragma: no cover
        return False


def split(n: int, parts: int) -> list[range]:
    """``range(n)`` cut into at most ``parts`` contiguous ranges of nearly equal length (none
    empty)."""
    parts = max(1, min(parts, n))
    bounds = [round(i * n / parts) for i in range(parts + 1)]
    return [range(a, b) for a, b in zip(bounds, bounds[1:]) if b > a]
