"""Limbs folded back past a joint's range of motion: two markers swapped along the limb.

A limb seen without one of its joints is ambiguous at the start: below a hidden wrist, the hand
marker fits the wrist as well as the hand (PiG's sample walk, both rates). Tracking keeps the
shift, and the lengths learned from it confirm it. When the hidden joint's marker comes back,
the child joint takes it (it sits about one child bone from the shifted marker), and the limb
now folds back on itself at the joint: forearm then hand pointing back to the elbow, an angle no
wrist makes. The skeleton names such joints (``max_bend``, degrees between the bone into the
joint and the bone out of it; the wrist's range is about 80 degrees of flexion, markers off the
joint centres add some, and the six captures in ``../shared/data`` never pass 105 degrees). A
fold that lasts ``commit_frames`` frames with the same two markers, where the swapped pair does
not fold, the marker at the child is not the older of the two, and the swapped bone into the
joint is nearer the length expected for it (the caller's: the reference, not the learned length
the shift taught), is undone by swapping the two markers; the caller forgets the lengths the
shift taught. Two markers that came into view in the same frame (an arm back from a long gap,
wrist and hand at once) may be swapped: nothing but the fold tells them apart.

The age test keeps a spare taken by the joint (newer than the child's marker) from moving the
child's marker onto the joint; it is waived where the state-free solve confirms the marker of
the joint's parent, from which the bend is measured: a shift can leave the child holding the
older marker (PiG motion: the wrist hidden at the start, the hand hidden next; the wrist's
marker came back first and the hand took it, then the hand's came back and the wrist took it,
and the arm stayed folded for 1.8 s). A wrong parent (the elbow on the other wrist's marker)
folds a right arm, and is not confirmed.

An ankle and foot swapped fold the leg no more than a real foot does (in the six captures a
swapped ankle bends as little as 83 degrees, a true one up to 117), but they point the foot
backwards. A standing person's foot points forward, within 60 degrees of where the mean pose
points it (its bone direction turned with the head: the cosine is 0.52 or more on every frame
of the PiG and HDM05 captures), and turns back only for a kick or a step (CMU 85, standing: at
most 0.4 s at a time). A foot pointing back against that direction for ``lost_after_s``, the
subject upright and no frame between with the foot forward, is an ankle / foot swap
(:func:`reversed_ends`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def fold_pairs(
    parents: IntArray, max_bend_deg: FloatArray
) -> tuple[IntArray, IntArray, FloatArray]:
    """(joint, child, cos of the joint's largest bend) for every child of a joint whose bend is
    limited (``max_bend_deg`` < 180) and that has a parent marker (not a head child)."""
    joints, children, cos_lim = [], [], []
    for c in range(parents.shape[0]):
        w = int(parents[c])
        if w <= 0 or parents[w] <= 0 or not max_bend_deg[w] < 180.0:
            continue
        joints.append(w)
        children.append(c)
        cos_lim.append(math.cos(math.radians(float(max_bend_deg[w]))))
    return (
        np.array(joints, np.int64),
        np.array(children, np.int64),
        np.array(cos_lim, np.float64),
    )


@numba.njit(cache=True)
def _cos(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """Cosine of the angle between the bones a -> b and b -> c."""
    u = b - a
    v = c - b
    nu = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if nu * nv <= 1e-9:
        return 1.0
    return float((u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (nu * nv))


@numba.njit(cache=True)
def folded_swaps(
    midx: IntArray,
    markers: FloatArray,
    ids: IntArray,
    born: FloatArray,
    parents: IntArray,
    joints: IntArray,
    children: IntArray,
    cos_lim: FloatArray,
    expected: FloatArray,
    count: IntArray,
    held: IntArray,
    frames: int,
    parent_confirmed: BoolArray,
) -> IntArray:
    """Indices into ``joints`` / ``children`` whose two markers to swap this frame.

    midx : (J,) marker index per joint (-1: not seen); markers (n, 3) mm; ids (n,) DTrack ids;
    born (n,) s since when each marker is in view; expected (P,) mm: the bone into each pair's
    joint; count (P,) and held (P, 2), updated in place: frames the pair has folded in a row
    and the ids it folded with; parent_confirmed (P,): the pairs whose joint's parent marker
    the state-free solve confirms this frame (no marker-age test for them).
    """
    out = np.empty(joints.shape[0], np.int64)
    n = 0
    for k in range(joints.shape[0]):
        w, c = joints[k], children[k]
        e = parents[w]
        a, b, d = midx[e], midx[w], midx[c]
        ok = a >= 0 and b >= 0 and d >= 0
        if ok:
            ok = (
                _cos(markers[a], markers[b], markers[d]) < cos_lim[k]
                and _cos(markers[a], markers[d], markers[b]) >= cos_lim[k]
                and (born[d] >= born[b] or parent_confirmed[k])
            )
        if ok:
            now = np.linalg.norm(markers[b] - markers[a])
            swapped = np.linalg.norm(markers[d] - markers[a])
            ok = abs(swapped - expected[k]) < abs(now - expected[k])
        if persisted(ok, count, held, k, ids[b] if ok else -1, ids[d] if ok else -1, frames):
            out[n] = k
            n += 1
    return out[:n]


@numba.njit(cache=True)
def reversed_ends(
    midx: IntArray,
    markers: FloatArray,
    ends: IntArray,
    roots: IntArray,
    parents: IntArray,
    pose_dir: FloatArray,
    head_pos: FloatArray,
    head_rot: FloatArray,
    head_axes: FloatArray,
    upright_cos: float,
    count: IntArray,
    frames: int,
) -> IntArray:
    """Indices into ``ends`` (the feet) whose marker and their parent's to swap this frame: the
    bone into the end pointing against its mean-pose direction ``pose_dir`` (E, 3, in the
    head's axes) turned with the head, while the subject stands, on ``frames`` frames with no
    frame between where it pointed along it. Standing: the head over the markers of the ends'
    torso joints ``roots`` (E,) nearer vertical than ``upright_cos``; a frame where the subject
    does not stand starts the count over, one without both markers leaves it (an occlusion
    says nothing about the direction, and the marker back from it has a new id).

    midx : (J,) marker index per joint (-1: not seen); markers (n, 3) mm; head_pos (3,) mm,
    head_rot (3, 3) and head_axes (3, 3) as in :func:`heading_prior`; count (E,), updated in
    place: the frames the end has pointed back so far.
    """
    up = np.zeros(3)
    n_root = 0
    for k in range(roots.shape[0]):
        m = midx[roots[k]]
        if m >= 0:
            for c in range(3):
                up[c] += markers[m, c]
            n_root += 1
    upright = False
    if n_root:
        for c in range(3):
            up[c] = head_pos[c] - up[c] / n_root
        upright = up[2] >= upright_cos * math.sqrt(up[0] * up[0] + up[1] * up[1] + up[2] * up[2])
    out = np.empty(ends.shape[0], np.int64)
    n = 0
    for k in range(ends.shape[0]):
        a, b = midx[parents[ends[k]]], midx[ends[k]]
        if not upright:
            count[k] = 0
            continue
        if a < 0 or b < 0:
            continue
        s = 0.0
        for c in range(3):
            d = 0.0  # the mean-pose direction in room coordinates: (R A^T) pose_dir
            for q in range(3):
                for w in range(3):
                    d += head_rot[c, q] * head_axes[w, q] * pose_dir[k, w]
            s += (markers[b, c] - markers[a, c]) * d
        if s >= 0.0:
            count[k] = 0
            continue
        count[k] += 1
        if count[k] >= frames:
            count[k] = 0
            out[n] = k
            n += 1
    return out[:n]


@numba.njit(cache=True, inline="always")
def persisted(
    ok: bool, count: IntArray, held: IntArray, k: int, id_a: int, id_b: int, frames: int
) -> bool:
    """Whether pair ``k``'s condition ``ok`` has held for ``frames`` frames in a row with the
    same two marker ids ``id_a``, ``id_b``; ``count`` (P,) and ``held`` (P, 2) are updated in
    place, and the count starts over once it fires."""
    if not ok:
        count[k] = 0
        return False
    if count[k] == 0 or held[k, 0] != id_a or held[k, 1] != id_b:
        count[k] = 0
        held[k, 0] = id_a
        held[k, 1] = id_b
    count[k] += 1
    if count[k] >= frames:
        count[k] = 0
        return True
    return False
