"""A limb folded back past a joint's bend limit: which swaps are made (robust.folds)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.tracking.robust.folds import fold_pairs, folded_swaps, reversed_ends
from service.tracking.robust.reid import free_adoptions
from service.tracking.skeleton import load_skeleton

# head, elbow, wrist, hand: one arm hanging off the head, the wrist limited to 120 degrees
PARENTS = np.array([-1, 0, 1, 2], np.int64)
FOREARM, HAND = 255.0, 110.0


def _arm(bend_deg: float) -> np.ndarray:
    """Markers of elbow, wrist, hand (mm) with the hand bent ``bend_deg`` off the forearm."""
    b = math.radians(bend_deg)
    wrist = np.array([FOREARM, 0.0, 0.0])
    hand = wrist + HAND * np.array([math.cos(b), math.sin(b), 0.0])
    return np.array([[0.0, 0.0, 0.0], wrist, hand])


class _Run:
    """folded_swaps called frame after frame with its counters, like the tracker does."""

    def __init__(self, expected: float = FOREARM) -> None:
        self.joints, self.children, self.cos = fold_pairs(
            PARENTS, np.array([180.0, 180.0, 120.0, 180.0])
        )
        self.expected = np.full(self.joints.shape[0], expected)
        self.count = np.zeros(self.joints.shape[0], np.int64)
        self.held = np.full((self.joints.shape[0], 2), -1, np.int64)

    def step(self, midx: list[int], markers: np.ndarray, born: list[float],
             ids: list[int] | None = None,
             parent_confirmed: bool = False) -> list[int]:  # fmt: skip
        out = folded_swaps(
            np.array(midx, np.int64), markers, np.array(ids or [10, 11, 12], np.int64),
            np.array(born, np.float64), PARENTS, self.joints, self.children, self.cos,
            self.expected, self.count, self.held, 3,
            np.full(self.joints.shape[0], parent_confirmed),
        )  # fmt: skip
        return list(out.tolist())


def test_pairs_are_the_children_of_limited_joints_below_a_parent_marker() -> None:
    joints, children, cos = fold_pairs(PARENTS, np.array([180.0, 90.0, 120.0, 180.0]))
    # the elbow (1) hangs off the head: no parent marker to measure its bend from
    assert joints.tolist() == [2]
    assert children.tolist() == [3]
    assert cos[0] == pytest.approx(-0.5)
    sk = load_skeleton("paper-17")
    joints, children, _ = fold_pairs(sk.parents, sk.max_bend)
    names = {(sk.joints[w], sk.joints[c]) for w, c in zip(joints, children, strict=True)}
    assert names == {("l_wrist", "l_hand"), ("r_wrist", "r_hand")}


@pytest.mark.parametrize("bend", [0.0, 50.0, 105.0])
def test_a_limb_within_its_range_is_left_alone(bend: float) -> None:
    run, arm = _Run(), _arm(bend)
    for _ in range(5):
        # the hand's marker (2) the newer one: only the fold itself may trigger
        assert run.step([-1, 0, 1, 2], arm, [0.0, 0.0, 1.0]) == []


# wrist joint on the hand's marker (2), hand joint on the wrist's (1): the wrist's came back
# later (a shift), or both came into view in the same frame (an arm back from a long gap)
@pytest.mark.parametrize("born", [[0.0, 1.0, 0.0], [0.0, 1.0, 1.0]], ids=["later", "together"])
def test_a_shifted_hand_marker_is_swapped_back_after_three_folded_frames(born: list[float]) -> None:
    run, arm = _Run(), _arm(50.0)
    shifted = [-1, 0, 2, 1]
    assert run.step(shifted, arm, born) == []
    assert run.step(shifted, arm, born) == []
    assert run.step(shifted, arm, born) == [0]
    assert run.count.tolist() == [0]  # and counting starts over


def test_the_fold_must_last_with_the_same_markers() -> None:
    run, arm = _Run(), _arm(50.0)
    assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0]) == []
    assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0]) == []
    # same geometry, but the hand joint's marker is another id: the count starts over
    assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0], ids=[10, 99, 12]) == []
    assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0], ids=[10, 99, 12]) == []
    assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0], ids=[10, 99, 12]) == [0]


def test_no_swap_when_the_childs_marker_is_the_older_one() -> None:
    # a newer marker folding the limb at the joint (a spare taken by the wrist) is not undone
    # by giving the hand's old marker to the wrist
    run, arm = _Run(), _arm(50.0)
    for _ in range(5):
        assert run.step([-1, 0, 2, 1], arm, [0.0, 0.0, 1.0]) == []


def test_the_age_test_is_waived_where_the_parent_marker_is_confirmed() -> None:
    # the child holds the older marker (the wrist's came back first and the hand took it, then
    # the hand's came back and the wrist took it); the elbow's marker confirmed by the state-free
    # solve: the bend is measured from a right parent, and the shift is undone
    run, arm = _Run(), _arm(50.0)
    steps = [run.step([-1, 0, 2, 1], arm, [0.0, 0.0, 1.0], parent_confirmed=True) for _ in range(3)]
    assert steps == [[], [], [0]]
    # the waiver lifts the age test only: an arm within its range is still left alone
    run, arm = _Run(), _arm(50.0)
    for _ in range(5):
        assert run.step([-1, 0, 1, 2], arm, [0.0, 1.0, 0.0], parent_confirmed=True) == []


def test_no_swap_when_the_swapped_bone_fits_the_expected_length_worse() -> None:
    # expected forearm as long as elbow -> hand marker: the present labeling fits it better
    run, arm = _Run(expected=float(np.linalg.norm(_arm(50.0)[2]))), _arm(50.0)
    for _ in range(5):
        assert run.step([-1, 0, 2, 1], arm, [0.0, 1.0, 0.0]) == []


def test_no_swap_when_a_joint_is_unseen() -> None:
    run, arm = _Run(), _arm(50.0)
    for _ in range(5):
        assert run.step([-1, -1, 2, 1], arm, [0.0, 1.0, 0.0]) == []


# the tracker measures bends from the limited joints' parents: here the wrist's, the elbow (1),
# which takes the state-free solve's marker where tracking leaves it unseen
FOLD_PARENT = np.array([False, True, False, False])


def anchor_parents(midx: np.ndarray, fidx: np.ndarray) -> np.ndarray:
    return np.asarray(free_adoptions(midx, fidx, FOLD_PARENT))


def test_an_unseen_parent_is_anchored_on_the_state_free_marker() -> None:
    midx = np.array([-1, -1, 2, 1], np.int64)
    out = anchor_parents(midx, np.array([-1, 0, 1, 2], np.int64))
    assert out.tolist() == [-1, 0, 2, 1]
    assert midx.tolist() == [-1, -1, 2, 1]  # the tracked labeling itself is left as it was


def test_no_anchor_on_a_marker_a_joint_holds_or_for_a_seen_parent() -> None:
    free_ = np.array([-1, 0, 1, 2], np.int64)
    # the state-free elbow is the marker the tracked hand holds
    held = np.array([-1, -1, 2, 1], np.int64)
    out = anchor_parents(held, np.array([-1, 1, 2, 0], np.int64))
    assert out.tolist() == held.tolist()
    seen = np.array([-1, 3, 2, 1], np.int64)
    assert anchor_parents(seen, free_).tolist() == seen.tolist()
    none = np.full(4, -1, np.int64)
    assert anchor_parents(held, none).tolist() == held.tolist()


# head, pelvis, knee, ankle, foot: one leg; the foot's mean-pose bone points forward (+y) and
# down, the head's axes and rotation the room's
LEG = np.array([-1, 0, 1, 2, 3], np.int64)
FEET, ROOTS = np.array([4], np.int64), np.array([1], np.int64)
FORWARD = np.array([[0.0, 0.8, -0.6]])
UPRIGHT_COS = math.cos(math.radians(45.0))
STANDING = np.array([0.0, 0.0, 1700.0])  # the head, over the pelvis
LYING = np.array([0.0, -900.0, 1100.0])  # the head, 84 degrees from the pelvis' vertical


def _leg() -> np.ndarray:
    """Markers of pelvis, knee, ankle (400 mm below it) and toe (130 mm forward), mm."""
    return np.array([[0.0, 0.0, 1000.0], [0.0, 0.0, 500.0], [0.0, 0.0, 100.0],
                     [0.0, 130.0, 60.0]])  # fmt: skip


class _Feet:
    """reversed_ends called frame after frame with its counters, like the tracker does."""

    def __init__(self, frames: int = 4) -> None:
        self.count = np.zeros(1, np.int64)
        self.frames = frames

    def step(self, midx: list[int], markers: np.ndarray, head: np.ndarray = STANDING,
             rot: np.ndarray | None = None) -> list[int]:  # fmt: skip
        out = reversed_ends(
            np.array(midx, np.int64), markers, FEET, ROOTS, LEG, FORWARD, head,
            np.eye(3) if rot is None else rot, np.eye(3), UPRIGHT_COS, self.count, self.frames,
        )  # fmt: skip
        return list(out.tolist())


SWAPPED = [-1, 0, 1, 3, 2]  # the ankle on the toe marker, the foot on the ankle's
RIGHT = [-1, 0, 1, 2, 3]


def test_an_ankle_and_foot_swapped_are_swapped_back_after_the_frames() -> None:
    run, leg = _Feet(), _leg()
    assert [run.step(SWAPPED, leg) for _ in range(4)] == [[], [], [], [0]]
    assert run.count.tolist() == [0]  # and counting starts over


def test_a_foot_pointing_forward_is_left_alone() -> None:
    run, leg = _Feet(), _leg()
    for _ in range(8):
        assert run.step(RIGHT, leg) == []
    # pointing sideways (cosine 0 with the mean pose's direction) is no reversal either
    side = leg.copy()
    side[3] = (130.0, 0.0, 100.0)
    for _ in range(8):
        assert run.step(RIGHT, side) == []


def test_a_frame_with_the_foot_forward_starts_the_count_over() -> None:
    run, leg = _Feet(), _leg()
    for _ in range(3):  # a step back, then forward again
        assert run.step(SWAPPED, leg) == []
    assert run.step(RIGHT, leg) == []
    assert [run.step(SWAPPED, leg) for _ in range(4)] == [[], [], [], [0]]


def test_a_hidden_ankle_or_foot_pauses_the_count() -> None:
    # the ankle's marker hidden for a while and back (under a new id): the frames without it
    # say nothing about the direction, and the count goes on from where it was
    run, leg = _Feet(), _leg()
    assert [run.step(SWAPPED, leg) for _ in range(2)] == [[], []]
    for _ in range(5):
        assert run.step([-1, 0, 1, -1, 2], leg) == []
        assert run.step([-1, 0, 1, 3, -1], leg) == []
    assert run.count.tolist() == [2]
    assert [run.step(SWAPPED, leg) for _ in range(2)] == [[], [0]]


def test_the_direction_turns_with_the_head() -> None:
    # the head turned to face -y: the same toe, 130 mm along +y, now points back
    run, leg = _Feet(), _leg()
    back = np.diag([-1.0, -1.0, 1.0])
    assert [run.step(RIGHT, leg, rot=back) for _ in range(4)] == [[], [], [], [0]]


def test_no_swap_unless_upright() -> None:
    run, leg = _Feet(), _leg()
    for _ in range(8):
        assert run.step(SWAPPED, leg, head=LYING) == []
    # lying between frames pointing back starts the count over
    assert [run.step(SWAPPED, leg) for _ in range(3)] == [[], [], []]
    assert run.step(SWAPPED, leg, head=LYING) == []
    assert [run.step(SWAPPED, leg) for _ in range(4)] == [[], [], [], [0]]
    run = _Feet()
    for _ in range(8):  # no pelvis marker: nothing tells whether the subject stands
        assert run.step([-1, -1, 1, 3, 2], leg) == []
