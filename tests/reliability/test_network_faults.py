"""Network faults from the replay fault injector, through real sockets into a live service.

Every datagram the sender puts on the wire also goes, in wire order, through a shadow
``protocol.Receiver``; the service's /metrics must equal the shadow's counters exactly, and for
the clean fault kinds also what the injector's summary says it injected. Label recovery after
each fault is checked deterministically in ``test_label_recovery``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import pytest

from bench.reliability_kit import (
    Collector,
    Expected,
    counted,
    expected_from_faults,
    health,
    mismatches,
    scored,
    send_with_faults,
    settle,
    synth_items,
)
from protocol import Receiver
from replay.faults import FaultInjector, parse_faults
from replay.server import ReplayServer
from replay.sources import ReplayItem, Source

pytestmark = pytest.mark.e2e

CLEAN = "loss=0.03,dup=0.03,reorder=0.03,burst=0.01:6,junk=0.05,pause=2.4:0.15,ratejump=1.5:3"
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


async def test_clean_faults_counted_exactly_as_injected(live_service) -> None:
    _, log, counts, client, doc = await _run(live_service, CLEAN, seed=3)
    injected = log.stats
    for kind in ("loss", "dup", "reorder", "burst", "junk", "paused", "divided"):
        assert injected[kind] > 0, f"the run injected no {kind}: {dict(injected)}"
    assert mismatches(Expected.from_receiver(log.shadow), counts) == []
    assert counted(counts) == expected_from_faults(injected, log.clean)
    assert counts.dropped.get("tracker_error", 0) == 0
    assert doc["status"] == "ok"
    # the one client got every published frame or a counted skip
    assert len(client.frames) + counts.ws_dropped.get("slow_client", 0) == counts.published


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
    assert len(client.frames) + counts.ws_dropped.get("slow_client", 0) == counts.published


async def _stop_and_resume(live_service, seed: int):
    """120 frames, the source stops (/healthz asked after 0.9 s of silence), then 120 more
    frames with the counter jumped on as after a controller pause; /healthz before, during and
    after."""
    items = synth_items("walk", rate=RATE, seed=seed, count=360)
    docs = []
    async with live_service() as svc:
        client = await Collector(svc.web.ws_url).start()
        await send_with_faults(items[:120], svc.udp_address, None, rate=RATE, clean_tail=0)
        docs.append(await health(svc.web.url))
        await asyncio.sleep(0.9)  # under 1 s: the target
        docs.append(await health(svc.web.url))
        before = len(client.frames)
        log = await send_with_faults(items[240:], svc.udp_address, None, rate=RATE, clean_head=0)
        counts = await settle(svc.web.url, 240)
        docs.append(await health(svc.web.url))
        await client.stop()
    return items, log, counts, client, docs, before


async def test_stopped_source_reported_within_1s_and_tracking_resumes(live_service) -> None:
    items, _, counts, client, docs, before = await _stop_and_resume(live_service, seed=7)
    running, stopped, resumed = docs
    assert running["status"] == "ok"
    assert running["source"]["alive"] is True
    # the source stopped: /healthz says so once the last datagram is older than 1 s
    assert stopped["status"] == "no_source"
    assert stopped["source"]["alive"] is False
    assert stopped["source"]["last_frame"] == items[119].frame.frame
    # ... and it came back
    assert resumed["status"] == "ok"
    assert resumed["source"]["last_frame"] == items[-1].frame.frame
    assert counts.dropped.get("missed", 0) == 120  # frames 121..240 were never sent
    assert counts.received == 240
    assert len(client.frames) > before
    assert all(s == "tracking" for s in resumed["tracker"]["subjects"].values())


async def test_rate_jumps_counted_and_bounded(live_service) -> None:
    """60 Hz, then 10x for a second, then back: nothing lost uncounted, labels fine after."""
    items = synth_items("walk", rate=60.0, seed=8, count=60 + 600 + 120)
    async with live_service() as svc:
        client = await Collector(svc.web.ws_url).start()
        sent = 0
        for part, rate in ((items[:60], 60.0), (items[60:660], 600.0), (items[660:], 60.0)):
            log = await send_with_faults(part, svc.udp_address, None, rate=rate)
            sent += log.sent
        counts = await settle(svc.web.url, sent)
        await client.stop()
    assert counts.received == sent == len(items)
    assert counts.accepted == sent
    assert counts.dropped.get("missed", 0) == 0
    # the tracker kept up or skipped (counted stale or backlog); the client got every published
    assert len(client.frames) + counts.ws_dropped.get("slow_client", 0) == counts.published
    truth = {i.frame.frame: i.truth for i in items if i.truth is not None}
    acc = scored(client.messages, truth, set())
    tail = [acc[f] for f in acc if f > items[670].frame.frame]
    assert tail
    assert min(tail) >= 0.95


class ListSource(Source):
    """A replay source over a list of items (what ``open_source`` gives, cut to size)."""

    def __init__(self, items: list[ReplayItem], rate: float) -> None:
        self.items, self.rate = items, rate
        self.description, self.has_truth = "list", True

    def __iter__(self) -> Iterator[ReplayItem]:
        return iter(self.items)


def test_injector_counts_only_frames_that_were_reordered() -> None:
    items = synth_items("walk", rate=RATE, seed=9, count=3)
    injector = FaultInjector(parse_faults("reorder=1"), seed=0)
    wire = [s.data for i in items for s in injector.plan(i.datagram, i.timestamp)]
    wire += [s.data for s in injector.flush()]  # frame 3 was held: nothing came after it
    rx = Receiver()
    for data in wire:
        rx.feed(data)
    assert len(wire) == 3
    assert rx.stats.reordered == injector.stats["reorder"]


async def test_replay_server_fault_summary_matches_metrics(live_service) -> None:
    """The replay server itself (``somtrack replay --faults``) injects; its summary, turned
    into receiver counts, equals /metrics. A clean head and tail go out directly, so that a
    lost first or last frame is seen as a gap."""
    items = synth_items("walk", rate=RATE, seed=9, count=600)
    async with live_service() as svc:
        head = await send_with_faults(items[:30], svc.udp_address, None, rate=RATE)
        async with ReplayServer(
            ListSource(items[30:570], RATE), svc.udp_address, faults=CLEAN, seed=4,
            command_port=None,
        ) as srv:  # fmt: skip
            await srv.finished()
            stats = srv.stats
        tail = await send_with_faults(items[570:], svc.udp_address, None, rate=RATE)
        counts = await settle(svc.web.url, int(60 + stats["sent"] + stats["junk"]))
    assert head.sent == tail.sent == 30
    for kind in ("loss", "dup", "reorder", "junk"):
        assert stats.get(kind, 0) > 0, f"no {kind} injected: {stats}"
    assert counted(counts) == expected_from_faults(stats, clean=60)
