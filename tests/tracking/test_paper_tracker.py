"""PaperTracker: states, labels while moving, occlusion, odd input, several subjects."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.factory import make_tracker
from service.tracking.paper_tracker import PaperTracker
from service.tracking.skeleton import Skeleton
from service.tracking.types import FrameInput, JointStatus, SubjectState

from .poses import Pose, make_pose


def _frame(
    n: int, pose: Pose, shift: np.ndarray | None = None, keep: np.ndarray | None = None
) -> FrameInput:
    shift = np.zeros(3) if shift is None else shift
    keep = np.ones(len(pose.markers), bool) if keep is None else keep
    ids = np.arange(len(pose.markers), dtype=np.int64)[keep] + 100
    return FrameInput(
        n,
        n / 60.0,
        ids,
        pose.markers[keep] + shift,
        np.array([7]),
        (pose.head_position + shift)[None],
        pose.head_rotation[None],
    )


def _correct(result_labels: np.ndarray, pose: Pose, keep: np.ndarray | None = None) -> int:
    truth = pose.labels()
    if keep is not None:  # indices into the kept markers
        remap = np.cumsum(keep) - 1
        truth = np.where((truth >= 0) & keep[np.maximum(truth, 0)], remap[truth], -1)
    return int(np.sum((result_labels == truth) & (truth >= 0)))


def test_initializes_then_tracks_a_moving_tpose(tpose: Pose, paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19, rate_hz=60)
    first = tracker.update(_frame(0, tpose))
    assert first.info == {"init:body-7": "pca"}
    subj = first.subjects[0]
    assert subj.subject_id == "body-7"
    assert subj.state == SubjectState.TRACKING
    for n in range(1, 40):
        res = tracker.update(_frame(n, tpose, shift=np.array([4.0 * n, -3.0 * n, 0.0])))
        subj = res.subjects[0]
        assert _correct(subj.marker_index, tpose) == paper19.n_joints - 1
        assert (subj.status == JointStatus.MEASURED).all()
        assert res.unlabeled.size == 0
    assert np.allclose(subj.positions[paper19.head], tpose.head_position + np.array([156, -117, 0]))
    assert 0.5 < subj.confidence <= 1.0


def test_occluded_marker_is_predicted_with_its_bone_length(tpose: Pose, paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19, rate_hz=60)
    tracker.update(_frame(0, tpose))
    wrist = paper19.index("l_wrist")
    keep = tpose.truth != wrist
    for n in range(1, 120):
        res = tracker.update(_frame(n, tpose, keep=keep))
    subj = res.subjects[0]
    assert subj.status[wrist] == JointStatus.PREDICTED
    assert subj.marker_index[wrist] == -1
    assert _correct(subj.marker_index, tpose, keep) == paper19.n_joints - 2
    elbow = paper19.index("l_elbow")
    true_len = np.linalg.norm(tpose.joints[wrist] - tpose.joints[elbow])
    got_len = np.linalg.norm(subj.positions[wrist] - subj.positions[elbow])
    assert got_len == pytest.approx(true_len, rel=0.05)
    assert subj.joint_confidence[wrist] < 0.1
    # the marker comes back where it was: measured again
    res = tracker.update(_frame(121, tpose))
    assert res.subjects[0].marker_index[wrist] == int(np.flatnonzero(tpose.truth == wrist)[0])


def test_ghost_pulls_the_paper_som_unless_gated(tpose: Pose, paper19: Skeleton) -> None:
    """The paper presents every marker: a ghost drags its nearest neuron off its marker."""
    paper = PaperTracker(paper19)
    gated = PaperTracker(paper19, stimulus_gate=300.0)
    for tracker in (paper, gated):
        tracker.update(_frame(0, tpose))
    f = _frame(1, tpose)
    forward = tpose.head_rotation @ paper19.head_axes[1]
    ghost = tpose.head_position + 600.0 * forward - [0.0, 0.0, 500.0]
    f = FrameInput(
        1,
        None,
        np.append(f.marker_ids, 999),
        np.vstack([f.markers, ghost]),
        f.body_ids,
        f.body_positions,
        f.body_rotations,
    )
    res = paper.update(f)
    assert len(tpose.markers) in res.unlabeled.tolist()
    assert res.unlabeled.size == 2  # the ghost stole a neuron's attention: one joint lost
    res = gated.update(f)
    assert res.unlabeled.tolist() == [len(tpose.markers)]
    assert _correct(res.subjects[0].marker_index, tpose) == paper19.n_joints - 1


def test_lost_after_markers_vanish_then_reinitializes(tpose: Pose, paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19, rate_hz=60, lost_after=0.1)
    tracker.update(_frame(0, tpose))
    none = np.zeros(len(tpose.markers), bool)
    states = [tracker.update(_frame(n, tpose, keep=none)).subjects[0].state for n in range(1, 10)]
    assert states[0] == SubjectState.TRACKING
    assert states[-1] == SubjectState.LOST
    res = tracker.update(_frame(10, tpose))
    assert res.reinitializations == 1
    assert res.subjects[0].state == SubjectState.TRACKING


@pytest.mark.parametrize("case", ["no-markers", "no-head", "nan-markers", "nan-head", "empty"])
def test_odd_input_never_raises(case: str, tpose: Pose, paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19)
    tracker.update(_frame(0, tpose))
    f = _frame(1, tpose)
    if case == "no-markers":
        f = FrameInput(
            1,
            None,
            np.zeros(0, np.int64),
            np.zeros((0, 3)),
            f.body_ids,
            f.body_positions,
            f.body_rotations,
        )
    elif case == "no-head":
        f = FrameInput(1, None, f.marker_ids, f.markers)
    elif case == "nan-markers":
        f.markers[::3] = np.nan
    elif case == "nan-head":
        f.body_positions[0, 1] = np.nan
    else:
        f = FrameInput(1, None, np.zeros(0, np.int64), np.zeros((0, 3)))
    res = tracker.update(f)
    assert len(res.subjects) == 1
    subj = res.subjects[0]
    assert subj.positions.shape == (paper19.n_joints, 3)
    if case == "nan-markers":
        assert not np.isin(np.flatnonzero(np.isnan(f.markers[:, 0])), subj.marker_index).any()
    if case in ("no-head", "nan-head", "empty"):
        assert (subj.status == JointStatus.PREDICTED).all()


def test_cold_start_without_markers_or_head(paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19)
    res = tracker.update(FrameInput(0, None, np.zeros(0, np.int64), np.zeros((0, 3))))
    assert res.subjects == []
    only_head = FrameInput(
        1,
        None,
        np.zeros(0, np.int64),
        np.zeros((0, 3)),
        np.array([3]),
        np.array([[0.0, 0, 1600]]),
        np.eye(3)[None],
    )
    subj = tracker.update(only_head).subjects[0]
    assert subj.state == SubjectState.INITIALIZING
    assert subj.status[paper19.head] == JointStatus.MEASURED
    assert (subj.status[1:] == JointStatus.MISSING).all()


def test_two_subjects_get_their_own_markers(paper19: Skeleton) -> None:
    a = make_pose(paper19, heading=0.2, origin=(-1000.0, 0.0, 0.0))
    b = make_pose(paper19, heading=2.9, origin=(1200.0, 300.0, 0.0), height=1650.0)
    markers = np.vstack([a.markers, b.markers])
    ids = np.arange(len(markers), dtype=np.int64)
    frame = FrameInput(
        0,
        None,
        ids,
        markers,
        np.array([1, 2]),
        np.vstack([a.head_position, b.head_position]),
        np.stack([a.head_rotation, b.head_rotation]),
    )
    tracker = make_tracker("paper", paper19, rate_hz=60.0)
    for _ in range(3):
        res = tracker.update(frame)
    sa, sb = res.subjects
    assert (sa.body_id, sb.body_id) == (1, 2)
    assert _correct(sa.marker_index, a) == paper19.n_joints - 1
    assert _correct(sb.marker_index - len(a.markers), b) == paper19.n_joints - 1


def test_reset_and_bad_options(tpose: Pose, paper19: Skeleton) -> None:
    tracker = PaperTracker(paper19, init="tree")
    tracker.update(_frame(0, tpose))
    tracker.reset()
    assert (
        tracker.update(FrameInput(0, None, np.zeros(0, np.int64), np.zeros((0, 3)))).subjects == []
    )
    with pytest.raises(ValueError, match="unknown init method 'x'"):
        PaperTracker(paper19, init="x")
    with pytest.raises(ValueError, match="rate_hz must be a positive number, got -1"):
        PaperTracker(paper19, rate_hz=-1)
    with pytest.raises(ValueError, match="epsilon must be in"):
        PaperTracker(paper19, epsilon=2.0)


def test_numerical_failure_is_reported_not_raised(
    tpose: Pose, paper19: Skeleton, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.tracking.paper_tracker as module

    def broken(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(module, "initialize", broken)
    res = PaperTracker(paper19).update(_frame(0, tpose))
    assert res.subjects[0].state == SubjectState.LOST
    assert res.info == {"error:body-7": "SVD did not converge"}
    assert res.unlabeled.size == len(tpose.markers)
