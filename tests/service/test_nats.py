"""NatsSink against a real nats-server (Debian package) on 127.0.0.1 with a free port."""

from __future__ import annotations

import asyncio
import json
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import nats
import pytest
from prometheus_client import CollectorRegistry

from service.messages import hello_message
from service.nats_bridge import NatsSink, frames_subject, hello_subject
from service.tracking.skeleton import load_skeleton

NATS_SERVER = shutil.which("nats-server") or "/usr/sbin/nats-server"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class NatsServer:
    """One ``nats-server`` process on 127.0.0.1; ``stop()``/``start()`` keep the port."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.url = f"nats://127.0.0.1:{port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [NATS_SERVER, "-a", "127.0.0.1", "-p", str(self.port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), 0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("nats-server did not start")

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait(10)
            self.proc = None


def running_nats_server() -> Iterator[NatsServer]:
    """A started server, stopped afterwards (the ``nats_server`` fixtures of several modules)."""
    if not shutil.which("nats-server") and not shutil.which(NATS_SERVER):
        pytest.skip("nats-server is not installed (Debian package nats-server; .ci/apt-packages)")
    server = NatsServer(free_port())
    server.start()
    yield server
    server.stop()


@pytest.fixture
def nats_server() -> Iterator[NatsServer]:
    yield from running_nats_server()


def frame(n: int, subjects: tuple[str, ...] = ("body-1", "body-2")) -> dict[str, Any]:
    joint = {"position": [1.0, 2.0, float(n)], "marker": 7, "body": None, "status": "measured"}
    return {
        "type": "frame",
        "schema": 1,
        "frame": n,
        "timestamp": 100.0 + n / 100,
        "received": 1.7e9,
        "latency_ms": 0.5,
        "subjects": [
            {"id": s, "state": "tracking", "confidence": 1.0, "joints": {"head": joint}}
            for s in subjects
        ],
        "unlabeled": [{"marker": 9, "position": [0.0, 0.0, 0.0]}],
    }


async def wait_for(predicate: Any, limit: float = 10.0) -> None:
    deadline = asyncio.get_running_loop().time() + limit
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.02)


PROBE = b"probe"


async def subscribe_confirmed(nc: Any, subject: str, probe: str, cb: Any) -> None:
    """Subscribe ``cb`` and return once the server routes ``subject`` to it.

    nats-py's ``flush()`` writes its PING ahead of a still-pending SUB, so a flush does not
    prove the subscription exists (CI lost a frame to this): a probe sent to ourselves does.
    """
    seen = asyncio.Event()

    async def wrapped(msg: Any) -> None:
        if msg.data == PROBE:
            seen.set()
        else:
            await cb(msg)

    await nc.subscribe(subject, cb=wrapped)
    await nc.publish(probe, PROBE)
    await asyncio.wait_for(seen.wait(), 10)


def sample(registry: CollectorRegistry, name: str, **labels: str) -> float:
    value = registry.get_sample_value(name, labels)
    return 0.0 if value is None else value


async def test_frames_go_to_per_subject_and_all_subjects(nats_server: NatsServer) -> None:
    registry = CollectorRegistry()
    skeleton = load_skeleton("paper-19")
    sink = NatsSink(nats_server.url, skeleton=skeleton, registry=registry)
    got: dict[str, list[dict[str, Any]]] = {}
    nc = await nats.connect(nats_server.url)

    async def collect(msg: Any) -> None:
        got.setdefault(msg.subject, []).append(json.loads(msg.data))

    await subscribe_confirmed(nc, "somtrack.v1.*.frames", "somtrack.v1.probe.frames", collect)
    await sink.start()
    try:
        await wait_for(lambda: sink.connected)
        hello = await nc.request(hello_subject("somtrack.v1"), b"", timeout=2)
        assert json.loads(hello.data) == hello_message(skeleton)
        for n in range(5):
            msg = frame(n)
            sink.publish(msg, json.dumps({**msg, "latency_ms": 0.25}).encode())
            await asyncio.sleep(0.01)
        await wait_for(lambda: len(got.get(frames_subject("somtrack.v1", "body-2"), [])) == 5)
        await wait_for(lambda: len(got.get("somtrack.v1.all.frames", [])) == 5)
    finally:
        await sink.close()
        await nc.close()
    assert [m["frame"] for m in got["somtrack.v1.all.frames"]] == list(range(5))
    assert got["somtrack.v1.all.frames"][3] == {**frame(3), "latency_ms": 0.25}  # the payload
    one = got["somtrack.v1.body-1.frames"][2]
    assert [s["id"] for s in one["subjects"]] == ["body-1"]
    assert one["unlabeled"] == []
    assert one["subjects"] == frame(2)["subjects"][:1]
    assert one["latency_ms"] == 0.25  # the rendered latency, not the dict's placeholder
    assert sample(registry, "somtrack_nats_messages_published_total") == 15


async def test_sink_survives_nats_down_and_reconnects(nats_server: NatsServer) -> None:
    registry = CollectorRegistry()
    sink = NatsSink(nats_server.url, registry=registry, retry_wait=0.2)
    await sink.start()
    try:
        await wait_for(lambda: sink.connected)
        nats_server.stop()
        await wait_for(lambda: not sink.connected)
        for n in range(3):  # the service keeps publishing while NATS is down: never raises
            sink.publish(frame(n), json.dumps(frame(n)).encode())
        assert sample(registry, "somtrack_nats_frames_dropped_total", reason="disconnected") == 3
        assert sample(registry, "somtrack_nats_disconnects_total") >= 1
        nats_server.start()
        await wait_for(lambda: sink.connected, limit=15)
        assert sample(registry, "somtrack_nats_reconnects_total") >= 1
        assert sample(registry, "somtrack_nats_connected") == 1

        got: list[int] = []

        async def collect(msg: Any) -> None:
            got.append(json.loads(msg.data)["frame"])

        nc = await nats.connect(nats_server.url)
        try:
            await subscribe_confirmed(
                nc, "somtrack.v1.all.frames", "somtrack.v1.all.frames", collect
            )
            sink.publish(frame(42), json.dumps(frame(42)).encode())
            await wait_for(lambda: got == [42])
        finally:
            await nc.close()
    finally:
        await sink.close()


async def test_service_starts_while_nats_is_down() -> None:
    registry = CollectorRegistry()
    sink = NatsSink(f"nats://127.0.0.1:{free_port()}", registry=registry, retry_wait=0.1)
    await asyncio.wait_for(sink.start(), 1)  # start() returns at once, connecting in background
    sink.publish(frame(1), b"{}")
    await asyncio.sleep(0.3)
    assert not sink.connected
    assert sample(registry, "somtrack_nats_frames_dropped_total", reason="disconnected") == 1
    await asyncio.wait_for(sink.close(), 3)
