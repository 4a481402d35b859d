"""A tracked subject's per-frame bookkeeping after its labeling is final, in one compiled pass.

Once the frame's labeling of a committed subject is decided (tracking, re-identification,
grandparent bridge), the same fixed sequence follows every frame: the motion model takes the
measured joints (:func:`prediction.update_motion`), predicted joints go back on their bones
(:func:`prediction.keep_bones`), the bone, torso-pair and grandparent lengths learn from the
joints the state-free solve agrees on (:func:`bones.learn_lengths`), the track ages, and the
confidence is computed (:func:`confidence.joint_confidence`). Called one by one from Python this
was some twenty small numpy operations and eight kernel calls per subject and frame; here it is
one call with the same arithmetic in the same order (identical results, see
``tests/tracking/robust/test_kernels.py``).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.bones import distances, learn_lengths, length_sigma, skip_lengths
from service.tracking.robust.confidence import joint_confidence
from service.tracking.robust.flexion import learn_flexion
from service.tracking.robust.prediction import keep_bones, update_motion

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@numba.njit(cache=True)
def take_labeling(
    midx: IntArray,
    markers: FloatArray,
    ids: IntArray,
    pred: FloatArray,
    sig: FloatArray,
    head_pos: FloatArray,
    head_rot: FloatArray,
    yaw: FloatArray,
    agree: BoolArray,
    t: float,
    parents: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    grandparents: IntArray,
    # motion model (updated in place; pos is returned new)
    t_prev: float,
    vel: FloatArray,
    seen_pos: FloatArray,
    seen_t: FloatArray,
    innov: FloatArray,
    offset: FloatArray,
    known: BoolArray,
    last_id: IntArray,
    # lengths (updated in place)
    bone_mean: FloatArray,
    bone_var: FloatArray,
    bone_count: FloatArray,
    bone_flex: FloatArray,
    pair_mean: FloatArray,
    pair_var: FloatArray,
    pair_count: FloatArray,
    pair_flex: FloatArray,
    skip_mean: FloatArray,
    skip_var: FloatArray,
    skip_count: FloatArray,
    skip_flex: FloatArray,
    streak: IntArray,
    axis: FloatArray,
    coasting: bool,
    # parameters
    damping_s: float,
    motion_alpha: float,
    learn_alpha: float,
    floor_rel: float,
    floor_mm: float,
    guess_rel: float,
    guess_mm: float,
    noise_mm: float,
    chir_weight: float,
    cap: float,
    commit_frames: int,
    long_gap_s: float,
    keep_iterations: int,
    # the limb-root bones' direction fit (:func:`flexion.learn_flexion`, updated in place)
    torso: IntArray,
    flex_bones: IntArray,
    flex_xtx: FloatArray,
    flex_xty: FloatArray,
    flex_yty: FloatArray,
    # outputs, written in place (arrays returned to Python cost ~0.4 us each)
    out_pos: FloatArray,
    out_bone_sig: FloatArray,
    out_pair_sig: FloatArray,
) -> tuple[FloatArray, IntArray, float, bool]:
    """The bookkeeping of :meth:`RobustTracker._finish_tracking` after the labeling ``midx``
    (J,) (marker index, -1 unseen; the head's entry is ignored) is final. The direction fit
    learns from the joints ``agree`` marks, as the lengths do.

    Writes the new positions (J, 3), the streak (J,, in place) and the bones' and pairs' sigma
    after learning; returns the joint confidence (J,), status (J,), mean confidence and
    whether a joint other than the head was seen.
    """
    nj = parents.shape[0]
    seen = np.empty(nj, np.bool_)
    meas = np.empty((nj, 3))
    mid = np.empty(nj, np.int64)
    any_seen = False
    for j in range(nj):
        seen[j] = midx[j] >= 0 or j == 0
        # Element-wise: a row view is a refcounted array (see chains.pair_cost).
        if j == 0:
            for c in range(3):
                meas[j, c] = head_pos[c]
            mid[j] = -1
        elif seen[j]:
            for c in range(3):
                meas[j, c] = markers[midx[j], c]
            mid[j] = ids[midx[j]]
            any_seen = True
        else:
            for c in range(3):
                meas[j, c] = pred[j, c]
            mid[j] = -1
    pos = out_pos
    update_motion(t, t_prev, meas, seen, mid, pred, head_rot, yaw, parents, damping_s, motion_alpha,
                  pos, vel, seen_pos, seen_t, innov, offset, known, last_id)  # fmt: skip
    keep_bones(pos, seen, parents, child_start, child_list, bone_mean, keep_iterations)
    # Lengths learn only from joints the state-free solve labels the same way (and the head).
    trusted = np.empty(nj, np.bool_)
    joints = np.empty(nj, np.int64)
    for j in range(nj):
        trusted[j] = seen[j] and (agree[j] or j == 0)
        joints[j] = j
    learn_lengths(bone_mean, bone_var, bone_count, bone_flex,
                  distances(meas, trusted, joints, parents), floor_rel, floor_mm, guess_rel,
                  guess_mm, learn_alpha)  # fmt: skip
    learn_lengths(pair_mean, pair_var, pair_count, pair_flex,
                  distances(meas, trusted, pair_a, pair_b), floor_rel, floor_mm, guess_rel,
                  guess_mm, learn_alpha)  # fmt: skip
    # A grandparent distance only with the parent between them trusted too (skip_lengths).
    skips = skip_lengths(meas, trusted, grandparents, joints, parents)
    learn_lengths(skip_mean, skip_var, skip_count, skip_flex, skips, floor_rel, floor_mm,
                  guess_rel, guess_mm, learn_alpha)  # fmt: skip
    for j in range(nj):
        streak[j] = streak[j] + 1 if seen[j] else 0
    out_bone_sig[:] = length_sigma(bone_mean, bone_var, bone_count, bone_flex, floor_rel,
                                   floor_mm, guess_rel, guess_mm, cap)  # fmt: skip
    out_pair_sig[:] = length_sigma(pair_mean, pair_var, pair_count, pair_flex, floor_rel,
                                   floor_mm, guess_rel, guess_mm, cap)  # fmt: skip
    conf, status, conf_mean = joint_confidence(
        parents, pair_a, pair_b, chir_left, chir_right, pos, seen, sig, noise_mm, bone_mean,
        out_bone_sig, pair_mean, out_pair_sig, axis, chir_weight, cap, agree, streak,
        commit_frames, seen_t, t, long_gap_s, coasting,
    )  # fmt: skip
    learn_flexion(midx, markers, agree, head_pos, parents, torso, chir_left, chir_right, yaw,
                  flex_bones, flex_xtx, flex_xty, flex_yty)  # fmt: skip
    return conf, status, conf_mean, any_seen


@numba.njit(cache=True)
def remember_ids(
    midx: IntArray,
    ids: IntArray,
    agree: BoolArray,
    lost_id: IntArray,
    prev_id: IntArray,
    agree_n: IntArray,
    agreed: BoolArray,
) -> None:
    """The per-joint id memory after a frame's labeling ``midx`` (J,), in place.

    For each measured joint (not the head): ``agree_n`` counts the frames the state-free solve
    agreed with it under its present id (restarting when the id changes), ``prev_id`` keeps the
    id it held before a change, ``lost_id`` becomes the present id and ``agreed`` this frame's
    agreement. Joints not measured keep theirs.
    """
    for j in range(1, midx.shape[0]):
        if midx[j] < 0:
            continue
        held = ids[midx[j]]
        if held == lost_id[j]:
            agree_n[j] += 1 if agree[j] else 0
        else:
            agree_n[j] = 1 if agree[j] else 0
            if lost_id[j] >= 0:
                prev_id[j] = lost_id[j]
        lost_id[j] = held
        agreed[j] = agree[j]


@numba.njit(cache=True)
def unconfirmed_torso(
    stale: BoolArray,
    midx: IntArray,
    seen_t: FloatArray,
    head_child: BoolArray,
    count: FloatArray,
    t: float,
    lost_after: float,
    min_count: float,
) -> tuple[BoolArray, bool]:
    """The head's children (``head_child``) unseen for longer than ``lost_after`` whose bone
    was measured fewer than ``min_count`` times and that have not forgotten since they were
    last measured (``stale``, updated in place: a measured joint may forget again), and
    whether there is one (most frames: none, and nothing else to do)."""
    nj = midx.shape[0]
    gone = np.zeros(nj, np.bool_)
    some = False
    for j in range(nj):
        if midx[j] >= 0:
            stale[j] = False
        if (head_child[j] and not stale[j] and np.isfinite(seen_t[j])
                and t - seen_t[j] > lost_after and count[j] < min_count):  # fmt: skip
            gone[j] = True
            stale[j] = True
            some = True
    return gone, some


@numba.njit(cache=True)
def agreement(midx: IntArray, fidx: IntArray) -> BoolArray:
    """(J,) joints the tracked labeling ``midx`` and the state-free ``fidx`` give one marker."""
    out = np.empty(midx.shape[0], np.bool_)
    for j in range(midx.shape[0]):
        out[j] = midx[j] >= 0 and fidx[j] == midx[j]
    return out


@numba.njit(cache=True)
def vanished(ids: IntArray, present: IntArray) -> BoolArray:
    """(J,) joints whose remembered marker id (``ids``, -1 none) is not among ``present``
    (what ``np.isin`` gives, without its sort: 17 us a call for a skeleton's ids)."""
    out = np.empty(ids.shape[0], np.bool_)
    for j in range(ids.shape[0]):
        gone = ids[j] >= 0
        for i in range(present.shape[0]):
            if present[i] == ids[j]:
                gone = False
                break
        out[j] = gone
    return out
