"""replay (synthetic subject with ground truth) -> somtrack serve -> WebSocket client.

The replay server waits for ``dtrack2 tracking start``; the service sends it over the DTrack2
command channel together with ``set output`` to its own UDP port, as with a real controller.
"""

from __future__ import annotations

import asyncio
import json

import pytest
from svc_helpers import client, http_get, metric, service_settings, validate

from protocol.recording import iter_truth
from replay.server import ReplayServer
from replay.sources import open_source
from service.app import Service

pytestmark = pytest.mark.e2e

# The tracker engineers own accuracy; this bound only says "it labels, and labels right".
MIN_LABEL_ACCURACY = 0.9  # robust labels synth:walk 100 % right (2026-12-13)


async def test_replay_to_serve_to_client_labels_match_truth(tmp_path) -> None:
    truth_path = tmp_path / "walk.truth.jsonl"
    source = open_source("synth:walk", rate=100.0, loop=True)
    async with ReplayServer(
        source,
        target=("127.0.0.1", 9),  # the service points the output at itself
        command_port=0,
        autostart=False,
        truth_path=truth_path,
        spin=0.0,
    ) as srv:
        settings = service_settings(
            controller="127.0.0.1",
            controller_port=srv.command_port,
            controller_output=True,
            tracker=None,  # the default kind (robust when it exists)
        )
        service = Service(settings)
        messages: list[dict] = []
        async with service, client(service.web.ws_url) as ws:
            hello = json.loads(await ws.recv())
            validate(hello)
            loop = asyncio.get_running_loop()
            # ~3 s at 100 Hz; the deadline leaves room for the tracker's first JIT compile
            deadline = loop.time() + 20.0
            while len(messages) < 300 and loop.time() < deadline:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
                messages.append(msg)
            _, health = await http_get(service.web.url + "healthz")
            _, text = await http_get(service.web.url + "metrics")
    health_doc = json.loads(health)
    assert health_doc["source"]["alive"] is True
    assert health_doc["source"]["frame_rate_hz"] > 50
    assert metric(text, "somtrack_frames_published_total") >= len(messages)

    for msg in messages:
        validate(msg)
    assert len(messages) >= 150  # 300 unless the machine is very busy
    frames = [m["frame"] for m in messages]
    assert frames == sorted(frames)

    truth = {t.frame: t for t in iter_truth(truth_path)}
    correct = total = 0
    for msg in messages[len(messages) // 3 :]:  # after the initialization phase
        t = truth[msg["frame"]]
        for subject in msg["subjects"]:
            assert subject["id"] == "body-0"  # the 6d line numbers bodies from 0
            for joint, j in subject["joints"].items():
                if j["marker"] is not None:
                    total += 1
                    correct += t.labels.get(j["marker"]) == joint
    assert total > 0
    print(f"labels right: {correct}/{total} = {correct / total:.3f}")
    assert correct / total >= MIN_LABEL_ACCURACY, f"{correct}/{total} labels right"
    assert all(m["latency_ms"] >= 0 for m in messages)


def _sum(text: str, name: str) -> float:
    return sum(float(line.split()[-1]) for line in text.splitlines() if line.startswith(name + "{"))


async def test_faulty_stream_is_counted_and_goes_on() -> None:
    faults = "loss=0.02,dup=0.05,reorder=0.05,truncate=0.03,corrupt=0.05,junk=0.1"
    source = open_source("synth:walk", rate=100.0, loop=True)
    async with ReplayServer(
        source, command_port=0, autostart=False, faults=faults, spin=0.0
    ) as srv:
        settings = service_settings(
            controller="127.0.0.1", controller_port=srv.command_port, controller_output=True
        )
        messages: list[dict] = []
        async with Service(settings) as service, client(service.web.ws_url) as ws:
            json.loads(await ws.recv())
            async with asyncio.timeout(20):
                while len(messages) < 250:
                    messages.append(json.loads(await ws.recv()))
            _, text = await http_get(service.web.url + "metrics")
        injected = srv.stats
    for msg in messages:
        validate(msg)
    frames = [m["frame"] for m in messages]
    assert frames == sorted(set(frames))  # no duplicate or reordered frame delivered
    assert _sum(text, "somtrack_datagrams_invalid_total") > 0  # junk, truncated, corrupted
    assert metric(text, "somtrack_frames_dropped_total", reason="duplicate") > 0
    assert metric(text, "somtrack_frames_dropped_total", reason="reordered") > 0
    assert metric(text, "somtrack_frames_dropped_total", reason="missed") > 0
    assert injected.get("junk", 0) > 0
