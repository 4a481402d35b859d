"""Shared fixtures. Tests that need ../shared (real recordings, golden packets) skip with a reason
when it is absent, as it is on a user's machine."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
SHARED_DATA = SHARED / "data"
GOLDEN = SHARED / "dtrack-golden"


def shared_file(*parts: str) -> Path:
    """Path inside ../shared, or skip the test with a clear reason when it is not there."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is absent: ../shared is only on development and CI machines")
    return path


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} is absent: ../shared is only on development and CI machines")
    return SHARED_DATA
