"""Wire messages of schema v1 (DESIGN.md), built from tracker results.

The live service and offline ``somtrack label`` both build their frames here, so the two can
never disagree. Messages are plain dicts ready for ``json.dumps``; the pydantic models in
``service.schema`` describe the same shapes for validation and the JSON Schema file.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from protocol.frames import Frame
from service import __version__
from service.tracking.skeleton import Skeleton
from service.tracking.types import FrameInput, JointStatus, SubjectState, TrackResult

SCHEMA_VERSION = 1
_STATUS = {int(s): s.name.lower() for s in JointStatus}
_STATE = {int(s): s.name.lower() for s in SubjectState}


def frame_to_input(frame: Frame) -> FrameInput:
    """Convert a parsed DTrack frame to tracker arrays (once, at the tracker's entry).

    Untracked bodies (quality < 0) are left out; markers keep the datagram's order.
    """
    markers = frame.markers
    bodies = [b for b in frame.bodies if b.quality >= 0]
    return FrameInput(
        frame=frame.frame,
        timestamp=frame.timestamp,
        marker_ids=np.fromiter((m.id for m in markers), np.int64, len(markers)),
        markers=np.array([m.position for m in markers], np.float64).reshape(-1, 3),
        body_ids=np.fromiter((b.id for b in bodies), np.int64, len(bodies)),
        body_positions=np.array([b.position for b in bodies], np.float64).reshape(-1, 3),
        body_rotations=np.array([b.rotation for b in bodies], np.float64).reshape(-1, 3, 3),
    )


def hello_message(skeleton: Skeleton) -> dict[str, Any]:
    return {
        "type": "hello",
        "schema": SCHEMA_VERSION,
        "server": f"somtrack {__version__}",
        "skeleton": {
            "name": skeleton.name,
            "joints": list(skeleton.joints),
            "segments": [list(s) for s in skeleton.segment_names],
        },
        "units": "mm",
    }


def _unit(value: float) -> float:
    """A confidence for the wire: NaN (no estimate) becomes 0, the rest is clipped to [0, 1]."""
    v = float(value)
    return round(min(max(v, 0.0), 1.0), 3) if math.isfinite(v) else 0.0


def _xyz(row: np.ndarray) -> list[float] | None:
    if not np.all(np.isfinite(row)):
        return None
    return [round(float(v), 3) for v in row]


def frame_message(
    inputs: FrameInput,
    result: TrackResult,
    skeleton: Skeleton,
    *,
    received: float,
    latency_ms: float,
) -> dict[str, Any]:
    """The ``frame`` message for one tracked frame (all subjects, all joints, unlabeled markers).

    Per-client filtering (subscriptions) works on this dict; see ``filter_message``.
    """
    subjects = []
    for subj in result.subjects:
        joints: dict[str, Any] = {}
        for j, name in enumerate(skeleton.joints):
            idx = int(subj.marker_index[j])
            status = int(subj.status[j])
            joints[name] = {
                "position": _xyz(subj.positions[j]),
                "marker": int(inputs.marker_ids[idx]) if idx >= 0 else None,
                "body": subj.body_id if j == skeleton.head and status == 0 else None,
                "status": _STATUS[status],
                "confidence": _unit(subj.joint_confidence[j]),
            }
        subjects.append(
            {
                "id": subj.subject_id,
                "state": _STATE[int(subj.state)],
                "confidence": _unit(subj.confidence),
                "joints": joints,
            }
        )
    unlabeled = [
        {"marker": int(inputs.marker_ids[i]), "position": _xyz(inputs.markers[i])}
        for i in result.unlabeled
    ]
    ts = inputs.timestamp
    return {
        "type": "frame",
        "schema": SCHEMA_VERSION,
        "frame": inputs.frame,
        "timestamp": ts if ts is None or math.isfinite(ts) else None,
        "received": received,
        "latency_ms": round(latency_ms, 4),
        "subjects": subjects,
        "unlabeled": unlabeled,
    }


def filter_message(
    message: dict[str, Any],
    *,
    subjects: frozenset[str] | None = None,
    joints: frozenset[str] | None = None,
    unlabeled: bool = True,
) -> dict[str, Any]:
    """A copy of a ``frame`` message restricted to a client's subscription (None = all)."""
    if subjects is None and joints is None and unlabeled:
        return message
    out = dict(message)
    subs = message["subjects"]
    if subjects is not None:
        subs = [s for s in subs if s["id"] in subjects]
    if joints is not None:
        subs = [
            {**s, "joints": {k: v for k, v in s["joints"].items() if k in joints}} for s in subs
        ]
    out["subjects"] = subs
    if not unlabeled:
        out["unlabeled"] = []
    return out
