"""Overload: 10x the nominal frame rate with 10x the markers, and unbounded-growth checks.

Latest wins: the tracker takes the newest frame, skips the rest (counted ``stale``), so the
newest frame always gets out and nothing queues. Checked here by counts and sizes
(per-client slots and buffers, RSS); the latency figures are in the bench.
"""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from bench.reliability_kit import (
    Collector,
    Sampler,
    crowded,
    send_with_faults,
    settle,
    synth_items,
)

pytestmark = pytest.mark.e2e
NOMINAL = 60.0


async def test_ten_times_rate_and_markers_latest_wins(live_service) -> None:
    items = crowded(synth_items("walk", rate=NOMINAL, seed=12, count=1500), extra=162)
    assert len(items[0].frame.markers) == 180
    async with live_service() as svc:
        client = await Collector(svc.web.ws_url, keep=False).start()
        sampler = Sampler(
            os.getpid(),
            probes={
                "client_slots": lambda: sum(c.slot is not None for c in svc.publisher.clients),
                "write_buffer": lambda: max(
                    (c.ws.transport.get_write_buffer_size() for c in svc.publisher.clients),
                    default=0,
                ),
            },
        ).start()
        await asyncio.sleep(0.2)
        log = await send_with_faults(items, svc.udp_address, None, rate=10 * NOMINAL)
        counts = await settle(svc.web.url, log.sent)
        await sampler.stop()
        await asyncio.sleep(0.2)
        await client.stop()
        last_tracked = svc.pipeline.last_frame
    assert counts.received == counts.accepted == len(items)  # nothing lost uncounted
    assert counts.dropped.get("stale", 0) > 0  # the tracker could not keep up ...
    assert client.frames[-1] == items[-1].frame.frame == last_tracked  # ... the newest got out
    assert len(client.frames) + counts.ws_dropped.get("slow_client", 0) == counts.published
    # nothing queued up in the service: one slot per client (the receiver has no queue of its
    # own: it drains the kernel buffer on each wake-up, tests/service/test_udp_receiver.py)
    assert sampler.peaks["client_slots"] <= 1
    assert sampler.peaks["write_buffer"] < 1 << 20
    third = len(sampler.rss) // 3
    growth = max(sampler.rss[-third:]) - max(sampler.rss[third : 2 * third])
    assert growth < 20 << 20, f"RSS grew {growth / 1e6:.1f} MB during the overload"


async def test_unknown_line_keywords_do_not_grow_memory(live_service) -> None:
    """5000 datagrams, each with an unknown line of its own keyword: the receiver's per-keyword
    counters stay bounded (they used to keep one entry per keyword forever)."""
    async with live_service() as svc:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        n = 5000
        for k in range(n):
            sock.sendto(f"fr {k + 1}\r\nx{k:05d} 1 2 3\r\n".encode(), svc.udp_address)
            if k % 100 == 99:
                await asyncio.sleep(0.005)
        sock.close()
        await settle(svc.web.url, n)
        kinds = len(svc.pipeline.sequencer.stats.unknown_lines)
    assert kinds <= 256, f"{kinds} distinct unknown keywords kept"
