"""Stores in object stores: ``s3://bucket/run.tsp`` (and any other fsspec URL) as the core's
object store (``store/storage.rs``), through an fsspec file system.

The core asks five things of a store (:class:`ObjectStore`): ``get(key, max)``, ``put(key,
data)``, ``delete(key)`` (a key and everything under ``key/``), ``is_empty()`` and ``url``. An
object store has no rename, so a build there writes at the store's own keys and makes the
store open by writing its group ``zarr.json`` last; an old store at the same URL is removed
first, its ``zarr.json`` before anything else (``docs/store.md``).

Where the file system's options come from: ``storage_options`` (a dict, as fsspec and
zarr-python take it: for S3 ``endpoint_url``, ``key``, ``secret``, ``client_kwargs``), else the
environment (``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_ENDPOINT_URL``, ...). A
store object is pickled as its URL and options, so that every worker of a cluster opens the
same store.
"""

from __future__ import annotations

import os
import re
from typing import Any

from ..errors import InputTypeError, MissingDependencyError, StoreError

__all__ = ["ObjectStore", "is_url", "location"]

_URL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*://")


def is_url(path: Any) -> bool:
    """Whether ``path`` is a URL (``s3://...``, ``gs://...``, ``memory://...``) rather than a
    file system path. ``file://`` URLs are paths."""
    return isinstance(path, str) and bool(_URL.match(path)) and not path.startswith("file://")


class ObjectStore:
    """The keys under one URL of an fsspec file system, as the core reads and writes them."""

    def __init__(self, url: str, storage_options: dict | None = None):
        if not is_url(url):
            raise InputTypeError(f"an object store needs a URL such as s3://bucket/run.tsp, got {url!r}")
        if storage_options is not None and not isinstance(storage_options, dict):
            raise InputTypeError(f"storage_options must be a dict, got {type(storage_options).__name__}")
        self.url = url.rstrip("/")
        self.storage_options = dict(storage_options or {})
        self._fs = None
        self._root = None

    def __getstate__(self):
        return {"url": self.url, "storage_options": self.storage_options}

    def __setstate__(self, state):
        self.__init__(state["url"], state["storage_options"])

    def __repr__(self) -> str:
        return f"ObjectStore({self.url!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, ObjectStore) and (self.url, self.storage_options) == (other.url, other.storage_options)

    def __hash__(self) -> int:
        return hash((self.url, repr(sorted(self.storage_options.items()))))

    @property
    def fs(self):
        if self._fs is None:
            try:
                import fsspec
            except ImportError:  # pragma: no cover - dask[array] brings fsspec
                raise MissingDependencyError("an object store needs fsspec: pip install 'tspvol[distributed]'") from None
            try:
                self._fs, self._root = fsspec.core.url_to_fs(self.url, **self.storage_options)
            except ImportError as exc:
                raise MissingDependencyError(
                    f"{self.url}: {exc}; for s3:// URLs install s3fs: pip install 'tspvol[distributed]'"
                ) from None
            except (ValueError, TypeError) as exc:
                raise StoreError(f"{self.url}: cannot open the object store: {exc}") from None
        return self._fs

    def _path(self, key: str) -> str:
        fs = self.fs
        return f"{self._root}/{key}" if key else self._root

    # -- what the core calls -----------------------------------------------------------
    def get(self, key: str, max: int) -> bytes | None:
        """At most the first ``max + 1`` bytes of ``key`` (the core refuses more than ``max``),
        None when there is no such key."""
        try:
            return self.fs.cat_file(self._path(key), start=0, end=int(max) + 1)
        except FileNotFoundError:
            return None

    def put(self, key: str, data: bytes) -> None:
        self.fs.pipe_file(self._path(key), bytes(data))

    def delete(self, key: str) -> None:
        """Removes ``key`` and every key under ``key/`` ("" removes every key of the store)."""
        fs = self.fs
        path = self._path(key)
        fs.invalidate_cache()
        found = []
        if key and fs.isfile(path):
            found.append(path)
        found.extend(p for p in fs.find(path) if p != path or not key)
        if found:
            fs.rm(sorted(set(found)))
        fs.invalidate_cache()

    def is_empty(self) -> bool:
        fs = self.fs
        fs.invalidate_cache()
        try:
            return not fs.find(self._root, maxdepth=None)
        except FileNotFoundError:
            return True


def location(path: Any, storage_options: dict | None = None):
    """What the core takes as a store's place: a normalised path, or an :class:`ObjectStore`
    for a URL."""
    if isinstance(path, ObjectStore):
        return path
    if is_url(path):
        return ObjectStore(path, storage_options)
    if storage_options:
        raise InputTypeError("storage_options apply to a store at a URL (s3://...), not to a path")
    if isinstance(path, str) and path.startswith("file://"):
        path = path[len("file://"):]
    return os.path.normpath(os.fspath(path))
