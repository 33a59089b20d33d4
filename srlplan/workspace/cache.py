"""On-disk cache of workspace results, keyed by a content hash.

Directory: the sub-folder ``workspace`` of the one cache root
(srlplan.cache.cache_root: ``$SRLPLAN_CACHE_DIR``, default ``~/.cache/srlplan``).
The key hashes everything that determines a result (the body
spec, the module geometry, the method and its parameters, and
:data:`CODE_VERSION`, bumped whenever an algorithm changes). Files are written
atomically (srlplan.io.atomic_write_bytes), so a crash never leaves a partial
entry; an unreadable entry is recomputed.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from srlplan.cache import cache_root
from srlplan.io import atomic_write_bytes

CODE_VERSION = "workspace-9"


def cache_dir() -> Path:
    """The cache folder (created lazily on first write)."""
    return cache_root() / "workspace"


def content_key(kind: str, payload: Any) -> str:
    """Hex digest of ``kind`` + canonical JSON of ``payload`` + the code version."""
    text = json.dumps({"kind": kind, "version": CODE_VERSION, "payload": payload},
                      sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def load(key: str) -> dict[str, np.ndarray] | None:
    """Arrays stored under ``key`` (read-only), or None when absent or unreadable.

    A solve asks for the same few entries once per candidate, so reads are
    memoised per process, keyed by the file's path, size and modification time:
    the entries are content-addressed, and a rewritten file is read again.
    """
    path = cache_dir() / f"{key}.npz"
    try:
        st = path.stat()
    except OSError:
        return None
    return _read(str(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _read(path: str, size: int, mtime_ns: int) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    for a in arrays.values():
        a.flags.writeable = False
    return arrays


def store(key: str, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` under ``key`` atomically."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(cache_dir() / f"{key}.npz", buf.getvalue())
