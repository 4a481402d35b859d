"""protocol.parser: one test per line type, line handling, malformed input (strict + lenient)."""

from __future__ import annotations

import pytest

from protocol import (
    BlockError,
    CountError,
    DatagramTooLargeError,
    EmptyDatagramError,
    IdError,
    LineError,
    MissingFrameCounterError,
    NonAsciiError,
    NumberError,
    ProtocolError,
    padded_bodies,
    parse_datagram,
    parse_datagram_lenient,
)
from protocol.frames import Frame, Ts2, UnknownLine

ROT_WIRE = "0.1 0.2 0.3 0.4 0.5 0.6 0.7 0.8 0.9"
# column-wise on the wire → R[i][j] row i, column j
ROT = ((0.1, 0.4, 0.7), (0.2, 0.5, 0.8), (0.3, 0.6, 0.9))
EYE = "1 0 0 0 1 0 0 0 1"


def parse(*lines: str) -> Frame:
    return parse_datagram(("\r\n".join(("fr 7", *lines)) + "\r\n").encode())


# --- one test per line type ---------------------------------------------------------------------


def test_fr() -> None:
    assert parse_datagram(b"fr 4294967295\r\n").frame == 0xFFFFFFFF


def test_ts() -> None:
    frame = parse("ts 30331.359222")
    assert frame.timestamp == 30331.359222
    assert frame.ts2 is None


def test_ts2_maps_to_seconds_since_midnight() -> None:
    frame = parse("ts2 1700000000 123456 2345")
    assert frame.ts2 == Ts2(1700000000, 123456, 2345)
    assert frame.timestamp == pytest.approx(80000.123456)


def test_no_timestamp_is_none() -> None:
    assert parse().timestamp is None


def test_6dcal() -> None:
    assert parse("6dcal 3").calibrated_bodies == 3


def test_6d_body_rotation_is_converted_from_column_wise() -> None:
    frame = parse(f"6d 1 [45 0.500][-5.026 695.186 763.716 -7.7879 -10.9331 -3.3467][{ROT_WIRE}]")
    (body,) = frame.bodies
    assert body.id == 45
    assert body.quality == 0.5
    assert body.position == (-5.026, 695.186, 763.716)
    assert body.angles == (-7.7879, -10.9331, -3.3467)
    assert body.rotation == ROT
    assert body.rotation[1][0] == 0.2  # row 1, column 0 is wire value b1


def test_6d_position_block_without_angles() -> None:
    (body,) = parse(f"6d 1 [0 1.000][1 2 3][{EYE}]").bodies
    assert body.angles == (0.0, 0.0, 0.0)


def test_6d_zero_bodies_and_extra_values_ignored() -> None:
    assert parse("6d 0").bodies == ()
    (body,) = parse(f"6d 1 [0 1.0 99][1 2 3 4 5 6 7][{EYE} 5]").bodies
    assert body.position == (1.0, 2.0, 3.0)


def test_6dcov_upper_triangle_and_full_matrix() -> None:
    values = " ".join(str(float(v)) for v in range(21))
    (cov,) = parse(f"6dcov 1 [0 1.0 2.0 3.0][{values}]").covariances
    assert cov.id == 0
    assert cov.reference == (1.0, 2.0, 3.0)
    assert cov.upper == tuple(float(v) for v in range(21))
    m = cov.matrix
    assert m[0] == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    assert m[1][1] == 6.0
    assert m[5][0] == 5.0
    assert m[5][5] == 20.0


def test_6df_old_flystick_buttons_and_hat() -> None:
    frame = parse(f"6df 1 [0 1.000 33][1 2 3 10 20 30][{EYE}]")
    (stick,) = frame.flysticks
    assert stick.buttons == (True, False, False, False, False, True, False, False)
    assert stick.joystick == (-1.0, 0.0)
    assert stick.angles == (10.0, 20.0, 30.0)
    assert frame.calibrated_flysticks is None


@pytest.mark.parametrize(
    ("mask", "joystick"),
    [
        (0x20, (-1.0, 0.0)),
        (0x80, (1.0, 0.0)),
        (0x10, (0.0, -1.0)),
        (0x40, (0.0, 1.0)),
        (0, (0.0, 0.0)),
    ],
)
def test_6df_hat_switch_mapping(mask: int, joystick: tuple[float, float]) -> None:
    (stick,) = parse(f"6df 1 [0 1.000 {mask}][1 2 3][{EYE}]").flysticks
    assert stick.joystick == joystick
    assert stick.angles is None


def test_6df2_flystick() -> None:
    frame = parse(
        "6df2 2 1 [0 -1.000 8 3][0.000 0.000 0.000][0 0 0 0 0 0 0 0 0][129 0.50 -1.00 0.25]"
    )
    (stick,) = frame.flysticks
    assert frame.calibrated_flysticks == 2
    assert stick.quality == -1.0
    assert stick.buttons == (True, False, False, False, False, False, False, True)
    assert stick.joystick == (0.5, -1.0, 0.25)


def test_6df2_without_buttons_or_joystick() -> None:
    (stick,) = parse(f"6df2 1 1 [0 1.000 0 0][1 2 3][{EYE}][]").flysticks
    assert stick.buttons == ()
    assert stick.joystick == ()


def test_6dmt_old_measurement_tool() -> None:
    frame = parse(f"6dmt 1 [0 1.000 5][1 2 3][{EYE}]")
    (tool,) = frame.measurement_tools
    assert tool.buttons == (True, False, True, False)
    assert tool.radius is None
    assert tool.covariance is None
    assert frame.calibrated_measurement_tools is None


def test_6dmt2_measurement_tool() -> None:
    frame = parse(f"6dmt2 3 1 [0 1.000 2 2.500][1 2 3][{EYE}][2][1.0e-01 2.0e-02 3.0e-03 4 5 6]")
    (tool,) = frame.measurement_tools
    assert frame.calibrated_measurement_tools == 3
    assert tool.buttons == (False, True)
    assert tool.radius == 2.5
    assert tool.covariance == (0.1, 0.02, 0.003, 4.0, 5.0, 6.0)


def test_6dmt2_clamps_buttons_like_the_sdk() -> None:
    (tool,) = parse(f"6dmt2 1 1 [0 1.000 40 1.0][1 2 3][{EYE}][3][0 0 0 0 0 0]").measurement_tools
    assert len(tool.buttons) == 16
    assert tool.buttons[:3] == (True, True, False)


def test_6dmtr_reference() -> None:
    frame = parse(f"6dmtr 2 1 [1 1.000][2463.430 -106.744 874.478][{ROT_WIRE}]")
    (ref,) = frame.measurement_references
    assert frame.calibrated_measurement_references == 2
    assert ref.id == 1
    assert ref.rotation == ROT


def test_glcal_and_gl_hand_with_fingers() -> None:
    finger = f"[1 2 3][{ROT_WIRE}][8.0 30.0 20.0 25.0 15.0 40.0]"
    frame = parse("glcal 2", f"gl 1 [1 0.800 1 2][10 20 30][{EYE}]{finger}{finger}")
    assert frame.calibrated_hands == 2
    (hand,) = frame.hands
    assert (hand.id, hand.quality, hand.side) == (1, 0.8, 1)
    assert len(hand.fingers) == 2
    f = hand.fingers[0]
    assert f.position == (1.0, 2.0, 3.0)
    assert f.rotation == ROT
    assert (f.tip_radius, f.outer_length, f.outer_middle_angle) == (8.0, 30.0, 20.0)
    assert (f.middle_length, f.middle_inner_angle, f.inner_length) == (25.0, 15.0, 40.0)


def test_6dj_human_model() -> None:
    joint = f"[3 1.000][1 2 3 4 5 6][{ROT_WIRE}]"
    frame = parse(f"6dj 2 1 [1 2]{joint}{joint}")
    assert frame.calibrated_humans == 2
    (human,) = frame.humans
    assert human.id == 1
    assert len(human.joints) == 2
    j = human.joints[0]
    assert (j.id, j.quality, j.position, j.angles) == (3, 1.0, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    assert j.rotation == ROT


def test_6di_inertial_body() -> None:
    (body,) = parse(f"6di 1 [2 1 0.250][1 2 3][{EYE}]").inertial_bodies
    assert (body.id, body.state, body.error) == (2, 1, 0.25)


def test_3d_markers() -> None:
    frame = parse("3d 2 [7 1.000][1.000 2.000 3.000] [9 0.500][4.0 5.0 6.0]")
    assert [(m.id, m.quality, m.position) for m in frame.markers] == [
        (7, 1.0, (1.0, 2.0, 3.0)),
        (9, 0.5, (4.0, 5.0, 6.0)),
    ]


def test_st_system_status() -> None:
    status = parse("st 3 [0 3][4 1 2] [1 5][1 2 3 4 5] [2 2 4][0 10 8 9][1 12 12 10]").status
    assert status is not None
    assert (status.cameras, status.tracked_bodies, status.tracked_markers) == (4, 1, 2)
    assert (status.camera_errors, status.camera_warnings) == (1, 2)
    assert (status.other_errors, status.other_warnings, status.infos) == (3, 4, 5)
    assert [
        (c.id, c.reflections, c.reflections_used, c.max_intensity) for c in status.camera_status
    ] == [
        (0, 10, 8, 9),
        (1, 12, 12, 10),
    ]
    assert status.groups == 3


def test_st_partial_and_future_groups() -> None:
    one = parse("st 1 [0 3][4 1 2]").status
    assert one is not None
    assert (one.cameras, one.groups, one.camera_status) == (4, 1, ())
    future = parse("st 4 [0 3][4 1 2] [1 5][0 0 0 0 0] [2 0 4] [3 1][7]").status
    assert future is not None
    assert future.groups == 3


def test_unknown_lines_are_kept_in_order() -> None:
    frame = parse("xyz some future data", "6d 0", "fr", " indented")
    assert frame.unknown_lines == (
        UnknownLine("xyz", "xyz some future data"),
        UnknownLine("fr", "fr"),  # a keyword needs its space, as in the SDK
        UnknownLine("", " indented"),
    )
    assert frame.line_order == ("fr", "", "6d", "", "")


# --- line separators and datagram ends ----------------------------------------------------------


@pytest.mark.parametrize(
    "data",
    [
        b"fr 1\r\n3d 1 [1 1.0][1 2 3]\r\n",
        b"fr 1\n3d 1 [1 1.0][1 2 3]\n",
        b"fr 1\r3d 1 [1 1.0][1 2 3]",
        b"fr 1\r\n3d 1 [1 1.0][1 2 3]",
        b"fr 1\r\n3d 1 [1 1.0][1 2 3]\r\n\0",
        b"fr 1\r\n\r\n\n3d 1 [1 1.0][1 2 3]\r\n\0junk after the NUL \xff",
    ],
)
def test_line_ends_nul_and_missing_final_newline(data: bytes) -> None:
    frame = parse_datagram(data)
    assert frame.frame == 1
    assert len(frame.markers) == 1


def test_later_line_of_same_type_wins_like_the_sdk() -> None:
    assert parse("3d 1 [1 1.0][1 2 3]", "3d 0").markers == ()


def test_line_numbers_count_physical_lines() -> None:
    with pytest.raises(LineError) as info:
        parse_datagram(b"fr 1\r\n\r\nts x\r\n")
    assert info.value.line == 3


# --- padding like the SDK -----------------------------------------------------------------------


def test_padded_bodies_follow_6dcal_minus_old_format_items() -> None:
    frame = parse(
        "6dcal 4",
        f"6d 1 [0 1.0][1 2 3][{EYE}]",
        f"6df 1 [0 1.000 0][1 2 3][{EYE}]",
    )
    padded = padded_bodies(frame)
    assert [b.quality for b in padded] == [1.0, -1.0, -1.0]
    assert padded[2].id == 2


def test_padded_bodies_without_6dcal_and_truncation() -> None:
    assert [b.id for b in padded_bodies(parse(f"6d 1 [2 1.0][1 2 3][{EYE}]"))] == [0, 1, 2]
    assert padded_bodies(parse("6dcal 1", f"6d 1 [2 1.0][1 2 3][{EYE}]")) == (
        padded_bodies(parse("6dcal 1"))
    )
    tools = parse("6dcal 1", f"6dmt 2 [0 1.0 0][1 2 3][{EYE}] [1 1.0 0][1 2 3][{EYE}]")
    assert padded_bodies(tools) == ()
    new_format = parse("6dcal 1", f"6dmt2 1 1 [0 1.0 0 0][1 2 3][{EYE}][][0 0 0 0 0 0]")
    assert len(padded_bodies(new_format)) == 1


# --- malformed input: strict raises, lenient reports and keeps the good lines --------------------

MALFORMED = [
    # (id, datagram, error, kind)
    ("truncated block", f"fr 1\r\n6d 1 [0 1.0][1 2 3][{EYE}", CountError, "6d"),
    ("short block", "fr 1\r\n3d 1 [1 1.0][1 2]", BlockError, "3d"),
    ("count too large", "fr 1\r\n3d 3 [1 1.0][1 2 3]", CountError, "3d"),
    ("missing count", "fr 1\r\n3d [1 1.0][1 2 3]", CountError, "3d"),
    ("negative count", "fr 1\r\n3d -1", CountError, "3d"),
    ("huge count", "fr 1\r\n3d 99999999999", CountError, "3d"),
    ("endless count", "fr 1\r\n3d " + "9" * 5000, NumberError, "3d"),
    ("non-number", "fr 1\r\n3d 1 [1 1.0][1 x 3]", NumberError, "3d"),
    ("float id", "fr 1\r\n3d 1 [1.5 1.0][1 2 3]", NumberError, "3d"),
    ("bad ts", "fr 1\r\nts noon", NumberError, "ts"),
    ("bad ts2", "fr 1\r\nts2 1 2", CountError, "ts2"),
    ("negative ts2", "fr 1\r\nts2 -1 2 3", NumberError, "ts2"),
    ("6df id order", f"fr 1\r\n6df 1 [1 1.0 0][1 2 3][{EYE}]", IdError, "6df"),
    ("6df2 too many buttons", f"fr 1\r\n6df2 1 1 [0 1.0 17 0][1 2 3][{EYE}][0]", IdError, "6df2"),
    ("6df2 too many joys", f"fr 1\r\n6df2 1 1 [0 1.0 1 9][1 2 3][{EYE}][0]", IdError, "6df2"),
    ("6df2 listed > cal", f"fr 1\r\n6df2 0 1 [0 1.0 0 0][1 2 3][{EYE}][]", CountError, "6df2"),
    ("6df2 short ctl", f"fr 1\r\n6df2 1 1 [0 1.0 1 2][1 2 3][{EYE}][1 0.5]", BlockError, "6df2"),
    ("6dmt id order", f"fr 1\r\n6dmt 1 [3 1.0 0][1 2 3][{EYE}]", IdError, "6dmt"),
    ("6dmtr id range", f"fr 1\r\n6dmtr 1 1 [1 1.0][1 2 3][{EYE}]", IdError, "6dmtr"),
    ("gl fingers", f"fr 1\r\ngl 1 [0 1.0 1 6][1 2 3][{EYE}]", IdError, "gl"),
    ("gl short", f"fr 1\r\ngl 1 [0 1.0 1 1][1 2 3][{EYE}][1 2 3]", CountError, "gl"),
    ("gl two hands short", f"fr 1\r\ngl 2 [0 1.0 1 1][1 2 3][{EYE}]", CountError, "gl"),
    ("6dj id range", "fr 1\r\n6dj 1 1 [1 0]", IdError, "6dj"),
    ("6dj joints", "fr 1\r\n6dj 1 1 [0 201]", IdError, "6dj"),
    ("6dj short", "fr 1\r\n6dj 1 1 [0 1][0 1.0][1 2 3 4 5 6]", CountError, "6dj"),
    ("6dj no humans", "fr 1\r\n6dj 2 2 [0 0]", CountError, "6dj"),
    ("6dj angles", f"fr 1\r\n6dj 1 1 [0 1][0 1.0][1 2 3][{EYE}]", BlockError, "6dj"),
    ("st group order", "fr 1\r\nst 1 [1 5][0 0 0 0 0]", IdError, "st"),
    ("st nval", "fr 1\r\nst 1 [0 2][4 1 2]", BlockError, "st"),
    ("st short", "fr 1\r\nst 2 [0 3][4 1 2]", CountError, "st"),
    ("st cameras", "fr 1\r\nst 3 [0 3][4 1 2] [1 5][0 0 0 0 0] [2 2 4][0 1 1 1]", CountError, "st"),
    ("bad 6dcal", "fr 1\r\n6dcal many", NumberError, "6dcal"),
    ("bad glcal", "fr 1\r\nglcal ", CountError, "glcal"),
    ("bad 6dcov", "fr 1\r\n6dcov 1 [0 1 2 3][1 2 3]", BlockError, "6dcov"),
    ("bad 6di", f"fr 1\r\n6di 1 [0 1][1 2 3][{EYE}]", BlockError, "6di"),
    ("rotation short", "fr 1\r\n6d 1 [0 1.0][1 2 3][1 0 0]", BlockError, "6d"),
]


@pytest.mark.parametrize(
    ("data", "error", "kind"), [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED]
)
def test_malformed_line_strict_and_lenient(data: str, error: type[LineError], kind: str) -> None:
    datagram = (data + "\r\n3d 1 [5 1.0][1 2 3]\r\n").encode()
    with pytest.raises(error) as info:
        parse_datagram(datagram)
    assert info.value.kind == kind
    assert info.value.line == 2
    assert info.value.text
    result = parse_datagram_lenient(datagram)
    assert result.frame is not None
    assert result.frame.frame == 1
    assert [(i.kind, i.line, i.reason) for i in result.issues] == [(kind, 2, error.reason)]
    assert not result.ok
    if kind != "3d":  # the good 3d line after the bad one is kept
        assert [m.id for m in result.frame.markers] == [5]


def test_stray_bracket_inside_a_block_is_rejected_like_the_sdk() -> None:
    # The SDK's block runs from "[" to the next "]"; "0.[00" then fails its conversion.
    # (Found by a differential run against the SDK: taking the inner "[" as the block start
    # accepted this with other values.)
    with pytest.raises(NumberError):
        parse("3d 2 [1 1.0][0.[00 0.0 0.0] [2 1.0][1 2 3]")
    with pytest.raises(NumberError):
        parse("3d 1 [1 1.0][[5 1.0 2.0 3.0]")


def test_error_carries_column_of_offending_token() -> None:
    with pytest.raises(NumberError) as info:
        parse_datagram(b"fr 1\r\n3d 1 [1 1.0][1 x 3]")
    assert info.value.column == 16
    assert info.value.text == "x"
    assert "line 2, column 16" in str(info.value)


DATAGRAM_ERRORS = [
    ("empty", b"", EmptyDatagramError),
    ("only line breaks", b"\r\n\r\n", EmptyDatagramError),
    ("only NUL", b"\0fr 1\r\n", EmptyDatagramError),
    ("64 KiB of junk", b"x" * 65536, DatagramTooLargeError),
    ("non-ASCII", "fr 1\r\n3d 0 ü\r\n".encode(), NonAsciiError),
    ("no fr", b"3d 0\r\n", MissingFrameCounterError),
    ("firewall hello", b"fw4dtsdkc\0", MissingFrameCounterError),
]


@pytest.mark.parametrize(
    ("data", "error"), [d[1:] for d in DATAGRAM_ERRORS], ids=[d[0] for d in DATAGRAM_ERRORS]
)
def test_bad_datagram_strict_and_lenient(data: bytes, error: type[ProtocolError]) -> None:
    with pytest.raises(error):
        parse_datagram(data)
    result = parse_datagram_lenient(data)
    assert result.frame is None
    assert result.issues[-1].kind == "datagram"
    assert result.issues[-1].reason == error.reason


def test_largest_accepted_datagram() -> None:
    data = b"fr 1\r\n" + b"x" * (65535 - 6)
    assert len(parse_datagram(data).unknown_lines) == 1


def test_lenient_bad_fr_line_gives_no_frame_but_keeps_both_issues() -> None:
    result = parse_datagram_lenient(b"fr x\r\n3d 1 [1 1.0][1 2]\r\n")
    assert result.frame is None
    assert [i.kind for i in result.issues] == ["fr", "3d", "datagram"]


def test_lenient_good_datagram_has_no_issues() -> None:
    result = parse_datagram_lenient(b"fr 1\r\n3d 0\r\n")
    assert result.ok
    assert result.frame == Frame(frame=1)


def test_fr_out_of_range() -> None:
    with pytest.raises(NumberError):
        parse_datagram(b"fr 4294967296\r\n")


# --- the fast paths agree with the plain block-by-block readers ---------------------------------


def test_layout_mismatch_with_the_right_token_count_takes_the_general_path() -> None:
    with pytest.raises(BlockError):
        parse("3d 2 [1 2 3][4 5] [6 7][8 9 10]")
    with pytest.raises(CountError):
        parse(f"6d 1 [70000 1.0][1 2 3 4 5 6][{EYE}]")
    with pytest.raises(CountError):
        parse(f"6d 1 [-1 1.0][1 2 3 4 5 6][{EYE}]")
    # p2-style items without a space between them still take the fast path
    assert len(parse("3d 2 [1 1.0][1 2 3][2 1.0][4 5 6]").markers) == 2
