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
    """Build the default tracker's JIT-compiled parts (numba) once, before a test measures
    anything, over every synthetic scenario (``bench.soak.warm_kernel_cache``): a kernel first
    used mid-test (an occluded joint, a ghost, a second person) compiles for seconds, and the
    live service falls behind and skims, so exact per-line counts no longer match. A few walk
    frames built only the common path."""
    from bench.soak import warm_kernel_cache

    warm_kernel_cache()


@pytest.fixture
def live_service(_warm_tracker: None) -> ServiceFactory:
    """``async with live_service(**settings) as svc:`` — the real service (default tracker)."""
    return _running
