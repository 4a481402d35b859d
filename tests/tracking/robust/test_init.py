"""The start's labeling carried from one frame to the next (service.tracking.robust.init)."""

from __future__ import annotations

import numpy as np

from service.tracking.robust.init import carried_labeling, marker_changed_joints

NAN = np.nan
# head, knee, ankle, foot: last frame's positions (mm), the head row unused
PREV = np.array([[0.0, 0.0, 1700.0], [0.0, 0.0, 500.0], [0.0, 0.0, 80.0], [0.0, 150.0, 30.0]])


def test_each_joint_takes_the_marker_at_its_last_position() -> None:
    # this frame: the ankle's marker hidden; knee and foot markers moved a little, shuffled
    markers = np.array([[0.0, 152.0, 31.0], [1.0, 0.0, 502.0]])
    out = carried_labeling(PREV, markers, tol=20.0)
    assert out.tolist() == [-1, 1, -1, 0]


def test_a_marker_nearer_another_joint_or_too_far_is_not_carried() -> None:
    # one marker between where the ankle and the foot were (63 / 95 mm): nearest the ankle's
    # place, it is the ankle's and the foot gets nothing; the knee's moved 60 mm
    markers = np.array([[0.0, 60.0, 60.0], [0.0, 0.0, 560.0]])
    out = carried_labeling(PREV, markers, tol=100.0)
    assert out.tolist() == [-1, 1, 0, -1]
    # both beyond a 50 mm tolerance
    out = carried_labeling(PREV, markers, tol=50.0)
    assert out.tolist() == [-1, -1, -1, -1]


def test_unseen_joints_and_invalid_markers_are_skipped() -> None:
    prev = PREV.copy()
    prev[2] = NAN  # the ankle unseen last frame
    markers = np.array([[NAN, NAN, NAN], [0.0, 0.0, 81.0], [0.0, 150.0, 30.0]])
    # the marker at the ankle's old place has no joint to go to but the foot, which is nearer
    # its own marker: nothing for it
    out = carried_labeling(prev, markers, tol=200.0)
    assert out.tolist() == [-1, -1, -1, 2]


def test_a_marker_that_moved_to_another_joint_is_a_change() -> None:
    markers = np.array([[0.0, 150.0, 31.0], [0.0, 0.0, 501.0]])
    # this frame's labeling gives the foot's marker (0) to the ankle: a change
    assert marker_changed_joints(np.array([-1, 1, 0, -1]), markers, PREV, tol=20.0)
    # ... to the foot itself, or only a dropout: no change
    assert not marker_changed_joints(np.array([-1, 1, -1, 0]), markers, PREV, tol=20.0)
    assert not marker_changed_joints(np.array([-1, 1, -1, -1]), markers, PREV, tol=20.0)
    # a marker far from every last position says nothing
    far = np.array([[0.0, 600.0, 31.0], [0.0, 0.0, 501.0]])
    assert not marker_changed_joints(np.array([-1, 1, 0, -1]), far, PREV, tol=20.0)
