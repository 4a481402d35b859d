"""ReplayServer on real sockets (127.0.0.1): stream, pacing, commands, hello, DTrack1, faults."""

from __future__ import annotations

import asyncio
import itertools
import time
from pathlib import Path

import pytest

from protocol import ProtocolError, parse_datagram
from protocol.commands import (
    FIREWALL_HELLO,
    ErrorReply,
    GetCommand,
    MessageDecoder,
    MessageReply,
    OkReply,
    ParameterReply,
    SetCommand,
    TrackingCommand,
    parse_reply,
)
from protocol.recording import iter_truth
from replay.server import ReplayServer
from replay.sources import open_source


class Collector(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.items: list[tuple[float, bytes, tuple[str, int]]] = []
        self.arrived = asyncio.Event()

    def datagram_received(self, data: bytes, addr) -> None:  # type: ignore[override]
        self.items.append((time.perf_counter(), data, addr))
        self.arrived.set()

    @property
    def data(self) -> list[bytes]:
        return [d for _, d, _ in self.items]


async def receiver() -> tuple[asyncio.DatagramTransport, Collector, int]:
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(Collector, local_addr=("127.0.0.1", 0))
    return transport, proto, transport.get_extra_info("sockname")[1]


async def wait_for(cond, seconds: float = 5.0) -> None:
    end = time.monotonic() + seconds
    while not cond():
        if time.monotonic() > end:
            raise AssertionError("timed out")
        await asyncio.sleep(0.01)


class Client:
    """A DTrack2 command client speaking protocol.commands over a real TCP connection."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.decoder = MessageDecoder()
        self.raw: list[bytes] = []

    @classmethod
    async def connect(cls, port: int) -> Client:
        return cls(*await asyncio.open_connection("127.0.0.1", port))

    async def ask(self, data: bytes):
        self.writer.write(data)
        await self.writer.drain()
        chunk = await asyncio.wait_for(self.reader.read(200), 5)
        self.raw.append(chunk)
        (text,) = self.decoder.feed(chunk)  # one reply, whole, in one segment
        return parse_reply(text)

    async def close(self) -> None:
        self.writer.close()
        await self.writer.wait_closed()


async def test_stream_rate_counters_parse_and_truth(tmp_path: Path) -> None:
    transport, rx, port = await receiver()
    truth_path = tmp_path / "walk.truth.jsonl"
    source = open_source("synth:walk", rate=100, duration=1.0)
    t0 = time.perf_counter()
    async with ReplayServer(
        source, ("127.0.0.1", port), command_port=0, truth_path=truth_path
    ) as srv:
        await srv.finished()
        await wait_for(lambda: len(rx.items) >= 100)
    elapsed = time.perf_counter() - t0
    transport.close()
    frames = [parse_datagram(d) for d in rx.data]
    assert [f.frame for f in frames] == list(range(1, 101))
    assert elapsed >= 0.98  # paced, never early: 100 frames at 100 Hz span 0.99 s
    assert elapsed < 5.0
    gaps = [b[0] - a[0] for a, b in zip(rx.items, rx.items[1:], strict=False)]
    assert sum(gaps) == pytest.approx(0.99, abs=0.1)
    truths = list(iter_truth(truth_path))
    assert [t.frame for t in truths] == [f.frame for f in frames]
    for f, t in zip(frames, truths, strict=True):
        assert set(t.labels) == {m.id for m in f.markers}
        assert len(t.labels) == 18
        assert [b.id for b in f.bodies] == [0]
    assert srv.stats["frames"] == srv.stats["sent"] == 100
    assert srv.stats["late_ms_p99"] >= 0


async def test_virtual_clock_gives_exact_deadlines() -> None:
    now = [1000.0]
    sent_at: list[float] = []

    async def sleep(dt: float) -> None:
        now[0] += dt
        await asyncio.sleep(0)

    transport, _rx, port = await receiver()
    source = open_source("synth:tpose", rate=300, duration=2.0)
    srv = ReplayServer(
        source, ("127.0.0.1", port), command_port=None, speed=2.0, clock=lambda: now[0], sleep=sleep
    )
    original = srv._send

    def spy(send) -> None:  # type: ignore[no-untyped-def]
        sent_at.append(now[0])
        original(send)

    srv._send = spy  # type: ignore[method-assign]
    async with srv:
        await srv.finished()
    transport.close()
    assert len(sent_at) == 600
    # speed 2: 600 frames of 1/300 s in 599 / 600 s of (virtual) time, on the exact grid
    for k, t in enumerate(sent_at):
        assert t - 1000.0 == pytest.approx(k / 600.0, abs=1e-9)
    assert srv.stats["late_ms_max"] == pytest.approx(0.0, abs=1e-6)


async def test_command_channel_start_stop_get_set_getmsg() -> None:
    transport, rx, port = await receiver()
    transport2, rx2, port2 = await receiver()
    source = open_source("synth:walk", rate=200)
    async with ReplayServer(source, ("127.0.0.1", port), command_port=0, autostart=False) as srv:
        assert srv.command_port
        client = await Client.connect(srv.command_port)
        assert await client.ask(GetCommand("system access").encode()) == ParameterReply(
            "system access full"
        )
        reply = await client.ask(GetCommand("status active").encode())
        assert reply.value_for("status active") == "none"
        await asyncio.sleep(0.2)
        assert rx.items == []  # no output before tracking starts
        assert isinstance(await client.ask(TrackingCommand(True).encode()), OkReply)
        await wait_for(lambda: len(rx.items) >= 20)
        reply = await client.ask(GetCommand("status active").encode())
        assert reply.value_for("status active") == "mea"
        reply = await client.ask(GetCommand("config active_config").encode())
        assert reply.value_for("config active_config").startswith('"')
        msg = await client.ask(b"dtrack2 getmsg\0")
        assert isinstance(msg, MessageReply)
        assert "started" in msg.message
        assert isinstance(await client.ask(b"dtrack2 getmsg\0"), OkReply)  # no more messages
        # Redirect ch01, as the service's controller client does.
        cmd = SetCommand("output", "net ch01", f"udp 127.0.0.1 {port2}")
        assert isinstance(await client.ask(cmd.encode()), OkReply)
        await wait_for(lambda: len(rx2.items) >= 10)
        reply = await client.ask(GetCommand("output net ch1").encode())
        assert reply.value_for("output net ch01") == f"udp 127.0.0.1 {port2}"
        assert isinstance(await client.ask(TrackingCommand(False).encode()), OkReply)
        await asyncio.sleep(0.05)
        count = len(rx2.items)
        await asyncio.sleep(0.2)
        assert len(rx2.items) == count  # stopped
        err = await client.ask(b"dtrack2 frobnicate now\0")
        assert isinstance(err, ErrorReply)
        assert err.code > 0
        err = await client.ask(b"dtrack2 get no such thing\0")
        assert isinstance(err, ErrorReply)
        assert all(r.endswith(b"\0") and r.count(b"\0") == 1 and len(r) < 200 for r in client.raw)
        # A restart continues the frame counter where it stopped (the source resumes).
        last = parse_datagram(rx2.data[-1]).frame
        assert isinstance(await client.ask(TrackingCommand(True).encode()), OkReply)
        await wait_for(lambda: len(rx2.items) > count)
        assert parse_datagram(rx2.data[count]).frame == last + 1
        await client.close()
        assert srv.stats["commands"] >= 12
    transport.close()
    transport2.close()


async def test_firewall_hello_and_dtrack1_commands_on_the_sender_port() -> None:
    transport, rx, port = await receiver()
    client_t, client_rx, _client_port = await receiver()
    source = open_source("synth:walk", rate=200)
    async with ReplayServer(source, ("127.0.0.1", port), command_port=None) as srv:
        await wait_for(lambda: len(rx.items) >= 5)
        # The SDK's hello from its data port: data now goes there, from the sender port.
        client_t.sendto(FIREWALL_HELLO, ("127.0.0.1", srv.sender_port))
        await wait_for(lambda: len(client_rx.items) >= 10)
        assert {addr[1] for _, _, addr in client_rx.items} == {srv.sender_port}
        client_t.sendto(b"dtrack 32\0", ("127.0.0.1", srv.sender_port))
        await wait_for(lambda: not srv.controller.tracking)
        await asyncio.sleep(0.05)
        n = len(client_rx.items)
        await asyncio.sleep(0.15)
        assert len(client_rx.items) == n
        for cmd in (b"dtrack 10 3\0", b"dtrack 31\0"):
            client_t.sendto(cmd, ("127.0.0.1", srv.sender_port))
        await wait_for(lambda: len(client_rx.items) > n + 5)
        client_t.sendto(b"hello?", ("127.0.0.1", srv.sender_port))
        await wait_for(lambda: srv.stats.get("inbound_ignored", 0) == 1)
        assert srv.stats["hello"] == 1
        assert srv.stats["dtrack1_commands"] == 3
    transport.close()
    client_t.close()


async def test_faults_on_the_wire_match_the_reported_counts() -> None:
    transport, rx, port = await receiver()
    source = open_source("synth:walk", rate=300, duration=4.0)
    faults = "loss=0.1,dup=0.05,reorder=0.05,truncate=0.05,corrupt=0.02,junk=0.05"
    async with ReplayServer(
        source, ("127.0.0.1", port), command_port=None, speed=4.0, faults=faults, seed=3
    ) as srv:
        await srv.finished()
        expected = srv.stats["sent"] + srv.stats["junk"]
        await wait_for(lambda: len(rx.items) >= expected)
    transport.close()
    stats = srv.stats
    assert stats["frames"] == 1200
    assert len(rx.items) == expected
    senders = {addr for _, _, addr in rx.items}
    assert len(senders) == 2  # junk arrives from a second, foreign socket
    bad = 0
    frames = []
    for data in rx.data:
        try:
            frames.append(parse_datagram(data).frame)
        except ProtocolError:
            bad += 1
    # Every truncated or corrupted datagram may still parse (a cut at a line end, a changed
    # digit); junk practically never does.
    assert stats["junk"] <= bad <= stats["junk"] + stats["truncate"] + stats["corrupt"]
    repeated = len(frames) - len(set(frames))
    broken = stats["truncate"] + stats["corrupt"]
    assert stats["dup"] - broken <= repeated <= stats["dup"]
    assert any(b < a for a, b in itertools.pairwise(frames))  # reordered
    assert len(set(frames)) <= 1200 - stats["loss"]


async def test_loop_recording_keeps_counters_and_time_increasing(tmp_path: Path) -> None:
    from protocol.recording import RecordingWriter

    rec = tmp_path / "short.dtrack"
    with RecordingWriter(rec) as w:
        for item in open_source("synth:wave", rate=50, duration=0.5):
            w.write(item.datagram)
    src = open_source(str(rec), loop=True)
    assert src.rate == pytest.approx(50.0, rel=1e-3)
    items = [i for _, i in zip(range(80), src, strict=False)]
    frames = [i.frame.frame for i in items]
    stamps = [i.timestamp for i in items]
    assert frames == list(range(1, 81))
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert stamps[25] - stamps[24] == pytest.approx(0.02, abs=1e-5)  # across the loop seam
    assert [parse_datagram(i.datagram).frame for i in items] == frames
    assert items[30].frame.timestamp == pytest.approx(items[5].frame.timestamp + 0.5, abs=1e-5)


async def test_multicast_destination_on_loopback() -> None:
    import socket
    import struct

    group, sock = "239.255.42.99", socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("", 0))
    try:
        mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("127.0.0.1"))
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    except OSError as exc:
        sock.close()
        pytest.skip(f"cannot join a multicast group on loopback here: {exc}")
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    port = sock.getsockname()[1]
    source = open_source("synth:walk", rate=100, duration=0.2)
    async with ReplayServer(source, (group, port), command_port=None, multicast_ttl=2) as srv:
        got = [await asyncio.wait_for(loop.sock_recv(sock, 65536), 5) for _ in range(20)]
        await srv.finished()
    sock.close()
    assert [parse_datagram(d).frame for d in got] == list(range(1, 21))
