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
    t = tracked.copy()
    t[0] = -1
    f = free_.copy()
    f[0] = -1
    where_t = {int(m): j for j, m in enumerate(t.tolist()) if m >= 0}
    where_f = {int(m): j for j, m in enumerate(f.tolist()) if m >= 0}
    moving = {
        m: (where_t[m], where_f[m]) for m in where_t if m in where_f and where_t[m] != where_f[m]
    }
    if not moving:
        return []
    # union-find over joints connected by a move
    root = {j: j for pair in moving.values() for j in pair}

    def find(j: int) -> int:
        while root[j] != j:
            root[j] = root[root[j]]
            j = root[j]
        return j

    for a, b in moving.values():
        root[find(a)] = find(b)
    groups: dict[int, list[int]] = {}
    for m, (a, _) in moving.items():
        groups.setdefault(find(a), []).append(m)
    out = []
    for ms in groups.values():
        hyb = tracked.copy()
        for m in ms:
            hyb[moving[m][0]] = -1
        ok = True
        for m in ms:
            j = moving[m][1]
            if hyb[j] >= 0:
                ok = False  # would push out a tracked marker that the group does not move
                break
            hyb[j] = m
        if not ok:
            continue
        # A joint the group leaves empty takes the marker the state-free solve gives it when
        # tracking leaves that one unlabeled: an occluded hip that took the wrist marker
        # resting on it gives it back and takes its own returning marker, and the set of
        # joints seen stays what tracking has (no marker is added without a joint losing one).
        for m in ms:
            j = moving[m][0]
            if hyb[j] < 0 and f[j] >= 0 and int(f[j]) not in where_t:
                hyb[j] = f[j]
        out.append(hyb)
    return out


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
def any_returning(labels: IntArray, seen_t: NDArray[np.float64], t_prev: float) -> bool:
    """Whether a joint other than the head takes a marker (``labels`` (J,) >= 0) while it was
    not measured in the last frame processed (``seen_t < t_prev``)."""
    for j in range(1, labels.shape[0]):  # noqa: SIM110 (a loop compiles; any(generator) not)
        if labels[j] >= 0 and seen_t[j] < t_prev:
            return True
    return False
