"""open_source on recordings: pacing by ts/ts2 across midnight, loops, odd datagrams, errors."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from protocol import Frame, Ts2, format_frame, parse_datagram
from protocol.recording import RecordingWriter
from replay.sources import SourceError, open_source


def _record(path: Path, frames: list[Frame], extra: bytes | None = None) -> Path:
    with RecordingWriter(path) as w:
        for k, f in enumerate(frames):
            w.write(format_frame(f))
            if extra is not None and k == 1:
                w.write(extra)
    return path


def test_ts_unwraps_at_midnight_and_rate_comes_from_spacing(tmp_path: Path) -> None:
    stamps = [86399.98, 86399.99, 0.0, 0.01, 0.02]
    frames = [Frame(frame=10 + k, timestamp=ts) for k, ts in enumerate(stamps)]
    src = open_source(str(_record(tmp_path / "m.dtrack", frames)))
    assert src.rate == pytest.approx(100.0, rel=1e-3)
    times = [i.timestamp for i in src]
    assert times == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04], abs=1e-6)


def test_fixed_rate_overrides_timestamps(tmp_path: Path) -> None:
    frames = [Frame(frame=k, timestamp=100.0 + 0.5 * k) for k in range(4)]
    src = open_source(str(_record(tmp_path / "r.dtrack", frames)), rate=20.0)
    assert [i.timestamp for i in src] == pytest.approx([0.0, 0.05, 0.1, 0.15])


def test_loop_shifts_ts2_and_frame_counter(tmp_path: Path) -> None:
    frames = [
        Frame(frame=5 + k, ts2=Ts2(1_700_000_000, 990_000 + 5_000 * k, 100)) for k in range(3)
    ]
    frames = [
        Frame(frame=f.frame, timestamp=f.ts2.seconds_since_midnight, ts2=f.ts2) for f in frames
    ]  # type: ignore[union-attr]
    src = open_source(str(_record(tmp_path / "t.dtrack", frames)), loop=True)
    items = [i for _, i in zip(range(7), src, strict=False)]
    assert [i.frame.frame for i in items] == [5, 6, 7, 8, 9, 10, 11]
    parsed = [parse_datagram(i.datagram) for i in items]
    secs = [p.ts2.sec + p.ts2.usec / 1e6 for p in parsed]  # type: ignore[union-attr]
    diffs = [b - a for a, b in itertools.pairwise(secs)]
    assert diffs == pytest.approx([0.005] * 6, abs=2e-6)  # one stream, across both seams
    assert parsed[4].ts2.latency_usec == 100  # type: ignore[union-attr]


def test_non_frames_in_a_recording_are_skipped(tmp_path: Path) -> None:
    frames = [Frame(frame=k, timestamp=float(k) / 60) for k in range(3)]
    path = _record(tmp_path / "j.dtrack", frames, extra=b"fr x\r\n")
    src = open_source(str(path))
    assert [i.frame.frame for i in src] == [0, 1, 2]
    assert src.skipped == 1  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("spec", "kwargs", "match"),
    [
        ("x.dtrack", {}, "no such file"),
        ("x.bvh", {}, "is not a source"),
        ("synth:walk", {"rate": 0.0}, "rate must be a positive"),
        ("synth:walk", {"duration": -1.0}, "duration must be >= 0"),
        ("synth:walk", {"place": "left"}, "place must be"),
    ],
)
def test_open_source_errors(spec: str, kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(SourceError, match=match):
        open_source(spec, **kwargs)  # type: ignore[arg-type]


def test_place_is_refused_for_recordings(tmp_path: Path) -> None:
    path = _record(tmp_path / "p.dtrack", [Frame(frame=1, timestamp=1.0)])
    with pytest.raises(SourceError, match="--place works with C3D"):
        open_source(str(path), place="random")
