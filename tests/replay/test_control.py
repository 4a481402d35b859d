"""The emulated controller's command logic, sans-I/O."""

from __future__ import annotations

import pytest

from protocol.commands import ErrorReply, OkReply, ParameterReply, parse_reply
from replay.control import Controller


def _ask(c: Controller, text: str, peer: str = "10.0.0.7"):
    reply = c.handle(text, peer)
    data = reply.encode()
    assert data.endswith(b"\0")
    assert len(data) < 200
    assert parse_reply(data[:-1].decode()) == reply  # the client's codec reads it back
    return reply


def test_output_channels() -> None:
    c = Controller(channels={"ch01": ("127.0.0.1", 5000)})
    assert isinstance(_ask(c, "dtrack2 set output net ch02 udp my_ip 6000"), OkReply)
    assert c.destinations() == [("127.0.0.1", 5000), ("10.0.0.7", 6000)]
    assert isinstance(_ask(c, "dtrack2 set output net ch1 udp my_ip none"), OkReply)
    assert c.destinations() == [("10.0.0.7", 6000)]
    reply = _ask(c, "dtrack2 get output net ch01")
    assert isinstance(reply, ParameterReply)
    assert reply.value_for("output net ch01") == "udp none"
    assert isinstance(_ask(c, "dtrack2 set output active ch02 all yes"), OkReply)
    for bad, code in (
        ("dtrack2 set output net ch02 udp my_ip 70000", 3),
        ("dtrack2 set output net chX udp my_ip 5000", 2),
        ("dtrack2 set output net ch02 tcp my_ip 5000", 3),
        ("dtrack2 set camera exposure 5", 2),
        ("dtrack2 get output net ch500", 2),
    ):
        reply = _ask(c, bad)
        assert isinstance(reply, ErrorReply), bad
        assert reply.code == code, bad


def test_tracking_state_and_messages() -> None:
    changes: list[bool] = []
    c = Controller()
    c.on_change = lambda: changes.append(c.tracking)
    assert _ask(c, "dtrack2 get status active").value_for("status active") == "none"  # type: ignore[union-attr]
    _ask(c, "dtrack2 tracking start")
    _ask(c, "dtrack2 tracking start")  # already running: still ok (see module docstring)
    assert _ask(c, "dtrack2 get status  active").value_for("status active") == "mea"  # type: ignore[union-attr]
    assert changes == [True]
    assert isinstance(_ask(c, "dtrack2 init"), OkReply)
    assert isinstance(_ask(c, "dtrack2 system shutdown"), OkReply)
    assert c.shutdown_requested
    assert not c.tracking
    texts = [_ask(c, "dtrack2 getmsg") for _ in range(3)]
    assert [getattr(t, "message", None) for t in texts] == [
        "tracking started",
        "tracking stopped",
        None,
    ]
    assert isinstance(_ask(c, "hello"), ErrorReply)


@pytest.mark.parametrize(
    ("data", "tracking"),
    [
        (b"dtrack 10 3\0", True),
        (b"dtrack 31\0", True),
        (b"dtrack 32\0", False),
        (b"dtrack 10 0\0", False),
    ],
)
def test_dtrack1_commands(data: bytes, tracking: bool) -> None:
    c = Controller(tracking=not tracking)
    assert c.handle_dtrack1(data) is not None
    assert c.tracking is tracking


def test_dtrack1_rejects_other_datagrams() -> None:
    c = Controller()
    assert c.handle_dtrack1(b"dtrack 99\0") is None
    assert c.handle_dtrack1(b"\xff\xfe") is None
    assert not c.tracking
