"""The live service through real sockets: UDP in, WebSocket and HTTP out (fake tracker)."""

from __future__ import annotations

import asyncio
import json

import pytest
from svc_helpers import (
    FakeTracker,
    UdpSender,
    http_get,
    make_datagram,
    metric,
    running_service,
    validate,
)
from svc_helpers import client as connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from service.tracking.skeleton import load_skeleton


async def recv_json(ws) -> dict:
    return json.loads(await asyncio.wait_for(ws.recv(), 5.0))


async def next_frame(ws) -> dict:
    while True:
        msg = await recv_json(ws)
        if msg["type"] == "frame":
            return msg


async def pump(sender: UdpSender, start: int, n: int, period: float = 0.005, **kw) -> None:
    for fr in range(start, start + n):
        sender.send(make_datagram(fr, **kw))
        await asyncio.sleep(period)


async def test_hello_then_frames_match_schema_and_datagrams() -> None:
    async with running_service() as svc:
        sender = UdpSender(svc.udp_address)
        async with connect(svc.web.ws_url) as ws:
            hello = await recv_json(ws)
            validate(hello)
            assert hello["type"] == "hello"
            assert hello["skeleton"]["joints"][0] == "head"
            task = asyncio.create_task(pump(sender, 100, 20))
            msg = await next_frame(ws)
            validate(msg)
            assert 100 <= msg["frame"] < 120
            assert msg["timestamp"] == pytest.approx(msg["frame"] / 100.0)
            assert msg["latency_ms"] >= 0
            assert msg["received"] > 1.7e9
            (subject,) = msg["subjects"]
            assert subject["id"] == "body-1"
            joint = subject["joints"][hello["skeleton"]["joints"][1]]
            assert joint["marker"] == 1
            assert joint["position"] == [0.0, float(msg["frame"]), 1000.0]
            assert subject["joints"]["head"]["body"] == 1
            await task
        sender.close()


async def test_healthz_and_metrics_count_frames() -> None:
    async with running_service() as svc:
        status, body = await http_get(svc.web.url + "healthz")
        health = json.loads(body)
        assert status == 200
        assert health["source"]["alive"] is False
        sender = UdpSender(svc.udp_address)
        async with connect(svc.web.ws_url) as ws:
            await recv_json(ws)
            await pump(sender, 1, 10)
            await next_frame(ws)
            status, body = await http_get(svc.web.url + "healthz")
            health = json.loads(body)
            assert health["source"]["alive"] is True
            assert health["clients"] == 1
            assert health["tracker"]["subjects"] == {"body-1": "tracking"}
            assert health["source"]["frame_rate_hz"] > 0
        status, text = await http_get(svc.web.url + "metrics")
        assert status == 200
        assert metric(text, "somtrack_datagrams_received_total") == 10
        assert metric(text, "somtrack_frames_published_total") >= 1
        assert metric(text, "somtrack_subject_state", subject="body-1", state="tracking") == 1
        assert "somtrack_frame_latency_seconds_bucket" in text
        assert 'le="0.0001"' in text  # sub-millisecond buckets
        sender.close()


async def test_bad_datagrams_and_foreign_source_are_counted_stream_goes_on() -> None:
    async with running_service(allowlist=["127.0.0.1"]) as svc:
        sender = UdpSender(svc.udp_address)
        async with connect(svc.web.ws_url) as ws:
            await recv_json(ws)
            sender.send(b"")
            sender.send(b"\xff\xfe garbage")
            sender.send(b"ts 12.0\r\n3d 0\r\n")  # no fr line
            sender.send(b"fr 7\r\n6d x\r\n3d 1 [1 1.0][1 2 3]\r\n")  # bad 6d line, frame ok
            await pump(sender, 10, 5)
            msg = await next_frame(ws)
            assert msg["frame"] >= 7
        # a datagram from an address not on the allowlist: 127.0.0.2 (still loopback)
        import socket

        foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        foreign.bind(("127.0.0.2", 0))
        foreign.sendto(make_datagram(999), svc.udp_address)
        foreign.close()
        await asyncio.sleep(0.2)
        _, text = await http_get(svc.web.url + "metrics")
        assert metric(text, "somtrack_datagrams_invalid_total", reason="foreign_source") == 1
        invalid = sum(
            float(line.split()[-1])
            for line in text.splitlines()
            if line.startswith("somtrack_datagrams_invalid_total{")
        )
        assert invalid == 4  # empty, non-ASCII, no fr, foreign
        assert metric(text, "somtrack_lines_invalid_total", kind="6d") == 1
        assert svc.pipeline.last_frame != 999
        sender.close()


async def test_subscription_by_query_and_message() -> None:
    async with running_service() as svc:
        sender = UdpSender(svc.udp_address)
        url = svc.web.ws_url + "?subjects=body-2&joints=head&unlabeled=0"
        async with connect(url) as narrow, connect(svc.web.ws_url) as full:
            await recv_json(narrow)
            await recv_json(full)
            task = asyncio.create_task(pump(sender, 1, 40, bodies=(1, 2), n_markers=25))
            msg = await next_frame(narrow)
            validate(msg)
            assert [s["id"] for s in msg["subjects"]] == ["body-2"]
            assert list(msg["subjects"][0]["joints"]) == ["head"]
            assert msg["unlabeled"] == []
            everything = await next_frame(full)
            assert len(everything["subjects"]) == 2
            assert everything["unlabeled"]
            # change the subscription by message; bad messages get an error, connection stays
            await narrow.send("not json")
            err = await recv_json_type(narrow, "error")
            validate(err)
            assert "JSON" in err["message"]
            await narrow.send(json.dumps({"type": "subscribe", "colour": "red"}))
            err = await recv_json_type(narrow, "error")
            assert "colour" in err["message"]
            await narrow.send(json.dumps({"type": "subscribe", "joints": ["tail"]}))
            err = await recv_json_type(narrow, "error")
            assert "tail" in err["message"]
            await narrow.send(json.dumps({"type": "subscribe", "subjects": ["body-1"]}))
            await asyncio.sleep(0.05)
            await task
            task = asyncio.create_task(pump(sender, 100, 10, bodies=(1, 2), n_markers=25))
            msg = await next_frame(narrow)
            while msg["frame"] < 100:
                msg = await next_frame(narrow)
            assert [s["id"] for s in msg["subjects"]] == ["body-1"]
            assert len(msg["subjects"][0]["joints"]) == 19
            await task
        sender.close()


async def recv_json_type(ws, kind: str) -> dict:
    while True:
        msg = await recv_json(ws)
        if msg["type"] == kind:
            return msg


async def test_max_rate_limits_a_client() -> None:
    async with running_service() as svc:
        sender = UdpSender(svc.udp_address)
        async with connect(svc.web.ws_url + "?max_rate_hz=10") as slow:
            await recv_json(slow)
            frames = []

            async def collect() -> None:
                while True:
                    frames.append(await next_frame(slow))

            reader = asyncio.create_task(collect())
            loop = asyncio.get_running_loop()
            started = loop.time()
            await pump(sender, 1, 100, period=0.005)  # ~0.5 s at ~200 Hz
            await asyncio.sleep(0.1)
            elapsed = loop.time() - started
            reader.cancel()
            # at most 10 a second (+1 for the first), however long the pump took
            assert 1 <= len(frames) <= 10 * elapsed + 1
            (client,) = svc.publisher.clients
        _, text = await http_get(svc.web.url + "metrics")
        limited = metric(text, "somtrack_ws_messages_dropped_total", reason="rate_limit")
        behind = metric(text, "somtrack_ws_messages_dropped_total", reason="slow_client")
        # every published frame was sent to the client or skipped, and counted
        assert client.sent + limited + behind == svc.publisher.frames_published
        assert limited > 0
        sender.close()


@pytest.mark.parametrize("query", ["max_rate_hz=-3", "joints=head,tail"])
async def test_bad_query_is_refused_with_400(query: str) -> None:
    async with running_service() as svc:
        with pytest.raises(InvalidStatus) as info:
            async with connect(svc.web.ws_url + "?" + query):
                pass
        assert info.value.response.status_code == 400


async def test_token_protects_ws_and_metrics_not_healthz() -> None:
    async with running_service(token="s3cret") as svc:
        with pytest.raises(InvalidStatus) as info:
            async with connect(svc.web.ws_url):
                pass
        assert info.value.response.status_code == 401
        assert (await http_get(svc.web.url + "metrics"))[0] == 401
        assert (await http_get(svc.web.url + "healthz"))[0] == 200
        auth = {"Authorization": "Bearer s3cret"}
        assert (await http_get(svc.web.url + "metrics", auth))[0] == 200
        async with connect(svc.web.ws_url, additional_headers=auth) as ws:
            assert (await recv_json(ws))["type"] == "hello"
        async with connect(svc.web.ws_url + "?token=s3cret") as ws:
            assert (await recv_json(ws))["type"] == "hello"


async def test_foreign_origin_refused_own_origin_allowed() -> None:
    async with running_service() as svc:
        with pytest.raises(InvalidStatus) as info:
            async with connect(svc.web.ws_url, origin="http://evil.example"):
                pass
        assert info.value.response.status_code == 403
        own = f"http://127.0.0.1:{svc.web.port}"
        async with connect(svc.web.ws_url, origin=own) as ws:
            assert (await recv_json(ws))["type"] == "hello"
    async with running_service(allowed_origins="http://lab.example") as svc:
        ws = await connect(svc.web.ws_url, origin="http://lab.example")
        assert (await recv_json(ws))["type"] == "hello"
        await ws.close()


async def test_client_message_size_cap_closes_that_client_only() -> None:
    async with (
        running_service(max_message_bytes=256) as svc,
        connect(svc.web.ws_url) as big,
        connect(svc.web.ws_url) as other,
    ):
        if True:
            await recv_json(big)
            await recv_json(other)
            await big.send("x" * 1000)

            async def drain() -> None:
                while True:
                    await recv_json(big)

            with pytest.raises(ConnectionClosed) as info:
                await drain()
            assert info.value.rcvd.code == 1009
            sender = UdpSender(svc.udp_address)
            await pump(sender, 1, 5)
            assert (await next_frame(other))["type"] == "frame"
            sender.close()


async def test_root_static_and_404() -> None:
    async with running_service() as svc:
        status, body = await http_get(svc.web.url)
        assert status == 200
        assert "<html" in body.lower()
        assert (await http_get(svc.web.url + "static/../../config.py"))[0] == 404
        assert (await http_get(svc.web.url + "nope"))[0] == 404


async def test_tracker_error_is_counted_and_stream_goes_on() -> None:
    skeleton = load_skeleton("paper-19")
    async with running_service(fake_tracker=FakeTracker(skeleton, fail_on=3)) as svc:
        sender = UdpSender(svc.udp_address)
        async with connect(svc.web.ws_url) as ws:
            await recv_json(ws)
            for fr in range(1, 8):
                sender.send(make_datagram(fr))
                await asyncio.sleep(0.02)
            frames = set()
            while len(frames) < 6:
                frames.add((await next_frame(ws))["frame"])
                if 7 in frames:
                    break
            assert 3 not in frames
        _, text = await http_get(svc.web.url + "metrics")
        assert metric(text, "somtrack_frames_dropped_total", reason="tracker_error") == 1
        sender.close()


async def test_shutdown_sends_close_1001() -> None:
    async with running_service() as svc:
        ws = await connect(svc.web.ws_url)
        await recv_json(ws)
    with pytest.raises(ConnectionClosed) as info:
        await ws.recv()
    assert info.value.rcvd is not None
    assert info.value.rcvd.code == 1001


async def test_multicast_group_on_loopback() -> None:
    import socket

    group = "239.255.42.99"
    async with running_service(udp=f"{group}:0", interface="127.0.0.1") as svc:
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        async with connect(svc.web.ws_url) as ws:
            await recv_json(ws)
            for fr in range(1, 6):
                sender.sendto(make_datagram(fr), (group, svc.udp_address[1]))
                await asyncio.sleep(0.01)
            assert (await next_frame(ws))["frame"] >= 1
        sender.close()


async def test_healthz_source_not_alive_after_half_a_second_of_silence() -> None:
    import time

    now = [time.perf_counter()]
    skeleton = load_skeleton("paper-19")
    from svc_helpers import service_settings

    from service.app import Service

    service = Service(service_settings(), tracker=FakeTracker(skeleton), clock=lambda: now[0])
    async with service:
        sender = UdpSender(service.udp_address)
        async with connect(service.web.ws_url) as ws:
            await recv_json(ws)
            sender.send(make_datagram(1))
            await next_frame(ws)
        assert service.health()["source"]["alive"] is True
        now[0] += 0.4
        assert service.health()["source"]["alive"] is True
        now[0] += 0.2  # 0.6 s without a datagram
        health = service.health()
        assert health["source"]["alive"] is False
        assert health["status"] == "no_source"
        sender.close()
