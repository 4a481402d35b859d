"""The state-free solve: labeling from the skeleton alone (self-initialization, re-identification).

Without tracking state, a joint's only positional prior is a mean pose expressed in the head
body's *yaw-only* frame (right, forward projected on the floor, room up), with a wide std: it
breaks ties (left/right, arms/legs), nothing more. The labeling rests on bone lengths: torso
candidates are markers at a plausible distance from the head, limb candidates markers at a
plausible bone length from one of their parent's candidates (so a marker far from every chain is
never considered), ranked by the prior. The same exact solver as for tracking then picks the
labeling. Before a subject is committed the lengths are anthropometric ranges; afterwards the
learned ones.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.candidates import smallest_k
from service.tracking.robust.confidence import within_reach
from service.tracking.robust.params import Params
from service.tracking.robust.solver import _exclusive
from service.tracking.robust.topology import Topology
from service.tracking.skeleton import Skeleton

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

ROOM_UP = np.array([0.0, 0.0, 1.0])  # DTrack rooms (and C3D captures) have z up
PRIOR_CAP = 2.0  # the mean pose only breaks ties
TORSO_FORWARD_FRACTION = 0.1  # markers on the torso front sit a little ahead of the head centre


@numba.njit(cache=True)
def yaw_frame(head_rot: FloatArray, head_axes: FloatArray) -> FloatArray:
    """(3, 3) columns (right, forward, up) in room coordinates: the head's heading on the floor.

    head_rot (3, 3) room = R @ body; head_axes (3, 3) rows are right/forward/up in body axes.
    """
    fx = fy = rx = ry = 0.0
    for k in range(3):  # forward and right projected on the floor (room z up)
        fx += head_rot[0, k] * head_axes[1, k]
        fy += head_rot[1, k] * head_axes[1, k]
        rx += head_rot[0, k] * head_axes[0, k]
        ry += head_rot[1, k] * head_axes[0, k]
    if fx * fx + fy * fy < 0.09:  # looking straight up or down: right axis instead
        fx, fy = -ry, rx  # up x right
    n = (fx * fx + fy * fy) ** 0.5
    if n > 1e-9:
        fx, fy = fx / n, fy / n
    else:
        fx, fy = 0.0, 1.0
    # columns: right = forward x up = (fy, -fx, 0), forward, up
    return np.array([[fy, fx, 0.0], [-fx, fy, 0.0], [0.0, 0.0, 1.0]])


@numba.njit(cache=True)
def heading_prior(
    head_pos: FloatArray,
    head_rot: FloatArray,
    head_axes: FloatArray,
    pose: FloatArray,
    bone_dir: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The re-identification's inputs from the head pose in one compiled call: the yaw frame
    (:func:`yaw_frame`), the mean pose ``pose`` (J, 3) placed in it at the head, and the mean
    pose's bone directions ``bone_dir`` (J, 3) turned with the head (``bone_dir @ (R A^T)^T``)."""
    yaw = yaw_frame(head_rot, head_axes)
    nj = pose.shape[0]
    prior = np.empty((nj, 3))
    turned = np.empty((nj, 3))
    ra = np.zeros((3, 3))  # R @ A^T: body axes in room coordinates, one per column
    for c in range(3):
        for k in range(3):
            for q in range(3):
                ra[c, k] += head_rot[c, q] * head_axes[k, q]
    for j in range(nj):
        for c in range(3):
            v = head_pos[c]
            w = 0.0
            for k in range(3):
                v += pose[j, k] * yaw[c, k]
                w += bone_dir[j, k] * ra[c, k]
            prior[j, c] = v
            turned[j, c] = w
    return yaw, prior, turned


def body_frame(
    head_pos: FloatArray,
    head_rot: FloatArray,
    head_axes: FloatArray,
    markers: FloatArray,
    available: BoolArray,
    radius: float,
) -> FloatArray:
    """(3, 3) columns (right, forward, up): the yaw frame tilted onto the body's long axis.

    The mean pose hangs the body below the head; a person lying, rolling or bent over is not.
    The body's "down" is taken from the markers themselves: the direction from the head to the
    median of the available markers within ``radius`` mm (the skeleton's reach). Forward is the
    head's forward made orthogonal to it (the right axis when they are nearly parallel). Fewer
    than 3 such markers: the yaw frame. For an upright person this is the yaw frame up to the
    lean of the trunk (4-9 degrees median on the captures of ../shared/data).
    """
    d = markers - head_pos
    near = available & (np.einsum("ij,ij->i", d, d) <= radius * radius)
    if int(np.sum(near)) < 3:
        return yaw_frame(head_rot, head_axes)
    down = np.median(d[near], axis=0)
    n = float(np.linalg.norm(down))
    if n < 1e-6:
        return yaw_frame(head_rot, head_axes)
    up = -down / n
    fwd = head_rot @ head_axes[1]
    fwd = fwd - (fwd @ up) * up
    if float(np.linalg.norm(fwd)) < 0.3:  # looking along the body: right axis instead
        right = head_rot @ head_axes[0]
        right = right - (right @ up) * up
        fwd = np.cross(up, right)
    fwd = fwd / max(float(np.linalg.norm(fwd)), 1e-9)
    right = np.cross(fwd, up)
    return np.stack([right, fwd, up], axis=1)


def mean_pose(skeleton: Skeleton, topo: Topology, bone: FloatArray) -> FloatArray:
    """(J, 3) mm offsets from the head in the yaw frame (right, forward, up): standing, arms down.

    Torso joints take their side from the name (``l_``/``r_``) and their height from the
    skeleton's T-pose; everything below hangs straight down from its parent by its bone length,
    except end joints of legs (feet), which point forward.
    """
    tp = np.asarray(skeleton.tpose, dtype=np.float64)
    height = float(np.sum(bone[_path(topo, _lowest(tp))])) / max(tp[0, 1] - tp[_lowest(tp), 1], 0.1)
    feet = forward_ends(skeleton, topo)
    out = np.zeros((topo.n_joints, 3))
    for j in range(1, topo.n_joints):
        p = int(topo.parents[j])
        if p == 0:
            lateral = (tp[j, 0] - tp[0, 0]) * height
            drop = -np.sqrt(max(bone[j] ** 2 - lateral**2, (0.3 * bone[j]) ** 2))
            out[j] = (lateral, TORSO_FORWARD_FRACTION * bone[j], drop)
        elif feet[j]:
            out[j] = out[p] + (0.0, 0.8 * bone[j], -0.6 * bone[j])
        else:
            out[j] = out[p] + (0.0, 0.0, -bone[j])
    return out


def forward_ends(skeleton: Skeleton, topo: Topology) -> BoolArray:
    """(J,) the feet: limb ends at the floor in the T-pose (below a tenth of the stature), whose
    bone points forward in the mean pose (:func:`mean_pose`); the other limbs hang."""
    tp = np.asarray(skeleton.tpose, dtype=np.float64)
    out = np.zeros(topo.n_joints, np.bool_)
    for j in range(1, topo.n_joints):
        out[j] = (topo.parents[j] > 0 and topo.child_start[j] == topo.child_start[j + 1]
                  and tp[j, 1] < 0.1)  # fmt: skip
    return out


def _lowest(tp: FloatArray) -> int:
    return int(np.argmin(tp[:, 1]))


def _path(topo: Topology, j: int) -> list[int]:
    out = []
    while j > 0:
        out.append(j)
        j = int(topo.parents[j])
    return out


def prior_sigma(pose: FloatArray, topo: Topology, bone: FloatArray) -> FloatArray:
    """(J, 3) mm std of the mean pose along (right, forward, up).

    Forward and up are wide (arms and legs go anywhere); sideways a joint is expected on its
    own side: the std is its mean-pose lateral offset, so the mirrored position costs 2 (the cap).
    """
    rch = reach(topo, bone)
    wide = 0.35 * rch + 100.0
    lateral = np.maximum(np.abs(pose[:, 0]), 100.0)
    return np.stack([np.minimum(lateral, wide), wide, wide], axis=1)


def bone_directions(pose: FloatArray, topo: Topology) -> FloatArray:
    """(J, 3) unit direction of each bone of the mean pose in (right, forward, up) coordinates.

    Multiply by the head's (right, forward, up) axes in room coordinates to use them; the head
    frame (not yaw-only) keeps them valid when the person bends or lies down.
    """
    d = pose - pose[np.maximum(topo.parents, 0)]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    out: FloatArray = np.where(n > 1e-9, d / np.maximum(n, 1e-9), 0.0)
    return out


def reach(topo: Topology, bone: FloatArray) -> FloatArray:
    """(J,) mm: the length of the path from the head to each joint."""
    out = np.zeros(topo.n_joints)
    for j in range(1, topo.n_joints):
        out[j] = out[topo.parents[j]] + bone[j]
    return out


@numba.njit(cache=True)
def free_candidates(
    markers: FloatArray,
    available: BoolArray,
    head: FloatArray,
    parents: IntArray,
    prior: FloatArray,
    prior_sig: FloatArray,
    frame: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    miss_cost: float,
    prior_cap: float,
    kmax: int,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """Candidates of every joint from bone-length reachability, ranked by the mean-pose prior.

    markers (n, 3) mm; head (3,) mm; prior (J, 3) mm mean-pose positions; prior_sig (J, 3) mm
    std along the columns of ``frame`` (3, 3) (right, forward, up); lo, hi (J,) mm plausible
    distance from the parent. Same layout as ``select_among``.
    """
    n = markers.shape[0]
    nj = parents.shape[0]
    k1 = kmax + 1
    cidx = np.full((nj, k1), -1, np.int64)
    cpos = np.zeros((nj, k1, 3))
    csig = np.zeros((nj, k1))
    unary = np.full((nj, k1), np.inf)
    cpos[0, 0, :] = head
    unary[0, 0] = 0.0
    keys = np.empty(n)
    order = np.empty(max(n, 1), np.int64)
    for j in range(1, nj):
        p = parents[j]
        for c in range(3):  # element-wise: a row view is a refcounted array (see chains)
            cpos[j, 0, c] = prior[j, c]
        csig[j, 0] = prior_sig[j, 1]
        unary[j, 0] = miss_cost
        for i in range(n):
            keys[i] = np.inf
            if not available[i]:
                continue
            ok = False
            for a in range(k1):
                if a > 0 and cidx[p, a] < 0:
                    break
                if a == 0 and p != 0:
                    continue  # a virtual parent does not anchor a child
                d2 = 0.0
                for c in range(3):
                    t = markers[i, c] - cpos[p, a, c]
                    d2 += t * t
                if lo[j] * lo[j] <= d2 <= hi[j] * hi[j]:
                    ok = True
                    break
            if ok:
                d2 = 0.0
                for ax in range(3):
                    t = 0.0
                    for c in range(3):
                        t += (markers[i, c] - prior[j, c]) * frame[c, ax]
                    t /= prior_sig[j, ax]
                    d2 += t * t
                keys[i] = d2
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
            unary[j, m] = min(0.5 * keys[i], prior_cap)
    return cidx, cpos, csig, unary


def symmetric(lengths: FloatArray, mirror: IntArray, rel: float, mm: float) -> bool:
    """Left and right bones (J,) mm agree within ``rel`` of the longer + ``mm`` (NaN: skipped)."""
    other = lengths[mirror]
    ok = np.isfinite(lengths) & np.isfinite(other)
    tol = rel * np.maximum(lengths, other) + mm
    return bool(np.all(np.abs(lengths - other)[ok] <= tol[ok]))


def same_labeling(
    prev: IntArray,
    prev_pos: FloatArray,
    cur: IntArray,
    cur_pos: FloatArray,
    tol: float,
    min_fraction: float,
) -> bool:
    """Two state-free labelings agree: every joint both see moved < tol mm.

    Joints seen in only one of the two frames (a dropout) do not break the agreement. Nor does
    a marker that moved to another joint while its own joint was hidden (tol is a frame's top
    speed, longer than a foot at 60 Hz): checking that here cost a PiG walk start 11 points
    (README, session 16); :meth:`RobustTracker._carried_start` handles it where the frame
    before saw every joint.
    """
    both = (cur >= 0) & (prev >= 0)
    both[0] = False
    if int(np.sum(both)) < min_fraction * (cur.shape[0] - 1):
        return False
    d = np.linalg.norm(cur_pos[both] - prev_pos[both], axis=1)
    return bool(np.all(d <= tol))


def carried_labeling(prev_pos: FloatArray, markers: FloatArray, tol: float) -> IntArray:
    """Last frame's labeling carried onto this frame's markers: each joint (J,) takes the marker
    nearest its position ``prev_pos`` (J, 3; NaN: unseen) within ``tol`` mm, where that joint is
    also the one nearest the marker (-1: none; the head row is -1)."""
    out = np.full(prev_pos.shape[0], -1, np.int64)
    seen, d = _to_last_places(prev_pos, markers)
    if not seen.shape[0] or not markers.shape[0]:
        return out
    nearest_joint = np.argmin(d, axis=1)
    for c, k in enumerate(seen.tolist()):
        m = int(np.argmin(d[:, c]))
        if d[m, c] <= tol and int(nearest_joint[m]) == c:
            out[k] = m
    return out


def marker_changed_joints(
    midx: IntArray, markers: FloatArray, prev_pos: FloatArray, tol: float
) -> bool:
    """Some joint of ``midx`` (J,) holds a marker that sits, within ``tol`` mm, nearest another
    joint's last position (``prev_pos`` (J, 3), NaN: unseen): a marker changed joints."""
    seen, d = _to_last_places(prev_pos, markers)
    if not seen.shape[0]:
        return False
    for j in range(1, midx.shape[0]):
        if midx[j] < 0:
            continue
        c = int(np.argmin(d[midx[j]]))
        if int(seen[c]) != j and d[midx[j], c] <= tol:
            return True
    return False


def _to_last_places(prev_pos: FloatArray, markers: FloatArray) -> tuple[IntArray, FloatArray]:
    """The joints seen last frame (not the head) and each marker's distance (n, S) mm to their
    last positions (inf for a marker that is not valid)."""
    seen = np.flatnonzero(np.all(np.isfinite(prev_pos[1:]), axis=1)) + 1
    d = np.linalg.norm(markers[:, None, :] - prev_pos[None, seen, :], axis=2)
    d[~np.all(np.isfinite(markers), axis=1)] = np.inf
    return seen, d


def labeled_lengths(
    midx: IntArray, markers: FloatArray, head: FloatArray, parents: IntArray
) -> tuple[BoolArray, FloatArray, FloatArray]:
    """A labeling's joints seen (J,) (the head too), positions (J, 3) mm (NaN: unseen, the head
    at ``head``) and bone lengths (J,) mm (NaN: an end unseen, and for the head)."""
    seen = midx >= 0
    seen[0] = True
    pos = np.where(seen[:, None], markers[np.maximum(midx, 0)], np.nan)
    pos[0] = head
    par = np.maximum(parents, 0)
    lengths = np.where(seen & seen[par], np.linalg.norm(pos - pos[par], axis=1), np.nan)
    lengths[0] = np.nan
    return seen, pos, lengths


def prune_implausible(
    midx: IntArray,
    markers: FloatArray,
    head: FloatArray,
    topo: Topology,
    bone_ref: FloatArray,
    p: Params,
) -> IntArray:
    """A tentative labeling (J,) without the limb ends that break it (before commit).

    A bone outside its anthropometric range, or the worse of a left/right pair that
    disagree by more than ``symmetry_rel`` + ``symmetry_mm``, drops its child joint and
    everything below: the rest may still commit (a dirty first frame: a ghost, a dropout).
    """
    out = midx.copy()
    lo = p.prior_range[0] * bone_ref - p.bone_floor_mm
    hi = p.prior_range[1] * bone_ref + p.bone_floor_mm
    for _ in range(3):
        _, _, length = labeled_lengths(out, markers, head, topo.parents)
        bad = np.isfinite(length) & ((length < lo) | (length > hi))
        other = length[topo.mirror]
        both = np.isfinite(length) & np.isfinite(other)
        tol = p.symmetry_rel * np.fmax(length, other) + p.symmetry_mm
        skew = both & (np.abs(length - other) > tol)
        ref = np.maximum(bone_ref, 1.0)
        ratio = np.abs(np.log(np.where(np.isfinite(length), np.maximum(length, 1.0), ref) / ref))
        bad |= skew & (ratio >= ratio[topo.mirror])
        if not bad.any():
            break
        for j in np.flatnonzero(bad):
            out[topo.paths[:, j] > 0] = -1  # j and its subtree
    return out


@numba.njit(cache=True)
def reid_labeling(
    markers: FloatArray,
    available: BoolArray,
    head: FloatArray,
    paths: FloatArray,
    parents: IntArray,
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    head_rot: FloatArray,
    head_axes: FloatArray,
    pose: FloatArray,
    prior_sig: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    pose_dir: FloatArray,
    dir_weight: float,
    dangle: float,
    miss_cost: float,
    prior_cap: float,
    kmax: int,
    noise_mm: float,
    chir_weight: float,
    cap: float,
    tracked: IntArray,
    seen_t: FloatArray,
    untracked_before: float,
) -> tuple[IntArray, bool]:
    """A committed subject's state-free labeling (J,) (marker index, -1 unseen; head -1).

    The mean pose ``pose`` (J, 3) and its bone directions ``pose_dir`` placed at the head
    (:func:`heading_prior`). The markers within reach of the head
    (:func:`confidence.within_reach`), candidates at the learned bone lengths +- 1.5 tolerances
    (:func:`free_candidates`), the exclusive solve with greedy duplicate resolution. Also
    whether a joint without a track (``seen_t`` before ``untracked_before``) that both
    labelings see is labeled otherwise than in ``tracked``.
    """
    # The mean pose at the head, in its yaw frame (:func:`heading_prior`), computed here:
    # three arrays fewer to return to Python a frame.
    frame, prior, bone_dir = heading_prior(head, head_rot, head_axes, pose, pose_dir)
    near = within_reach(markers, available, head, paths, bone_len, bone_sig)
    nj = parents.shape[0]
    lo = np.empty(nj)
    hi = np.empty(nj)
    root = np.sqrt(2.0 * cap)
    for j in range(nj):
        tol = 1.5 * bone_sig[j] * root
        lo[j] = max(bone_len[j] - tol, 0.0)
        hi[j] = bone_len[j] + tol
    cidx, cpos, csig, unary = free_candidates(
        markers, near, head, parents, prior, prior_sig, frame, lo, hi, miss_cost, prior_cap, kmax
    )
    csig[0, 0] = noise_mm
    slots, _ = _exclusive(order, child_start, child_list, torso, free_roots, parents, pair_a,
                          pair_b, chir_left, chir_right, cidx, cpos, csig, unary, bone_len,
                          bone_sig, bone_dir, dir_weight, pair_len, pair_sig, axis, chir_weight,
                          dangle, cap, 0)  # fmt: skip
    out = np.empty(nj, np.int64)
    differs = False
    for j in range(nj):
        out[j] = cidx[j, slots[j]] if j > 0 else -1
        if j > 0 and seen_t[j] < untracked_before and tracked[j] >= 0 and out[j] >= 0:
            differs = differs or out[j] != tracked[j]
    return out, differs
