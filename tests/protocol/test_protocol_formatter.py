"""protocol.formatter, tested both ways against the parser (and the fuzz contract)."""

from __future__ import annotations

import contextlib
import dataclasses

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from protocol import (
    Body,
    Flystick,
    Frame,
    Marker,
    MeasurementTool,
    ProtocolError,
    SystemStatus,
    Ts2,
    UnknownLine,
    format_frame,
    parse_datagram,
    parse_datagram_lenient,
)
from tests.strategies import frames, typical_frames

EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
# Whole frames are big to draw; under coverage that trips Hypothesis' speed checks.
BIG = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@given(frames(), st.randoms(use_true_random=False))
@BIG
def test_round_trips_both_ways(frame: Frame, rnd: object) -> None:
    data = format_frame(frame)
    assert parse_datagram(data) == frame
    # format(parse(b)) == b for DTrack-formatted bytes, whatever the order of the lines
    lines = data.split(b"\r\n")[:-1]
    rnd.shuffle(lines)  # type: ignore[attr-defined]
    shuffled = b"".join(line + b"\r\n" for line in lines)
    assert format_frame(parse_datagram(shuffled)) == shuffled


@given(typical_frames())
@BIG
def test_typical_frames_round_trip(frame: Frame) -> None:
    data = format_frame(frame)
    assert parse_datagram(data) == frame
    assert format_frame(parse_datagram(data)) == data


@given(st.binary(max_size=300))
@example(b"fr 1\r\n6d 1 [0 1")
@example(b"fr 1\r\n3d 1 [1 1e999][nan inf -inf]")
@settings(deadline=None)  # timing varies on a shared machine
def test_fuzz_arbitrary_bytes_give_a_frame_or_a_protocol_error(data: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        assert isinstance(parse_datagram(data), Frame)
    result = parse_datagram_lenient(data)  # never raises
    assert result.frame is not None or result.issues


_ALPHABET = b"fr 3d6dcalst2gmjiov[]0123456789.-e \r\n\0"


@given(st.lists(st.sampled_from([bytes([c]) for c in _ALPHABET]), max_size=200).map(b"".join))
@settings(deadline=None)  # timing varies on a shared machine
def test_fuzz_protocol_shaped_bytes(data: bytes) -> None:
    try:
        frame = parse_datagram(b"fr 1\r\n" + data)
    except ProtocolError:
        return
    assert isinstance(frame, Frame)


def test_wire_format_of_a_typical_frame() -> None:
    frame = Frame(
        frame=12,
        timestamp=1.5,
        bodies=(Body(1, 1.0, (1.0, -2.0, 3.25), EYE, (0.0, 90.0, -45.5)),),
        markers=(Marker(3, 0.5, (1.0, 2.0, 3.0)), Marker(4, 1.0, (-1.0, 0.0, 0.0))),
    )
    assert format_frame(frame) == (
        b"fr 12\r\n"
        b"ts 1.500000\r\n"
        b"6d 1 [1 1.000][1.000 -2.000 3.250 0.0000 90.0000 -45.5000]"
        b"[1.000000 0.000000 0.000000 0.000000 1.000000 0.000000 0.000000 0.000000 1.000000]\r\n"
        b"3d 2 [3 0.500][1.000 2.000 3.000] [4 1.000][-1.000 0.000 0.000]\r\n"
    )


def test_rotation_is_written_column_wise() -> None:
    rot = ((0.1, 0.4, 0.7), (0.2, 0.5, 0.8), (0.3, 0.6, 0.9))
    data = format_frame(Frame(frame=1, bodies=(Body(0, 1.0, (0.0, 0.0, 0.0), rot),)))
    assert (
        b"[0.100000 0.200000 0.300000 0.400000 0.500000 0.600000 0.700000 0.800000 0.900000]"
        in data
    )


def test_minimal_frame_has_6d_and_3d_lines() -> None:
    assert format_frame(Frame(frame=0)) == b"fr 0\r\n6d 0\r\n3d 0\r\n"


def test_ts2_wins_over_timestamp_and_missing_values_have_defaults() -> None:
    ts2 = Ts2(1700000000, 5, 6)
    data = format_frame(Frame(frame=1, timestamp=3.0, ts2=ts2))
    assert b"ts2 1700000000 5 6\r\n" in data
    assert b"ts " not in data


def test_line_order_is_followed_and_missing_data_appended() -> None:
    markers = (Marker(1, 1.0, (0.0, 0.0, 0.0)),)
    bodies = (Body(0, 1.0, (0.0, 0.0, 0.0), EYE),)
    frame = Frame(
        frame=1,
        timestamp=2.0,
        bodies=bodies,
        markers=markers,
        calibrated_bodies=2,
        unknown_lines=(UnknownLine("a", "a 1"), UnknownLine("b", "b 2")),
        line_order=("3d", "fr", ""),
    )
    lines = format_frame(frame).split(b"\r\n")
    assert [line.split(b" ")[0] for line in lines[:-1]] == [
        b"3d",
        b"fr",
        b"a",
        b"ts",
        b"6dcal",
        b"6d",
        b"b",
    ]


def test_line_order_with_more_unknown_slots_than_lines() -> None:
    frame = Frame(frame=1, line_order=("fr", "", ""), unknown_lines=(UnknownLine("a", "a 1"),))
    assert format_frame(frame) == b"fr 1\r\na 1\r\n"


def test_line_order_with_lines_without_data_writes_defaults() -> None:
    order = ("fr", "ts", "ts2", "6dcal", "glcal", "st", "6df2", "6dmt2", "6dmtr", "6dj")
    data = format_frame(Frame(frame=1, line_order=order))
    assert data == (
        b"fr 1\r\nts -1.000000\r\nts2 0 0 0\r\n6dcal 0\r\nglcal 0\r\nst 0\r\n"
        b"6df2 0 0\r\n6dmt2 0 0\r\n6dmtr 0 0\r\n6dj 0 0\r\n"
    )


def test_old_and_new_formats_chosen_by_calibrated_counts() -> None:
    stick = Flystick(0, 1.0, (0.0, 0.0, 0.0), EYE, (True,) * 8, (0.0, 0.0))
    tool = MeasurementTool(0, 1.0, (0.0, 0.0, 0.0), EYE, (False, True, False, False))
    old = format_frame(Frame(frame=1, flysticks=(stick,), measurement_tools=(tool,)))
    assert b"\r\n6df 1 [0 1.000 255]" in old
    assert b"\r\n6dmt 1 [0 1.000 2]" in old
    new = format_frame(
        Frame(
            frame=1,
            flysticks=(stick,),
            calibrated_flysticks=1,
            measurement_tools=(tool,),
            calibrated_measurement_tools=1,
        )
    )
    assert b"\r\n6df2 1 1 [0 1.000 8 2]" in new
    assert b"[255 0.00 0.00]" in new
    assert b"\r\n6dmt2 1 1 [0 1.000 4 0.000]" in new
    assert b"[2][0.000e+00 0.000e+00 0.000e+00 0.000e+00 0.000e+00 0.000e+00]" in new


def test_6df2_and_6dmt2_counts_without_calibrated_value_from_line_order() -> None:
    stick = Flystick(0, 1.0, (0.0, 0.0, 0.0), EYE)
    frame = Frame(frame=1, flysticks=(stick,), line_order=("fr", "6df2"))
    assert b"6df2 1 1 [0 1.000 0 0]" in format_frame(frame)
    tool = MeasurementTool(0, 1.0, (0.0, 0.0, 0.0), EYE)
    frame = Frame(frame=1, measurement_tools=(tool,), line_order=("fr", "6dmt2"))
    assert b"6dmt2 1 1 [0 1.000 0 0.000]" in format_frame(frame)


def test_many_buttons_use_several_masks() -> None:
    buttons = tuple(j in (0, 33) for j in range(40))
    stick = Flystick(0, 1.0, (0.0, 0.0, 0.0), EYE, buttons, ())
    data = format_frame(Frame(frame=1, flysticks=(stick,), calibrated_flysticks=1))
    assert b"[1 2]" in data


def test_status_groups() -> None:
    status = SystemStatus(4, 1, 2, groups=1)
    assert b"\r\nst 1 [0 3][4 1 2]\r\n" in format_frame(Frame(frame=1, status=status))


def test_replacing_a_field_keeps_data_on_a_parsed_frame() -> None:
    parsed = parse_datagram(b"fr 1\r\nts 2.000000\r\n")
    frame = dataclasses.replace(parsed, markers=(Marker(1, 1.0, (0.0, 0.0, 0.0)),))
    assert format_frame(frame) == b"fr 1\r\nts 2.000000\r\n3d 1 [1 1.000][0.000 0.000 0.000]\r\n"
