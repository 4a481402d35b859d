"""protocol.recording: streaming .dtrack reader/writer, timing helper, truth sidecar."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import Frame, Marker, format_frame, parse_datagram
from protocol.errors import RecordingError, TruthFormatError
from protocol.recording import (
    MAX_PENDING,
    RecordingWriter,
    TruthFrame,
    TruthWriter,
    datagram_timing,
    iter_datagrams,
    iter_truth,
)


def datagrams(n: int) -> list[bytes]:
    markers = tuple(Marker(i, 1.0, (i * 1.5, -2.0, 3.0)) for i in range(1, 19))
    return [format_frame(Frame(frame=i, timestamp=i / 100, markers=markers)) for i in range(n)]


def test_write_and_stream_back_a_large_recording(tmp_path: Path) -> None:
    path = tmp_path / "walk.dtrack"
    data = datagrams(3000)  # ~2.5 MB
    with RecordingWriter(path) as w:
        for d in data:
            w.write(d)
    assert w.count == 3000
    assert w.bytes_written == path.stat().st_size == sum(map(len, data))
    out = iter_datagrams(path)
    assert next(out) == data[0]  # streaming: the first datagram before the rest is read
    assert [data[0], *out] == data


@pytest.mark.parametrize("chunk", [1, 2, 3, 5, 64, 1000])
def test_datagrams_split_across_chunk_boundaries(tmp_path: Path, chunk: int) -> None:
    path = tmp_path / "x.dtrack"
    data = [b"fr 1\r\n3d 0\r\n", b"fr 2\n6d 0\n", b"fr 3\r\n\0", b"fr 4\r\nts 1.0\r\n"]
    path.write_bytes(b"".join(data))
    assert list(iter_datagrams(path, chunk_size=chunk)) == data


def test_writer_terminates_a_last_line_without_newline(tmp_path: Path) -> None:
    path = tmp_path / "x.dtrack"
    with RecordingWriter(path) as w:
        w.write(b"fr 1\r\n3d 0")
        w.write(b"fr 2")
        w.flush()
    assert [parse_datagram(d).frame for d in iter_datagrams(path)] == [1, 2]


def test_writer_refuses_what_would_not_split_back(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "x.dtrack") as w:
        with pytest.raises(RecordingError):
            w.write(b"3d 0\r\n")
        with pytest.raises(RecordingError):
            w.write(b"fr 1\r\nfr 2\r\n")


def test_reader_errors(tmp_path: Path) -> None:
    empty = tmp_path / "empty.dtrack"
    empty.write_bytes(b"")
    assert list(iter_datagrams(empty)) == []
    wrong = tmp_path / "wrong.dtrack"
    for junk in (b"C3D not a recording", b"fx 1\r\n", b"f"):
        wrong.write_bytes(junk)
        with pytest.raises(RecordingError, match="not a DTrack recording"):
            list(iter_datagrams(wrong, chunk_size=1))
    huge = tmp_path / "huge.dtrack"
    huge.write_bytes(b"fr 1\r\n" + b"x" * (MAX_PENDING + 10))
    with pytest.raises(RecordingError, match="no datagram start"):
        list(iter_datagrams(huge))


@pytest.mark.parametrize(
    ("datagram", "timing"),
    [
        (b"fr 12\r\nts 30331.359222\r\n3d 0\r\n", (12, 30331.359222)),
        (b"fr 1234\r\nts2 1700000000 123456 2345\r\n", (1234, 80000.123456)),
        (b"fr 3\r\n6d 0\r\n", (3, None)),
        (b"fr x\r\nts bad\r\n", (None, None)),
        (b"ts2 1\r\n", (None, None)),
    ],
)
def test_datagram_timing(datagram: bytes, timing: tuple[int | None, float | None]) -> None:
    assert datagram_timing(datagram) == timing


def test_truth_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "walk.truth.jsonl"
    truths = [
        TruthFrame(1, {7: "head", 9: "l_wrist"}, (31,)),
        TruthFrame(2, {}, ()),
        TruthFrame(3, {7: "head"}, (), {7: "body-1"}),
    ]
    with TruthWriter(path) as w:
        for t in truths:
            w.write(t)
    assert w.count == 3
    first = path.read_text().splitlines()[0]
    assert first == '{"frame":1,"labels":{"7":"head","9":"l_wrist"},"ghosts":[31]}'
    assert list(iter_truth(path)) == truths


def test_truth_accepts_design_md_subject_key_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "t.truth.jsonl"
    path.write_text('\n{"frame": 4, "labels": {"2": "head"}, "subject": {"2": "body-3"}}\n')
    assert list(iter_truth(path)) == [TruthFrame(4, {2: "head"}, (), {2: "body-3"})]


@pytest.mark.parametrize(
    "line",
    [
        "not json",
        "[1, 2]",
        '{"labels": {}}',
        '{"frame": -1, "labels": {}}',
        '{"frame": true, "labels": {}}',
        '{"frame": 1, "labels": []}',
        '{"frame": 1, "labels": {"x": "head"}}',
        '{"frame": 1, "labels": {"1": 5}}',
        '{"frame": 1, "labels": {}, "ghosts": 3}',
        '{"frame": 1, "labels": {}, "ghosts": ["a"]}',
    ],
)
def test_bad_truth_lines_name_their_line(tmp_path: Path, line: str) -> None:
    path = tmp_path / "t.truth.jsonl"
    path.write_text('{"frame": 0, "labels": {}}\n' + line + "\n")
    with pytest.raises(TruthFormatError) as info:
        list(iter_truth(path))
    assert info.value.line == 2


@given(
    st.builds(
        TruthFrame,
        st.integers(0, 2**32),
        st.dictionaries(st.integers(0, 10**6), st.text(max_size=8), max_size=5),
        st.lists(st.integers(0, 10**6), max_size=5).map(tuple),
        st.none() | st.dictionaries(st.integers(0, 10**6), st.text(max_size=8), max_size=5),
    )
)
@settings(deadline=None)  # timing varies on a shared machine
def test_truth_json_round_trip(truth: TruthFrame) -> None:
    assert TruthFrame.from_json(truth.to_json()) == truth
