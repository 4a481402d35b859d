"""protocol/ and service/tracking/ stay pure: no asyncio, sockets, websockets or pydantic."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {"asyncio", "socket", "websockets", "pydantic", "pydantic_settings", "asyncio_dgram"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", ["protocol", "service/tracking"])
def test_pure_packages_import_no_io(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"{package} has no modules"
    bad = {str(f.relative_to(ROOT)): sorted(_imports(f) & FORBIDDEN) for f in files}
    assert {k: v for k, v in bad.items() if v} == {}


def test_tracking_does_not_import_protocol() -> None:
    files = sorted((ROOT / "service/tracking").rglob("*.py"))
    offenders = [str(f.relative_to(ROOT)) for f in files if "protocol" in _imports(f)]
    assert offenders == []


def test_protocol_imports_nothing_from_the_rest() -> None:
    files = sorted((ROOT / "protocol").rglob("*.py"))
    offenders = [str(f.relative_to(ROOT)) for f in files if _imports(f) & {"service", "replay"}]
    assert offenders == []
