"""Conformance with the official DTrackSDK: the packets in ../shared/dtrack-golden/.

``pN.txt`` is the exact datagram, ``pN.expected.txt`` what the SDK's harness printed for it.
We print the same view from our Frame (through the SDK's padding semantics) and compare text.
"""

from __future__ import annotations

import pytest

from protocol import (
    Frame,
    ProtocolError,
    format_frame,
    padded_bodies,
    parse_datagram,
    parse_datagram_lenient,
)
from tests.conftest import shared_file

PACKETS = ["p1", "p2", "p3", "p4", "p5", "p6", "p7", "p8", "p9_golden"]


def _rot(r: tuple[tuple[float, ...], ...]) -> str:
    return " ".join(f"{r[i][j]:.6f}" for j in range(3) for i in range(3))


def _loc(p: tuple[float, ...]) -> str:
    return " ".join(f"{v:.3f}" for v in p)


def sdk_view(f: Frame) -> str:
    """Our frame printed the way the SDK harness prints its parse result."""
    ts2 = f.ts2
    ts = -1.0 if f.timestamp is None else f.timestamp
    sec, usec, lat = (ts2.sec, ts2.usec, ts2.latency_usec) if ts2 else (0, 0, 0)
    out = [f"ok=1 lastDataError=0 fr={f.frame} ts={ts:.6f} ts_sec={sec} ts_usec={usec} lat={lat}"]
    bodies = padded_bodies(f)
    out.append(f"nbody={len(bodies)}")
    out += [
        f" body {b.id} q={b.quality:.3f} loc={_loc(b.position)} rot={_rot(b.rotation)} "
        for b in bodies
    ]
    nfly = len(f.flysticks) if f.calibrated_flysticks is None else f.calibrated_flysticks
    out.append(f"nflystick={nfly}")
    out += [
        f" fs {s.id} q={s.quality:.3f} nbt={len(s.buttons)} njoy={len(s.joystick)}"
        f" bt={''.join('1' if b else '0' for b in s.buttons)}"
        f" joy={''.join(f'{j:.2f} ' for j in s.joystick)}"
        for s in f.flysticks
    ]
    # 6df2 sizes the SDK's vector to Ncal; entries not listed stay zero
    out += [" fs 0 q=0.000 nbt=0 njoy=0 bt= joy="] * (nfly - len(f.flysticks))
    nref = f.calibrated_measurement_references or 0
    hand_ids = max((h.id + 1 for h in f.hands), default=0)
    nhand = f.calibrated_hands if f.calibrated_hands is not None else hand_ids
    ninertial = max((b.id + 1 for b in f.inertial_bodies), default=0)
    out.append(
        f"nmeatool={len(f.measurement_tools)} nmearef={nref} nhand={nhand}"
        f" nhuman={f.calibrated_humans or 0} ninertial={ninertial} nmarker={len(f.markers)}"
        f" status={int(f.status is not None)}"
    )
    for t in f.measurement_tools:
        c = t.covariance or (0.0,) * 6
        out.append(
            f" mt {t.id} q={t.quality:.3f} nbt={len(t.buttons)} r={t.radius or 0.0:.3f}"
            f" loc={_loc(t.position)} cov00={c[0]:.4e} cov01={c[1]:.4e} cov22={c[5]:.4e}"
        )
    refs = {r.id: r for r in f.measurement_references}
    for i in range(nref):
        r = refs.get(i)
        q, loc = (r.quality, r.position) if r else (-1.0, (0.0, 0.0, 0.0))
        out.append(f" mr {i} q={q:.3f} loc={_loc(loc)}")
    hands = {h.id: h for h in f.hands}
    for i in range(nhand):
        h = hands.get(i)
        q, lr, nf = (h.quality, h.side, len(h.fingers)) if h else (-1.0, 0, 0)
        out.append(f" gl {i} q={q:.3f} lr={lr} nf={nf}")
    inertial = {b.id: b for b in f.inertial_bodies}
    for i in range(ninertial):
        b = inertial.get(i)
        st, err = (b.state, b.error) if b else (0, 0.0)
        out.append(f" 6di {i} st={st} err={err:.3f}")
    out += [f" 3d {m.id} q={m.quality:.3f} loc={_loc(m.position)}" for m in f.markers]
    if f.status is not None:
        s = f.status
        out.append(
            f" st ncam={s.cameras} nbod={s.tracked_bodies} nmark={s.tracked_markers}"
            f" camstat={len(s.camera_status)}"
        )
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("name", PACKETS)
def test_golden_packet_matches_sdk(name: str) -> None:
    data = shared_file("dtrack-golden", f"{name}.txt").read_bytes()
    expected = shared_file("dtrack-golden", f"{name}.expected.txt").read_text()
    if expected.startswith("ok=0"):
        with pytest.raises(ProtocolError):
            parse_datagram(data)
        result = parse_datagram_lenient(data)
        assert result.issues, "lenient mode must report what the SDK rejected"
        assert result.frame is not None  # the fr line and any good lines survive
    else:
        frame = parse_datagram(data)
        assert sdk_view(frame) == expected
        assert parse_datagram_lenient(data).issues == ()


@pytest.mark.parametrize("name", ["p1", "p5", "p9_golden"])
def test_dtrack_formatted_golden_packets_round_trip_byte_for_byte(name: str) -> None:
    data = shared_file("dtrack-golden", f"{name}.txt").read_bytes()
    assert format_frame(parse_datagram(data)) == data


@pytest.mark.parametrize("name", ["p2", "p4", "p7", "p8"])
def test_other_golden_packets_round_trip_through_our_formats(name: str) -> None:
    # Not DTrack-formatted (integers, LF-only, no final newline), so bytes differ; values don't.
    frame = parse_datagram(shared_file("dtrack-golden", f"{name}.txt").read_bytes())
    again = parse_datagram(format_frame(frame))
    assert again == frame
    assert again.line_order == frame.line_order


def test_p3_count_larger_than_blocks_is_rejected_with_its_line() -> None:
    data = shared_file("dtrack-golden", "p3.txt").read_bytes()
    with pytest.raises(ProtocolError) as info:
        parse_datagram(data)
    assert info.value.line == 2
    assert info.value.kind == "6d"
    # lenient: the 6d line is dropped, the 3d line it would have eaten is kept
    result = parse_datagram_lenient(data)
    assert result.frame is not None
    assert [m.id for m in result.frame.markers] == [1]
    assert [i.kind for i in result.issues] == ["6d"]
