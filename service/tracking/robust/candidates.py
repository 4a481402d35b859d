"""Gated candidate markers per joint, with their unary costs (a numba kernel).

Each joint gets ``K1 = kmax + 1`` slots. Slot 0 is "not seen": a virtual marker at the
joint's prediction whose uncertainty is the prediction's, costing ``miss_cost``. Slots 1..kmax
hold the nearest markers within the joint's gate; their unary cost is the squared distance to
the prediction in units of the prediction's sigma, capped (so bone lengths can overrule a bad
prediction), plus the log of how much that sigma has grown while the joint was unseen (the
Gaussian's normalization: a joint whose gate has grown gains less from any one marker, so it
cannot outbid a well-tracked joint or grab a ghost cheaply), minus a bonus when the DTrack id
is the one this joint had last frame. Unused slots cost +inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.bones import length_sigma
from service.tracking.robust.chains import pair_cost
from service.tracking.robust.flexion import flexed_unary, flexion_coefficients, flexion_frame
from service.tracking.robust.prediction import keep_bones, predict_joints

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@numba.njit(cache=True)
def smallest_k(keys: FloatArray, k: int, out: IntArray) -> int:
    """Indices of the ``k`` smallest finite ``keys`` in ascending order, into ``out`` (>= k):
    their count, or -1 when two finite keys met on the way are equal.

    Without ties the ascending order is unique, so this is what ``np.argsort`` gives, in one
    pass instead of a sort per joint; on a tie (two markers at one position) the caller sorts
    with ``np.argsort`` as before, so that its order of equal keys is kept.
    """
    if k <= 0:
        return 0
    cnt = 0
    for i in range(keys.shape[0]):
        x = keys[i]
        if not np.isfinite(x):
            continue
        if cnt == k:
            worst = keys[out[k - 1]]
            if x > worst:
                continue
            if x == worst:
                return -1
            r = k - 1
        else:
            r = cnt
            cnt += 1
        while r > 0 and keys[out[r - 1]] > x:
            out[r] = out[r - 1]
            r -= 1
        if r > 0 and keys[out[r - 1]] == x:
            return -1
        out[r] = i
    return cnt


@numba.njit(cache=True)
def select_among(
    markers: FloatArray,
    marker_ids: IntArray,
    allowed: BoolArray,
    pred: FloatArray,
    sigma: FloatArray,
    gate: FloatArray,
    last_ids: IntArray,
    miss_cost: FloatArray,
    extra: FloatArray,
    unary_cap: float,
    id_bonus: float,
    kmax: int,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """Candidates of every joint among the markers ``allowed`` (J, n) for it.

    markers : (n, 3) mm; marker_ids : (n,); pred : (J, 3) mm predicted positions; sigma : (J,)
    mm their std; gate : (J,) mm radius; last_ids : (J,) DTrack id of each joint's marker last
    frame (-1: none); miss_cost : (J,) cost of "not seen"; extra : (J,) added to every real
    candidate. Returns cidx (J, K1) marker index or -1, cpos (J, K1, 3) mm, csig (J, K1) mm,
    unary (J, K1).
    """
    n = markers.shape[0]
    nj = pred.shape[0]
    k1 = kmax + 1
    cidx = np.full((nj, k1), -1, np.int64)
    cpos = np.zeros((nj, k1, 3))
    csig = np.zeros((nj, k1))
    unary = np.full((nj, k1), np.inf)
    keys = np.empty(n)
    order = np.empty(max(n, 1), np.int64)
    for j in range(nj):
        for c in range(3):  # element-wise: a row view is a refcounted array (see chains)
            cpos[j, 0, c] = pred[j, c]
        csig[j, 0] = sigma[j]
        unary[j, 0] = miss_cost[j]
        s2 = sigma[j] * sigma[j]
        for i in range(n):
            keys[i] = np.inf
            if not allowed[j, i]:  # most are not (a reserved id, the reach): no distance
                continue
            d2 = 0.0
            for c in range(3):
                t = markers[i, c] - pred[j, c]
                d2 += t * t
            same = last_ids[j] >= 0 and marker_ids[i] == last_ids[j]
            g = gate[j] * (2.0 if same else 1.0)
            if d2 <= g * g and np.isfinite(d2):
                keys[i] = d2 - (1e12 if same else 0.0)
        count = smallest_k(keys, min(kmax, n), order)
        if count < 0:
            order = np.argsort(keys)
            count = min(kmax, n)
        for r in range(count):
            i = order[r]
            if not np.isfinite(keys[i]):
                break
            m = r + 1
            cidx[j, m] = i
            for c in range(3):
                cpos[j, m, c] = markers[i, c]
            d2 = keys[i] + (1e12 if keys[i] < -1e11 else 0.0)
            u = min(0.5 * d2 / s2, unary_cap) + extra[j]
            if last_ids[j] >= 0 and marker_ids[i] == last_ids[j]:
                u -= id_bonus
            unary[j, m] = u
    return cidx, cpos, csig, unary


@numba.njit(cache=True)
def allowed_markers(
    markers: FloatArray,
    marker_ids: IntArray,
    available: BoolArray,
    pred: FloatArray,
    sigma: FloatArray,
    gate: FloatArray,
    grown: FloatArray,
    last_ids: IntArray,
    recent: BoolArray,
    parents: IntArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    unary_cap: float,
    id_bonus: float,
    reserve_limit: float,
    blocked: BoolArray,
) -> BoolArray:
    """(J, n): the markers each joint may take, decided *before* its nearest ones are chosen.

    Not a marker reserved by another joint (it continues exactly that one joint's DTrack id
    within twice its gate, unary <= ``reserve_limit``), only its own if it has one, and for a
    joint not seen last frame only markers its limb can reach: at most the sum of the bone
    lengths (+ 3 std each) from its nearest ancestor seen last frame, the head at worst (an
    occluded foot's gate may have grown to the whole body, but it cannot take a shoulder
    marker). Ruled out after the choice, such markers filled the slots of a joint whose
    prediction had drifted (an arm back after 2 s: its four nearest markers were the torso's,
    and the elbow's own was never a candidate). ``blocked`` (J, n): more markers a joint may
    not take (the tracker's: markers that coexisted with its own).
    """
    n = markers.shape[0]
    nj = pred.shape[0]
    owner = np.full(n, -1, np.int64)
    for j in range(nj):
        if last_ids[j] < 0:
            continue
        g = 2.0 * gate[j]
        for i in range(n):
            if marker_ids[i] != last_ids[j] or not available[i]:
                continue
            d2 = 0.0
            for c in range(3):
                e = markers[i, c] - pred[j, c]
                d2 += e * e
            if not (d2 <= g * g):
                continue
            u = min(0.5 * d2 / (sigma[j] * sigma[j]), unary_cap) + grown[j] - id_bonus
            if u <= reserve_limit:
                owner[i] = j if owner[i] == -1 or owner[i] == j else -2
    allowed = np.zeros((nj, n), np.bool_)
    for j in range(nj):
        k = j
        span = np.inf
        if not recent[j]:
            span = 0.0
            while k != 0 and not (recent[k] and k != j):
                span += bone_len[k] + 3.0 * bone_sig[k]
                k = parents[k]
        for i in range(n):
            if not available[i] or (owner[i] >= 0 and owner[i] != j) or blocked[j, i]:
                continue
            if span < np.inf:
                d2 = 0.0
                for c in range(3):
                    e = markers[i, c] - pred[k, c]
                    d2 += e * e
                if np.sqrt(d2) > span:
                    continue
            allowed[j, i] = True
        # Reservation binds both ways: the joint whose id a marker continues near its
        # prediction takes that marker or none (CMU 85_02's handspring: a pelvis gave up its
        # own, 8 mm from the prediction, for a spare 20 cm away that fit the stretched trunk).
        for i in range(n):
            if owner[i] == j and allowed[j, i]:
                allowed[j, :i] = False
                allowed[j, i + 1 :] = False
                break
    return allowed


@numba.njit(cache=True)
def tracking_candidates(
    markers: FloatArray,
    marker_ids: IntArray,
    available: BoolArray,
    pred: FloatArray,
    sigma: FloatArray,
    base: FloatArray,
    seen_t: FloatArray,
    t_prev: float,
    last_ids: IntArray,
    parents: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    growth_cap: float,
    gate_sigmas: float,
    gate_extra: float,
    miss_cost: float,
    unary_cap: float,
    id_bonus: float,
    kmax: int,
    reserve_limit: float,
    keep_iterations: int,
    head_pos: FloatArray,
    head_sig: float,
    noise_mm: float,
    blocked: BoolArray,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    """A tracked subject's whole candidate set in one pass (``pred`` is updated in place).

    Joints not seen in the last frame processed (``seen_t < t_prev``) are put back on their
    bone lengths; gates are ``gate_sigmas`` sigma + ``gate_extra`` mm; the unary of a joint whose
    sigma has grown while unseen adds ``d log(sigma / max(base, median base))`` (at most
    ``growth_cap``), d = 3 minus its parent and children seen last frame (at least 1); then the
    nearest of the markers each joint may take (:func:`allowed_markers`: not reserved by
    another joint's id with unary <= ``reserve_limit``, within the limb's reach), and row 0 =
    the head body (std ``head_sig``).
    Returns cidx, cpos, csig, unary (J, K1) and ``recent`` (J,) seen in the last frame.
    """
    nj = parents.shape[0]
    grown = np.empty(nj)
    recent = np.empty(nj, np.bool_)
    gate = np.empty(nj)
    miss = np.full(nj, miss_cost)
    # Grown against the larger of the joint's own tracked noise and the subject's median: a
    # slow joint (a foot tracked to 7 mm) would otherwise pay more than a fast one for the same
    # uncertainty and lose a returning marker to it.
    common = np.median(base[1:]) if nj > 1 else 0.0
    for j in range(nj):
        recent[j] = seen_t[j] >= t_prev - 1e-9
        gate[j] = gate_sigmas * sigma[j] + gate_extra
    recent[0] = True
    for j in range(nj):
        # The normalization of the prediction's density in the dimensions no seen neighbour
        # fixes: each bone to a joint seen last frame pins one (its length), so a joint with
        # no seen neighbour pays it in all three (a ghost floating by a hidden arm), one
        # between a seen parent and child in one.
        pinned = 1 if j > 0 and recent[parents[j]] else 0
        for q in range(child_start[j], child_start[j + 1]):
            if recent[child_list[q]]:
                pinned += 1
        dims = 3 - min(pinned, 2)
        ref = max(base[j], common)
        grown[j] = min(dims * np.log(max(sigma[j] / ref, 1.0)), growth_cap)
    keep_bones(pred, recent, parents, child_start, child_list, bone_len, keep_iterations)
    allowed = allowed_markers(
        markers, marker_ids, available, pred, sigma, gate, grown, last_ids, recent, parents,
        bone_len, bone_sig, unary_cap, id_bonus, reserve_limit, blocked,
    )  # fmt: skip
    cidx, cpos, csig, unary = select_among(
        markers, marker_ids, allowed, pred, sigma, gate, last_ids, miss, grown, unary_cap,
        id_bonus, kmax,
    )  # fmt: skip
    k1 = cidx.shape[1]
    for a in range(k1):
        cidx[0, a] = -1
        unary[0, a] = np.inf
    cpos[0, 0, :] = head_pos
    csig[0, 0] = head_sig
    unary[0, 0] = 0.0
    for j in range(1, nj):
        for a in range(1, k1):
            csig[j, a] = noise_mm
    return cidx, cpos, csig, unary, recent


@numba.njit(cache=True)
def skip_evidence(
    cidx: IntArray,
    cpos: FloatArray,
    unary: FloatArray,
    pred: FloatArray,
    sigma: FloatArray,
    recent: BoolArray,
    parents: IntArray,
    grandparents: IntArray,
    skip_len: FloatArray,
    skip_sig: FloatArray,
    skip_known: BoolArray,
    noise_mm: float,
    dangle: float,
    cap: float,
) -> None:
    """A candidate of a joint whose parent is occluded, judged by its grandparent (in place).

    With the parent unseen the bone to it says nothing, and a leaf's marker paid exactly what
    "not seen" costs (the grown prediction term at its cap plus one dangling bone): a foot
    marker back at its prediction while the ankle stays hidden was never taken. Its distance
    to the grandparent (seen last frame, away from the head: the neck bends) against the
    grandparent distance (``skip_len``: learned, or guessed where never measured) replaces the
    dangle: ``unary += pair cost - dangle``, so a marker that fits gains up to the dangle and
    one that does not pays up to the cap. ``skip_known``: joints that have such a distance.
    """
    nj, k1 = cidx.shape
    for j in range(1, nj):
        p = parents[j]
        g = grandparents[j]
        if recent[j] or p <= 0 or recent[p] or g <= 0 or not recent[g] or not skip_known[j]:
            continue
        for a in range(1, k1):
            if cidx[j, a] < 0 or not np.isfinite(unary[j, a]):
                continue
            c = pair_cost(cpos[j, a], noise_mm, pred[g], sigma[g], skip_len[j], skip_sig[j], cap)
            unary[j, a] += c - dangle


@dataclass(slots=True)
class TrackingBuffers:
    """The arrays :func:`tracking_problem` writes for one subject, reused every frame: the
    candidates (J, K1) and the prediction (J, 3), its std and ``recent`` (J,)."""

    cidx: IntArray
    cpos: FloatArray
    csig: FloatArray
    unary: FloatArray
    recent: BoolArray
    pred: FloatArray
    sig: FloatArray

    @classmethod
    def empty(cls, n_joints: int, k1: int) -> TrackingBuffers:
        return cls(np.full((n_joints, k1), -1, np.int64), np.zeros((n_joints, k1, 3)),
                   np.zeros((n_joints, k1)), np.full((n_joints, k1), np.inf),
                   np.zeros(n_joints, np.bool_), np.zeros((n_joints, 3)),
                   np.zeros(n_joints))  # fmt: skip


@numba.njit(cache=True)
def tracking_problem(
    markers: FloatArray,
    marker_ids: IntArray,
    available: BoolArray,
    t: float,
    seen_pos: FloatArray,
    seen_t: FloatArray,
    vel: FloatArray,
    innov: FloatArray,
    offset: FloatArray,
    known: BoolArray,
    t_prev: float,
    last_ids: IntArray,
    head_pos: FloatArray,
    head_rot: FloatArray,
    yaw: FloatArray,
    head_sig: float,
    parents: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    grandparents: IntArray,
    reach: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    skip_len: FloatArray,
    skip_var: FloatArray,
    skip_count: FloatArray,
    skip_flex: FloatArray,
    damping_s: float,
    long_gap_s: float,
    sig0: float,
    speed_typ: float,
    dt_frame: float,
    noise_mm: float,
    growth_cap: float,
    gate_sigmas: float,
    gate_extra: float,
    miss_cost: float,
    unary_cap: float,
    id_bonus: float,
    kmax: int,
    reserve_limit: float,
    keep_iterations: int,
    floor_rel: float,
    floor_mm: float,
    guess_rel: float,
    guess_mm: float,
    dangle: float,
    cap: float,
    untracked_before: float,
    blocked: BoolArray,
    torso: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    flex_bones: IntArray,
    flex_xtx: FloatArray,
    flex_xty: FloatArray,
    flex_yty: FloatArray,
    flex_min_count: float,
    prior_lo: float,
    prior_hi: float,
    out_cidx: IntArray,
    out_cpos: FloatArray,
    out_csig: FloatArray,
    out_unary: FloatArray,
    out_recent: BoolArray,
    out_pred: FloatArray,
    out_sig: FloatArray,
    out_coef: FloatArray,
    out_measured: BoolArray,
    out_frame: FloatArray,
) -> tuple[bool, bool]:
    """A tracked subject's problem in one call: the prediction
    (:func:`prediction.predict_joints`), the candidate set (:func:`tracking_candidates`), the
    grandparent evidence (:func:`skip_evidence`, with the grandparent lengths' sigma; a length
    never measured guessed from the two bones' triangle) and the limb-root bones at their
    direction's length (:func:`flexion.flexed_unary`, lengths clipped to ``prior_lo..prior_hi``
    of the learned ones).

    Writes cidx, cpos, csig, unary (J, K1), recent (J,), the prediction (J, 3) and its std
    (J,), the direction fit's coefficients (R, 5), the joints measured last frame (J,) and the
    trunk frame (3, 3) into the ``out_`` arrays (ten arrays returned to Python cost 4 us a
    frame); returns whether a joint measured before is occluded now and whether a joint has no
    track (``seen_t`` before ``untracked_before``).
    """
    pred, sig, base = predict_joints(t, seen_pos, seen_t, vel, innov, offset, known, head_pos,
                                     head_rot, yaw, parents, reach, damping_s, long_gap_s, sig0,
                                     speed_typ, dt_frame, noise_mm)  # fmt: skip
    cidx, cpos, csig, unary, recent = tracking_candidates(
        markers, marker_ids, available, pred, sig, base, seen_t, t_prev, last_ids, parents,
        child_start, child_list, bone_len, bone_sig, growth_cap, gate_sigmas, gate_extra,
        miss_cost, unary_cap, id_bonus, kmax, reserve_limit, keep_iterations, head_pos, head_sig,
        noise_mm, blocked,
    )  # fmt: skip
    # A grandparent distance never measured: within the triangle the two bones make (|a - b|
    # to a + b, about max(a, b), tolerance min(a, b)).
    skip_len = skip_len.copy()
    skip_var = skip_var.copy()
    for j in range(1, skip_len.shape[0]):
        q = parents[j]
        if skip_count[j] <= 0 and grandparents[j] > 0 and q > 0:
            skip_len[j] = max(bone_len[j], bone_len[q])
            skip_var[j] = (min(bone_len[j], bone_len[q]) / 3.0) ** 2
    skip_sig = length_sigma(skip_len, skip_var, skip_count, skip_flex, floor_rel, floor_mm,
                            guess_rel, guess_mm, cap)  # fmt: skip
    skip_evidence(cidx, cpos, unary, pred, sig, recent, parents, grandparents, skip_len,
                  skip_sig, skip_len > 0, noise_mm, dangle, cap)  # fmt: skip
    occluded = False
    untracked = False
    for j in range(seen_t.shape[0]):
        occluded = occluded or (np.isfinite(seen_t[j]) and not recent[j])
        untracked = untracked or seen_t[j] < untracked_before
    coef = flexion_coefficients(flex_xtx, flex_xty, flex_yty, flex_min_count)
    measured = seen_t >= t_prev
    frame = flexion_frame(pred, measured, head_pos, torso, chir_left, chir_right, yaw)
    flexed_unary(cidx, cpos, csig, unary, pred, measured, frame, parents, flex_bones, coef,
                 bone_len, bone_sig, noise_mm, prior_lo, prior_hi, cap, floor_rel,
                 floor_mm)  # fmt: skip
    out_cidx[:] = cidx
    out_cpos[:] = cpos
    out_csig[:] = csig
    out_unary[:] = unary
    out_recent[:] = recent
    out_pred[:] = pred
    out_sig[:] = sig
    out_coef[:] = coef
    out_measured[:] = measured
    out_frame[:] = frame
    return occluded, untracked


@numba.njit(cache=True)
def wait_if_ambiguous(
    cidx: IntArray,
    cpos: FloatArray,
    unary: FloatArray,
    pred: FloatArray,
    sig: FloatArray,
    recent: BoolArray,
    seen_t: FloatArray,
    untracked_before: float,
    parents: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    bone_len: FloatArray,
    bone_count: FloatArray,
    floor_rel: float,
    floor_mm: float,
    prior_lo: float,
    prior_hi: float,
) -> None:
    """:meth:`RobustTracker._wait_if_ambiguous` in one pass (``unary`` +inf in place).

    A joint without a track (``seen_t`` before ``untracked_before``) whose parent was measured
    last frame (or is the head): its usable candidates at a plausible bone length from the
    parent's prediction (learned length +- floor + 3 parent sigma, else the prior range) that
    lie closer to another such candidate than any child bone could be long are rivals.
    """
    nj, k1 = cidx.shape
    fit = np.zeros(k1, np.bool_)
    for j in range(1, nj):
        q = parents[j]
        if not seen_t[j] < untracked_before or not (recent[max(q, 0)] or q == 0):
            continue
        usable = 0
        for a in range(1, k1):
            if cidx[j, a] >= 0 and np.isfinite(unary[j, a]):
                usable += 1
        if usable < 2:
            continue
        bl = bone_len[j]
        if bone_count[j] > 0:
            tol = floor_rel * bl + floor_mm + 3.0 * sig[q]
            lo = bl - tol
            hi = bl + tol
        else:
            lo = prior_lo * bl - floor_mm - 3.0 * sig[q]
            hi = prior_hi * bl + floor_mm + 3.0 * sig[q]
        n_fit = 0
        for a in range(k1):
            fit[a] = False
            if a == 0 or cidx[j, a] < 0 or not np.isfinite(unary[j, a]):
                continue
            d2 = 0.0
            for c in range(3):
                e = cpos[j, a, c] - pred[q, c]
                d2 += e * e
            d = np.sqrt(d2)
            if d >= lo and d <= hi:
                fit[a] = True
                n_fit += 1
        if n_fit < 2:
            continue
        # Two such markers closer together than any child bone could be are rivals (a spare
        # marker by the joint's own); farther apart they may be the joint and its child (ankle
        # and foot), which the chain's labeling tells apart.
        gap_min = np.inf
        for ci in range(child_start[j], child_start[j + 1]):
            k = child_list[ci]
            if bone_count[k] > 0:
                lo_k = bone_len[k] - (floor_rel * bone_len[k] + floor_mm)
            else:
                lo_k = prior_lo * bone_len[k] - floor_mm
            gap_min = min(gap_min, lo_k)
        rival = np.zeros(k1, np.bool_)
        for a in range(k1):
            if not fit[a]:
                continue
            for b in range(k1):
                if b == a or not fit[b]:
                    continue
                d2 = 0.0
                for c in range(3):
                    e = cpos[j, a, c] - cpos[j, b, c]
                    d2 += e * e
                if np.sqrt(d2) < gap_min:
                    rival[a] = True
        for a in range(k1):
            if rival[a]:
                unary[j, a] = np.inf


@numba.njit(cache=True)
def born_times(
    ids: IntArray, valid: BoolArray, prev_ids: IntArray, prev_born: FloatArray, t: float
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Since when each marker id is in view: the map (sorted ids, times) of this frame's valid
    ids (an id seen in the last frame keeps its time from ``prev_ids``/``prev_born``, a new one
    gets ``t``), and per marker of the frame (n,) its id's time in that map (``t`` if absent)."""
    n = ids.shape[0]
    new_ids = np.empty(n, np.int64)
    m = 0
    for i in range(n):  # insertion sort: DTrack lists its ids in a stable order
        if not valid[i]:
            continue
        x = ids[i]
        r = m
        while r > 0 and new_ids[r - 1] > x:
            new_ids[r] = new_ids[r - 1]
            r -= 1
        new_ids[r] = x
        m += 1
    new_ids = new_ids[:m]
    new_born = np.empty(m)
    k = 0
    for r in range(m):  # both maps sorted: one merge pass
        while k < prev_ids.shape[0] and prev_ids[k] < new_ids[r]:
            k += 1
        new_born[r] = prev_born[k] if k < prev_ids.shape[0] and prev_ids[k] == new_ids[r] else t
    now = np.empty(n)
    for i in range(n):
        lo, hi = 0, m  # the first entry >= the id
        while lo < hi:
            mid = (lo + hi) // 2
            if new_ids[mid] < ids[i]:
                lo = mid + 1
            else:
                hi = mid
        now[i] = new_born[lo] if lo < m and new_ids[lo] == ids[i] else t
    return new_ids, new_born, now


@numba.njit(cache=True)
def coexisted_markers(
    seen_t: FloatArray,
    t_prev: float,
    agreed: BoolArray,
    born: FloatArray,
    ids: IntArray,
    lost_id: IntArray,
    prev_id: IntArray,
) -> BoolArray:
    """(J, n) :meth:`RobustTracker._coexisted`: for each joint measured before but not in the
    last frame processed (with the state-free solve agreeing), the markers in view since
    before its last measurement under an id other than its own last one and the one it held
    before that (``prev_id``)."""
    nj = seen_t.shape[0]
    n = ids.shape[0]
    out = np.zeros((nj, n), np.bool_)
    for j in range(1, nj):
        if not (np.isfinite(seen_t[j]) and seen_t[j] < t_prev - 1e-9 and agreed[j]):
            continue
        for i in range(n):
            out[j, i] = born[i] < seen_t[j] - 1e-9 and ids[i] != lost_id[j] and ids[i] != prev_id[j]
    return out


@numba.njit(cache=True)
def forbid_coexisting(
    cidx: IntArray,
    unary: FloatArray,
    recent: BoolArray,
    seen_t: FloatArray,
    ids: IntArray,
    coexist_ids: IntArray,
    coexist_bits: IntArray,
) -> None:
    """A joint measured before but occluded now may not take a marker whose id sat unlabeled
    next to it while it was measured (bit j of that id's mask; ``unary`` +inf in place)."""
    nj, k1 = cidx.shape
    for j in range(nj):
        if not (np.isfinite(seen_t[j]) and not recent[j]):
            continue
        for a in range(k1):
            i = cidx[j, a]
            if i < 0:
                continue
            bits = 0
            for r in range(coexist_ids.shape[0]):
                if coexist_ids[r] == ids[i]:
                    bits = coexist_bits[r]
            if (bits >> j) & 1 == 1:
                unary[j, a] = np.inf
