"""Raw recording with rotation, and the DTrack2 controller client against a fake controller."""

from __future__ import annotations

import asyncio
import json

import pytest
from svc_helpers import UdpSender, client, make_datagram, running_service

from protocol.commands import ErrorReply, MessageDecoder, OkReply
from protocol.recording import iter_datagrams
from service.control import Controller, ControllerError
from service.recorder import RotatingRecorder


def test_recorder_keeps_datagrams_unchanged(tmp_path) -> None:
    path = tmp_path / "out.dtrack"
    rec = RotatingRecorder(path)
    data = [make_datagram(fr) for fr in range(1, 6)]
    for d in data:
        rec.write(d)
    rec.write(b"junk that is no frame")
    rec.close()
    assert list(iter_datagrams(path)) == data
    assert rec.skipped == 1


def test_recorder_rotates_by_size_and_time(tmp_path) -> None:
    now = [0.0]
    path = tmp_path / "r.dtrack"
    size = len(make_datagram(1))
    rec = RotatingRecorder(path, max_bytes=3 * size, clock=lambda: now[0])
    for fr in range(1, 8):
        rec.write(make_datagram(fr))
    rec.close()
    assert [p.name for p in rec.files] == ["r.dtrack", "r.001.dtrack", "r.002.dtrack"]
    frames = [d for p in rec.files for d in iter_datagrams(p)]
    assert frames == [make_datagram(fr) for fr in range(1, 8)]

    rec = RotatingRecorder(tmp_path / "t.dtrack", max_seconds=10, clock=lambda: now[0])
    rec.write(make_datagram(1))
    now[0] = 11.0
    rec.write(make_datagram(2))
    rec.close()
    assert len(rec.files) == 2


class FakeController:
    """Answers DTrack2 commands like a controller; records what it got."""

    def __init__(self, refuse: bool = False) -> None:
        self.commands: list[str] = []
        self.refuse = refuse
        self.server: asyncio.Server | None = None

    async def __aenter__(self) -> FakeController:
        self.server = await asyncio.start_server(self._serve, "127.0.0.1", 0)
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self.server is not None
        self.server.close()
        await self.server.wait_closed()

    @property
    def port(self) -> int:
        assert self.server is not None
        return int(self.server.sockets[0].getsockname()[1])

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        decoder = MessageDecoder()
        while chunk := await reader.read(256):
            for text in decoder.feed(chunk):
                self.commands.append(text)
                reply = ErrorReply(7, "refused") if self.refuse else OkReply()
                writer.write(reply.encode())
                await writer.drain()
        writer.close()


async def test_serve_starts_and_stops_tracking_and_sets_output() -> None:
    async with FakeController() as ctl:
        async with running_service(
            controller="127.0.0.1", controller_port=ctl.port, controller_output=True
        ) as svc:
            port = svc.udp_address[1]
            assert ctl.commands == [
                f"dtrack2 set output net ch01 udp 127.0.0.1 {port}",
                "dtrack2 tracking start",
            ]
        assert ctl.commands[-1] == "dtrack2 tracking stop"


async def test_controller_errors_are_clear() -> None:
    async with FakeController(refuse=True) as ctl:
        c = Controller("127.0.0.1", ctl.port, timeout=2)
        with pytest.raises(ControllerError, match="refused"):
            await c.start_tracking()
        await c.close()
    c = Controller("127.0.0.1", 1, timeout=2)
    with pytest.raises(ControllerError, match="cannot reach"):
        await c.start_tracking()


async def test_serve_record_flushes_on_shutdown(tmp_path) -> None:
    path = tmp_path / "live.dtrack"
    async with running_service(record=str(path)) as svc:
        sender = UdpSender(svc.udp_address)
        async with client(svc.web.ws_url) as ws:
            json.loads(await ws.recv())
            for fr in range(1, 21):
                sender.send(make_datagram(fr))
                await asyncio.sleep(0.002)
            while json.loads(await ws.recv())["frame"] < 20:
                pass
        sender.close()
    assert list(iter_datagrams(path)) == [make_datagram(fr) for fr in range(1, 21)]
