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
  The first joint's side is a hard rule; a further joint on the wrong side costs
  ``side_penalty`` tolerances (with ``relative``), because real legs do cross (CMU 85);
* widths across chains (``widths``): the paper's 13 measurements include shoulder width and
  pelvic width, which parent-child lengths never use; the combination adds the relative error of
  the l/r shoulder and l/r pelvis marker distances, so a leg cannot take the other side's pelvis
  marker and an arm cannot start at a marker the width rules out;
* relative costs: each segment's error is divided by its tolerance, so 20 mm off a 127 mm
  foot weighs more than 20 mm off a 460 mm thigh (``relative``, default on with the
  constraints); the pruning bound is then ``prune`` x max(segments so far, 2) tolerances, so a
  chain whose head segment alone is far off (a nodding head) is not lost at the first level;
  and a marker distance shorter than the reference costs ``shrink_weight`` (0.5) of one as
  much longer: flexion and skin sliding shorten distances across a joint far more than anything
  lengthens them (measured on the real captures, 1st/99th percentile around the median:
  head-shoulder -38/+16 %, pelvis-knee -37/+8 %, shoulder-elbow -16/+2 %);
* joint ranges: the angle at a joint between its parent's and child's markers may not be below
  ``JOINT_ANGLE_LIMITS`` (flexion limits: elbow, knee, wrist, ankle), from distances only;
* soft direction cues in the head body's frame (``DIRECTION_CUES``): the toe marker lies
  forward of and below the ankle marker; a segment pointing against its cue costs up to
  ``cue_weight`` tolerances (soft: breaks near-ties such as ankle/toe swaps, where both
  assignments fit the lengths equally, without vetoing kneeling or lying poses).

With ``constraints=False`` (the paper's tree: absolute mm costs, none of the above) each chain
takes its own best leaf; mirrored chains then only check that their first marker is on their
side of the head (without that both arms would always take the same markers).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from service.tracking.anthropometry import (
    ESTIMATED_TOLERANCE,
    TOLERANCE,
    TOLERANCE_FLOOR,
    WIDE_TOLERANCE,
    Anthropometry,
    SegmentLengths,
)
from service.tracking.skeleton import Skeleton, head_frame
from service.tracking.som import pairwise_sq_distances

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Anatomical range of the angle (degrees) at a joint between its parent's and its child's
# markers, by joint name without the side prefix. Generous: skin markers are not joint centres.
JOINT_ANGLE_LIMITS: dict[str, tuple[float, float]] = {
    "elbow": (20.0, 180.0),
    "knee": (20.0, 180.0),
    "ankle": (40.0, 180.0),
    "wrist": (50.0, 180.0),
}

# Soft cues in the head body's frame (right, forward, up): a segment ending at this joint
# (without side prefix) should point along the vector; pointing against it costs up to
# ``cue_weight`` tolerances. The toe marker lies forward of and below the ankle marker in
# standing and walking (not always: kneeling, lying, a turned head — hence soft).
DIRECTION_CUES: dict[str, tuple[float, float, float]] = {"foot": (0.0, 1.0, -1.0)}


class ChainLeaves:
    """The best leaves of one chain: ``paths`` (k, d) marker indices, ``costs`` (k,) mm."""

    __slots__ = ("costs", "costs_mm", "joints", "name", "paths")

    def __init__(
        self,
        name: str,
        joints: tuple[int, ...],
        paths: IntArray,
        costs: FloatArray,
        costs_mm: FloatArray | None = None,
    ):
        self.name = name
        self.joints = joints
        self.paths = paths
        self.costs = costs
        self.costs_mm = costs if costs_mm is None else costs_mm


class TreeInitializer:
    """Paper 4.3 as an estimator: ``TreeInitializer(skeleton, lengths).fit(markers, pos, rot)``.

    Parameters: ``lengths`` reference segment lengths and tolerances (``anthropometry``);
    ``prune`` abandon a branch when its accumulated cost exceeds ``prune`` x the summed
    tolerances of its segments; ``node_budget`` maximum nodes kept over the whole tree;
    ``k_best`` leaves kept per chain for the combination; ``constraints``, ``side_joints``,
    ``relative``, ``angle_limits`` (default ``JOINT_ANGLE_LIMITS``), ``cue_weight`` see the
    module doc; ``widths`` joint pair -> (distance, tolerance) mm across chains (shoulder and
    pelvic width, see ``widths_from_anthropometry``), used by the combination.

    Learned: ``marker_index_`` (J,) int (-1 for the head / unassigned), ``positions_`` (J, 3) mm
    (NaN where unassigned), ``cost_`` total accumulated length error (mm, inf if a chain found
    no leaf), ``chain_costs_`` per chain (mm), ``combination_cost_`` the branch and bound's
    objective (chain costs, cues and width terms; in tolerances when ``relative``; NaN without
    constraints), ``nodes_expanded_`` nodes kept, ``nodes_evaluated_`` candidate nodes costed,
    ``truncated_`` True when the budget cut the tree, ``success_``.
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
        relative: bool | None = None,
        angle_limits: Mapping[str, tuple[float, float]] | None = None,
        widths: Mapping[tuple[str, str], tuple[float, float]] | None = None,
        cue_weight: float = 1.0,
        shrink_weight: float = 0.5,
        side_penalty: float = 2.0,
    ) -> None:
        self.side_penalty = side_penalty
        self.shrink_weight = shrink_weight
        self.widths = widths
        self.cue_weight = cue_weight
        self.skeleton = skeleton
        self.side_joints = side_joints
        self.lengths = lengths
        self.prune = prune
        self.node_budget = node_budget
        self.k_best = k_best
        self.constraints = constraints
        self.relative = relative
        self.angle_limits = angle_limits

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
        self._dist = dist
        right = head_frame(head_rotation, sk)[0]
        self._lateral = (markers - head_position) @ right
        self._sides = self._chain_sides()
        self._relative = self.constraints if self.relative is None else self.relative
        self._markers, self._head_pos = markers, head_position
        frame = head_frame(head_rotation, sk)  # rows: right, forward, up in room coordinates
        self._cues: dict[str, FloatArray] = {}
        if self.constraints:
            for joint, v in DIRECTION_CUES.items():
                d = np.asarray(v, np.float64) @ frame
                self._cues[joint] = d / np.linalg.norm(d)
        if self.angle_limits is not None:
            self._limits: Mapping[str, tuple[float, float]] | None = self.angle_limits
        else:
            self._limits = JOINT_ANGLE_LIMITS if self.constraints else None
        self.nodes_expanded_ = 0
        self.nodes_evaluated_ = 0
        self.truncated_ = False
        budget = self.node_budget
        leaves = []
        for name, joints in sk.chains.items():
            found = self._expand_chain(name, joints, dist, budget // len(sk.chains))
            leaves.append(found)
        self.combination_cost_ = math.nan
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
        markers = self._markers
        pos_in_chain = {j: k for k, j in enumerate(joints)}
        paths = np.zeros((1, 0), dtype=np.int64)
        acc = np.zeros(1)
        acc_mm = np.zeros(1)
        tol_sum = 0.0
        kept = 0
        relative = self._relative
        limits = self._limits
        for depth, j in enumerate(joints):
            length = float(self.lengths.by_child[j])
            tol = float(self.lengths.tolerance_by_child[j])
            tol_sum += 1.0 if relative else tol
            parent = int(sk.parents[j])
            if parent == sk.head:
                parent_marker = np.full(len(paths), n, dtype=np.int64)
            else:
                parent_marker = paths[:, pos_in_chain[parent]]
            signed = dist[parent_marker] - length  # (F, n)
            err_mm = np.abs(signed)
            if relative:
                # flexion shortens a marker distance across a joint far more than anything
                # lengthens it: a shortfall costs ``shrink_weight`` of an excess
                scaled = np.where(signed < 0, self.shrink_weight * err_mm, err_mm)
                cost = acc[:, None] + scaled / tol
            else:
                cost = acc[:, None] + err_mm
            cost_mm = acc_mm[:, None] + err_mm
            self.nodes_evaluated_ += cost.size
            cue = self._cues.get(_base(sk.joints[j])) if self._cues else None
            if cue is not None:
                pm = np.where(parent_marker == n, 0, parent_marker)
                pp = np.where((parent_marker == n)[:, None], self._head_pos, markers[pm])
                seg = markers[None, :, :] - pp[:, None, :]  # (F, n, 3)
                with np.errstate(divide="ignore", invalid="ignore"):
                    along = (seg @ cue) / dist[parent_marker]
                miss = np.maximum(0.0, -np.nan_to_num(along, nan=0.0))
                cost = cost + self.cue_weight * miss * (1.0 if relative else tol)
            if parent != sk.head and limits is not None:
                lo_hi = limits.get(_base(sk.joints[parent]))
                if lo_hi is not None:
                    grand = int(sk.parents[parent])
                    grand_marker = (
                        np.full(len(paths), n, dtype=np.int64)
                        if grand == sk.head
                        else paths[:, pos_in_chain[grand]]
                    )
                    cos = _cos_at(dist, grand_marker, parent_marker)
                    lo, hi = math.cos(math.radians(lo_hi[1])), math.cos(math.radians(lo_hi[0]))
                    cost[(cos < lo) | (cos > hi)] = np.inf
            if depth:
                cost[np.arange(len(paths))[:, None], paths] = np.inf  # no marker twice
            if depth == 0 and not self.constraints and name in self._sides:
                wrong_side = np.sign(self._lateral) != self._sides[name]
                cost[:, wrong_side] = np.inf
            # relative: a chain may spend its whole budget on one segment (the head-shoulder
            # distance swings most), so the bound never drops below two segments' worth
            bound = self.prune * (max(tol_sum, 2.0) if relative else tol_sum)
            f, m = np.nonzero(cost <= bound)
            c = cost[f, m]
            c_mm = cost_mm[f, m]
            room = max(budget - kept, 0)
            if len(c) > room:
                self.truncated_ = True
                best = np.argsort(c, kind="stable")[:room]
                f, m, c, c_mm = f[best], m[best], c[best], c_mm[best]
            kept += len(c)
            paths = np.column_stack([paths[f], m]).astype(np.int64)
            acc, acc_mm = c, c_mm
            if not len(acc):
                break
        self.nodes_expanded_ += kept
        order = np.argsort(acc, kind="stable")[: self.k_best]
        return ChainLeaves(name, joints, paths[order], acc[order], acc_mm[order])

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

        soft = math.isfinite(self.side_penalty) and self._relative

        def side_cost(c: int, k: int) -> float:
            """0 if on its side; inf if the first joint is not (or any, with a hard rule);
            else ``side_penalty`` per further joint on the wrong side of its twin."""
            name = names[c]
            if name not in partner or partner[name] >= c:
                return 0.0
            d = self.side_joints
            other = leaves[partner[name]].paths[chosen[partner[name]], :d]
            mine = leaves[c].paths[k, :d]
            wrong = (self._lateral[mine] - self._lateral[other]) * self._sides[name] <= 0
            if not wrong.any():
                return 0.0
            if wrong[0] or not soft:
                return math.inf
            return float(self.side_penalty * wrong.sum())

        pairs = self._pair_terms(leaves)
        relative = self._relative

        def pair_cost(c: int, k: int) -> float:
            total = 0.0
            for other, pos_other, pos_mine, length, tol in pairs[c]:
                a = int(leaves[other].paths[chosen[other], pos_other])
                b = int(leaves[c].paths[k, pos_mine])
                err = abs(float(self._dist[a, b]) - length)
                total += err / tol if relative else err
            return total

        def search(c: int, used: int, cost: float) -> None:
            nonlocal best_cost, best
            if c == len(leaves):
                if cost < best_cost:
                    best_cost, best = cost, list(chosen)
                return
            for k, leaf_cost in enumerate(leaves[c].costs):
                if cost + leaf_cost + rest[c + 1] >= best_cost:
                    break  # leaves are sorted: nothing cheaper follows
                if masks[c][k] & used:
                    continue
                extra = side_cost(c, k)
                if pairs[c] and math.isfinite(extra):
                    extra += pair_cost(c, k)
                if cost + leaf_cost + extra + rest[c + 1] >= best_cost:
                    continue
                chosen.append(k)
                search(c + 1, used | masks[c][k], cost + float(leaf_cost) + extra)
                chosen.pop()

        search(0, 0, 0.0)
        self.combination_cost_ = best_cost
        return best

    def _pair_terms(
        self, leaves: list[ChainLeaves]
    ) -> list[list[tuple[int, int, int, float, float]]]:
        """Per chain c: (other chain < c, joint position there, position in c, length, tol)."""
        sk = self.skeleton
        out: list[list[tuple[int, int, int, float, float]]] = [[] for _ in leaves]
        where = {j: (c, k) for c, lv in enumerate(leaves) for k, j in enumerate(lv.joints)}
        for (a_name, b_name), (length, tol) in (self.widths or {}).items():
            if a_name not in sk.joints or b_name not in sk.joints:
                continue
            ca, ka = where[sk.index(a_name)]
            cb, kb = where[sk.index(b_name)]
            if ca == cb:
                continue
            if ca > cb:
                ca, ka, cb, kb = cb, kb, ca, ka
            out[cb].append((ca, ka, kb, float(length), float(tol)))
        return out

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
            self.chain_costs_[lv.name] = float(lv.costs_mm[k])
        self.cost_ = float(sum(self.chain_costs_.values()))
        self.success_ = bool(np.isfinite(self.cost_))
        self.positions_ = np.full((sk.n_joints, 3), np.nan)
        took = self.marker_index_ >= 0
        self.positions_[took] = markers[self.marker_index_[took]]
        self.positions_[sk.head] = head_position


WIDTH_PAIRS: tuple[tuple[str, str], ...] = (("l_shoulder", "r_shoulder"), ("l_pelvis", "r_pelvis"))


def widths_from_anthropometry(
    anthropometry: Anthropometry, *, estimated: bool = False
) -> dict[tuple[str, str], tuple[float, float]]:
    """Cross-chain distances (mm, tolerance mm) from the paper's shoulder and pelvic widths.

    The 13 measurements include both widths, which parent-child lengths never use: the two
    shoulder markers and the two pelvis markers must lie about that far apart.
    """
    a = anthropometry
    return with_width_tolerances(
        dict(zip(WIDTH_PAIRS, (a.shoulder_width, a.pelvic_width), strict=True)),
        estimated=estimated,
    )


def with_width_tolerances(
    widths: Mapping[tuple[str, str], float], *, estimated: bool = False
) -> dict[tuple[str, str], tuple[float, float]]:
    """Widths (mm) by joint pair -> (width, tolerance) mm, as ``anthropometry.with_tolerances``.

    Shoulders move (shrugging, reaching: ±15 %), pelvis markers sit on bone (±5 %), both + 15 mm;
    ``estimated`` widens both to at least ±15 %.
    """
    out = {}
    for pair, width in widths.items():
        rel = WIDE_TOLERANCE if "shoulder" in pair[0] else TOLERANCE
        rel = max(rel, ESTIMATED_TOLERANCE) if estimated else rel
        out[pair] = (float(width), rel * float(width) + TOLERANCE_FLOOR)
    return out


def _base(name: str) -> str:
    return name[2:] if name[:2] in ("l_", "r_") else name


def _cos_at(dist: FloatArray, outer: IntArray, middle: IntArray) -> FloatArray:
    """(F, n) cosine of the angle at marker ``middle[f]`` between ``outer[f]`` and each marker.

    From distances alone (law of cosines); ``dist`` is (n + 1, n) with the head as row n.
    """
    a = dist[outer, middle][:, None]  # (F, 1) outer-middle
    b = dist[middle]  # (F, n) middle-candidate
    c = dist[outer]  # (F, n) outer-candidate
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = (a * a + b * b - c * c) / (2.0 * a * b)
    return np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)  # straight limbs round below -1


def _bits(path: IntArray) -> int:
    out = 0
    for m in path:
        out |= 1 << int(m)
    return out
