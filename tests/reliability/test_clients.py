"""Misbehaving WebSocket clients must not hurt the others.

One run, one service: two good clients (everything; and 30 Hz) next to clients that never read,
read slowly, vanish with a TCP reset, send malformed or oversized messages, and a crowd that
exceeds ``max_clients``. The good clients still get (almost) every frame / their rate, bad
messages get an ``error`` reply on a connection that stays open, the size and client limits are
enforced, per-client buffers stay bounded and nothing is left behind when they go. (Latency
with and without bad clients is compared in ``bench/bench_reliability.py``, not here.)
"""

from __future__ import annotations

import asyncio
import contextlib
import json

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from bench.reliability_kit import (
    Collector,
    abort,
    raw_ws_handshake,
    send_with_faults,
    settle,
    synth_items,
)

pytestmark = pytest.mark.e2e
RATE = 120.0
MAX_CLIENTS = 48


async def slow_reader(url: str, stop: asyncio.Event, got: list[int]) -> None:
    async with connect(url, max_queue=4, close_timeout=1) as ws:
        await ws.recv()
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                msg = json.loads(await asyncio.wait_for(ws.recv(), 1))
                got.append(msg.get("frame", -1))
            await asyncio.sleep(0.1)


def close_code(sock) -> int | None:
    """The status code of the close frame the server sent on a raw socket (None: none yet)."""
    sock.settimeout(3)
    try:
        data = sock.recv(64)
    except OSError:
        return None
    if len(data) >= 4 and data[0] == 0x88:  # FIN + close opcode, unmasked, code first
        return int.from_bytes(data[2:4], "big")
    return None


async def drain(ws) -> None:
    for _ in range(100_000):
        await ws.recv()


async def churn(port: int, stop: asyncio.Event, counter: list[int]) -> None:
    """Connect, take the upgrade, reset the connection; again and again."""
    while not stop.is_set():
        try:
            sock = await asyncio.to_thread(raw_ws_handshake, port)
        except ConnectionError:  # refused while the crowd fills max_clients
            await asyncio.sleep(0.02)
            continue
        await asyncio.sleep(0.02)
        abort(sock)
        counter[0] += 1


async def test_bad_clients_do_not_hurt_good_ones(live_service) -> None:
    items = synth_items("walk", rate=RATE, seed=11, count=int(RATE * 3))
    async with live_service(max_clients=MAX_CLIENTS, client_send_buffer=16384) as svc:
        port, url = svc.web.port, svc.web.ws_url
        good = await Collector(url, keep=False).start()
        rated = await Collector(url + "?max_rate_hz=30", keep=False).start()
        stalled = [await asyncio.to_thread(raw_ws_handshake, port, rcvbuf=4096) for _ in range(6)]
        stop = asyncio.Event()
        slow_got: list[int] = []
        churned = [0]
        background = [
            asyncio.create_task(slow_reader(url, stop, slow_got)),
            asyncio.create_task(churn(port, stop, churned)),
        ]
        async with connect(url, close_timeout=1) as chatty:
            await chatty.recv()  # hello
            sender = asyncio.create_task(send_with_faults(items, svc.udp_address, None, rate=RATE))
            # malformed messages: an error each, and the connection stays open
            replies = []
            for bad in ("not json", '{"type": "subscribe", "colour": 1}', "[1, 2]",
                        '{"type": "subscribe", "max_rate_hz": -5}', '{"type": "bye"}'):  # fmt: skip
                await chatty.send(bad)
                while True:
                    msg = json.loads(await chatty.recv())
                    if msg["type"] == "error":
                        replies.append(msg)
                        break
            # a good subscription takes effect from the next frame (one already queued may go)
            await chatty.send('{"type": "subscribe", "joints": ["head"]}')
            joint_sets = []
            while len(joint_sets) < 4:
                msg = json.loads(await chatty.recv())
                if msg["type"] == "frame" and msg["subjects"]:
                    joint_sets.append(set(msg["subjects"][0]["joints"]))
            assert joint_sets[1:] == [{"head"}] * 3
            # an oversized message: the connection is closed with 1009 (message too big)
            async with connect(url, close_timeout=1) as huge:
                await huge.recv()
                await huge.send("x" * (svc.settings.max_message_bytes + 1))
                with pytest.raises(ConnectionClosed) as closed:
                    await drain(huge)
                assert closed.value.rcvd is not None
                assert closed.value.rcvd.code == 1009
            # a crowd beyond max_clients: the extra ones are refused with 1013
            crowd = []
            for _ in range(MAX_CLIENTS + 10):
                with contextlib.suppress(ConnectionError, OSError):
                    crowd.append(await asyncio.to_thread(raw_ws_handshake, port))
            connected = len(svc.publisher.clients)
            codes = await asyncio.gather(*(asyncio.to_thread(close_code, c) for c in crowd))
            buffers = [c.ws.transport.get_write_buffer_size() for c in svc.publisher.clients]
            log = await sender
        stop.set()
        await asyncio.gather(*background, return_exceptions=True)
        counts = await settle(svc.web.url, log.sent)
        for sock in stalled + crowd:
            abort(sock)
        await good.stop()
        await rated.stop()
        for _ in range(50):  # the service notices the resets
            if not svc.publisher.clients:
                break
            await asyncio.sleep(0.1)
        left = len(svc.publisher.clients)
    # nothing lost uncounted: every frame was published or skipped by the tracker (stale); the
    # well-behaved client got (almost) every published frame, the rate-limited one its rate
    assert counts.received == counts.accepted == len(items)
    assert counts.published > 0.2 * len(items)
    assert len(good.frames) >= 0.9 * counts.published
    seconds = len(items) / RATE
    assert 0.5 * 30 * seconds <= len(rated.frames) <= 30 * seconds + 5
    # bad messages: one error each, the connection stayed open (it then subscribed)
    assert len(replies) == 5
    # the limit held: never more than max_clients at once; the rest were refused
    assert connected <= MAX_CLIENTS
    assert len(crowd) == MAX_CLIENTS + 10  # handshakes complete, then 1013 closes the extras
    refused = codes.count(1013)
    assert refused >= 10
    assert codes.count(None) + refused == len(crowd)  # the others stay open, silent
    # a stalled client's buffer is bounded (websockets' write limit + about one frame)
    assert max(buffers) < 512 * 1024
    assert churned[0] > 3
    assert len(slow_got) >= 5
    assert counts.ws_dropped.get("slow_client", 0) > 0  # stalled/slow clients skipped, counted
    assert left == 0  # every connection is gone once its client is
