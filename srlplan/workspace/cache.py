"""On-disk cache of workspace results, keyed by a content hash.

Directory: the sub-folder ``workspace`` of the one cache root
(srlplan.cache.cache_root: ``$SRLPLAN_CACHE_DIR``, default ``~/.cache/srlplan``).
The key hashes everything that determines a result (the body
spec, the module geometry, the method and its parameters, and
:data:`CODE_VERSION`, bumped whenever an algorithm changes). Each entry is one file in
srlplan.cache's entry format (its key and the hash of its bytes in its header, checked
before use, written atomically); a refused entry is recomputed with a one-line notice.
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

from srlplan.cache import cache_root, notice, read_entry, write_entry

CODE_VERSION = "workspace-10"
ENTRY_KIND = "workspace"


def cache_dir() -> Path:
    """The cache folder (created lazily on first write)."""
    return cache_root() / "workspace"


def content_key(kind: str, payload: Any) -> str:
    """Hex digest of ``kind`` + canonical JSON of ``payload`` + the code version."""
    text = json.dumps({"kind": kind, "version": CODE_VERSION, "payload": payload},
                      sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def load(key: str) -> dict[str, np.ndarray] | None:
    """Arrays stored under ``key`` (read-only), or None when absent or refused.

    The entry (srlplan.cache entry format) must be the one of ``key`` with its payload's
    hash, and the arrays must be the names, dtypes and shapes its header lists; anything
    else is a one-line notice and a miss, so the caller recomputes and rewrites it.
    A solve asks for the same few entries once per candidate, so reads are memoised per
    process, keyed by the file's path, inode, size and modification time: the entries
    are content-addressed, and a rewritten file is read again.
    """
    path = cache_dir() / f"{key}.entry"
    try:
        st = path.stat()
    except OSError:
        return None
    return _read(str(path), key, st.st_ino, st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _read(path: str, key: str, ino: int, size: int, mtime_ns: int
          ) -> dict[str, np.ndarray] | None:
    entry = read_entry(Path(path), ENTRY_KIND, key)
    if entry is None:
        return None
    payload, header = entry
    manifest = header.get("arrays")
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        notice(Path(path), "does not hold readable arrays; recomputing it")
        return None
    if not isinstance(manifest, dict) or _manifest(arrays) != manifest:
        notice(Path(path), "holds other arrays than its header lists; recomputing it")
        return None
    for a in arrays.values():
        a.flags.writeable = False
    return arrays


def _manifest(arrays: dict[str, np.ndarray]) -> dict[str, list]:
    return {k: [a.dtype.str, list(a.shape)] for k, a in arrays.items()}


def store(key: str, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` under ``key`` atomically (a cache that cannot be written is a
    notice, not an error)."""
    buf = io.BytesIO()
    arrays = {k: np.asarray(a) for k, a in arrays.items()}
    np.savez(buf, **arrays)
    write_entry(cache_dir() / f"{key}.entry", ENTRY_KIND, key, buf.getvalue(),
                {"arrays": _manifest(arrays)})
