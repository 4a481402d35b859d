"""A torso twin pair labeled mirrored: which swaps are made (robust.torso.mirrored_swaps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.tracking.robust.topology import build_topology
from service.tracking.robust.torso import MIRRORED_COS, mirrored_swaps
from service.tracking.skeleton import load_skeleton

# joints: head, left pelvis, right pelvis; one twin pair (1, 2); the head's right axis is +x
LEFT = np.array([1], np.int64)
RIGHT = np.array([2], np.int64)
AXIS = np.array([1.0, 0.0, 0.0])
WIDTH = 240.0


def _pair(angle_deg: float) -> np.ndarray:
    """Markers 0 and 1 (mm): marker 1 ``WIDTH`` from marker 0, ``angle_deg`` off the right axis
    (in the floor plane)."""
    a = math.radians(angle_deg)
    return np.array([[0.0, 0.0, 0.0], [WIDTH * math.cos(a), WIDTH * math.sin(a), 0.0]])


class _Run:
    """mirrored_swaps called frame after frame with its counters, like the tracker does."""

    def __init__(self) -> None:
        self.count = np.zeros(1, np.int64)
        self.held = np.full((1, 2), -1, np.int64)

    def step(self, midx: list[int], markers: np.ndarray, ids: list[int] | None = None) -> list[int]:
        out = mirrored_swaps(
            np.array(midx, np.int64), markers, np.array(ids or [10, 11], np.int64), LEFT, RIGHT,
            AXIS, self.count, self.held, 3,
        )  # fmt: skip
        return list(out.tolist())


# left joint on marker 1, right joint on marker 0: the pair points back along the axis
MIRRORED = [-1, 1, 0]


def test_a_mirrored_pair_is_swapped_after_three_frames() -> None:
    run, markers = _Run(), _pair(0.0)
    assert run.step(MIRRORED, markers) == []
    assert run.step(MIRRORED, markers) == []
    assert run.step(MIRRORED, markers) == [0]
    assert run.count.tolist() == [0]  # and counting starts over


@pytest.mark.parametrize("angle", [0.0, 60.0, 90.0, 119.0])
def test_a_pair_turned_less_than_120_degrees_is_left_alone(angle: float) -> None:
    # seen from the left joint's marker (0), the right joint's (1) up to 119 degrees off the
    # head's right axis: a head turned far against the trunk, not a mirrored pair
    run, markers = _Run(), _pair(angle)
    for _ in range(5):
        assert run.step([-1, 0, 1], markers) == []


def test_the_threshold_is_120_degrees() -> None:
    assert math.degrees(math.acos(MIRRORED_COS)) == pytest.approx(120.0)
    run, markers = _Run(), _pair(121.0)
    assert [run.step([-1, 0, 1], markers) for _ in range(3)] == [[], [], [0]]


def test_the_mirror_must_last_with_the_same_markers() -> None:
    run, markers = _Run(), _pair(0.0)
    assert run.step(MIRRORED, markers) == []
    assert run.step(MIRRORED, markers) == []
    # same geometry, but the left joint's marker is another id: the count starts over
    assert run.step(MIRRORED, markers, ids=[10, 99]) == []
    assert run.step(MIRRORED, markers, ids=[10, 99]) == []
    assert run.step(MIRRORED, markers, ids=[10, 99]) == [0]


def test_an_interrupted_mirror_starts_counting_over() -> None:
    run, mirrored, right = _Run(), _pair(0.0), _pair(180.0)
    assert run.step(MIRRORED, mirrored) == []
    assert run.step(MIRRORED, mirrored) == []
    assert run.step(MIRRORED, right) == []  # the markers moved: this frame's pair is fine
    assert run.step(MIRRORED, mirrored) == []
    assert run.step(MIRRORED, mirrored) == []
    assert run.step(MIRRORED, mirrored) == [0]


@pytest.mark.parametrize("midx", [[-1, -1, 0], [-1, 1, -1], [-1, -1, -1]])
def test_no_swap_when_a_twin_is_unseen(midx: list[int]) -> None:
    run, markers = _Run(), _pair(0.0)
    for _ in range(5):
        assert run.step(midx, markers) == []


def test_the_skeletons_twin_pairs_are_the_shoulders_and_the_pelvis() -> None:
    sk = load_skeleton("paper-17")
    tp = build_topology(sk)
    pairs = {(sk.joints[a], sk.joints[b]) for a, b in zip(tp.chir_left, tp.chir_right, strict=True)}
    assert pairs == {("l_shoulder", "r_shoulder"), ("l_pelvis", "r_pelvis")}
