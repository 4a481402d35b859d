"""The paper's tracker (the ``paper`` baseline): initializer + SOM per subject.

Theory of operation
-------------------
Every tracked 6DOF body is one subject's head (``head_ids`` restricts which). Each frame:

1. finite markers are split between the subjects present: each goes to the subject whose
   skeleton (its SOM prototypes, or its head's vertical line before initialization) is nearest;
2. a subject that is ``initializing`` or ``lost`` runs the initializer on its markers
   (``init``: auto / pca / tree, :mod:`service.tracking.init`); on success it becomes
   ``tracking`` and the initial pose becomes the SOM's prototypes and the reference model's
   bone lengths;
3. a ``tracking`` subject clamps the head neuron to its body, adapts the SOM to its markers
   (paper section 5), labels joints by nearest neighbour within ``gate`` mm (each marker used
   once), and gives joints without a marker their reference bone length back (``predicted``);
4. when fewer than ``min_measured`` of the joints have a marker for ``lost_after`` seconds the
   subject is ``lost`` and re-initializes on the next frame (counted in ``reinitializations``).

A subject whose head body is not tracked in a frame keeps its last skeleton (``predicted``) and
is ``lost`` after ``lost_after`` seconds. ``update`` never raises on odd input: no markers, no
head, NaNs, a degenerate cloud (the last resort catches numerical errors and reports the subject
lost, with the reason in ``TrackResult.info``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from service.tracking.anthropometry import Anthropometry
from service.tracking.init import METHODS, InitResult, initialize
from service.tracking.skeleton import Skeleton
from service.tracking.som import (
    SelfOrganizingMap,
    match_nearest,
    pairwise_sq_distances,
    restore_lengths,
    warm_up,
)
from service.tracking.types import (
    FrameInput,
    JointStatus,
    SubjectResult,
    SubjectState,
    TrackResult,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

DEFAULT_RATE_HZ = 60.0


@dataclass(slots=True)
class _Subject:
    body_id: int
    state: SubjectState = SubjectState.INITIALIZING
    som: SelfOrganizingMap | None = None
    lengths: FloatArray | None = None  # (J,) reference bone length per child joint, mm
    positions: FloatArray | None = None  # (J, 3) last output
    occluded: IntArray | None = None  # (J,) frames since each joint last had a marker
    bad_frames: int = 0
    absent_frames: int = 0
    init_method: str = ""
    was_tracking: bool = False
    history: list[str] = field(default_factory=list)


class PaperTracker:
    """Paper sections 4 and 5 as a :class:`service.tracking.types.Tracker`.

    Parameters: ``rate_hz`` nominal frame rate (None: 60 Hz for the time-based thresholds);
    ``init`` "auto" | "pca" | "tree"; ``anthropometry`` measurements for the tree (None:
    estimated from the head body's height); ``epsilon``, ``epsilon_others``, ``sigma`` (mm),
    ``iterations`` the SOM's parameters; ``gate`` (mm) the farthest a marker may be from its
    neuron to be labeled; ``min_measured`` fraction of joints below which a frame is bad;
    ``lost_after`` (s) bad frames before the subject is lost; ``head_ids`` the 6d bodies that are
    heads (None: every tracked body); ``constraints`` the tree's additional constraints;
    ``stimulus_gate`` (mm) present only markers that near a neuron to the SOM (None: all, as the
    paper does).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        *,
        rate_hz: float | None = None,
        init: str = "auto",
        anthropometry: Anthropometry | None = None,
        epsilon: float = 0.5,
        epsilon_others: float = 0.05,
        sigma: float = 100.0,
        iterations: int = 4,
        gate: float = 150.0,
        min_measured: float = 0.3,
        lost_after: float = 0.5,
        head_ids: tuple[int, ...] | None = None,
        constraints: bool = True,
        stimulus_gate: float | None = None,
    ) -> None:
        if init not in METHODS:
            raise ValueError(f"unknown init method {init!r}; use one of {', '.join(METHODS)}")
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        if not gate > 0:
            raise ValueError(f"gate must be > 0 mm, got {gate!r}")
        self.skeleton = skeleton
        self.rate_hz = rate_hz
        self.init = init
        self.anthropometry = anthropometry
        self.epsilon = epsilon
        self.epsilon_others = epsilon_others
        self.sigma = sigma
        self.iterations = iterations
        self.gate = gate
        self.min_measured = min_measured
        self.lost_after = lost_after
        self.head_ids = head_ids
        self.constraints = constraints
        self.stimulus_gate = stimulus_gate
        self._new_som().fit(np.zeros((skeleton.n_joints, 3)))  # validates the SOM parameters
        warm_up()  # the compiled SOM kernel loads at construction, not on the first frame
        self.reset()

    def reset(self) -> None:
        """Forget all subjects."""
        self._subjects: dict[int, _Subject] = {}

    @property
    def _lost_frames(self) -> int:
        rate = self.rate_hz if self.rate_hz is not None else DEFAULT_RATE_HZ
        return max(1, math.ceil(self.lost_after * rate))

    def _new_som(self) -> SelfOrganizingMap:
        return SelfOrganizingMap(
            epsilon=self.epsilon,
            epsilon_others=self.epsilon_others,
            sigma=self.sigma,
            iterations=self.iterations,
            stimulus_gate=self.stimulus_gate,
        )

    # -- the Tracker protocol ---------------------------------------------------------------
    def update(self, frame: FrameInput) -> TrackResult:
        """Label one frame; never raises on odd input."""
        markers = np.asarray(frame.markers, np.float64).reshape(-1, 3)
        valid = np.flatnonzero(np.all(np.isfinite(markers), axis=1))
        heads = self._heads(frame)
        for body_id in heads:
            self._subjects.setdefault(body_id, _Subject(body_id))
        owner = self._partition(markers[valid], heads)
        results: list[SubjectResult] = []
        labeled = np.zeros(len(markers), bool)
        reinit = 0
        info: dict[str, object] = {}
        for body_id, subject in self._subjects.items():
            if body_id in heads:
                pos, rot = heads[body_id]
                mine = valid[owner == body_id]
                try:
                    subject.absent_frames = 0
                    if subject.state == SubjectState.TRACKING:
                        res, again = self._track(subject, markers[mine], mine, pos), 0
                    else:
                        res, again = self._initialize(subject, markers[mine], mine, pos, rot, info)
                except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                    info[f"error:body-{body_id}"] = str(exc)
                    subject.state = SubjectState.LOST
                    res, again = self._absent(subject, reset_counter=True), 0
                reinit += again
            else:
                res = self._absent(subject)
            labeled[res.marker_index[res.marker_index >= 0]] = True
            results.append(res)
        unlabeled = np.flatnonzero(~labeled).astype(np.int64)
        return TrackResult(frame.frame, results, unlabeled, reinit, info)

    # -- per frame --------------------------------------------------------------------------
    def _heads(self, frame: FrameInput) -> dict[int, tuple[FloatArray, FloatArray]]:
        out = {}
        ids = np.asarray(frame.body_ids).reshape(-1)
        pos = np.asarray(frame.body_positions, np.float64).reshape(-1, 3)
        rot = np.asarray(frame.body_rotations, np.float64).reshape(-1, 3, 3)
        for k in range(min(len(ids), len(pos), len(rot))):
            body_id = int(ids[k])
            if self.head_ids is not None and body_id not in self.head_ids:
                continue
            if np.all(np.isfinite(pos[k])) and np.all(np.isfinite(rot[k])):
                out[body_id] = (pos[k], rot[k])
        return out

    def _partition(
        self, markers: FloatArray, heads: dict[int, tuple[FloatArray, FloatArray]]
    ) -> IntArray:
        """(n,) the body id that owns each marker (nearest subject), -1 with no subjects."""
        ids = list(heads)
        if not ids or not len(markers):
            return np.full(len(markers), -1 if not ids else ids[0], dtype=np.int64)
        if len(ids) == 1:
            return np.full(len(markers), ids[0], dtype=np.int64)
        dist = np.empty((len(markers), len(ids)))
        for k, body_id in enumerate(ids):
            subject = self._subjects[body_id]
            if subject.state == SubjectState.TRACKING and subject.som is not None:
                d2 = pairwise_sq_distances(markers, subject.som.prototypes_)
                dist[:, k] = np.sqrt(d2.min(axis=1))
            else:  # horizontal distance to the head's vertical line
                dist[:, k] = np.linalg.norm(markers[:, :2] - heads[body_id][0][:2], axis=1)
        owner: IntArray = np.asarray(ids, np.int64)[np.argmin(dist, axis=1)]
        return owner

    def _initialize(
        self,
        subject: _Subject,
        markers: FloatArray,
        index: IntArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        info: dict[str, object],
    ) -> tuple[SubjectResult, int]:
        sk = self.skeleton
        result: InitResult = initialize(
            sk,
            markers,
            head_pos,
            head_rot,
            method=self.init,
            anthropometry=self.anthropometry,
            constraints=self.constraints,
        )
        info[f"init:body-{subject.body_id}"] = result.method
        if not result.success:
            status = np.full(sk.n_joints, JointStatus.MISSING, np.int64)
            status[sk.head] = JointStatus.MEASURED
            positions = np.full((sk.n_joints, 3), np.nan)
            positions[sk.head] = head_pos
            conf = np.zeros(sk.n_joints)
            conf[sk.head] = 1.0
            idx = np.full(sk.n_joints, -1, np.int64)
            return SubjectResult(
                subject.body_id, subject.state, 0.0, positions, idx, status, conf
            ), 0
        took = result.marker_index >= 0
        protos = result.positions.copy()
        protos[took] = markers[result.marker_index[took]]
        protos[sk.head] = head_pos
        fixed = np.zeros(sk.n_joints, bool)
        fixed[sk.head] = True
        subject.som = self._new_som().fit(protos, fixed)
        subject.lengths = np.full(sk.n_joints, np.nan)
        for p, c in sk.segments:
            subject.lengths[c] = float(np.linalg.norm(protos[c] - protos[p]))
        again = 1 if subject.was_tracking else 0
        subject.state = SubjectState.TRACKING
        subject.was_tracking = True
        subject.bad_frames = 0
        subject.init_method = result.method
        subject.occluded = np.zeros(sk.n_joints, np.int64)
        subject.positions = protos
        return self._result(
            subject, protos, result.marker_index, index, np.ones(sk.n_joints)
        ), again

    def _track(
        self, subject: _Subject, markers: FloatArray, index: IntArray, head_pos: FloatArray
    ) -> SubjectResult:
        sk = self.skeleton
        som = subject.som
        assert som is not None
        assert subject.lengths is not None
        assert subject.occluded is not None
        som.prototypes_[sk.head] = head_pos
        som.adapt(markers)
        body = np.ones(sk.n_joints, bool)
        body[sk.head] = False
        protos = som.prototypes_
        labels = match_nearest(np.where(body[:, None], protos, np.nan), markers, self.gate)
        free = body & (labels < 0)
        protos = restore_lengths(protos, sk.parents, subject.lengths, free)
        som.prototypes_ = protos
        took = labels >= 0
        d = np.zeros(sk.n_joints)
        d[took] = np.linalg.norm(protos[took] - markers[labels[took]], axis=1)
        subject.occluded = np.where(took | ~body, 0, subject.occluded + 1)
        conf = np.where(
            took, np.exp(-0.5 * (d / (self.gate / 2)) ** 2), 0.5 * 0.9**subject.occluded
        )
        conf[sk.head] = 1.0
        measured = (took.sum()) / max(int(body.sum()), 1)
        subject.bad_frames = subject.bad_frames + 1 if measured < self.min_measured else 0
        if subject.bad_frames >= self._lost_frames:
            subject.state = SubjectState.LOST
        positions = protos.copy()
        positions[took] = markers[labels[took]]
        subject.positions = positions
        return self._result(subject, positions, labels, index, conf)

    def _result(
        self,
        subject: _Subject,
        positions: FloatArray,
        labels: IntArray,
        index: IntArray,
        conf: FloatArray,
    ) -> SubjectResult:
        sk = self.skeleton
        took = labels >= 0
        status = np.where(took, JointStatus.MEASURED, JointStatus.PREDICTED).astype(np.int64)
        status[sk.head] = JointStatus.MEASURED
        marker_index = np.where(took, index[np.maximum(labels, 0)] if len(index) else -1, -1)
        return SubjectResult(
            subject.body_id,
            subject.state,
            float(conf.mean()),
            positions.copy(),
            marker_index.astype(np.int64),
            status,
            conf.astype(np.float64),
        )

    def _absent(self, subject: _Subject, *, reset_counter: bool = False) -> SubjectResult:
        """The result for a subject whose head is not tracked this frame."""
        sk = self.skeleton
        subject.absent_frames += 1
        expired = subject.absent_frames >= self._lost_frames or reset_counter
        if expired and subject.state == SubjectState.TRACKING:
            subject.state = SubjectState.LOST
        idx = np.full(sk.n_joints, -1, np.int64)
        if subject.positions is None:
            status = np.full(sk.n_joints, JointStatus.MISSING, np.int64)
            positions = np.full((sk.n_joints, 3), np.nan)
            conf = np.zeros(sk.n_joints)
        else:
            status = np.full(sk.n_joints, JointStatus.PREDICTED, np.int64)
            positions = subject.positions.copy()
            conf = np.full(sk.n_joints, 0.5 * 0.9**subject.absent_frames)
        return SubjectResult(
            subject.body_id, subject.state, float(conf.mean()), positions, idx, status, conf
        )
