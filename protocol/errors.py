"""The one exception tree of :mod:`protocol`.

Anything the parser, formatter, command codec or recording reader raises other than a
:class:`ProtocolError` is a bug.

.. code-block:: text

    ProtocolError                    every error below; .line .column .text .reason .kind
    ├── DatagramError                the datagram as a whole cannot be a frame
    │   ├── EmptyDatagramError           reason "empty"
    │   ├── DatagramTooLargeError        reason "too_large"   (≥ 64 KiB)
    │   ├── NonAsciiError                reason "non_ascii"
    │   └── MissingFrameCounterError     reason "no_frame_counter" (no ``fr`` line)
    ├── LineError                    one line is malformed (.kind is its keyword)
    │   ├── NumberError                  reason "bad_number"  not a number / out of range
    │   ├── BlockError                   reason "bad_block"   a block has too few values
    │   ├── CountError                   reason "bad_count"   count and blocks disagree
    │   └── IdError                      reason "bad_id"      ids out of order / range, limits
    ├── CommandError                 DTrack2 TCP / DTrack1 UDP command codec
    │   ├── CommandTooLongError          ≥ 200 bytes including the NUL
    │   └── MalformedReplyError          a reply or command that fits no known form
    └── RecordingError               ``.dtrack`` recordings and ``.truth.jsonl`` sidecars
        └── TruthFormatError             a sidecar line that is not a valid TruthFrame

``line`` is 1-based (the line of the datagram, or of the file), ``column`` 1-based within that
line, ``text`` the offending text (a token or the whole line).
"""

from __future__ import annotations

__all__ = [
    "BlockError",
    "CommandError",
    "CommandTooLongError",
    "CountError",
    "DatagramError",
    "DatagramTooLargeError",
    "EmptyDatagramError",
    "IdError",
    "LineError",
    "MalformedReplyError",
    "MissingFrameCounterError",
    "NonAsciiError",
    "NumberError",
    "ProtocolError",
    "RecordingError",
    "TruthFormatError",
]


class ProtocolError(Exception):
    """Base of every error in :mod:`protocol`.

    ``message``: what is wrong; ``line``/``column``: 1-based position or ``None``; ``text``: the
    offending text; ``kind``: the line type (``"6d"``, …) or ``"datagram"``; ``reason``: a short
    stable identifier for metrics labels (class attribute).
    """

    reason: str = "invalid"

    def __init__(
        self,
        message: str,
        *,
        line: int | None = None,
        column: int | None = None,
        text: str | None = None,
        kind: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.line = line
        self.column = column
        self.text = text
        self.kind = kind

    def __str__(self) -> str:
        where = []
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column is not None:
            where.append(f"column {self.column}")
        prefix = f"{', '.join(where)}: " if where else ""
        suffix = f" ({self.text!r})" if self.text is not None else ""
        return f"{prefix}{self.message}{suffix}"


class DatagramError(ProtocolError):
    """The datagram as a whole is not a DTrack frame."""

    reason = "malformed"


class EmptyDatagramError(DatagramError):
    """The datagram is empty (or only NULs / line breaks)."""

    reason = "empty"


class DatagramTooLargeError(DatagramError):
    """The datagram is 64 KiB or larger (no DTrack frame is; the SDK's limit is 32 KiB)."""

    reason = "too_large"


class NonAsciiError(DatagramError):
    """The datagram holds a byte outside 7-bit ASCII."""

    reason = "non_ascii"


class MissingFrameCounterError(DatagramError):
    """The datagram has no ``fr`` line."""

    reason = "no_frame_counter"


class LineError(ProtocolError):
    """One line of the datagram is malformed."""

    reason = "bad_line"


class NumberError(LineError):
    """A value is not a number of the required kind, or out of its range."""

    reason = "bad_number"


class BlockError(LineError):
    """A ``[...]`` block is missing or holds too few values."""

    reason = "bad_block"


class CountError(LineError):
    """A count disagrees with the blocks that follow (or is negative)."""

    reason = "bad_count"


class IdError(LineError):
    """An id is out of order or range, or a per-item limit (buttons, fingers) is exceeded."""

    reason = "bad_id"


class CommandError(ProtocolError):
    """A DTrack command or reply cannot be encoded or decoded."""

    reason = "bad_command"


class CommandTooLongError(CommandError):
    """A command or reply of 200 bytes or more including its NUL (``DTRACK2_PROT_MAXLEN``)."""

    reason = "too_long"


class MalformedReplyError(CommandError):
    """A message that fits none of the known command or reply forms."""

    reason = "malformed"


class RecordingError(ProtocolError):
    """A ``.dtrack`` recording or its ground-truth sidecar is malformed."""

    reason = "bad_recording"


class TruthFormatError(RecordingError):
    """A ``.truth.jsonl`` line is not a valid TruthFrame."""

    reason = "bad_truth"
