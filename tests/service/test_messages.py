"""service.messages: the schema v1 dicts that both `serve` and `label` send."""

from __future__ import annotations

import json

import numpy as np

from protocol import Body, Frame, Marker
from service.messages import filter_message, frame_message, frame_to_input, hello_message
from service.tracking.skeleton import load_skeleton
from service.tracking.types import JointStatus, SubjectResult, SubjectState, TrackResult

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _frame() -> Frame:
    return Frame(
        frame=7,
        timestamp=12.5,
        bodies=(
            Body(id=1, quality=1.0, position=(0.0, 0.0, 1700.0), rotation=IDENTITY),
            Body(id=2, quality=-1.0, position=(0.0, 0.0, 0.0), rotation=IDENTITY),
        ),
        markers=(
            Marker(id=31, quality=1.0, position=(1.0, 2.0, 3.0)),
            Marker(id=17, quality=1.0, position=(4.0, 5.0, 6.0)),
        ),
    )


def test_frame_to_input_keeps_marker_order_and_drops_untracked_bodies() -> None:
    inputs = frame_to_input(_frame())
    assert inputs.marker_ids.tolist() == [31, 17]
    assert inputs.markers.shape == (2, 3)
    assert inputs.body_ids.tolist() == [1]
    assert inputs.body_rotations.shape == (1, 3, 3)


def test_frame_message_maps_markers_and_cleans_non_finite_values() -> None:
    skeleton = load_skeleton("paper-17")
    inputs = frame_to_input(_frame())
    n = skeleton.n_joints
    positions = np.zeros((n, 3))
    positions[2] = np.nan
    marker_index = np.full(n, -1, np.int64)
    marker_index[1] = 1
    status = np.full(n, int(JointStatus.PREDICTED), np.int64)
    status[0] = status[1] = int(JointStatus.MEASURED)
    status[2] = int(JointStatus.MISSING)
    conf = np.full(n, 0.5)
    conf[2] = np.nan
    subject = SubjectResult(
        body_id=1,
        state=SubjectState.TRACKING,
        confidence=float("nan"),
        positions=positions,
        marker_index=marker_index,
        status=status,
        joint_confidence=conf,
    )
    result = TrackResult(frame=7, subjects=[subject], unlabeled=np.array([0], np.int64))
    msg = frame_message(inputs, result, skeleton, received=1.0, latency_ms=0.25)
    json.dumps(msg, allow_nan=False)  # the wire never carries NaN
    joints = msg["subjects"][0]["joints"]
    assert msg["subjects"][0]["id"] == "body-1"
    assert msg["subjects"][0]["confidence"] == 0.0
    assert joints["head"]["body"] == 1
    assert joints[skeleton.joints[1]]["marker"] == 17
    assert joints[skeleton.joints[2]] | {} == {
        "position": None,
        "marker": None,
        "body": None,
        "status": "missing",
        "confidence": 0.0,
    }
    assert msg["unlabeled"] == [{"marker": 31, "position": [1.0, 2.0, 3.0]}]

    only = filter_message(msg, joints=frozenset({"head"}), unlabeled=False)
    assert list(only["subjects"][0]["joints"]) == ["head"]
    assert only["unlabeled"] == []
    assert filter_message(msg, subjects=frozenset({"body-9"}))["subjects"] == []


def test_hello_lists_joints_and_segments() -> None:
    skeleton = load_skeleton("paper-19")
    hello = hello_message(skeleton)
    assert hello["skeleton"]["joints"][0] == "head"
    assert ["l_wrist", "l_hand"] in hello["skeleton"]["segments"]
    assert len(hello["skeleton"]["segments"]) == skeleton.n_joints - 1
