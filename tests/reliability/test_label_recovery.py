"""Labels are right again within 3 frames after each injected fault (vs synthetic ground truth).

Runs the service's data path frame by frame without sockets (``track_offline``): the exact wire
sequence of the fault injector, the receiver, the default tracker and the wire messages. That
makes the figure a property of the code, not of the machine's load (the live runs in
``test_network_faults`` skip frames when the tracker is behind, latest wins).
"""

from __future__ import annotations

import pytest

from bench.reliability_kit import recovery_frames, synth_items, track_offline
from replay.sources import ReplayItem

CASES = [
    pytest.param("loss=0.05", id="loss"),
    pytest.param("burst=0.02:6", id="burst"),
    pytest.param("dup=0.05", id="dup"),
    pytest.param("reorder=0.05", id="reorder"),
    pytest.param("truncate=0.05", id="truncate"),
    pytest.param("corrupt=0.05", id="corrupt"),
    pytest.param("junk=0.1", id="junk"),
    pytest.param("pause=2:0.2", id="pause-0.2s"),
    pytest.param("pause=2:1", id="pause-1s"),
]


@pytest.fixture(scope="module")
def walk() -> list[ReplayItem]:
    return synth_items("walk", rate=120.0, seed=3, count=600)


@pytest.mark.parametrize("faults", CASES)
def test_labels_recover_within_3_frames(walk, faults: str) -> None:
    acc, faulty = track_offline(walk, faults, seed=3)
    if faults.startswith("junk"):  # junk comes from another socket: no frame is harmed
        assert faulty == set()
        assert min(acc.values()) >= 0.95
        return
    assert faulty, "nothing was injected"
    assert min(acc[f] for f in acc if f < min(faulty)) >= 0.95  # right before the first fault
    recovery = recovery_frames(acc, faulty)
    assert recovery
    assert max(recovery) <= 3, sorted(recovery)[-5:]
