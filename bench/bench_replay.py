"""Replay server: pacing accuracy at 50/120/300 Hz and synthetic generation speed.

    python -m bench replay

Pacing is measured at the receiver, in a separate process (so it does not share the sender's
GIL): achieved rate (line fit), long-run drift (median arrival offset from the ideal timeline,
last tenth minus first tenth of the run) and inter-datagram
jitter |gap - period| as a fraction of the frame period. ``late p99`` is the sender's own
report (wake-up after deadline). ``--realtime`` rows run sender and receiver with SCHED_FIFO
(as ``somtrack replay --realtime``); they show what the pacer does when the OS lets it run.
"""

from __future__ import annotations

import asyncio
import itertools
import multiprocessing as mp
import socket
import time
from multiprocessing.connection import Connection

import numpy as np

from replay.commands import raise_priority
from replay.server import ReplayServer
from replay.sources import open_source
from replay.synth import generate

SECONDS = 4.0


def _receive(sock: socket.socket, conn: Connection, count: int, realtime: bool) -> None:
    if realtime:
        raise_priority()
    sock.settimeout(10)
    stamps = []
    try:
        while len(stamps) < count:
            sock.recv(65536)
            stamps.append(time.perf_counter())
    except TimeoutError:
        pass
    conn.send(stamps)


async def _pace(rate: float, port: int) -> dict[str, float]:
    source = open_source("synth:walk", rate=rate, duration=SECONDS)
    async with ReplayServer(source, ("127.0.0.1", port), command_port=None) as srv:
        await srv.finished()
    return srv.stats


def _sender(rate: float, port: int, conn: Connection, realtime: bool) -> None:
    if realtime:
        raise_priority()
    conn.send(asyncio.run(_pace(rate, port)))


def pacing(rate: float, realtime: bool) -> tuple[float, ...]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    count = round(SECONDS * rate)
    parent, child = mp.Pipe()
    ctx = mp.get_context("fork")
    proc = ctx.Process(target=_receive, args=(sock, child, count, realtime))
    proc.start()
    s_parent, s_child = mp.Pipe()
    sender = ctx.Process(target=_sender, args=(rate, sock.getsockname()[1], s_child, realtime))
    sender.start()
    stats = s_parent.recv()
    stamps = np.asarray(parent.recv())
    proc.join()
    sender.join()
    sock.close()
    period = 1.0 / rate
    gaps = np.diff(stamps)
    jitter = np.abs(gaps - period) / period
    # Long-run figures robust to one late datagram: the rate is the slope of a line fit, the
    # drift how far the arrival offsets (t_k - k / rate) of the last tenth moved from the first.
    k = np.arange(len(stamps))
    slope = np.polyfit(k, stamps, 1)[0]
    offsets = stamps - k * period
    tenth = max(1, len(stamps) // 10)
    drift = np.median(offsets[-tenth:]) - np.median(offsets[:tenth])
    return (
        rate,
        len(stamps),
        1.0 / slope,
        drift * 1000.0,
        *np.percentile(jitter, [50, 99]),
        jitter.max(),
        stats.get("late_ms_p99", float("nan")),
    )


def generation(name: str, rate: float, seconds: float) -> tuple[str, float, float]:
    t0 = time.perf_counter()
    take = generate(name, duration=seconds, rate=rate, seed=1)
    arrays = len(take) / (time.perf_counter() - t0)
    source = open_source(f"synth:{name}", rate=rate, seed=1)
    t0 = time.perf_counter()
    n = sum(1 for _ in itertools.islice(source, round(seconds * rate)))
    datagrams = n / (time.perf_counter() - t0)
    return name, arrays, datagrams


def main() -> None:
    print(
        f"## replay: pacing ({SECONDS:g} s of synth:walk per rate, receiver in another process)\n"
    )
    cols = ["rate Hz", "scheduling", "datagrams", "achieved Hz", "drift ms"]
    cols += ["jitter p50", "jitter p99", "jitter max", "sender late p99 ms"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for realtime in (False, True):
        for rate in (50.0, 120.0, 300.0):
            r = pacing(rate, realtime)
            mode = "--realtime" if realtime else "default"
            print(
                f"| {r[0]:g} | {mode} | {r[1]} | {r[2]:.3f} | {r[3]:+.2f} | {r[4]:.3f} | "
                f"{r[5]:.3f} | {r[6]:.3f} | {r[7]:.3f} |"
            )
    print("\njitter = |inter-datagram gap - period| / period.\n")
    print("## replay: synthetic generation (60 s at 300 Hz)\n")
    print("| scenario | arrays frames/s | datagrams frames/s |")
    print("|---|---|---|")
    for name in ("walk", "stress", "crowd"):
        n, a, d = generation(name, 300.0, 60.0 if name != "crowd" else 20.0)
        print(f"| {n} | {a:,.0f} | {d:,.0f} |")


if __name__ == "__main__":
    main()
