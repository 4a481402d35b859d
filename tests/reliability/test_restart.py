"""kill -9 during a replay: a new ``somtrack serve`` on the same ports is back and tracking.

Real subprocesses of ``.venv/bin/somtrack``; the source keeps streaming throughout. The time to
tracking is reported (vs the 1 s target) by ``bench/bench_reliability.py``; here it must just
come back, track, and label right, and the kill must leave nothing behind.
"""

from __future__ import annotations

import asyncio

import pytest

from bench.reliability_kit import (
    ServiceProcess,
    first_tracking_frame,
    health,
    label_accuracy,
    stream_forever,
    synth_items,
)

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


async def test_kill_9_then_restart_tracks_again(tmp_path) -> None:
    items = synth_items("walk", rate=120.0, seed=13, count=1200)
    truth = [i.truth for i in items]  # the stream loops: frame f is items[(f - 1) % n]
    first = ServiceProcess(log_path=tmp_path / "first.log")
    first.start()
    stop = asyncio.Event()
    try:
        await first.wait_ready()
        streaming = asyncio.create_task(stream_forever(items, first.udp, 120.0, stop))
        _, before = await first_tracking_frame(first.ws_url)
        first.kill9()
        assert first.proc is not None
        assert first.proc.returncode == -9
        second = ServiceProcess(
            udp_port=first.udp_port, http_port=first.http_port, log_path=tmp_path / "second.log"
        )
        second.start()
        try:
            await second.wait_ready()
            _, after = await first_tracking_frame(second.ws_url)
            doc = await health(second.url)
        finally:
            stop.set()
            await streaming
            code = second.stop()
    finally:
        stop.set()
        first.stop()
    assert after["frame"] > before["frame"]
    assert doc["status"] == "ok"
    assert doc["source"]["alive"] is True
    assert label_accuracy(after, truth[(after["frame"] - 1) % len(items)]) >= 0.95
    assert code == 0  # the restarted one shuts down cleanly on SIGTERM
