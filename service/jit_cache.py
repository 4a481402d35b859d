"""Where numba keeps its compiled kernels: a directory keyed by the tracking sources.

numba checks a cached kernel only against the file that defines it; a kernel that calls a
kernel of another module keeps the old callee's machine code after that module changes (an
upgrade, or a checkout), silently. Keying the cache directory by a digest of every source
under ``service/tracking`` makes any change there start a fresh cache. Must run before numba
is imported (``service.tracking`` imports this first); a ``NUMBA_CACHE_DIR`` set by the user
wins.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

TRACKING = Path(__file__).resolve().parent / "tracking"


def sources_digest(root: Path = TRACKING) -> str:
    """Short hex digest of every ``*.py`` under ``root`` (names and contents)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def configure() -> str | None:
    """Point numba's cache at ``<user cache>/somtrack/numba-<digest>``; the directory in use."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    where = str(base / "somtrack" / f"numba-{sources_digest()}")
    os.environ["NUMBA_CACHE_DIR"] = where
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before us: its config was read already
        numba.config.CACHE_DIR = where
    return where
