"""Receipt -> sent latency of ``somtrack serve`` against a bare relay, at 50/300 Hz, 1/50 clients.

    python -m bench latency            # ~2 minutes
    python -m bench.bench_latency --seconds 3

Each system under test runs in its own process (so its CPU is its own): the **bare relay**
(asyncio-dgram -> ``websockets.broadcast`` of the raw datagram text, no parsing, no tracking:
the floor), **somtrack / service layer** (the real service: receiver, parse, latest-wins,
message building, per-client publisher; a pass-through tracker that labels markers in order so
messages have the real size), and **somtrack / robust** (the same with the real default tracker).
The driver process replays ``synth:walk`` datagrams at the rate and runs the WebSocket clients.

Columns: ``service p50/p99`` is the service's own ``latency_ms`` (datagram receipt -> written
to that client's socket, measured inside the service; the relay measures the same with its own
clock and the same definition); ``client p50/p99`` is sender ``sendto`` -> client ``recv``
(both ``CLOCK_MONOTONIC`` on one machine, so it includes the kernel and the client process);
CPU is the system under test's process, % of one core. The first second of each run is
dropped (connection set-up, JIT).
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import re
import sys
import time
from typing import Any

import numpy as np

RATES = (50.0, 300.0)
CLIENTS = (1, 50)
SYSTEMS = ("relay", "service-auto", "service-thread", "robust")
WARMUP_S = 1.0
_FRAME = re.compile(rb'"frame":(\d+)')
_LAT = re.compile(rb'"latency_ms":([0-9.]+)')
_RELAY = re.compile(rb"^(\d+) ([0-9.]+) fr (\d+)")


# -- systems under test (each in a child process) ----------------------------------------------


class PassThroughTracker:
    """Labels markers in datagram order; one tracking subject per body (realistic messages)."""

    def __init__(self, skeleton: Any) -> None:
        self.skeleton = skeleton

    def update(self, frame: Any) -> Any:
        from service.tracking.types import SubjectResult, SubjectState, TrackResult

        n_j = self.skeleton.n_joints
        subjects = []
        n = len(frame.markers)
        used = min(n, n_j - 1)
        for k, body_id in enumerate(frame.body_ids):
            pos = np.full((n_j, 3), np.nan)
            pos[0] = frame.body_positions[k]
            idx = np.full(n_j, -1, np.int64)
            status = np.full(n_j, 2, np.int64)
            status[0] = 0
            idx[1 : used + 1] = np.arange(used)
            pos[1 : used + 1] = frame.markers[:used]
            status[1 : used + 1] = 0
            subjects.append(
                SubjectResult(
                    int(body_id), SubjectState.TRACKING, 1.0, pos, idx, status, np.ones(n_j)
                )
            )
        return TrackResult(frame.frame, subjects, np.arange(used, n, dtype=np.int64))

    def reset(self) -> None:
        pass


async def _run_service(kind: str, rate: float, conn: Any) -> None:
    from service.app import Service
    from service.config import load_settings
    from service.tracking.skeleton import load_skeleton

    settings = load_settings(
        None,
        {
            "udp": "127.0.0.1:0",
            "http": "127.0.0.1:0",
            "log_level": "error",
            "tracker_thread": "auto" if kind.endswith("-auto") else True,
            "rate_hz": rate,
        },
        environ={},
    )
    skeleton = load_skeleton(settings.skeleton)
    tracker: Any = PassThroughTracker(skeleton)
    if kind == "robust":
        tracker = _warm_tracker(skeleton, rate)
    async with Service(settings, tracker=tracker) as svc:
        conn.send((svc.udp_address[1], svc.web.port))
        await asyncio.to_thread(conn.recv)  # until the driver says stop


def _warm_tracker(skeleton: Any, rate: float) -> Any:
    """The default tracker, run over 2 s of frames first: its numba compilation (seconds on a
    busy machine) would otherwise fall into the measured window."""
    from replay.sources import open_source
    from service.messages import frame_to_input
    from service.tracking.factory import default_kind, make_tracker

    tracker = make_tracker(default_kind(), skeleton, rate_hz=rate)
    for i, item in enumerate(open_source("synth:walk", rate=rate)):
        if i >= 2 * rate:
            break
        tracker.update(frame_to_input(item.frame))
    tracker.reset()
    return tracker


async def _run_relay(conn: Any) -> None:
    """The floor: UDP in, the datagram text to every client, receipt -> sent latency prefixed."""
    import socket

    import asyncio_dgram
    from websockets.asyncio.server import ServerConnection, broadcast, serve

    clients: set[ServerConnection] = set()

    async def handler(ws: ServerConnection) -> None:
        clients.add(ws)
        try:
            await ws.wait_closed()
        finally:
            clients.discard(ws)

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    stream = await asyncio_dgram.from_socket(sock)

    async def pump() -> None:
        clock = time.perf_counter
        while True:
            data, _ = await stream.recv()
            t0 = clock()
            text = data.decode("ascii", "replace")
            for ws in clients:  # broadcast, stamping each client's latency as the service does
                broadcast((ws,), f"{len(clients)} {(clock() - t0) * 1000.0:.4f} {text}")

    async with serve(handler, "127.0.0.1", 0, compression=None) as server:
        port = next(iter(server.sockets)).getsockname()[1]
        task = asyncio.create_task(pump())
        conn.send((sock.getsockname()[1], port))
        await asyncio.to_thread(conn.recv)
        task.cancel()
    stream.close()


def _child(system: str, rate: float, conn: Any) -> None:
    asyncio.run(_run_relay(conn) if system == "relay" else _run_service(system, rate, conn))


# -- driver -------------------------------------------------------------------------------------


def _datagrams(n: int, rate: float) -> list[bytes]:
    from replay.sources import open_source

    out = []
    for i, item in enumerate(open_source("synth:walk", rate=rate, loop=True)):
        if i >= n:
            break
        rest = item.datagram.split(b"\n", 1)[1]
        out.append(b"fr %d\r\n" % (i + 1) + rest)  # unique frame numbers
    return out


def _handshake(port: int, path: str) -> Any:
    import socket

    sock = socket.create_connection(("127.0.0.1", port))
    sock.sendall(
        f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = b""
    while not head.endswith(b"\r\n\r\n"):
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    sock.setblocking(False)
    return sock


def _messages(chunks: list[tuple[float, bytes]]) -> list[tuple[float, bytes]]:
    """Split a server->client byte stream into text messages, each with the receive time of
    the chunk that completed it; returns (time, first 200 bytes of the payload)."""
    times, offsets, pos = [], [], 0
    for t, data in chunks:
        pos += len(data)
        times.append(t)
        offsets.append(pos)
    stream = b"".join(d for _, d in chunks)
    out, i, k = [], 0, 0
    while i + 2 <= len(stream):
        opcode, n = stream[i] & 0x0F, stream[i + 1] & 0x7F
        j = i + 2
        if n == 126:
            n, j = int.from_bytes(stream[j : j + 2], "big"), j + 2
        elif n == 127:
            n, j = int.from_bytes(stream[j : j + 8], "big"), j + 8
        end = j + n
        if end > len(stream):
            break
        while offsets[k] < end:
            k += 1
        if opcode == 1:
            out.append((times[k], stream[j : min(end, j + 200)]))
        i = end
    return out


def _client_process(port: int, path: str, n: int, conn: Any) -> None:
    """``n`` raw WebSocket clients on one epoll loop: read and timestamp only; parse at the end."""
    import selectors

    socks = [_handshake(port, path) for _ in range(n)]
    sel = selectors.DefaultSelector()
    chunks: list[list[tuple[float, bytes]]] = [[] for _ in socks]
    for i, sock in enumerate(socks):
        sel.register(sock, selectors.EVENT_READ, i)
    conn.send("ready")
    clock = time.monotonic
    while not conn.poll():
        for key, _ in sel.select(0.05):
            try:
                data = key.fileobj.recv(1 << 18)  # type: ignore[union-attr]
            except BlockingIOError:
                continue
            if data:
                chunks[key.data].append((clock(), data))
    conn.send([_messages(c) for c in chunks])
    for sock in socks:
        sock.close()


def _send(udp_port: int, rate: float, seconds: float) -> dict[int, float]:
    import socket

    datagrams = _datagrams(int(rate * (seconds + WARMUP_S)), rate)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent: dict[int, float] = {}
    period = 1.0 / rate
    start = time.monotonic() + 0.05
    for k, data in enumerate(datagrams):
        due = start + k * period
        delay = due - time.monotonic()
        if delay > 0:  # no spinning: the sender must not take a core from the others
            time.sleep(delay)
        sent[k + 1] = time.monotonic()
        sock.sendto(data, ("127.0.0.1", udp_port))
    sock.close()
    return sent


def _measure(system: str, rate: float, n_clients: int, seconds: float) -> dict[str, float]:
    import psutil  # type: ignore[import-untyped]

    ctx = mp.get_context("spawn")
    sut_conn, child = ctx.Pipe()
    sut = ctx.Process(target=_child, args=(system, rate, child), daemon=True)
    sut.start()
    udp_port, http_port = sut_conn.recv()
    cl_conn, cl_child = ctx.Pipe()
    path = "/" if system == "relay" else "/ws"
    clients = ctx.Process(
        target=_client_process, args=(http_port, path, n_clients, cl_child), daemon=True
    )
    clients.start()
    assert cl_conn.recv() == "ready"
    time.sleep(0.3)
    ps = psutil.Process(sut.pid)
    cpu0, wall0 = ps.cpu_times(), time.monotonic()
    send_times = _send(udp_port, rate, seconds)
    cpu1, wall1 = ps.cpu_times(), time.monotonic()
    time.sleep(0.3)
    cl_conn.send("stop")
    got = cl_conn.recv()
    sut_conn.send("stop")
    for proc in (clients, sut):
        proc.join(10)
        if proc.is_alive():
            proc.kill()
    first_kept = int(WARMUP_S * rate) + 1
    internal, client = [], []
    delivered = 0
    for msgs in got:
        for t, head in msgs:
            if system == "relay":
                m = _RELAY.match(head)
                if not m:
                    continue
                fr, lat = int(m[3]), float(m[2])
            else:
                mf, ml = _FRAME.search(head), _LAT.search(head)
                if not (mf and ml):
                    continue
                fr, lat = int(mf[1]), float(ml[1])
            if fr < first_kept or fr not in send_times:
                continue
            delivered += 1
            internal.append(lat)
            client.append((t - send_times[fr]) * 1000.0)
    expected = (len(send_times) - first_kept + 1) * n_clients
    cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / (wall1 - wall0) * 100
    return {
        "p50": _pct(internal, 50),
        "p99": _pct(internal, 99),
        "c50": _pct(client, 50),
        "c99": _pct(client, 99),
        "cpu": cpu,
        "delivered": delivered / expected * 100 if expected else 0.0,
    }


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="bench_latency")
    parser.add_argument("--seconds", type=float, default=3.0, help="measured seconds per run")
    args = parser.parse_args([] if argv is None else argv)
    import os

    print("## Latency: datagram receipt -> WebSocket send (somtrack serve vs a bare relay)\n")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"load average before the run: {load} (other work on the machine skews p99)\n")
    print(
        f"synth:walk (1 subject, 18 markers), {args.seconds:g} s per run after {WARMUP_S:g} s "
        "warm-up; service-* = pass-through tracker with tracker_thread auto (it ends up on the "
        "loop) or true (the default), robust = the default tracker (thread).\n"
    )
    print(
        "| rate | clients | system | service p50 ms | service p99 ms | client p50 ms "
        "| client p99 ms | delivered % | CPU % |"
    )
    print("|---:|---:|---|---:|---:|---:|---:|---:|---:|")
    for rate in RATES:
        for n in CLIENTS:
            rows = {s: _measure(s, rate, n, args.seconds) for s in SYSTEMS}
            for system, r in rows.items():
                print(
                    f"| {rate:g} | {n} | {system} | {r['p50']:.3f} | {r['p99']:.3f} | "
                    f"{r['c50']:.3f} | {r['c99']:.3f} | {r['delivered']:.1f} | {r['cpu']:.0f} |",
                    flush=True,
                )
            gap = rows["service-thread"]["p99"] - rows["relay"]["p99"]
            print(f"| | | *service-thread p99 - relay p99* | | {gap:+.3f} | | | | |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
