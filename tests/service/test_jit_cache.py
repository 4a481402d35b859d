"""numba's cache directory is keyed by the tracking sources (service.jit_cache)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from service.jit_cache import sources_digest


def test_the_digest_changes_with_any_tracking_source(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    before = sources_digest(tmp_path)
    assert sources_digest(tmp_path) == before
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert sources_digest(tmp_path) != before


def test_importing_tracking_points_numba_at_the_keyed_directory(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = (
        "import service.tracking, numba, os; "
        "print(os.environ['NUMBA_CACHE_DIR']); print(numba.config.CACHE_DIR)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    want = str(tmp_path / "somtrack" / f"numba-{sources_digest()}")
    assert out == [want, want]
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    assert out == [str(tmp_path / "mine")] * 2
