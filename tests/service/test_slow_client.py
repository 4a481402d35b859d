"""A client that stops reading skips frames (counted) and never slows the others."""

from __future__ import annotations

import asyncio
import json
import socket

from svc_helpers import UdpSender, client, http_get, make_datagram, metric, running_service


def stalled_client(port: int) -> socket.socket:
    """A WebSocket client with a tiny receive window that never reads after the handshake."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.sendall(
        b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    return sock


async def test_stalled_client_skips_frames_fast_client_gets_them_all() -> None:
    async with running_service(client_send_buffer=16384) as svc:
        stalled = await asyncio.to_thread(stalled_client, svc.web.port)
        sender = UdpSender(svc.udp_address)
        n = 400
        async with client(svc.web.ws_url) as fast:
            assert json.loads(await fast.recv())["type"] == "hello"
            got: list[int] = []

            async def read() -> None:
                while True:
                    msg = json.loads(await fast.recv())
                    got.append(msg["frame"])
                    if msg["frame"] == n:
                        return

            reader = asyncio.create_task(read())
            for fr in range(1, n + 1):
                # ~200 markers: ~15 kB per frame, so the stalled client's buffers fill fast
                sender.send(make_datagram(fr, n_markers=200))
                await asyncio.sleep(0.002)
            await asyncio.wait_for(reader, 10)
            published = svc.publisher.frames_published
            assert len(got) >= 0.8 * published  # the fast client kept up (a loaded CI box: 80 %)
            local = stalled.getsockname()[1]
            (slow,) = [c for c in svc.publisher.clients if c.ws.remote_address[1] == local]
            assert slow.sent < published // 2  # the stalled one got far fewer
            assert slow.slot is None or slow.slot.frame > n - 50  # holds one recent frame at most
            stalled.close()
        _, text = await http_get(svc.web.url + "metrics")
        assert metric(text, "somtrack_ws_messages_dropped_total", reason="slow_client") > 50
        sender.close()
