"""The WebSocket publisher: one latest-frame slot and one sender task per client.

Theory of operation: ``publish()`` runs on the event loop once per frame. It encodes the frame
JSON once per distinct subscription (most clients share the "everything" encoding, done before
``publish`` by the tracker worker), puts it into every client's slot (replacing, and counting,
a frame the client had not been sent yet) and wakes the client's sender. Each sender sends the
newest frame in its slot, at most ``max_rate_hz`` if the client asked. A client that stops
reading blocks only its own sender (in ``send``'s flow control), so it skips frames and never
delays the others; memory per client is one frame plus the transport's write buffer.

``latency_ms`` is patched into the encoded bytes at send time (the JSON is split around the
number), so every client gets its own receipt -> sent latency without re-encoding.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import time
from collections.abc import Callable, Iterable
from typing import Any

from websockets.asyncio.server import ServerConnection, broadcast
from websockets.exceptions import ConnectionClosed

from service.logs import get_logger, log_event
from service.messages import filter_message
from service.metrics import Metrics
from service.schema import ClientMessageError, Subscription, parse_client_message
from service.sinks import FrameSink

_log = get_logger("publisher")
_LATENCY_KEY = '"latency_ms":'
EVERYTHING = Subscription()


def dumps(message: dict[str, Any]) -> str:
    return json.dumps(message, separators=(",", ":"), allow_nan=False)


class EncodedFrame:
    """A frame's JSON, split around the ``latency_ms`` number, and its receipt time.

    ``t0`` is the receipt time on the publisher's clock (perf-counter seconds), or None for
    messages that carry their own latency (relayed frames).
    """

    __slots__ = ("frame", "head", "t0", "tail")

    def __init__(self, text: str, t0: float | None, frame: int = -1) -> None:
        self.t0 = t0
        self.frame = frame
        i = text.find(_LATENCY_KEY) if t0 is not None else -1
        if i < 0:
            self.head, self.tail = text.encode(), b""
            self.t0 = None
            return
        i += len(_LATENCY_KEY)
        j = i
        while j < len(text) and text[j] not in ",}":
            j += 1
        self.head, self.tail = text[:i].encode(), text[j:].encode()

    @classmethod
    def encode(cls, message: dict[str, Any], t0: float | None) -> EncodedFrame:
        return cls(dumps(message), t0, int(message.get("frame", -1)))

    def render(self, now: float) -> tuple[bytes, float]:
        """(bytes to send, latency in seconds or -1) at ``now`` (same clock as ``t0``)."""
        if self.t0 is None:
            return self.head, -1.0
        latency = max(now - self.t0, 0.0)
        return b"%b%.4f%b" % (self.head, latency * 1000.0, self.tail), latency


class Client:
    """One WebSocket client: its subscription, its latest-frame slot, its sender task."""

    def __init__(self, ws: ServerConnection, subscription: Subscription) -> None:
        self.ws = ws
        self.subscription = subscription
        self.slot: EncodedFrame | None = None
        self.wake = asyncio.Event()
        self.next_due = 0.0
        self.sent = 0
        self.busy = False  # the sender task is waiting in send() (flow control)
        self.peer = _peer(ws)


def _peer(ws: ServerConnection) -> str:
    try:
        addr = ws.remote_address
        return f"{addr[0]}:{addr[1]}"
    except (TypeError, IndexError, AttributeError):
        return "?"


class Publisher:
    """Fans frames out to WebSocket clients and sinks. Reusable by ``relay``: any source may
    call :meth:`publish` with ready schema-v1 frame dicts.

    Fast path: a client whose sender is idle and whose transport buffer is below websockets'
    write limit gets the frame written at once, inside ``publish`` (as ``websockets.broadcast``
    does: no task switch per client, which is most of the cost with many clients). Any other
    client gets it in its slot, for its sender task, which waits for the client's flow control.

    ``hello`` is the first message each client gets; ``clock`` is perf-counter seconds.
    """

    def __init__(
        self,
        hello: dict[str, Any],
        metrics: Metrics,
        *,
        sinks: Iterable[FrameSink] = (),
        max_clients: int = 256,
        send_buffer: int = 0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.hello_text = dumps(hello)
        self.joint_names = frozenset(hello.get("skeleton", {}).get("joints", ()))
        self.metrics = metrics
        self.sinks = list(sinks)
        self.max_clients = max_clients
        self.send_buffer = send_buffer
        self.clock = clock
        self.clients: set[Client] = set()
        self.frames_published = 0
        self._closing = False

    # -- frames in ---------------------------------------------------------------------------

    def publish(
        self,
        message: dict[str, Any],
        encoded: EncodedFrame | None = None,
        t0: float | None = None,
    ) -> None:
        """Send ``message`` (a frame dict) to every client and sink; never blocks.

        ``encoded`` is the message's "everything" encoding when the caller has it already;
        ``t0`` the receipt time (perf counter) used for ``latency_ms`` (None: keep the
        message's own ``latency_ms``).
        """
        if encoded is None:
            encoded = EncodedFrame.encode(message, t0)
        cache: dict[tuple[object, ...], EncodedFrame] = {EVERYTHING.content_key: encoded}
        dropped = 0
        clock, metrics = self.clock, self.metrics
        last_latency = -1.0  # of the fan-out's last direct write: one histogram sample a frame
        for client in self.clients:
            sub = client.subscription
            enc = cache.get(sub.content_key)
            if enc is None:
                narrowed = filter_message(
                    message, subjects=sub.subjects, joints=sub.joints, unlabeled=sub.unlabeled
                )
                enc = cache[sub.content_key] = EncodedFrame.encode(narrowed, encoded.t0)
            ws = client.ws
            if not client.busy and ws.transport.get_write_buffer_size() < ws.write_limit_high:
                now = clock()
                if not self._due(client, now):
                    metrics.ws_dropped("rate_limit")
                    continue
                data, last_latency = enc.render(now)
                broadcast((ws,), data, text=True)  # a write, no await: flow control is above
                client.sent += 1
                continue
            if client.slot is not None:
                dropped += 1
            client.slot = enc
            client.wake.set()
        if last_latency >= 0:
            metrics.frame_latency.observe(last_latency)
        if dropped:
            self.metrics.ws_dropped("slow_client", dropped)
        self.frames_published += 1
        self.metrics.frames_published.inc()
        if self.sinks:
            payload, _ = encoded.render(self.clock())
            for sink in self.sinks:
                try:
                    sink.publish(message, payload)
                except Exception:
                    _log.exception("sink_failed", extra={"fields": {"sink": sink.name}})

    # -- clients -----------------------------------------------------------------------------

    async def serve(self, ws: ServerConnection, subscription: Subscription = EVERYTHING) -> None:
        """Run one client connection to its end (the websockets handler calls this)."""
        if self._closing:
            await ws.close(1001, "server shutting down")
            return
        if len(self.clients) >= self.max_clients:
            await ws.close(1013, "too many clients")
            return
        client = Client(ws, subscription)
        if self.send_buffer:
            _limit_send_buffer(ws, self.send_buffer)
        await ws.send(self.hello_text)
        self.clients.add(client)
        self.metrics.ws_clients.set(len(self.clients))
        log_event(_log, "client_connected", peer=client.peer, clients=len(self.clients))
        sender = asyncio.create_task(self._send_loop(client), name=f"ws-sender {client.peer}")
        try:
            await self._read_loop(client)
        finally:
            self.clients.discard(client)
            self.metrics.ws_clients.set(len(self.clients))
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await sender
            log_event(
                _log,
                "client_disconnected",
                peer=client.peer,
                sent=client.sent,
                code=ws.close_code,
                clients=len(self.clients),
            )

    def check(self, subscription: Subscription) -> Subscription:
        """``subscription`` if its joints are the skeleton's; raises ClientMessageError."""
        joints = subscription.joints
        if joints is not None and self.joint_names and not joints <= self.joint_names:
            unknown = ", ".join(sorted(joints - self.joint_names))
            raise ClientMessageError(f"joints: unknown joint(s) {unknown}")
        return subscription

    async def _read_loop(self, client: Client) -> None:
        try:
            async for text in client.ws:
                try:
                    client.subscription = self.check(parse_client_message(text))
                except ClientMessageError as exc:
                    await client.ws.send(dumps({"type": "error", "message": str(exc)}))
                    continue
                client.next_due = 0.0
                log_event(_log, "client_subscribed", peer=client.peer, **_describe(client))
        except ConnectionClosed:
            pass

    async def _send_loop(self, client: Client) -> None:
        ws, clock, metrics = client.ws, self.clock, self.metrics
        observe = metrics.frame_latency.observe
        while True:
            await client.wake.wait()
            client.wake.clear()
            enc, client.slot = client.slot, None
            if enc is None:
                continue
            now = clock()
            if not self._due(client, now):
                metrics.ws_dropped("rate_limit")
                continue
            data, latency = enc.render(now)
            client.busy = True
            try:
                await ws.send(data, text=True)
            finally:
                client.busy = False
            client.sent += 1
            if latency >= 0:
                observe(latency)

    @staticmethod
    def _due(client: Client, now: float) -> bool:
        """Whether the client's ``max_rate_hz`` lets a frame go now (and book it if so)."""
        rate = client.subscription.max_rate_hz
        if rate is None:
            return True
        if now < client.next_due:
            return False
        period = 1.0 / rate
        due = client.next_due + period
        # on schedule: keep the grid (the average rate stays exact); first frame, or behind by
        # more than a period (a pause): start a new grid from now
        client.next_due = due if due >= now else now + period
        return True

    async def close(self, code: int = 1001, reason: str = "server shutting down") -> None:
        """Close every client with ``code`` (1001: going away) and wait for them."""
        self._closing = True
        clients = list(self.clients)
        await asyncio.gather(*(c.ws.close(code, reason) for c in clients), return_exceptions=True)


def _limit_send_buffer(ws: ServerConnection, size: int) -> None:
    """Cap the kernel buffer of a client: a stalled client then blocks its sender (and skips
    frames) after ``size`` bytes instead of after the OS's autotuned megabytes of stale frames."""
    sock = ws.transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, size)


def _describe(client: Client) -> dict[str, Any]:
    sub = client.subscription
    return {
        "subjects": ",".join(sorted(sub.subjects)) if sub.subjects is not None else "*",
        "joints": ",".join(sorted(sub.joints)) if sub.joints is not None else "*",
        "max_rate_hz": sub.max_rate_hz,
        "unlabeled": sub.unlabeled,
    }
