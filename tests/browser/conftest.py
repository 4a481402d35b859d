"""Fixtures of the browser tests: one chromium and one ``somtrack demo`` per test module.

Not per session: Playwright's sync API keeps an event loop running in the main thread while it
is open, and the asyncio tests collected after these could not start theirs.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from harness import Demo, chromium_browser, live_demo, new_page


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium_browser() as b:
        yield b


TOKEN = "s3cret"


@pytest.fixture(scope="module")
def demo() -> Iterator[Demo]:
    # pages served from elsewhere (the browser client example) need their origin allowed; the
    # token makes every page pass ?token= on, as it must on a service that has one
    env = {"SOMTRACK_ALLOWED_ORIGINS": "*", "SOMTRACK_TOKEN": TOKEN}
    with live_demo(env=env) as d:
        d.wait_tracking()
        yield d


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    with new_page(browser) as p:
        yield p
