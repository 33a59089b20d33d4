"""The one on-disk cache of srlplan and its entry format (layer 1: nothing of srlplan's
domain).

Root: ``$SRLPLAN_CACHE_DIR``, default ``~/.cache/srlplan``; one sub-folder per user of
it (``workspace/``: workspace grids and volumes, srlplan.workspace.cache; ``qp/``:
compiled QP and collision functions, srlplan.control.codegen).

An entry is one file, written atomically (srlplan.io.atomic_write_bytes)::

    srlplan-cache-entry 1\\n
    {"kind": ..., "key": ..., "size": ..., "sha256": ..., ...}\\n     (one JSON line)
    <payload bytes>

``key`` is the content hash of what produced the entry (the caller's inputs), ``sha256``
the hash of the payload itself. :func:`read_entry` trusts an entry only when it is a
regular file owned by this user and not writable by others, within the size bound, its
header parses, its kind and key are the ones asked for (an entry moved or copied in
place of another is refused), and its payload has the recorded size and hash (a
truncated or altered entry is refused). Anything else is one line on stderr and a miss,
so the caller recomputes (and rewrites) it: a cache entry is never trusted blindly and
never a crash.

What the hash does not do: someone who may write the cache folder may also write an
entry with a matching hash; the ownership and permission checks are the defence there,
as for ``~/.ssh``.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import sys
from pathlib import Path

from srlplan.io import atomic_write_bytes

MAGIC = b"srlplan-cache-entry 1\n"
MAX_ENTRY_BYTES = 1 << 30
"""Largest entry read (a workspace grid at 5 mm is about 30 MB)."""
MAX_HEADER_BYTES = 1 << 16

_noticed: set[str] = set()


def cache_root() -> Path:
    """``$SRLPLAN_CACHE_DIR`` or ``~/.cache/srlplan`` (created lazily on first write)."""
    root = os.environ.get("SRLPLAN_CACHE_DIR") or str(Path.home() / ".cache" / "srlplan")
    return Path(root)


def notice(path: Path, what: str) -> None:
    """One line on stderr about a cache entry (once per path and process)."""
    if str(path) in _noticed:
        return
    _noticed.add(str(path))
    print(f"srlplan: cache entry {path} {what}", file=sys.stderr, flush=True)


def payload_hash(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def write_entry(path: Path, kind: str, key: str, payload: bytes,
                meta: dict | None = None) -> bool:
    """Store ``payload`` as the entry ``key`` of ``kind`` at ``path`` (atomically); False,
    with a notice, when the cache cannot be written (the caller keeps its result)."""
    header = {**(meta or {}), "kind": kind, "key": key, "size": len(payload),
              "sha256": payload_hash(payload)}
    data = MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n" + payload
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        notice(path, f"could not be written ({exc.strerror or exc}); not cached")
        return False
    _noticed.discard(str(path))
    return True


class _Refused(Exception):
    pass


def _read_trusted(path: Path) -> bytes | None:
    """The bytes of ``path`` if it is a file we may trust; None when absent."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _Refused(f"cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISLNK(st.st_mode):
        raise _Refused("is a symbolic link, not a cache file")
    if stat.S_ISDIR(st.st_mode):
        raise _Refused("is a directory, not a cache file")
    if not stat.S_ISREG(st.st_mode):
        raise _Refused("is not a regular file")
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise _Refused("is not owned by this user")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise _Refused("is writable by other users")
    if st.st_size > MAX_ENTRY_BYTES:
        raise _Refused(f"is larger than {MAX_ENTRY_BYTES} bytes")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as fh:
            return fh.read(MAX_ENTRY_BYTES + 1)
    except OSError as exc:
        raise _Refused(f"cannot be read ({exc.strerror or exc})") from None


def read_entry(path: Path, kind: str, key: str) -> tuple[bytes, dict] | None:
    """(payload, header) of the entry ``key`` of ``kind`` at ``path`` when it checks out
    (see the module docstring); None when it is absent or refused (with a notice)."""
    try:
        data = _read_trusted(path)
        if data is None:
            return None
        if not data.startswith(MAGIC):
            raise _Refused("is not in srlplan's cache format")
        end = data.find(b"\n", len(MAGIC), len(MAGIC) + MAX_HEADER_BYTES)
        if end < 0:
            raise _Refused("has no header")
        try:
            header = json.loads(data[len(MAGIC):end])
        except (UnicodeDecodeError, ValueError):
            raise _Refused("has a broken header") from None
        if not (isinstance(header, dict) and isinstance(header.get("size"), int)
                and isinstance(header.get("sha256"), str)):
            raise _Refused("has a broken header")
        if header.get("kind") != kind or header.get("key") != key:
            raise _Refused("holds another entry (moved or copied in place)")
        payload = data[end + 1:]
        if len(payload) != header["size"]:
            raise _Refused(f"is truncated or padded ({len(payload)} of {header['size']} "
                           "bytes)")
        if payload_hash(payload) != header["sha256"]:
            raise _Refused("is corrupt (its bytes do not match their hash)")
    except _Refused as exc:
        notice(path, f"{exc}; recomputing it")
        return None
    return payload, header
