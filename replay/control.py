"""The emulated controller's command logic, sans-I/O: command text in, reply text out.

:class:`Controller` holds what the commands change: whether tracking runs, where each output
channel sends (``chNN`` -> (host, port) or off), and the event messages ``getmsg`` returns. The
asyncio layer (:mod:`replay.server`) only moves bytes: it decodes NUL-terminated messages with
``protocol.commands.MessageDecoder``, calls :meth:`Controller.handle` and sends the reply's
``encode()`` (text + NUL) in one ``send``, as the official SDK requires.

Deviation from a real controller, on purpose: ``tracking start`` while tracking already runs
answers ``dtrack2 ok`` (the SDK documents a failure there), because the replay usually starts
tracking by itself (``autostart``) and clients that then send ``start`` should not fail.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from protocol.commands import (
    DTrack1Command,
    ErrorReply,
    GetCommand,
    GetMessageCommand,
    InitCommand,
    MessageReply,
    OkReply,
    ParameterReply,
    Reply,
    SetCommand,
    ShutdownCommand,
    TrackingCommand,
    match_parameter,
    parse_command,
    parse_dtrack1_command,
)
from protocol.errors import CommandError

Address = tuple[str, int]

# Our own error numbers: DTrack's are not documented anywhere we could reach.
ERR_UNKNOWN = 1
ERR_PARAMETER = 2
ERR_VALUE = 3
ERR_SYNTAX = 4

CONFIG_NAME = '"somtrack replay"'


@dataclass
class Controller:
    """Command state of the emulated controller.

    channels : output channel name (``ch01``) -> destination, None = off
    on_change : called after tracking or a destination changed (the server re-reads both)
    """

    tracking: bool = False
    channels: dict[str, Address | None] = field(default_factory=dict)
    messages: deque[MessageReply] = field(default_factory=deque)
    frame: int = 0  # the last frame counter sent, for event messages
    on_change: Callable[[], None] | None = None
    shutdown_requested: bool = False

    def destinations(self) -> list[Address]:
        """Where data goes now (active channels), in channel order."""
        return [a for _, a in sorted(self.channels.items()) if a is not None]

    def set_tracking(self, on: bool) -> None:
        if on != self.tracking:
            self.tracking = on
            self._event("info", f"tracking {'started' if on else 'stopped'}")
            self._changed()

    def handle(self, text: str, peer: str = "127.0.0.1") -> Reply:
        """The reply to one DTrack2 command (``peer``: the client's IP, for ``my_ip``)."""
        try:
            cmd = parse_command(text)
        except CommandError:
            return ErrorReply(ERR_SYNTAX, "not a dtrack2 command")
        if isinstance(cmd, TrackingCommand):
            self.set_tracking(cmd.start)
            return OkReply()
        if isinstance(cmd, GetCommand):
            return self._get(cmd.parameter)
        if isinstance(cmd, SetCommand):
            return self._set(cmd, peer)
        if isinstance(cmd, GetMessageCommand):
            return self.messages.popleft() if self.messages else OkReply()
        if isinstance(cmd, InitCommand):
            return OkReply()
        if isinstance(cmd, ShutdownCommand):
            self.shutdown_requested = True
            self.set_tracking(False)
            return OkReply()
        return ErrorReply(ERR_UNKNOWN, "unknown command")

    def handle_dtrack1(self, data: bytes) -> DTrack1Command | None:
        """Apply a DTrack1 UDP command (``dtrack 10 3``, ``dtrack 31`` ...); None if not one."""
        try:
            cmd = parse_dtrack1_command(data)
        except CommandError:
            return None
        if cmd.code == 31 or (cmd.code == 10 and cmd.argument == 3):
            self.set_tracking(True)
        elif cmd.code == 32 or (cmd.code == 10 and cmd.argument in (0, 1)):
            self.set_tracking(False)
        return cmd

    def _get(self, parameter: str) -> Reply:
        answers = {
            "system access": "full",
            "status active": "mea" if self.tracking else "none",
            "config active_config": CONFIG_NAME,
        }
        for name, value in answers.items():
            if match_parameter(parameter, name) == len(parameter):
                return ParameterReply.answer(name, value)
        words = parameter.split()
        if len(words) == 3 and words[:2] == ["output", "net"]:
            channel = _channel(words[2])
            if channel is None:
                return ErrorReply(ERR_PARAMETER, f"unknown output channel {words[2]}")
            dest = self.channels.get(channel)
            value = "udp none" if dest is None else f"udp {dest[0]} {dest[1]}"
            return ParameterReply.answer(f"output net {channel}", value)
        return ErrorReply(ERR_PARAMETER, f"unknown parameter {parameter}")

    def _set(self, cmd: SetCommand, peer: str) -> Reply:
        # parse_command splits "set output net ch01 udp 1.2.3.4 5000" as category "output",
        # name "net", value "ch01 udp 1.2.3.4 5000"; "output active ch01 all yes" likewise.
        words = cmd.value.split()
        if cmd.category != "output" or not words:
            return ErrorReply(ERR_PARAMETER, f"unknown parameter {cmd.parameter}")
        channel = _channel(words[0])
        if channel is None:
            return ErrorReply(ERR_PARAMETER, f"unknown output channel {words[0]}")
        if cmd.name == "net" and len(words) == 4 and words[1] == "udp":
            host = peer if words[2] == "my_ip" else words[2]
            if words[3] == "none":
                self.channels[channel] = None
            elif words[3].isdigit() and 0 < int(words[3]) < 65536:
                self.channels[channel] = (host, int(words[3]))
            else:
                return ErrorReply(ERR_VALUE, f"bad port {words[3]}")
            self._changed()
            return OkReply()
        if cmd.name == "active" and len(words) == 3 and words[2] in ("yes", "no"):
            return OkReply()  # every channel outputs everything; accepted for compatibility
        return ErrorReply(ERR_VALUE, f"bad value for output {cmd.name}")

    def _event(self, status: str, text: str) -> None:
        self.messages.append(MessageReply("dtrack2", status, self.frame, 0, text))
        while len(self.messages) > 32:  # like a controller's bounded event log
            self.messages.popleft()

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change()


def _channel(word: str) -> str | None:
    """``ch1`` / ``ch01`` -> ``ch01``; None for anything else."""
    if word.startswith("ch") and word[2:].isdigit() and 0 < int(word[2:]) < 100:
        return f"ch{int(word[2:]):02d}"
    return None
