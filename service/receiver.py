"""The UDP receiver: one socket, one trivial receive loop (asyncio-dgram).

Theory of operation: the socket is built here (``SO_RCVBUF``, ``SO_REUSEADDR``, multicast
membership, bind) and wrapped with ``asyncio_dgram.from_socket``. asyncio-dgram's internal queue
is unbounded, so the loop does nothing but stamp the receipt time and call the handler, which
is cheap (allowlist check, parse, hand the newest frame to the tracker's latest-wins slot): the
queue cannot grow unless the event loop itself is starved. The kernel buffer (``rcvbuf``)
absorbs bursts; if it overflows, the kernel drops datagrams, the oldest-first semantics the
DTrack SDK has too.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
import struct
import time
from collections.abc import Callable, Iterable
from typing import Any

import asyncio_dgram

from service.config import is_multicast
from service.logs import get_logger, log_event

MAX_DATAGRAM = 65535
DatagramHandler = Callable[[bytes, tuple[str, int], float, float], None]
"""``handler(data, (host, port), received_unix_s, received_perf_counter_s)``"""

_log = get_logger("receiver")


def make_udp_socket(
    host: str,
    port: int,
    *,
    rcvbuf: int = 0,
    multicast: str | None = None,
    interface: str = "0.0.0.0",
) -> socket.socket:
    """A bound, non-blocking UDP socket; joins ``multicast`` (or ``host`` if it is a group).

    Raises OSError (address in use, bad interface) with the OS's message.
    """
    group = multicast or (host if is_multicast(host) else None)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        if group is not None:  # several receivers of one group may share the port
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if rcvbuf:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        # a multicast receiver binds the group (or any) address, never a unicast interface
        bind_host = host if group is None or is_multicast(host) else "0.0.0.0"
        sock.bind((bind_host, port))
        if group is not None:
            mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton(interface))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


class Allowlist:
    """Source addresses allowed to send data (empty: everyone)."""

    def __init__(self, entries: Iterable[str] = ()) -> None:
        self._nets = [ipaddress.ip_network(e, strict=False) for e in entries]
        self._cache: dict[str, bool] = {}

    def __bool__(self) -> bool:
        return bool(self._nets)

    def allows(self, host: str) -> bool:
        if not self._nets:
            return True
        ok = self._cache.get(host)
        if ok is None:
            try:
                addr = ipaddress.ip_address(host)
                ok = any(addr in net for net in self._nets)
            except ValueError:
                ok = False
            if len(self._cache) < 4096:
                self._cache[host] = ok
        return ok


class UdpReceiver:
    """Receives datagrams and calls ``handler`` for each (on the event loop).

    ``clock`` (perf-counter seconds) and ``wall_clock`` (Unix seconds) are injected for tests.
    """

    def __init__(
        self,
        sock: socket.socket,
        handler: DatagramHandler,
        *,
        clock: Callable[[], float] = time.perf_counter,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.sock = sock
        self.handler = handler
        self.clock = clock
        self.wall_clock = wall_clock
        self._stream: Any = None
        self._task: asyncio.Task[None] | None = None

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    async def start(self) -> None:
        self._stream = await asyncio_dgram.from_socket(self.sock)
        self._task = asyncio.create_task(self._run(), name="udp-receiver")
        log_event(_log, "udp_listening", address=f"{self.address[0]}:{self.address[1]}")

    async def _run(self) -> None:
        stream = self._stream
        handler, clock, wall = self.handler, self.clock, self.wall_clock
        while True:
            try:
                data, addr = await stream.recv()
            except asyncio_dgram.TransportClosed:
                return
            except OSError as exc:  # e.g. ICMP errors reported on the socket
                log_event(_log, "udp_error", error=str(exc))
                continue
            try:
                handler(data, addr, wall(), clock())
            except Exception:  # the service never dies on input
                _log.exception("datagram_handler_failed", extra={"fields": {"bytes": len(data)}})

    async def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self.sock.close()
