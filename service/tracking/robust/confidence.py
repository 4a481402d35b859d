"""Per-joint confidence and status of a tracked subject, and which spare markers sit near
which measured joints: compiled passes.

Measured joints: structural fit (the state-free labeling cost of the bones and torso pairs
each joint takes part in) x agreement with the state-free solve (0.7 if it labels the joint
otherwise) x track age (frames measured, saturating after ``commit_frames`` + 1). Predicted
joints: 0.5, decaying with the time unseen (time constant ``4 * long_gap_s``). The head is 1
(0.5 and ``predicted`` while its body is coasting).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.flexion import flexed_bones
from service.tracking.robust.reid import id_bits
from service.tracking.robust.solver import labeling_cost

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

MEASURED = 0
PREDICTED = 1


@numba.njit(cache=True)
def joint_confidence(
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    pos: FloatArray,
    seen: BoolArray,
    sig: FloatArray,
    noise_mm: float,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    cap: float,
    agree: BoolArray,
    streak: IntArray,
    commit_frames: int,
    seen_t: FloatArray,
    t: float,
    long_gap_s: float,
    coasting: bool,
) -> tuple[FloatArray, IntArray, float]:
    """(J,) confidence in [0, 1], (J,) status (0 measured, 1 predicted) and their mean."""
    nj = parents.shape[0]
    s = np.empty(nj)
    for j in range(nj):
        s[j] = noise_mm if seen[j] else sig[j]
    struct = labeling_cost(
        parents, pair_a, pair_b, chir_left, chir_right, pos, s, seen, bone_len, bone_sig,
        pair_len, pair_sig, axis, chir_weight, cap,
    )  # fmt: skip
    conf = np.empty(nj)
    status = np.empty(nj, np.int64)
    tau = max(4.0 * long_gap_s, 1e-3)
    for j in range(nj):
        if seen[j]:
            age = min(1.0, (streak[j] + 1) / (commit_frames + 1))
            c = np.exp(-0.5 * struct[j]) * (1.0 if agree[j] else 0.7) * age
            status[j] = MEASURED
        else:
            c = 0.5 * np.exp(-max(t - seen_t[j], 0.0) / tau)
            status[j] = PREDICTED
        conf[j] = min(max(c, 0.0), 1.0)
    conf[0] = 1.0
    if coasting:
        conf[0] = 0.5
        status[0] = PREDICTED
    return conf, status, float(np.mean(conf))


@numba.njit(cache=True)
def coexisting_bits(
    markers: FloatArray, idx: IntArray, ids: IntArray, positions: FloatArray,
    status: IntArray, measured_code: int, agree: BoolArray, bone_len: FloatArray,
    prev_id: IntArray, exempt_ids: IntArray, exempt_bits: IntArray, old_ids: IntArray,
    old_bits: IntArray,
) -> IntArray:  # fmt: skip
    """The tracker's memory of coexisting distractors (``_note_coexisting``), updated.

    Per unlabeled marker ``idx[k]`` (its id ``ids[idx[k]]``): the bits its id had
    (``old_ids`` / ``old_bits``), plus bit j for every joint but the head whose ``status`` is
    ``measured_code`` and whose label the state-free solve shares (``agree``), closer than its
    bone length (mm) to it; bits exempt for the id (``exempt_ids`` / ``exempt_bits``, and bit j
    where it is ``prev_id[j]``) are not added.
    """
    n = idx.shape[0]
    out = np.zeros(n, np.int64)
    for k in range(n):
        i = idx[k]
        mid = ids[i]
        b = 0
        for j in range(1, positions.shape[0]):
            if status[j] != measured_code or not agree[j]:
                continue
            d2 = 0.0
            for c in range(3):
                e = markers[i, c] - positions[j, c]
                d2 += e * e
            if np.sqrt(d2) < bone_len[j] and prev_id[j] != mid:
                b |= 1 << j
        out[k] = (b & ~id_bits(mid, exempt_ids, exempt_bits)) | id_bits(mid, old_ids, old_bits)
    return out


@numba.njit(cache=True)
def within_reach(
    markers: FloatArray, available: BoolArray, head: FloatArray, paths: FloatArray,
    bone_len: FloatArray, bone_sig: FloatArray,
) -> BoolArray:  # fmt: skip
    """(n,) available markers no farther from the head than the longest chain of bones
    (each at its length + 3 sigma) reaches: the markers this subject's state-free solve sees."""
    nj = bone_len.shape[0]
    span = 0.0
    for j in range(nj):
        r = 0.0
        for k in range(nj):
            r += paths[j, k] * (bone_len[k] + 3.0 * bone_sig[k])
        span = max(span, r)
    out = np.zeros(markers.shape[0], np.bool_)
    for i in range(markers.shape[0]):
        if not available[i]:
            continue
        d2 = 0.0
        for c in range(3):
            e = markers[i, c] - head[c]
            d2 += e * e
        out[i] = d2 <= span * span
    return out


@numba.njit(cache=True)
def valid_rows(markers: FloatArray) -> BoolArray:
    """(n,) rows of ``markers`` (n, 3) that are finite and within 1e7 mm."""
    out = np.empty(markers.shape[0], np.bool_)
    for i in range(markers.shape[0]):
        ok = True
        for c in range(3):
            x = markers[i, c]
            if not (np.isfinite(x) and abs(x) < 1e7):
                ok = False
        out[i] = ok
    return out


@numba.njit(cache=True)
def clean_markers(markers: FloatArray) -> tuple[FloatArray, BoolArray]:
    """``markers`` (n, 3) with invalid rows (:func:`valid_rows`) zeroed, and the valid mask."""
    valid = valid_rows(markers)
    out = np.empty_like(markers)
    for i in range(markers.shape[0]):
        for c in range(3):
            out[i, c] = markers[i, c] if valid[i] else 0.0
    return out, valid


@numba.njit(cache=True)
def head_rows(
    ids: IntArray, pos: FloatArray, rot: FloatArray, head_ids: IntArray, any_body: bool
) -> IntArray:
    """Rows of this frame's 6DOF bodies that are heads: finite position (n, 3) and rotation
    (n, 3, 3), an id in ``head_ids`` (every id if ``any_body``), each id once (its first row).
    Rows beyond the shortest of the three arrays are ignored."""
    n = min(ids.shape[0], pos.shape[0], rot.shape[0])
    out = np.empty(n, np.int64)
    m = 0
    for k in range(n):
        ok = True
        for c in range(3):
            ok = ok and np.isfinite(pos[k, c])
            for r in range(3):
                ok = ok and np.isfinite(rot[k, c, r])
        if not ok:
            continue
        if not any_body:
            ok = False
            for h in range(head_ids.shape[0]):
                ok = ok or head_ids[h] == ids[k]
            if not ok:
                continue
        for q in range(m):
            ok = ok and ids[out[q]] != ids[k]
        if ok:
            out[m] = k
            m += 1
    return out[:m]


@numba.njit(cache=True)
def mark_labeled(labeled: BoolArray, marker_index: IntArray) -> None:
    """Set ``labeled`` (n,) at the markers ``marker_index`` (J,) holds (-1: none), in place."""
    for j in range(marker_index.shape[0]):
        if marker_index[j] >= 0:
            labeled[marker_index[j]] = True


@numba.njit(cache=True)
def unlabeled_valid(valid: BoolArray, labeled: BoolArray) -> IntArray:
    """Indices (ascending) of the markers that are ``valid`` and not ``labeled`` (n,)."""
    out = np.empty(valid.shape[0], np.int64)
    m = 0
    for i in range(valid.shape[0]):
        if valid[i] and not labeled[i]:
            out[m] = i
            m += 1
    return out[:m]


@numba.njit(cache=True)
def total_labeling_cost(
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    midx: IntArray,
    markers: FloatArray,
    pred: FloatArray,
    sig: FloatArray,
    head_pos: FloatArray,
    noise_mm: float,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    cap: float,
    measured: BoolArray,
    frame: FloatArray,
    flex_bones: IntArray,
    flex_coef: FloatArray,
    prior_lo: float,
    prior_hi: float,
    floor_rel: float,
    floor_mm: float,
) -> float:
    """The state-free structural cost of labeling ``midx`` (J,) (marker index, -1 unseen):
    seen joints at their markers (std ``noise_mm``), unseen ones at ``pred`` (std ``sig``),
    the head at ``head_pos``; the sum of :func:`labeling_cost`, with the limb-root bones at
    their direction's length (:func:`flexion.flexed_bones`), as the tracking solve prices them."""
    bone_len, bone_sig = flexed_bones(midx, markers, measured, frame, parents, flex_bones,
                                      flex_coef, bone_len, bone_sig, prior_lo, prior_hi, cap,
                                      floor_rel, floor_mm)  # fmt: skip
    nj = parents.shape[0]
    seen = np.empty(nj, np.bool_)
    pos = np.empty((nj, 3))
    s = np.empty(nj)
    for j in range(nj):
        seen[j] = midx[j] >= 0 or j == 0
        # Element-wise: a row view is a refcounted array (see chains.pair_cost).
        for k in range(3):
            if j == 0:
                pos[j, k] = head_pos[k]
            elif midx[j] >= 0:
                pos[j, k] = markers[midx[j], k]
            else:
                pos[j, k] = pred[j, k]
        s[j] = noise_mm if seen[j] else sig[j]
    c = labeling_cost(
        parents, pair_a, pair_b, chir_left, chir_right, pos, s, seen, bone_len, bone_sig,
        pair_len, pair_sig, axis, chir_weight, cap,
    )  # fmt: skip
    return float(np.sum(c))
