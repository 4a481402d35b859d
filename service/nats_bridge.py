"""Fan-out beyond one machine: published frames to NATS (``serve --nats URL``).

Subjects (``prefix`` defaults to ``somtrack.v1``):

- ``<prefix>.<subject-id>.frames`` -- one message per tracked person per frame: the schema-v1
  ``frame`` message restricted to that person (``subjects`` holds only them, ``unlabeled`` is
  empty), so a consumer interested in one person subscribes to exactly that, e.g.
  ``somtrack.v1.body-1.frames`` or ``somtrack.v1.*.frames`` for everyone.
- ``<prefix>.all.frames`` -- the whole frame (all subjects and the unlabeled markers), the same
  bytes a WebSocket client without a subscription gets. ``somtrack relay`` listens here, so it
  needs no merging of per-person messages and adds no waiting.
- ``<prefix>.hello`` -- the ``hello`` message (skeleton), when the sink knows the skeleton:
  published on every (re)connect, and the reply to a request there; a relay asks once at start
  and listens for the announcements (the service may start after it, or restart).

Theory of operation: ``publish()`` runs on the service's event loop for every frame and must not
block, so it only appends to a bounded deque (dropping the oldest, counted) and wakes the sender
task. The sender task owns the connection: it connects (retrying forever with a fixed wait, so the
service starts and runs while NATS is down), then drains the deque into ``nc.publish``. While the
connection is down, frames are dropped and counted rather than buffered: a skeleton frame is stale
within milliseconds, and a burst of old frames after a reconnect would only mislead consumers.
nats-py reconnects by itself once connected; its callbacks keep the counters.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
from collections import deque
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from prometheus_client import CollectorRegistry, Counter, Gauge

if TYPE_CHECKING:  # nats-py is imported when a connection is made: `somtrack --help` stays quick
    from nats.aio.client import Client
    from nats.aio.msg import Msg

from service.messages import filter_message, hello_message
from service.tracking.skeleton import Skeleton

log = logging.getLogger(__name__)

DEFAULT_PREFIX = "somtrack.v1"
ALL = "all"


def frames_subject(prefix: str, subject_id: str) -> str:
    """``<prefix>.<subject_id>.frames``; ``subject_id`` is ``body-<n>`` or ``all``."""
    return f"{prefix}.{subject_id}.frames"


def hello_subject(prefix: str) -> str:
    return f"{prefix}.hello"


class NatsMetrics:
    """The bridge's counters, registered in the service's registry so /metrics shows them."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        r = registry if registry is not None else CollectorRegistry()
        self.published = Counter(
            "somtrack_nats_messages_published_total", "messages published to NATS", registry=r
        )
        self.dropped = Counter(
            "somtrack_nats_frames_dropped_total",
            "frames not sent to NATS (disconnected, queue_full, error)",
            ["reason"],
            registry=r,
        )
        self.received = Counter(
            "somtrack_nats_messages_received_total", "frames received from NATS (relay)", registry=r
        )
        self.reconnects = Counter(
            "somtrack_nats_reconnects_total", "NATS connections re-established", registry=r
        )
        self.disconnects = Counter(
            "somtrack_nats_disconnects_total", "NATS connections lost", registry=r
        )
        self.connected = Gauge("somtrack_nats_connected", "1 while connected to NATS", registry=r)

    def mark_connected(self, *, again: bool = False) -> None:
        self.connected.set(1)
        if again:
            self.reconnects.inc()

    def mark_disconnected(self) -> None:
        self.connected.set(0)
        self.disconnects.inc()


async def connect_forever(
    url: str,
    *,
    name: str,
    retry_wait: float = 0.5,
    on_disconnect: Callable[[], Awaitable[None]] | None = None,
    on_reconnect: Callable[[], Awaitable[None]] | None = None,
) -> Client:
    """A NATS client connected to ``url``, retrying the first connect until it succeeds.

    Once connected, nats-py reconnects by itself without limit. Cancel the caller to give up.
    """
    import nats

    first = True
    while True:
        try:
            return await nats.connect(
                url,
                name=name,
                connect_timeout=1,
                allow_reconnect=True,
                max_reconnect_attempts=-1,
                reconnect_time_wait=retry_wait,
                ping_interval=5,
                max_outstanding_pings=2,
                disconnected_cb=on_disconnect,
                reconnected_cb=on_reconnect,
                error_cb=_log_error,
            )
        except Exception as exc:  # any failure of the first connect: retry
            if first:
                log.warning(
                    "nats: cannot connect to %s (%s); retrying every %.1f s", url, exc, retry_wait
                )
                first = False
            await asyncio.sleep(retry_wait)


_LATENCY = re.compile(rb'"latency_ms":\s*([0-9.eE+-]+)')


def _latency_ms(payload: bytes) -> float | None:
    """``latency_ms`` as the publisher rendered it into ``payload`` (receipt -> sent)."""
    m = _LATENCY.search(payload)
    return float(m.group(1)) if m else None


async def _log_error(exc: Exception) -> None:
    log.debug("nats: %s", exc)


class NatsSink:
    """A :class:`service.sinks.FrameSink` publishing every frame to NATS (see module docstring).

    url : ``nats://host:4222`` (several, comma-separated, for a cluster)
    subject : subject prefix (``somtrack.v1``)
    skeleton : when given, the sink answers ``<prefix>.hello`` requests
    registry : the service's Prometheus registry for the ``somtrack_nats_*`` counters
    """

    name = "nats"

    def __init__(
        self,
        url: str,
        *,
        subject: str = DEFAULT_PREFIX,
        skeleton: Skeleton | None = None,
        registry: CollectorRegistry | None = None,
        queue_size: int = 64,
        retry_wait: float = 0.5,
    ) -> None:
        self.url = url
        self.prefix = subject
        self.skeleton = skeleton
        self.metrics = NatsMetrics(registry)
        self.retry_wait = retry_wait
        self._queue: deque[tuple[dict[str, Any], bytes]] = deque(maxlen=queue_size)
        self._wake = asyncio.Event()
        self._nc: Client | None = None
        self._task: asyncio.Task[None] | None = None
        self._hello: bytes | None = None
        self._up = asyncio.Event()
        self._closing = False
        if skeleton is not None:
            self._hello = json.dumps(hello_message(skeleton)).encode()

    @property
    def connected(self) -> bool:
        return self._nc is not None and self._nc.is_connected

    async def wait_connected(self) -> None:
        """Return once connected (at once when already connected)."""
        await self._up.wait()

    async def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name="nats-sink")

    def publish(self, message: dict[str, Any], payload: bytes) -> None:
        if not self.connected:
            self.metrics.dropped.labels("disconnected").inc()
            return
        if len(self._queue) == self._queue.maxlen:
            self.metrics.dropped.labels("queue_full").inc()
        self._queue.append((message, payload))
        self._wake.set()

    async def close(self) -> None:
        self._closing = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._nc is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._nc.close(), 2)
            self._nc = None
        self.metrics.connected.set(0)

    async def _run(self) -> None:
        self._nc = await connect_forever(
            self.url,
            name="somtrack-serve",
            retry_wait=self.retry_wait,
            on_disconnect=self._on_disconnect,
            on_reconnect=self._on_reconnect,
        )
        self.metrics.mark_connected()
        self._up.set()
        log.info("nats: connected to %s, publishing to %s.*.frames", self.url, self.prefix)
        if self._hello is not None:
            await self._nc.subscribe(hello_subject(self.prefix), cb=self._answer_hello)
            await self._announce()
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._queue:
                message, payload = self._queue.popleft()
                try:
                    await self._send(self._nc, message, payload)
                except Exception as exc:  # outbound buffer full, connection gone
                    self.metrics.dropped.labels("error").inc()
                    log.debug("nats: publish failed: %s", exc)

    async def _send(self, nc: Client, message: dict[str, Any], payload: bytes) -> None:
        await nc.publish(frames_subject(self.prefix, ALL), payload)
        n = 1
        subjects = message.get("subjects", ())
        latency = _latency_ms(payload) if subjects else None
        for subj in subjects:
            sid = str(subj["id"])
            one = filter_message(message, subjects=frozenset((sid,)), unlabeled=False)
            if latency is not None:  # the dict has the pipeline's placeholder; payload the real one
                one = {**one, "latency_ms": latency}
            data = json.dumps(one, separators=(",", ":"), allow_nan=False).encode()
            await nc.publish(frames_subject(self.prefix, sid), data)
            n += 1
        self.metrics.published.inc(n)

    async def _announce(self) -> None:
        """Publish the hello unasked: relays started before this service learn the skeleton."""
        if self._nc is not None and self._hello is not None:
            await self._nc.publish(hello_subject(self.prefix), self._hello)

    async def _answer_hello(self, msg: Msg) -> None:
        if msg.reply and self._hello is not None:
            await msg.respond(self._hello)

    async def _on_disconnect(self) -> None:
        self._up.clear()
        if self._closing:
            return
        self.metrics.mark_disconnected()
        self._queue.clear()
        log.warning("nats: disconnected from %s; reconnecting", self.url)

    async def _on_reconnect(self) -> None:
        self.metrics.mark_connected(again=True)
        self._up.set()
        log.info("nats: reconnected to %s", self.url)
        await self._announce()
