"""Skeleton arrays for the kernels: children lists, the torso set, mirror pairs, torso pairs.

The robust labeler sees a skeleton as a tree rooted at the head (given by a 6DOF body). The
head's children (shoulders and pelvis markers in the paper's skeletons) form the *torso*: they
are labeled jointly, with pair costs between every two of them and a left/right chirality term;
the subtree below each torso joint is a *limb* solved by dynamic programming.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from service.tracking.skeleton import Skeleton

IntArray = NDArray[np.int64]

MAX_TORSO = 4  # jointly enumerated head children; more would grow the torso product too fast


@dataclass(frozen=True, slots=True)
class Topology:
    """Index arrays derived once from a :class:`Skeleton`.

    parents : (J,) int64, -1 for the root (index 0)
    order : (J,) int64, topological order (root first)
    child_start, child_list : CSR children lists (children of j are
        ``child_list[child_start[j]:child_start[j + 1]]``)
    torso : (T,) int64, head children labeled jointly (T <= 4)
    free_roots : (F,) int64, other head children (solved independently)
    pair_a, pair_b : (P,) int64, torso pairs (every two torso joints)
    chir_left, chir_right : (Q,) int64, left/right twins among the torso joints
    mirror : (J,) int64, each joint's left/right twin (itself if none)
    depth : (J,) int64, number of bones from the head
    paths : (J, J) float64, ``paths[j, k] = 1`` where bone k lies on the path head -> j, so
        ``paths @ bone_lengths`` is every joint's reach from the head
    """

    parents: IntArray
    order: IntArray
    child_start: IntArray
    child_list: IntArray
    torso: IntArray
    free_roots: IntArray
    pair_a: IntArray
    pair_b: IntArray
    chir_left: IntArray
    chir_right: IntArray
    mirror: IntArray
    depth: IntArray
    paths: NDArray[np.float64]

    @property
    def n_joints(self) -> int:
        return int(self.parents.shape[0])


def build_topology(skeleton: Skeleton) -> Topology:
    """Arrays for ``skeleton``; the root must be index 0 (as ``Skeleton`` guarantees)."""
    parents = np.asarray(skeleton.parents, dtype=np.int64)
    n = parents.shape[0]
    order = np.arange(n, dtype=np.int64)  # Skeleton keeps parents before children
    counts = np.bincount(parents[parents >= 0], minlength=n)
    child_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    child_list = np.argsort(np.where(parents >= 0, parents, -1), kind="stable")[n - counts.sum() :]
    child_list = child_list.astype(np.int64)
    head_children = [int(c) for c in child_list[child_start[0] : child_start[1]]]
    mirror = skeleton.mirror()
    # Prefer joints that have a twin among the head children (shoulders, pelvis markers).
    paired = [c for c in head_children if int(mirror[c]) != c and int(mirror[c]) in head_children]
    rest = [c for c in head_children if c not in paired]
    torso = (paired + rest)[:MAX_TORSO]
    free = [c for c in head_children if c not in torso]
    pa, pb = np.triu_indices(len(torso), k=1)
    t = np.array(torso, dtype=np.int64)
    left = [c for c in torso if skeleton.joints[c].startswith("l_") and int(mirror[c]) in torso]
    depth = np.zeros(n, dtype=np.int64)
    paths = np.zeros((n, n))
    for j in range(1, n):
        depth[j] = depth[parents[j]] + 1
        paths[j] = paths[parents[j]]
        paths[j, j] = 1.0
    return Topology(
        parents=parents,
        order=order,
        child_start=child_start,
        child_list=child_list,
        torso=t,
        free_roots=np.array(free, dtype=np.int64),
        pair_a=t[pa].astype(np.int64),
        pair_b=t[pb].astype(np.int64),
        chir_left=np.array(left, dtype=np.int64),
        chir_right=np.array([int(mirror[c]) for c in left], dtype=np.int64),
        mirror=mirror.astype(np.int64),
        depth=depth,
        paths=paths,
    )
