"""protocol.receiver: counting gaps, duplicates, reordering and bad input, never raising."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import (
    DatagramRejected,
    DuplicateFrame,
    Frame,
    FrameCounterReset,
    FrameReceived,
    FrameReordered,
    FrameSkipped,
    FramesMissed,
    LineRejected,
    Receiver,
    format_frame,
    peek_frame_counter,
)


def dg(n: int, extra: bytes = b"") -> bytes:
    return format_frame(Frame(frame=n)) + extra


def kinds(events: list[object]) -> list[str]:
    return [type(e).__name__ for e in events]


def test_in_order_frames_are_received_with_their_time() -> None:
    rx = Receiver()
    (event,) = rx.feed(dg(10), now=5.0)
    assert isinstance(event, FrameReceived)
    assert event.frame.frame == 10
    assert event.received == 5.0
    assert kinds(rx.feed(dg(11))) == ["FrameReceived"]
    assert rx.stats.frames == 2
    assert rx.latest == 11


def test_gap_is_counted_as_missed_frames() -> None:
    rx = Receiver()
    rx.feed(dg(1))
    missed, received = rx.feed(dg(5))
    assert missed == FramesMissed(after=1, before=5, count=3)
    assert isinstance(received, FrameReceived)
    assert rx.stats.missed == 3


def test_duplicate_and_reordered_frames_are_not_delivered() -> None:
    rx = Receiver(reorder_window=8)
    rx.feed(dg(1))
    rx.feed(dg(4))
    (dup,) = rx.feed(dg(4))
    assert isinstance(dup, DuplicateFrame)
    (late,) = rx.feed(dg(2))
    assert isinstance(late, FrameReordered)
    assert late.latest == 4
    assert (rx.stats.duplicates, rx.stats.reordered, rx.stats.frames) == (1, 1, 2)


def test_counter_wraps_at_32_bits() -> None:
    rx = Receiver()
    rx.feed(dg(0xFFFFFFFF))
    assert kinds(rx.feed(dg(0))) == ["FrameReceived"]
    assert kinds(rx.feed(dg(2))) == ["FramesMissed", "FrameReceived"]


def test_far_jumps_reset_the_counter_both_ways() -> None:
    rx = Receiver(reorder_window=4, max_gap=100)
    rx.feed(dg(1000))
    reset, received = rx.feed(dg(10))
    assert reset == FrameCounterReset(previous=1000, frame=10)
    assert isinstance(received, FrameReceived)
    assert kinds(rx.feed(dg(500))) == ["FrameCounterReset", "FrameReceived"]
    assert rx.stats.resets == 2
    assert rx.stats.missed == 0


def test_bad_datagrams_become_events() -> None:
    rx = Receiver()
    (event,) = rx.feed(b"", now=1.0)
    assert isinstance(event, DatagramRejected)
    assert (event.reason, event.size, event.received) == ("empty", 0, 1.0)
    (event,) = rx.feed(b"\xff" * 10)
    assert isinstance(event, DatagramRejected)
    assert event.reason == "non_ascii"
    assert rx.stats.rejected == {"empty": 1, "non_ascii": 1}
    assert rx.stats.datagrams == 2


def test_bad_lines_are_reported_and_the_frame_still_delivered() -> None:
    rx = Receiver()
    events = rx.feed(dg(3, b"3d 1 [1 1.0][1 2]\r\nfoo bar\r\n"))
    assert kinds(events) == ["LineRejected", "FrameReceived"]
    bad = events[0]
    assert isinstance(bad, LineRejected)
    assert (bad.issue.kind, bad.frame) == ("3d", 3)
    received = events[1]
    assert isinstance(received, FrameReceived)
    assert received.issues == (bad.issue,)
    snapshot = rx.stats.as_dict()
    assert snapshot["lines_invalid"] == {"3d": 1}
    assert snapshot["unknown_lines"] == {"foo": 1}
    assert snapshot["frames"] == 1


@given(st.lists(st.binary(max_size=80) | st.integers(0, 50).map(dg), max_size=30))
@settings(deadline=None)  # timing varies on a shared machine
def test_feed_never_raises_and_counts_every_datagram(stream: list[bytes]) -> None:
    rx = Receiver()
    for data in stream:
        assert all(e is not None for e in rx.feed(data))
    s = rx.stats
    assert s.datagrams == len(stream)
    assert s.datagrams == s.frames + s.duplicates + s.reordered + sum(s.rejected.values())


def test_skipped_datagrams_keep_the_sequence_without_being_parsed() -> None:
    rx = Receiver()
    rx.feed(dg(1))
    skipped = rx.skip(dg(2, b"3d 1 [1 1.0][garbage\r\n"), now=2.5)  # the bad line is not seen
    assert skipped == [FrameSkipped(2, len(dg(2, b"3d 1 [1 1.0][garbage\r\n")), 2.5)]
    assert kinds(rx.feed(dg(3))) == ["FrameReceived"]  # not counted missed: 2 came
    assert kinds(rx.skip(dg(3))) == ["DuplicateFrame"]
    assert kinds(rx.skip(dg(2))) == ["FrameReordered"]
    assert kinds(rx.skip(dg(6))) == ["FramesMissed", "FrameSkipped"]
    assert rx.latest == 6
    s = rx.stats
    assert (s.datagrams, s.frames, s.skipped, s.duplicates, s.reordered, s.missed) == (
        6,
        2,
        2,
        1,
        1,
        2,
    )
    assert s.lines_invalid == {}
    assert rx.stats.as_dict()["skipped"] == 2


def test_a_skipped_datagram_without_a_counter_is_still_counted() -> None:
    rx = Receiver()
    rx.feed(dg(1))
    assert rx.skip(b"junk") == [FrameSkipped(None, 4, None)]
    assert (rx.latest, rx.stats.skipped, rx.stats.datagrams) == (1, 1, 2)


def test_peek_frame_counter() -> None:
    assert peek_frame_counter(b"fr 7\r\n6d 0\r\n") == 7
    assert peek_frame_counter(b"fr 4294967295") == 4294967295  # no newline at the end
    assert peek_frame_counter(b"ts 1.0\nfr 12\n") == 12  # not the first line
    for bad in (
        b"",
        b"junk",
        b"fr\r\n",
        b"fr x\r\n",
        b"fr -1\r\n",
        b"fr 1 2\r\n",
        b"fr 4294967296\r\n",
        b"ts 1.0\r\n3d 0\r\n",
        b"xfr 3\r\n",
    ):
        assert peek_frame_counter(bad) is None, bad


@given(st.integers(0, (1 << 32) - 1), st.binary(max_size=40))
def test_peek_agrees_with_the_parser(counter: int, tail: bytes) -> None:
    data = dg(counter) + tail
    parsed = Receiver().feed(data)
    frames = [e.frame.frame for e in parsed if isinstance(e, FrameReceived)]
    if frames:
        assert peek_frame_counter(data) == frames[0]
