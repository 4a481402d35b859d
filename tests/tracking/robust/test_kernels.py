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


def _motion_update_reference(m, t, measured, seen, ids, pred, head_rot, parents, damping, alpha):
    """The numpy version MotionModel.update had before it became one compiled pass."""
    gap = t - m.seen_t
    fresh = seen & (gap < 2.5 * max(t - m.t, 1e-6)) & np.isfinite(m.seen_t)
    e = measured - pred
    e2 = np.einsum("ij,ij->i", e, e) / 3.0
    a = np.where(fresh, alpha, 0.0)
    m.innov = np.where(fresh & (m.innov == 0), e2, (1 - a) * m.innov + a * e2)
    v_new = (measured - m.seen_pos) / np.maximum(gap, 1e-6)[:, None]
    m.vel = np.where(fresh[:, None], 0.5 * v_new + 0.5 * m.vel, m.vel)
    m.vel[seen & ~fresh] = 0.0
    decay = np.exp(-max(t - m.t, 0.0) / damping) if np.isfinite(m.t) else 0.0
    m.vel[~seen] *= decay
    m.seen_pos[seen] = measured[seen]
    m.seen_t[seen] = t
    m.pos = np.where(seen[:, None], measured, pred)
    both = seen & seen[np.maximum(parents, 0)]
    both[0] = False
    if both.any():
        rel = (measured[both] - measured[parents[both]]) @ head_rot
        w = np.where(m.known[both], 0.3, 1.0)[:, None]
        m.offset[both] = (1 - w) * m.offset[both] + w * rel
        m.known[both] = True
    m.last_id = np.where(seen, ids, -1)
    m.t = t


@pytest.mark.parametrize("seed", range(6))
def test_motion_update_matches_reference(seed: int) -> None:
    import copy

    from service.tracking.robust.params import Params
    from service.tracking.robust.prediction import MotionModel

    rng = np.random.default_rng(seed)
    topo = build_topology(parse_skeleton(SMALL))
    nj = topo.n_joints
    params = Params()
    a = MotionModel.empty(nj)
    b = copy.deepcopy(a)
    t = 0.0
    for _ in range(12):
        t += float(rng.choice([1 / 120, 2 / 120, 0.3]))
        measured = rng.normal(0, 300, (nj, 3))
        seen = rng.random(nj) < 0.7
        ids = np.where(seen, rng.integers(0, 5, nj), -1).astype(np.int64)
        pred = rng.normal(0, 300, (nj, 3))
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        a.update(t, measured, seen, ids, pred, rot, topo, params, 0.1)
        _motion_update_reference(b, t, measured, seen, ids, pred, rot, topo.parents,
                                 params.damping_s, 0.1)  # fmt: skip
        for name in ("pos", "vel", "seen_pos", "seen_t", "innov", "offset", "known", "last_id"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("seed", range(6))
def test_length_learning_matches_reference(seed: int) -> None:
    from service.tracking.robust.bones import LengthModel, distances
    from service.tracking.robust.params import Params

    rng = np.random.default_rng(seed)
    params = Params()
    ref = rng.uniform(100, 500, 7)
    ref[0] = 0.0  # no guess (a grandparent distance not measured yet)
    flex = np.where(rng.random(7) < 0.4, params.neck_flex_rel, 0.0)
    model = LengthModel.from_reference(ref, flex)
    mean, var, count = ref.copy(), np.zeros(7), np.zeros(7)
    for _ in range(40):
        x = np.where(rng.random(7) < 0.8, ref + rng.normal(0, 40, 7), np.nan)
        x[0] = rng.uniform(200, 400)
        model.learn(x, params, 120.0)
        for k in range(7):  # plain loop
            if not np.isfinite(x[k]):
                continue
            if count[k] == 0:  # the first measurement replaces the guess, within its tolerance
                tol = params.symmetry_rel * mean[k] + params.symmetry_mm if mean[k] > 0 else np.inf
            else:
                tol = max(params.bone_floor_rel * mean[k] + params.bone_floor_mm,
                          flex[k] * mean[k], 3 * var[k] ** 0.5)  # fmt: skip
            dev = min(max(x[k] - mean[k], -tol), tol)
            w = max(1 / (count[k] + 1), params.learn_alpha(120.0))
            mean[k] += w * dev
            var[k] = (1 - w) * (var[k] + w * dev * dev)
            count[k] += 1
        np.testing.assert_allclose(model.mean, mean)
        np.testing.assert_allclose(model.var, var, atol=1e-9)
    pos = rng.normal(0, 300, (5, 3))
    seen = np.array([True, True, False, True, True])
    ia, ib = np.array([0, 1, 2, 3, -1]), np.array([1, 2, 3, 4, 0])
    d = distances(pos, seen, ia, ib)
    want = [np.linalg.norm(pos[i] - pos[j]) if i >= 0 and seen[i] and seen[j] else np.nan
            for i, j in zip(ia, ib, strict=True)]  # fmt: skip
    np.testing.assert_allclose(d, want)


def test_lengths_unmeasured_at_commit_come_from_the_twin_or_the_subjects_scale() -> None:
    from service.tracking.robust.bones import LengthModel

    ref = np.array([0.0, 300.0, 300.0, 400.0, 100.0])
    mirror = np.array([0, 2, 1, 3, 4])  # 1 and 2 are left/right twins
    model = LengthModel.from_reference(ref)
    model.commit(np.array([np.nan, 270.0, np.nan, 360.0, np.nan]))
    model.fill_unmeasured(ref, mirror)
    np.testing.assert_allclose(model.mean, [0.0, 270.0, 270.0, 360.0, 90.0])
    np.testing.assert_array_equal(model.count, [0, 1, 0, 1, 0])
