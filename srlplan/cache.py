"""The one on-disk cache of srlplan (layer 1: imports nothing of srlplan's domain).

Root: ``$SRLPLAN_CACHE_DIR``, default ``~/.cache/srlplan``; one sub-folder per user
of it (``workspace/``: workspace grids and volumes, srlplan.workspace.cache; ``qp/``:
compiled QP and collision functions, srlplan.control.codegen). Entries are keyed by
a content hash of what produced them.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """``$SRLPLAN_CACHE_DIR`` or ``~/.cache/srlplan`` (created lazily on first write)."""
    root = os.environ.get("SRLPLAN_CACHE_DIR") or str(Path.home() / ".cache" / "srlplan")
    return Path(root)
