"""service.receiver.UdpReceiver on a real UDP socket: drains the kernel queue, keeps order,
stamps the kernel's arrival time."""

from __future__ import annotations

import asyncio
import socket
import time
from typing import Any

import pytest

from service.receiver import ARRIVALS, MAX_BATCH, UdpReceiver, make_udp_socket


async def kernel_stamps_live(
    receiver: UdpReceiver, tx: socket.socket, got: list[tuple[bytes, float]]
) -> bool:
    """Wait until the kernel stamps arrivals: Linux turns timestamping on a moment after the
    first socket asks (deferred work), and stamps at the read until then. Empties ``got``.
    False where the kernel never stamps (then receipt times are read times)."""
    deadline = time.perf_counter() + 5
    while receiver._stamped and time.perf_counter() < deadline:
        got.clear()
        tx.sendto(b"probe", receiver.address)
        time.sleep(0.01)  # noqa: ASYNC251 (the probe must wait in the kernel)
        resumed = time.perf_counter()
        await asyncio.sleep(0.02)
        if got and got[0][1] < resumed:
            got.clear()
            return True
    got.clear()
    return False


NO_STAMPS = "this kernel does not stamp datagram arrivals (SO_TIMESTAMPNS)"


async def test_a_busy_loop_finds_every_waiting_datagram_in_one_wake_up_in_order() -> None:
    got: list[tuple[bytes, float]] = []
    n = MAX_BATCH + 44
    done = asyncio.Event()

    def handler(data: bytes, addr: tuple[str, int], wall: float, t0: float) -> None:
        got.append((data, t0))
        if len(got) == n:
            done.set()

    receiver = UdpReceiver(make_udp_socket("127.0.0.1", 0, rcvbuf=1 << 20), handler)
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stamped = await kernel_stamps_live(receiver, tx, got)
        before = receiver.batches
        # the loop is blocked (as by a burst of client work) while all n datagrams arrive
        for k in range(n):
            tx.sendto(f"fr {k}\r\n".encode(), receiver.address)
        time.sleep(0.05)  # noqa: ASYNC251 (blocking the loop is the point)
        unblocked = time.perf_counter()
        await asyncio.wait_for(done.wait(), 5)
    finally:
        tx.close()
        await receiver.close()
    assert [d for d, _ in got] == [f"fr {k}\r\n".encode() for k in range(n)]
    # one wake-up read MAX_BATCH, then it yielded to the loop and came back for the rest
    assert receiver.largest_batch == MAX_BATCH
    assert receiver.batches - before == 2
    # the receipt time is the kernel's arrival time, not the (later) read: latency_ms then
    # includes the time a datagram waited in the kernel buffer
    if not stamped:
        pytest.skip(NO_STAMPS)
    late = [(k, t0 - unblocked) for k, (_, t0) in enumerate(got) if t0 >= unblocked]
    assert not late
    assert [t0 for _, t0 in got] == sorted(t0 for _, t0 in got)


async def _burst(
    sock: socket.socket, n: int, *, wall_clock: Any = time.time, before: Any = None
) -> tuple[list[tuple[bytes, float]], bool]:
    """``n`` datagrams sent in one burst to a receiver on ``sock``, all waiting in the kernel
    before it reads: (data, receipt time) in handling order, and whether the kernel stamped
    arrivals. ``before``: called once stamps are live, just before the burst."""
    got: list[tuple[bytes, float]] = []
    done = asyncio.Event()

    def handler(data: bytes, addr: tuple[str, int], wall: float, t0: float) -> None:
        got.append((data, t0))
        if len(got) == n:
            done.set()

    receiver = UdpReceiver(sock, handler, wall_clock=wall_clock)
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stamped = await kernel_stamps_live(receiver, tx, got)
        if before is not None:
            before()
        for k in range(n):
            tx.sendto(f"fr {k}\r\n".encode(), receiver.address)
        time.sleep(0.02)  # noqa: ASYNC251 (all wait in the kernel, read in one wake-up)
        await asyncio.wait_for(done.wait(), 5)
    finally:
        tx.close()
        await receiver.close()
    return got, stamped


async def test_a_jittering_wall_clock_does_not_reorder_arrival_times() -> None:
    # the kernel stamps on the wall clock; mapping each stamp with its own reading of both
    # clocks let their jitter reorder datagrams that arrived microseconds apart (a CI failure)
    n = 200
    jitter = iter([0.0, 3e-4] * (10 * n))
    sock = make_udp_socket("127.0.0.1", 0, rcvbuf=1 << 20)
    got, stamped = await _burst(sock, n, wall_clock=lambda: time.time() + next(jitter, 0.0))
    if not stamped:
        pytest.skip(NO_STAMPS)
    assert [d for d, _ in got] == [f"fr {k}\r\n".encode() for k in range(n)]
    assert [t0 for _, t0 in got] == sorted(t0 for _, t0 in got)


class _SometimesUnstamped(socket.socket):
    """A timestamping socket whose every third datagram comes without its stamp (its control
    message missing, a case the receiver handles)."""

    drop = False
    reads = 0
    dropped = 0

    def recvmsg(self, *args: Any) -> Any:
        data, anc, flags, addr = super().recvmsg(*args)
        if self.drop:
            self.reads += 1
            if self.reads % 3 == 0 and anc:
                anc = []
                self.dropped += 1
        return data, anc, flags, addr


async def test_a_datagram_without_a_stamp_does_not_reorder_arrival_times() -> None:
    # its read time is later than the arrival of the stamped datagrams queued behind it
    n = 200
    plain = make_udp_socket("127.0.0.1", 0, rcvbuf=1 << 20)
    sock = _SometimesUnstamped(plain.family, plain.type, plain.proto, plain.detach())
    got, stamped = await _burst(sock, n, before=lambda: setattr(sock, "drop", True))
    if not stamped:
        pytest.skip(NO_STAMPS)
    assert sock.dropped >= n // 4  # the kernel stamped the others
    assert [d for d, _ in got] == [f"fr {k}\r\n".encode() for k in range(n)]
    assert [t0 for _, t0 in got] == sorted(t0 for _, t0 in got)


async def test_handler_errors_are_logged_and_the_next_datagram_still_arrives() -> None:
    got: list[bytes] = []
    done = asyncio.Event()

    def handler(data: bytes, addr: tuple[str, int], wall: float, t0: float) -> None:
        if data == b"boom":
            raise RuntimeError("handler bug")
        got.append(data)
        if data == b"b":
            done.set()

    receiver = UdpReceiver(make_udp_socket("127.0.0.1", 0), handler)
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for data in (b"a", b"boom", b"b"):
            tx.sendto(data, receiver.address)
        await asyncio.wait_for(done.wait(), 5)
    finally:
        tx.close()
        await receiver.close()
    assert got == [b"a", b"b"]


async def test_a_full_batch_counts_as_behind_even_without_kernel_stamps() -> None:
    full: list[bytes] = []
    skimmed: list[bytes] = []
    receiver = UdpReceiver(
        make_udp_socket("127.0.0.1", 0, rcvbuf=1 << 20),
        lambda data, addr, wall, t0: full.append(data),
        skim=lambda data, addr, wall, t0: skimmed.append(data),
        backlog=3600.0,  # never by age
    )
    receiver._stamped = False  # as on a kernel without SO_TIMESTAMPNS
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(MAX_BATCH + 10):
            tx.sendto(b"fr %d\r\n" % k, receiver.address)
        deadline = time.perf_counter() + 5
        while len(full) + len(skimmed) < MAX_BATCH + 10 and time.perf_counter() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.01)
    finally:
        tx.close()
        await receiver.close()
    # the first wake-up found a full batch: all but its newest skimmed; the rest read in full
    assert skimmed == [b"fr %d\r\n" % k for k in range(MAX_BATCH - 1)]
    assert full == [b"fr %d\r\n" % k for k in range(MAX_BATCH - 1, MAX_BATCH + 10)]


async def test_close_stops_reading_and_releases_the_port() -> None:
    receiver = UdpReceiver(make_udp_socket("127.0.0.1", 0), lambda *a: None)
    await receiver.start()
    host, port = receiver.address
    await receiver.close()
    await receiver.close()  # twice is fine
    again = make_udp_socket(host, port)  # the port is free again
    again.close()


async def blocked_burst(
    backlog: float, cost_per_byte: float, n: int = 40
) -> tuple[list[bytes], list[bytes]]:
    """``n`` datagrams arrive while the loop is blocked for 0.1 s, the handler having been
    measured at ``cost_per_byte``; what went to the handler and what to ``skim``."""
    full: list[bytes] = []
    skimmed: list[bytes] = []
    done = asyncio.Event()

    def on(into: list[bytes]) -> Any:
        def handler(data: bytes, addr: tuple[str, int], wall: float, t0: float) -> None:
            into.append(data)
            if len(full) + len(skimmed) == n:
                done.set()

        return handler

    receiver = UdpReceiver(
        make_udp_socket("127.0.0.1", 0), on(full), skim=on(skimmed), backlog=backlog
    )
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        got: list[tuple[bytes, float]] = []
        receiver.handler = lambda data, addr, wall, t0: got.append((data, t0))
        if not await kernel_stamps_live(receiver, tx, got):
            pytest.skip(NO_STAMPS)
        receiver.handler = on(full)
        receiver._cost, receiver._bytes = cost_per_byte * 1000, 1000.0  # as measured on 1000 B
        for k in range(n):
            tx.sendto(b"fr %d\r\n" % k, receiver.address)
        time.sleep(0.1)  # noqa: ASYNC251 (the service is behind)
        await asyncio.wait_for(done.wait(), 5)
    finally:
        tx.close()
        await receiver.close()
    assert receiver.skimmed == len(skimmed)
    return full, skimmed


async def test_a_long_stall_with_a_costly_backlog_is_skimmed_to_the_newest() -> None:
    # 39 x 7 bytes at 0.1 ms/byte = 27 ms to work off, more than half the 20 ms limit
    full, skimmed = await blocked_burst(backlog=0.02, cost_per_byte=1e-4)
    assert full == [b"fr 39\r\n"]
    assert skimmed == [b"fr %d\r\n" % k for k in range(39)]


async def test_a_long_stall_with_a_cheap_backlog_is_worked_off_in_full() -> None:
    # the same 0.1 s stall, but 39 x 7 bytes at 1 us/byte is 0.3 ms of work: counts stay exact
    full, skimmed = await blocked_burst(backlog=0.02, cost_per_byte=1e-6)
    assert full == [b"fr %d\r\n" % k for k in range(40)]
    assert skimmed == []


async def test_a_stall_shorter_than_the_backlog_limit_is_worked_off_in_full() -> None:
    full, skimmed = await blocked_burst(backlog=10.0, cost_per_byte=1e-4)
    assert full == [b"fr %d\r\n" % k for k in range(40)]
    assert skimmed == []


async def burst_after(cost_per_byte: float, period: float) -> tuple[list[bytes], list[bytes]]:
    """Three datagrams in one wake-up, the receiver having measured ``cost_per_byte`` for its
    handler and a source ``period`` (s) over the last ARRIVALS arrivals."""
    full: list[bytes] = []
    skimmed: list[bytes] = []
    receiver = UdpReceiver(
        make_udp_socket("127.0.0.1", 0),
        lambda data, addr, wall, t0: full.append(data),
        skim=lambda data, addr, wall, t0: skimmed.append(data),
        backlog=3600.0,  # never by age
    )
    receiver._cost, receiver._bytes = cost_per_byte * 1000, 1000.0  # as if measured on 1000 B
    now = time.perf_counter()
    receiver._arrivals.extend(now - (ARRIVALS - k) * period for k in range(ARRIVALS))
    await receiver.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(3):
            tx.sendto(b"fr %d\r\n" % k + b"x" * 993, receiver.address)  # 1000 bytes
        deadline = time.perf_counter() + 5
        while len(full) + len(skimmed) < 3 and time.perf_counter() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.01)
    finally:
        tx.close()
        await receiver.close()
    return full, skimmed


async def test_frames_too_costly_for_the_source_rate_are_skimmed_to_the_newest() -> None:
    # 1000 bytes at 1 us/byte = 1 ms to handle one, the source sends one every 1 ms: parsing
    # all would take the whole loop (PARSE_SHARE of the period is the limit)
    full, skimmed = await burst_after(cost_per_byte=1e-6, period=1e-3)
    assert [d[:5] for d in skimmed] == [b"fr 0\r", b"fr 1\r"]
    assert [d[:5] for d in full] == [b"fr 2\r"]


async def test_frames_cheap_for_the_source_rate_are_all_handled() -> None:
    full, skimmed = await burst_after(cost_per_byte=1e-8, period=1e-3)  # 10 us of 1 ms
    assert skimmed == []
    assert [d[:5] for d in full] == [b"fr 0\r", b"fr 1\r", b"fr 2\r"]
