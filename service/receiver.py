"""The UDP receiver: one socket, drained on every wake-up of the event loop.

Theory of operation: the socket is built here (``SO_RCVBUF``, ``SO_REUSEADDR``, multicast
membership, bind) and watched with ``loop.add_reader``. On each wake-up the receiver reads every
datagram the kernel holds (up to ``MAX_BATCH``, then it yields to the loop) and calls the handler
for each, in arrival order; the handler is cheap (allowlist check, parse, hand the newest frame
to the tracker's latest-wins slot).

Why not asyncio's datagram transport (and asyncio-dgram on it): it reads *one* datagram per
loop iteration. When the loop is busy (hundreds of WebSocket clients, 10x the frame rate) the
rest wait in the kernel buffer, and end-to-end latency reached seconds while ``latency_ms``,
stamped at the read, looked fine (README reliability, bug 4). Draining keeps the kernel queue
near empty; the receipt time comes from the kernel (``SO_TIMESTAMPNS``) where available, so
``latency_ms`` includes any wait in the kernel buffer. If the buffer still overflows, the kernel
drops the oldest-first semantics the DTrack SDK has too, and the gap is counted as ``missed``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import math
import platform
import socket
import struct
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from service.config import is_multicast
from service.logs import get_logger, log_event

MAX_DATAGRAM = 65535
MAX_BATCH = 256
"""Datagrams read per wake-up at most: then the loop serves its other work (clients) first."""
BACKLOG_SECONDS = 0.05
"""A wake-up whose oldest datagram waited longer than this in the kernel, with a backlog that
would take more than PARSE_SHARE of this to work off, is behind: every datagram of it but the
newest goes to the ``skim`` handler (counted, not parsed). Latest-wins would drop them anyway,
and parsing them would only make the service later (180 markers: 0.3 ms each)."""
PARSE_SHARE = 0.5
"""Also behind: handling one datagram in full takes more than this share of the source's frame
period. The rest of the loop's time is the clients' and the tracker's."""
ARRIVALS = 256
"""Arrivals over which the source's frame period is measured (a catch-up burst of a late
sender does not make it look fast)."""
COST_SMOOTHING = 0.05
"""Weight of the newest datagram in the handler's smoothed cost and size."""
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
    ``skim`` (optional) gets, instead of ``handler``, all datagrams of a wake-up but the newest
    when the service is behind (:meth:`_behind`). ``batches`` counts wake-ups that read
    something, ``largest_batch`` the most datagrams one wake-up found waiting, ``skimmed`` the
    datagrams given to ``skim``, ``errors`` socket errors (e.g. ICMP).
    """

    def __init__(
        self,
        sock: socket.socket,
        handler: DatagramHandler,
        *,
        skim: DatagramHandler | None = None,
        backlog: float = BACKLOG_SECONDS,
        clock: Callable[[], float] = time.perf_counter,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.sock = sock
        self.handler = handler
        self.skim = skim
        self.backlog = backlog
        self.clock = clock
        self.wall_clock = wall_clock
        self.batches = 0
        self.largest_batch = 0
        self.skimmed = 0
        self.errors = 0
        self._cost = 0.0  # smoothed CPU s per handled datagram
        self._bytes = 0.0  # smoothed bytes per handled datagram
        self._arrivals: deque[float] = deque(maxlen=ARRIVALS)
        self._last_kernel_perf = -math.inf  # the newest kernel stamp, on perf_counter
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stamped = _enable_kernel_timestamps(sock) and clock is time.perf_counter

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.sock.setblocking(False)
        self._loop.add_reader(self.sock.fileno(), self._drain)
        log_event(_log, "udp_listening", address=f"{self.address[0]}:{self.address[1]}")

    def _read(self) -> list[tuple[bytes, Any, float, float]]:
        """Up to MAX_BATCH waiting datagrams: (data, addr, received Unix s, received perf s)."""
        sock, clock, wall, stamped = self.sock, self.clock, self.wall_clock, self._stamped
        arrivals = self._arrivals
        batch: list[tuple[bytes, Any, float, float]] = []
        kernels: list[float | None] = []
        while len(batch) < MAX_BATCH:
            try:
                if stamped:
                    data, anc, _flags, addr = sock.recvmsg(MAX_DATAGRAM, _ANC_SPACE)
                else:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
                    anc = []
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP errors reported on the socket
                self.errors += 1
                log_event(_log, "udp_error", error=str(exc))
                break
            kernel = _kernel_time(anc)
            if kernel is None:
                batch.append((data, addr, wall(), clock()))
            else:
                batch.append((data, addr, kernel, 0.0))
            kernels.append(kernel)
        if stamped and batch:
            # one reading of both clocks maps the batch's kernel stamps onto perf_counter: a
            # reading per datagram jitters by microseconds, enough to reorder datagrams that
            # arrived microseconds apart; the kernel queue is FIFO, so stamps never go back
            now, now_wall = clock(), wall()
            last = self._last_kernel_perf
            for i, kernel in enumerate(kernels):
                data, addr, received_wall, received = batch[i]
                if kernel is not None:
                    if 0.0 <= now_wall - kernel < 60.0:
                        received = max(now - (now_wall - kernel), last)
                    else:  # a wall clock step: the read time is the best we have
                        received_wall, received = now_wall, now
                elif last > -math.inf:
                    # no stamp on this one: its read time is later than the arrival of the
                    # stamped ones queued behind it, so it takes the arrival of the one before
                    received_wall, received = now_wall - (now - last), last
                last = received
                batch[i] = (data, addr, received_wall, received)
            self._last_kernel_perf = last
        arrivals.extend(item[3] for item in batch)
        return batch

    def _drain(self) -> None:
        batch = self._read()
        if not batch:
            return
        n = len(batch)
        self.batches += 1
        self.largest_batch = max(self.largest_batch, n)
        handler = self.handler
        cpu = time.thread_time  # not the wall clock: waits for the GIL are not handling cost
        skim = self.skim if self.skim is not None and self._behind(batch) else None
        for i, (data, addr, wall, t0) in enumerate(batch):
            if skim is not None and i < n - 1:
                self.skimmed += 1
                call = skim
            else:
                call = handler
            start = cpu()
            try:
                call(data, addr, wall, t0)
            except Exception:  # the service never dies on input
                _log.exception("datagram_handler_failed", extra={"fields": {"bytes": len(data)}})
            if call is handler:
                self._cost += COST_SMOOTHING * (cpu() - start - self._cost)
                self._bytes += COST_SMOOTHING * (len(data) - self._bytes)

    @property
    def cost_per_byte(self) -> float:
        """CPU s per byte the handler takes on a full datagram: a ratio of smoothed sums, so
        that small datagrams' fixed costs do not inflate it (a mean of per-byte ratios would)."""
        return self._cost / self._bytes if self._bytes > 0 else 0.0

    def _behind(self, batch: list[tuple[bytes, Any, float, float]]) -> bool:
        """Whether to skim all of ``batch`` but its newest datagram.

        Behind means the service cannot catch up by handling every datagram in full:

        * handling one takes more than PARSE_SHARE of the source's frame period (the smoothed
          cost of the datagrams handled so far, the period over the last ARRIVALS arrivals):
          parsing them all would leave the clients and the tracker no time, at any backlog;
        * or the oldest waited longer than ``backlog`` and working off the older ones would
          take more than PARSE_SHARE of that again (a long stall with big frames). A stall with
          a backlog that is cheap to work off (GC, a slow tracker step, a loaded machine) is
          worked off in full, so the counters stay exact in normal operation;
        * where the kernel gives no arrival stamps (no ages), a full batch was waiting.
        """
        n = len(batch)
        if n < 2:
            return False
        if not self._stamped and n == MAX_BATCH:
            return True
        older = sum(len(item[0]) for item in batch[:-1]) * self.cost_per_byte
        if batch[0][3] < self.clock() - self.backlog and older > PARSE_SHARE * self.backlog:
            return True
        arrivals = self._arrivals
        if len(arrivals) < ARRIVALS:
            return False
        period = (arrivals[-1] - arrivals[0]) / (len(arrivals) - 1)
        return self._cost > PARSE_SHARE * period  # smoothed: one odd datagram does not decide

    async def close(self) -> None:
        if self._loop is not None:
            with contextlib.suppress(ValueError, OSError):  # socket already closed
                self._loop.remove_reader(self.sock.fileno())
            self._loop = None
        self.sock.close()


# Python does not name it; 35 is Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS, timespec payload) on
# every architecture but alpha, mips, parisc and sparc, which number socket options differently
_SO_TIMESTAMPNS: int | None = getattr(socket, "SO_TIMESTAMPNS", None) or (
    35
    if sys.platform.startswith("linux")
    and not platform.machine().startswith(("alpha", "mips", "parisc", "sparc"))
    else None
)
_TIMESPEC = struct.Struct("@qq")
_ANC_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)


def _enable_kernel_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram's arrival (Linux); False where it cannot."""
    if _SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def _kernel_time(anc: Any) -> float | None:
    """Unix seconds from an ``SCM_TIMESTAMPNS`` control message, else None."""
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return float(sec) + float(nsec) * 1e-9
    return None
