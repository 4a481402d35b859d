"""The limb-root bones' direction fit: the geometry it models, its kernels against numpy."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.robust.chains import pair_cost
from service.tracking.robust.flexion import (
    RIDGE_PER_SAMPLE,
    FlexionModel,
    flexed_bones,
    flexed_unary,
    flexion_coefficients,
    flexion_frame,
    learn_flexion,
    limb_root_bones,
    trunk_frame,
)
from service.tracking.robust.topology import build_topology
from service.tracking.skeleton import load_skeleton

SKEL = load_skeleton("paper-17")
TOPO = build_topology(SKEL)
J = SKEL.joints
ROOTS = limb_root_bones(TOPO.parents, TOPO.torso)


def _torso_frame(
    head_pos: np.ndarray,
    torso_pos: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    fallback: np.ndarray,
) -> np.ndarray:
    """The former numpy ``init.torso_frame``, the reference of the compiled ``trunk_frame``:
    (3, 3) columns (right, forward, up) from labeled torso markers, else ``fallback``.

    torso_pos (J, 3) mm, NaN where unseen. Up points from the centroid of the seen torso markers
    to the head, right along the seen left -> right twins (shoulders, pelvis markers), made
    orthogonal to up. The mean pose is anatomical (arms hang along the trunk, feet point to the
    front of the body): this frame holds it when the head is turned against the trunk or the
    person lies, where the head's heading does not.
    """
    seen = np.isfinite(torso_pos[:, 0])
    if not seen.any():
        return fallback
    up = head_pos - np.mean(torso_pos[seen], axis=0)
    n = float(np.linalg.norm(up))
    if n < 1e-6:
        return fallback
    up = up / n
    pair = seen[left] & seen[right]
    if not pair.any():
        return fallback
    r = np.sum(torso_pos[right[pair]] - torso_pos[left[pair]], axis=0)
    r = r - (r @ up) * up
    nr = float(np.linalg.norm(r))
    if nr < 1e-6:
        return fallback
    r = r / nr
    fwd = np.cross(up, r)
    return np.stack([r, fwd, up], axis=1)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def test_the_limb_roots_are_the_elbows_and_knees() -> None:
    assert sorted(J[j] for j in ROOTS) == ["l_elbow", "l_knee", "r_elbow", "r_knee"]


@pytest.mark.parametrize("seed", range(6))
def test_trunk_frame_matches_the_numpy_torso_frame(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=300.0, size=(TOPO.n_joints, 3))
    use = np.zeros(TOPO.n_joints, np.bool_)
    use[TOPO.torso] = rng.random(TOPO.torso.shape[0]) < 0.8
    head = rng.normal(scale=300.0, size=3)
    fallback = _rotation(rng)
    tpos = np.where(use[:, None], pos, np.nan)
    want = _torso_frame(head, tpos, TOPO.chir_left, TOPO.chir_right, fallback)
    got = trunk_frame(head, pos, use, TOPO.torso, TOPO.chir_left, TOPO.chir_right, fallback)
    np.testing.assert_allclose(got, want, atol=1e-12)


def _body(rng: np.random.Generator, trunk: np.ndarray, thigh_dir: np.ndarray):
    """Marker positions of a trunk (rotation ``trunk``) whose left knee hangs ``thigh_dir`` (in
    the trunk's frame) from a hip centre 80 mm behind and 60 mm below the waist marker."""
    origin = rng.normal(scale=500.0, size=3)
    local = {  # trunk frame: x right, y forward, z up, mm
        "l_shoulder": (-200.0, 0.0, 500.0),
        "r_shoulder": (200.0, 0.0, 500.0),
        "l_pelvis": (-120.0, 60.0, 0.0),
        "r_pelvis": (120.0, 60.0, 0.0),
    }
    pos = np.zeros((TOPO.n_joints, 3))
    for name, p in local.items():
        pos[J.index(name)] = origin + trunk @ np.array(p)
    pos[0] = origin + trunk @ np.array([0.0, 0.0, 750.0])
    hip = np.array([-120.0, -20.0, -60.0])  # the centre the thigh turns about
    pos[J.index("l_knee")] = origin + trunk @ (hip + 450.0 * thigh_dir)
    return pos


def _unit(v) -> np.ndarray:  # type: ignore[no-untyped-def]
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _fit(
    rng: np.random.Generator, directions: list[np.ndarray], noise_mm: float = 0.0
) -> FlexionModel:
    model = FlexionModel.empty(ROOTS)
    midx = np.full(TOPO.n_joints, -1, np.int64)
    joints = [J.index(n) for n in ("l_shoulder", "r_shoulder", "l_pelvis", "r_pelvis", "l_knee")]
    midx[joints] = np.arange(len(joints))
    agree = np.ones(TOPO.n_joints, np.bool_)
    for d in directions:
        pos = _body(rng, _rotation(rng), d)
        pos[J.index("l_knee")] += rng.normal(scale=noise_mm, size=3) if noise_mm else 0.0
        learn_flexion(midx, pos[joints], agree, pos[0], TOPO.parents, TOPO.torso,
                      TOPO.chir_left, TOPO.chir_right, np.eye(3), model.bones, model.xtx,
                      model.xty, model.yty)  # fmt: skip
    return model


def test_the_fit_predicts_a_knee_marker_distance_at_a_flexion_it_never_saw() -> None:
    """A waist marker off the hip centre: standing and walking (thigh within 30 degrees of down)
    teach the fit, a squat (thigh forward) is predicted from it, wherever the trunk is turned."""
    rng = np.random.default_rng(1)
    walk = [_unit([rng.normal(0, 0.1), np.sin(a), -np.cos(a)]) for a in rng.uniform(-0.5, 0.5, 200)]
    model = _fit(rng, walk)
    coef = flexion_coefficients(model.xtx, model.xty, model.yty, 100.0)
    i = int(np.flatnonzero(J.index("l_knee") == ROOTS)[0])
    assert np.isnan(coef[np.arange(ROOTS.shape[0]) != i]).all()  # other bones never measured
    squat = _unit([0.0, 1.0, -0.1])
    pos = _body(rng, np.eye(3), squat)
    d = pos[J.index("l_knee")] - pos[J.index("l_pelvis")]
    true_len = float(np.linalg.norm(d))
    up = _body(rng, np.eye(3), _unit([0.0, 0.0, -1.0]))
    standing = float(np.linalg.norm(up[J.index("l_knee")] - up[J.index("l_pelvis")]))
    use = np.zeros(TOPO.n_joints, np.bool_)
    use[TOPO.torso] = True
    frame = trunk_frame(pos[0], pos, use, TOPO.torso, TOPO.chir_left, TOPO.chir_right, np.eye(3))
    fitted = float(np.sqrt(coef[i, 0] + coef[i, 1:4] @ (frame.T @ d / true_len)))
    assert abs(standing - true_len) > 60.0  # the squat does shorten the bone
    assert abs(fitted - true_len) < 0.25 * abs(standing - true_len)


def test_a_limb_that_never_moved_keeps_its_learned_length() -> None:
    rng = np.random.default_rng(2)
    model = _fit(rng, [_unit([0.0, 0.0, -1.0])] * 100)
    coef = flexion_coefficients(model.xtx, model.xty, model.yty, 50.0)
    i = int(np.flatnonzero(J.index("l_knee") == ROOTS)[0])
    rest = _body(rng, np.eye(3), _unit([0.0, 0.0, -1.0]))
    learned = float(np.linalg.norm(rest[J.index("l_knee")] - rest[J.index("l_pelvis")]))
    for u in np.eye(3):  # any direction, even one the limb never took: the learned length
        assert abs(float(np.sqrt(coef[i, 0] + coef[i, 1:4] @ u)) - learned) < 0.5
    assert np.isnan(
        flexion_coefficients(model.xtx, model.xty, model.yty, 101.0)
    ).all()  # too few samples


def _at_direction_reference(coef, d, frame, bl, bs, lo, hi, cap, floor_rel, floor_mm):  # type: ignore[no-untyped-def]
    u = frame.T @ (d / np.linalg.norm(d))
    length = np.sqrt(np.clip(coef[0] + coef[1:4] @ u, (lo * bl) ** 2, (hi * bl) ** 2))
    tol = max(floor_rel * length + floor_mm, 3.0 * coef[4] / (2.0 * length))
    return length, min(tol / np.sqrt(2.0 * cap), bs)


def _frame_reference(pred, measured, head):  # type: ignore[no-untyped-def]
    tpos = np.full((TOPO.n_joints, 3), np.nan)
    tpos[TOPO.torso] = np.where(measured[TOPO.torso, None], pred[TOPO.torso], np.nan)
    return _torso_frame(head, tpos, TOPO.chir_left, TOPO.chir_right, np.eye(3))


def _random_fit(rng: np.random.Generator, bl: np.ndarray) -> np.ndarray:
    coef = np.column_stack([(bl[ROOTS] ** 2) * rng.uniform(0.9, 1.1, ROOTS.shape[0]),
                            rng.normal(scale=3e4, size=(ROOTS.shape[0], 3)),
                            rng.uniform(0.0, 3e4, ROOTS.shape[0])])  # fmt: skip
    coef[rng.random(ROOTS.shape[0]) < 0.25] = np.nan
    return coef


@pytest.mark.parametrize("seed", range(8))
def test_flexed_unary_matches_the_pair_costs_it_stands_for(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nj, k1 = TOPO.n_joints, 4
    cidx = rng.integers(-1, 20, size=(nj, k1))
    cpos = rng.normal(scale=400.0, size=(nj, k1, 3))
    unary = rng.random((nj, k1)) * 3.0
    unary[rng.random((nj, k1)) < 0.1] = np.inf
    pred = rng.normal(scale=400.0, size=(nj, 3))
    head = rng.normal(scale=400.0, size=3)
    bl = rng.uniform(250.0, 500.0, nj)
    bs = rng.uniform(5.0, 30.0, nj)
    coef = _random_fit(rng, bl)
    csig = np.full((nj, k1), 2.0)
    measured = rng.random(nj) < 0.8
    frame = flexion_frame(pred, measured, head, TOPO.torso, TOPO.chir_left, TOPO.chir_right,
                          np.eye(3))  # fmt: skip
    np.testing.assert_allclose(frame, _frame_reference(pred, measured, head), atol=1e-12)
    want = unary.copy()
    for i, j in enumerate(ROOTS):
        q = TOPO.parents[j]
        if not np.isfinite(coef[i, 0]) or not measured[q]:
            continue
        for a in range(1, k1):
            if cidx[j, a] < 0 or not np.isfinite(unary[j, a]):
                continue
            length, sd = _at_direction_reference(coef[i], cpos[j, a] - pred[q], frame, bl[j],
                                                 bs[j], 0.65, 1.5, 4.5, 0.07, 10.0)  # fmt: skip
            ref = pair_cost(cpos[j, a], 2.0, pred[q], 2.0, bl[j], bs[j], 4.5)
            want[j, a] += pair_cost(cpos[j, a], 2.0, pred[q], 2.0, length, sd, 4.5) - ref
    got = unary.copy()
    flexed_unary(cidx, cpos, csig, got, pred, measured, frame, TOPO.parents, ROOTS, coef, bl, bs,
                 2.0, 0.65, 1.5, 4.5, 0.07, 10.0)  # fmt: skip
    np.testing.assert_allclose(got, want, atol=1e-9)
    others = np.ones(nj, np.bool_)
    others[ROOTS] = False
    np.testing.assert_array_equal(got[others], unary[others])


@pytest.mark.parametrize("seed", range(8))
def test_flexed_bones_price_a_labeling_as_the_tracking_solve_does(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nj = TOPO.n_joints
    markers = rng.normal(scale=400.0, size=(12, 3))
    midx = rng.integers(-1, 12, size=nj)
    bl = rng.uniform(250.0, 500.0, nj)
    bs = rng.uniform(5.0, 30.0, nj)
    coef = _random_fit(rng, bl)
    measured = rng.random(nj) < 0.8
    frame = _frame_reference(rng.normal(scale=400.0, size=(nj, 3)), measured, np.zeros(3))
    midx[ROOTS[0]] = midx[TOPO.parents[ROOTS[0]]]  # one bone with both ends on one marker
    want_l, want_s = bl.copy(), bs.copy()
    for i, j in enumerate(ROOTS):
        q = TOPO.parents[j]
        both = midx[j] >= 0 and midx[q] >= 0 and midx[j] != midx[q]
        if np.isfinite(coef[i, 0]) and measured[q] and both:
            want_l[j], want_s[j] = _at_direction_reference(
                coef[i], markers[midx[j]] - markers[midx[q]], frame, bl[j], bs[j], 0.65, 1.5,
                4.5, 0.07, 10.0)  # fmt: skip
    got_l, got_s = flexed_bones(midx, markers, measured, frame, TOPO.parents, ROOTS, coef, bl, bs,
                                0.65, 1.5, 4.5, 0.07, 10.0)  # fmt: skip
    np.testing.assert_allclose(got_l, want_l, atol=1e-9)
    np.testing.assert_allclose(got_s, want_s, atol=1e-9)


def test_the_fits_residual_is_the_spread_of_the_distance_at_a_given_direction() -> None:
    """Noise-free geometry fits exactly; 5 mm of noise on the knee marker shows as ~5 mm."""
    rng = np.random.default_rng(3)
    walk = [_unit([rng.normal(0, 0.1), np.sin(a), -np.cos(a)]) for a in rng.uniform(-0.6, 0.6, 400)]
    i = int(np.flatnonzero(J.index("l_knee") == ROOTS)[0])
    exact = _fit(rng, walk)
    rms = flexion_coefficients(exact.xtx, exact.xty, exact.yty, 1.0)[i, 4]
    assert rms / (2.0 * 450.0) < 2.0  # mm of distance: the ridge's bias only
    noisy = _fit(rng, walk, noise_mm=5.0)
    rms = flexion_coefficients(noisy.xtx, noisy.xty, noisy.yty, 1.0)[i, 4]
    assert 3.5 < rms / (2.0 * 450.0) < 6.5


@pytest.mark.parametrize("seed", range(6))
def test_the_fit_is_the_ridge_least_squares_solution(seed: int) -> None:
    rng = np.random.default_rng(seed)
    r = ROOTS.shape[0]
    n = rng.integers(20, 400, size=r)
    xs = [np.column_stack([np.ones(k), rng.normal(size=(k, 3))]) for k in n]
    ys = [rng.uniform(5e4, 3e5, size=k) for k in n]
    xtx = np.stack([x.T @ x for x in xs])
    xty = np.stack([x.T @ y for x, y in zip(xs, ys, strict=True)])
    yty = np.array([y @ y for y in ys])
    got = flexion_coefficients(xtx, xty, yty, 100.0)
    for i in range(r):
        if n[i] < 100:
            assert np.isnan(got[i]).all()
            continue
        ridge = np.diag([0.0, 1.0, 1.0, 1.0]) * RIDGE_PER_SAMPLE * n[i]
        c = np.linalg.solve(xtx[i] + ridge, xty[i])
        np.testing.assert_allclose(got[i, :4], c, rtol=1e-9, atol=1e-6)
        rms = np.sqrt(np.mean((ys[i] - xs[i] @ c) ** 2))
        np.testing.assert_allclose(got[i, 4], rms, rtol=1e-6)
