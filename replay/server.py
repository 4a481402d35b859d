"""The DTrack controller emulator: paced UDP output, TCP command channel, UDP sender port.

    async with ReplayServer(open_source("synth:walk"), ("127.0.0.1", 5000)) as srv:
        print(srv.command_port)
        await srv.finished()
    print(srv.stats)

Theory of operation: one sender task walks the source. Each item's deadline is
``anchor_clock + (item.timestamp - anchor_timestamp) / speed``; the anchor is set when tracking
starts (or restarts), so the stream never drifts and a stop/start resumes at the next frame.
For each item the :class:`~replay.faults.FaultInjector` decides what to send; the datagrams go
out of the *sender socket* (like the controller's UDP port 50107), which also receives the SDK's
firewall hello (it learns the client's address: data then goes there on ``ch01``) and DTrack1
commands. Junk faults come from a second, foreign socket. The TCP command channel is a thin
loop around :class:`replay.control.Controller`. Everything in here only moves bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
from collections import Counter, deque
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from protocol.commands import MessageDecoder, is_firewall_hello
from protocol.errors import CommandError
from protocol.recording import TruthWriter
from replay.control import Address, Controller
from replay.faults import FaultInjector, FaultSpec, Send, parse_faults
from replay.pacing import Clock, Pacer, Sleep
from replay.sources import Source

RESYNC_S = 0.5  # s late: re-anchor instead of bursting out the backlog (a stalled host)
LATENESS_WINDOW = 100_000  # frames kept for the timing percentiles (~5.5 min at 300 Hz)


class _SenderProtocol(asyncio.DatagramProtocol):
    """The UDP sender socket's inbound side: firewall hello and DTrack1 commands."""

    def __init__(self, server: ReplayServer) -> None:
        self._server = server

    def datagram_received(self, data: bytes, addr: tuple[str | Any, ...]) -> None:
        self._server._inbound(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when no one listens yet: like a controller, keep sending.
        self._server._counts["send_errors"] += 1


class ReplayServer:
    """Emulates a DTrack controller for ``source``.

    target : (host, port) of output channel ``ch01``; a multicast host works (``multicast_ttl``)
    speed : playback speed factor (2.0 = twice the source rate)
    faults : a FaultSpec or ``--faults`` text
    command_port : TCP port of the DTrack2 command channel; 0 = any free port, None = none
    autostart : tracking (and output) runs from the start; else wait for ``tracking start``
    truth_path : write the ground-truth sidecar of every frame offered
    sender_port : UDP port data is sent from (firewall hello, DTrack1 commands); 0 = any
    listen_host : interface for the command channel and the sender socket
    duration : s of source time to play, None = until the source ends
    seed : fault injection
    clock, sleep, spin : time injection for tests (see :class:`~replay.pacing.Pacer`)
    """

    def __init__(
        self,
        source: Source,
        target: Address = ("127.0.0.1", 5000),
        *,
        speed: float = 1.0,
        faults: FaultSpec | str | None = None,
        command_port: int | None = 50105,
        autostart: bool = True,
        truth_path: str | Path | None = None,
        sender_port: int = 0,
        listen_host: str = "127.0.0.1",
        multicast_ttl: int = 1,
        duration: float | None = None,
        seed: int = 0,
        clock: Clock | None = None,
        sleep: Sleep | None = None,
        spin: float | None = None,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.source = source
        self.speed = float(speed)
        spec = faults if isinstance(faults, FaultSpec) else parse_faults(faults)
        self.injector = FaultInjector(spec, seed)
        self.controller = Controller(tracking=autostart, channels={"ch01": target})
        self.controller.on_change = self._on_change
        self._command_port_wanted = command_port
        self._truth_path = truth_path
        self._sender_port_wanted = sender_port
        self._listen_host = listen_host
        self._ttl = multicast_ttl
        self._duration = duration
        self._pacer = Pacer(clock, sleep, spin)
        self._counts: Counter[str] = Counter()
        # Recent wake-up errors (s) for the percentiles; bounded, the stream may run for days.
        self._lateness: deque[float] = deque(maxlen=LATENESS_WINDOW)
        self._late_max = 0.0
        self._tracking_changed = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._tcp: asyncio.Server | None = None
        self._udp: asyncio.DatagramTransport | None = None
        self._foreign: asyncio.DatagramTransport | None = None
        self._truth: TruthWriter | None = None
        self._clients: set[asyncio.Task[None]] = set()
        self.command_port: int | None = None
        self.sender_port: int = 0

    # --- lifecycle ---------------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def start(self) -> None:
        """Bind the sockets and start sending (raises OSError if a port is taken)."""
        loop = asyncio.get_running_loop()
        family = socket.AF_INET6 if ":" in self._listen_host else socket.AF_INET
        udp, _ = await loop.create_datagram_endpoint(
            lambda: _SenderProtocol(self),
            local_addr=(self._listen_host, self._sender_port_wanted),
            family=family,
        )
        self._udp = udp
        # Resolve a host name once here: sendto() would look it up again for every datagram.
        for channel, dest in self.controller.channels.items():
            if dest is not None:
                infos = await loop.getaddrinfo(
                    dest[0], dest[1], family=family, type=socket.SOCK_DGRAM
                )
                self.controller.channels[channel] = (str(infos[0][4][0]), dest[1])
        sock = udp.get_extra_info("socket")
        self.sender_port = int(sock.getsockname()[1])
        if family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, self._ttl)
            if self._listen_host not in ("0.0.0.0", ""):
                # Multicast leaves through the interface we listen on (lo by default), not
                # through whatever the routing table picks.
                interface = socket.inet_aton(socket.gethostbyname(self._listen_host))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, interface)
        foreign, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, local_addr=(self._listen_host, 0), family=family
        )
        self._foreign = foreign
        if self._command_port_wanted is not None:
            self._tcp = await asyncio.start_server(
                self._serve_client, self._listen_host, self._command_port_wanted
            )
            self.command_port = int(self._tcp.sockets[0].getsockname()[1])
        if self._truth_path is not None:
            self._truth = TruthWriter(self._truth_path)
        self._task = asyncio.create_task(self._run(), name="replay-sender")

    async def finished(self) -> None:
        """Wait until the source (or ``duration``) is exhausted."""
        if self._task is not None:
            await asyncio.shield(self._task)

    async def close(self) -> None:
        """Stop sending, close every socket and the truth file."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for client in list(self._clients):
            client.cancel()
        if self._tcp is not None:
            self._tcp.close()
            await self._tcp.wait_closed()
        for transport in (self._udp, self._foreign):
            if transport is not None:
                transport.close()
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    # --- what happened -----------------------------------------------------------------------

    @property
    def stats(self) -> dict[str, float]:
        """Counts per kind (frames, sent, loss, dup, ..., junk, hello, commands, send_errors)
        plus the sender's own timing error, wake-up after deadline: ``late_ms_p50/p99`` over
        the last LATENESS_WINDOW frames, ``late_ms_max`` over the whole run."""
        out: dict[str, float] = dict(self.injector.stats + self._counts)
        if self._lateness:
            late = np.asarray(self._lateness) * 1000.0
            out["late_ms_p50"] = float(np.percentile(late, 50))
            out["late_ms_p99"] = float(np.percentile(late, 99))
            out["late_ms_max"] = self._late_max * 1000.0
        return out

    def summary(self) -> str:
        """One line: every non-zero count, then the timing error."""
        s = self.stats
        counts = ", ".join(
            f"{k} {int(v)}" for k, v in sorted(s.items()) if not k.startswith("late")
        )
        timing = ""
        if "late_ms_p99" in s:
            timing = (
                f"; sender late p50 {s['late_ms_p50']:.3f} ms, p99 {s['late_ms_p99']:.3f} ms,"
                f" max {s['late_ms_max']:.3f} ms"
            )
        return f"{counts or 'nothing sent'}{timing}"

    # --- sending -----------------------------------------------------------------------------

    def _on_change(self) -> None:
        self._tracking_changed.set()

    async def _run(self) -> None:
        anchor: tuple[float, float] | None = None
        first_t: float | None = None
        for item in self.source:
            first_t = item.timestamp if first_t is None else first_t
            if self._duration is not None and item.timestamp - first_t >= self._duration:
                break
            while not self.controller.tracking:
                self._tracking_changed.clear()
                await self._tracking_changed.wait()
                anchor = None  # resume at once, then keep the rate from there
            if anchor is None:
                anchor = (self._pacer.now(), item.timestamp)
            deadline = anchor[0] + (item.timestamp - anchor[1]) / self.speed
            woke = await self._pacer.wait_until(deadline)
            if woke - deadline > RESYNC_S:
                self._counts["resyncs"] += 1
                anchor, deadline = (woke, item.timestamp), woke
            else:
                self._lateness.append(woke - deadline)
                self._late_max = max(self._late_max, woke - deadline)
            for send in self.injector.plan(item.datagram, item.timestamp):
                if send.delay:
                    await self._pacer.wait_until(deadline + send.delay)
                self._send(send)
            self.controller.frame = item.frame.frame
            if self._truth is not None and item.truth is not None:
                self._truth.write(item.truth)
            if not self._pacer.yielded:
                # Behind schedule, the wait did not yield: let the loop serve commands and
                # receivers now, so a backlog never goes out as one long burst.
                await asyncio.sleep(0)
        for send in self.injector.flush():
            self._send(send)

    def _send(self, send: Send) -> None:
        transport = self._foreign if send.foreign else self._udp
        if transport is None:
            return
        for address in self.controller.destinations():
            try:
                transport.sendto(send.data, address)
            except OSError:
                self._counts["send_errors"] += 1

    # --- inbound -----------------------------------------------------------------------------

    def _inbound(self, data: bytes, addr: Address) -> None:
        """A datagram to the sender port: the firewall hello or a DTrack1 command."""
        if is_firewall_hello(data):
            self._counts["hello"] += 1
            self.controller.channels["ch01"] = addr  # data now goes to the client's data port
            return
        if self.controller.handle_dtrack1(data) is not None:
            self._counts["dtrack1_commands"] += 1
        else:
            self._counts["inbound_ignored"] += 1

    async def _serve_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._clients.add(task)
        peer = writer.get_extra_info("peername")
        peer_ip = str(peer[0]) if peer else "127.0.0.1"
        decoder = MessageDecoder()
        try:
            while data := await reader.read(4096):
                try:
                    texts = decoder.feed(data)
                except CommandError:
                    self._counts["commands_invalid"] += 1
                    continue
                for text in texts:
                    self._counts["commands"] += 1
                    reply = self.controller.handle(text, _plain_ip(peer_ip))
                    writer.write(reply.encode())  # text + NUL in one send, as the SDK needs
                    await writer.drain()
        except ConnectionError:
            pass
        finally:
            self._clients.discard(task)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()


def _plain_ip(ip: str) -> str:
    """``::ffff:127.0.0.1`` -> ``127.0.0.1``."""
    with contextlib.suppress(ValueError):
        addr = ipaddress.ip_address(ip)
        if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
            return str(addr.ipv4_mapped)
    return ip
