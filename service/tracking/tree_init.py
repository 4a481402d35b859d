"""Tree-based optimization for skeleton initialization (paper 4.3).

Theory of operation
-------------------
The tree is rooted at the head (the 6DOF body). For every subchain, every level of the tree is
one joint of the chain and holds one node per (joint, marker): the marker that joint would take.
A node's cost is ``|reference length - distance(marker, parent node's marker)|``, accumulated
from the root (which costs 0), so a leaf's cost scores a whole marker configuration of the chain.
A branch whose accumulated cost already exceeds ``prune`` times the summed tolerances of its
segments is abandoned (the paper's optimization); a branch never reuses one of its own markers.
The tree is expanded level by level, vectorised over the frontier; ``node_budget`` caps the
nodes kept (the cheapest survive) and ``nodes_expanded_`` reports how many were.

The paper then takes, per subchain end joint, the leaf with the least accumulated cost. Alone
that lets two chains take the same markers (left and right arm have the same lengths) and cannot
tell left from right. The paper's "additional constraints" (``constraints=True``) are:

* a marker belongs to one subchain only: of the ``k_best`` leaves per chain the best compatible
  combination is chosen by branch-and-bound over the chains (a joint assignment, not independent
  greedy leaves);
* left/right from the head body: of two mirrored chains (``l_*`` / ``r_*`` first joints) the left
  one's first ``side_joints`` markers (default 2: shoulder and elbow, pelvis and knee) must each
  lie further to the subject's left than their twins, along ``R @ head_axes[0]``. Checking the
  second joint too stops legs from crossing below the pelvis (synthetic poses with estimated
  lengths: 62 % -> 82 % fully correct); checking whole chains rejects real crossed-arm poses.

With ``constraints=False`` each chain takes its own best leaf; mirrored chains then only check
that their first marker is on their side of the head (without that both arms would always take
the same markers).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from service.tracking.anthropometry import SegmentLengths
from service.tracking.skeleton import Skeleton, head_frame
from service.tracking.som import pairwise_sq_distances

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class ChainLeaves:
    """The best leaves of one chain: ``paths`` (k, d) marker indices, ``costs`` (k,) mm."""

    __slots__ = ("costs", "joints", "name", "paths")

    def __init__(self, name: str, joints: tuple[int, ...], paths: IntArray, costs: FloatArray):
        self.name = name
        self.joints = joints
        self.paths = paths
        self.costs = costs


class TreeInitializer:
    """Paper 4.3 as an estimator: ``TreeInitializer(skeleton, lengths).fit(markers, pos, rot)``.

    Parameters: ``lengths`` reference segment lengths and tolerances (``anthropometry``);
    ``prune`` abandon a branch when its accumulated cost exceeds ``prune`` x the summed
    tolerances of its segments; ``node_budget`` maximum nodes kept over the whole tree;
    ``k_best`` leaves kept per chain for the combination; ``constraints`` and ``side_joints``
    see the module doc.

    Learned: ``marker_index_`` (J,) int (-1 for the head / unassigned), ``positions_`` (J, 3) mm
    (NaN where unassigned), ``cost_`` total accumulated cost (mm, inf if a chain found no leaf),
    ``chain_costs_`` per chain, ``nodes_expanded_`` nodes kept, ``nodes_evaluated_`` candidate
    nodes costed, ``truncated_`` True when the budget cut the tree, ``success_``.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        lengths: SegmentLengths,
        *,
        prune: float = 2.0,
        node_budget: int = 200_000,
        k_best: int = 48,
        constraints: bool = True,
        side_joints: int = 2,
    ) -> None:
        self.skeleton = skeleton
        self.side_joints = side_joints
        self.lengths = lengths
        self.prune = prune
        self.node_budget = node_budget
        self.k_best = k_best
        self.constraints = constraints

    def fit(
        self, markers: FloatArray, head_position: FloatArray, head_rotation: FloatArray
    ) -> TreeInitializer:
        """markers : (n, 3) mm, finite; head_position : (3,) mm; head_rotation : (3, 3)."""
        if not self.prune > 0:
            raise ValueError(f"prune must be > 0, got {self.prune!r}")
        if not isinstance(self.node_budget, int) or self.node_budget < 1:
            raise ValueError(f"node_budget must be an int >= 1, got {self.node_budget!r}")
        if not isinstance(self.k_best, int) or self.k_best < 1:
            raise ValueError(f"k_best must be an int >= 1, got {self.k_best!r}")
        sk = self.skeleton
        markers = np.asarray(markers, np.float64).reshape(-1, 3)
        head_position = np.asarray(head_position, np.float64)
        pts = np.vstack([markers, head_position])  # row n is the head
        dist = np.sqrt(pairwise_sq_distances(pts, markers))  # (n + 1, n)
        right = head_frame(head_rotation, sk)[0]
        self._lateral = (markers - head_position) @ right
        self._sides = self._chain_sides()
        self.nodes_expanded_ = 0
        self.nodes_evaluated_ = 0
        self.truncated_ = False
        budget = self.node_budget
        leaves = []
        for name, joints in sk.chains.items():
            found = self._expand_chain(name, joints, dist, budget // len(sk.chains))
            leaves.append(found)
        if self.constraints:
            choice = self._best_combination(leaves)
        else:
            choice = [0 if len(lv.costs) else -1 for lv in leaves]
        self._store(leaves, choice, markers, head_position)
        return self

    # -- the tree ---------------------------------------------------------------------------
    def _chain_sides(self) -> dict[str, int]:
        """-1 for left chains, +1 for right chains of a mirrored pair; others absent."""
        sides: dict[str, int] = {}
        for left, right in self.skeleton.mirror_chains():
            sides[left], sides[right] = -1, 1
        return sides

    def _expand_chain(
        self, name: str, joints: tuple[int, ...], dist: FloatArray, budget: int
    ) -> ChainLeaves:
        sk, n = self.skeleton, dist.shape[1]
        pos_in_chain = {j: k for k, j in enumerate(joints)}
        paths = np.zeros((1, 0), dtype=np.int64)
        acc = np.zeros(1)
        tol_sum = 0.0
        kept = 0
        for depth, j in enumerate(joints):
            length = float(self.lengths.by_child[j])
            tol = float(self.lengths.tolerance_by_child[j])
            tol_sum += tol
            parent = int(sk.parents[j])
            if parent == sk.head:
                parent_marker = np.full(len(paths), n, dtype=np.int64)
            else:
                parent_marker = paths[:, pos_in_chain[parent]]
            cost = acc[:, None] + np.abs(length - dist[parent_marker])  # (F, n)
            self.nodes_evaluated_ += cost.size
            if depth:
                cost[np.arange(len(paths))[:, None], paths] = np.inf  # no marker twice
            if depth == 0 and not self.constraints and name in self._sides:
                wrong_side = np.sign(self._lateral) != self._sides[name]
                cost[:, wrong_side] = np.inf
            f, m = np.nonzero(cost <= self.prune * tol_sum)
            c = cost[f, m]
            room = max(budget - kept, 0)
            if len(c) > room:
                self.truncated_ = True
                best = np.argsort(c, kind="stable")[:room]
                f, m, c = f[best], m[best], c[best]
            kept += len(c)
            paths = np.column_stack([paths[f], m]).astype(np.int64)
            acc = c
            if not len(acc):
                break
        self.nodes_expanded_ += kept
        order = np.argsort(acc, kind="stable")[: self.k_best]
        return ChainLeaves(name, joints, paths[order], acc[order])

    # -- the additional constraints ---------------------------------------------------------
    def _best_combination(self, leaves: list[ChainLeaves]) -> list[int]:
        """Branch-and-bound: one leaf per chain, disjoint markers, left of left, least cost."""
        if any(not len(lv.costs) for lv in leaves):
            return [0 if len(lv.costs) else -1 for lv in leaves]
        masks = [[_bits(p) for p in lv.paths] for lv in leaves]
        floor = [float(lv.costs[0]) for lv in leaves]
        rest = [sum(floor[i:]) for i in range(len(leaves))] + [0.0]
        names = [lv.name for lv in leaves]
        partner = {}
        for left, right in self.skeleton.mirror_chains():
            partner[right] = names.index(left)
            partner[left] = names.index(right)
        best_cost = math.inf
        best: list[int] = [-1] * len(leaves)
        chosen: list[int] = []

        def side_ok(c: int, k: int) -> bool:
            name = names[c]
            if name not in partner or partner[name] >= c:
                return True
            d = self.side_joints
            other = leaves[partner[name]].paths[chosen[partner[name]], :d]
            mine = leaves[c].paths[k, :d]
            gap = (self._lateral[mine] - self._lateral[other]) * self._sides[name]
            return bool(np.all(gap > 0))

        def search(c: int, used: int, cost: float) -> None:
            nonlocal best_cost, best
            if c == len(leaves):
                if cost < best_cost:
                    best_cost, best = cost, list(chosen)
                return
            for k, leaf_cost in enumerate(leaves[c].costs):
                if cost + leaf_cost + rest[c + 1] >= best_cost:
                    break  # leaves are sorted: nothing cheaper follows
                if masks[c][k] & used or not side_ok(c, k):
                    continue
                chosen.append(k)
                search(c + 1, used | masks[c][k], cost + float(leaf_cost))
                chosen.pop()

        search(0, 0, 0.0)
        return best

    def _store(
        self,
        leaves: list[ChainLeaves],
        choice: list[int],
        markers: FloatArray,
        head_position: FloatArray,
    ) -> None:
        sk = self.skeleton
        self.marker_index_ = np.full(sk.n_joints, -1, dtype=np.int64)
        self.chain_costs_ = {}
        for lv, k in zip(leaves, choice, strict=True):
            if k < 0:
                self.chain_costs_[lv.name] = math.inf
                continue
            self.marker_index_[list(lv.joints)] = lv.paths[k]
            self.chain_costs_[lv.name] = float(lv.costs[k])
        self.cost_ = float(sum(self.chain_costs_.values()))
        self.success_ = bool(np.isfinite(self.cost_))
        self.positions_ = np.full((sk.n_joints, 3), np.nan)
        took = self.marker_index_ >= 0
        self.positions_[took] = markers[self.marker_index_[took]]
        self.positions_[sk.head] = head_position


def _bits(path: IntArray) -> int:
    out = 0
    for m in path:
        out |= 1 << int(m)
    return out
