"""The compiled kernels against plain reference loops, and properties of the assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.tracking.robust.candidates import select_candidates
from service.tracking.robust.chains import pair_cost
from service.tracking.robust.solver import Problem, assigned_markers, solve_exclusive, solve_tree
from service.tracking.robust.topology import build_topology
from service.tracking.skeleton import parse_skeleton

SMALL = """
name = "small"
[[joints]]
name = "head"
parent = ""
tpose = [0.5, 1.0]
[[joints]]
name = "l_shoulder"
parent = "head"
tpose = [0.4, 0.8]
[[joints]]
name = "l_elbow"
parent = "l_shoulder"
tpose = [0.3, 0.8]
[[joints]]
name = "r_shoulder"
parent = "head"
tpose = [0.6, 0.8]
[[joints]]
name = "r_elbow"
parent = "r_shoulder"
tpose = [0.7, 0.8]
"""
CAP = 4.5
CHIR = 4.5
DANGLE = 1.5


def _problem(rng: np.random.Generator, n_markers: int, k: int):
    skel = parse_skeleton(SMALL)
    topo = build_topology(skel)
    nj = skel.n_joints
    markers = rng.normal(0, 300, (n_markers, 3))
    pred = rng.normal(0, 300, (nj, 3))
    sig = rng.uniform(20, 200, nj)
    cidx, cpos, csig, unary = select_candidates(
        markers, np.arange(n_markers), np.ones(n_markers, np.bool_), pred, sig,
        np.full(nj, 1e9), np.full(nj, -1), np.full(nj, 6.0), np.zeros(nj), CAP, 1.5, k,
    )  # fmt: skip
    cidx[0, :] = -1
    cpos[0, 0] = 0.0
    csig[0, 0] = 2.0
    unary[0, :] = np.inf
    unary[0, 0] = 0.0
    prob = Problem(
        cidx, cpos, csig, unary,
        bone_len=rng.uniform(100, 400, nj), bone_sig=rng.uniform(10, 50, nj),
        pair_len=np.array([300.0]), pair_sig=np.array([30.0]), axis=np.array([1.0, 0, 0]),
        bone_dir=np.zeros((nj, 3)), dangle=DANGLE,
    )  # fmt: skip
    return topo, prob, markers


def _total(topo, prob, slots) -> float:
    """Plain-Python cost of a labeling (the reference for the compiled DP)."""
    from service.tracking.robust.torso import chirality_cost

    c = sum(prob.unary[j, slots[j]] for j in range(1, topo.n_joints))
    for j in range(1, topo.n_joints):
        p = topo.parents[j]
        a, b = slots[j], slots[p]
        if a != 0 or b != 0 or p == 0:
            c += pair_cost(prob.cpos[j, a], prob.csig[j, a], prob.cpos[p, b], prob.csig[p, b],
                           prob.bone_len[j], prob.bone_sig[j], CAP)  # fmt: skip
            if (a == 0) != (b == 0 and p != 0):
                c += DANGLE
    for q, (i, k) in enumerate(zip(topo.pair_a, topo.pair_b, strict=True)):
        a, b = slots[i], slots[k]
        if a == 0 and b == 0:
            continue
        if a > 0 and b > 0 and prob.cidx[i, a] == prob.cidx[k, b]:
            return np.inf
        c += pair_cost(prob.cpos[i, a], prob.csig[i, a], prob.cpos[k, b], prob.csig[k, b],
                       prob.pair_len[q], prob.pair_sig[q], CAP)  # fmt: skip
        c += chirality_cost(prob.cpos[i, a], prob.cpos[k, b], prob.axis, prob.pair_len[q], CHIR)
        if (a == 0) != (b == 0):
            c += DANGLE
    return float(c)


def _solve(topo, prob):
    return solve_tree(
        topo.order, topo.child_start, topo.child_list, topo.torso, topo.free_roots,
        topo.pair_a, topo.pair_b, topo.chir_left, topo.chir_right, prob.cidx, prob.cpos,
        prob.csig, prob.unary, prob.bone_len, prob.bone_sig, prob.bone_dir, 0.0, prob.pair_len,
        prob.pair_sig, prob.axis, CHIR, DANGLE, CAP,
    )  # fmt: skip


@pytest.mark.parametrize("seed", range(12))
def test_tree_dp_is_the_exact_minimum_of_brute_force(seed: int) -> None:
    topo, prob, _ = _problem(np.random.default_rng(seed), n_markers=5, k=3)
    slots, cost = _solve(topo, prob)
    k1 = prob.unary.shape[1]
    best = np.inf
    for combo in itertools.product(range(k1), repeat=topo.n_joints - 1):
        s = np.array((0, *combo))
        if not np.all(np.isfinite(prob.unary[np.arange(topo.n_joints), s])):
            continue
        best = min(best, _total(topo, prob, s))
    assert cost == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert _total(topo, prob, slots) == pytest.approx(cost, rel=1e-9, abs=1e-9)


def test_select_candidates_matches_a_plain_loop() -> None:
    rng = np.random.default_rng(3)
    markers = rng.normal(0, 200, (9, 3))
    ids = np.arange(100, 109)
    pred = rng.normal(0, 200, (4, 3))
    sig = np.array([30.0, 60.0, 90.0, 120.0])
    gate = np.array([150.0, 250.0, 300.0, 400.0])
    last = np.array([-1, 104, -1, 101])
    cidx, _, _, unary = select_candidates(
        markers,
        ids,
        np.ones(9, np.bool_),
        pred,
        sig,
        gate,
        last,
        np.full(4, 6.0),
        np.zeros(4),
        CAP,
        1.5,
        3,
    )
    for j in range(4):
        d = np.linalg.norm(markers - pred[j], axis=1)
        same = ids == last[j]
        inside = [i for i in range(9) if d[i] <= gate[j] * (2 if same[i] else 1)]
        inside.sort(key=lambda i: (not same[i], d[i]))
        want = inside[:3]
        got = [int(i) for i in cidx[j, 1:] if i >= 0]
        assert got == want
        for slot, i in enumerate(got, start=1):
            u = min(0.5 * (d[i] / sig[j]) ** 2, CAP) - (1.5 if same[i] else 0.0)
            assert unary[j, slot] == pytest.approx(u)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 8))
def test_no_marker_is_given_to_two_joints(seed: int, n: int) -> None:
    topo, prob, _ = _problem(np.random.default_rng(seed), n_markers=n, k=4)
    # make duplicates likely: every joint sees every marker cheaply
    prob = Problem(**{**{f: getattr(prob, f) for f in prob.__dataclass_fields__},
                      "bone_sig": np.full(topo.n_joints, 1e4)})  # fmt: skip
    slots, _ = solve_exclusive(topo, prob, CHIR, CAP)
    m = assigned_markers(prob, slots)[1:]
    m = m[m >= 0]
    assert len(set(m.tolist())) == m.shape[0]


def test_reserve_continued_matches_a_plain_loop() -> None:
    from service.tracking.robust.candidates import reserve_continued

    rng = np.random.default_rng(5)
    for _ in range(50):
        nj, k1, n = 6, 4, 7
        cidx = np.where(rng.random((nj, k1)) < 0.7, rng.integers(0, n, (nj, k1)), -1)
        cidx[:, 0] = -1
        unary = rng.uniform(-2, 3, (nj, k1))
        ids = rng.permutation(100)[:n]
        last = np.where(rng.random(nj) < 0.6, ids[rng.integers(0, n, nj)], -1)
        want = unary.copy()
        holders: dict[int, set[int]] = {}
        for j in range(nj):
            for a in range(1, k1):
                i = cidx[j, a]
                if i >= 0 and last[j] >= 0 and ids[i] == last[j] and unary[j, a] <= 0.5:
                    holders.setdefault(int(i), set()).add(j)
        for i, js in holders.items():
            if len(js) == 1:
                (owner,) = js
                for j in range(nj):
                    for a in range(1, k1):
                        if cidx[j, a] == i and j != owner:
                            want[j, a] = np.inf
        got = unary.copy()
        reserve_continued(cidx, got, ids, last, 0.5)
        np.testing.assert_array_equal(got, want)
