"""A stateful, I/O-free receiver: datagrams in, events and counters out, never an exception.

Theory of operation
-------------------
The I/O layer calls :meth:`Receiver.feed` with every datagram it reads (and, optionally, the
time it read it). The receiver parses leniently and compares the frame counter with the newest
one accepted so far (modulo 2**32, since ``fr`` is an unsigned 32-bit counter):

* one ahead: :class:`FrameReceived`;
* further ahead (up to ``max_gap``): :class:`FramesMissed` with the count, then
  :class:`FrameReceived`;
* equal: :class:`DuplicateFrame` (not delivered again);
* a little behind (up to ``reorder_window``): :class:`FrameReordered` (not delivered: the
  newest frame wins, and that one was already delivered; it was also counted missed when the
  gap was seen);
* anything else (far ahead or far behind, e.g. the controller restarted its counter):
  :class:`FrameCounterReset`, then :class:`FrameReceived`, and counting starts over.

A datagram that is no frame at all gives :class:`DatagramRejected` with its reason; malformed
lines inside an otherwise good frame give one :class:`LineRejected` each, before the frame's
event. Every event is counted in :attr:`Receiver.stats`.

:meth:`Receiver.skip` is for a caller that is behind (a newer datagram is already waiting) and
will not track this one anyway: only the ``fr`` counter is read (:func:`peek_frame_counter`), so
the sequence stays right (the next frame is not counted missed), and the datagram is reported as
:class:`FrameSkipped`; whether the rest of it was valid is not known.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from protocol.frames import Frame
from protocol.parser import Issue, parse_datagram_lenient

__all__ = [
    "DatagramRejected",
    "DuplicateFrame",
    "Event",
    "FrameCounterReset",
    "FrameReceived",
    "FrameReordered",
    "FrameSkipped",
    "FramesMissed",
    "LineRejected",
    "Receiver",
    "ReceiverStats",
    "peek_frame_counter",
]

_MOD = 1 << 32
#: Distinct unknown line keywords counted by name; any further ones count as ``"other"``, so a
#: source that sends odd lines cannot grow the stats (and the service's memory) without bound.
MAX_UNKNOWN_KINDS = 64


@dataclass(frozen=True, slots=True)
class FrameReceived:
    """A new frame, in order. ``received``: the time passed to ``feed`` (s) or ``None``;
    ``issues``: malformed lines that were skipped."""

    frame: Frame
    received: float | None = None
    issues: tuple[Issue, ...] = ()


@dataclass(frozen=True, slots=True)
class DatagramRejected:
    """A datagram that is no frame; ``reason`` is the :class:`~protocol.errors.ProtocolError`
    reason (``empty``, ``too_large``, ``non_ascii``, ``no_frame_counter``)."""

    reason: str
    issues: tuple[Issue, ...]
    size: int
    received: float | None = None


@dataclass(frozen=True, slots=True)
class LineRejected:
    """One malformed line of a datagram whose other lines were kept."""

    issue: Issue
    frame: int | None = None


@dataclass(frozen=True, slots=True)
class FramesMissed:
    """``count`` frame numbers between ``after`` and ``before`` never arrived (so far)."""

    after: int
    before: int
    count: int


@dataclass(frozen=True, slots=True)
class DuplicateFrame:
    """A frame number that was already accepted (not delivered again)."""

    frame: Frame


@dataclass(frozen=True, slots=True)
class FrameReordered:
    """A frame older than the newest accepted one (``latest``); not delivered."""

    frame: Frame
    latest: int


@dataclass(frozen=True, slots=True)
class FrameCounterReset:
    """The counter jumped from ``previous`` to ``frame`` too far to be gaps or reordering."""

    previous: int
    frame: int


@dataclass(frozen=True, slots=True)
class FrameSkipped:
    """A datagram passed to :meth:`Receiver.skip`: not parsed; ``frame`` is its counter, or
    ``None`` when it has no readable ``fr`` line. ``size`` in bytes; ``now`` as given."""

    frame: int | None
    size: int
    now: float | None


Event = (
    FrameReceived
    | FrameSkipped
    | DatagramRejected
    | LineRejected
    | FramesMissed
    | DuplicateFrame
    | FrameReordered
    | FrameCounterReset
)


@dataclass(slots=True)
class ReceiverStats:
    """Running counters; ``rejected`` by reason, ``lines_invalid`` and ``unknown_lines`` by
    line type (``unknown_lines``: the first :data:`MAX_UNKNOWN_KINDS` keywords by name, the
    rest as ``"other"``)."""

    datagrams: int = 0
    frames: int = 0
    missed: int = 0
    duplicates: int = 0
    reordered: int = 0
    resets: int = 0
    skipped: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    lines_invalid: Counter[str] = field(default_factory=Counter)
    unknown_lines: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, int | dict[str, int]]:
        """A plain snapshot, e.g. for metrics or logs."""
        return {
            "datagrams": self.datagrams,
            "frames": self.frames,
            "missed": self.missed,
            "duplicates": self.duplicates,
            "reordered": self.reordered,
            "resets": self.resets,
            "skipped": self.skipped,
            "rejected": dict(self.rejected),
            "lines_invalid": dict(self.lines_invalid),
            "unknown_lines": dict(self.unknown_lines),
        }


class Receiver:
    """Turns datagrams into :data:`Event` lists; see the module docstring.

    ``reorder_window``: how far behind the newest frame a frame may arrive and still count as
    reordered (frames); ``max_gap``: the largest forward jump counted as missed frames.
    """

    def __init__(self, *, reorder_window: int = 64, max_gap: int = 100_000) -> None:
        self.reorder_window = reorder_window
        self.max_gap = max_gap
        self.stats = ReceiverStats()
        self.latest: int | None = None

    def feed(self, data: bytes, now: float | None = None) -> list[Event]:
        """Parse one datagram; ``now`` is its receipt time in s (any clock), or ``None``."""
        self.stats.datagrams += 1
        result = parse_datagram_lenient(data)
        frame = result.frame
        if frame is None:
            reason = result.issues[-1].reason
            self.stats.rejected[reason] += 1
            return [DatagramRejected(reason, result.issues, len(data), now)]
        events: list[Event] = []
        for issue in result.issues:
            self.stats.lines_invalid[issue.kind] += 1
            events.append(LineRejected(issue, frame.frame))
        unknown = self.stats.unknown_lines
        for line in frame.unknown_lines:
            known = line.keyword in unknown or len(unknown) < MAX_UNKNOWN_KINDS
            unknown[line.keyword if known else "other"] += 1
        sequence, deliver = self._sequence(frame)
        events.extend(sequence)
        if deliver:
            self.stats.frames += 1
            events.append(FrameReceived(frame, now, result.issues))
        return events

    def skip(self, data: bytes, now: float | None = None) -> list[Event]:
        """Count one datagram without parsing it: sequence events (a duplicate or reordered
        counter is reported as such), else :class:`FrameSkipped`."""
        self.stats.datagrams += 1
        counter = peek_frame_counter(data)
        if counter is not None:
            sequence, fresh = self._sequence(Frame(frame=counter))
            if not fresh:
                return sequence
        else:
            sequence = []
        self.stats.skipped += 1
        sequence.append(FrameSkipped(counter, len(data), now))
        return sequence

    def _sequence(self, frame: Frame) -> tuple[list[Event], bool]:
        """Classify ``frame.frame`` against the newest accepted counter and update it.

        Returns the sequence events and whether the frame is to be delivered.
        """
        previous, current = self.latest, frame.frame
        if previous is None:
            self.latest = current
            return [], True
        ahead = (current - previous) % _MOD
        if ahead == 0:
            self.stats.duplicates += 1
            return [DuplicateFrame(frame)], False
        if _MOD - ahead <= self.reorder_window:
            self.stats.reordered += 1
            return [FrameReordered(frame, previous)], False
        self.latest = current
        if ahead == 1:
            return [], True
        if ahead - 1 <= self.max_gap:
            self.stats.missed += ahead - 1
            return [FramesMissed(previous, current, ahead - 1)], True
        self.stats.resets += 1
        return [FrameCounterReset(previous, current)], True


def peek_frame_counter(data: bytes) -> int | None:
    """The counter of the ``fr`` line (the first one, at the start or after a newline), read
    without parsing anything else; ``None`` when there is none or it is not an unsigned 32-bit
    integer."""
    start = 0 if data.startswith(b"fr ") else data.find(b"\nfr ") + 1
    if start == 0 and not data.startswith(b"fr "):
        return None
    end = data.find(b"\n", start)
    fields = data[start : len(data) if end < 0 else end].split()
    if len(fields) != 2 or not fields[1].isdigit():
        return None
    value = int(fields[1])
    return value if value < _MOD else None
