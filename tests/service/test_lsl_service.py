"""``somtrack demo`` with SOMTRACK_LSL=1: an LSL inlet gets the joints a WebSocket client gets."""

from __future__ import annotations

import asyncio
import math
import socket
import sys
from pathlib import Path

import pylsl
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "browser"))
from harness import collect_frames, live_demo

from service.lsl_outlet import channel_labels
from service.tracking.skeleton import load_skeleton

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def lsl_samples(inlet: pylsl.StreamInlet, seconds: float) -> list[tuple[list[float], float]]:
    out = []
    chunk, stamps = inlet.pull_chunk(timeout=seconds, max_samples=100_000)
    out.extend(zip(chunk, stamps, strict=True))
    return out


async def test_lsl_stream_matches_the_websocket_frames() -> None:
    skeleton = load_skeleton("paper-19")
    with live_demo("--rate", "30", env={"SOMTRACK_LSL": "true"}) as demo:
        await asyncio.to_thread(demo.wait_tracking)
        prefix = f"somtrack-{socket.gethostname()}-body-"
        query = f"starts-with(source_id,'{prefix}')"
        found = await asyncio.to_thread(pylsl.resolve_bypred, query, 1, 15)
        assert found, f"no LSL stream {prefix}*"
        inlet = pylsl.StreamInlet(found[0], max_buflen=30)
        await asyncio.to_thread(inlet.open_stream, 10)
        info = inlet.info(timeout=5)
        assert info.channel_count() == len(channel_labels(skeleton))
        subject_id = info.desc().child("setup").child_value("subject")
        assert info.source_id() == prefix + subject_id.removeprefix("body-")
        frames, samples = await asyncio.gather(
            collect_frames(demo.ws_url, 2.0), asyncio.to_thread(lsl_samples, inlet, 2.0)
        )
        now = pylsl.local_clock()
        inlet.close_stream()

    matched = 0
    offsets = []
    for sample, stamp in samples:
        msg = frames.get(int(sample[-1]))
        if msg is None:
            continue
        subject = next(s for s in msg["subjects"] if s["id"] == subject_id)
        for j, name in enumerate(skeleton.joints):
            pos = subject["joints"][name]["position"]
            got = sample[3 * j : 3 * j + 3]
            if pos is None:
                assert all(math.isnan(v) for v in got)
            else:
                assert got == pos, (name, got, pos)
        offsets.append(stamp - msg["timestamp"])
        assert now - 10 < stamp <= now  # on this machine's LSL clock, not DTrack's
        matched += 1
    assert matched >= 20, (matched, len(samples), len(frames))
    # DTrack times mapped with one offset: the spacing of the stamps is DTrack's
    assert max(offsets) - min(offsets) < 0.1
