"""The compiled kernels against plain reference loops, and properties of the assignment."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.tracking.robust.candidates import select_among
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


def _rows(markers: np.ndarray, pred: np.ndarray, sig: np.ndarray, k: int):
    """Candidates of every joint among all markers (no gate, no ids), head row 0 at the origin."""
    nj, n = pred.shape[0], markers.shape[0]
    cidx, cpos, csig, unary = select_among(
        markers, np.arange(n), np.ones((nj, n), np.bool_), pred, sig, np.full(nj, 1e9),
        np.full(nj, -1), np.full(nj, 6.0), np.zeros(nj), CAP, 1.5, k,
    )  # fmt: skip
    cidx[0, :] = -1
    cpos[0, 0] = 0.0
    csig[0, 0] = 2.0
    unary[0, :] = np.inf
    unary[0, 0] = 0.0
    return cidx, cpos, csig, unary


def _problem(rng: np.random.Generator, n_markers: int, k: int):
    skel = parse_skeleton(SMALL)
    topo = build_topology(skel)
    nj = skel.n_joints
    markers = rng.normal(0, 300, (n_markers, 3))
    pred = rng.normal(0, 300, (nj, 3))
    sig = rng.uniform(20, 200, nj)
    cidx, cpos, csig, unary = _rows(markers, pred, sig, k)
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


def test_select_among_matches_a_plain_loop() -> None:
    rng = np.random.default_rng(3)
    markers = rng.normal(0, 200, (9, 3))
    ids = np.arange(100, 109)
    pred = rng.normal(0, 200, (4, 3))
    sig = np.array([30.0, 60.0, 90.0, 120.0])
    gate = np.array([150.0, 250.0, 300.0, 400.0])
    last = np.array([-1, 104, -1, 101])
    cidx, _, _, unary = select_among(
        markers,
        ids,
        np.ones((4, 9), np.bool_),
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


def test_allowed_markers_matches_a_plain_loop() -> None:
    """Reservation by a joint's continued id (for it alone, and it alone for it), the reach
    of a limb from its nearest ancestor seen last frame, availability and the tracker's own
    exclusions."""
    from service.tracking.robust.candidates import allowed_markers

    topo = build_topology(parse_skeleton(SMALL))
    par = topo.parents
    nj = topo.n_joints
    rng = np.random.default_rng(5)
    for _ in range(60):
        n = 7
        markers = rng.normal(0, 300, (n, 3))
        ids = rng.permutation(100)[:n]
        avail = rng.random(n) < 0.9
        pred = rng.normal(0, 300, (nj, 3))
        sigma = rng.uniform(5, 200, nj)
        gate = rng.uniform(100, 600, nj)
        grown = rng.uniform(0, 2, nj)
        last = np.where(rng.random(nj) < 0.6, ids[rng.integers(0, n, nj)], -1)
        recent = rng.random(nj) < 0.5
        recent[0] = True
        bl = rng.uniform(100, 400, nj)
        bs = rng.uniform(5, 30, nj)
        blocked = rng.random((nj, n)) < 0.1
        cap, bonus, limit = 4.5, 1.5, 0.5
        holders: dict[int, set[int]] = {}
        for j in range(nj):
            for i in range(n):
                if last[j] < 0 or ids[i] != last[j] or not avail[i]:
                    continue
                d2 = float(np.sum((markers[i] - pred[j]) ** 2))
                if d2 > (2 * gate[j]) ** 2:
                    continue
                if min(0.5 * d2 / sigma[j] ** 2, cap) + grown[j] - bonus <= limit:
                    holders.setdefault(i, set()).add(j)
        owner = {i: next(iter(js)) for i, js in holders.items() if len(js) == 1}
        want = np.zeros((nj, n), np.bool_)
        for j in range(nj):
            k, span = j, np.inf
            if not recent[j]:
                span = 0.0
                while k != 0 and not (recent[k] and k != j):
                    span += bl[k] + 3 * bs[k]
                    k = par[k]
            for i in range(n):
                want[j, i] = (
                    avail[i]
                    and owner.get(i, j) == j
                    and not blocked[j, i]
                    and float(np.linalg.norm(markers[i] - pred[k])) <= span
                )
            own = [i for i, o in owner.items() if o == j and want[j, i]]
            if own:  # a joint with a reserved marker takes that one or none
                want[j] = np.arange(n) == own[0]
        got = allowed_markers(markers, ids, avail, pred, sigma, gate, grown, last, recent, par,
                              bl, bs, cap, bonus, limit, blocked)  # fmt: skip
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    ("joint", "seen", "dims"),
    [("l_elbow", (), 3), ("l_elbow", ("l_shoulder",), 2), ("l_shoulder", ("l_elbow",), 1)],
)
def test_an_occluded_joint_pays_its_growth_in_the_dimensions_no_seen_neighbour_pins(
    joint: str, seen: tuple[str, ...], dims: int
) -> None:
    """An unseen joint with a marker exactly at its prediction: the unary is the grown term
    alone, dims x log(sigma / tracked noise), one dimension fewer for each of its parent (the
    head body is always seen) and children seen last frame."""
    from service.tracking.robust.candidates import tracking_candidates

    skel = parse_skeleton(SMALL)
    topo = build_topology(skel)
    nj = topo.n_joints
    pred = np.array([[0.0, 0, 0], [-150, 0, -100], [-150, 0, -400], [150, 0, -100], [150, 0, -400]])
    par = np.maximum(topo.parents, 0)
    bl = np.linalg.norm(pred - pred[par], axis=1)  # the prediction on its bones: kept as it is
    t_prev = 1.0
    j = skel.joints.index(joint)
    seen_t = np.array([t_prev if k == 0 or skel.joints[k] in seen else 0.5 for k in range(nj)])
    base = np.full(nj, 5.0)
    sigma = np.where(seen_t < t_prev, 50.0, base)
    sigma[j] = 5.0 * math.e  # log(sigma / base) = 1
    cidx, _, _, unary, _ = tracking_candidates(
        pred[j : j + 1].copy(), np.array([7]), np.ones(1, np.bool_), pred.copy(), sigma, base,
        seen_t, t_prev, np.full(nj, -1), topo.parents, topo.child_start, topo.child_list, bl,
        np.full(nj, 10.0), 4.5, 5.0, 100.0, 6.0, 4.5, 1.5, 4, 0.5, 0, pred[0], 2.0, 2.0,
        np.zeros((nj, 1), np.bool_),
    )  # fmt: skip
    assert cidx[j, 1] == 0
    assert unary[j, 1] == pytest.approx(dims, abs=1e-9)


def _motion_update_reference(
    m, t, measured, seen, ids, pred, head_rot, yaw, parents, damping, alpha
):
    """The numpy version MotionModel.update had before it became one compiled pass (with the
    fast attack of the noise since)."""
    gap = t - m.seen_t
    fresh = seen & (gap < 2.5 * max(t - m.t, 1e-6)) & np.isfinite(m.seen_t)
    e = measured - pred
    e2 = np.einsum("ij,ij->i", e, e) / 3.0
    from service.tracking.robust.prediction import ATTACK

    a = np.where(fresh, np.where(e2 > m.innov, max(alpha, ATTACK), alpha), 0.0)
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
        # a torso joint's offset in the head frame, the others' in the yaw frame
        frame = np.where((parents[both] == 0)[:, None, None], head_rot, yaw)
        rel = np.einsum("jr,jrc->jc", measured[both] - measured[parents[both]], frame)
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
        yaw = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        a.update(t, measured, seen, ids, pred, rot, yaw, topo, params, 0.1)
        _motion_update_reference(b, t, measured, seen, ids, pred, rot, yaw, topo.parents,
                                 params.damping_s, 0.1)  # fmt: skip
        for name in ("pos", "vel", "seen_pos", "seen_t", "innov", "offset", "known", "last_id"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("seed", range(8))
def test_twin_scaled_bones_match_a_plain_loop(seed: int) -> None:
    from service.tracking.robust.bones import twin_scaled_bones

    rng = np.random.default_rng(seed)
    topo = build_topology(parse_skeleton(SMALL))
    nj = topo.n_joints
    bl = rng.uniform(200, 500, nj)
    bs = rng.uniform(5, 40, nj)
    seen_pos = rng.normal(0, 300, (nj, 3))
    t_prev = 1.0
    seen_t = np.where(rng.random(nj) < 0.5, t_prev, rng.choice([0.5, -np.inf], nj))
    want_l, want_s = bl.copy(), bs.copy()
    bl_in, bs_in = bl.copy(), bs.copy()
    for j in range(1, nj):
        k, q = int(topo.mirror[j]), int(topo.parents[topo.mirror[j]])
        if k == j or topo.parents[j] == 0 or seen_t[j] >= t_prev:
            continue
        if seen_t[k] < t_prev or seen_t[q] < t_prev:
            continue
        r = np.linalg.norm(seen_pos[k] - seen_pos[q]) / bl[k]
        half = 0.5 * abs(1 - r) * bl[j]
        if half > bs[j]:
            want_l[j], want_s[j] = 0.5 * (1 + r) * bl[j], half
    got_l, got_s = twin_scaled_bones(bl, bs, seen_pos, seen_t, t_prev, topo.parents, topo.mirror)
    np.testing.assert_allclose(got_l, want_l)
    np.testing.assert_allclose(got_s, want_s)
    np.testing.assert_array_equal(bl, bl_in)  # inputs untouched
    np.testing.assert_array_equal(bs, bs_in)


def test_a_hidden_joints_bone_covers_its_twins_present_flexion() -> None:
    """The left elbow hidden, the right upper arm measured 20 % short of its learned length:
    the left bone is expected between its own length and 20 % short, the others as learned."""
    from service.tracking.robust.bones import twin_scaled_bones

    topo = build_topology(parse_skeleton(SMALL))
    _head, _l_sh, l_el, _r_sh, r_el = range(5)
    bl = np.array([0.0, 200.0, 300.0, 200.0, 300.0])
    bs = np.full(5, 10.0)
    pos = np.zeros((5, 3))
    pos[r_el] = [0.0, 0.0, -240.0]  # 0.8 of the right upper arm's 300 mm
    seen_t = np.array([1.0, 1.0, 0.5, 1.0, 1.0])  # the left elbow unseen last frame
    got_l, got_s = twin_scaled_bones(bl, bs, pos, seen_t, 1.0, topo.parents, topo.mirror)
    assert got_l[l_el] == pytest.approx(270.0)
    assert got_s[l_el] == pytest.approx(30.0)
    np.testing.assert_array_equal(np.delete(got_l, l_el), np.delete(bl, l_el))
    np.testing.assert_array_equal(np.delete(got_s, l_el), np.delete(bs, l_el))
    seen_t[l_el] = 1.0  # seen: its own measurement decides
    assert twin_scaled_bones(bl, bs, pos, seen_t, 1.0, topo.parents, topo.mirror)[0] is bl


def _rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array(
        [[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]]
    )


def test_a_hidden_limb_keeps_its_heading_when_the_head_nods() -> None:
    """Long hidden, an elbow is predicted from its shoulder by the offset last measured: the
    head's nod (30 degrees about its right axis, the yaw frame unchanged) must not swing it,
    while the shoulder, a child of the head, follows the head's frame."""
    from service.tracking.robust.init import yaw_frame
    from service.tracking.robust.params import Params
    from service.tracking.robust.prediction import MotionModel

    topo = build_topology(parse_skeleton(SMALL))
    params = Params()
    axes = np.eye(3)  # body axes: right x, forward y, up z
    upright = np.eye(3)
    m = MotionModel.empty(topo.n_joints)
    head = np.array([0.0, 0.0, 1700.0])
    measured = np.array([head, [-180.0, 0, 1450], [-200.0, 0, 1150], [180.0, 0, 1450],
                         [200.0, 0, 1150]])  # fmt: skip
    seen = np.ones(topo.n_joints, np.bool_)
    ids = np.arange(topo.n_joints, dtype=np.int64)
    m.update(0.0, measured, seen, ids, measured, upright, yaw_frame(upright, axes), topo, params,
             0.1)  # fmt: skip
    nod = _rot_x(-30.0)  # looking down
    assert np.allclose(yaw_frame(nod, axes), yaw_frame(upright, axes))
    reach = np.full(topo.n_joints, 2000.0)
    t = 1.0  # every joint unseen for longer than long_gap_s
    pred, _, _ = m.predict(t, head, nod, yaw_frame(nod, axes), topo, params, 1 / 60, reach)
    shoulder, elbow = 1, 2
    np.testing.assert_allclose(pred[shoulder], head + nod @ (measured[shoulder] - head))
    np.testing.assert_allclose(pred[elbow] - pred[shoulder], measured[elbow] - measured[shoulder])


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
    model.fill_unmeasured(ref, mirror, spread=0.5)
    np.testing.assert_allclose(model.mean, [0.0, 270.0, 270.0, 360.0, 90.0])
    np.testing.assert_array_equal(model.count, [0, 1, 0, 1, 0])
    # the scaled reference is as uncertain as the anthropometric range, the twin's is not
    np.testing.assert_allclose(model.var, [0.0, 0.0, 0.0, 0.0, (0.5 * 90.0 / 3.0) ** 2])


def test_forgotten_lengths_are_guessed_again_and_relearned_from_their_next_measurement() -> None:
    from service.tracking.robust.bones import LengthModel
    from service.tracking.robust.params import Params

    ref = np.array([0.0, 300.0, 300.0, 400.0, 100.0])
    mirror = np.array([0, 2, 1, 3, 4])
    model = LengthModel.from_reference(ref)
    model.commit(np.array([np.nan, 270.0, 250.0, 360.0, 60.0]))
    model.forget(np.array([False, False, True, False, True]))
    np.testing.assert_array_equal(model.count, [0, 1, 0, 1, 0])
    np.testing.assert_array_equal(model.mean[[2, 4]], [0.0, 0.0])
    model.fill_unmeasured(ref, mirror, spread=0.5)
    # the twin's length for the twin bone, the subject's scale (0.9) for the other
    np.testing.assert_allclose(model.mean, [0.0, 270.0, 270.0, 360.0, 90.0])
    # the first measurement after forgetting replaces the guess within its tolerance
    model.learn(np.array([np.nan, np.nan, 255.0, np.nan, np.nan]), Params(), 100.0)
    assert model.mean[2] == pytest.approx(255.0)
    assert model.count[2] == 1


@pytest.mark.parametrize("seed", range(6))
def test_take_labeling_matches_the_step_by_step_bookkeeping(seed: int) -> None:
    """The fused bookkeeping pass against the former sequence of numpy steps and kernels."""
    import copy

    from service.tracking.robust.bones import LengthModel, distances
    from service.tracking.robust.bookkeeping import take_labeling
    from service.tracking.robust.confidence import joint_confidence
    from service.tracking.robust.flexion import FlexionModel, learn_flexion, limb_root_bones
    from service.tracking.robust.params import Params
    from service.tracking.robust.prediction import MotionModel, keep_bones

    rng = np.random.default_rng(seed)
    topo = build_topology(parse_skeleton(SMALL))
    nj = topo.n_joints
    par = topo.parents
    gp = np.where(par > 0, par[np.maximum(par, 0)], -1).astype(np.int64)
    jidx = np.arange(nj, dtype=np.int64)
    p = Params()
    ma = MotionModel.empty(nj)
    lengths_a = [
        LengthModel.from_reference(rng.uniform(100, 400, n), rng.choice([0.0, 0.35], n))
        for n in (nj, 1, nj)
    ]
    mb, lengths_b = copy.deepcopy(ma), copy.deepcopy(lengths_a)
    fa = FlexionModel.empty(limb_root_bones(par, topo.torso))
    fb = copy.deepcopy(fa)
    assert fa.bones.shape[0] > 0
    streak_a = np.zeros(nj, np.int64)
    streak_b = streak_a.copy()
    t = 0.0
    for _ in range(15):
        t += float(rng.choice([1 / 120, 2 / 120, 0.3]))
        markers = rng.normal(0, 300, (6, 3))
        ids = rng.integers(0, 50, 6).astype(np.int64)
        midx = np.where(rng.random(nj) < 0.7, rng.permutation(6)[:nj], -1).astype(np.int64)
        agree = rng.random(nj) < 0.8
        pred = rng.normal(0, 300, (nj, 3))
        sig = rng.uniform(2, 100, nj)
        head = rng.normal(0, 300, 3)
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        yaw = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        axis = rot[:, 0].copy()
        coasting = bool(rng.random() < 0.2)
        alpha = p.learn_alpha(120.0)
        # reference: the former step-by-step code of _finish_tracking
        seen = midx >= 0
        seen[0] = True
        meas = np.where(seen[:, None], markers[np.maximum(midx, 0)], pred)
        meas[0] = head
        mid = np.where(seen, ids[np.maximum(midx, 0)], -1)
        mid[0] = -1
        mb.update(t, meas, seen, mid, pred, rot, yaw, topo, p, max(alpha, 0.05))
        keep_bones(mb.pos, seen, par, topo.child_start, topo.child_list, lengths_b[0].mean, 2)
        trusted = seen & (agree | (jidx == 0))
        bb, pb, sb = lengths_b
        bb.learn(distances(meas, trusted, jidx, par), p, 120.0)
        pb.learn(distances(meas, trusted, topo.pair_a, topo.pair_b), p, 120.0)
        skips = distances(meas, trusted, gp, jidx)
        skips[~trusted[np.maximum(par, 0)]] = np.nan  # only with the parent trusted too
        sb.learn(skips, p, 120.0)
        streak_b = np.where(seen, streak_b + 1, 0)
        want = joint_confidence(
            par, topo.pair_a, topo.pair_b, topo.chir_left, topo.chir_right, mb.pos, seen, sig,
            p.noise_mm, bb.mean, bb.sigma(p), pb.mean, pb.sigma(p), axis, p.chirality_cost,
            p.pair_cap, agree, streak_b, p.commit_frames, mb.seen_t, t, p.long_gap_s, coasting,
        )  # fmt: skip
        ba, pa, sa = lengths_a
        bsig, psig = np.full(nj, np.nan), np.full(1, np.nan)  # written in place
        pos_before = ma.pos
        conf, status, conf_mean, any_seen = take_labeling(
            midx, markers, ids, pred, sig, head, rot, yaw, agree, t, par, topo.child_start,
            topo.child_list, topo.pair_a, topo.pair_b, topo.chir_left, topo.chir_right, gp,
            ma.t, ma.vel, ma.seen_pos, ma.seen_t, ma.innov, ma.offset, ma.known, ma.last_id,
            ba.mean, ba.var, ba.count, ba.flex, pa.mean, pa.var, pa.count, pa.flex, sa.mean,
            sa.var, sa.count, sa.flex, streak_a, axis, coasting, p.damping_s, max(alpha, 0.05),
            alpha, p.bone_floor_rel, p.bone_floor_mm, p.symmetry_rel, p.symmetry_mm, p.noise_mm,
            p.chirality_cost, p.pair_cap, p.commit_frames, p.long_gap_s, 2, topo.torso, fa.bones,
            fa.xtx, fa.xty, fa.yty, ma.pos, bsig, psig,
        )  # fmt: skip
        assert ma.pos is pos_before  # the positions went into the motion's own array
        learn_flexion(midx, markers, agree, head, par, topo.torso, topo.chir_left,
                      topo.chir_right, yaw, fb.bones, fb.xtx, fb.xty, fb.yty)  # fmt: skip
        for name in ("xtx", "xty", "yty"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name), err_msg=name)
        ma.t = t
        assert any_seen == bool(seen[1:].any())
        for name in ("pos", "vel", "seen_pos", "seen_t", "innov", "offset", "known", "last_id"):
            np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name), err_msg=name)
        for a, b in zip(lengths_a, lengths_b, strict=True):
            for name in ("mean", "var", "count"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_array_equal(bsig, bb.sigma(p))
        np.testing.assert_array_equal(psig, pb.sigma(p))
        np.testing.assert_array_equal(streak_a, streak_b)
        np.testing.assert_array_equal(conf, want[0])
        np.testing.assert_array_equal(status, want[1])
        assert conf_mean == want[2]
    assert fa.xtx[:, 0, 0].sum() > 0  # the fit did learn


def _exclusive_reference(topo, prob, depth: int):
    """The former Python solve_exclusive: solve_tree per branch, greedy rounds re-solving."""
    from service.tracking.robust import solver as sv

    def solve(pr):
        return solve_tree(
            topo.order, topo.child_start, topo.child_list, topo.torso, topo.free_roots,
            topo.pair_a, topo.pair_b, topo.chir_left, topo.chir_right, pr.cidx, pr.cpos,
            pr.csig, pr.unary, pr.bone_len, pr.bone_sig, pr.bone_dir, pr.dir_weight,
            pr.pair_len, pr.pair_sig, pr.axis, CHIR, pr.dangle, CAP,
        )  # fmt: skip

    slots, cost = solve(prob)
    j, k = sv._duplicate_pair(prob.cidx, slots)
    if j < 0:
        return slots, cost
    if depth == 0:
        cost = np.inf
        for _ in range(sv.GREEDY_ROUNDS):
            unary = prob.unary.copy()
            if not sv._keep_best_holders(prob.cidx, prob.unary, slots, unary):
                return slots, cost
            prob = prob.with_unary(unary)
            slots, cost = solve(prob)
        slots = sv._drop_duplicates(prob.cidx, slots)
        return slots, sv.evaluate(topo, prob, slots, CHIR, CAP)
    best = None
    for joint in (j, k):
        unary = prob.unary.copy()
        unary[joint, slots[joint]] = np.inf
        cand = _exclusive_reference(topo, prob.with_unary(unary), depth - 1)
        if best is None or cand[1] < best[1]:
            best = cand
    return best


SMALL_WITH_FREE_ROOT = (
    SMALL
    + """
[[joints]]
name = "l_hand"
parent = "l_elbow"
tpose = [0.2, 0.8]
[[joints]]
name = "neck"
parent = "head"
tpose = [0.5, 0.9]
"""
)


@pytest.mark.parametrize("seed", range(40))
def test_tabulated_exclusive_solve_equals_re_solving_each_branch(seed: int) -> None:
    """Tabulated pair costs (computed once per problem) give the same slots and cost, to the
    bit, as solving every branch and greedy round from scratch."""
    rng = np.random.default_rng(seed)
    skel = parse_skeleton(SMALL_WITH_FREE_ROOT if seed % 2 else SMALL)
    topo = build_topology(skel)
    nj = skel.n_joints
    n = int(rng.integers(2, 7))
    k = int(rng.integers(2, 5))
    markers = rng.normal(0, 200, (n, 3))
    pred = rng.normal(0, 200, (nj, 3))
    sig = rng.uniform(50, 300, nj)
    cidx, cpos, csig, unary = _rows(markers, pred, sig, k)
    unary[rng.random(unary.shape) < 0.1] = np.inf  # some forbidden slots
    unary[:, 0] = np.where(np.arange(nj) == 0, 0.0, 6.0)
    dirs = rng.normal(size=(nj, 3))
    prob = Problem(
        cidx, cpos, csig, unary, bone_len=rng.uniform(50, 300, nj),
        bone_sig=rng.uniform(10, 50, nj), pair_len=rng.uniform(100, 300, topo.pair_a.shape[0]),
        pair_sig=rng.uniform(10, 40, topo.pair_a.shape[0]), axis=np.array([1.0, 0, 0]),
        bone_dir=dirs / np.linalg.norm(dirs, axis=1, keepdims=True),
        dir_weight=1.5 if seed % 3 else 0.0, dangle=DANGLE,
    )  # fmt: skip
    for depth in (0, 1, 3):
        got = solve_exclusive(topo, prob, CHIR, CAP, depth)
        want = _exclusive_reference(topo, prob, depth)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1] or (np.isnan(got[1]) and np.isnan(want[1]))


@pytest.mark.parametrize("seed", range(4))
def test_length_sigma_matches_the_numpy_formula(seed: int) -> None:
    from service.tracking.robust.bones import length_sigma
    from service.tracking.robust.params import Params

    rng = np.random.default_rng(seed)
    p = Params()
    mean = rng.uniform(0, 500, 9)
    var = np.where(rng.random(9) < 0.5, rng.uniform(0, 900, 9), 0.0)
    count = np.where(rng.random(9) < 0.6, rng.integers(1, 9, 9), 0).astype(np.float64)
    flex = rng.choice([0.0, 0.35], 9)
    floor = np.maximum(p.bone_floor_rel * mean + p.bone_floor_mm, flex * mean)
    guess = p.symmetry_rel * mean + p.symmetry_mm
    tol = np.maximum(np.where(count > 0, floor, np.maximum(floor, guess)), 3.0 * np.sqrt(var))
    want = tol / np.sqrt(2.0 * p.pair_cap)
    got = length_sigma(mean, var, count, flex, p.bone_floor_rel, p.bone_floor_mm,
                       p.symmetry_rel, p.symmetry_mm, p.pair_cap)  # fmt: skip
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(8))
def test_frame_glue_kernels_match_numpy(seed: int) -> None:
    """Marker cleaning, body checks, cross-subject claims and the labeled mask against the
    numpy expressions they replace."""
    from service.tracking.robust.confidence import (
        clean_markers,
        head_rows,
        mark_labeled,
        unlabeled_valid,
        valid_rows,
    )
    from service.tracking.robust.solver import available_to, claim_markers

    rng = np.random.default_rng(seed)
    markers = rng.normal(0, 500, (9, 3))
    markers[rng.random((9, 3)) < 0.1] = np.nan
    markers[rng.random((9, 3)) < 0.05] = 1e8
    got, valid = clean_markers(markers)
    np.testing.assert_array_equal(valid, valid_rows(markers))
    np.testing.assert_array_equal(got, np.where(valid[:, None], markers, 0.0))
    bpos = rng.normal(size=(4, 3))
    brot = rng.normal(size=(4, 3, 3))
    bpos[rng.random((4, 3)) < 0.1] = np.inf
    brot[rng.random((4, 3, 3)) < 0.05] = np.nan
    bids = rng.integers(1, 4, 3).astype(np.int64)  # ids may repeat; rows beyond 3 ignored
    heads = np.array([1, 2], np.int64)
    for any_body in (True, False):
        want, seen = [], set()  # the former loop of RobustTracker._heads
        for k, b in enumerate(bids.tolist()):
            finite = np.isfinite(bpos[k]).all() and np.isfinite(brot[k]).all()
            if finite and (any_body or b in heads.tolist()) and b not in seen:
                want.append(k)
                seen.add(b)
        got_rows = head_rows(bids, bpos, brot, heads, any_body)
        np.testing.assert_array_equal(got_rows, np.array(want, np.int64))
    owned = np.full(9, -1, np.int64)
    ref_owned = owned.copy()
    rows = []
    for s in range(3):
        cidx = np.where(rng.random((5, 4)) < 0.7, rng.integers(0, 9, (5, 4)), -1)
        slots = rng.integers(0, 4, 5)
        midx = cidx[np.arange(5), slots].copy()
        for j, m in enumerate(midx.tolist()):  # the former loop of RobustTracker._update
            if m >= 0 and ref_owned[m] >= 0:
                midx[j] = -1
            elif m >= 0:
                ref_owned[m] = s
        got_idx = claim_markers(cidx, slots, owned, s)
        np.testing.assert_array_equal(got_idx, midx)
        np.testing.assert_array_equal(owned, ref_owned)
        for r in range(3):  # the former expression of RobustTracker._update
            want_free = valid & ~((owned >= 0) & (owned != r))
            np.testing.assert_array_equal(available_to(valid, owned, r), want_free)
        rows.append(got_idx)
    mask = np.zeros(9, np.bool_)
    got_mask = mask.copy()
    for r in rows:
        mask[r[r >= 0]] = True
        mark_labeled(got_mask, r)
    np.testing.assert_array_equal(got_mask, mask)
    np.testing.assert_array_equal(unlabeled_valid(valid, mask), np.flatnonzero(valid & ~mask))


@pytest.mark.parametrize("seed", range(30))
def test_smallest_k_is_the_argsort_prefix_or_reports_a_tie(seed: int) -> None:
    from service.tracking.robust.candidates import smallest_k

    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 25))
    keys = rng.normal(0, 10, n)
    if seed % 3 == 0 and n > 2:
        keys[rng.integers(0, n)] = keys[rng.integers(0, n)]  # maybe a tie
    if seed % 4 == 1 and n > 4:
        keys[:3] = 1.5  # certainly a tie
    keys[rng.random(n) < 0.3] = np.inf
    for k in (0, 1, 4, 7):
        k = min(k, n)
        out = np.empty(max(n, 1), np.int64)
        count = smallest_k(keys, k, out)
        finite = np.sort(keys[np.isfinite(keys)])
        want = min(k, finite.shape[0])
        if count < 0:  # only where two finite keys are equal (then the caller sorts)
            assert np.unique(finite).shape[0] < finite.shape[0]
            continue
        assert count == want
        np.testing.assert_array_equal(out[:count], np.argsort(keys, kind="stable")[:count])
        if np.unique(finite).shape[0] == finite.shape[0]:
            np.testing.assert_array_equal(out[:count], np.argsort(keys)[:count])


@pytest.mark.parametrize("seed", range(120))
def test_pruned_exclusive_search_equals_the_full_search_on_crowded_problems(seed: int) -> None:
    """Few markers for many joints (duplicates several levels deep): the bounded search
    returns the full search's slots and cost, to the bit."""
    rng = np.random.default_rng(1000 + seed)
    skel = parse_skeleton(SMALL_WITH_FREE_ROOT)
    topo = build_topology(skel)
    nj = skel.n_joints
    n = int(rng.integers(2, 5))
    markers = rng.normal(0, 80, (n, 3))
    pred = markers[rng.integers(0, n, nj)] + rng.normal(0, 30, (nj, 3))
    cidx, cpos, csig, unary = _rows(markers, pred, rng.uniform(30, 120, nj), n)
    prob = Problem(
        cidx, cpos, csig, unary, bone_len=rng.uniform(30, 150, nj),
        bone_sig=rng.uniform(5, 30, nj), pair_len=rng.uniform(50, 150, topo.pair_a.shape[0]),
        pair_sig=rng.uniform(5, 20, topo.pair_a.shape[0]), axis=np.array([1.0, 0, 0]),
        bone_dir=np.zeros((nj, 3)), dangle=DANGLE,
    )  # fmt: skip
    for depth in (2, 3):
        got = solve_exclusive(topo, prob, CHIR, CAP, depth)
        want = _exclusive_reference(topo, prob, depth)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]


@pytest.mark.parametrize("seed", range(10))
def test_born_times_and_coexisted_markers_match_the_dict_and_numpy_code(seed: int) -> None:
    """The id -> in-view-since map and the coexisting-marker mask against the former dict
    comprehension and numpy broadcast of ``RobustTracker``."""
    from service.tracking.robust.candidates import born_times, coexisted_markers

    rng = np.random.default_rng(seed)
    born: dict[int, float] = {}
    prev_ids, prev_t = np.zeros(0, np.int64), np.zeros(0)
    for f in range(30):
        t = 0.01 * f
        n = int(rng.integers(0, 12))
        ids = rng.integers(0, 15, n).astype(np.int64)  # repeats and returning ids
        valid = rng.random(n) < 0.9
        born = {i: born.get(i, t) for i in ids[valid].tolist()}  # the former code
        prev_ids, prev_t, now = born_times(ids, valid, prev_ids, prev_t, t)
        assert dict(zip(prev_ids.tolist(), prev_t.tolist(), strict=True)) == born
        np.testing.assert_array_equal(now, [born.get(i, t) for i in ids.tolist()])
        nj = 5
        seen_t = np.where(rng.random(nj) < 0.8, rng.uniform(-0.1, t, nj), -np.inf)
        t_prev = t - 0.01
        agreed = rng.random(nj) < 0.8
        lost_id = rng.integers(-1, 15, nj).astype(np.int64)
        prev_id = rng.integers(-1, 15, nj).astype(np.int64)
        want = np.zeros((nj, n), np.bool_)
        unseen = np.isfinite(seen_t) & (seen_t < t_prev - 1e-9) & agreed
        unseen[0] = False
        js = np.flatnonzero(unseen)
        want[js] = (
            (now[None, :] < seen_t[js, None] - 1e-9)
            & (ids[None, :] != lost_id[js, None])
            & (ids[None, :] != prev_id[js, None])
        )
        got = coexisted_markers(seen_t, t_prev, agreed, now, ids, lost_id, prev_id)
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(10))
def test_forbid_coexisting_matches_the_numpy_mask(seed: int) -> None:
    from service.tracking.robust.candidates import forbid_coexisting

    rng = np.random.default_rng(seed)
    nj, k1, n = 6, 4, 9
    cidx = np.where(rng.random((nj, k1)) < 0.7, rng.integers(0, n, (nj, k1)), -1)
    unary = rng.uniform(0, 5, (nj, k1))
    recent = rng.random(nj) < 0.5
    seen_t = np.where(rng.random(nj) < 0.8, rng.uniform(0, 1, nj), -np.inf)
    ids = rng.integers(100, 115, n).astype(np.int64)
    coexist = {int(i): int(rng.integers(0, 1 << nj)) for i in rng.choice(ids, 4)}
    want = unary.copy()
    occluded = np.isfinite(seen_t) & ~recent  # the former numpy code of _tracking_problem
    masks = np.array([coexist.get(int(i), 0) for i in ids.tolist()], np.int64)
    cm = masks[np.maximum(cidx, 0)]
    want[(cidx >= 0) & occluded[:, None] & ((cm >> np.arange(nj)[:, None]) & 1 == 1)] = np.inf
    forbid_coexisting(cidx, unary, recent, seen_t, ids, np.array(list(coexist), np.int64),
                      np.array(list(coexist.values()), np.int64))  # fmt: skip
    np.testing.assert_array_equal(unary, want)


def _relabelings_reference(tracked, free_):  # type: ignore[no-untyped-def]
    """The former dict / union-find implementation of ``reid.relabelings``."""
    t = tracked.copy()
    t[0] = -1
    f = free_.copy()
    f[0] = -1
    where_t = {int(m): j for j, m in enumerate(t.tolist()) if m >= 0}
    where_f = {int(m): j for j, m in enumerate(f.tolist()) if m >= 0}
    moving = {
        m: (where_t[m], where_f[m]) for m in where_t if m in where_f and where_t[m] != where_f[m]
    }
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
                ok = False
                break
            hyb[j] = m
        if not ok:
            continue
        for m in ms:
            j = moving[m][0]
            if hyb[j] < 0 and f[j] >= 0 and int(f[j]) not in where_t:
                hyb[j] = f[j]
        out.append(hyb)
    return out


@pytest.mark.parametrize("seed", range(60))
def test_compiled_relabelings_match_the_dict_implementation(seed: int) -> None:
    from service.tracking.robust.reid import relabelings

    rng = np.random.default_rng(seed)
    nj = int(rng.integers(3, 19))
    n = int(rng.integers(1, nj + 4))
    tracked = np.where(rng.random(nj) < 0.7, rng.integers(0, n, nj), -1).astype(np.int64)
    if seed % 2:  # exclusive labelings, as the solver gives
        tracked = np.where(rng.random(nj) < 0.7, rng.permutation(max(n, nj))[:nj], -1)
        tracked = tracked.astype(np.int64)
    free_ = tracked.copy()
    swap = rng.permutation(nj)[: int(rng.integers(0, nj))]
    free_[swap] = free_[rng.permutation(swap)]  # moves, swaps, shifts
    free_[rng.random(nj) < 0.2] = -1
    free_[rng.random(nj) < 0.15] = rng.integers(0, n + 3)
    got = relabelings(tracked, free_)
    want = _relabelings_reference(tracked, free_)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(6))
def test_remember_ids_matches_the_numpy_bookkeeping(seed: int) -> None:
    """The id memory kernel against the numpy block it replaced in ``_finish_tracking``."""
    from service.tracking.robust.bookkeeping import remember_ids

    rng = np.random.default_rng(seed)
    nj, n = 9, 12
    ids = rng.permutation(50)[:n].astype(np.int64)
    lost = np.where(rng.random(nj) < 0.7, ids[rng.integers(0, n, nj)], -1).astype(np.int64)
    prev = np.where(rng.random(nj) < 0.5, rng.integers(0, 50, nj), -1).astype(np.int64)
    agree_n = rng.integers(0, 6, nj).astype(np.int64)
    agreed = rng.random(nj) < 0.5
    for _ in range(5):  # a few frames in a row, the ids partly continuing
        midx = np.where(rng.random(nj) < 0.8, rng.integers(0, n, nj), -1).astype(np.int64)
        agree = rng.random(nj) < 0.7
        measured = midx >= 0
        measured[0] = False
        held = np.where(measured, ids[np.maximum(midx, 0)], -1)
        same = measured & (held == lost)
        want_n = np.where(measured, np.where(same, agree_n, 0) + agree, agree_n)
        want_prev = np.where(measured & (held != lost) & (lost >= 0), lost, prev)
        want_lost = np.where(measured, held, lost)
        want_agreed = np.where(measured, agree, agreed)
        remember_ids(midx, ids, agree, lost, prev, agree_n, agreed)
        np.testing.assert_array_equal(agree_n, want_n)
        np.testing.assert_array_equal(prev, want_prev)
        np.testing.assert_array_equal(lost, want_lost)
        np.testing.assert_array_equal(agreed, want_agreed)


def _yaw_reference(head_rot: np.ndarray, head_axes: np.ndarray) -> np.ndarray:
    """``init.yaw_frame`` as it was in numpy before it was compiled."""
    fwd = head_rot @ head_axes[1]
    fx, fy = float(fwd[0]), float(fwd[1])
    if fx * fx + fy * fy < 0.09:
        right = head_rot @ head_axes[0]
        fx, fy = -float(right[1]), float(right[0])
    n = (fx * fx + fy * fy) ** 0.5
    fx, fy = (fx / n, fy / n) if n > 1e-9 else (0.0, 1.0)
    return np.array([[fy, fx, 0.0], [-fx, fy, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("seed", range(8))
def test_heading_prior_matches_the_numpy_expressions(seed: int) -> None:
    """The re-identification's yaw frame, placed mean pose and turned bone directions in one
    kernel, against the numpy expressions they replaced (a head looking straight down
    included: its heading comes from the right axis)."""
    from service.tracking.robust.init import heading_prior

    rng = np.random.default_rng(seed)
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    if seed == 0:  # the forward axis turned straight down in the room (Rodrigues, a -> b)
        a, b = axes[1], np.array([0.0, 0.0, -1.0])
        v = np.cross(a, b)
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        rot = np.eye(3) + vx + vx @ vx / (1.0 + a @ b)
        assert (rot @ a)[2] < -0.999
    pos = rng.normal(size=3) * 1000
    pose = rng.normal(size=(7, 3)) * 300
    bone_dir = rng.normal(size=(7, 3))
    yaw, prior, turned = heading_prior(pos, rot, axes, pose, bone_dir)
    want = _yaw_reference(rot, axes)
    np.testing.assert_allclose(yaw, want, atol=1e-12)
    np.testing.assert_allclose(prior, pos + pose @ want.T, atol=1e-9)
    np.testing.assert_allclose(turned, bone_dir @ (rot @ axes.T).T, atol=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_coexisting_bits_match_the_dict_bookkeeping(seed: int) -> None:
    """The distractor memory kernel against the dict code it replaced in ``_note_coexisting``."""
    from service.tracking.robust.confidence import coexisting_bits

    rng = np.random.default_rng(seed)
    nj, n = 9, 14
    markers = rng.uniform(-300, 300, (n, 3))
    ids = rng.permutation(40)[:n].astype(np.int64)
    idx = np.sort(rng.permutation(n)[: int(rng.integers(1, n))]).astype(np.int64)
    positions = rng.uniform(-300, 300, (nj, 3))
    status = rng.integers(0, 3, nj).astype(np.int64)
    agree = rng.random(nj) < 0.8
    measured = (status == 1) & agree  # the former mask of _note_coexisting
    measured[0] = False
    bone = rng.uniform(50, 400, nj)
    prev_id = np.where(rng.random(nj) < 0.5, ids[rng.integers(0, n, nj)], -1).astype(np.int64)
    rivals = {int(i): int(rng.integers(0, 1 << nj)) for i in rng.choice(ids, 3)}
    old = {int(i): int(rng.integers(0, 1 << nj)) for i in rng.choice(ids, 5)}
    # the former code: distances per joint, exemptions as a dict, the update as a dict
    near = []
    for i in idx.tolist():
        d = np.linalg.norm(markers[i] - positions, axis=1)
        near.append(sum(1 << j for j in range(nj) if measured[j] and d[j] < bone[j]))
    exempt = dict(rivals)
    for j, m in enumerate(prev_id.tolist()):
        if m >= 0:
            exempt[m] = exempt.get(m, 0) | (1 << j)
    keys = ids[idx].tolist()
    want = [old.get(m, 0) | (b & ~exempt.get(m, 0)) for m, b in zip(keys, near, strict=True)]
    got = coexisting_bits(
        markers, idx, ids, positions, status, 1, agree, bone, prev_id,
        np.array(list(rivals), np.int64), np.array(list(rivals.values()), np.int64),
        np.array(list(old), np.int64), np.array(list(old.values()), np.int64),
    )  # fmt: skip
    np.testing.assert_array_equal(got, np.array(want, np.int64))


@pytest.mark.parametrize("seed", range(8))
def test_takes_coexisting_matches_the_numpy_test(seed: int) -> None:
    from service.tracking.robust.reid import takes_coexisting

    rng = np.random.default_rng(seed)
    nj, n = 9, 7
    for _ in range(20):
        tracked = np.where(rng.random(nj) < 0.7, rng.integers(0, n, nj), -1).astype(np.int64)
        proposed = tracked.copy()
        moved = rng.random(nj) < 0.3
        proposed[moved] = rng.integers(-1, n, int(moved.sum()))
        coexisted = rng.random((nj, n)) < 0.15
        js = np.flatnonzero((proposed >= 0) & (proposed != tracked))  # the former numpy code
        want = bool(coexisted[js, proposed[js]].any())
        assert takes_coexisting(proposed, tracked, coexisted) is want


@pytest.mark.parametrize("seed", range(8))
def test_replacement_joints_match_the_numpy_selection(seed: int) -> None:
    from service.tracking.robust.reid import replacement_joints

    rng = np.random.default_rng(seed)
    nj, n = 9, 8
    ids = rng.permutation(30)[:n].astype(np.int64)
    for _ in range(30):
        tracked = np.where(rng.random(nj) < 0.7, rng.integers(0, n, nj), -1).astype(np.int64)
        free_ = np.where(rng.random(nj) < 0.7, rng.integers(0, n, nj), -1).astype(np.int64)
        agree_n = rng.integers(0, 5, nj).astype(np.int64)
        co_ids = rng.choice(ids, 3, replace=False).astype(np.int64)
        co_bits = rng.integers(0, 1 << nj, 3).astype(np.int64)
        # the former numpy code of RobustTracker._replacements
        unconfirmed = (free_ >= 0) & (tracked >= 0) & (free_ != tracked) & (agree_n < 3)
        unconfirmed[0] = False
        want = []
        for j in np.flatnonzero(unconfirmed).tolist():
            x, y = int(free_[j]), int(tracked[j])
            if (tracked == x).any() or (free_ == y).any():
                continue
            if ((co_bits[co_ids == ids[x]] >> j) & 1).any():
                continue
            want.append(j)
        got = replacement_joints(tracked, free_, agree_n, 3, ids, co_ids, co_bits)
        np.testing.assert_array_equal(got, np.array(want, np.int64))


@pytest.mark.parametrize("seed", range(8))
def test_agreement_and_vanished_match_the_numpy_expressions(seed: int) -> None:
    """The two per-frame id kernels against the numpy code they replaced in the tracker."""
    from service.tracking.robust.bookkeeping import agreement, vanished

    rng = np.random.default_rng(seed)
    for _ in range(30):
        nj, n = int(rng.integers(1, 20)), int(rng.integers(0, 12))
        midx = rng.integers(-1, max(n, 1), nj).astype(np.int64)
        other = rng.integers(-1, max(n, 1), nj)
        fidx = np.where(rng.random(nj) < 0.5, midx, other).astype(np.int64)
        np.testing.assert_array_equal(agreement(midx, fidx), (midx >= 0) & (fidx == midx))
        start_ids = rng.integers(-1, 15, nj).astype(np.int64)
        present = rng.choice(15, n, replace=False).astype(np.int64)
        want = (start_ids >= 0) & ~np.isin(start_ids, present)
        np.testing.assert_array_equal(vanished(start_ids, present), want)


def test_untracked_adoptions_match_a_plain_loop() -> None:
    """Torso joints without a track take the state-free solve's free markers, in joint order."""
    from service.tracking.robust.reid import untracked_adoptions

    rng = np.random.default_rng(5)
    nj = 9
    adopted = 0
    for _ in range(300):
        guarded = rng.random(nj) < 0.5
        tracked = np.where(rng.random(nj) < 0.5, rng.integers(0, 8, nj), -1).astype(np.int64)
        free_ = np.where(rng.random(nj) < 0.7, rng.integers(0, 8, nj), -1).astype(np.int64)
        seen_t = np.where(rng.random(nj) < 0.3, -np.inf, rng.uniform(0.0, 3.0, nj))
        want = tracked.copy()
        for j in range(1, nj):
            x = int(free_[j])
            untracked = seen_t[j] < 2.0
            if guarded[j] and tracked[j] < 0 and x >= 0 and untracked and x not in want:
                want[j] = x
        got = untracked_adoptions(tracked, free_, seen_t, 2.0, guarded)
        np.testing.assert_array_equal(got, want)
        adopted += not np.array_equal(want, tracked)
    assert adopted > 30  # the draws exercise adoptions


def test_confirmed_ids_kept_match_a_plain_loop() -> None:
    """Empty joints keep the offered, free marker continuing their confirmed id, in joint order."""
    from service.tracking.robust.reid import confirmed_ids_kept

    rng = np.random.default_rng(7)
    nj, k1 = 9, 4
    kept = 0
    for _ in range(300):
        n = int(rng.integers(0, 10))
        ids = rng.permutation(20)[:n].astype(np.int64)
        available = rng.random(n) < 0.8
        tracked = np.where(rng.random(nj) < 0.5, rng.integers(0, max(n, 1), nj), -1)
        tracked = np.where(tracked < n, tracked, -1).astype(np.int64)
        lost_id = np.where(rng.random(nj) < 0.8, rng.integers(0, 20, nj), -1).astype(np.int64)
        held = rng.integers(0, max(n, 1), nj)  # most joints last held a marker still in view
        if n:
            lost_id = np.where(rng.random(nj) < 0.7, ids[held], lost_id)
        agree_n = rng.integers(0, 40, nj).astype(np.int64)
        cidx = np.where(rng.random((nj, k1)) < 0.6, rng.integers(0, max(n, 1), (nj, k1)), -1)
        cidx = np.where(cidx < n, cidx, -1).astype(np.int64)
        slot = rng.integers(1, k1, nj)
        offer = (rng.random(nj) < 0.6) & (n > 0)
        cidx[np.flatnonzero(offer), slot[offer]] = held[offer]
        unary = np.where((cidx >= 0) & (rng.random((nj, k1)) < 0.8), 1.0, np.inf)
        want = tracked.copy()
        for j in range(1, nj):
            at = [i for i in range(n) if ids[i] == lost_id[j] and available[i]]
            if tracked[j] >= 0 or lost_id[j] < 0 or agree_n[j] < 20 or not at:
                continue
            x = at[0]
            offered = any(cidx[j, a] == x and np.isfinite(unary[j, a]) for a in range(1, k1))
            if offered and x not in want:
                want[j] = x
        got = confirmed_ids_kept(tracked, ids, available, lost_id, agree_n, 20.0, cidx, unary)
        np.testing.assert_array_equal(got, want)
        kept += not np.array_equal(want, tracked)
    assert kept > 30  # the draws exercise keeping


@pytest.mark.parametrize("seed", range(8))
def test_torso_kernels_match_the_numpy_expressions(seed: int) -> None:
    """The torso forgetting's selection and the torso guard of re-identification against the
    numpy code they replace (the guard's: the expression it was tried as)."""
    from service.tracking.robust.bookkeeping import unconfirmed_torso
    from service.tracking.robust.reid import empties_confirmed

    rng = np.random.default_rng(seed)
    nj = 9
    head_child = rng.random(nj) < 0.5
    for _ in range(30):
        stale = rng.random(nj) < 0.3
        midx = np.where(rng.random(nj) < 0.5, rng.integers(0, 8, nj), -1).astype(np.int64)
        seen_t = np.where(rng.random(nj) < 0.15, -np.inf, rng.uniform(0.0, 3.0, nj))
        count = rng.integers(0, 200, nj).astype(np.float64)
        want_stale = stale & (midx < 0)
        want = head_child & ~want_stale & np.isfinite(seen_t)
        want &= 3.0 - seen_t > 1.0
        want &= count < 120.0
        want_stale |= want
        got, some = unconfirmed_torso(stale, midx, seen_t, head_child, count, 3.0, 1.0, 120.0)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(stale, want_stale)
        assert some is bool(want.any())

        proposed = np.where(rng.random(nj) < 0.3, -1, midx).astype(np.int64)
        agree_n = rng.integers(0, 200, nj).astype(np.int64)
        ids = np.arange(100, 108, dtype=np.int64)  # marker i carries id 100 + i
        same = rng.random(nj) < 0.8  # the marker still carries the id the joint held
        lost_id = np.where(same, 100 + midx, 99).astype(np.int64)
        emptied = head_child & (midx >= 0) & (proposed < 0) & same
        guard = bool(np.any(emptied & (agree_n >= 120.0)))
        got_guard = empties_confirmed(proposed, midx, ids, lost_id, agree_n, head_child, 120.0)
        assert got_guard is guard
