"""LslSink: a real pylsl inlet on this machine resolves the stream and gets the joint positions."""

from __future__ import annotations

import math
import uuid
from typing import Any

import pylsl
import pytest

from service.lsl_outlet import ClockMap, LslSink, channel_labels
from service.tracking.skeleton import load_skeleton

SKELETON = load_skeleton("paper-19")


def frame(n: int, subjects: tuple[str, ...] = ("body-1",)) -> dict[str, Any]:
    subs = []
    for k, sid in enumerate(subjects):
        joints = {
            name: {
                "position": None if name == "r_tip" else [float(i), 100.0 * k, float(n)],
                "marker": i,
                "body": None,
                "status": "missing" if name == "r_tip" else "measured",
            }
            for i, name in enumerate(SKELETON.joints)
        }
        subs.append({"id": sid, "state": "tracking", "confidence": 1.0, "joints": joints})
    return {
        "type": "frame",
        "schema": 1,
        "frame": n,
        "timestamp": 1000.0 + n * 0.01,
        "received": 0.0,
        "latency_ms": 1.0,
        "subjects": subs,
        "unlabeled": [],
    }


def resolve(source_id: str) -> pylsl.StreamInlet:
    found = pylsl.resolve_byprop("source_id", source_id, timeout=10)
    assert found, f"no LSL stream {source_id}"
    inlet = pylsl.StreamInlet(found[0], max_buflen=10)
    inlet.open_stream(timeout=10)
    return inlet


def test_clock_map_takes_the_least_delayed_offset_and_unwraps_midnight() -> None:
    cm = ClockMap(window=4)
    # receipt = ts + 5 + delay; the smallest delay (0.001) defines the offset
    assert cm.map(10.0, 15.003) == pytest.approx(15.003)
    assert cm.map(10.01, 15.011) == pytest.approx(15.011)
    assert cm.map(10.02, 15.030) == pytest.approx(15.021)  # jitter not copied
    # after midnight ts restarts at 0: the mapped times go on, 10 ms apart
    night = ClockMap()
    before = night.map(86399.99, 7000.0)
    after = night.map(0.0, 7000.01)
    assert after - before == pytest.approx(0.01)
    # the window forgets: a later, larger offset (clock drift) takes over after `window` frames
    drift = ClockMap(window=2)
    drift.map(0.0, 1.0)
    for i in range(1, 4):
        last = drift.map(float(i), float(i) + 2.0)
    assert last == pytest.approx(5.0)


def test_lsl_inlet_receives_the_skeleton_with_labels_units_and_times() -> None:
    now = [500.0]
    sink = LslSink(SKELETON, source_prefix=f"test-{uuid.uuid4().hex}", clock=lambda: now[0])
    sink.publish(frame(0, ("body-1", "body-2")), b"")  # creates both outlets
    inlet = resolve(sink.source_id("body-2"))
    info = inlet.info(timeout=5)
    assert info.name() == "somtrack body-2"
    assert info.type() == "Mocap"
    assert info.channel_count() == 3 * len(SKELETON.joints) + 1
    ch = info.desc().child("channels").child("channel")
    labels, units = [], []
    while not ch.empty():
        labels.append(ch.child_value("label"))
        units.append(ch.child_value("unit"))
        ch = ch.next_sibling()
    assert labels == channel_labels(SKELETON)
    assert set(units[:-1]) == {"millimeters"}
    assert info.desc().child("setup").child("coordinate_frame").child_value("up") == "+z"

    for n in range(1, 6):
        now[0] = 500.0 + n * 0.01 + (0.004 if n == 3 else 0.0)  # one frame delayed 4 ms
        sink.publish(frame(n, ("body-1", "body-2")), b"")
    got = []
    while len(got) < 5:
        sample, stamp = inlet.pull_sample(timeout=5)
        assert sample is not None, "no sample"
        if sample[-1] >= 1:
            got.append((sample, stamp))
    for k, (sample, stamp) in enumerate(got, start=1):
        want = frame(k, ("body-1", "body-2"))["subjects"][1]["joints"]
        assert sample[-1] == k
        head = SKELETON.joints.index("l_elbow")
        assert sample[3 * head : 3 * head + 3] == want["l_elbow"]["position"]
        tip = SKELETON.joints.index("r_tip")
        assert all(math.isnan(v) for v in sample[3 * tip : 3 * tip + 3])
        # stamped at DTrack time on the LSL clock: receipt 500 + 0.01 n - 1 ms latency
        assert stamp == pytest.approx(499.999 + 0.01 * k, abs=1e-6)
    assert sink.samples == 12
