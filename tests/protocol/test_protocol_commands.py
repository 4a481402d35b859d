"""protocol.commands: the DTrack2 TCP codec (both directions), DTrack1 UDP, firewall hello."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.commands import (
    FIREWALL_HELLO,
    MAX_MESSAGE,
    DTrack1Command,
    ErrorReply,
    GetCommand,
    GetMessageCommand,
    InitCommand,
    MessageDecoder,
    MessageReply,
    OkReply,
    OtherReply,
    ParameterReply,
    SetCommand,
    ShutdownCommand,
    TrackingCommand,
    UnknownCommand,
    decode_message,
    dtrack1_start,
    dtrack1_stop,
    encode_message,
    is_firewall_hello,
    match_parameter,
    parse_command,
    parse_dtrack1_command,
    parse_reply,
)
from protocol.errors import CommandError, CommandTooLongError, MalformedReplyError, ProtocolError


def test_commands_on_the_wire() -> None:
    assert TrackingCommand(True).encode() == b"dtrack2 tracking start\0"
    assert TrackingCommand(False).encode() == b"dtrack2 tracking stop\0"
    assert GetCommand("system access").encode() == b"dtrack2 get system access\0"
    assert SetCommand("output", "net", "ch01 udp my_ip 5000").encode() == (
        b"dtrack2 set output net ch01 udp my_ip 5000\0"
    )
    assert GetMessageCommand().encode() == b"dtrack2 getmsg\0"
    assert ShutdownCommand().encode() == b"dtrack2 system shutdown\0"
    assert InitCommand().encode() == b"dtrack2 init\0"
    assert UnknownCommand("dtrack2 frobnicate").encode() == b"dtrack2 frobnicate\0"


@pytest.mark.parametrize(
    "command",
    [
        TrackingCommand(True),
        TrackingCommand(False),
        GetCommand("status active"),
        SetCommand("output", "active", "ch04 all yes"),
        GetMessageCommand(),
        ShutdownCommand(),
        InitCommand(),
        UnknownCommand("dtrack2 get"),
        UnknownCommand("dtrack2 set a b"),
    ],
)
def test_parse_command_inverts_encode(command: object) -> None:
    data = command.encode()  # type: ignore[attr-defined]
    assert parse_command(decode_message(data)) == command


def test_parse_command_tolerates_repeated_spaces_and_rejects_other_prefixes() -> None:
    assert parse_command("dtrack2  tracking   start") == TrackingCommand(True)
    assert SetCommand("a", "b", "c").parameter == "a b"
    with pytest.raises(MalformedReplyError):
        parse_command("dtrack 10 3")


@pytest.mark.parametrize(
    "reply",
    [
        OkReply(),
        ErrorReply(7, "tracking already running"),
        ErrorReply(-3, ""),
        ParameterReply.answer("system access", "full"),
        MessageReply("dtrack2", "error", 123, 0x1F, "camera 1 lost"),
        OtherReply("dtrack2 nomsg"),
    ],
)
def test_parse_reply_inverts_encode(reply: object) -> None:
    data = reply.encode()  # type: ignore[attr-defined]
    assert data.endswith(b"\0")
    assert parse_reply(decode_message(data)) == reply


def test_reply_texts() -> None:
    assert ErrorReply(5, "no").encode() == b'dtrack2 err 5 "no"\0'
    assert MessageReply("cam", "warning", 9, 255, "hot").text == (
        'dtrack2 msg cam warning 9 0xff "hot"'
    )
    assert ParameterReply.answer("config active_config", '"my config"').text == (
        'dtrack2 set config active_config "my config"'
    )


@pytest.mark.parametrize(
    "text", ["dtrack2 err x", "dtrack2 err 5 no quotes", 'dtrack2 msg a b c 0x1 "t"', "dtrack2 msg"]
)
def test_malformed_err_and_msg_replies(text: str) -> None:
    if text == "dtrack2 msg":  # no trailing space: just another reply
        assert parse_reply(text) == OtherReply(text)
        return
    with pytest.raises(MalformedReplyError):
        parse_reply(text)


@pytest.mark.parametrize(
    ("body", "parameter", "value"),
    [
        ("system access full", "system access", "full"),
        ("output net ch01 udp 5000", "output net ch1", "udp 5000"),
        ("output net ch1 udp 5000", "output net ch01", "udp 5000"),
        ("output   net  ch01    udp", "output net ch01", "udp"),
        ('config active_config "my config"', "config active_config", '"my config"'),
        ("output net ch10 x", "output net ch1", "0 x"),  # the SDK's loose match, faithfully
        ("x 100 y", "x 100", "y"),
        ("status active mea", "status 0", "active mea"),  # zeros are skipped, so "0" is empty
        ("status", "status active", None),
        ("a", "a 00", ""),
    ],
)
def test_get_answers_with_the_sdks_loose_parameter_comparison(
    body: str, parameter: str, value: str | None
) -> None:
    assert ParameterReply(body).value_for(parameter) == value


def test_match_parameter_offsets() -> None:
    assert match_parameter("a b  c", "a b") == 5
    assert match_parameter("ab", "ac") is None


def test_length_limit_includes_the_nul() -> None:
    assert len(encode_message("x" * (MAX_MESSAGE - 1))) == MAX_MESSAGE
    with pytest.raises(CommandTooLongError):
        encode_message("x" * MAX_MESSAGE)
    with pytest.raises(CommandTooLongError):
        decode_message(b"x" * MAX_MESSAGE + b"\0")
    with pytest.raises(CommandError):
        encode_message("a\0b")
    with pytest.raises(CommandError):
        encode_message("ü")
    with pytest.raises(CommandError):
        decode_message(b"a\0b\0")
    with pytest.raises(CommandError):
        decode_message(b"\xff\0")
    assert decode_message(b"dtrack2 ok") == "dtrack2 ok"


def test_stream_decoder_splits_and_reassembles() -> None:
    dec = MessageDecoder()
    assert dec.feed(b"dtrack2 ok\0dtrack2 err 1 ") == ["dtrack2 ok"]
    assert dec.pending == len(b"dtrack2 err 1 ")
    assert dec.feed(b'"x"\0') == ['dtrack2 err 1 "x"']
    assert dec.pending == 0
    assert dec.feed(b"") == []


@given(
    st.lists(st.sampled_from(["dtrack2 ok", "dtrack2 getmsg", "dtrack2 tracking start"])),
    st.integers(1, 7),
)
@settings(deadline=None)  # timing varies on a shared machine
def test_stream_decoder_any_split(messages: list[str], step: int) -> None:
    stream = b"".join(encode_message(m) for m in messages)
    dec = MessageDecoder()
    out: list[str] = []
    for i in range(0, len(stream), step):
        out += dec.feed(stream[i : i + step])
    assert out == messages


def test_stream_decoder_refuses_overlong_and_resynchronises() -> None:
    dec = MessageDecoder()
    with pytest.raises(CommandTooLongError):
        dec.feed(b"x" * MAX_MESSAGE)
    assert dec.pending == 0
    assert dec.feed(b"dtrack2 ok\0") == ["dtrack2 ok"]


def test_dtrack1_commands() -> None:
    assert [c.encode() for c in dtrack1_start()] == [b"dtrack 10 3\0", b"dtrack 31\0"]
    assert [c.encode() for c in dtrack1_stop()] == [b"dtrack 32\0", b"dtrack 10 0\0"]
    for data, command in [
        (b"dtrack 10 1\0", DTrack1Command(10, 1)),
        (b"dtrack 33 25\0", DTrack1Command(33, 25)),
        (b"dtrack 31", DTrack1Command(31)),
    ]:
        assert parse_dtrack1_command(data) == command
        assert parse_dtrack1_command(command.encode()) == command


@pytest.mark.parametrize(
    "data",
    [
        b"dtrack 10 2\0",
        b"dtrack 31 1\0",
        b"dtrack 33\0",
        b"dtrack\0",
        b"dtrack2 31\0",
        b"dtrack x\0",
    ],
)
def test_bad_dtrack1_commands(data: bytes) -> None:
    with pytest.raises(CommandError):
        parse_dtrack1_command(data)


def test_firewall_hello() -> None:
    assert FIREWALL_HELLO == b"fw4dtsdkc\0"
    assert is_firewall_hello(FIREWALL_HELLO)
    assert is_firewall_hello(b"fw4dtsdkc")
    assert not is_firewall_hello(b"fr 1\r\n")


@given(st.binary(max_size=250))
@settings(deadline=None)  # timing varies on a shared machine
def test_decoding_arbitrary_bytes_raises_only_protocol_errors(data: bytes) -> None:
    for parse in (parse_reply, parse_command):
        with contextlib.suppress(ProtocolError):
            parse(decode_message(data))
    with contextlib.suppress(ProtocolError):
        parse_dtrack1_command(data)
    with contextlib.suppress(ProtocolError):
        MessageDecoder().feed(data)
