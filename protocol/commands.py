"""The DTrack command channels, sans-I/O, both sides (client and controller).

* DTrack2/DTRACK3 TCP (controller port 50105): ASCII messages, each ended by one NUL, at most
  :data:`MAX_MESSAGE` bytes including the NUL. The client sends ``dtrack2 …`` commands; the
  controller answers each with one reply: ``dtrack2 ok``, ``dtrack2 err <n> "<text>"``,
  ``dtrack2 set <parameter> <value>`` (the answer to ``get``) or
  ``dtrack2 msg <origin> <status> <frame> 0x<id> "<text>"`` (the answer to ``getmsg``).
  :class:`MessageDecoder` splits a TCP byte stream into messages; :func:`parse_command` and
  :func:`parse_reply` turn them into objects whose ``encode()`` gives the bytes back.
* DTrack1 legacy UDP commands (``dtrack 10 3``, ``dtrack 31`` …), NUL-terminated, no reply.
* The stateful-firewall hello :data:`FIREWALL_HELLO` that the SDK sends from its data port to
  the controller's UDP port 50107.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.errors import CommandError, CommandTooLongError, MalformedReplyError

__all__ = [
    "DTRACK2_PORT_COMMAND",
    "DTRACK2_PORT_FEEDBACK",
    "DTRACK2_PORT_UDPSENDER",
    "FIREWALL_HELLO",
    "MAX_MESSAGE",
    "Command",
    "DTrack1Command",
    "ErrorReply",
    "GetCommand",
    "GetMessageCommand",
    "InitCommand",
    "MessageDecoder",
    "MessageReply",
    "OkReply",
    "OtherReply",
    "ParameterReply",
    "Reply",
    "SetCommand",
    "ShutdownCommand",
    "TrackingCommand",
    "UnknownCommand",
    "decode_message",
    "dtrack1_start",
    "dtrack1_stop",
    "encode_message",
    "is_firewall_hello",
    "match_parameter",
    "parse_command",
    "parse_dtrack1_command",
    "parse_reply",
]

DTRACK2_PORT_COMMAND = 50105
DTRACK2_PORT_UDPSENDER = 50107
DTRACK2_PORT_FEEDBACK = 50110
#: ``DTRACK2_PROT_MAXLEN``: the SDK's reply buffer; a message and its NUL must fit in it.
MAX_MESSAGE = 200
FIREWALL_HELLO = b"fw4dtsdkc\0"

_PREFIX = "dtrack2 "


def encode_message(text: str) -> bytes:
    """``text`` + NUL as ASCII bytes.

    Raises :class:`CommandError` (NUL inside, not ASCII) or :class:`CommandTooLongError`.
    """
    if "\0" in text:
        raise CommandError("a DTrack message may not contain NUL", text=text)
    try:
        data = text.encode("ascii") + b"\0"
    except UnicodeEncodeError:
        raise CommandError("a DTrack message must be ASCII", text=text) from None
    if len(data) > MAX_MESSAGE:
        raise CommandTooLongError(
            f"message of {len(data)} bytes with its NUL (limit {MAX_MESSAGE})", text=text[:40]
        )
    return data


def decode_message(data: bytes) -> str:
    """One complete message (with or without its final NUL) as text."""
    body = data[:-1] if data.endswith(b"\0") else data
    if len(body) + 1 > MAX_MESSAGE:
        raise CommandTooLongError(f"message of {len(body) + 1} bytes with its NUL")
    if b"\0" in body:
        raise CommandError("NUL inside a message")
    try:
        return body.decode("ascii")
    except UnicodeDecodeError:
        raise CommandError("a DTrack message must be ASCII", text=repr(body[:40])) from None


class MessageDecoder:
    """Splits a TCP byte stream into NUL-terminated messages (either direction).

    :meth:`feed` returns the complete messages so far; a partial one waits for more bytes.
    More than :data:`MAX_MESSAGE` bytes without a NUL raise :class:`CommandTooLongError` (the
    buffer is then dropped, so the stream can resynchronise at the next NUL).
    """

    def __init__(self) -> None:
        self._buffer = b""

    @property
    def pending(self) -> int:
        """Bytes waiting for their NUL."""
        return len(self._buffer)

    def feed(self, data: bytes) -> list[str]:
        *complete, rest = (self._buffer + data).split(b"\0")
        self._buffer = rest
        if len(rest) >= MAX_MESSAGE:
            self._buffer = b""
            raise CommandTooLongError(f"{len(rest)} bytes without a NUL (limit {MAX_MESSAGE})")
        return [decode_message(m) for m in complete]


class _Message:
    """``encode()`` for every command and reply: its ``text`` + NUL (see encode_message)."""

    __slots__ = ()

    @property
    def text(self) -> str:  # pragma: no cover - every subclass defines its text
        raise NotImplementedError

    def encode(self) -> bytes:
        return encode_message(self.text)


# --- commands (client → controller) ------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrackingCommand(_Message):
    """``dtrack2 tracking start`` / ``dtrack2 tracking stop``."""

    start: bool

    @property
    def text(self) -> str:
        return f"dtrack2 tracking {'start' if self.start else 'stop'}"


@dataclass(frozen=True, slots=True)
class GetCommand(_Message):
    """``dtrack2 get <parameter>``, e.g. ``system access``; answered by a ParameterReply."""

    parameter: str

    @property
    def text(self) -> str:
        return f"dtrack2 get {self.parameter}"


@dataclass(frozen=True, slots=True)
class SetCommand(_Message):
    """``dtrack2 set <category> <name> <value>`` (the SDK's ``setParam``)."""

    category: str
    name: str
    value: str

    @property
    def parameter(self) -> str:
        return f"{self.category} {self.name}"

    @property
    def text(self) -> str:
        return f"dtrack2 set {self.category} {self.name} {self.value}"


@dataclass(frozen=True, slots=True)
class GetMessageCommand(_Message):
    """``dtrack2 getmsg``: fetch the next event message."""

    text: str = "dtrack2 getmsg"


@dataclass(frozen=True, slots=True)
class ShutdownCommand(_Message):
    """``dtrack2 system shutdown``."""

    text: str = "dtrack2 system shutdown"


@dataclass(frozen=True, slots=True)
class InitCommand(_Message):
    """``dtrack2 init`` (older DTrack2; the reply is not checked by clients)."""

    text: str = "dtrack2 init"


@dataclass(frozen=True, slots=True)
class UnknownCommand(_Message):
    """Any other ``dtrack2 …`` command (a controller answers it with an error)."""

    text: str


Command = (
    TrackingCommand
    | GetCommand
    | SetCommand
    | GetMessageCommand
    | ShutdownCommand
    | InitCommand
    | UnknownCommand
)

_FIXED: dict[str, Command] = {
    "tracking start": TrackingCommand(True),
    "tracking stop": TrackingCommand(False),
    "getmsg": GetMessageCommand(),
    "system shutdown": ShutdownCommand(),
    "init": InitCommand(),
}


def parse_command(text: str) -> Command:
    """A ``dtrack2 …`` command as an object; :class:`MalformedReplyError` if not ``dtrack2``."""
    if not text.startswith(_PREFIX):
        raise MalformedReplyError("not a 'dtrack2' command", text=text)
    words = text[len(_PREFIX) :].split()
    rest = " ".join(words)
    if rest in _FIXED:
        return _FIXED[rest]
    if len(words) >= 2 and words[0] == "get":
        return GetCommand(" ".join(words[1:]))
    if len(words) >= 4 and words[0] == "set":
        return SetCommand(words[1], words[2], " ".join(words[3:]))
    return UnknownCommand(text)


# --- replies (controller → client) -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class OkReply(_Message):
    """``dtrack2 ok``."""

    text: str = "dtrack2 ok"


@dataclass(frozen=True, slots=True)
class ErrorReply(_Message):
    """``dtrack2 err <code> "<description>"``."""

    code: int
    description: str

    @property
    def text(self) -> str:
        return f'dtrack2 err {self.code} "{self.description}"'


@dataclass(frozen=True, slots=True)
class ParameterReply(_Message):
    """``dtrack2 set <parameter> <value>``, the answer to ``get``; ``body`` is what follows
    ``dtrack2 set ``. Use :meth:`value_for` to split it the way the SDK does."""

    body: str

    @classmethod
    def answer(cls, parameter: str, value: str) -> ParameterReply:
        """The controller's answer to ``dtrack2 get <parameter>``."""
        return cls(f"{parameter} {value}")

    @property
    def text(self) -> str:
        return f"dtrack2 set {self.body}"

    def value_for(self, parameter: str) -> str | None:
        """The value (quotes kept) if this answers ``parameter``, compared loosely as the
        SDK does (leading zeros in numbers and repeated spaces ignored), else ``None``."""
        end = match_parameter(self.body, parameter)
        return None if end is None else self.body[end:]


@dataclass(frozen=True, slots=True)
class MessageReply(_Message):
    """``dtrack2 msg <origin> <status> <frame> 0x<id> "<text>"`` (an event message)."""

    origin: str
    status: str
    frame: int
    error_id: int
    message: str

    @property
    def text(self) -> str:
        return (
            f"dtrack2 msg {self.origin} {self.status} {self.frame}"
            f' 0x{self.error_id:x} "{self.message}"'
        )


@dataclass(frozen=True, slots=True)
class OtherReply(_Message):
    """Any other reply (e.g. the answer to ``getmsg`` when no messages are left)."""

    text: str


Reply = OkReply | ErrorReply | ParameterReply | MessageReply | OtherReply

_ERR = re.compile(r'dtrack2 err\s+([+-]?\d+)[^"]*"([^"]*)"')
_MSG = re.compile(r'dtrack2 msg (\S+) (\S+) (\d+) 0x([0-9a-fA-F]+) "([^"]*)"')


def parse_reply(text: str) -> Reply:
    """A controller reply as an object.

    Raises :class:`MalformedReplyError` for ``dtrack2 err`` / ``dtrack2 msg`` replies that
    miss their number or quoted text (the SDK's error -1100).
    """
    if text == "dtrack2 ok":
        return OkReply()
    if text.startswith("dtrack2 err "):
        m = _ERR.match(text)
        if m is None:
            raise MalformedReplyError("'dtrack2 err' needs a number and a quoted text", text=text)
        return ErrorReply(int(m[1]), m[2])
    if text.startswith("dtrack2 set "):
        return ParameterReply(text[len("dtrack2 set ") :])
    if text.startswith("dtrack2 msg "):
        m = _MSG.match(text)
        if m is None:
            raise MalformedReplyError("malformed 'dtrack2 msg' reply", text=text)
        return MessageReply(m[1], m[2], int(m[3]), int(m[4], 16), m[5])
    return OtherReply(text)


def match_parameter(text: str, parameter: str) -> int | None:
    """Where the value starts in ``text`` if it begins with ``parameter``, else ``None``.

    The SDK's ``string_cmp_parameter``: leading zeros of numbers and runs of spaces are
    skipped on both sides (``ch1`` matches ``ch01``), and spaces before the value too.
    """
    i = j = 0
    last_was_digit = False
    while i < len(parameter):
        if not last_was_digit:
            while i < len(parameter) and parameter[i] == "0":
                i += 1
            while j < len(text) and text[j] == "0":
                j += 1
            if i == len(parameter):
                break
        if parameter[i] == " " or (j < len(text) and text[j] == " "):
            while i < len(parameter) and parameter[i] == " ":
                i += 1
            while j < len(text) and text[j] == " ":
                j += 1
            last_was_digit = False
            continue
        if j >= len(text) or text[j] != parameter[i]:
            return None
        last_was_digit = "0" <= parameter[i] <= "9"
        i += 1
        j += 1
    while j < len(text) and text[j] == " ":
        j += 1
    return j


# --- DTrack1 legacy UDP commands ---------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DTrack1Command(_Message):
    """``dtrack <code> [<arg>]``: 10 0 cameras off, 10 1 cameras on, 10 3 cameras on +
    tracking, 31 start sending, 32 stop sending, 33 n send n frames."""

    code: int
    argument: int | None = None

    @property
    def text(self) -> str:
        return f"dtrack {self.code}" + ("" if self.argument is None else f" {self.argument}")


def parse_dtrack1_command(data: bytes) -> DTrack1Command:
    """Decode one DTrack1 UDP command datagram; :class:`CommandError` if not a known one."""
    words = decode_message(data).split()
    if len(words) < 2 or words[0] != "dtrack" or not all(w.isdigit() for w in words[1:]):
        raise CommandError("not a DTrack1 command", text=repr(data[:40]))
    code, args = int(words[1]), [int(w) for w in words[2:]]
    valid = (
        (code == 10 and len(args) == 1 and args[0] in (0, 1, 3))
        or (code in (31, 32) and not args)
        or (code == 33 and len(args) == 1)
    )
    if not valid:
        raise CommandError(f"unknown DTrack1 command {' '.join(words[1:])}", text=repr(data))
    return DTrack1Command(code, args[0] if args else None)


def dtrack1_start() -> list[DTrack1Command]:
    """What ``startMeasurement()`` sends to a DTrack1 PC: cameras + tracking on, then output."""
    return [DTrack1Command(10, 3), DTrack1Command(31)]


def dtrack1_stop() -> list[DTrack1Command]:
    """What ``stopMeasurement()`` sends to a DTrack1 PC: output off, then cameras off."""
    return [DTrack1Command(32), DTrack1Command(10, 0)]


def is_firewall_hello(data: bytes) -> bool:
    """Whether a UDP datagram is the SDK's stateful-firewall hello (``fw4dtsdkc`` + NUL)."""
    return data in (FIREWALL_HELLO, FIREWALL_HELLO[:-1])
