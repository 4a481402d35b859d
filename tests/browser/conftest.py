"""Fixtures of the browser tests: one chromium and one ``somtrack demo`` per session."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from harness import Demo, chromium_browser, live_demo, new_page


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    with chromium_browser() as b:
        yield b


@pytest.fixture(scope="session")
def demo() -> Iterator[Demo]:
    # pages served from elsewhere (the browser client example) need their origin allowed
    with live_demo(env={"SOMTRACK_ALLOWED_ORIGINS": "*"}) as d:
        yield d


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    with new_page(browser) as p:
        yield p
