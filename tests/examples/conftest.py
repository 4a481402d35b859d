"""The example clients run against a live ``somtrack demo`` from the browser tests' harness."""

from __future__ import annotations

import sys
from pathlib import Path

# tests/browser/harness.py starts the demo (and chromium); share it rather than copy it
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "browser"))
