"""C code generation and compilation of CasADi functions, cached on disk (the QP's tick
data function, srlplan.control.qp; the collision frames, srlplan.control.collision).

The generated C source is hashed with the compiler and its flags; the shared library
lives in ``<cache root>/qp/`` (srlplan.cache.cache_root), so a second process with the
same configuration loads it instead of compiling. Needs a C compiler (``$CC``, default
``cc``); set ``solver.jit: false`` where there is none.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from srlplan.cache import cache_root
from srlplan.errors import SrlplanError
from srlplan.io import atomic_write_bytes


def compiled(fn: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """``fn`` as generated C, compiled and loaded (cached by the hash of its C source)."""
    name = fn.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c")
        cg.add(fn)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c")
        key = hashlib.sha256(src.read_bytes() + " ".join(flags).encode()).hexdigest()[:20]
        so = cache_root() / "qp" / f"{name}_{key}.so"
        if not so.exists():
            cc = os.environ.get("CC", "cc")
            out = Path(tmp, "lib.so")
            try:
                subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(out), str(src), "-lm"],
                               check=True, capture_output=True, text=True)
            except (OSError, subprocess.CalledProcessError) as exc:
                detail = getattr(exc, "stderr", "") or str(exc)
                raise SrlplanError(f"compiling the QP data function with {cc!r} failed "
                                   f"({detail.strip()[:300]}); set solver.jit: false") from None
            try:
                atomic_write_bytes(so, out.read_bytes())
            except OSError:
                # Cache not writable (read-only home, full disk): this process keeps its own
                # uncached copy instead of failing; the next process compiles again.
                so = Path(tempfile.mkdtemp(prefix="srlplan-qp-")) / so.name
                so.write_bytes(out.read_bytes())
    return ca.external(name, str(so))
