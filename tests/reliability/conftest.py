"""Fixtures of the reliability suite: an in-process service on ephemeral 127.0.0.1 ports."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest

from service.app import Service
from service.config import load_settings

ServiceFactory = Callable[..., contextlib.AbstractAsyncContextManager[Service]]


def settings(**overrides: Any) -> Any:
    base: dict[str, Any] = {
        "udp": "127.0.0.1:0",
        "http": "127.0.0.1:0",
        "rcvbuf": 8 * 1024 * 1024,
        "log_level": "warning",
    }
    base.update(overrides)
    return load_settings(None, base, environ={})


@contextlib.asynccontextmanager
async def _running(**overrides: Any) -> AsyncIterator[Service]:
    tracker = overrides.pop("tracker_object", None)
    service = Service(settings(**overrides), tracker=tracker)
    async with service:
        yield service


@pytest.fixture(scope="session")
def _warm_tracker() -> None:
    """Run the default tracker over a few frames once, so its JIT-compiled parts (numba) are
    built before a test measures anything: the first frame otherwise takes seconds."""
    warm_up()


def warm_up() -> None:
    from bench.reliability_kit import synth_items
    from service.messages import frame_to_input
    from service.tracking.factory import default_kind, make_tracker
    from service.tracking.skeleton import load_skeleton

    tracker = make_tracker(default_kind(), load_skeleton("paper-19"))
    for item in synth_items("walk", rate=60.0, seed=0, count=20):
        tracker.update(frame_to_input(item.frame))


@pytest.fixture
def live_service(_warm_tracker: None) -> ServiceFactory:
    """``async with live_service(**settings) as svc:`` — the real service (default tracker)."""
    return _running
