"""The real thing: ``somtrack demo`` with SOMTRACK_NATS -> nats-server -> ``somtrack relay``.

Frames reach a WebSocket client of the relay with the same content as a client of the service;
the service keeps running while NATS is down, reconnects when it is back, and counts both.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from test_nats import NatsServer, running_nats_server

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "browser"))
from harness import ROOT, collect_frames, live_demo, somtrack_executable

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


@pytest.fixture
def nats_server() -> Iterator[NatsServer]:
    yield from running_nats_server()


class RelayProcess:
    def __init__(self, nats_url: str) -> None:
        self.proc = subprocess.Popen(
            [*somtrack_executable(), "relay", "--nats", nats_url, "--http", "127.0.0.1:0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.ws_url = ""
        found = threading.Event()

        def read() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                m = re.search(r"\(stream (ws://\S+)\)", line)
                if m:
                    self.ws_url = m.group(1)
                    found.set()
            found.set()

        self.found = found
        self.reader = threading.Thread(target=read, daemon=True)
        self.reader.start()

    def wait_started(self) -> None:
        if not self.found.wait(20) or not self.ws_url:
            self.close()
            raise RuntimeError("somtrack relay did not start")

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)
        self.reader.join(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def metric(base_url: str, name: str, **labels: str) -> float:
    with urllib.request.urlopen(base_url + "metrics", timeout=5) as response:
        text = response.read().decode()
    want = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
    total = 0.0
    for line in text.splitlines():
        if line.startswith(name + " ") or line.startswith(name + "{" + want):
            total += float(line.rsplit(" ", 1)[1])
    return total


def fetch_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=5) as response:
        return json.loads(response.read())


def without_latency(msg: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in msg.items() if k != "latency_ms"}


def wait_metric(url: str, name: str, above: float, limit: float = 40.0, **labels: str) -> float:
    deadline = time.monotonic() + limit
    while (value := metric(url, name, **labels)) <= above:
        if time.monotonic() > deadline:
            raise AssertionError(f"{name}{labels} stayed at {value}")
        time.sleep(0.1)
    return value


async def test_frames_through_nats_and_a_relay_survive_a_nats_restart(
    nats_server: NatsServer,
) -> None:
    relay = RelayProcess(nats_server.url)  # starts while the demo does
    with live_demo(env={"SOMTRACK_NATS": nats_server.url}) as demo:
        try:
            relay.wait_started()
            await asyncio.to_thread(demo.wait_tracking)
            await asyncio.to_thread(
                wait_metric, demo.url, "somtrack_nats_messages_published_total", 0
            )
            direct, relayed = await asyncio.gather(
                collect_frames(demo.ws_url, 1.5), collect_frames(relay.ws_url, 1.5)
            )
            common = sorted(set(direct) & set(relayed))
            assert len(common) >= 10, (len(direct), len(relayed))
            for n in common:  # same frames; latency_ms is per client on the direct path
                assert without_latency(relayed[n]) == without_latency(direct[n])
            schema = json.loads((ROOT / "service/schema/v1.json").read_text())
            for msg in relayed.values():  # and valid schema-v1 frames for client authors
                jsonschema.validate(msg, schema)

            # NATS goes away: the service keeps serving its own clients and counts the loss
            nats_server.stop()
            await asyncio.to_thread(wait_metric, demo.url, "somtrack_nats_disconnects_total", 0)
            still = await collect_frames(demo.ws_url, 0.7)
            assert len(still) >= 5
            await asyncio.to_thread(
                wait_metric,
                demo.url,
                "somtrack_nats_frames_dropped_total",
                0,
                reason="disconnected",
            )
            health = await asyncio.to_thread(fetch_json, demo.url + "healthz")
            assert health["source"]["alive"]

            # NATS is back: both reconnect by themselves and frames flow to the relay again
            nats_server.start()
            await asyncio.to_thread(wait_metric, demo.url, "somtrack_nats_reconnects_total", 0)
            again: dict[int, dict[str, Any]] = {}
            for _ in range(40):
                again = await collect_frames(relay.ws_url, 0.5)
                if again:
                    break
            assert again, "no frames through the relay after NATS came back"
        finally:
            relay.close()
