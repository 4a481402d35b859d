"""Which corrections the state-free labeling proposes (service.tracking.robust.reid)."""

from __future__ import annotations

import numpy as np

from service.tracking.robust.reid import (
    relabelings,
    replacement_joints,
    same_labels,
    with_swap_parent,
)


def _a(*xs: int) -> np.ndarray:
    return np.array(xs, np.int64)


def test_a_swap_is_one_group_and_adds_no_marker() -> None:
    (hyb,) = relabelings(_a(-1, 3, 4, -1), _a(-1, 4, 3, 8))
    np.testing.assert_array_equal(hyb, [-1, 4, 3, -1])  # marker 8 is not tracking's: not added


def test_a_joint_left_empty_takes_the_free_solve_marker_tracking_leaves_unlabeled() -> None:
    # joint 1 (an occluded hip) holds marker 7 (the wrist's), joint 2 (the wrist) none; the
    # state-free solve: hip = 9 (unlabeled by tracking), wrist = 7
    (hyb,) = relabelings(_a(-1, 7, -1, 2), _a(-1, 9, 7, 2))
    np.testing.assert_array_equal(hyb, [-1, 9, 7, 2])


def test_a_shift_leaves_the_joint_empty_when_the_free_solve_has_nothing_for_it() -> None:
    (hyb,) = relabelings(_a(-1, 7, -1), _a(-1, -1, 7))
    np.testing.assert_array_equal(hyb, [-1, -1, 7])


# head, shoulder, elbow, wrist, hand: one arm
ARM = _a(-1, 0, 1, 2, 3)


def test_a_joint_child_swap_takes_the_parent_the_state_free_solve_gives() -> None:
    # tracking: elbow unseen, wrist on the hand's marker (5), hand on the wrist's (4); the
    # state-free solve: elbow 9 (unlabeled by tracking), wrist 4, hand 5
    tracked, free_ = _a(-1, 2, -1, 5, 4), _a(-1, 2, 9, 4, 5)
    (hyb,) = relabelings(tracked, free_)
    np.testing.assert_array_equal(hyb, [-1, 2, -1, 4, 5])  # the swap alone adds no marker
    np.testing.assert_array_equal(with_swap_parent(hyb, tracked, free_, ARM), [-1, 2, 9, 4, 5])


def test_the_parent_is_added_only_to_a_joint_child_swap() -> None:
    free_ = _a(-1, 2, 9, 4, 5)
    # the parent seen by tracking: nothing to add
    seen = _a(-1, 2, 7, 5, 4)
    np.testing.assert_array_equal(with_swap_parent(_a(-1, 2, 7, 4, 5), seen, free_, ARM),
                                  [-1, 2, 7, 4, 5])  # fmt: skip
    # a swap of two joints that are not parent and child (shoulder and wrist)
    tracked = _a(-1, 4, -1, 2, -1)
    np.testing.assert_array_equal(with_swap_parent(_a(-1, 2, -1, 4, -1), tracked, free_, ARM),
                                  [-1, 2, -1, 4, -1])  # fmt: skip
    # the state-free parent marker already held by a joint
    tracked = _a(-1, 9, -1, 5, 4)
    np.testing.assert_array_equal(with_swap_parent(_a(-1, 9, -1, 4, 5), tracked, free_, ARM),
                                  [-1, 9, -1, 4, 5])  # fmt: skip


def test_no_move_no_proposal() -> None:
    assert relabelings(_a(-1, 3, 4), _a(-1, 3, -1)) == []


def test_one_labeling_proposes_nothing() -> None:
    """The tracker skips both proposal kinds where :func:`same_labels` holds."""
    rng = np.random.default_rng(0)
    none = np.zeros(0, np.int64)
    for _ in range(300):
        tracked = rng.integers(-1, 6, 7)
        tracked[0] = -1
        assert same_labels(tracked, tracked.copy())
        assert relabelings(tracked, tracked.copy()) == []
        agree_n = np.zeros(7, np.int64)
        ids = np.arange(6, dtype=np.int64)
        assert replacement_joints(tracked, tracked.copy(), agree_n, 3, ids, none, none).size == 0
        other = tracked.copy()
        other[rng.integers(1, 7)] = 9
        assert not same_labels(tracked, other)
