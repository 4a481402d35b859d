"""RobustTracker: prediction + a global labeling of the whole skeleton, every frame.

Theory of operation, per frame:

1. Every 6DOF body (or the configured head ids) is one subject. A subject not yet committed
   gets a *state-free* problem (:mod:`.init`: anthropometric bone ranges, a mean pose in the
   head's yaw frame); a committed one a *tracking* problem: each joint predicted
   (:mod:`.prediction`), gated candidates with capped distance costs and an id-continuity bonus
   (:mod:`.candidates`), learned bone and torso lengths (:mod:`.bones`).
2. All subjects are solved together over the one marker pool (:mod:`.solver`): the exact
   min-sum labeling of each skeleton tree, markers partitioned among subjects.
3. A committed subject is also solved state-free. Where that labeling disagrees on joints both
   see and fits the skeleton clearly better for ``commit_frames`` frames in a row, it is adopted
   (a re-identification; counted). A subject with nothing seen for ``lost_after_s`` starts over.
4. An uncommitted subject commits once its state-free labeling sees the torso and most joints,
   has symmetric left/right bones and stayed the same for ``commit_frames`` frames. For
   ``learn_window_s`` after an upright start, the start's own solve looks again at later
   frames, and a complete labeling that fits clearly better starts the subject over
   (:meth:`_second_look`).
5. The motion model and the bone lengths learn from the labeled markers; occluded joints are
   reported ``predicted`` with their bone lengths kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from service.tracking.robust import init as free
from service.tracking.robust.bones import (
    LengthModel,
    prior_center,
    prior_sigma,
    reference_lengths,
    skip_lengths,
    twin_scaled_bones,
)
from service.tracking.robust.bookkeeping import (
    agreement,
    remember_ids,
    take_labeling,
    unconfirmed_torso,
    vanished,
)
from service.tracking.robust.candidates import (
    TrackingBuffers,
    born_times,
    coexisted_markers,
    forbid_coexisting,
    tracking_problem,
    wait_if_ambiguous,
)
from service.tracking.robust.confidence import (
    clean_markers,
    coexisting_bits,
    head_rows,
    mark_labeled,
    total_labeling_cost,
    unlabeled_valid,
)
from service.tracking.robust.flexion import (
    FlexionModel,
    limb_root_bones,
    trunk_frame,
)
from service.tracking.robust.folds import fold_pairs, folded_swaps, reversed_ends
from service.tracking.robust.params import DEFAULT_RATE_HZ, Params
from service.tracking.robust.prediction import MotionModel
from service.tracking.robust.reid import (
    any_returning,
    confirmed_ids_kept,
    empties_confirmed,
    free_adoptions,
    moves_confirmed,
    relabelings,
    replacement_joints,
    same_labels,
    takes_coexisting,
    takes_only_unconfirmed_torso,
    taught_by_moved,
    untracked_adoptions,
    with_swap_parent,
)
from service.tracking.robust.solver import (
    MAX_BRANCH_DEPTH,
    Problem,
    assigned_markers,
    available_to,
    claim_markers,
    evaluate,
    slots_cost,
    slots_of,
    solve_exclusive,
    solve_subjects,
)
from service.tracking.robust.topology import Topology, build_topology
from service.tracking.robust.torso import mirrored_swaps
from service.tracking.skeleton import Skeleton
from service.tracking.types import (
    FrameInput,
    JointStatus,
    SubjectResult,
    SubjectState,
    TrackResult,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
_NONE = np.zeros(0, np.int64)  # an empty id / bitmask list (never written)
_MEASURED = int(JointStatus.MEASURED)

KEEP_BONES_ITERATIONS = 2
COMMIT_SEEN_FRACTION = 2.0 / 3.0  # an initial labeling must see this share of the joints
COMMIT_TORSO_MISSING = 1  # ... and all torso joints but this many
UPRIGHT_COS = math.cos(math.radians(45.0))  # trunk nearer vertical than horizontal: upright


@dataclass(slots=True)
class _Subject:
    """Everything the tracker remembers about one person (one head body)."""

    body_id: int
    motion: MotionModel
    bones: LengthModel
    pairs: LengthModel
    skips: LengthModel  # (J,) distance of each joint to its grandparent (0: none / unknown)
    pose: FloatArray  # (J, 3) mm mean offsets from the head in the yaw frame
    committed: bool = False
    stable: int = 0
    tentative: IntArray | None = None  # (J,) marker index of last frame's state-free labeling
    tentative_pos: FloatArray | None = None  # (J, 3) mm
    reid_counts: dict[tuple[int, ...], int] = field(default_factory=dict)
    # frames in a row each move taking markers only from unconfirmed torso joints was proposed
    reid_unconfirmed: dict[tuple[int, ...], int] = field(default_factory=dict)
    # Marker ids left unlabeled last frame and, per id, the bitmask of joints it sat next to
    coexist_ids: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    coexist_bits: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    # (J, n) this frame's :meth:`_coexisted`: computed for the tracking problem, read again
    # by the re-identification
    coexisted: BoolArray = field(default_factory=lambda: np.zeros((0, 0), np.bool_))
    rivals: dict[int, int] = field(default_factory=dict)  # marker id -> joints it rivalled at start
    head_rot: FloatArray = field(default_factory=lambda: np.eye(3))  # last measured head body
    yaw: FloatArray = field(default_factory=lambda: np.eye(3))  # this frame's head yaw frame
    coasting: bool = False  # head body missing this frame, predicted
    lying: bool = False  # this frame's start problem is posed along the trunk (not upright)
    start_frame: FloatArray = field(default_factory=lambda: np.eye(3))  # its mean-pose frame
    streak: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # frames measured
    lost_id: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # (J,) id at the
    # joint's last measurement
    agreed: BoolArray = field(default_factory=lambda: np.zeros(0, np.bool_))  # (J,) ... and
    # whether the state-free solve labeled it the same then
    prev_id: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # (J,) the id
    # the joint held before ``lost_id``
    agree_n: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # (J,) frames the
    # state-free solve labeled the joint's marker (its present id) the same way
    agree: BoolArray = field(default_factory=lambda: np.zeros(0, np.bool_))  # (J,) this frame's
    # labeling is the state-free solve's too
    last_present: float = -math.inf
    anchor_t: float = -math.inf  # head body measured, or its pose carried by the trunk markers
    anchor_state: FloatArray = field(default_factory=lambda: np.full((2, 3), np.nan))  # head
    # position (mm) and velocity (mm/s) at ``anchor_t``: what an uncarried head coasts from
    last_seen_any: float = -math.inf
    start_ids: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # (J,) DTrack
    # id each joint took at the start (-1: none, or its lengths forgotten)
    commit_t: float = -math.inf
    flexion: FlexionModel = field(default_factory=lambda: FlexionModel.empty(np.zeros(0, np.int64)))
    # what the compiled tracking problem writes each frame (read within the frame only)
    buffers: TrackingBuffers = field(default_factory=lambda: TrackingBuffers.empty(0, 1))
    # per limited joint-child pair (:mod:`folds`): frames folded in a row, and with which ids
    fold_count: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    fold_ids: IntArray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    mirror_count: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    mirror_ids: IntArray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    reverse_count: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # per foot
    # (J,) torso joints that forgot their lengths after ``lost_after_s`` unseen (until seen)
    stale: BoolArray = field(default_factory=lambda: np.zeros(0, np.bool_))
    # An upright start's labeling is checked against the start's own solve on later frames
    # (:meth:`_second_look`) for ``learn_window_s`` or until the two agree; the ids of the last
    # differing complete labeling, and the frames in a row it came out
    check_start: bool = False
    second_ids: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    second_n: int = 0


def at_child_end(
    marker: FloatArray, joint_pred: FloatArray, child_pred: FloatArray, bone: float
) -> bool:
    """Is ``marker`` at the child's end of a bone whose both ends are predicted (mm)?

    Within a quarter of the bone of the child's prediction and farther than three quarters
    from the joint's. Two occluded neighbours are predicted from one motion (each follows its
    parent, or their common velocity), so their predictions err together and the bone between
    them keeps its direction better than either its place: a marker at one end of it is that
    end's (CMU 85_12: a planted foot back 3 mm from its prediction, 150 mm from its hidden
    ankle's, both with a sigma of 250-350 mm, and the knee-to-marker distance fitting the
    shank: the ankle took it and the pair stayed swapped for 0.8 s). The middle half decides
    nothing: a handspring's elbow came back 114 mm from its hidden wrist's prediction.
    """
    near = float(np.linalg.norm(marker - child_pred))
    far = float(np.linalg.norm(marker - joint_pred))
    return near < 0.25 * bone and far > 0.75 * bone


class RobustTracker:
    """The robust labeler (``make_tracker("robust", skeleton, rate_hz=...)``).

    skeleton : the joint tree (head = a 6DOF body, every other joint one marker)
    rate_hz : nominal frame rate; None estimates it from the timestamps
    head_ids : 6d body ids that are heads (None: every tracked 6d body)
    params : thresholds (:class:`Params`); the defaults are meant for every capture
    """

    def __init__(
        self,
        skeleton: Skeleton,
        *,
        rate_hz: float | None = None,
        head_ids: tuple[int, ...] | list[int] | None = None,
        params: Params | None = None,
    ) -> None:
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(
                f"rate_hz must be a positive number of frames per second, got {rate_hz!r}"
            )
        self.skeleton = skeleton
        self.rate_hz = rate_hz
        self.head_ids = None if head_ids is None else frozenset(int(h) for h in head_ids)
        self._head_id_array = np.array(sorted(self.head_ids or ()), np.int64)
        self.params = params or Params()
        self._alpha = (math.nan, 0.0)  # (rate, Params.learn_alpha(rate)) of the last frame
        self.topo: Topology = build_topology(skeleton)
        self._bone_ref, self._pair_ref = reference_lengths(skeleton, self.topo)
        self._mean_pose = free.mean_pose(skeleton, self.topo, self._bone_ref)
        self._prior_sig = free.prior_sigma(self._mean_pose, self.topo, self._bone_ref)
        self._bone_dir = free.bone_directions(self._mean_pose, self.topo)
        self._no_dir = np.zeros_like(self._bone_dir)
        par = self.topo.parents
        self._gp = np.where(par > 0, par[np.maximum(par, 0)], -1).astype(np.int64)
        self._root_bones = limb_root_bones(par, self.topo.torso)
        self._reach_max = float(np.max(free.reach(self.topo, self._bone_ref)))
        # Links from the head body to the trunk cross the neck (see Params.neck_flex_rel).
        self._bone_flex = np.where(par == 0, self.params.neck_flex_rel, 0.0)
        self._mirror_chains = skeleton.mirror_chains()
        self._bits = np.left_shift(1, np.arange(self.topo.n_joints, dtype=np.int64))
        self._joint_idx = np.arange(self.topo.n_joints, dtype=np.int64)
        self._fold_joint, self._fold_child, self._fold_cos = fold_pairs(par, skeleton.max_bend)
        # The bone into the joint expected under the shift's alternative: the reference, not
        # the learned length (the shift taught it; on PiG's walk both arms were shifted, so
        # not the twin's either).
        self._fold_expected = self._bone_ref[self._fold_joint]
        self._fold_from = par[self._fold_joint]  # each pair's joint's parent: bends measured from
        self._fold_parent = np.zeros(self.topo.n_joints, np.bool_)
        self._fold_parent[self._fold_from] = True
        self._head_child = par == 0
        self._feet = np.flatnonzero(free.forward_ends(skeleton, self.topo)).astype(np.int64)
        root = self._feet.copy()  # each foot's torso joint: how upright the subject stands
        while root.shape[0] and np.any(par[root] > 0):
            root = np.where(par[root] > 0, par[root], root)
        self._feet_root = root
        self._feet_dir = np.ascontiguousarray(self._bone_dir[self._feet])
        self.reset()

    # -- public -------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget all subjects and timing."""
        self._subjects: dict[int, _Subject] = {}
        self._t_prev: float | None = None
        self._rate_est: float | None = None
        self._frames = 0
        self._restarts = 0
        # Since when each marker id is in view: sorted ids and times (``born_times``).
        self._born_ids = np.zeros(0, np.int64)
        self._born_t = np.zeros(0)
        self._born_now = np.zeros(0)  # per marker of the current frame

    def update(self, frame: FrameInput) -> TrackResult:
        """Label one frame. Never raises: odd input gives an empty or partial result."""
        try:
            return self._update(frame)
        except Exception as exc:  # the service must never die on input
            n = int(np.asarray(frame.markers).reshape(-1, 3).shape[0]) if _shaped(frame) else 0
            return TrackResult(
                frame=int(getattr(frame, "frame", 0)),
                subjects=[],
                unlabeled=np.arange(n, dtype=np.int64),
                info={"error": f"{type(exc).__name__}: {exc}"},
            )

    @property
    def rate(self) -> float:
        """The frame rate in use (Hz): nominal, else estimated, else 60."""
        return self.rate_hz or self._rate_est or DEFAULT_RATE_HZ

    # -- one frame ----------------------------------------------------------------------------

    def _update(self, frame: FrameInput) -> TrackResult:
        markers = np.asarray(frame.markers, dtype=np.float64).reshape(-1, 3)
        ids = np.asarray(frame.marker_ids, dtype=np.int64).reshape(-1)
        if ids.shape[0] != markers.shape[0]:
            ids = np.arange(markers.shape[0], dtype=np.int64)
        markers, valid = clean_markers(markers)
        if not np.count_nonzero(valid) and any(x.committed for x in self._subjects.values()):
            return self._held(frame)
        prev_t = self._t_prev
        t = self._clock(frame)
        # A lost or late frame (or a pause of the source) widens the prediction step: every
        # gate, noise and "seen last frame" test uses the time since the last frame processed.
        dt = (t - prev_t) if prev_t is not None and t > prev_t else 1.0 / self.rate
        heads = self._heads(frame)
        self._born_ids, self._born_t, self._born_now = born_times(
            ids, valid, self._born_ids, self._born_t, t
        )
        p = self.params
        restarts_before = self._restarts
        problems: list[Problem] = []
        active: list[tuple[_Subject, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        present = {b for b, _, _ in heads}
        coasting = self._coasting_heads(present, t)
        for body_id, pos, rot in heads + coasting:
            subj = self._subjects.get(body_id) or self._new_subject(body_id)
            self._subjects[body_id] = subj
            if body_id in present:
                subj.last_present = t
                subj.anchor_t = t
                subj.head_rot = rot
            subj.coasting = body_id not in present
            if subj.committed and t - subj.last_seen_any > p.lost_after_s:
                subj = self._restart(subj)
            if subj.committed:
                prob, pred, sig = self._tracking_problem(subj, markers, ids, valid, pos, rot, t, dt)
            else:
                prob = self._free_problem(subj, markers, valid, pos, rot, start=True)
                pred, sig = prob.cpos[:, 0, :].copy(), prob.csig[:, 0].copy()
            problems.append(prob)
            active.append((subj, pos, rot, pred, sig))
        # Exact duplicate resolution while tracking and for a start along the trunk (lying:
        # the greedy one gives a leg's markers to the other leg there); an upright start has
        # more candidates per joint and branches deeper (``Params.start_depth``).
        depth = [
            MAX_BRANCH_DEPTH if a[0].committed or a[0].lying else p.start_depth for a in active
        ]
        slots = solve_subjects(self.topo, problems, p.chirality_cost, p.pair_cap, depth)
        owned = np.empty(markers.shape[0], np.int64)
        owned.fill(-1)  # np.full: 3x the time
        labels = [
            claim_markers(prob.cidx, sl, owned, s)
            for s, (prob, sl) in enumerate(zip(problems, slots, strict=True))
        ]
        results: list[SubjectResult] = []
        reinit = self._restarts - restarts_before
        for s, (subj, pos, rot, pred, sig) in enumerate(active):
            # Markers another subject holds are not this one's (alone: none are).
            available = valid if len(active) == 1 else available_to(valid, owned, s)
            if subj.committed:
                res, n = self._finish_tracking(subj, labels[s], markers, ids, available, pos,
                                               rot, pred, sig, t, problems[s].axis)  # fmt: skip
                reinit += n
            else:
                res = self._finish_free(subj, labels[s], markers, ids, available, pos, rot, t,
                                        dt, problems[s])  # fmt: skip
            results.append(res)
        present |= {b for b, _, _ in coasting}
        for body_id, subj in list(self._subjects.items()):
            if body_id not in present:
                if t - subj.last_present > p.lost_after_s:
                    self._subjects.pop(body_id)
                    continue
                results.append(self._absent_result(subj))
        labeled = np.zeros(markers.shape[0], np.bool_)
        for r in results:
            mark_labeled(labeled, r.marker_index)
        unlabeled = unlabeled_valid(valid, labeled)
        self._note_coexisting(results, markers, ids, unlabeled)
        return TrackResult(
            frame=int(frame.frame),
            subjects=results,
            unlabeled=unlabeled,
            reinitializations=reinit,
        )

    def _note_coexisting(
        self, results: list[SubjectResult], markers: FloatArray, ids: IntArray, idx: IntArray
    ) -> None:
        """Remember, per subject, which unlabeled marker ids sat near which measured joints.

        Such a marker coexisted with the joint's own marker, so it is not that joint's marker
        (a spare marker of the set, a reflection): when the joint is occluded it may not take
        it. A returning marker comes back under a new id, so this never blocks re-acquisition.
        ``idx``: the valid markers no subject labeled.
        """
        for r in results:
            subj = self._subjects.get(r.body_id)
            if subj is None or not subj.committed:
                continue
            if idx.shape[0] == 0:
                subj.coexist_ids = subj.coexist_bits = np.zeros(0, np.int64)
                continue
            # Only joints whose marker the state-free solve labels the same way (``agree``): a
            # joint that holds a wrong marker (a wrist on the hand's) would bar its own marker
            # for as long as DTrack keeps that marker's id (HDM05: a hand unlabeled for 5 s).
            # Markers whose sitting by a joint says nothing about which is the joint's:
            # (1) one that rivalled the joint's marker at the start lost on a prior that could
            # not tell the two apart (PiG motion: the start took LPSI for the left pelvis
            # marker, and LASI, there all along, was barred for the rest of the capture);
            # (2) the marker a joint held before its present one (``prev_id``): a joint that
            # took a spare beside its own marker must not bar its own (CMU 85_02: a pelvis
            # marker unlabeled for 2 s after its joint held a spare for 0.1 s).
            if subj.rivals:
                free_ids = set(ids[idx].tolist())  # a rival labeled or gone is one no more
                subj.rivals = {m: b for m, b in subj.rivals.items() if m in free_ids}
            rival_ids, rival_bits = _NONE, _NONE
            if subj.rivals:
                rival_ids = np.fromiter(subj.rivals.keys(), np.int64, len(subj.rivals))
                rival_bits = np.fromiter(subj.rivals.values(), np.int64, len(subj.rivals))
            subj.coexist_bits = coexisting_bits(
                markers, idx, ids, r.positions, r.status, _MEASURED, subj.agree,
                subj.bones.mean, subj.prev_id, rival_ids, rival_bits, subj.coexist_ids,
                subj.coexist_bits,
            )  # fmt: skip
            subj.coexist_ids = ids[idx]

    def _clock(self, frame: FrameInput) -> float:
        """This frame's time (s): the timestamp if sane, else the previous one + a frame."""
        self._frames += 1
        ts = frame.timestamp
        prev = self._t_prev
        nominal = 1.0 / self.rate
        if ts is not None and math.isfinite(ts):
            t = float(ts)
            if prev is not None:
                dt = t - prev
                if dt < -43_200:  # midnight rollover of DTrack's seconds-since-midnight
                    t += 86_400.0
                    dt += 86_400.0
                if not 0 < dt < 43_200:  # a counter/clock jump: assume one frame went by
                    t = prev + nominal
                elif self.rate_hz is None and dt < 1.5 / (self._rate_est or 1.0 / dt):
                    # lost frames and pauses must not lower the rate estimate
                    r = 1.0 / dt
                    self._rate_est = r if self._rate_est is None else 0.9 * self._rate_est + 0.1 * r
        else:
            t = (prev + nominal) if prev is not None else 0.0
        self._t_prev = t
        return t

    def _heads(self, frame: FrameInput) -> list[tuple[int, FloatArray, FloatArray]]:
        bids = np.asarray(frame.body_ids, dtype=np.int64).reshape(-1)
        bpos = np.asarray(frame.body_positions, dtype=np.float64).reshape(-1, 3)
        brot = np.asarray(frame.body_rotations, dtype=np.float64).reshape(-1, 3, 3)
        rows = head_rows(bids, bpos, brot, self._head_id_array, self.head_ids is None).tolist()
        return [(int(bids[k]), bpos[k].copy(), brot[k].copy()) for k in rows]

    # -- subjects -----------------------------------------------------------------------------

    def _coasting_heads(
        self, present: set[int], t: float
    ) -> list[tuple[int, FloatArray, FloatArray]]:
        """Committed subjects whose head body is missing: their predicted head pose.

        Their markers keep being labeled (the head is reported ``predicted``). While trunk
        markers are labeled, each frame carries the head's pose along with them
        (:meth:`_head_from_trunk`); once nothing has carried it for ``lost_after_s`` the subject
        is lost.
        """
        out = []
        for body_id, subj in self._subjects.items():
            gap = t - subj.anchor_t
            if body_id in present or not subj.committed or gap > self.params.lost_after_s:
                continue
            m = subj.motion
            if subj.anchor_t == m.t or not np.isfinite(subj.anchor_state).all():
                # From here on the head's motion state follows its own coasted pose: coasting
                # from that state compounded the drift (x1.6 a frame at 175 Hz, km within
                # 0.1 s); from the state at the anchor it cannot.
                subj.anchor_state = np.stack([m.seen_pos[0], m.vel[0]])
            tau = self.params.damping_s
            pos = subj.anchor_state[0] + subj.anchor_state[1] * tau * (1.0 - np.exp(-gap / tau))
            out.append((body_id, pos, subj.head_rot))
        return out

    def _head_from_trunk(
        self, subj: _Subject, midx: IntArray, markers: FloatArray, t: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """The missing head body's pose moved with the torso markers since the last frame.

        Torso joints measured last frame and labeled now: with three or more, the rigid motion
        (least squares, Kabsch) of their markers moves the head's position and rotation; with
        one or two, their mean displacement moves its position. None: no such joint.
        """
        m = subj.motion
        tor = self.topo.torso
        both = (midx[tor] >= 0) & (m.seen_t[tor] >= m.t)
        if not both.any():
            return None
        prev = m.pos[tor[both]]
        cur = markers[midx[tor[both]]]
        if prev.shape[0] < 3:
            return m.pos[0] + np.mean(cur - prev, axis=0), subj.head_rot
        cp, cc = prev.mean(axis=0), cur.mean(axis=0)
        u, _, vt = np.linalg.svd((prev - cp).T @ (cur - cc))
        d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        return rot @ (m.pos[0] - cp) + cc, rot @ subj.head_rot

    def _new_subject(self, body_id: int) -> _Subject:
        nj = self.topo.n_joints
        return _Subject(
            body_id=body_id,
            motion=MotionModel.empty(nj),
            bones=LengthModel.from_reference(self._bone_ref, self._bone_flex),
            pairs=LengthModel.from_reference(self._pair_ref),
            skips=LengthModel.from_reference(np.zeros(nj)),
            pose=self._mean_pose.copy(),
            streak=np.zeros(nj, np.int64),
            lost_id=np.full(nj, -1, np.int64),
            agreed=np.zeros(nj, np.bool_),
            prev_id=np.full(nj, -1, np.int64),
            agree_n=np.zeros(nj, np.int64),
            flexion=FlexionModel.empty(self._root_bones, nj),
            buffers=TrackingBuffers.empty(nj, self.params.kmax_track + 1),
            fold_count=np.zeros(self._fold_joint.shape[0], np.int64),
            fold_ids=np.full((self._fold_joint.shape[0], 2), -1, np.int64),
            mirror_count=np.zeros(self.topo.chir_left.shape[0], np.int64),
            mirror_ids=np.full((self.topo.chir_left.shape[0], 2), -1, np.int64),
            reverse_count=np.zeros(self._feet.shape[0], np.int64),
            stale=np.zeros(nj, np.bool_),
        )

    def _restart(self, subj: _Subject) -> _Subject:
        """Start a lost subject over (state-free), keeping what it learned about the body and
        its head body's last pose."""
        fresh = self._new_subject(subj.body_id)
        fresh.last_present = subj.last_present
        fresh.anchor_t = subj.anchor_t
        fresh.head_rot = subj.head_rot
        fresh.pose = subj.pose
        self._subjects[subj.body_id] = fresh
        self._restarts += 1
        return fresh

    def _yaw(self, head_rot: FloatArray) -> FloatArray:
        """The head's yaw frame: the frame of the limbs' remembered offsets."""
        yaw: FloatArray = free.yaw_frame(head_rot, self.skeleton.head_axes)
        return yaw

    def _axis(self, rot: FloatArray) -> FloatArray:
        right: FloatArray = rot.dot(self.skeleton.head_axes[0])  # '@': 2x the time
        return right

    def _free_problem(
        self,
        subj: _Subject,
        markers: FloatArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        *,
        start: bool = False,
    ) -> Problem:
        """The state-free problem: the mean pose in the head's yaw frame, or along the trunk.

        The re-identification solve (``start`` False) and the start of an upright person use
        the head's yaw frame and the bone directions in the head's frame. At the start
        (``start``), when the marker cloud's long axis is more than 45 degrees from the room's
        vertical (lying, rolling, bent over: the mean pose cannot hang below the head), a first
        pass in that axis' frame finds the torso, and the problem is posed in the frame of the
        trunk (:func:`flexion.trunk_frame`): the mean pose is anatomical, and the head may be turned
        against the trunk.
        """
        yaw = free.yaw_frame(head_rot, self.skeleton.head_axes)
        head_dir = self._bone_dir @ (head_rot @ self.skeleton.head_axes.T).T
        subj.lying = False
        if not start:
            return self._free_problem_in(subj, markers, available, head_pos, head_rot, yaw,
                                         head_dir)  # fmt: skip
        base = free.body_frame(head_pos, head_rot, self.skeleton.head_axes, markers, available,
                               self._reach_max)  # fmt: skip
        if base[2, 2] >= UPRIGHT_COS:
            subj.start_frame = yaw
            return self._upright_start_problem(subj, markers, available, head_pos, head_rot, yaw,
                                               head_dir)  # fmt: skip
        subj.lying = True
        first = self._free_problem_in(subj, markers, available, head_pos, head_rot, base,
                                      head_dir)  # fmt: skip
        p = self.params
        slots, _ = solve_exclusive(self.topo, first, p.chirality_cost, p.pair_cap)
        torso_idx = assigned_markers(first, slots)
        tor = self.topo.torso
        # The mean pose is anatomical (arms hang along the trunk, feet point to the front of
        # the body): the frame of the labeled torso markers holds it when the person lies,
        # where the head's heading does not.
        seen = torso_idx >= 0
        if np.count_nonzero(seen):
            tpos = markers[np.where(seen, torso_idx, 0)]
        else:
            tpos = np.zeros((seen.shape[0], 3))
        frame = trunk_frame(head_pos, tpos, seen, tor, self.topo.chir_left, self.topo.chir_right,
                            base)  # fmt: skip
        subj.start_frame = frame
        return self._free_problem_in(subj, markers, available, head_pos, head_rot, frame,
                                     self._bone_dir @ frame.T)  # fmt: skip

    def _upright_start_problem(
        self,
        subj: _Subject,
        markers: FloatArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        yaw: FloatArray,
        head_dir: FloatArray,
    ) -> Problem:
        """The upright start's problem (the mean pose in the head's ``yaw`` frame, the
        anthropometric ranges, limbs with a hidden joint at their twin's lengths), for a
        committed subject too (:meth:`_second_look`)."""
        prob = self._free_problem_in(subj, markers, available, head_pos, head_rot, yaw, head_dir,
                                     learned=False)  # fmt: skip
        return self._by_twin_limbs(prob, markers)

    def _by_twin_limbs(self, prob: Problem, markers: FloatArray) -> Problem:
        """A start problem whose limbs with a hidden joint take their twin limb's lengths.

        With a joint of a limb hidden, the anthropometric ranges fit the markers below it
        shifted by one joint as well (a wrist, hand and fingertip marker below a hidden elbow
        labeled hand, tip and nothing): left and right limbs are alike, so where this
        frame's labeling sees the twin limb whole, the hidden limb's bones are expected at
        the twin's lengths (within what twins may differ: ``symmetry_rel`` + ``symmetry_mm``).
        Upright starts only: lying or rolling (numediart) the first labeling is too unsure to
        lend its lengths (numediart lost 10-20 points).
        """
        sk, p = self.skeleton, self.params
        pairs = self._mirror_chains
        if not pairs:
            return prob
        slots, cost = solve_exclusive(self.topo, prob, p.chirality_cost, p.pair_cap, p.start_depth)
        midx = assigned_markers(prob, slots)
        seen = midx >= 0
        seen[0] = True
        bl, bs = prob.bone_len, prob.bone_sig
        changed = False
        root = math.sqrt(2.0 * p.pair_cap)
        for a, b in pairs:
            for own, twin in ((sk.chains[a], sk.chains[b]), (sk.chains[b], sk.chains[a])):
                if seen[list(own)].all() or not seen[list(twin)].all() or len(own) != len(twin):
                    continue
                if not changed:
                    bl, bs, changed = bl.copy(), bs.copy(), True
                for j, k in zip(own, twin, strict=True):
                    q = int(self.topo.parents[k])
                    anchor = prob.cpos[0, 0] if q == 0 else markers[midx[q]]
                    length = float(np.linalg.norm(markers[midx[k]] - anchor))
                    bl[j] = length
                    bs[j] = (p.symmetry_rel * length + p.symmetry_mm) / root
        if not changed:
            return prob
        informed = Problem(prob.cidx, prob.cpos, prob.csig, prob.unary, bl, bs, prob.pair_len,
                           prob.pair_sig, prob.axis, prob.bone_dir, prob.dir_weight,
                           prob.dangle)  # fmt: skip
        # The twin decides only between labelings the anthropometric prior cannot tell apart:
        # the twin-informed optimum must cost, under the prior, within the re-identification
        # margin of the prior's own optimum (a twin limb labeled wrong must not drag its twin).
        t_slots, _ = solve_exclusive(
            self.topo, informed, p.chirality_cost, p.pair_cap, p.start_depth
        )
        tp = self.topo
        under_prior = slots_cost(
            tp.parents, tp.pair_a, tp.pair_b, tp.chir_left, tp.chir_right, t_slots, prob.cidx,
            prob.cpos, prob.csig, prob.unary, prob.bone_len, prob.bone_sig, prob.bone_dir,
            prob.dir_weight, prob.pair_len, prob.pair_sig, prob.axis, p.chirality_cost,
            prob.dangle, p.pair_cap,
        )  # fmt: skip
        return informed if under_prior <= cost + p.reid_margin else prob

    def _free_problem_in(
        self,
        subj: _Subject,
        markers: FloatArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        frame: FloatArray,
        bone_dir: FloatArray,
        *,
        learned: bool = True,
    ) -> Problem:
        """The state-free problem in ``frame``: a committed subject's with its ``learned``
        lengths, else the start's (anthropometric ranges)."""
        p = self.params
        prior = head_pos + subj.pose @ frame.T
        learned = learned and subj.committed
        if learned:
            bl, bs = subj.bones.mean, subj.bones.sigma(p)
            pl, ps = subj.pairs.mean, subj.pairs.sigma(p)
            tol = 1.5 * bs * math.sqrt(2.0 * p.pair_cap)
            lo, hi = bl - tol, bl + tol
        else:
            bl, bs = prior_center(self._bone_ref, p), prior_sigma(self._bone_ref, p)
            pl, ps = prior_center(self._pair_ref, p), prior_sigma(self._pair_ref, p)
            lo = p.prior_range[0] * self._bone_ref - p.bone_floor_mm
            hi = p.prior_range[1] * self._bone_ref + p.bone_floor_mm
        cidx, cpos, csig, unary = free.free_candidates(
            markers, available, head_pos, self.topo.parents, prior, self._prior_sig, frame,
            np.maximum(lo, 0.0), hi, p.miss_cost if learned else p.start_miss_cost,
            free.PRIOR_CAP,
            p.kmax_free if learned else p.kmax_start,
        )  # fmt: skip
        csig[0, 0] = p.noise_mm
        return Problem(cidx, cpos, csig, unary, bl, bs, pl, ps, self._axis(head_rot), bone_dir,
                       p.direction_weight, p.dangle_cost)  # fmt: skip

    def _tracking_problem(
        self,
        subj: _Subject,
        markers: FloatArray,
        ids: IntArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        t: float,
        dt: float,
    ) -> tuple[Problem, FloatArray, FloatArray]:
        p = self.params
        m = subj.motion
        # A hidden limb joint's bone as its twin measures now, beside the learned one.
        bl, bs = twin_scaled_bones(subj.bones.mean, subj.bones.sigma(p), m.seen_pos, m.seen_t, m.t,
                                   self.topo.parents, self.topo.mirror)  # fmt: skip
        rch = self.topo.paths.dot(bl)
        # One compiled call: the prediction (:meth:`MotionModel.predict`); joints unseen last
        # frame back on their bones, gates, unary costs, id reservation (a marker continuing a
        # joint's id within 2 sigma of its prediction is that joint's), the reach gate and the
        # head row; a candidate of a joint whose parent is occluded judged by its grandparent.
        head_sig = p.noise_mm + p.speed_typ_mm_s * max(t - subj.anchor_t, 0.0)
        subj.yaw = self._yaw(head_rot)  # this frame's, for the prediction and the bookkeeping
        tp, sk = self.topo, subj.skips
        subj.coexisted = self._coexisted(subj, ids, t)
        fx = subj.flexion  # limb-root bones at their direction's length (:mod:`.flexion`)
        b = subj.buffers
        any_occluded, any_untracked = tracking_problem(
            markers, ids, available, float(t), m.seen_pos, m.seen_t, m.vel, m.innov, m.offset,
            m.known, m.t, m.last_id, head_pos, head_rot, subj.yaw, head_sig, tp.parents,
            tp.child_start, tp.child_list, self._gp, rch, bl, bs, sk.mean, sk.var, sk.count,
            sk.flex, p.damping_s, p.long_gap_s, p.prediction_sigma0(dt), p.speed_typ_mm_s,
            float(dt), p.noise_mm, p.growth_cap, p.gate_sigmas, p.gate_extra(dt), p.miss_cost,
            p.unary_cap, p.id_bonus, p.kmax_track, 2.0 - p.id_bonus, KEEP_BONES_ITERATIONS,
            p.bone_floor_rel, p.bone_floor_mm, p.symmetry_rel, p.symmetry_mm, p.dangle_cost,
            p.pair_cap, t - p.lost_after_s, subj.coexisted, tp.torso, tp.chir_left, tp.chir_right,
            fx.bones, fx.xtx, fx.xty, fx.yty, p.flexion_min_s * self.rate, p.prior_range[0],
            p.prior_range[1], b.cidx, b.cpos, b.csig, b.unary, b.recent, b.pred, b.sig, fx.coef,
            fx.measured, fx.frame,
        )  # fmt: skip
        cidx, cpos, csig, unary, recent, pred, sig = (b.cidx, b.cpos, b.csig, b.unary, b.recent,
                                                      b.pred, b.sig)  # fmt: skip
        # A joint whose gate has grown during an occlusion may not take a marker that sat
        # unlabeled next to it while it was measured.
        if any_occluded and subj.coexist_ids.shape[0]:
            forbid_coexisting(cidx, unary, recent, subj.motion.seen_t, ids, subj.coexist_ids,
                              subj.coexist_bits)  # fmt: skip
        if any_untracked:  # some joint without a track
            self._wait_if_ambiguous(subj, cidx, cpos, unary, pred, sig, recent, t)
        prob = Problem(cidx, cpos, csig, unary, bl, bs, subj.pairs.mean, subj.pairs.sigma(p),
                       self._axis(head_rot), self._no_dir, 0.0, p.dangle_cost)  # fmt: skip
        return prob, pred, sig

    def _coexisted(self, subj: _Subject, ids: IntArray, t: float) -> BoolArray:
        """(J, n): for each joint unseen last frame, the markers that were in view next to its
        own marker when it was last measured (and that measurement agreed with the state-free
        solve): DTrack keeps a marker's id while it tracks it and gives one that comes back a
        new id, so a marker visible under one id since before then is not the joint's. (CMU
        85_02: the hand, hidden for 1.7 s, took the shoulder's marker in a handspring.) Except
        the one the joint held before its last (CMU 85_02: a shoulder that held a spare for
        0.2 s could not take its own marker back for 0.9 s once the spare went)."""
        m = subj.motion
        out: BoolArray = coexisted_markers(m.seen_t, m.t, subj.agreed, self._born_now, ids,
                                           subj.lost_id, subj.prev_id)  # fmt: skip
        if subj.rivals:  # nor one that lost the start to it on a prior that could not tell
            nj = m.seen_t.shape[0]
            riv = np.array([subj.rivals.get(i, 0) for i in ids.tolist()], np.int64)
            out &= ((riv[None, :] >> np.arange(nj)[:, None]) & 1) == 0
        return out

    def _bridge(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        head_pos: FloatArray,
        pred: FloatArray,
    ) -> IntArray:
        """A marker returning to an occluded joint whose occluded child fits it better.

        When a joint and its child were both unseen last frame and one marker comes back, the
        exact solve gives it to the joint nearer the root (a marker whose parent is unseen pays
        the floating dangle twice). The marker is moved to the child where, measured from the
        grandparent, its distance fits the learned grandparent-to-child distance (knee to foot)
        better than the joint's bone (knee to ankle), or where it sits at the child's end of
        the predicted bone (:func:`at_child_end`).
        """
        m = subj.motion
        if not any_returning(midx, m.seen_t, m.t):
            return midx
        unseen = m.seen_t < m.t  # not measured in the last frame processed
        cand = (midx >= 0) & unseen
        cand[0] = False
        p = self.params
        tp = self.topo
        out = midx
        for j in np.flatnonzero(cand).tolist():
            q = int(tp.parents[j])
            if q != 0 and out[q] < 0:
                continue
            kids = [
                k
                for k in tp.child_list[tp.child_start[j] : tp.child_start[j + 1]].tolist()
                if out[k] < 0 and unseen[k] and subj.skips.count[k] > 0
            ]
            if not kids:
                continue
            anchor = head_pos if q == 0 else markers[out[q]]
            x = markers[out[j]]
            d = float(np.linalg.norm(x - anchor))
            bs, ss = subj.bones.sigma(p), subj.skips.sigma(p)
            cj = min(0.5 * ((d - subj.bones.mean[j]) / bs[j]) ** 2, p.pair_cap)
            for k in kids:
                ck = min(0.5 * ((d - subj.skips.mean[k]) / ss[k]) ** 2, p.pair_cap)
                if ck < cj or at_child_end(x, pred[j], pred[k], subj.bones.mean[k]):
                    out = out.copy()
                    out[k] = out[j]
                    out[j] = -1
                    break
        return out

    def _wait_if_ambiguous(
        self,
        subj: _Subject,
        cidx: IntArray,
        cpos: FloatArray,
        unary: FloatArray,
        pred: FloatArray,
        sig: FloatArray,
        recent: BoolArray,
        t: float,
    ) -> None:
        """A joint without a track adopts a marker only when one marker is plausible for it.

        Without a track (never measured since the start, or unseen for ``lost_after_s``)
        nothing tells a spare marker next to the joint's own from it: with two or more
        candidates at a plausible bone length from the parent (measured last frame) and closer
        to each other than a child bone, those stay unusable (``unary`` +inf, in place) until
        only one is left.
        """
        p, tp = self.params, self.topo
        wait_if_ambiguous(cidx, cpos, unary, pred, sig, recent, subj.motion.seen_t,
                          t - p.lost_after_s, tp.parents, tp.child_start, tp.child_list,
                          subj.bones.mean, subj.bones.count, p.bone_floor_rel, p.bone_floor_mm,
                          p.prior_range[0], p.prior_range[1])  # fmt: skip

    def _finish_tracking(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        ids: IntArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        pred: FloatArray,
        sig: FloatArray,
        t: float,
        axis: FloatArray,
    ) -> tuple[SubjectResult, int]:
        p = self.params
        reinit = 0
        if subj.start_ids.shape[0] and t - subj.commit_t <= p.lost_after_s:
            self._forget_vanished_start(subj, ids[available])
        if subj.check_start and not subj.coasting:
            second = self._second_look(subj, midx, markers, ids, available, head_pos, head_rot,
                                       t)  # fmt: skip
            if second is not None:
                fresh = self._restart(subj)
                return self._start(fresh, second, markers, ids, head_pos, head_rot, t, 0.0), 1
        # Re-identification: the state-free labeling, compared on joints both labelings see.
        # Only markers some chain could reach from this head take part (others' people).
        fidx, new_differs = self._reid_labeling(subj, markers, available, midx, head_pos,
                                                head_rot, axis, t)  # fmt: skip
        # Joints without a track that take markers this frame carry no information about
        # which marker is which (ankle and foot of a leg coming into view, the tips of two
        # hands held together): the state-free solve decides for them (it has the start
        # pose's bone directions and the left/right prior), where that holds each marker once.
        if new_differs:
            new = (subj.motion.seen_t < t - p.lost_after_s) & (midx >= 0) & (fidx >= 0)
            new[0] = False
            cand = midx.copy()
            cand[new] = fidx[new]
            held = cand[cand >= 0]
            if np.unique(held).shape[0] == held.shape[0]:
                midx = cand
        # A torso joint without a track that tracking leaves unseen takes the marker the
        # state-free solve gives it, where no joint holds that marker: its torso pairs and its
        # head distance check it there, while tracking prices it with the whole growth term (its
        # sigma at its reach), so that it cannot come back as long as the trunk's pairs are
        # off. CMU 85_02's handspring: a move emptied the left shoulder, whose own marker then
        # stayed unlabeled for 1.1 s. Limbs do not: a limb joint back from a long occlusion
        # took ghosts the state-free solve gave it (README, session 15).
        midx = untracked_adoptions(midx, fidx, subj.motion.seen_t, t - p.lost_after_s,
                                   self._head_child)  # fmt: skip
        # A joint the solve leaves empty keeps the marker that continues the id it held, where
        # the state-free solve confirmed that id for ``lost_after_s`` and the solve was offered
        # it: CMU 85_02's handspring squeezes the trunk past its learned pairs, and the left
        # shoulder, its marker in view under the same id, stayed unlabeled for 0.65 s. Limbs
        # too: limited to the torso, 41 runs of seeds 1-55 score lower, none higher.
        b = subj.buffers
        midx = confirmed_ids_kept(midx, ids, available, subj.lost_id, subj.agree_n,
                                  p.lost_after_s * self.rate, b.cidx, b.unary)  # fmt: skip
        # A marker returning to an occluded joint and its occluded child: whose is it?
        midx = self._bridge(subj, midx, markers, head_pos, pred)
        agree = agreement(midx, fidx)
        subj.agree = agree
        cost_t = None
        counts: dict[tuple[int, ...], int] = {}
        unconfirmed: dict[tuple[int, ...], int] = {}
        proposals: list[tuple[IntArray, tuple[int, ...]]] = []
        if not same_labels(midx, fidx):  # one labeling proposes no correction of itself
            # A swap of a joint and its child is judged with the joint's parent where tracking
            # leaves that one unseen (:func:`reid.with_swap_parent`): CMU 85_12, the right
            # wrist and hand swapped after a dropout kept the elbow's marker out for 2.2 s.
            proposals = [
                (hyb, tuple(np.flatnonzero(hyb != midx).tolist()))
                for hyb in (
                    with_swap_parent(h, midx, fidx, self.topo.parents)
                    for h in relabelings(midx, fidx)
                )
                if not (p.reid_same_joints and not np.array_equal(hyb >= 0, midx >= 0))
            ]
            proposals += self._replacements(subj, midx, fidx, ids)
        adopt = midx.copy() if proposals else midx
        for hyb, key in proposals:
            # Nor may a move give an occluded joint a marker that was in view beside its own
            # (the tracking candidates' rule, :meth:`_coexisted`): CMU 85_02's handspring moved
            # the right shoulder's marker, under one id for seconds, to a knee hidden a frame
            # before, the shoulder's stretched torso pairs costing more than "not seen".
            if takes_coexisting(hyb, midx, subj.coexisted):
                continue
            # Nor may it leave a torso joint empty whose marker the state-free solve has
            # confirmed for ``lost_after_s`` (the time after which a joint counts as lost; here,
            # as found): CMU 85_02's handspring squeezes the trunk, its torso pairs cost more
            # than "not seen", and the state-free solve gave the left shoulder's marker, agreed
            # for seconds, to the hidden left knee for 0.45 s.
            if empties_confirmed(hyb, midx, ids, subj.lost_id, subj.agree_n, self._head_child,
                                 p.lost_after_s * self.rate):  # fmt: skip
                continue
            # Nor may it give another joint a marker its joint has confirmed for that long (any
            # joint: DTrack kept the id all along): CMU 85_12 at 60 Hz seed 22, a move gave the
            # right wrist's marker to the right elbow and the left hand's to the right wrist,
            # and the arm was wrong for 0.5 s.
            if moves_confirmed(hyb, midx, ids, subj.lost_id, subj.agree_n,
                               p.lost_after_s * self.rate):  # fmt: skip
                continue
            if cost_t is None:
                cost_t = self._labeling_cost(subj, midx, markers, pred, sig, head_pos, axis)
            cost_h = self._labeling_cost(subj, hyb, markers, pred, sig, head_pos, axis)
            if cost_h < cost_t - p.reid_margin:
                counts[key] = subj.reid_counts.get(key, 0) + 1
                if counts[key] >= p.commit_frames:
                    adopt[list(key)] = hyb[list(key)]
                    del counts[key]
            # A move that takes its markers only from torso joints the state-free solve never
            # confirmed under them is adopted once proposed for ``lost_after_s`` in a row, at
            # any cost: tracking prices it with the lengths a wrong start taught. PiG motion at
            # 60 Hz, the right pelvis hidden at the start: the right wrist's marker started as
            # the pelvis, the state-free solve gave it to the wrist in every frame, and the
            # pelvis' own marker, back at 0.8 s, stayed unlabeled to the end (85.2 %).
            elif np.isfinite(cost_h) and takes_only_unconfirmed_torso(
                hyb, midx, subj.agree_n, self._head_child
            ):
                unconfirmed[key] = subj.reid_unconfirmed.get(key, 0) + 1
                if unconfirmed[key] >= p.lost_after_s * self.rate:
                    adopt[list(key)] = hyb[list(key)]
                    del unconfirmed[key]
        subj.reid_counts = counts
        subj.reid_unconfirmed = unconfirmed
        changed = adopt != midx if proposals else None  # nothing proposed: nothing adopted
        if changed is not None and np.count_nonzero(changed):
            # A joint whose marker the move gives another joint forgets the lengths that marker
            # taught it, or they keep its own marker out: PiG motion, the right wrist's marker
            # started as the right pelvis (hidden at the start), and once a move gave it back
            # to the wrist, the pelvis' head distance (the wrist's, 33 % long) left both pelvis
            # markers unlabeled for 2.6 s (86.3 %). The move resets the pelvis' track, so the
            # 1 s forget of an unseen torso joint never came.
            taught = taught_by_moved(midx, adopt, subj.bones.count, subj.agree_n)
            if taught.any():
                self._forget_lengths(subj, taught, torso_pairs=True)
            midx = adopt
            agree = agreement(midx, fidx)  # the lengths learn from the adopted labeling
            subj.agree = agree
            self._fresh_tracks(subj, changed)
            reinit = 1
        if self._fold_joint.shape[0]:
            midx, unfolded = self._unfold(subj, midx, markers, ids, fidx)
            reinit = max(reinit, unfolded)
        midx, unmirrored = self._unmirror(subj, midx, markers, ids, axis)
        reinit = max(reinit, unmirrored)
        midx, unreversed = self._unreverse(subj, midx, markers, head_pos, head_rot)
        reinit = max(reinit, unreversed)
        if subj.coasting:
            carried = self._head_from_trunk(subj, midx, markers, t)
            if carried is not None:
                head_pos, subj.head_rot = carried
                subj.anchor_t = t
        # Motion update, keep-bones, length learning (only from joints the state-free solve
        # labels the same way: a swap that tracking keeps, ankle/foot, must not teach the bones
        # its own lengths), track age and confidence: one compiled pass.
        m, tp, bn, pr, sk = subj.motion, self.topo, subj.bones, subj.pairs, subj.skips
        fx = subj.flexion
        rate = self.rate
        if self._alpha[0] != rate:
            self._alpha = (rate, p.learn_alpha(rate))
        alpha = self._alpha[1]
        # Into the arrays they replace: the motion's positions, the length models' sigma
        # (a cache, None when invalidated), the streak.
        bsig = bn._sigma if bn._sigma is not None else np.empty_like(bn.mean)
        psig = pr._sigma if pr._sigma is not None else np.empty_like(pr.mean)
        conf, status, conf_mean, any_seen = (
            take_labeling(
                midx, markers, ids, pred, sig, head_pos, head_rot, subj.yaw, agree, t, tp.parents,
                tp.child_start, tp.child_list, tp.pair_a, tp.pair_b, tp.chir_left, tp.chir_right,
                self._gp, m.t, m.vel, m.seen_pos, m.seen_t, m.innov, m.offset, m.known, m.last_id,
                bn.mean, bn.var, bn.count, bn.flex, pr.mean, pr.var, pr.count, pr.flex, sk.mean,
                sk.var, sk.count, sk.flex, subj.streak, axis, subj.coasting, p.damping_s,
                max(alpha, 0.05), alpha, p.bone_floor_rel, p.bone_floor_mm, p.symmetry_rel,
                p.symmetry_mm, p.noise_mm, p.chirality_cost, p.pair_cap, p.commit_frames,
                p.long_gap_s, KEEP_BONES_ITERATIONS, tp.torso, fx.bones, fx.xtx, fx.xty, fx.yty,
                m.pos, bsig, psig,
            )
        )  # fmt: skip
        bn._sigma, pr._sigma = bsig, psig
        pos = m.pos
        remember_ids(midx, ids, subj.agree, subj.lost_id, subj.prev_id, subj.agree_n, subj.agreed)
        self._forget_unconfirmed_torso(subj, midx, t)
        m.t = t
        sk._sigma = None
        if any_seen:
            subj.last_seen_any = t
        midx_out = midx.astype(np.int64)  # a copy
        midx_out[0] = -1
        res = SubjectResult(
            body_id=subj.body_id,
            state=SubjectState.TRACKING,
            confidence=conf_mean,
            positions=pos.copy(),
            marker_index=midx_out,
            status=status,
            joint_confidence=conf,
        )
        return res, reinit

    def _second_look(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        ids: IntArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        t: float,
    ) -> IntArray | None:
        """Within ``learn_window_s`` of an upright start: the start's own labeling of this
        frame, where it sees every joint, differs from tracking's, came out the same for
        ``commit_frames`` frames and fits the joints tracking sees clearly better (by
        ``reid_margin``, under the anthropometric prior); else None. It looks on frames with
        a marker tracking leaves unlabeled.

        With joints hidden, the prior fits the markers of a limb or the trunk shifted by one
        joint as well as the right labeling (a hidden joint costs its neighbours' dangles, a
        limb end one), and the lengths learned from a shifted start then keep it so: PiG
        motion at 60 Hz, the left pelvis, a wrist, an ankle and a foot hidden at the start,
        the right pelvis' marker started as the left pelvis, the right wrist's as the right
        pelvis and the right hand's as the wrist; the left pelvis' own marker, back at 0.6 s,
        stayed unlabeled for 2 s (60.6 %). Once every joint is in view the prior decides. A
        start that saw every joint can be wrong too, with a spare taken for a joint: PiG
        motion both 100 Hz seed 105, the left knee on a thigh marker and the left ankle and
        foot swapped, the knee's own marker unlabeled for 2.6 s (80.0 -> 98.6 %). A complete
        start labeling that agrees with tracking's on the joints tracking sees ends the check
        (each look is a start solve, 1-15 ms). The gain on the joints tracking sees is what
        counts, or a spare filling a hidden joint would shift a limb. Nor may it give an
        occluded joint a marker in view beside its own, or move a marker the state-free solve
        has confirmed for ``lost_after_s`` (the re-identification's rules).
        """
        nj = self.topo.n_joints
        p = self.params
        seen = midx >= 0
        seen[0] = False
        if t - subj.commit_t > p.learn_window_s:
            subj.check_start = False
            return None
        spare = available.copy()
        spare[midx[seen]] = False
        if not spare.any() or np.count_nonzero(available) < nj - 1:
            return None  # every marker labeled, or too few for every joint
        base = free.body_frame(head_pos, head_rot, self.skeleton.head_axes, markers, available,
                               self._reach_max)  # fmt: skip
        if base[2, 2] < UPRIGHT_COS:
            return None  # the start problem of a person lying is posed along the trunk
        head_dir = self._bone_dir @ (head_rot @ self.skeleton.head_axes.T).T
        prob = self._upright_start_problem(subj, markers, available, head_pos, head_rot,
                                           self._yaw(head_rot), head_dir)  # fmt: skip
        slots, _ = solve_exclusive(self.topo, prob, p.chirality_cost, p.pair_cap, p.start_depth)
        lab = assigned_markers(prob, slots)
        lab = free.prune_implausible(lab, markers, head_pos, self.topo, self._bone_ref, p)
        lab = self._ends_by_twins(lab, markers, head_pos)
        if np.any(lab[1:] < 0):
            subj.second_n = 0
            return None
        lab_ids = ids[lab]
        lab_ids[0] = -1
        if np.array_equal(lab[seen], midx[seen]):
            subj.check_start = False  # a complete view agrees: the start stands
            return None
        if subj.second_n and np.array_equal(subj.second_ids, lab_ids):
            subj.second_n += 1
        else:
            subj.second_ids, subj.second_n = lab_ids, 1
        if subj.second_n < p.commit_frames:
            return None
        if takes_coexisting(lab, midx, subj.coexisted) or moves_confirmed(
            lab, midx, ids, subj.lost_id, subj.agree_n, p.lost_after_s * self.rate
        ):
            return None
        # Compared on the joints tracking sees with a marker the start problem could give them
        # (a marker not among its joint's candidates leaves the joint out of both)
        tracked, second = slots_of(prob, midx), slots_of(prob, lab)
        same = tracked > 0
        if np.any(second[same] < 0):
            return None
        tracked, second = np.where(same, tracked, 0), np.where(same, second, 0)
        tp = self.topo
        cost_t = evaluate(tp, prob, tracked, p.chirality_cost, p.pair_cap)
        cost_s = evaluate(tp, prob, second, p.chirality_cost, p.pair_cap)
        return lab if cost_s < cost_t - p.reid_margin else None

    def _unfold(
        self, subj: _Subject, midx: IntArray, markers: FloatArray, ids: IntArray, fidx: IntArray
    ) -> tuple[IntArray, int]:
        """A limb folded back past a joint's ``max_bend`` for ``commit_frames`` frames: its two
        markers swapped (:mod:`folds`), the lengths and tracks the swap taught forgotten.

        The bend is measured from the joint's parent; where tracking leaves the parent unseen,
        from the marker the state-free solve gives it (if no joint holds that one). A swapped
        pair keeps its parent out: CMU 85_12, the arm back from its 2 s gap with wrist and hand
        markers swapped, the elbow's marker came back beside a "wrist" a hand's length too
        far, and the three stayed wrong for 2.7 s.
        """
        tp = self.topo
        anchored = free_adoptions(midx, fidx, self._fold_parent)
        e = self._fold_from
        confirmed = (fidx[e] >= 0) & (fidx[e] == anchored[e])
        swap = folded_swaps(anchored, markers, ids, self._born_now, tp.parents, self._fold_joint,
                            self._fold_child, self._fold_cos, self._fold_expected,
                            subj.fold_count, subj.fold_ids, self.params.commit_frames,
                            confirmed)  # fmt: skip
        if not swap.shape[0]:
            return midx, 0
        return self._swapped(subj, midx, self._fold_joint[swap], self._fold_child[swap]), 1

    def _unmirror(
        self, subj: _Subject, midx: IntArray, markers: FloatArray, ids: IntArray, axis: FloatArray
    ) -> tuple[IntArray, int]:
        """A torso twin pair labeled mirrored for ``commit_frames`` frames: its two markers
        swapped (:func:`torso.mirrored_swaps`), the lengths and tracks the swap taught forgotten.

        PiG motion, the right pelvis marker hidden at the start: the left pelvis' marker
        started as the right pelvis (the left elbow's as the left pelvis), and when the right
        pelvis' came back the left pelvis took it. The lengths the start taught fit the
        mirrored pair better than the chirality term could price it, and the state-free solve
        labeled it so too: mirrored for 2.5 s (86.0 %).
        """
        tp = self.topo
        swap = mirrored_swaps(
            midx, markers, ids, tp.chir_left, tp.chir_right, axis, subj.mirror_count,
            subj.mirror_ids, self.params.commit_frames,
        )  # fmt: skip
        if not swap.shape[0]:
            return midx, 0
        return self._swapped(subj, midx, tp.chir_left[swap], tp.chir_right[swap]), 1

    def _unreverse(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
    ) -> tuple[IntArray, int]:
        """A foot pointing back for ``lost_after_s`` while the subject stands (its ankle's
        occlusions pause the count): its marker and its ankle's swapped
        (:func:`folds.reversed_ends`), what the swap taught forgotten.

        A start with an ankle hidden gives the ankle the foot's marker (a hidden joint in
        mid-chain costs its two bones' dangles, a missing limb end one); when the ankle's own
        marker comes back the foot takes it, and the lengths the start taught fit the swap:
        PiG motion occlusion 60 Hz seed 130, swapped from 0.4 s to the end (86.9 %). Upright:
        the trunk (head over the feet's torso joints) nearer vertical than horizontal, as the
        mean pose's directions assume; a person lying or rolling is left alone.
        """
        if not self._feet.shape[0]:
            return midx, 0
        frames = max(1, math.ceil(self.params.lost_after_s * self.rate))
        swap = reversed_ends(midx, markers, self._feet, self._feet_root, self.topo.parents,
                             self._feet_dir, head_pos, head_rot, self.skeleton.head_axes,
                             UPRIGHT_COS, subj.reverse_count, frames)  # fmt: skip
        if not swap.shape[0]:
            return midx, 0
        feet = self._feet[swap]
        return self._swapped(subj, midx, self.topo.parents[feet], feet), 1

    def _swapped(self, subj: _Subject, midx: IntArray, a: IntArray, b: IntArray) -> IntArray:
        """``midx`` with the markers of the joints ``a[i]`` and ``b[i]`` swapped; what the
        swapped labeling taught those joints (lengths, torso pairs, tracks) is forgotten.

        A mirrored pelvis taught each shoulder-to-pelvis diagonal the other's length: kept,
        they priced the swapped-back pair as the mirror (CMU 85_02 both 60 Hz seed 80: 88.5 %
        with them, 93.0 % without).
        """
        midx = midx.copy()
        moved = np.zeros(self.topo.n_joints, np.bool_)
        for j, k in zip(a.tolist(), b.tolist(), strict=True):  # in turn: pairs may share a joint
            midx[j], midx[k] = midx[k], midx[j]
            moved[j] = moved[k] = True
        self._forget_lengths(subj, moved, torso_pairs=True)
        self._fresh_tracks(subj, moved)
        return midx

    @staticmethod
    def _fresh_tracks(subj: _Subject, joints: BoolArray) -> None:
        """``joints`` (J,) relabeled: their tracks start over (no velocity, no streak)."""
        subj.motion.seen_t[joints] = -math.inf
        subj.motion.vel[joints] = 0.0
        subj.streak[joints] = 0

    def _replacements(
        self, subj: _Subject, midx: IntArray, fidx: IntArray, ids: IntArray
    ) -> list[tuple[IntArray, tuple[int, ...]]]:
        """Re-identification proposals that replace one joint's marker.

        A joint holding a marker the state-free solve leaves out, while it gives the joint a
        marker tracking leaves unlabeled: a spare taken while the joint's own was hidden and
        kept by its id after the own came back (CMU 85_12: a heel-side spare as the ankle, then
        the foot took the ankle's marker). Only where the state-free solve has not confirmed
        the joint's present marker for ``commit_frames`` frames (a marker it confirmed may yet
        lose to a spare at a better length), and not for a marker remembered as a spare beside
        the joint.
        """
        out: list[tuple[IntArray, tuple[int, ...]]] = []
        js = replacement_joints(midx, fidx, subj.agree_n, self.params.commit_frames, ids,
                                subj.coexist_ids, subj.coexist_bits)  # fmt: skip
        for j in js.tolist():
            hyb = midx.copy()
            hyb[j] = fidx[j]
            out.append((hyb, (j,)))
        return out

    def _reid_labeling(
        self,
        subj: _Subject,
        markers: FloatArray,
        available: BoolArray,
        midx: IntArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        axis: FloatArray,
        t: float,
    ) -> tuple[IntArray, bool]:
        """The state-free labeling of a committed subject (the mean pose in the head's yaw
        frame, the learned lengths) in one compiled call (:func:`init.reid_labeling`)."""
        p, tp = self.params, self.topo
        subj.lying = False
        fidx: IntArray
        differs: bool
        fidx, differs = free.reid_labeling(
            markers, available, head_pos, tp.paths, tp.parents, tp.order, tp.child_start,
            tp.child_list, tp.torso, tp.free_roots, tp.pair_a, tp.pair_b, tp.chir_left,
            tp.chir_right, head_rot, self.skeleton.head_axes, subj.pose, self._prior_sig,
            subj.bones.mean, subj.bones.sigma(p), subj.pairs.mean, subj.pairs.sigma(p), axis,
            self._bone_dir, p.direction_weight, p.dangle_cost, p.miss_cost, free.PRIOR_CAP,
            p.kmax_free, p.noise_mm, p.chirality_cost, p.pair_cap, midx, subj.motion.seen_t,
            t - p.lost_after_s,
        )  # fmt: skip
        return fidx, differs

    def _labeling_cost(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        pred: FloatArray,
        sig: FloatArray,
        head_pos: FloatArray,
        axis: FloatArray,
    ) -> float:
        p, t, fx = self.params, self.topo, subj.flexion
        # Limb-root bones at their direction's length, as the tracking solve prices them: an
        # upright re-identification in CMU 85_02's handspring gave a hidden knee the right
        # shoulder's marker, a trunk diagonal as long as a thigh but pointing up the trunk.
        cost: float = total_labeling_cost(
            t.parents, t.pair_a, t.pair_b, t.chir_left, t.chir_right, midx, markers, pred, sig,
            head_pos, p.noise_mm, subj.bones.mean, subj.bones.sigma(p), subj.pairs.mean,
            subj.pairs.sigma(p), axis, p.chirality_cost, p.pair_cap, fx.measured, fx.frame,
            fx.bones, fx.coef, p.prior_range[0], p.prior_range[1], p.bone_floor_rel,
            p.bone_floor_mm,
        )  # fmt: skip
        return cost

    def _ends_by_twins(self, midx: IntArray, markers: FloatArray, head_pos: FloatArray) -> IntArray:
        """At the start, the last marker of a limb whose next joint is unseen: which joint?

        Before commit the bones have only anthropometric ranges, wide enough for a forearm and
        a forearm plus hand alike, and the solve gives a lone end marker to the joint nearer
        the root (a hand marker labeled the wrist while the wrist's own is hidden; the bones
        learned at commit then keep it so). Where the twin limb shows both joints, the marker
        is the one whose twin distance from the parent (the twin's bone, or its bone plus the
        next) it fits: a left and a right forearm differ by a few percent, a forearm and a
        forearm-plus-hand by the hand.
        """
        tp = self.topo
        par, tw = tp.parents, tp.mirror
        out = midx
        for j in range(1, tp.n_joints):
            q, k0, k1 = int(par[j]), int(tp.child_start[j]), int(tp.child_start[j + 1])
            if out[j] < 0 or k1 - k0 != 1 or int(tw[j]) == j:
                continue
            k = int(tp.child_list[k0])
            jt, kt, qt = int(tw[j]), int(tw[k]), int(tw[q]) if q > 0 else 0
            if out[k] >= 0 or min(out[jt], out[kt]) < 0 or (qt > 0 and out[qt] < 0):
                continue
            if q > 0 and out[q] < 0:
                continue
            anchor = head_pos if q == 0 else markers[out[q]]
            anchor_t = head_pos if qt == 0 else markers[out[qt]]
            d = float(np.linalg.norm(markers[out[j]] - anchor))
            bone = float(np.linalg.norm(markers[out[jt]] - anchor_t))
            skip = float(np.linalg.norm(markers[out[kt]] - anchor_t))
            if abs(d - skip) < abs(d - bone):
                out = out.copy()
                out[k], out[j] = out[j], -1
        return out

    def _finish_free(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        ids: IntArray,
        available: BoolArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        t: float,
        dt: float,
        prob: Problem,
    ) -> SubjectResult:
        p = self.params
        nj = self.topo.n_joints
        midx = free.prune_implausible(midx, markers, head_pos, self.topo, self._bone_ref, p)
        midx = self._ends_by_twins(midx, markers, head_pos)
        if subj.stable >= p.commit_frames - 1:  # this frame may commit
            midx = self._carried_start(subj, midx, markers, available, dt)
        seen, pos, lengths = free.labeled_lengths(midx, markers, head_pos, self.topo.parents)
        torso_seen = int(np.sum(~seen[self.topo.torso])) <= COMMIT_TORSO_MISSING
        lo = p.prior_range[0] * self._bone_ref - p.bone_floor_mm
        hi = p.prior_range[1] * self._bone_ref + p.bone_floor_mm
        ok_len = np.all(~np.isfinite(lengths) | ((lengths >= lo) & (lengths <= hi)))
        valid = (
            torso_seen
            and float(np.mean(seen[1:])) >= COMMIT_SEEN_FRACTION
            and bool(ok_len)
            and free.symmetric(lengths, self.topo.mirror, p.symmetry_rel, p.symmetry_mm)
        )
        if valid and subj.tentative is not None and subj.tentative_pos is not None:
            tol = p.gate_extra(dt) + p.gate_sigmas * p.noise_mm
            same = free.same_labeling(subj.tentative, subj.tentative_pos, midx, pos, tol,
                                      COMMIT_SEEN_FRACTION)  # fmt: skip
            subj.stable = subj.stable + 1 if same else 1
        else:
            subj.stable = 1 if valid else 0
        prev_pos = subj.tentative_pos
        subj.tentative = midx.copy() if valid else None
        subj.tentative_pos = pos.copy() if valid else None
        if valid and subj.stable >= p.commit_frames:
            return self._start(subj, midx, markers, ids, head_pos, head_rot, t, dt, prob,
                               prev_pos)  # fmt: skip
        if not valid:
            midx = np.full(nj, -1, np.int64)
            seen = np.zeros(nj, np.bool_)
            pos = np.full((nj, 3), np.nan)
            pos[0] = head_pos
        return self._start_result(subj, midx, pos, seen, 0.3)

    def _start(
        self,
        subj: _Subject,
        midx: IntArray,
        markers: FloatArray,
        ids: IntArray,
        head_pos: FloatArray,
        head_rot: FloatArray,
        t: float,
        dt: float,
        prob: Problem | None = None,
        prev_pos: FloatArray | None = None,
    ) -> SubjectResult:
        """Commit ``subj`` to the start labeling ``midx`` (its rivals from the start problem
        ``prob``, its velocities from last frame's ``prev_pos``, where given)."""
        seen, pos, lengths = free.labeled_lengths(midx, markers, head_pos, self.topo.parents)
        self._commit(subj, midx, pos, seen, lengths, prev_pos, head_rot, t, dt)
        subj.start_ids = np.where(midx >= 0, ids[np.maximum(midx, 0)], -1)
        subj.start_ids[0] = -1
        subj.commit_t = t
        subj.check_start = not subj.lying
        if prob is not None:
            rivals = self._start_rivals(prob, midx)
            subj.rivals = {int(ids[i]): b for i, b in rivals.items()}
        return self._start_result(subj, midx, pos, seen, 0.6)

    def _start_result(
        self, subj: _Subject, midx: IntArray, pos: FloatArray, seen: BoolArray, level: float
    ) -> SubjectResult:
        """A subject's result at or before its start: joints ``seen`` measured, at
        confidence ``level``, the others missing (the head measured, confidence 1)."""
        conf = np.where(seen, level, 0.0)
        conf[0] = 1.0
        status = np.where(seen, int(JointStatus.MEASURED), int(JointStatus.MISSING))
        status[0] = int(JointStatus.MEASURED)
        out_idx = midx.astype(np.int64)  # a copy
        out_idx[0] = -1
        return SubjectResult(
            body_id=subj.body_id,
            state=SubjectState.TRACKING if subj.committed else SubjectState.INITIALIZING,
            confidence=float(np.mean(conf)),
            positions=pos,
            marker_index=out_idx,
            status=status.astype(np.int64),
            joint_confidence=conf.astype(np.float64),
        )

    def _carried_start(
        self, subj: _Subject, midx: IntArray, markers: FloatArray, available: BoolArray, dt: float
    ) -> IntArray:
        """The start labeling to commit: last frame's, carried onto this frame's markers (those
        ``available``: no other subject's), where last frame saw every joint and this frame's
        labeling does not and moves a marker to another joint (if the carried one sees as many
        joints).

        A joint hidden in the frame a start commits leaves the limb's other markers to a shift:
        CMU 85_12, every joint right in the first two frames, the right ankle hidden in the
        third, whose labeling gave the foot's marker to the ankle, and the two stayed swapped
        for 6 s (87.0 %). Last frame's complete labeling says which marker is the foot's;
        where it was not complete (PiG's walk, the head body's first frames) the two frames'
        labelings are no better than each other, and the present one stands.
        """
        prev, prev_pos = subj.tentative, subj.tentative_pos
        if prev is None or prev_pos is None or np.any(prev[1:] < 0) or np.all(midx[1:] >= 0):
            return midx
        p = self.params
        tol = p.gate_extra(dt) + p.gate_sigmas * p.noise_mm
        if not free.marker_changed_joints(midx, markers, prev_pos, tol):
            return midx
        mine = np.where(available[:, None], markers, np.nan)  # not another subject's
        carried = free.carried_labeling(prev_pos, mine, tol)
        if np.count_nonzero(carried[1:] >= 0) < np.count_nonzero(midx[1:] >= 0):
            return midx
        return carried

    def _start_rivals(self, prob: Problem, midx: IntArray) -> dict[int, int]:
        """Marker index -> bitmask of the joints it was a rival for in the start labeling
        ``midx``: another free candidate of the joint, closer to the chosen marker than the
        joint's shortest child bone could be (a spare marker by the joint's own, as in
        :meth:`_wait_if_ambiguous`), whose local cost (unary, bones and directions to the
        labeled neighbours, torso pairs: the solver's terms, with the markers' own noise left
        out) is within ``reid_margin`` of the chosen one's: the start's prior could not tell
        the two apart."""
        p = self.params
        tp = self.topo
        nj = tp.n_joints
        rivals: dict[int, int] = {}
        used = set(int(m) for m in midx[1:].tolist() if m >= 0)
        slot = np.zeros(nj, np.int64)
        for j in range(1, nj):
            if midx[j] >= 0:
                hit = np.flatnonzero(prob.cidx[j] == midx[j])
                slot[j] = int(hit[0]) if hit.shape[0] else 0
        in_torso = {int(x) for x in tp.torso.tolist()}
        lo_rel = p.prior_range[0]

        def local(j: int, a: int) -> float:
            c = float(prob.unary[j, a])
            x = prob.cpos[j, a]
            q = int(tp.parents[j])
            nbrs = [(q, j)] if q == 0 or midx[q] >= 0 else []
            for k in tp.child_list[tp.child_start[j] : tp.child_start[j + 1]].tolist():
                if midx[k] >= 0:
                    nbrs.append((k, k))
            for o, bone in nbrs:
                y = prob.cpos[o, slot[o]] if o != 0 else prob.cpos[0, 0]
                e = float(np.linalg.norm(x - y)) - float(prob.bone_len[bone])
                c += min(0.5 * e * e / float(prob.bone_sig[bone]) ** 2, p.pair_cap)
                if prob.dir_weight > 0.0:
                    child, parent = (x, y) if bone == j else (y, x)
                    v = child - parent
                    n = float(np.linalg.norm(v))
                    cosv = float(v @ prob.bone_dir[bone]) / n if n > 0 else -1.0
                    c += prob.dir_weight * 0.5 * (1.0 - cosv)
            if j in in_torso:
                pairs = zip(tp.pair_a.tolist(), tp.pair_b.tolist(), strict=True)
                for i, (pa, pb) in enumerate(pairs):
                    o = pb if pa == j else (pa if pb == j else -1)
                    if o < 0 or midx[o] < 0:
                        continue
                    e = float(np.linalg.norm(x - prob.cpos[o, slot[o]])) - float(prob.pair_len[i])
                    c += min(0.5 * e * e / float(prob.pair_sig[i]) ** 2, p.pair_cap)
            return c

        for j in range(1, nj):
            a0 = int(slot[j])
            if midx[j] < 0 or a0 == 0:
                continue
            kids = tp.child_list[tp.child_start[j] : tp.child_start[j + 1]].tolist()
            gap = min((lo_rel * float(prob.bone_len[k]) for k in kids), default=np.inf)
            c0 = local(j, a0)
            for a in range(1, prob.cidx.shape[1]):
                i = int(prob.cidx[j, a])
                if i < 0 or i == midx[j] or i in used or not np.isfinite(prob.unary[j, a]):
                    continue
                if float(np.linalg.norm(prob.cpos[j, a] - prob.cpos[j, a0])) >= gap:
                    continue
                if local(j, a) < c0 + p.reid_margin:
                    rivals[i] = rivals.get(i, 0) | (1 << j)
        return rivals

    def _commit(
        self,
        subj: _Subject,
        midx: IntArray,
        pos: FloatArray,
        seen: BoolArray,
        lengths: FloatArray,
        prev_pos: FloatArray | None,
        head_rot: FloatArray,
        t: float,
        dt: float,
    ) -> None:
        m = subj.motion
        subj.bones.commit(lengths)
        self._guess_unmeasured_bones(subj)
        t_ = self.topo
        pb = seen[t_.pair_a] & seen[t_.pair_b]
        subj.skips.commit(skip_lengths(pos, seen, self._gp, self._joint_idx, t_.parents))
        subj.pairs.commit(
            np.where(pb, np.linalg.norm(pos[t_.pair_a] - pos[t_.pair_b], axis=1), np.nan)
        )
        m.seen_pos[seen] = pos[seen]
        m.seen_t[seen] = t
        m.pos = np.where(seen[:, None], pos, m.pos)
        if prev_pos is not None:
            v = (pos - prev_pos) / max(dt, 1e-6)
            m.vel = np.where(np.isfinite(v), v, 0.0)
        m.last_id[:] = -1
        par = np.maximum(t_.parents, 0)
        both = seen & seen[par]
        both[0] = False
        # Offsets in the frames the prediction keeps them in (:mod:`prediction`): a torso
        # joint's in the head's, the others' in its yaw frame.
        frame = np.where((par == 0)[:, None, None], head_rot, self._yaw(head_rot))
        m.offset[both] = np.einsum("jr,jrc->jc", pos[both] - pos[par[both]], frame[both])
        m.known[both] = True
        # Joints unseen at the start: the start pose's bone (mean pose, in the frame the start
        # was solved in) as their offset, so that they are predicted where their limb hangs
        # (the candidates are the markers nearest the prediction) rather than at the head.
        guess = ~both
        guess[0] = False
        bone = (subj.pose - subj.pose[par]) @ subj.start_frame.T  # room
        m.offset[guess] = np.einsum("jr,jrc->jc", bone[guess], frame[guess])
        m.known[guess] = True
        m.t = t
        subj.streak = np.where(seen, self.params.commit_frames, 0)
        subj.agree = seen.copy()  # the start labeling is the state-free solve's
        subj.agreed = seen.copy()
        subj.lost_id = np.full(seen.shape[0], -1, np.int64)
        subj.prev_id = np.full(seen.shape[0], -1, np.int64)
        subj.agree_n = np.where(seen, self.params.commit_frames, 0).astype(np.int64)
        subj.committed = True
        subj.last_seen_any = t

    def _guess_unmeasured_bones(self, subj: _Subject) -> None:
        """Bones not measured: the twin's length, else the reference scaled to the subject with
        the anthropometric range as its spread (:meth:`LengthModel.fill_unmeasured`)."""
        lo, hi = self.params.prior_range
        subj.bones.fill_unmeasured(self._bone_ref, self.topo.mirror, max(1.0 - lo, hi - 1.0))

    def _forget_vanished_start(self, subj: _Subject, present: IntArray) -> None:
        """Within ``lost_after_s`` of the commit: a joint whose start marker has vanished while
        a start rival of it (:meth:`_start_rivals`) is still in view forgets the lengths that
        marker taught (its bone, its children's, the grandparent distances through it).

        The start could not tell the two apart, and a marker gone so soon is more likely a
        passing spare than the joint's own: HDM05's start took a spare 10 cm from the left
        toe marker for the foot, and the foot length it taught kept the real marker out for
        0.8 s after the spare went. The forgotten bones fall back to the twin's length (or the
        scaled reference) until measured again. A start marker gone with no rival in view (an
        occlusion) keeps what it taught: forgetting then lost up to 5 points on the CMU and PiG
        occlusion / both rows.
        """
        gone = vanished(subj.start_ids, present)
        if not np.count_nonzero(gone):
            return
        here = set(present.tolist())
        rival_bits = 0
        for rid, bits in subj.rivals.items():
            if rid in here:
                rival_bits |= bits
        gone &= (self._bits & rival_bits) != 0
        if not gone.any():
            return
        self._forget_lengths(subj, gone)
        subj.start_ids = np.where(gone, -1, subj.start_ids)

    def _forget_unconfirmed_torso(self, subj: _Subject, midx: IntArray, t: float) -> None:
        """A torso joint unseen for ``lost_after_s`` while its subject is tracked, whose bone
        was measured for less than ``learn_window_s``, forgets, once, the lengths it cannot
        confirm: its bone, its torso pairs, its children's bones.

        Lengths a wrong start taught keep the joint's own marker out for good: CMU 85_12
        occlusion seed 5, the left wrist's marker, hanging by the hip, started as the left
        pelvis; once the wrist took it back, the pelvis' head distance and torso pairs (the
        wrist's) left the true pelvis marker unlabeled for 4 s. Lengths measured for a whole
        learning window are the body's, and are kept: the ``stress`` scenario's left shoulder,
        tracked 3 s and hidden 2 s, forgot them, took a ghost, and the ghost's length kept its
        own marker out (99.78 -> 98.87 % on seed 2). Limbs keep theirs: a limb joint back from
        a long occlusion without its lengths took ghosts (the 20 occlusion / both rows of
        seeds 1-3: 99.40 -> 99.04 %), and a torso joint has three pairs to check it.
        """
        p = self.params
        gone, some = unconfirmed_torso(subj.stale, midx, subj.motion.seen_t, self._head_child,
                                       subj.bones.count, t, p.lost_after_s,
                                       p.learn_window_s * self.rate)  # fmt: skip
        if not some:
            return
        self._forget_lengths(subj, gone, torso_pairs=True)

    def _forget_lengths(
        self, subj: _Subject, joints: BoolArray, *, torso_pairs: bool = False
    ) -> None:
        """What markers wrongly taken by ``joints`` (J,) taught: their bones, their children's,
        the grandparent distances through them, and with ``torso_pairs`` the torso pairs they
        are in (back to the reference); the bones fall back to the twin's length (or the scaled
        reference) until measured again."""
        tp = self.topo
        if torso_pairs:
            subj.pairs.forget(joints[tp.pair_a] | joints[tp.pair_b], self._pair_ref)
        par = np.maximum(tp.parents, 0)
        bone = joints | joints[par]
        bone[0] = False
        subj.bones.forget(bone)
        self._guess_unmeasured_bones(subj)
        skip = bone | joints[np.maximum(self._gp, 0)]
        skip[0] = False
        subj.skips.forget(skip)

    def _held(self, frame: FrameInput) -> TrackResult:
        """A frame without a usable marker (all occluded, or a datagram cut before its
        markers) is no observation: nothing learns from it or ages by it (the next frame's
        step covers the gap, as for a lost frame), and every committed subject is reported
        where it was, its joints ``predicted``."""
        return TrackResult(
            frame=int(frame.frame),
            subjects=[
                self._absent_result(subj, SubjectState.TRACKING)
                for subj in self._subjects.values()
                if subj.committed
            ],
            unlabeled=np.zeros(0, np.int64),
            info={"held": "no usable marker"},
        )

    def _absent_result(
        self, subj: _Subject, state: SubjectState = SubjectState.LOST
    ) -> SubjectResult:
        """``subj`` where it was, no marker labeled: its joints predicted (missing before
        commit)."""
        nj = self.topo.n_joints
        known = subj.committed
        pos = subj.motion.pos.copy() if known else np.full((nj, 3), np.nan)
        return SubjectResult(
            body_id=subj.body_id,
            state=state,
            confidence=0.0,
            positions=pos,
            marker_index=np.full(nj, -1, np.int64),
            status=np.full(nj, int(JointStatus.PREDICTED if known else JointStatus.MISSING)),
            joint_confidence=np.zeros(nj),
        )


def _shaped(frame: Any) -> bool:
    try:
        return int(np.asarray(frame.markers).size) % 3 == 0
    except Exception:
        return False
