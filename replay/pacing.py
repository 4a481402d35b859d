"""Waiting for absolute deadlines with sub-millisecond accuracy on an asyncio loop.

Theory of operation: the sender computes every deadline from one anchor (``t0 + k / rate``), so
a late wake-up never shifts later frames and the long-run rate has no drift. Waiting itself is a
hybrid: ``asyncio.sleep`` until ``spin`` seconds before the deadline (the loop's timer wakes up
to ~1 ms late, because epoll timeouts are whole milliseconds), then a short spin that still
yields to the loop (``sleep(0)``) so the command channel keeps being served. With an injected
``clock`` (tests in virtual time) the spin is off unless asked for.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

Clock = Callable[[], float]
Sleep = Callable[[float], Awaitable[None]]

DEFAULT_SPIN_S = 0.0012  # s: covers epoll's millisecond rounding plus a wake-up delay


class Pacer:
    """``await pacer.wait_until(deadline)`` returns the clock time it woke up at (s).

    clock : seconds, monotonic; default the running loop's ``time()``
    sleep : default ``asyncio.sleep``
    spin : seconds of yielding spin before each deadline (default 1.2 ms with the real clock,
        0 with an injected one)
    """

    def __init__(
        self, clock: Clock | None = None, sleep: Sleep | None = None, spin: float | None = None
    ) -> None:
        self._clock = clock
        self._sleep: Sleep = sleep or asyncio.sleep
        self.spin = (DEFAULT_SPIN_S if clock is None else 0.0) if spin is None else spin
        self.yielded = False

    def now(self) -> float:
        if self._clock is not None:
            return self._clock()
        return asyncio.get_running_loop().time()

    async def wait_until(self, deadline: float) -> float:
        """Sleep/spin until ``deadline`` (clock seconds); ``yielded`` tells if it awaited."""
        self.yielded = False
        while True:
            now = self.now()
            remaining = deadline - now
            if remaining <= 0:
                return now
            self.yielded = True
            if remaining > self.spin:
                await self._sleep(remaining - self.spin)
            else:
                await asyncio.sleep(0)
