"""A DTrack2 command-channel client (TCP, port 50105): start/stop tracking, set our output.

Thin asyncio around the sans-I/O codec in ``protocol.commands``: one command, one reply, on one
connection kept for the life of the service (as the SDK does). Every call has a timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket

from protocol.commands import (
    DTRACK2_PORT_COMMAND,
    ErrorReply,
    MessageDecoder,
    OkReply,
    Reply,
    SetCommand,
    TrackingCommand,
    parse_reply,
)
from protocol.errors import ProtocolError
from service.logs import get_logger, log_event

_log = get_logger("control")


class ControllerError(RuntimeError):
    """The controller refused a command, answered nonsense, or could not be reached."""


class Controller:
    """``await c.start_tracking(output=(port, "ch01"))`` ... ``await c.stop_tracking()``."""

    def __init__(
        self, host: str, port: int = DTRACK2_PORT_COMMAND, *, timeout: float = 5.0
    ) -> None:
        self.host = host
        self.port = port
        self.timeout = timeout
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._decoder = MessageDecoder()
        self._lock = asyncio.Lock()

    async def connect(self) -> None:
        if self._writer is not None:
            return
        try:
            self._reader, self._writer = await asyncio.wait_for(
                asyncio.open_connection(self.host, self.port), self.timeout
            )
        except (OSError, TimeoutError) as exc:
            raise ControllerError(
                f"cannot reach the DTrack2 controller at {self.host}:{self.port}: {exc}"
            ) from None

    def local_address(self) -> str:
        """Our IP address as the controller sees the connection (for ``set output``)."""
        assert self._writer is not None
        sock: socket.socket = self._writer.get_extra_info("socket")
        return str(sock.getsockname()[0])

    async def command(self, data: bytes, text: str) -> Reply:
        """Send one encoded command, return its parsed reply."""
        await self.connect()
        assert self._reader is not None
        assert self._writer is not None
        async with self._lock:
            self._writer.write(data)
            await self._writer.drain()
            try:
                reply = await asyncio.wait_for(self._read_reply(), self.timeout)
            except TimeoutError:
                raise ControllerError(f"no reply to {text!r} in {self.timeout:g} s") from None
        log_event(_log, "controller_reply", command=text, reply=getattr(reply, "text", ""))
        return reply

    async def _read_reply(self) -> Reply:
        assert self._reader is not None
        while True:
            chunk = await self._reader.read(256)
            if not chunk:
                raise ControllerError("the controller closed the command connection")
            try:
                messages = self._decoder.feed(chunk)
            except ProtocolError as exc:
                raise ControllerError(f"bad reply: {exc}") from None
            if messages:
                try:
                    return parse_reply(messages[0])
                except ProtocolError as exc:
                    raise ControllerError(f"bad reply: {exc}") from None

    async def _expect_ok(self, data: bytes, text: str) -> None:
        reply = await self.command(data, text)
        if isinstance(reply, ErrorReply):
            raise ControllerError(f"{text!r}: dtrack2 err {reply.code} {reply.description!r}")
        if not isinstance(reply, OkReply):
            raise ControllerError(f"{text!r}: unexpected reply {getattr(reply, 'text', reply)!r}")

    async def start_tracking(self, output: tuple[int, str] | None = None) -> None:
        """Optionally point output ``channel`` at our ``port``, then start tracking."""
        await self.connect()
        if output is not None:
            port, channel = output
            cmd = SetCommand("output", f"net {channel}", f"udp {self.local_address()} {port}")
            await self._expect_ok(cmd.encode(), cmd.text)
        cmd_start = TrackingCommand(start=True)
        await self._expect_ok(cmd_start.encode(), cmd_start.text)
        log_event(_log, "controller_tracking_started", controller=f"{self.host}:{self.port}")

    async def stop_tracking(self) -> None:
        cmd = TrackingCommand(start=False)
        await self._expect_ok(cmd.encode(), cmd.text)
        log_event(_log, "controller_tracking_stopped", controller=f"{self.host}:{self.port}")

    async def close(self) -> None:
        writer, self._writer, self._reader = self._writer, None, None
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()
