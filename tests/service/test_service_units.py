"""Unit tests of the service's small parts (no sockets)."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from typing import Any

import pytest
from svc_helpers import FakeTracker, make_datagram, service_settings, validate

from service.logs import KeyValueFormatter, RateLimitedLog
from service.metrics import Metrics
from service.pipeline import LatestSlot, Pipeline
from service.publisher import EncodedFrame
from service.receiver import Allowlist
from service.schema import (
    SCHEMA_FILE,
    ClientMessageError,
    Subscription,
    parse_client_message,
    parse_query,
    schema_text,
)
from service.sinks import SinkError, build_sinks
from service.tracking.skeleton import load_skeleton

DESIGN_METRICS = {
    "datagrams_received_total", "datagrams_invalid_total", "lines_invalid_total",
    "frames_dropped_total", "frames_published_total", "ws_messages_dropped_total",
    "reinitializations_total", "ws_clients", "subject_state", "markers_unlabeled",
    "frame_latency_seconds", "tracker_seconds", "parse_seconds",
}  # fmt: skip


def test_shipped_json_schema_is_up_to_date() -> None:
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), "run: python -m service.schema"


def test_metric_names_are_those_of_design_md() -> None:
    m = Metrics()
    names = set()
    for family in m.registry.collect():
        name = family.name.removeprefix("somtrack_")
        if family.type == "counter":
            name += "_total"
        names.add(name)
    assert names == DESIGN_METRICS


def test_two_metrics_instances_do_not_collide() -> None:
    a, b = Metrics(), Metrics()
    a.datagrams_received.inc()
    assert b"somtrack_datagrams_received_total 0.0" in b.render()


def test_encoded_frame_patches_latency_per_send() -> None:
    msg = {"type": "frame", "frame": 3, "latency_ms": 0.0, "subjects": [], "unlabeled": []}
    enc = EncodedFrame.encode(msg, t0=10.0)
    data, latency = enc.render(10.0025)
    doc = json.loads(data)
    assert doc["latency_ms"] == pytest.approx(2.5)
    assert latency == pytest.approx(0.0025)
    assert {k: v for k, v in doc.items() if k != "latency_ms"} == {
        k: v for k, v in msg.items() if k != "latency_ms"
    }
    relayed = EncodedFrame.encode({**msg, "latency_ms": 1.5}, t0=None)
    assert json.loads(relayed.render(99.0)[0])["latency_ms"] == 1.5


def test_latest_slot_replaces_and_reports_the_stale_item() -> None:
    slot: LatestSlot[int] = LatestSlot()
    assert slot.put(1) is None
    assert slot.put(2) == 1  # 1 was never taken: stale
    assert slot.take() == 2
    assert slot.take(timeout=0) is None
    got = []
    worker = threading.Thread(target=lambda: got.append(slot.take()))
    worker.start()
    slot.close()
    worker.join(5)
    assert got == [None]


def test_subscription_parsing() -> None:
    sub = parse_client_message('{"type": "subscribe", "joints": ["head"], "max_rate_hz": 30}')
    assert sub == Subscription(joints=frozenset({"head"}), max_rate_hz=30.0)
    assert parse_query("") == Subscription()
    assert parse_query("unlabeled=false&subjects=body-1,body-2&token=x") == Subscription(
        subjects=frozenset({"body-1", "body-2"}), unlabeled=False
    )
    for bad in ("[1]", '{"type": "hello"}', '{"type": "subscribe", "joints": 3}', "{"):
        with pytest.raises(ClientMessageError):
            parse_client_message(bad)
    with pytest.raises(ClientMessageError):
        parse_query("max_rate_hz=fast")


def test_allowlist_hosts_and_networks() -> None:
    allow = Allowlist(["10.0.0.0/8", "127.0.0.1"])
    assert allow.allows("10.1.2.3")
    assert allow.allows("127.0.0.1")
    assert not allow.allows("192.168.0.1")
    assert not allow.allows("not-an-ip")
    assert Allowlist().allows("anything")


def test_rate_limited_log_counts_what_it_held_back(caplog) -> None:
    now = [0.0]
    logger = logging.getLogger("somtrack.test")
    log = RateLimitedLog(logger, interval=5.0, clock=lambda: now[0])
    with caplog.at_level(logging.INFO, logger="somtrack.test"):
        assert log.event("bad", "empty")
        assert not log.event("bad", "empty")
        assert not log.event("bad", "empty")
        assert log.event("bad", "other")  # another key is independent
        now[0] = 6.0
        assert log.event("bad", "empty")
    records = [r for r in caplog.records if r.name == "somtrack.test"]
    assert [r.fields["suppressed"] for r in records] == [0, 0, 2]  # type: ignore[attr-defined]


def test_key_value_log_lines() -> None:
    record = logging.LogRecord("somtrack", logging.INFO, "", 0, "frame_dropped", (), None)
    record.fields = {"frame": 12, "reason": "stale", "detail": "two words"}
    line = KeyValueFormatter().format(record)
    assert "event=frame_dropped frame=12 reason=stale" in line
    assert 'detail="two words"' in line


def test_sinks_missing_module_is_a_clear_error(monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "service.nats_bridge", None)  # import fails
    with pytest.raises(SinkError, match="'nats'"):
        build_sinks(service_settings(nats="nats://127.0.0.1:4222"))
    assert build_sinks(service_settings()) == []


def inline_pipeline(**options: Any) -> tuple[Pipeline, Metrics, list[dict]]:
    """A Pipeline with a FakeTracker, no thread and no loop (``_drain()`` tracks), publishing
    into the returned list."""
    skeleton = load_skeleton("paper-19")
    published: list[dict] = []
    metrics = Metrics()
    pipe = Pipeline(
        FakeTracker(skeleton),
        skeleton,
        metrics,
        lambda message, encoded: published.append(message),
        threaded=False,
        **options,
    )
    return pipe, metrics, published


def test_pipeline_inline_counts_and_drops_stale_frames() -> None:
    pipe, metrics, published = inline_pipeline(heads=[2])
    addr = ("127.0.0.1", 1)
    for fr in (1, 2, 3):  # no loop: nothing drains, so 1 and 2 go stale
        pipe.on_datagram(make_datagram(fr, bodies=(1, 2)), addr, 0.0, 0.0)
    pipe.on_datagram(make_datagram(3), addr, 0.0, 0.0)  # duplicate
    pipe.on_datagram(b"nonsense", addr, 0.0, 0.0)
    pipe._drain()
    assert [m["frame"] for m in published] == [3]
    validate(published[0])
    assert [s["id"] for s in published[0]["subjects"]] == ["body-2"]  # heads=[2]
    text = metrics.render().decode()
    assert 'somtrack_frames_dropped_total{reason="stale"} 2.0' in text
    assert 'somtrack_frames_dropped_total{reason="duplicate"} 1.0' in text
    assert "somtrack_datagrams_received_total 5.0" in text


def test_pipeline_skims_backlog_without_parsing_and_keeps_the_sequence() -> None:
    pipe, metrics, published = inline_pipeline(allowlist=Allowlist(["127.0.0.0/8"]))
    addr = ("127.0.0.1", 1)
    pipe.on_datagram(make_datagram(1), addr, 0.0, 0.0)
    pipe._drain()
    pipe.skim_datagram(make_datagram(2) + b"3d 1 [broken\r\n", addr, 0.0, 0.5)  # not parsed
    pipe.skim_datagram(make_datagram(2), addr, 0.0, 0.5)  # still a duplicate
    pipe.skim_datagram(b"nonsense", addr, 0.0, 0.5)  # no counter: parsed, counted invalid
    pipe.skim_datagram(make_datagram(3), ("10.9.9.9", 1), 0.0, 0.5)  # allowlist still applies
    pipe.on_datagram(make_datagram(3), addr, 0.0, 1.0)
    pipe._drain()
    assert [m["frame"] for m in published] == [1, 3]  # 3 is not a gap: 2 came, unparsed
    assert pipe.last_datagram == 1.0
    text = metrics.render().decode()
    assert 'somtrack_frames_dropped_total{reason="backlog"} 1.0' in text
    assert 'somtrack_datagrams_invalid_total{reason="no_frame_counter"} 1.0' in text
    assert 'somtrack_frames_dropped_total{reason="duplicate"} 1.0' in text
    assert 'reason="missed"' not in text
    assert "somtrack_lines_invalid_total{" not in text
    assert "somtrack_datagrams_received_total 6.0" in text
    assert 'somtrack_datagrams_invalid_total{reason="foreign_source"} 1.0' in text


class CostlyTracker(FakeTracker):
    """Advances a fake clock by ``cost`` seconds per update."""

    def __init__(self, skeleton, now: list[float]) -> None:
        super().__init__(skeleton)
        self.now = now
        self.cost = 0.0

    def update(self, frame):
        self.now[0] += self.cost
        return super().update(frame)


async def test_auto_mode_moves_between_thread_and_loop() -> None:
    import asyncio

    from service import pipeline as pipeline_mod

    skeleton = load_skeleton("paper-19")
    now = [0.0]
    tracker = CostlyTracker(skeleton, now)
    published: list[int] = []
    done = asyncio.Event()

    def publish(message, encoded) -> None:
        published.append(message["frame"])
        done.set()

    pipe = Pipeline(
        tracker,
        skeleton,
        Metrics(),
        publish,
        threaded=None,
        budget=0.001,
        clock=lambda: now[0],
    )
    pipe.start()
    assert pipe.threaded  # auto starts on the worker thread

    async def feed(first: int, n: int) -> None:
        for fr in range(first, first + n):
            done.clear()
            pipe.on_datagram(make_datagram(fr), ("127.0.0.1", 1), 0.0, 0.0)
            await asyncio.wait_for(done.wait(), 5)  # one at a time: nothing goes stale
            assert published[-1] == fr

    await feed(1, pipeline_mod.FAST_RUN + 5)
    assert not pipe.threaded  # fast updates: tracked on the loop now
    tracker.cost = 0.005  # over budget
    await feed(1000, 1)
    assert pipe.threaded  # back on the thread at once
    tracker.cost = 0.0
    await feed(1001, 3)
    assert published[-1] == 1003
    await pipe.close()


def test_rate_limit_keeps_the_average_rate_and_restarts_after_a_pause() -> None:
    from types import SimpleNamespace

    from service.publisher import Publisher

    client = SimpleNamespace(subscription=Subscription(max_rate_hz=30.0), next_due=0.0)
    t0 = 1000.0
    sent = [k for k in range(300) if Publisher._due(client, t0 + k / 300)]  # 1 s at 300 Hz
    assert len(sent) == 30
    assert sent[1] - sent[0] >= 9  # never two frames in a row at the start
    later = t0 + 60.0  # a pause, then frames again
    again = [k for k in range(30) if Publisher._due(client, later + k / 300)]
    assert again[0] == 0
    assert again[1] >= 9


def test_a_message_that_cannot_be_encoded_is_dropped_without_resetting_the_tracker() -> None:
    skeleton = load_skeleton("paper-19")

    class NanTracker(FakeTracker):
        def update(self, frame):
            result = super().update(frame)
            # a marker index past the frame's markers: the message cannot be built
            result.subjects[0].marker_index[1] = 10**6
            return result

    tracker = NanTracker(skeleton)
    metrics = Metrics()
    published: list[dict] = []
    pipe = Pipeline(tracker, skeleton, metrics, lambda m, e: published.append(m), threaded=False)
    pipe.on_datagram(make_datagram(1), ("127.0.0.1", 1), 0.0, 0.0)
    pipe._drain()
    assert published == []
    assert tracker.resets == 0
    assert 'somtrack_frames_dropped_total{reason="message_error"} 1.0' in metrics.render().decode()


async def test_serve_turns_the_garbage_collector_back_on_after_the_first_tracked_frame() -> None:
    import gc
    import types

    from service.commands import _settle_gc

    service = types.SimpleNamespace(pipeline=types.SimpleNamespace(frames_tracked=0))
    gc.disable()
    try:
        settle = asyncio.create_task(_settle_gc(service))
        await asyncio.sleep(0.1)
        assert not gc.isenabled()  # nothing tracked yet: start-up is still going on
        service.pipeline.frames_tracked = 1
        await asyncio.wait_for(settle, 2)
        assert gc.isenabled()
        assert gc.get_freeze_count() > 0  # start-up's objects are left out of later collections
    finally:
        gc.unfreeze()
        gc.enable()
