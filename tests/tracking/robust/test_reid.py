"""Which corrections the state-free labeling proposes (service.tracking.robust.reid)."""

from __future__ import annotations

import numpy as np

from service.tracking.robust.reid import (
    confirmed_ids_kept,
    moves_confirmed,
    relabelings,
    replacement_joints,
    same_labels,
    takes_only_unconfirmed_torso,
    taught_by_moved,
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


def _kept(
    tracked: np.ndarray,
    *,
    ids: np.ndarray | None = None,
    available: np.ndarray | None = None,
    agree_n: np.ndarray | None = None,
    offered: bool = True,
) -> np.ndarray:
    """Three joints (head, shoulder, elbow), markers 0-2 with ids 10-12; the shoulder last held
    id 11 (marker 1), the elbow id 12 (marker 2), both confirmed 30 frames."""
    ids = _a(10, 11, 12) if ids is None else ids
    available = np.ones(ids.shape[0], np.bool_) if available is None else available
    agree_n = _a(0, 30, 30) if agree_n is None else agree_n
    cidx = _a(-1, -1, -1, -1, 1, 0, -1, 2, 1).reshape(3, 3)
    unary = np.where(cidx >= 0, 1.0, np.inf)
    unary[:, 0] = 2.0  # "not seen"
    if not offered:
        unary[1, 1] = np.inf
    return np.asarray(
        confirmed_ids_kept(tracked, ids, available, _a(-1, 11, 12), agree_n, 30.0, cidx, unary)
    )


def test_a_joint_left_empty_keeps_the_marker_its_confirmed_id_continues() -> None:
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2)), [-1, 1, 2])


def test_the_marker_is_kept_wherever_it_is_in_the_frame() -> None:
    # the same ids in another order: marker 0 now carries the shoulder's id
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2), ids=_a(11, 10, 12)), [-1, 0, 2])


def test_an_id_confirmed_too_briefly_is_not_kept() -> None:
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2), agree_n=_a(0, 29, 30)), [-1, -1, 2])


def test_a_marker_the_tracking_problem_does_not_offer_is_not_kept() -> None:
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2), offered=False), [-1, -1, 2])


def test_a_marker_another_joint_or_subject_holds_is_not_kept() -> None:
    np.testing.assert_array_equal(_kept(_a(-1, -1, 1)), [-1, -1, 1])  # the elbow holds it
    gone = np.array([True, False, True])  # another subject's
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2), available=gone), [-1, -1, 2])


def test_a_vanished_id_keeps_nothing() -> None:
    np.testing.assert_array_equal(_kept(_a(-1, -1, 2), ids=_a(10, 13, 12)), [-1, -1, 2])


def test_a_move_may_not_give_away_a_confirmed_marker() -> None:
    # markers 4-6 carry ids 14-16; the wrist (joint 2) held id 15 (marker 5) for 30 agreed
    # frames; the move gives that marker to the elbow
    ids, lost = _a(10, 11, 12, 13, 14, 15, 16), _a(-1, 14, 15, 16)
    tracked, agree_n = _a(-1, 4, 5, 6), _a(0, 30, 30, 2)
    assert moves_confirmed(_a(-1, 5, 6, -1), tracked, ids, lost, agree_n, 30.0)
    assert not moves_confirmed(_a(-1, 5, 6, -1), tracked, ids, lost, _a(0, 30, 29, 2), 30.0)


def test_a_move_may_take_a_marker_from_a_joint_that_never_confirmed_it() -> None:
    ids, lost = _a(10, 11, 12, 13, 14, 15, 16), _a(-1, 14, 15, 16)
    tracked, agree_n = _a(-1, 4, 5, 6), _a(0, 30, 30, 2)
    # the hand (joint 3, 2 frames) gives marker 6 to the wrist; the wrist's 5 goes nowhere
    assert not moves_confirmed(_a(-1, 4, 6, -1), tracked, ids, lost, agree_n, 30.0)
    # dropping a confirmed marker without giving it to anyone is no move of it (the torso
    # guard, empties_confirmed, is the rule for that)
    assert not moves_confirmed(_a(-1, 4, -1, 6), tracked, ids, lost, agree_n, 30.0)
    # the wrist confirmed id 15 (marker 5, now the shoulder's) but holds marker 4 (id 14) this
    # frame: its confirmation says nothing about marker 4, which the move gives to the hand
    tracked, lost = _a(-1, 5, 4, 6), _a(-1, 15, 15, 16)
    assert not moves_confirmed(_a(-1, 5, 6, 4), tracked, ids, lost, _a(0, 0, 30, 2), 30.0)
    assert moves_confirmed(_a(-1, 5, 6, 4), tracked, ids, _a(-1, 15, 14, 16), agree_n, 30.0)


def test_a_joint_whose_marker_a_move_gives_away_forgets_what_it_learned_from_it() -> None:
    # joints: head, pelvis (held marker 7, the wrist's), wrist (none), knee (marker 3); the
    # move gives 7 to the wrist and leaves the pelvis empty
    tracked, adopted = _a(-1, 7, -1, 3), _a(-1, -1, 7, 3)
    count = np.array([0.0, 1.0, 0.0, 40.0])
    # the pelvis' one measurement (the start's) is the marker's, agreed or not
    np.testing.assert_array_equal(
        taught_by_moved(tracked, adopted, count, _a(0, 0, 0, 40)), [False, True, False, False]
    )
    # measured 12 times while holding it agreed 11: all the marker's (with the start's one)
    np.testing.assert_array_equal(
        taught_by_moved(tracked, adopted, np.array([0.0, 12.0, 0, 40]), _a(0, 11, 0, 40)),
        [False, True, False, False],
    )
    # measured more often than that: it knew the bone before (another marker taught it)
    assert not taught_by_moved(
        tracked, adopted, np.array([0.0, 13.0, 0, 40]), _a(0, 11, 0, 40)
    ).any()
    # never measured: nothing to forget
    assert not taught_by_moved(tracked, adopted, np.zeros(4), _a(0, 0, 0, 40)).any()


def test_a_joint_whose_marker_goes_nowhere_forgets_nothing() -> None:
    count, agree_n = np.array([0.0, 1.0, 1.0, 1.0]), _a(0, 0, 0, 0)
    # the pelvis drops marker 7 (no joint takes it) and the wrist takes marker 5
    assert not taught_by_moved(_a(-1, 7, -1, 3), _a(-1, -1, 5, 3), count, agree_n).any()
    # a swap gives each joint's marker to the other: both forget
    np.testing.assert_array_equal(
        taught_by_moved(_a(-1, 7, 5, 3), _a(-1, 5, 7, 3), count, agree_n),
        [False, True, True, False],
    )


def test_a_move_from_unconfirmed_torso_joints_only_is_told_apart() -> None:
    # joints: head, pelvis (torso, holds marker 7, the wrist's), wrist (none), knee (marker 3)
    torso = np.array([False, True, False, False])
    tracked, proposed = _a(-1, 7, -1, 3), _a(-1, -1, 7, 3)
    assert takes_only_unconfirmed_torso(proposed, tracked, _a(0, 0, 0, 40), torso)
    # the state-free solve confirmed the pelvis' marker once: not this rule's move
    assert not takes_only_unconfirmed_torso(proposed, tracked, _a(0, 1, 0, 40), torso)
    # the move also takes the knee's marker (a limb joint): not this rule's move
    assert not takes_only_unconfirmed_torso(_a(-1, -1, 7, 9), tracked, _a(0, 0, 0, 0), torso)
    # nothing taken from anyone (the wrist only fills): no move
    assert not takes_only_unconfirmed_torso(_a(-1, 7, 5, 3), tracked, _a(0, 0, 0, 0), torso)
