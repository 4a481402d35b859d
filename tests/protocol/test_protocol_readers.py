"""protocol.readers and protocol.builders: the fast paths agree with the plain ones."""

from __future__ import annotations

from hypothesis import given, settings

from protocol import Body, Frame, Marker, format_frame, readers
from protocol.builders import new_body, new_frame, new_markers
from tests.strategies import typical_frames

EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@given(typical_frames(n_bodies=3, n_markers=12))
@settings(max_examples=40, deadline=None)
def test_fast_readers_match_the_block_readers(frame: Frame) -> None:
    for line in format_frame(frame).decode().split("\r\n"):
        keyword, _, rest = line.partition(" ")
        if keyword in ("3d", "6d"):
            fast: dict[str, object] = {}
            slow: dict[str, object] = {}
            readers.READERS[keyword](rest, fast)
            getattr(readers, f"_read_{keyword}_blocks")(rest, slow)
            assert fast == slow
            assert fast[{"3d": "markers", "6d": "bodies"}[keyword]]


def test_builders_equal_the_constructors() -> None:
    markers = new_markers([3, 4], [1.0, 0.5], [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)])
    assert markers == (Marker(3, 1.0, (1.0, 2.0, 3.0)), Marker(4, 0.5, (4.0, 5.0, 6.0)))
    assert hash(markers[0]) == hash(Marker(3, 1.0, (1.0, 2.0, 3.0)))
    body = new_body(1, 1.0, (0.0, 0.0, 0.0), EYE, (1.0, 2.0, 3.0))
    assert body == Body(1, 1.0, (0.0, 0.0, 0.0), EYE, (1.0, 2.0, 3.0))
    frame = new_frame({"frame": 7, "markers": markers})
    assert frame == Frame(frame=7, markers=markers)
    assert repr(frame) == repr(Frame(frame=7, markers=markers))
