"""Relay-added latency: service -> NATS -> ``somtrack relay`` -> client, against service -> client.

One run, one clock: this process plays the service (the real ``Publisher`` + ``WebServer`` with
the real ``NatsSink``) and both clients; ``nats-server`` and ``somtrack relay`` are separate
processes on 127.0.0.1, as they would be on separate machines (minus the wire). Each frame's
publish time is kept by frame number; each client's receipt time minus it is that path's
latency. The relay-added latency is, per frame, relayed minus direct.

    python -m bench relay        # needs Debian's nats-server
"""

from __future__ import annotations

import asyncio
import json
import re
import shutil
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from websockets.asyncio.client import connect

from service.http import WebServer
from service.messages import hello_message
from service.metrics import Metrics
from service.nats_bridge import NatsSink
from service.publisher import Publisher
from service.tracking.skeleton import load_skeleton

RATE_HZ = 100.0
FRAMES = 1500
WARMUP = 100


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def frame_message(n: int, joints: tuple[str, ...]) -> dict[str, Any]:
    """A full paper-19 frame (one subject, every joint measured, two ghosts): real size."""
    return {
        "type": "frame",
        "schema": 1,
        "frame": n,
        "timestamp": 36000.0 + n / RATE_HZ,
        "received": time.time(),
        "latency_ms": 0.0,
        "subjects": [
            {
                "id": "body-1",
                "state": "tracking",
                "confidence": 0.97,
                "joints": {
                    name: {
                        "position": [100.0 + i, 2000.0 - i, 900.0 + n % 100],
                        "marker": i + 10,
                        "body": None,
                        "status": "measured",
                        "confidence": 0.99,
                    }
                    for i, name in enumerate(joints)
                },
            }
        ],
        "unlabeled": [{"marker": 90, "position": [1.0, 2.0, 3.0]}],
    }


async def receive(
    url: str, sent: dict[int, float], out: dict[int, float], ready: asyncio.Event
) -> None:
    async with connect(url) as ws:
        await ws.recv()  # hello
        ready.set()
        async for text in ws:
            now = time.perf_counter()
            n = json.loads(text)["frame"]
            if n in sent:
                out[n] = now - sent[n]
            if n >= FRAMES - 1:
                return


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


async def run(nats_url: str) -> list[tuple[str, list[float]]]:
    skeleton = load_skeleton("paper-19")
    metrics = Metrics()
    sink = NatsSink(nats_url, skeleton=skeleton, registry=metrics.registry)
    publisher = Publisher(hello_message(skeleton), metrics, sinks=[sink])
    web = WebServer(publisher, metrics, lambda: {"status": "ok"}, port=0)
    await web.start()
    await sink.start()
    relay = await asyncio.create_subprocess_exec(
        *(
            sys.executable,
            "-m",
            "service.cli",
            "relay",
            "--nats",
            nats_url,
            "--http",
            "127.0.0.1:0",
        ),
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.DEVNULL,
    )
    try:
        assert relay.stdout is not None
        line = (await asyncio.wait_for(relay.stdout.readline(), 30)).decode()
        m = re.search(r"\(stream (ws://\S+)\)", line)
        if m is None:
            raise RuntimeError(f"relay did not start: {line!r}")
        await asyncio.wait_for(sink.wait_connected(), 10)
        sent: dict[int, float] = {}
        direct: dict[int, float] = {}
        relayed: dict[int, float] = {}
        ready = [asyncio.Event(), asyncio.Event()]
        tasks = [
            asyncio.create_task(receive(web.ws_url, sent, direct, ready[0])),
            asyncio.create_task(receive(m.group(1), sent, relayed, ready[1])),
        ]
        await asyncio.gather(*(e.wait() for e in ready))
        await asyncio.sleep(1.0)  # the relay subscribed to NATS
        t0 = time.perf_counter()
        for n in range(FRAMES):
            message = frame_message(n, skeleton.joints)
            now = time.perf_counter()
            sent[n] = now
            publisher.publish(message, t0=now)
            await asyncio.sleep(max(0.0, t0 + (n + 1) / RATE_HZ - time.perf_counter()))
        await asyncio.wait(tasks, timeout=5)
        for t in tasks:
            t.cancel()
    finally:
        relay.terminate()
        await relay.wait()
        await sink.close()
        await web.close()
    both = [n for n in direct if n in relayed and n >= WARMUP]
    return [
        ("service -> client", [direct[n] for n in both]),
        ("service -> NATS -> relay -> client", [relayed[n] for n in both]),
        ("relay-added (per frame)", [relayed[n] - direct[n] for n in both]),
    ]


def main() -> None:
    server = shutil.which("nats-server") or "/usr/sbin/nats-server"
    print("## Relay latency (service -> NATS -> relay -> client vs direct)\n")
    if not Path(server).exists():
        print("nats-server is not installed (Debian package nats-server): skipped.")
        return
    port = free_port()
    nats = subprocess.Popen(
        [server, "-a", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 10
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        rows = asyncio.run(run(f"nats://127.0.0.1:{port}"))
    finally:
        nats.terminate()
        nats.wait(10)
    print(
        f"{FRAMES - WARMUP} frames of paper-19 at {RATE_HZ:g} Hz (first {WARMUP} skipped), "
        "one direct and one relayed client, all on 127.0.0.1.\n"
    )
    print("| path | frames | p50 ms | p99 ms | max ms |")
    print("|---|---:|---:|---:|---:|")
    for name, values in rows:
        ms = [v * 1000 for v in values]
        if not ms:
            print(f"| {name} | 0 | - | - | - |")
            continue
        print(
            f"| {name} | {len(ms)} | {statistics.median(ms):.3f} | "
            f"{percentile(ms, 0.99):.3f} | {max(ms):.3f} |"
        )


if __name__ == "__main__":
    main()
