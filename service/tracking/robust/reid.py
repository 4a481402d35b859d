"""Re-identification: which corrections of the tracked labeling the state-free solve proposes.

Each frame the tracker also labels the subject without tracking state (:mod:`.init`). Where
that labeling puts a marker the tracked labeling also uses on another joint, the move is a
candidate correction; moves that chain through each other's joints form one group, and the
tracker adopts a group once it fits the skeleton clearly better for a few frames in a row.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


def relabelings(tracked: IntArray, free_: IntArray) -> list[IntArray]:
    """Candidate corrections of the tracked labeling (J,) by the state-free one, one per group.

    Only markers that both labelings use move (to the state-free solve's joint): the state-free
    solve can't tell a ghost from a returning marker, so it must not add markers of its own,
    only say which joint an already labeled marker belongs to; the one exception is a joint a
    move leaves empty, which may take the state-free solve's marker for it. Moves that chain
    through each other's joints (a swap, a shift along a limb) form one group, judged on its
    own; a group that would push out a marker that does not move is dropped.
    """
    if not _any_move(tracked, free_):
        return []
    hybs, count = _groups(tracked, free_)
    return [hybs[g] for g in range(count)]


def with_swap_parent(
    hyb: IntArray, tracked: IntArray, free_: IntArray, parents: IntArray
) -> IntArray:
    """A correction that swaps the markers of a joint and its child, and nothing else, while
    tracking leaves the joint's parent unseen: with that parent given the state-free solve's
    marker (where no joint holds it). Without the parent the swap costs the same either way
    (the bone between the two is as long both ways), so only the parent's bone can tell; the
    parent's marker, left out by tracking because the swapped joint broke its bone, is what
    the swap would let it take. Any other correction is returned as it is.
    """
    moved = np.flatnonzero(hyb != tracked)
    if moved.shape[0] != 2:
        return hyb
    a, b = int(moved[0]), int(moved[1])
    if parents[b] == a:
        j = a
    elif parents[a] == b:
        j = b
    else:
        return hyb
    q = int(parents[j])
    if q <= 0:
        return hyb
    only = np.zeros(hyb.shape[0], np.bool_)
    only[q] = True
    out: IntArray = free_adoptions(hyb, free_, only)
    return out


@numba.njit(cache=True)
def _last_joint(labels: IntArray, m: int) -> int:
    """The last joint (not the head) of ``labels`` holding marker ``m``, else -1."""
    out = -1
    for j in range(1, labels.shape[0]):
        if labels[j] == m:
            out = j
    return out


@numba.njit(cache=True)
def _root(parent: IntArray, j: int) -> int:
    while parent[j] != j:
        j = parent[j]
    return j


@numba.njit(cache=True)
def _groups(tracked: IntArray, free_: IntArray) -> tuple[IntArray, int]:
    """The corrections of :func:`relabelings` as rows of a (G, J) array, and their count.

    Moves in the order of the markers' first joint in ``tracked``; a group per connected set
    of joints, in the order of its first move; within a group, its moves in that order.
    """
    nj = tracked.shape[0]
    mv_m = np.empty(nj, np.int64)
    mv_a = np.empty(nj, np.int64)
    mv_b = np.empty(nj, np.int64)
    n = 0
    for j in range(1, nj):
        m = tracked[j]
        if m < 0 or _first_joint(tracked, m) != j:
            continue  # a marker twice in the tracked labeling moves once (from its last joint)
        a = _last_joint(tracked, m)
        b = _last_joint(free_, m)
        if b >= 0 and a != b:
            mv_m[n] = m
            mv_a[n] = a
            mv_b[n] = b
            n += 1
    out = np.empty((n, nj), np.int64)
    if n == 0:
        return out, 0
    parent = np.arange(nj)
    for r in range(n):
        ra = _root(parent, mv_a[r])
        rb = _root(parent, mv_b[r])
        if ra != rb:
            parent[ra] = rb
    group_root = np.full(n, -1, np.int64)
    groups = 0
    count = 0
    for r in range(n):
        root = _root(parent, mv_a[r])
        seen_before = False
        for q in range(r):
            if _root(parent, mv_a[q]) == root:
                seen_before = True
                break
        if seen_before:
            continue
        group_root[groups] = root
        groups += 1
    for gi in range(groups):
        root = group_root[gi]
        hyb = tracked.copy()
        for r in range(n):
            if _root(parent, mv_a[r]) == root:
                hyb[mv_a[r]] = -1
        ok = True
        for r in range(n):
            if _root(parent, mv_a[r]) != root:
                continue
            j = mv_b[r]
            if hyb[j] >= 0:
                ok = False  # would push out a tracked marker that the group does not move
                break
            hyb[j] = mv_m[r]
        if not ok:
            continue
        # A joint the group leaves empty takes the marker the state-free solve gives it when
        # tracking leaves that one unlabeled: an occluded hip that took the wrist marker
        # resting on it gives it back and takes its own returning marker, and the set of
        # joints seen stays what tracking has (no marker is added without a joint losing one).
        for r in range(n):
            if _root(parent, mv_a[r]) != root:
                continue
            j = mv_a[r]
            if hyb[j] < 0 and free_[j] >= 0 and j > 0 and _last_joint(tracked, free_[j]) < 0:
                hyb[j] = free_[j]
        out[count] = hyb
        count += 1
    return out, count


@numba.njit(cache=True)
def _first_joint(labels: IntArray, m: int) -> int:
    """The first joint (not the head) of ``labels`` holding marker ``m``, else -1."""
    for j in range(1, labels.shape[0]):
        if labels[j] == m:
            return j
    return -1


@numba.njit(cache=True)
def _any_move(tracked: IntArray, free_: IntArray) -> bool:
    """Whether some marker (not the head's slot) is on different joints in the two labelings."""
    for j in range(1, tracked.shape[0]):
        m = tracked[j]
        if m < 0:
            continue
        for k in range(1, free_.shape[0]):
            if free_[k] == m and k != j:
                return True
    return False


@numba.njit(cache=True)
def same_labels(tracked: IntArray, free_: IntArray) -> bool:
    """Whether the two labelings (J,) are one: then the state-free one proposes nothing (no
    marker sits on two joints, :func:`relabelings`; none replaces another,
    :func:`replacement_joints`), and the tracker need not ask (most frames of a steady
    capture: two compiled calls fewer)."""
    for j in range(tracked.shape[0]):  # noqa: SIM110 (a loop compiles; all(generator) not)
        if tracked[j] != free_[j]:
            return False
    return True


@numba.njit(cache=True)
def any_returning(labels: IntArray, seen_t: NDArray[np.float64], t_prev: float) -> bool:
    """Whether a joint other than the head takes a marker (``labels`` (J,) >= 0) while it was
    not measured in the last frame processed (``seen_t < t_prev``)."""
    for j in range(1, labels.shape[0]):  # noqa: SIM110 (a loop compiles; any(generator) not)
        if labels[j] >= 0 and seen_t[j] < t_prev:
            return True
    return False


@numba.njit(cache=True)
def id_bits(mid: int, table_ids: IntArray, table_bits: IntArray) -> int:
    """The joint bitmask a table of marker ids gives ``mid`` (0 if absent; rows OR'ed)."""
    b = 0
    for r in range(table_ids.shape[0]):
        if table_ids[r] == mid:
            b |= table_bits[r]
    return b


@numba.njit(cache=True)
def takes_coexisting(proposed: IntArray, tracked: IntArray, coexisted: NDArray[np.bool_]) -> bool:
    """Does ``proposed`` (J,) give some joint a new marker that ``coexisted`` (J, n) rules out
    for it (a marker in view beside the joint's own, :meth:`RobustTracker._coexisted`)?"""
    for j in range(proposed.shape[0]):
        m = proposed[j]
        if m >= 0 and m != tracked[j] and coexisted[j, m]:
            return True
    return False


@numba.njit(cache=True, inline="always")
def _holds_confirmed(
    tracked: IntArray, ids: IntArray, lost_id: IntArray, agree_n: IntArray, min_agree: float,
    j: int,
) -> bool:  # fmt: skip
    """Joint ``j`` holds a marker in ``tracked`` under the id it held last frame (``lost_id``),
    an id the state-free solve has confirmed for at least ``min_agree`` frames (``agree_n``)."""
    x = tracked[j]
    held: bool = x >= 0 and ids[x] == lost_id[j] and agree_n[j] >= min_agree
    return held


@numba.njit(cache=True)
def empties_confirmed(
    proposed: IntArray, tracked: IntArray, ids: IntArray, lost_id: IntArray, agree_n: IntArray,
    guarded: NDArray[np.bool_], min_agree: float,
) -> bool:  # fmt: skip
    """Does ``proposed`` (J,) leave empty a ``guarded`` joint that holds a confirmed marker
    (:func:`_holds_confirmed`)?"""
    for j in range(proposed.shape[0]):
        if guarded[j] and proposed[j] < 0 and _holds_confirmed(tracked, ids, lost_id, agree_n,
                                                               min_agree, j):  # fmt: skip
            return True
    return False


def takes_only_unconfirmed_torso(
    proposed: IntArray, tracked: IntArray, agree_n: IntArray, torso: NDArray[np.bool_]
) -> bool:
    """Does ``proposed`` (J,) move markers only from ``torso`` joints whose present marker the
    state-free solve never confirmed (``agree_n`` 0), and from one at least?"""
    gives = (tracked >= 0) & (proposed != tracked)
    gives[0] = False
    return bool(gives.any() and np.all(torso[gives] & (agree_n[gives] == 0)))


@numba.njit(cache=True)
def moves_confirmed(
    proposed: IntArray, tracked: IntArray, ids: IntArray, lost_id: IntArray, agree_n: IntArray,
    min_agree: float,
) -> bool:  # fmt: skip
    """Does ``proposed`` (J,) give another joint a marker that a joint holds confirmed
    (:func:`_holds_confirmed`)?"""
    for j in range(tracked.shape[0]):
        x = tracked[j]
        if proposed[j] == x or not _holds_confirmed(tracked, ids, lost_id, agree_n, min_agree, j):
            continue
        for k in range(proposed.shape[0]):
            if proposed[k] == x:
                return True
    return False


def taught_by_moved(
    tracked: IntArray, adopted: IntArray, bone_count: NDArray[np.float64], agree_n: IntArray
) -> NDArray[np.bool_]:
    """(J,) joints whose marker in ``tracked`` the adopted move gives another joint, and whose
    lengths that marker taught: their bone was measured (``bone_count`` > 0), and no more often
    than they held the marker with the state-free solve agreeing (``agree_n``) plus the start's
    one measurement. A joint that knew the bone before it took the marker keeps what it knew.
    """
    moved = (tracked >= 0) & (adopted != tracked) & np.isin(tracked, adopted[adopted >= 0])
    moved[0] = False
    out: NDArray[np.bool_] = moved & (bone_count > 0) & (bone_count <= agree_n + 1)
    return out


@numba.njit(cache=True)
def untracked_adoptions(
    tracked: IntArray, free_: IntArray, seen_t: NDArray[np.float64], untracked_before: float,
    guarded: NDArray[np.bool_],
) -> IntArray:  # fmt: skip
    """``tracked`` (J,) where each ``guarded`` joint without a track (``seen_t`` before
    ``untracked_before``) and without a marker takes the one the state-free labeling ``free_``
    gives it, if no joint holds that marker yet (in joint order); ``tracked`` itself when none
    does."""
    joints = np.zeros(tracked.shape[0], np.bool_)
    for j in range(tracked.shape[0]):
        joints[j] = guarded[j] and seen_t[j] < untracked_before
    return free_adoptions(tracked, free_, joints)


@numba.njit(cache=True)
def confirmed_ids_kept(
    tracked: IntArray, ids: IntArray, available: NDArray[np.bool_], lost_id: IntArray,
    agree_n: IntArray, min_agree: float, cidx: IntArray, unary: NDArray[np.float64],
) -> IntArray:  # fmt: skip
    """``tracked`` (J,) where each joint (not the head) left without a marker keeps the one that
    continues the DTrack id it last held (``lost_id``), if the state-free solve confirmed that id
    for at least ``min_agree`` frames (``agree_n``), the marker is ``available``, this frame's
    tracking problem offers it to the joint (a usable candidate in ``cidx`` / ``unary``, J x K1)
    and no joint holds it yet (in joint order); ``tracked`` itself when none is kept."""
    nj = tracked.shape[0]
    kept = np.full(nj, -1, np.int64)
    for j in range(1, nj):
        if tracked[j] >= 0 or lost_id[j] < 0 or agree_n[j] < min_agree:
            continue
        for i in range(ids.shape[0]):
            if ids[i] == lost_id[j] and available[i]:
                for a in range(1, cidx.shape[1]):
                    if cidx[j, a] == i and np.isfinite(unary[j, a]):
                        kept[j] = i
                break
    return free_adoptions(tracked, kept, kept >= 0)


@numba.njit(cache=True)
def free_adoptions(tracked: IntArray, free_: IntArray, joints: NDArray[np.bool_]) -> IntArray:
    """``tracked`` (J,) where each of ``joints`` (J,) without a marker takes the one the
    state-free labeling ``free_`` gives it, if no joint holds that marker yet (in joint order,
    the head excluded); ``tracked`` itself when none does."""
    out = tracked
    copied = False
    for j in range(1, tracked.shape[0]):
        x = free_[j]
        if not joints[j] or tracked[j] >= 0 or x < 0:
            continue
        used = False
        for k in range(out.shape[0]):
            used = used or out[k] == x
        if used:
            continue
        if not copied:
            out = tracked.copy()
            copied = True
        out[j] = x
    return out


@numba.njit(cache=True)
def replacement_joints(
    tracked: IntArray, free_: IntArray, agree_n: IntArray, confirm: int, ids: IntArray,
    coexist_ids: IntArray, coexist_bits: IntArray,
) -> IntArray:  # fmt: skip
    """Joints (not the head) whose tracked marker the state-free labeling would replace by one
    tracking leaves unlabeled, while dropping the tracked one (which it uses nowhere): where it
    has not confirmed the tracked marker for ``confirm`` frames (``agree_n``) and the new
    marker's id is not remembered as a spare beside the joint (``coexist_*``)."""
    nj = tracked.shape[0]
    out = np.empty(nj, np.int64)
    m = 0
    for j in range(1, nj):
        x, y = free_[j], tracked[j]
        if x < 0 or y < 0 or x == y or agree_n[j] >= confirm:
            continue
        clash = False
        for k in range(nj):
            clash = clash or tracked[k] == x or free_[k] == y
        clash = clash or (id_bits(ids[x], coexist_ids, coexist_bits) >> j) & 1 == 1
        if not clash:
            out[m] = j
            m += 1
    return out[:m]
