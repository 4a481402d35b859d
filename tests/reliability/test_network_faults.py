"""Network faults from the replay fault injector, through real sockets into a live service.

Every datagram the sender puts on the wire also goes, in wire order, through a shadow
``protocol.Receiver``; the service's /metrics must equal the shadow's counters exactly, and for
the clean fault kinds also what the injector's summary says it injected. Labels (vs the
synthetic ground truth) must be right again within 3 frames after each fault.
"""

from __future__ import annotations

import asyncio

import pytest

from bench.reliability_kit import (
    Collector,
    Expected,
    expected_from_faults,
    health,
    mismatches,
    recovery_frames,
    scored,
    send_with_faults,
    settle,
    synth_items,
)

pytestmark = pytest.mark.e2e

CLEAN = "loss=0.03,dup=0.03,reorder=0.03,burst=0.01:6,junk=0.05,pause=2.4:0.15"
DIRTY = "truncate=0.03,corrupt=0.03,junk=0.03,loss=0.01"
RATE = 120.0


async def _run(live_service, faults: str, seed: int, n: int = 600):
    items = synth_items("walk", rate=RATE, seed=seed, count=n)
    async with live_service() as svc:
        client = await Collector(svc.web.ws_url).start()
        log = await send_with_faults(items, svc.udp_address, faults, rate=RATE, seed=seed)
        counts = await settle(svc.web.url, log.sent + log.foreign)
        await asyncio.sleep(0.2)
        await client.stop()
        doc = await health(svc.web.url)
    return items, log, counts, client, doc


async def test_clean_faults_counted_exactly_and_labels_recover(live_service) -> None:
    _, log, counts, client, doc = await _run(live_service, CLEAN, seed=3)
    injected = log.stats
    for kind in ("loss", "dup", "reorder", "burst", "junk", "paused"):
        assert injected[kind] > 0, f"the run injected no {kind}: {dict(injected)}"
    assert mismatches(Expected.from_receiver(log.shadow), counts) == []
    want = expected_from_faults(injected, log.clean)
    got = {
        "datagrams": counts.received,
        "invalid": counts.invalid_total,
        "duplicate": counts.dropped.get("duplicate", 0),
        "reordered": counts.dropped.get("reordered", 0),
        "missed": counts.dropped.get("missed", 0),
        "accepted": counts.accepted,
    }
    assert got == want
    assert counts.dropped.get("tracker_error", 0) == 0
    assert doc["status"] == "ok"
    # the one client got every published frame or a counted skip, and labels recover within
    # 3 frames of each fault
    assert len(client.frames) + counts.ws_dropped.get("slow_client", 0) == counts.published
    acc = scored(client.messages, log.truth, log.faulty)
    recovery = recovery_frames(acc, log.faulty)
    assert len(recovery) > 20
    assert max(recovery) <= 3, sorted(recovery)[-10:]


async def test_truncated_and_corrupted_datagrams_all_accounted(live_service) -> None:
    _, log, counts, client, _ = await _run(live_service, DIRTY, seed=5)
    assert log.stats["truncate"] > 0
    assert log.stats["corrupt"] > 0
    assert mismatches(Expected.from_receiver(log.shadow), counts) == []
    # every datagram is in exactly one bucket: rejected, duplicate, reordered or accepted
    d = counts.dropped
    buckets = counts.invalid_total + d.get("duplicate", 0) + d.get("reordered", 0)
    assert buckets + counts.accepted == counts.received == log.sent + log.foreign
    assert counts.invalid_total >= log.stats["junk"]
    assert d.get("tracker_error", 0) == 0
    acc = scored(client.messages, log.truth, log.faulty)
    recovery = recovery_frames(acc, log.faulty)
    assert max(recovery) <= 3, sorted(recovery)[-10:]
