"""Fuzzing the parser, the receiver and the live service with mutated real datagrams.

The contract (``protocol.errors``): ``parse_datagram`` gives a Frame or raises ProtocolError,
anything else is a bug; the lenient parser and the Receiver never raise; a live service counts
every datagram it rejects exactly once in ``somtrack_datagrams_invalid_total``. The long
campaign (>= 1 M inputs) is ``python -m bench.fuzz_campaign``; these are its short versions.
"""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.fuzz_campaign import Outcome, check, mutate, real_datagrams
from bench.reliability_kit import Collector, Expected, mismatches, settle, synth_items
from protocol import Receiver

CORPUS = real_datagrams(per_scenario=10)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(CORPUS) - 1), st.integers(0, 2**32 - 1))
def test_mutated_real_datagrams_keep_the_parser_contract(index: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    out = Outcome()
    rx = Receiver()
    data = CORPUS[index]
    for _ in range(8):  # a chain of mutations, each fed to the same receiver
        data = mutate(data, rng, CORPUS)
        check(data, rx, out)
    assert out.failures == []
    assert rx.stats.datagrams == 8


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_random_bytes_keep_the_parser_contract(data: bytes) -> None:
    out = Outcome()
    check(data, Receiver(), out)
    assert out.failures == []


def test_mutation_campaign_short() -> None:
    """10 000 mutated inputs through the campaign's worker (with the tracker on some)."""
    from bench.fuzz_campaign import run_worker

    out = run_worker((12345, 10_000, 50))
    assert out.inputs == 10_000
    assert out.failures == []
    assert out.accepted > 500  # the mutations keep many datagrams parseable ...
    assert sum(out.rejected.values()) > 5000  # ... and reject most
    assert out.tracked > 10


@pytest.mark.e2e
async def test_live_service_counts_every_rejected_datagram_once(live_service) -> None:
    """3000 mutated datagrams into the UDP port: /metrics equals a shadow Receiver exactly,
    the tracker never fails, and a clean stream afterwards is tracked."""
    rng = np.random.default_rng(2)
    inputs = []
    for k in range(3000):
        data = mutate(CORPUS[k % len(CORPUS)], rng, CORPUS)
        inputs.append(data)
    shadow = Receiver()
    async with live_service() as svc:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        for k, data in enumerate(inputs):
            sock.sendto(data, svc.udp_address)
            shadow.feed(data)
            if k % 5 == 4:  # ~1 kHz, a DTrack rate: far faster, the service would be behind
                await asyncio.sleep(0.005)  # and skim to the newest datagram, unparsed (backlog)
        counts = await settle(svc.web.url, len(inputs))
        assert mismatches(Expected.from_receiver(shadow), counts) == []
        assert counts.invalid_total == sum(shadow.stats.rejected.values()) > 300
        assert counts.dropped.get("tracker_error", 0) == 0
        # still alive and tracking: a clean stream afterwards (its counter restarts at 1, so its
        # first frames may fall in the reorder window of the fuzz's last counter)
        client = await Collector(svc.web.ws_url).start()
        for item in synth_items("walk", rate=60.0, seed=4, count=150):
            sock.sendto(item.datagram, svc.udp_address)
            await asyncio.sleep(1 / 120)
        sock.close()
        await settle(svc.web.url, len(inputs) + 150)
        await client.stop()
    assert len(client.frames) > 50
    last = client.messages[-1]
    assert [s["state"] for s in last["subjects"]] == ["tracking"]


HUGE_ID = b"fr 7\r\n3d 2 [99999999999999999999 1.000][1.0 2.0 3.0] [3 1.000][4.0 5.0 6.0]\r\n"


def test_out_of_range_marker_id_is_a_protocol_error() -> None:
    """Found by the campaign: an id beyond 64 bits used to pass the parser and then fail the
    tracker step (``frame_to_input``: OverflowError)."""
    from protocol import ProtocolError, parse_datagram

    with pytest.raises(ProtocolError):
        parse_datagram(HUGE_ID)


@pytest.mark.e2e
async def test_out_of_range_marker_id_skips_the_line_not_the_frame(live_service) -> None:
    async with live_service() as svc:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(1, 21):
            sock.sendto(HUGE_ID.replace(b"fr 7", b"fr %d" % k), svc.udp_address)
            await asyncio.sleep(0.01)
        sock.close()
        counts = await settle(svc.web.url, 20)
    assert counts.dropped.get("tracker_error", 0) == 0
    assert counts.lines_invalid.get("3d", 0) == 20
