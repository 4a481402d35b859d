"""``somtrack replay`` / ``somtrack convert`` from the command line: output and usage errors."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest

from protocol import parse_datagram
from protocol.recording import iter_datagrams, iter_truth
from replay.synth import SCENARIOS
from service.cli import main


def test_list_names_every_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "--list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == [f"synth:{n}" for n in SCENARIOS]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["replay"], "give a SOURCE"),
        (["replay", "synth:moonwalk"], "unknown scenario 'moonwalk'"),
        (["replay", "nothing.dtrack"], "nothing.dtrack: no such file"),
        (["replay", "notes.txt"], "is not a source"),
        (["replay", "synth:walk", "--to", "localhost"], "--to must be HOST:PORT"),
        (["replay", "synth:walk", "--to", "h:70000"], "--to must be HOST:PORT"),
        (["replay", "synth:walk", "--rate", "-5"], "--rate must be > 0"),
        (["replay", "synth:walk", "--speed", "0"], "--speed must be > 0"),
        (["replay", "synth:walk", "--faults", "loss=1.5"], "probability must be in"),
        (["replay", "synth:walk", "--faults", "drop=0.1"], "KIND one of"),
        (["replay", "synth:walk", "--command-port", "99999"], "--command-port must be in"),
        (
            [
                *("replay", "synth:walk", "--to", "no-such-host.invalid:5000"),
                *("--command-port", "0", "--sender-port", "0"),
            ],
            "cannot resolve the host",
        ),
        (["convert", "synth:walk", "x.dtrack"], "give --duration"),
        (["convert", "synth:walk", "x.txt", "--duration", "1"], "OUT must end in .dtrack"),
    ],
)
def test_bad_arguments_give_one_clear_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert message in err
    assert err.startswith(f"somtrack {argv[0]}: error: ")


def test_busy_command_port_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        argv = ["replay", "synth:walk", "--command-port", str(port), "--sender-port", "0"]
        assert main([*argv, "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "cannot bind" in err
    assert "pass 0 for any free port" in err


def test_replay_streams_to_the_target(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(15)
    got: list[bytes] = []

    def receive() -> None:
        while len(got) < 60:
            got.append(rx.recv(65536))

    thread = threading.Thread(target=receive)
    thread.start()
    truth = tmp_path / "t.truth.jsonl"
    argv = ["replay", "synth:two-people", "--to", f"127.0.0.1:{rx.getsockname()[1]}"]
    argv += ["--duration", "1", "--speed", "4", "--command-port", "0", "--sender-port", "0"]
    assert main([*argv, "--truth", str(truth), "--seed", "3"]) == 0
    thread.join(15)
    rx.close()
    frames = [parse_datagram(d) for d in got]
    assert [f.frame for f in frames] == list(range(1, 61))
    assert all(len(f.bodies) == 2 and len(f.markers) == 36 for f in frames)
    truths = list(iter_truth(truth))
    assert len(truths) == 60
    assert set(truths[0].subjects.values()) == {"body-0", "body-1"}  # type: ignore[union-attr]
    captured = capsys.readouterr()
    assert "streaming to 127.0.0.1:" in captured.out
    assert "frames 60, sent 60" in captured.err


def test_convert_synth_to_a_recording(tmp_path: Path) -> None:
    out = tmp_path / "s.dtrack"
    assert main(["convert", "synth:ghosts", str(out), "--duration", "2", "--rate", "120"]) == 0
    frames = [parse_datagram(d) for d in iter_datagrams(out)]
    assert len(frames) == 240
    assert frames[-1].timestamp - frames[0].timestamp == pytest.approx(239 / 120, abs=1e-5)
