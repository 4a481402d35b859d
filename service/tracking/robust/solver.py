"""One subject's exact labeling, and the partition of one marker pool among several subjects.

The tree DP (:mod:`.chains`) and the torso enumeration (:mod:`.torso`) give the exact minimum
of the labeling cost *if* no marker is used twice. A marker used by two joints is rare (gates are
small while tracking) and is resolved exactly by branching: in any valid labeling at least one
of the two joints does not hold that marker, so the optimum is the better of the two problems
with the marker forbidden for one joint or the other (recursively, to a small depth, then a
greedy fallback). Several people are several trees over one pool; a marker claimed by two
subjects is resolved the same way, one subject against the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.chains import backtrack, direction_cost, pair_cost, subtree_costs
from service.tracking.robust.topology import Topology
from service.tracking.robust.torso import (
    _cross_matrices,
    best_torso,
    chirality_cost,
    cross_x,
    enumerate_x,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

MAX_BRANCH_DEPTH = 3
GREEDY_ROUNDS = 3


@dataclass(slots=True)  # not frozen: its __init__ would cost 2 us a frame
class Problem:
    """One subject's labeling problem.

    cidx : (J, K1) marker index per slot (-1: virtual / unused); cpos : (J, K1, 3) mm;
    csig : (J, K1) mm; unary : (J, K1) (+inf: unusable). Row 0 slot 0 is the head.
    bone_len, bone_sig : (J,) mm (bone to parent); pair_len, pair_sig : (P,) mm (torso pairs)
    axis : (3,) the head's right axis in room coordinates (unit)
    bone_dir : (J, 3) expected unit direction of each bone (child - parent), room coordinates
    dir_weight : weight of the bone-direction term (0: none; only the state-free solve uses it)
    dangle : cost of a bone or torso pair with exactly one end "not seen" (see :mod:`.chains`)
    """

    cidx: IntArray
    cpos: FloatArray
    csig: FloatArray
    unary: FloatArray
    bone_len: FloatArray
    bone_sig: FloatArray
    pair_len: FloatArray
    pair_sig: FloatArray
    axis: FloatArray
    bone_dir: FloatArray
    dir_weight: float = 0.0
    dangle: float = 0.0

    def with_unary(self, unary: FloatArray) -> Problem:
        """The same problem with other unary costs (``dataclasses.replace`` without its
        per-call field introspection: this runs for every branch of the exact solve)."""
        return Problem(self.cidx, self.cpos, self.csig, unary, self.bone_len, self.bone_sig,
                       self.pair_len, self.pair_sig, self.axis, self.bone_dir, self.dir_weight,
                       self.dangle)  # fmt: skip


@numba.njit(cache=True)
def solve_tree(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
) -> tuple[IntArray, float]:
    """Min-sum labeling ignoring marker exclusivity across limbs: (J,) slots and the cost."""
    nj, k1 = unary.shape
    g, arg = subtree_costs(order, child_start, child_list, cpos, csig, unary, bone_len,
                           bone_sig, bone_dir, dir_weight, dangle, cap)  # fmt: skip
    slots = np.full(nj, -1, np.int64)
    slots[0] = 0
    total = 0.0
    if torso.shape[0] > 0:
        best, total = best_torso(torso, g, cidx, cpos, csig, bone_len, bone_sig, bone_dir,
                                 dir_weight, pair_a, pair_b,
                                 pair_len, pair_sig, chir_left, chir_right, axis, chir_weight,
                                 dangle, cap)  # fmt: skip
        for t in range(torso.shape[0]):
            slots[torso[t]] = best[t]
    for f in range(free_roots.shape[0]):
        j = free_roots[f]
        bc = np.inf
        for a in range(k1):
            if np.isfinite(g[j, a]):
                c = g[j, a] + pair_cost(cpos[j, a], csig[j, a], cpos[0, 0], csig[0, 0],
                                        bone_len[j], bone_sig[j], cap)  # fmt: skip
                if a == 0:
                    c += dangle
                if c < bc:
                    bc = c
                    slots[j] = a
        total += bc
    backtrack(order, child_start, child_list, arg, slots)
    return slots, total


@numba.njit(cache=True)
def labeling_cost(
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    pos: FloatArray,
    sig: FloatArray,
    seen: NDArray[np.bool_],
    bone_len: FloatArray,
    bone_sig: FloatArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    cap: float,
) -> FloatArray:
    """(J,) structural cost per joint of a given labeling (bones to parent, torso pairs, split
    between the two ends): how well the measured joints fit the skeleton. pos (J, 3) mm.

    Unlike the tracking cost this is state-free: a bone or pair with one end unseen costs a fixed
    half cap (a marker hanging off unseen joints is weakly explained), none with both unseen.
    """
    nj = parents.shape[0]
    out = np.zeros(nj)
    dangling = 0.5 * cap
    for j in range(1, nj):
        p = parents[j]
        if seen[j] != seen[p]:
            c = dangling
            out[j] += 0.5 * c if p > 0 else c
            if p > 0:
                out[p] += 0.5 * c
        elif seen[j]:
            c = pair_cost(pos[j], sig[j], pos[p], sig[p], bone_len[j], bone_sig[j], cap)
            out[j] += 0.5 * c if p > 0 else c
            if p > 0:
                out[p] += 0.5 * c
    for q in range(pair_a.shape[0]):
        i = pair_a[q]
        k = pair_b[q]
        if seen[i] != seen[k]:
            out[i] += 0.5 * dangling
            out[k] += 0.5 * dangling
        elif seen[i]:
            c = pair_cost(pos[i], sig[i], pos[k], sig[k], pair_len[q], pair_sig[q], cap)
            for r in range(chir_left.shape[0]):
                if chir_left[r] == i and chir_right[r] == k:
                    c += chirality_cost(pos[i], pos[k], axis, pair_len[q], chir_weight)
                if chir_left[r] == k and chir_right[r] == i:
                    c += chirality_cost(pos[k], pos[i], axis, pair_len[q], chir_weight)
            out[i] += 0.5 * c
            out[k] += 0.5 * c
    return out


@numba.njit(cache=True)
def slots_cost(
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    slots: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
) -> float:
    """The cost :func:`solve_tree` minimizes, of one given labeling (J,) slots."""
    nj = parents.shape[0]
    c = 0.0
    for j in range(1, nj):
        a = slots[j]
        c += unary[j, a]
        p = parents[j]
        b = slots[p]
        if a != 0 or b != 0 or p == 0:
            c += pair_cost(cpos[j, a], csig[j, a], cpos[p, b], csig[p, b], bone_len[j],
                           bone_sig[j], cap)  # fmt: skip
            if dir_weight > 0.0 and a != 0 and (b != 0 or p == 0):
                c += direction_cost(cpos[j, a], cpos[p, b], bone_dir[j], dir_weight)
            if (a == 0) != (b == 0 and p != 0):
                c += dangle
    for q in range(pair_a.shape[0]):
        i = pair_a[q]
        k = pair_b[q]
        a = slots[i]
        b = slots[k]
        if a == 0 and b == 0:
            continue
        if a > 0 and b > 0 and cidx[i, a] >= 0 and cidx[i, a] == cidx[k, b]:
            return np.inf
        c += pair_cost(cpos[i, a], csig[i, a], cpos[k, b], csig[k, b], pair_len[q], pair_sig[q],
                       cap)  # fmt: skip
        if (a == 0) != (b == 0):
            c += dangle
        for r in range(chir_left.shape[0]):
            if chir_left[r] == i and chir_right[r] == k:
                c += chirality_cost(cpos[i, a], cpos[k, b], axis, pair_len[q], chir_weight)
            if chir_left[r] == k and chir_right[r] == i:
                c += chirality_cost(cpos[k, b], cpos[i, a], axis, pair_len[q], chir_weight)
    return c


def evaluate(
    topo: Topology, prob: Problem, slots: IntArray, chir_weight: float, cap: float
) -> float:
    """The labeling cost of ``slots`` (J,) under ``prob``."""
    return float(
        slots_cost(
            topo.parents,
            topo.pair_a,
            topo.pair_b,
            topo.chir_left,
            topo.chir_right,
            slots,
            prob.cidx,
            prob.cpos,
            prob.csig,
            prob.unary,
            prob.bone_len,
            prob.bone_sig,
            prob.bone_dir,
            prob.dir_weight,
            prob.pair_len,
            prob.pair_sig,
            prob.axis,
            chir_weight,
            prob.dangle,
            cap,
        )
    )


def assigned_markers(prob: Problem, slots: IntArray) -> IntArray:
    """(J,) marker index per joint for ``slots`` (-1: not seen)."""
    out = np.empty(slots.shape[0], np.int64)
    _held_into(prob.cidx, slots, out)
    return out


def slots_of(prob: Problem, midx: IntArray) -> IntArray:
    """(J,) the slot of each joint's marker in ``midx`` (J,) among its candidates in ``prob``,
    the inverse of :func:`assigned_markers`: 0 ("not seen") for a joint without a marker and
    for the head, -1 for a marker that is not among its joint's candidates."""
    out = np.zeros(midx.shape[0], np.int64)
    for j in np.flatnonzero(midx >= 0).tolist():
        if j == 0:
            continue
        hit = np.flatnonzero(prob.cidx[j, 1:] == midx[j])
        out[j] = int(hit[0]) + 1 if hit.shape[0] else -1
    return out


@numba.njit(cache=True)
def claim_markers(cidx: IntArray, slots: IntArray, owned: IntArray, subject: int) -> IntArray:
    """(J,) marker index per joint of ``subject`` (-1: not seen), markers already ``owned``
    (n,) by another subject dropped (an unresolved cross-subject conflict: the first wins);
    the rest become the subject's in ``owned`` (in place)."""
    nj = slots.shape[0]
    out = np.empty(nj, np.int64)
    for j in range(nj):
        m = cidx[j, slots[j]]
        if m >= 0 and owned[m] >= 0:
            m = -1
        elif m >= 0:
            owned[m] = subject
        out[j] = m
    return out


@numba.njit(cache=True)
def available_to(valid: BoolArray, owned: IntArray, subject: int) -> BoolArray:
    """(n,) the ``valid`` markers no subject but ``subject`` holds in ``owned``
    (:func:`claim_markers`): ``valid & ~((owned >= 0) & (owned != subject))`` in one pass."""
    out = np.empty(valid.shape[0], np.bool_)
    for i in range(valid.shape[0]):
        out[i] = valid[i] and (owned[i] < 0 or owned[i] == subject)
    return out


@numba.njit(cache=True)
def _held_into(cidx: IntArray, slots: IntArray, out: IntArray) -> None:
    """(J,) marker index per joint for ``slots`` into ``out`` (:func:`assigned_markers`)."""
    for j in range(slots.shape[0]):
        out[j] = cidx[j, slots[j]]


@numba.njit(cache=True)
def _first_conflict(held: IntArray) -> tuple[int, int, int]:
    """The first marker (subject by subject, joint by joint) of ``held`` (S, J) that an
    earlier subject holds too: (that subject, this subject, marker), else (-1, -1, -1)."""
    ns, nj = held.shape
    for s in range(ns):
        for j in range(nj):
            m = held[s, j]
            if m < 0:
                continue
            for r in range(s):
                for k in range(nj):
                    if held[r, k] == m:
                        return r, s, m
    return -1, -1, -1


@numba.njit(cache=True)
def _duplicate_pair(cidx: IntArray, slots: IntArray) -> tuple[int, int]:
    """The first two joints (j < k) whose slots hold the same marker, else (-1, -1)."""
    nj = slots.shape[0]
    for k in range(nj):
        m = cidx[k, slots[k]]
        if m < 0:
            continue
        for j in range(k):
            if cidx[j, slots[j]] == m:
                return j, k
    return -1, -1


def solve_exclusive(
    topo: Topology, prob: Problem, chir_weight: float, cap: float, depth: int = MAX_BRANCH_DEPTH
) -> tuple[IntArray, float]:
    """The best labeling in which no marker holds two joints: (J,) slots and its cost.

    Exact by branching up to ``depth`` duplicates deep, then greedy (every duplicated marker
    stays with the joint whose unary likes it most, for at most ``GREEDY_ROUNDS`` re-solves,
    then the remaining duplicates are dropped to "not seen"). One compiled call; the pair costs
    are tabulated once for all re-solves (:func:`edge_tables`).
    """
    sol: tuple[IntArray, float] = _exclusive(
        topo.order, topo.child_start, topo.child_list, topo.torso, topo.free_roots,
        topo.parents, topo.pair_a, topo.pair_b, topo.chir_left, topo.chir_right,
        prob.cidx, prob.cpos, prob.csig, prob.unary, prob.bone_len, prob.bone_sig,
        prob.bone_dir, prob.dir_weight, prob.pair_len, prob.pair_sig, prob.axis, chir_weight,
        prob.dangle, cap, depth,
    )  # fmt: skip
    return sol


@numba.njit(cache=True)
def _keep_best_holders(
    cidx: IntArray, unary: FloatArray, slots: IntArray, out_unary: FloatArray
) -> bool:
    """Every marker held by several joints stays with the holder whose unary likes it most
    (first such joint on ties): the others' slot becomes +inf in ``out_unary``. Returns
    whether any marker was held twice."""
    nj = slots.shape[0]
    clash = False
    for j in range(nj):
        m = cidx[j, slots[j]]
        if m < 0:
            continue
        best = j
        shared = False
        for k in range(nj):
            if k != j and cidx[k, slots[k]] == m:
                shared = True
                if unary[k, slots[k]] < unary[best, slots[best]] or (
                    unary[k, slots[k]] == unary[best, slots[best]] and k < best
                ):
                    best = k
        if shared:
            clash = True
            if best != j:
                out_unary[j, slots[j]] = np.inf
    return clash


@numba.njit(cache=True)
def _drop_duplicates(cidx: IntArray, slots: IntArray) -> IntArray:
    """``slots`` with every joint whose marker an earlier joint holds set to "not seen"."""
    out = slots.copy()
    for j in range(slots.shape[0]):
        m = cidx[j, slots[j]]
        if m < 0:
            continue
        for k in range(j):
            if cidx[k, slots[k]] == m:
                out[j] = 0
                break
    return out


def forbid_marker(prob: Problem, marker: int) -> Problem:
    """The same problem with ``marker`` unusable by every joint."""
    unary = np.where(prob.cidx == marker, np.inf, prob.unary)
    return prob.with_unary(unary)


# -- the same solve with the marker-pair costs computed once per problem ------------------------
#
# Branching and the greedy rounds re-solve a problem whose unary costs only grow (+inf for a
# forbidden slot): every bone, head and torso-pair cost stays the same. They are tabulated once
# (for the slots usable in the original problem) and every re-solve adds them in the same order
# as :func:`solve_tree`, so the result is the same to the bit.


@numba.njit(cache=True)
def edge_tables(
    parents: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    cap: float,
) -> tuple[FloatArray, FloatArray]:
    """(J, K1, K1) bone cost and direction cost of child ``k`` in slot ``b`` under its parent in
    slot ``a`` (``[k, a, b]``; a head child's parent is the head, slot 0). Unusable: +inf."""
    nj, k1 = unary.shape
    pc = np.full((nj, k1, k1), np.inf)
    dc = np.zeros((nj, k1, k1))
    for k in range(1, nj):
        j = parents[k]
        for a in range(k1 if j != 0 else 1):
            if not np.isfinite(unary[j, a]):
                continue
            for b in range(k1):
                if not np.isfinite(unary[k, b]):
                    continue
                pc[k, a, b] = pair_cost(cpos[k, b], csig[k, b], cpos[j, a], csig[j, a],
                                        bone_len[k], bone_sig[k], cap)  # fmt: skip
                if dir_weight > 0.0 and b != 0 and (a != 0 or j == 0):
                    dc[k, a, b] = direction_cost(cpos[k, b], cpos[j, a], bone_dir[k], dir_weight)
    return pc, dc


@numba.njit(cache=True)
def _dp_rows(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    unary: FloatArray,
    pc: FloatArray,
    dc: FloatArray,
    dir_weight: float,
    dangle: float,
    g: FloatArray,
    arg: IntArray,
    dirty: BoolArray,
) -> None:
    """The limb DP of :func:`chains.subtree_costs` on tabulated pair costs, in place, for the
    ``dirty`` joints only (leaves first): the other rows of ``g``/``arg`` are kept, exact where
    neither the joint's unaries nor any of its descendants' changed."""
    nj, k1 = unary.shape
    for r in range(nj - 1, 0, -1):
        j = order[r]
        if not dirty[j]:
            continue
        for a in range(k1):
            g[j, a] = unary[j, a]
        for ci in range(child_start[j], child_start[j + 1]):
            k = child_list[ci]
            for a in range(k1):
                arg[k, a] = 0
            for a in range(k1):
                if not np.isfinite(g[j, a]):
                    continue
                best = np.inf
                bb = 0
                for b in range(k1):
                    if not np.isfinite(g[k, b]):
                        continue
                    c = g[k, b]
                    if a != 0 or b != 0:
                        c += pc[k, a, b]
                        if dir_weight > 0.0 and a != 0 and b != 0:
                            c += dc[k, a, b]
                        if (a == 0) != (b == 0):
                            c += dangle
                    if c < best:
                        best = c
                        bb = b
                g[j, a] += best
                arg[k, a] = bb


@numba.njit(cache=True)
def _root_and_backtrack(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    g: FloatArray,
    arg: IntArray,
    pc: FloatArray,
    dc: FloatArray,
    x: FloatArray,
    dir_weight: float,
    dangle: float,
) -> tuple[IntArray, float]:
    """The torso enumeration, the free roots and the backtrack of :func:`solve_tree`."""
    nj, k1 = g.shape
    slots = np.full(nj, -1, np.int64)
    slots[0] = 0
    total = 0.0
    nt = torso.shape[0]
    if nt > 0:
        h = np.full((nt, k1), np.inf)
        for t in range(nt):
            j = torso[t]
            for a in range(k1):
                if np.isfinite(g[j, a]):
                    h[t, a] = g[j, a] + pc[j, 0, a]
                    if dir_weight > 0.0 and a != 0:
                        h[t, a] += dc[j, 0, a]
                    if a == 0:
                        h[t, a] += dangle
        best_slots, total = enumerate_x(h, x, nt, k1)
        for t in range(nt):
            slots[torso[t]] = best_slots[t]
    for f in range(free_roots.shape[0]):
        j = free_roots[f]
        bc = np.inf
        for a in range(k1):
            if np.isfinite(g[j, a]):
                c = g[j, a] + pc[j, 0, a]
                if a == 0:
                    c += dangle
                if c < bc:
                    bc = c
                    slots[j] = a
        total += bc
    backtrack(order, child_start, child_list, arg, slots)
    return slots, total


@numba.njit(cache=True)
def _resolve(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    unary: FloatArray,
    pc: FloatArray,
    dc: FloatArray,
    x: FloatArray,
    dir_weight: float,
    dangle: float,
    g0: FloatArray,
    arg0: IntArray,
    dirty: BoolArray,
) -> tuple[IntArray, float, FloatArray, IntArray]:
    """:func:`solve_tree` on tabulated pair costs, re-using the DP rows ``g0``/``arg0`` of a
    solve that differed only at the ``dirty`` joints (all dirty: a solve from scratch)."""
    g = g0.copy()
    arg = arg0.copy()
    _dp_rows(order, child_start, child_list, unary, pc, dc, dir_weight, dangle, g, arg, dirty)
    slots, total = _root_and_backtrack(order, child_start, child_list, torso, free_roots, g,
                                       arg, pc, dc, x, dir_weight, dangle)  # fmt: skip
    return slots, total, g, arg


@numba.njit(cache=True)
def _dirty_path(parents: IntArray, joint: int, dirty: BoolArray) -> None:
    """Mark ``joint`` and its ancestors (their subtree costs change with it)."""
    while joint > 0 and not dirty[joint]:
        dirty[joint] = True
        joint = parents[joint]


@numba.njit(cache=True)
def _greedy_tab(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    pc: FloatArray,
    dc: FloatArray,
    x: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
    slots: IntArray,
    g: FloatArray,
    arg: IntArray,
) -> tuple[IntArray, float]:
    """The greedy duplicate resolution of :func:`solve_exclusive` (``depth`` exhausted)."""
    cost = np.inf
    cur = unary
    nj, k1 = unary.shape
    for _ in range(GREEDY_ROUNDS):
        u = cur.copy()
        if not _keep_best_holders(cidx, cur, slots, u):
            return slots, cost
        dirty = np.zeros(nj, np.bool_)
        for j in range(1, nj):
            for a in range(k1):
                if u[j, a] != cur[j, a]:
                    _dirty_path(parents, j, dirty)
                    break
        cur = u
        slots, cost, g, arg = _resolve(order, child_start, child_list, torso, free_roots, cur,
                                       pc, dc, x, dir_weight, dangle, g, arg, dirty)  # fmt: skip
    slots = _drop_duplicates(cidx, slots)
    cost = slots_cost(parents, pair_a, pair_b, chir_left, chir_right, slots, cidx, cpos, csig,
                      cur, bone_len, bone_sig, bone_dir, dir_weight, pair_len, pair_sig, axis,
                      chir_weight, dangle, cap)  # fmt: skip
    return slots, cost


@numba.njit(cache=True)
def _branch(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    pc: FloatArray,
    dc: FloatArray,
    x: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
    depth: int,
    bound: float,
    g0: FloatArray,
    arg0: IntArray,
    dirty: BoolArray,
) -> tuple[IntArray, float]:
    """:func:`solve_exclusive` below its entry: solve, then branch on the first duplicate.

    ``g0``/``arg0``: the DP rows of the parent problem, which differs at the ``dirty`` joints.
    ``bound`` is the cost of a labeling found earlier in the search. A branch whose relaxed
    optimum (marker exclusivity ignored: a lower bound of everything found inside it) exceeds
    it clearly (by more than rounding) is not explored: none of its labelings could win, as
    the earlier one is kept on ties, so the result is the full search's. Returns +inf then.
    """
    slots, cost, g, arg = _resolve(order, child_start, child_list, torso, free_roots, unary, pc,
                                   dc, x, dir_weight, dangle, g0, arg0, dirty)  # fmt: skip
    if cost > bound + 1e-9 * (1.0 + abs(bound)):
        return slots, np.inf
    j, k = _duplicate_pair(cidx, slots)
    if j < 0:
        return slots, cost
    if depth <= 0:
        return _greedy_tab(order, child_start, child_list, torso, free_roots, parents, pair_a,
                           pair_b, chir_left, chir_right, cidx, cpos, csig, unary, pc, dc, x,
                           bone_len, bone_sig, bone_dir, dir_weight, pair_len, pair_sig, axis,
                           chir_weight, dangle, cap, slots, g, arg)  # fmt: skip
    # In any valid labeling j or k does not hold the shared marker: the better of the two.
    best_slots = slots
    best_cost = np.inf
    nj = unary.shape[0]
    for r in range(2):
        joint = j if r == 0 else k
        u = unary.copy()
        u[joint, slots[joint]] = np.inf
        path = np.zeros(nj, np.bool_)
        _dirty_path(parents, joint, path)
        s, c = _branch(order, child_start, child_list, torso, free_roots, parents, pair_a,
                       pair_b, chir_left, chir_right, cidx, cpos, csig, u, pc, dc, x, bone_len,
                       bone_sig, bone_dir, dir_weight, pair_len, pair_sig, axis, chir_weight,
                       dangle, cap, depth - 1, min(bound, best_cost), g, arg,
                       path)  # fmt: skip
        if r == 0 or c < best_cost:
            best_slots, best_cost = s, c
    return best_slots, best_cost


@numba.njit(cache=True)
def _exclusive(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    torso: IntArray,
    free_roots: IntArray,
    parents: IntArray,
    pair_a: IntArray,
    pair_b: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
    depth: int,
) -> tuple[IntArray, float]:
    pc, dc = edge_tables(parents, cidx, cpos, csig, unary, bone_len, bone_sig, bone_dir,
                         dir_weight, cap)  # fmt: skip
    cross, la, lb = _cross_matrices(torso, cidx, cpos, csig, pair_a, pair_b, pair_len, pair_sig,
                                    chir_left, chir_right, axis, chir_weight, dangle,
                                    cap, unary)  # fmt: skip
    nj, k1 = unary.shape
    x = cross_x(cross, la, lb, k1)
    g = np.full((nj, k1), np.inf)
    arg = np.zeros((nj, k1), np.int64)
    return _branch(order, child_start, child_list, torso, free_roots, parents, pair_a, pair_b,
                   chir_left, chir_right, cidx, cpos, csig, unary, pc, dc, x, bone_len,
                   bone_sig, bone_dir, dir_weight, pair_len, pair_sig, axis, chir_weight,
                   dangle, cap, depth, np.inf, g, arg, np.ones(nj, np.bool_))  # fmt: skip


def solve_subjects(
    topo: Topology,
    problems: list[Problem],
    chir_weight: float,
    cap: float,
    depth: list[int] | None = None,
) -> list[IntArray]:
    """Slots per subject with every marker held by at most one joint of one subject.

    depth : branching depth per subject (:func:`solve_exclusive`); default exact-ish for all
    """
    depth = depth or [MAX_BRANCH_DEPTH] * len(problems)
    sols = [
        solve_exclusive(topo, p, chir_weight, cap, d) for p, d in zip(problems, depth, strict=True)
    ]
    probs = list(problems)
    for _ in range(4 * len(problems) if len(problems) > 1 else 0):  # one subject: no conflict
        held = np.empty((len(sols), probs[0].cidx.shape[0]), np.int64)
        for s, (sl, _) in enumerate(sols):  # np.stack of fancy-indexed rows: 3x the time
            _held_into(probs[s].cidx, sl, held[s])
        s1, s2, m = (int(v) for v in _first_conflict(held))
        if s1 < 0:
            break
        p1, p2 = forbid_marker(probs[s1], m), forbid_marker(probs[s2], m)
        a1 = solve_exclusive(topo, p1, chir_weight, cap, depth[s1])
        a2 = solve_exclusive(topo, p2, chir_weight, cap, depth[s2])
        # Keep the cheaper total: s1 without m (s2 keeps it) or s2 without m.
        if a1[1] + sols[s2][1] <= sols[s1][1] + a2[1]:
            probs[s1], sols[s1] = p1, a1
        else:
            probs[s2], sols[s2] = p2, a2
    return [s for s, _ in sols]
