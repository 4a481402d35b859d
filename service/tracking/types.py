"""The contract between the tracker and everything around it.

The service (and offline ``label``) converts each DTrack frame once into a :class:`FrameInput`,
calls ``tracker.update(frame_input)`` and turns the :class:`TrackResult` into wire messages.
Nothing in here knows about sockets, JSON or the DTrack text format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from service.tracking.skeleton import Skeleton

#: The paper tracker's initializers (``--init``); here, not in ``init.py``, so that building the
#: CLI does not import scipy.
INIT_METHODS: tuple[str, ...] = ("auto", "pca", "tree")

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class JointStatus(IntEnum):
    """Per-joint status codes; ``name.lower()`` is the wire string."""

    MEASURED = 0  # a marker (or the head body) gives this joint in this frame
    PREDICTED = 1  # occluded, the position is an estimate
    MISSING = 2  # no estimate at all


class SubjectState(IntEnum):
    """Per-subject tracker state; ``name.lower()`` is the wire string."""

    INITIALIZING = 0
    TRACKING = 1
    LOST = 2


@dataclass(frozen=True, slots=True)
class FrameInput:
    """One DTrack frame as arrays.

    marker_ids : (n,) int64, DTrack 3d marker ids of this datagram
    markers : (n, 3) float64, mm, room coordinates
    body_ids : (b,) int64, DTrack 6d body ids of the *tracked* bodies (quality >= 0)
    body_positions : (b, 3) float64, mm
    body_rotations : (b, 3, 3) float64, ``room = R @ body + position``
    timestamp : seconds (DTrack ``ts``), or None when the datagram had none
    """

    frame: int
    timestamp: float | None
    marker_ids: IntArray
    markers: FloatArray
    body_ids: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    body_positions: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    body_rotations: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 3)))


@dataclass(slots=True)
class SubjectResult:
    """The skeleton of one person (one head body) in one frame.

    positions : (J, 3) float64, mm; NaN rows where status is MISSING
    marker_index : (J,) int64, index into ``FrameInput.markers`` or -1
    status : (J,) int64, :class:`JointStatus` codes
    joint_confidence : (J,) float64 in [0, 1]
    body_id : the 6d body id that is this subject's head
    """

    body_id: int
    state: SubjectState
    confidence: float
    positions: FloatArray
    marker_index: IntArray
    status: IntArray
    joint_confidence: FloatArray

    @property
    def subject_id(self) -> str:
        return f"body-{self.body_id}"


@dataclass(slots=True)
class TrackResult:
    """What one ``update`` call returns.

    unlabeled : (k,) int64, indices into ``FrameInput.markers`` assigned to no joint
    reinitializations : how many re-initializations happened during this update (for the counter)
    """

    frame: int
    subjects: list[SubjectResult]
    unlabeled: IntArray
    reinitializations: int = 0
    info: dict[str, object] = field(default_factory=dict)


class Tracker(Protocol):
    """Every tracker (``paper``, ``robust``) has this shape."""

    skeleton: Skeleton

    def update(self, frame: FrameInput) -> TrackResult:
        """Label one frame. Never raises on odd input (no markers, no head, NaNs)."""
        ...

    def reset(self) -> None:
        """Forget all state, as after a restart of the source."""
        ...
