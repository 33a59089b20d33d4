"""C code generation and compilation of CasADi functions, cached on disk (the QP's tick
data function, srlplan.control.qp; the collision frames, srlplan.control.collision).

The entry's key hashes what produces the library: the generated C source, the compiler
and its flags. The library is stored in ``<cache root>/qp/`` (srlplan.cache.cache_root)
in srlplan.cache's entry format, so a second process with the same configuration loads
it instead of compiling. Before anything is loaded its bytes are checked against the
entry's key and hash (srlplan.cache.read_entry) and copied into a private temporary
file, which is what ``dlopen`` sees: a truncated, altered, swapped or replaced cache
file is recompiled with a one-line notice, never mapped (no SIGBUS, no foreign code
through a file changed after the check). Needs a C compiler (``$CC``, default ``cc``);
set ``solver.jit: false`` where there is none.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from srlplan.cache import cache_root, read_entry, write_entry
from srlplan.errors import SrlplanError

ENTRY_KIND = "casadi-library"


def _load(name: str, library: bytes) -> ca.Function:
    """``name`` from the shared library ``library`` (bytes already checked), loaded from a
    private copy that is removed once loaded (the mapping stays valid)."""
    with tempfile.TemporaryDirectory(prefix="srlplan-qp-") as tmp:
        path = Path(tmp, f"{name}.so")
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o700)
        with os.fdopen(fd, "wb") as fh:
            fh.write(library)
        return ca.external(name, str(path))


def compiled(fn: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """``fn`` as generated C, compiled and loaded (cached by the hash of its C source,
    compiler and flags)."""
    name = fn.name()
    cc = os.environ.get("CC", "cc")
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c")
        cg.add(fn)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c")
        key = hashlib.sha256(src.read_bytes() + b"\0" + cc.encode() + b"\0"
                             + " ".join(flags).encode()).hexdigest()[:32]
        entry = cache_root() / "qp" / f"{name}_{key}.entry"
        cached = read_entry(entry, ENTRY_KIND, key)
        if cached is not None:
            return _load(name, cached[0])
        out = Path(tmp, "lib.so")
        try:
            subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(out), str(src), "-lm"],
                           check=True, capture_output=True, text=True)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", "") or str(exc)
            raise SrlplanError(f"compiling the QP data function with {cc!r} failed "
                               f"({detail.strip()[:300]}); set solver.jit: false") from None
        library = out.read_bytes()
        # a cache that cannot be written (read-only home, full disk) is a notice: this
        # process keeps its own copy, the next one compiles again
        write_entry(entry, ENTRY_KIND, key, library, {"function": name, "cc": cc,
                                                      "flags": list(flags)})
        return _load(name, library)
