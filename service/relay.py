"""``somtrack relay --nats URL``: the same ``/ws`` API, fed from NATS instead of a tracker.

A relay runs on any machine that reaches the NATS server; any number of relays fan one service's
frames out to many clients. It reuses the service's :class:`~service.publisher.Publisher` and
:class:`~service.http.WebServer` unchanged, so clients cannot tell a relay from the service
(hello, frames, subscriptions, ``/healthz``, ``/metrics``, the viewer).

Theory of operation: the web server starts at once with a ``hello`` built from ``--skeleton``; a
background task connects to NATS (retrying until it can), subscribes to ``<prefix>.all.frames``
and ``<prefix>.hello`` and asks there for the service's own hello (which then replaces the local
one for new clients; the service also announces it whenever it connects). Each NATS message is
handed to ``Publisher.publish`` with its bytes as the encoding, keeping the service's
``latency_ms`` (receipt -> sent at the service: the relay's own hop is on another clock, so
``bench/bench_relay.py`` measures it instead).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
from typing import TYPE_CHECKING, Any

from service.http import WebServer
from service.logs import configure_logging, get_logger, log_event
from service.messages import hello_message
from service.metrics import Metrics
from service.nats_bridge import (
    ALL,
    DEFAULT_PREFIX,
    NatsMetrics,
    connect_forever,
    frames_subject,
    hello_subject,
)
from service.publisher import EncodedFrame, Publisher, dumps
from service.tracking.skeleton import load_skeleton

if TYPE_CHECKING:
    from nats.aio.client import Client
    from nats.aio.msg import Msg

_log = get_logger("relay")


class Relay:
    """NATS ``<prefix>.all.frames`` -> WebSocket clients on ``host:port``."""

    def __init__(
        self,
        nats_url: str,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        prefix: str = DEFAULT_PREFIX,
        skeleton: str = "paper-19",
        token: str | None = None,
        allowed_origins: tuple[str, ...] = (),
        max_clients: int = 256,
        retry_wait: float = 0.5,
    ) -> None:
        self.nats_url = nats_url
        self.prefix = prefix
        self.retry_wait = retry_wait
        self.metrics = Metrics()
        self.nats_metrics = NatsMetrics(self.metrics.registry)
        self.publisher = Publisher(
            hello_message(load_skeleton(skeleton)), self.metrics, max_clients=max_clients
        )
        self.web = WebServer(
            self.publisher,
            self.metrics,
            self.health,
            host=host,
            port=port,
            token=token,
            allowed_origins=allowed_origins,
        )
        self.frames = 0
        self.last_frame: int | None = None
        self._nc: Client | None = None
        self._task: asyncio.Task[None] | None = None

    @property
    def url(self) -> str:
        return self.web.url

    @property
    def ws_url(self) -> str:
        return self.web.ws_url

    def health(self) -> dict[str, Any]:
        connected = self._nc is not None and self._nc.is_connected
        return {
            "status": "ok" if connected else "degraded",
            "role": "relay",
            "source": f"nats {self.nats_url} {frames_subject(self.prefix, ALL)}",
            "nats_connected": connected,
            "frames": self.frames,
            "last_frame": self.last_frame,
            "clients": len(self.publisher.clients),
        }

    async def start(self) -> None:
        await self.web.start()
        self._task = asyncio.create_task(self._run(), name="relay-nats")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._nc is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._nc.close(), 2)
        await self.web.close()

    async def __aenter__(self) -> Relay:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _run(self) -> None:
        self._nc = nc = await connect_forever(
            self.nats_url,
            name="somtrack-relay",
            retry_wait=self.retry_wait,
            on_disconnect=self._on_disconnect,
            on_reconnect=self._on_reconnect,
        )
        self.nats_metrics.mark_connected()
        await nc.subscribe(frames_subject(self.prefix, ALL), cb=self._on_frame)
        await nc.subscribe(hello_subject(self.prefix), cb=self._on_hello)
        log_event(_log, "relay_subscribed", nats=self.nats_url, prefix=self.prefix)
        try:
            await self._on_hello(await nc.request(hello_subject(self.prefix), b"", timeout=1.0))
        except Exception as exc:  # no responder yet: keep ours until the service announces
            log_event(_log, "relay_hello_local", reason=type(exc).__name__)

    async def _on_hello(self, msg: Msg) -> None:
        try:
            hello = json.loads(msg.data)
        except ValueError:
            return  # another relay's request (empty payload)
        if isinstance(hello, dict) and hello.get("type") == "hello":
            self.publisher.hello_text = dumps(hello)

    async def _on_frame(self, msg: Msg) -> None:
        try:
            message = json.loads(msg.data)
            text = msg.data.decode()
        except ValueError:
            self.nats_metrics.dropped.labels("invalid").inc()
            return
        self.frames += 1
        self.last_frame = message.get("frame")
        self.nats_metrics.received.inc()
        self.publisher.publish(message, EncodedFrame(text, None, int(message.get("frame", -1))))

    async def _on_disconnect(self) -> None:
        self.nats_metrics.mark_disconnected()

    async def _on_reconnect(self) -> None:
        self.nats_metrics.mark_connected(again=True)


async def run_relay(relay: Relay, stop: asyncio.Event | None = None) -> None:
    """Run ``relay`` until ``stop`` is set (or SIGINT/SIGTERM)."""
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    async with relay:
        print(f"somtrack relay: {relay.url} (stream {relay.ws_url}) from {relay.nats_url}")
        await stop.wait()


def register_relay(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``somtrack relay`` to the CLI (``service.commands.register`` calls this)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "relay",
        help="serve the /ws stream of a service on another machine, fed from NATS",
        description=(
            "Subscribe to a service's frames on NATS (serve --nats URL) and serve the same "
            "/ws API, viewer, /healthz and /metrics. Any number of relays may run."
        ),
    )
    p.add_argument("--nats", required=True, metavar="URL", help="NATS server, nats://HOST:4222")
    p.add_argument("--http", default="127.0.0.1:8765", metavar="HOST:PORT", help="bind address")
    p.add_argument("--prefix", default=DEFAULT_PREFIX, help="NATS subject prefix (somtrack.v1)")
    p.add_argument(
        "--skeleton", default="paper-19", help="skeleton for hello until the service answers"
    )
    p.add_argument("--token", default=None, help="bearer token required on /ws and /metrics")
    p.add_argument(
        "--allowed-origins",
        default="",
        metavar="ORIGINS",
        help="comma-separated browser origins allowed on /ws (empty: own pages; '*': any)",
    )
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.set_defaults(func=_relay_command)
    return p


def _relay_command(args: argparse.Namespace) -> int:
    from service.cli import UsageError
    from service.config import parse_host_port
    from service.tracking.skeleton import SkeletonError

    try:
        host, port = parse_host_port(args.http)
        origins = tuple(o.strip() for o in args.allowed_origins.split(",") if o.strip())
        relay = Relay(
            args.nats,
            host=host,
            port=port,
            prefix=args.prefix,
            skeleton=args.skeleton,
            token=args.token,
            allowed_origins=origins,
        )
    except (ValueError, SkeletonError) as exc:
        raise UsageError(str(exc)) from None
    configure_logging(args.log_level)
    try:
        asyncio.run(run_relay(relay))
    except OSError as exc:  # the port is taken
        raise UsageError(f"--http {args.http}: {exc.strerror or exc}") from None
    return 0
