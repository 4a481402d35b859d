"""NatsSink -> real nats-server -> Relay -> WebSocket client: the same hello and frames."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator

import pytest
from test_nats import NatsServer, frame, running_nats_server, wait_for
from websockets.asyncio.client import connect

from service.messages import hello_message
from service.nats_bridge import NatsSink
from service.relay import Relay
from service.tracking.skeleton import load_skeleton


@pytest.fixture
def nats_server() -> Iterator[NatsServer]:
    yield from running_nats_server()


async def test_relay_serves_the_services_hello_and_frames(nats_server: NatsServer) -> None:
    skeleton = load_skeleton("paper-17")  # not the relay's default: the hello must come via NATS
    sink = NatsSink(nats_server.url, skeleton=skeleton)
    relay = Relay(nats_server.url, port=0, retry_wait=0.2)
    await sink.start()
    async with relay:
        await wait_for(lambda: sink.connected and relay.health()["nats_connected"])
        want_hello = json.dumps(hello_message(skeleton), separators=(",", ":"))
        await wait_for(lambda: relay.publisher.hello_text == want_hello)
        async with connect(relay.ws_url) as ws, connect(relay.ws_url) as narrow:
            assert json.loads(await ws.recv()) == hello_message(skeleton)
            assert json.loads(await narrow.recv())["type"] == "hello"
            await narrow.send(json.dumps({"type": "subscribe", "joints": ["head"]}))
            await asyncio.sleep(0.2)
            await wait_for(lambda: len(relay.publisher.clients) == 2)
            sent = [frame(n) for n in range(10)]
            got: list[dict[str, object]] = []
            for msg in sent:
                sink.publish(msg, json.dumps(msg).encode())
                got.append(json.loads(await asyncio.wait_for(ws.recv(), 5)))
            assert got == sent  # content unchanged, latency_ms is the service's
            last = json.loads(await asyncio.wait_for(narrow.recv(), 5))
            assert last["type"] == "frame"
            assert all(set(s["joints"]) == {"head"} for s in last["subjects"])
        health = relay.health()
        assert health["role"] == "relay"
        assert health["frames"] == 10
        metrics = relay.metrics.render().decode()
        assert "somtrack_nats_messages_received_total 10.0" in metrics
        assert "somtrack_frames_published_total 10.0" in metrics
    await sink.close()


async def test_relay_starts_before_nats_and_connects_when_it_comes(nats_server: NatsServer) -> None:
    nats_server.stop()
    relay = Relay(nats_server.url, port=0, retry_wait=0.1)
    async with relay:
        async with connect(relay.ws_url) as ws:  # serving at once, with the local hello
            assert json.loads(await ws.recv())["skeleton"]["name"] == "paper-19"
        assert relay.health()["status"] == "degraded"
        nats_server.start()
        await wait_for(lambda: relay.health()["nats_connected"], limit=10)
        assert relay.health()["status"] == "ok"


def test_relay_command_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli import main

    assert main(["relay", "--nats", "nats://127.0.0.1:4222", "--http", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("somtrack relay: error: ")
    assert "HOST:PORT" in err
    assert main(["relay", "--nats", "nats://127.0.0.1:4222", "--skeleton", "no-such"]) == 2
    assert "no-such" in capsys.readouterr().err
