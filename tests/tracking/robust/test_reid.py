"""Which corrections the state-free labeling proposes (service.tracking.robust.reid)."""

from __future__ import annotations

import numpy as np

from service.tracking.robust.reid import relabelings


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


def test_no_move_no_proposal() -> None:
    assert relabelings(_a(-1, 3, 4), _a(-1, 3, -1)) == []
