"""The commands as a user runs them: ``somtrack serve``/``record``/``demo`` in a subprocess."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import sys
from pathlib import Path

import pytest
from svc_helpers import UdpSender, client, make_datagram, validate
from websockets.exceptions import ConnectionClosed

from protocol.recording import iter_datagrams

pytestmark = pytest.mark.e2e
SOMTRACK = [str(Path(sys.executable).with_name("somtrack"))]  # the console script


async def start(*args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        *SOMTRACK, *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )


async def wait_lines(stream: asyncio.StreamReader, *patterns: str) -> list[re.Match[str]]:
    """The first match of each pattern, in any order of the lines."""
    found: dict[str, re.Match[str]] = {}
    async with asyncio.timeout(30):
        while len(found) < len(patterns):
            line = (await stream.readline()).decode()
            if not line:
                raise AssertionError(f"stream ended before {patterns!r}")
            for p in patterns:
                m = re.search(p, line)
                if m and p not in found:
                    found[p] = m
    return [found[p] for p in patterns]


async def wait_line(stream: asyncio.StreamReader, pattern: str) -> re.Match[str]:
    return (await wait_lines(stream, pattern))[0]


async def test_serve_sigterm_closes_clients_1001_and_flushes_recording(tmp_path) -> None:
    out = tmp_path / "rec.dtrack"
    proc = await start(
        "serve", "--udp", "127.0.0.1:0", "--http", "127.0.0.1:0", "--record", str(out),
        "--tracker", "paper",
    )  # fmt: skip
    assert proc.stderr is not None
    udp, url = await wait_lines(
        proc.stderr,
        r"event=udp_listening address=([\d.]+):(\d+)",
        r"event=http_listening url=http://([\d.:]+)/",
    )
    ws_url = f"ws://{url[1]}/ws"
    sender = UdpSender((udp[1], int(udp[2])))
    async with client(ws_url) as ws:
        validate(json.loads(await ws.recv()))
        for fr in range(1, 11):
            sender.send(make_datagram(fr))
            await asyncio.sleep(0.01)
        msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
        validate(msg)
        proc.send_signal(signal.SIGTERM)

        async def drain() -> None:
            async with asyncio.timeout(10):
                while True:
                    await ws.recv()

        with pytest.raises(ConnectionClosed) as info:
            await drain()
        assert info.value.rcvd is not None
        assert info.value.rcvd.code == 1001
    assert await asyncio.wait_for(proc.wait(), 10) == 0
    sender.close()
    assert list(iter_datagrams(out)) == [make_datagram(fr) for fr in range(1, 11)]


async def test_record_captures_until_sigint(tmp_path) -> None:
    out = tmp_path / "cap.dtrack"
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = await start("record", "--host", "127.0.0.1", "--port", str(port), str(out))
    assert proc.stderr is not None
    await wait_line(proc.stderr, r"event=udp_listening")
    sender = UdpSender(("127.0.0.1", port))
    for fr in range(1, 6):
        sender.send(make_datagram(fr))
    await asyncio.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    assert await asyncio.wait_for(proc.wait(), 10) == 0
    sender.close()
    assert list(iter_datagrams(out)) == [make_datagram(fr) for fr in range(1, 6)]


async def test_demo_duration_runs_and_streams_frames() -> None:
    proc = await start("demo", "--duration", "6", "--http", "127.0.0.1:0", "--tracker", "paper")
    assert proc.stdout is not None
    m = await wait_line(proc.stdout, r"websocket: (ws://\S+)")
    async with client(m[1]) as ws:
        hello = json.loads(await ws.recv())
        validate(hello)
        msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
        validate(msg)
        assert msg["type"] == "frame"
    assert await asyncio.wait_for(proc.wait(), 20) == 0
    rest = (await proc.stdout.read()).decode()
    assert "stopped after" in rest


async def test_serve_port_in_use_is_one_line_exit_2() -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        proc = await start(
            "serve", "--udp", f"127.0.0.1:{port}", "--http", "127.0.0.1:0", "--tracker", "paper"
        )
        _, err = await asyncio.wait_for(proc.communicate(), 30)
    assert proc.returncode == 2
    lines = [line for line in err.decode().splitlines() if not line.startswith("ts=")]
    assert len(lines) == 1
    assert "cannot start" in lines[0]


async def test_demo_stops_cleanly_on_ctrl_c() -> None:
    proc = await start("demo", "--http", "127.0.0.1:0", "--tracker", "paper")
    assert proc.stdout is not None
    await wait_line(proc.stdout, r"websocket: ws://")
    await asyncio.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    assert await asyncio.wait_for(proc.wait(), 20) == 0
    assert "stopped after" in (await proc.stdout.read()).decode()
