"""Parse one DTrack UDP datagram into a :class:`~protocol.frames.Frame` (no I/O).

The datagram is checked as a whole (size, ASCII, not empty), cut into lines (any run of CR/LF
ends a line, the first NUL ends the datagram, as in the SDK) and each line handed to its reader
from :data:`protocol.readers.READERS`; unknown line types are kept, a line type needs its
keyword followed by one space. Strict mode rejects the whole datagram on any malformed line,
like the SDK; lenient mode reports the line and keeps the others. Nothing else may escape:
anything the parser raises other than :class:`~protocol.errors.ProtocolError` is a bug.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.builders import new_frame
from protocol.errors import (
    DatagramError,
    DatagramTooLargeError,
    EmptyDatagramError,
    LineError,
    MissingFrameCounterError,
    NonAsciiError,
    NumberError,
    ProtocolError,
)
from protocol.frames import ZERO3, Body, Frame, Mat3, UnknownLine
from protocol.readers import READERS, Fields, LineFault

__all__ = [
    "MAX_DATAGRAM",
    "READERS",
    "Issue",
    "ParseResult",
    "padded_bodies",
    "parse_datagram",
    "parse_datagram_lenient",
]

#: A datagram this large or larger is rejected (the SDK's own limit is 32 KiB).
MAX_DATAGRAM = 65536

_TOKEN = re.compile(r"[^\s\[\]]+")

# --- the datagram loop -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Issue:
    """One problem the lenient parser found: ``kind`` is the line type or ``"datagram"``,
    ``line`` 1-based (``None`` for the datagram), ``reason`` the error's short identifier."""

    kind: str
    line: int | None
    text: str
    reason: str
    message: str
    column: int | None = None


@dataclass(frozen=True, slots=True)
class ParseResult:
    """The lenient parser's answer: the frame (``None`` when none could be built) and the
    issues; good lines of a datagram with bad ones are still in the frame."""

    frame: Frame | None
    issues: tuple[Issue, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.issues


def _decode(data: bytes) -> list[str]:
    """Check the datagram as a whole and split it into lines (empty lines kept as "")."""
    if len(data) >= MAX_DATAGRAM:
        raise DatagramTooLargeError(
            f"datagram of {len(data)} bytes (limit {MAX_DATAGRAM - 1})", kind="datagram"
        )
    # The SDK treats the buffer as a C string: the first NUL ends it.
    nul = data.find(b"\0")
    if nul >= 0:
        data = data[:nul]
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise NonAsciiError(
            f"byte 0x{data[exc.start]:02x} at offset {exc.start} is not ASCII", kind="datagram"
        ) from None
    if not text or text.isspace():
        raise EmptyDatagramError("empty datagram", kind="datagram")
    if "\r" not in text:
        return text.split("\n")
    lines = text.split("\r\n")
    # CR LF is one line end (the common case); a lone CR or LF is one too.
    if len(lines) - 1 != text.count("\n") or len(lines) - 1 != text.count("\r"):
        lines = [part for line in lines for part in line.replace("\r", "\n").split("\n")]
    return lines


def _line_error(fault: Exception, line: str, lineno: int, keyword: str) -> LineError:
    """Turn a reader's fault (or a ValueError from a number conversion) into a LineError."""
    if isinstance(fault, LineFault):
        token, cls, message = fault.token, fault.cls, fault.message
    else:
        token, cls, message = None, NumberError, "a value is not a number of the required kind"
        for m in _TOKEN.finditer(line, len(keyword) + 1):
            try:
                float(m.group())
            except ValueError:
                token, message = m.group(), "not a number"
                break
    column = None
    if token is not None:
        found = line.find(token, len(keyword))
        column = found + 1 if found >= 0 else None
    return cls(
        f"{keyword}: {message}", line=lineno, column=column, text=token or line, kind=keyword
    )


def _parse(data: bytes, strict: bool) -> tuple[Fields, list[LineError]]:
    lines = _decode(data)
    out: Fields = {}
    order: list[str] = []
    unknown: list[UnknownLine] = []
    issues: list[LineError] = []
    readers = READERS
    for lineno, line in enumerate(lines, 1):
        keyword, sep, rest = line.partition(" ")
        reader = readers.get(keyword) if sep else None
        if reader is None:
            if not line:
                continue
            unknown.append(UnknownLine(keyword, line))
            order.append("")
            continue
        try:
            reader(rest, out)
        except (LineFault, ValueError) as fault:
            error = _line_error(fault, line, lineno, keyword)
            if strict:
                raise error from None
            issues.append(error)
            continue
        order.append(keyword)
    if unknown:
        out["unknown_lines"] = tuple(unknown)
    out["line_order"] = tuple(order)
    return out, issues


def parse_datagram(data: bytes) -> Frame:
    """Parse one datagram strictly, like the official SDK: any malformed line rejects it.

    Raises :class:`~protocol.errors.DatagramError` (empty, ≥ 64 KiB, non-ASCII, no ``fr``) or
    :class:`~protocol.errors.LineError` (with line, column and offending text).
    """
    out, _ = _parse(data, strict=True)
    if "frame" not in out:
        raise MissingFrameCounterError("datagram has no 'fr' line", kind="datagram")
    return new_frame(out)


def parse_datagram_lenient(data: bytes) -> ParseResult:
    """Parse one datagram for the live service: never raises :class:`ProtocolError`.

    A malformed line is reported as an :class:`Issue` and skipped; the other lines still make
    the frame. The frame is ``None`` only when the datagram as a whole is bad (then the single
    issue has kind ``"datagram"``) or its ``fr`` line is missing or malformed.
    """
    try:
        out, errors = _parse(data, strict=False)
    except DatagramError as exc:
        return ParseResult(None, (_issue(exc, ""),))
    issues = [_issue(e, e.text or "") for e in errors]
    if "frame" not in out:
        missing = MissingFrameCounterError("datagram has no valid 'fr' line", kind="datagram")
        return ParseResult(None, (*issues, _issue(missing, "")))
    return ParseResult(new_frame(out), tuple(issues))


def _issue(error: ProtocolError, text: str) -> Issue:
    return Issue(
        kind=error.kind or "datagram",
        line=error.line,
        text=text,
        reason=error.reason,
        message=str(error),
        column=error.column,
    )


def padded_bodies(frame: Frame) -> tuple[Body, ...]:
    """The SDK's body vector: tracked bodies at their id, the rest with quality -1.

    Its length is ``6dcal`` minus the old-format Flysticks and Measurement Tools when
    ``6dcal`` is present, else ``max(id) + 1``; a tracked body beyond that length is dropped,
    as in the SDK.
    """
    size = max((b.id + 1 for b in frame.bodies), default=0)
    if frame.calibrated_bodies is not None:
        size = frame.calibrated_bodies
        if frame.calibrated_flysticks is None:
            size -= len(frame.flysticks)
        if frame.calibrated_measurement_tools is None:
            size -= len(frame.measurement_tools)
    zero: Mat3 = (ZERO3, ZERO3, ZERO3)
    slots = [Body(i, -1.0, ZERO3, zero) for i in range(max(size, 0))]
    for body in frame.bodies:
        if body.id < len(slots):
            slots[body.id] = body
    return tuple(slots)
