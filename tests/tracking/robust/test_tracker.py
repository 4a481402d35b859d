"""The Tracker contract: odd input never raises, reset forgets, marker order does not matter."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.bench_robust import source_items
from service.tracking.factory import make_tracker
from service.tracking.robust.tracker import RobustTracker
from service.tracking.skeleton import load_skeleton
from service.tracking.types import FrameInput, SubjectState

S19 = load_skeleton("paper-19")


def test_factory_builds_the_robust_tracker() -> None:
    tracker = make_tracker("robust", S19, rate_hz=60.0)
    assert isinstance(tracker, RobustTracker)
    with pytest.raises(ValueError, match="rate_hz"):
        make_tracker("robust", S19, rate_hz=-1.0)


def _frame(n: int = 0, **kw) -> FrameInput:
    args = dict(frame=1, timestamp=0.0, marker_ids=np.arange(n), markers=np.zeros((n, 3)))
    args.update(kw)
    return FrameInput(**args)


@pytest.mark.parametrize(
    "frame",
    [
        _frame(0),
        _frame(3, markers=np.full((3, 3), np.nan)),
        _frame(
            2,
            body_ids=np.array([1]),
            body_positions=np.array([[0, 0, 1700.0]]),
            body_rotations=np.eye(3)[None],
        ),
        _frame(
            2,
            body_ids=np.array([1]),
            body_positions=np.array([[np.nan, 0, 0]]),
            body_rotations=np.eye(3)[None],
        ),
        _frame(2, marker_ids=np.arange(5)),  # ids and markers disagree
        _frame(4, timestamp=None, markers=np.full((4, 3), 1e12)),
    ],
)
def test_odd_input_never_raises(frame: FrameInput) -> None:
    tracker = RobustTracker(S19, rate_hz=60.0)
    for _ in range(3):
        res = tracker.update(frame)
        assert res.frame == frame.frame
        for subj in res.subjects:
            assert subj.positions.shape == (S19.n_joints, 3)


def test_marker_order_does_not_change_the_labels() -> None:
    items, rate = source_items("synth:ghosts", seconds=2.0, seed=4)
    rng = np.random.default_rng(0)
    a = RobustTracker(S19, rate_hz=rate)
    b = RobustTracker(S19, rate_hz=rate)
    for it in items:
        f = it.inputs
        perm = rng.permutation(f.markers.shape[0])
        g = FrameInput(f.frame, f.timestamp, f.marker_ids[perm], f.markers[perm], f.body_ids,
                       f.body_positions, f.body_rotations)  # fmt: skip
        ra, rb = a.update(f), b.update(g)
        assert "error" not in ra.info  # update() swallows exceptions: none may happen here
        la = {int(f.marker_ids[m]): j for j, m in enumerate(ra.subjects[0].marker_index) if m >= 0}
        lb = {int(g.marker_ids[m]): j for j, m in enumerate(rb.subjects[0].marker_index) if m >= 0}
        assert la == lb


def test_reset_forgets_and_occluded_joints_are_predicted_with_bone_lengths() -> None:
    items, rate = source_items("synth:arm-occlusion", seconds=4.0, seed=1)
    tracker = RobustTracker(S19, rate_hz=rate)
    states = []
    for it in items:
        res = tracker.update(it.inputs)
        states.append(res.subjects[0].state)
    assert states[-1] == SubjectState.TRACKING
    subj = res.subjects[0]
    hidden = subj.status == 1
    assert hidden.any()  # the arm is occluded at 3-5 s
    assert np.all(np.isfinite(subj.positions))
    bones = tracker._subjects[subj.body_id].bones.mean
    for j in np.flatnonzero(hidden):
        p = S19.parents[j]
        d = np.linalg.norm(subj.positions[j] - subj.positions[p])
        assert d == pytest.approx(bones[j], rel=0.15)
    tracker.reset()
    assert tracker.update(items[0].inputs).subjects[0].state == SubjectState.INITIALIZING


def _accuracy(tracker: RobustTracker, items: list) -> list[float]:
    out = []
    for it in items:
        res = tracker.update(it.inputs)
        ids = it.inputs.marker_ids
        given = {int(ids[m]): S19.joints[j] for s in res.subjects
                 for j, m in enumerate(s.marker_index.tolist()) if m >= 0}  # fmt: skip
        truth = it.truth.labels
        out.append(sum(given.get(m) == j for m, j in truth.items()) / max(len(truth), 1))
    return out


@pytest.mark.parametrize("gap", ["every-7th-lost", "pause-1s"])
@pytest.mark.parametrize("nominal", [True, False])
def test_lost_frames_and_a_pause_widen_the_prediction_step(gap: str, nominal: bool) -> None:
    """Frames missing from the stream must not break tracking: the step between frames comes
    from the timestamps, not from the nominal rate (before: 0.89 with every 7th frame lost,
    0 % for 30 frames after a 1 s pause)."""
    items, rate = source_items("synth:walk", rate=120.0, seconds=5.0, seed=3)
    if gap == "pause-1s":
        kept = [it for k, it in enumerate(items) if not 240 <= k < 360]
    else:
        kept = [it for k, it in enumerate(items) if k < 60 or k % 7]
    acc = _accuracy(RobustTracker(S19, rate_hz=rate if nominal else None), kept)
    assert min(acc[10:]) >= 0.95, [round(a, 2) for a in acc if a < 0.95][:10]


def test_a_returning_distal_marker_goes_to_the_child_it_fits() -> None:
    """Ankle and foot both occluded, the foot marker comes back first and the solve gave it to
    the ankle: measured from the knee it fits the learned knee-to-foot distance, not the shank."""
    skel = load_skeleton("paper-19")
    items, rate = source_items("synth:walk", seconds=2.0, seed=1)
    tracker = make_tracker("robust", skel, rate_hz=rate)
    for it in items[:60]:
        tracker.update(it.inputs)
    subj = next(iter(tracker._subjects.values()))
    assert subj.committed
    assert subj.skips.count[skel.joints.index("l_foot")] > 0
    it = items[60]
    res = tracker.update(it.inputs)
    midx = res.subjects[0].marker_index.copy()
    knee, ankle, foot = (skel.joints.index(n) for n in ("l_knee", "l_ankle", "l_foot"))
    foot_marker = int(midx[foot])
    assert foot_marker >= 0
    assert midx[knee] >= 0
    subj.motion.seen_t[[ankle, foot]] = subj.motion.t - 0.2  # both unseen last frame
    wrong = midx.copy()
    wrong[ankle], wrong[foot] = foot_marker, -1
    markers = np.asarray(it.inputs.markers, dtype=np.float64)
    head = np.asarray(it.inputs.body_positions, dtype=np.float64)[0]
    # predictions that place no marker at either end of the ankle-foot bone: the distance
    # from the knee decides alone
    pred = np.tile(markers[foot_marker], (len(skel.joints), 1))
    fixed = tracker._bridge(subj, wrong, markers, head, pred)
    assert fixed[foot] == foot_marker
    assert fixed[ankle] == -1
    # the ankle's own marker stays the ankle's
    right = midx.copy()
    right[foot] = -1
    assert np.array_equal(tracker._bridge(subj, right, markers, head, pred), right)


@pytest.mark.parametrize("scenario", ["stress", "arm-occlusion", "two-people"])
def test_compiled_reid_labeling_equals_the_state_free_problem_solved_step_by_step(
    scenario: str,
) -> None:
    """The one-call re-identification labeling against the state-free problem built in Python
    (``_free_problem``), solved greedily and read back marker by marker, on every frame."""
    from service.tracking.robust.confidence import within_reach
    from service.tracking.robust.solver import assigned_markers, solve_exclusive

    items, rate = source_items(f"synth:{scenario}", seconds=3.0, seed=2)
    tracker = RobustTracker(load_skeleton("paper-19"), rate_hz=rate)
    calls = 0
    original = tracker._reid_labeling

    def checked(subj, markers, available, midx, head_pos, head_rot, axis, t):  # type: ignore[no-untyped-def]
        nonlocal calls
        got, differs = original(subj, markers, available, midx, head_pos, head_rot, axis, t)
        p = tracker.params
        near = within_reach(markers, available, head_pos, tracker.topo.paths, subj.bones.mean,
                            subj.bones.sigma(p))  # fmt: skip
        prob = tracker._free_problem(subj, markers, near, head_pos, head_rot)
        slots, _ = solve_exclusive(tracker.topo, prob, p.chirality_cost, p.pair_cap, depth=0)
        want = assigned_markers(prob, slots)
        want[0] = -1
        np.testing.assert_array_equal(got, want)
        new = (subj.motion.seen_t < t - p.lost_after_s) & (midx >= 0) & (want >= 0)
        new[0] = False
        assert differs == bool(new.any() and not np.array_equal(want[new], midx[new]))
        calls += 1
        return got, differs

    tracker._reid_labeling = checked  # type: ignore[method-assign]
    for it in items:
        res = tracker.update(it.inputs)
        assert "error" not in res.info, res.info  # update() catches a failed comparison
    assert calls >= len(items) // 2


@pytest.mark.parametrize("scenario", ["dropouts", "arm-occlusion", "two-people"])
def test_compiled_tracking_problem_equals_prediction_candidates_and_evidence_step_by_step(
    scenario: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The one-call tracking problem against the prediction, the candidate pass and the
    grandparent evidence called one by one (as before), on every frame of a scenario."""
    import service.tracking.robust.tracker as tracker_module
    from service.tracking.robust.bones import length_sigma
    from service.tracking.robust.candidates import (
        skip_evidence,
        tracking_candidates,
        tracking_problem,
    )
    from service.tracking.robust.flexion import (
        flexed_unary,
        flexion_coefficients,
        flexion_frame,
    )
    from service.tracking.robust.prediction import predict_joints

    calls = 0

    def checked(*a):  # type: ignore[no-untyped-def]
        nonlocal calls
        (markers, ids, avail, t, seen_pos, seen_t, vel, innov, offset, known, t_prev, last_id,
         head_pos, head_rot, yaw, head_sig, parents, cstart, clist, gp, reach, bl, bs, sk_len,
         sk_var, sk_count, sk_flex, damping, long_gap, sig0, speed, dt, noise, growth, gate_s,
         gate_x, miss, ucap, bonus, kmax, reserve, keep, frel, fmm, grel, gmm, dangle, cap,
         untracked_before, blocked, torso, left, right, fbones, xtx, xty, yty, fmin, lo,
         hi) = a[:-10]  # fmt: skip
        outs = a[-10:]
        for o in outs:  # stale values must not survive: every output is written
            o[...] = -7 if o.dtype != np.bool_ else ~o
        seen_t_before = seen_t.copy()
        flags = tracking_problem(*a)
        pred, sig, base = predict_joints(t, seen_pos, seen_t, vel, innov, offset, known,
                                         head_pos, head_rot, yaw, parents, reach, damping,
                                         long_gap, sig0, speed, dt, noise)  # fmt: skip
        cidx, cpos, csig, unary, recent = tracking_candidates(
            markers, ids, avail, pred, sig, base, seen_t, t_prev, last_id, parents, cstart,
            clist, bl, bs, growth, gate_s, gate_x, miss, ucap, bonus, kmax, reserve, keep,
            head_pos, head_sig, noise, blocked,
        )  # fmt: skip
        ssig = length_sigma(sk_len, sk_var, sk_count, sk_flex, frel, fmm, grel, gmm, cap)
        skip_evidence(cidx, cpos, unary, pred, sig, recent, parents, gp, sk_len, ssig,
                      sk_count > 0, noise, dangle, cap)  # fmt: skip
        coef = flexion_coefficients(xtx, xty, yty, fmin)
        measured = seen_t >= t_prev
        frame = flexion_frame(pred, measured, head_pos, torso, left, right, yaw)
        flexed_unary(cidx, cpos, csig, unary, pred, measured, frame, parents, fbones, coef, bl,
                     bs, noise, lo, hi, cap, frel, fmm)  # fmt: skip
        want = (cidx, cpos, csig, unary, recent, pred, sig, coef, measured, frame)
        for g, w in zip(outs, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert flags[0] == bool((np.isfinite(seen_t_before) & ~recent).any())
        assert flags[1] == bool(seen_t_before.min() < untracked_before)
        calls += 1
        return flags

    monkeypatch.setattr(tracker_module, "tracking_problem", checked)
    items, rate = source_items(f"synth:{scenario}", seconds=3.0, seed=2)
    tracker = RobustTracker(load_skeleton("paper-19"), rate_hz=rate)
    for it in items:
        res = tracker.update(it.inputs)
        assert "error" not in res.info, res.info  # update() catches a failed comparison
    assert calls >= len(items) // 2


def _wait_reference(cidx, cpos, unary, pred, sig, recent, seen_t, before, topo, bl, count, p):  # type: ignore[no-untyped-def]
    """The former numpy/Python body of ``RobustTracker._wait_if_ambiguous`` (in place)."""
    untracked = seen_t < before
    untracked[0] = False
    if not untracked.any():
        return
    par = topo.parents
    untracked &= recent[np.maximum(par, 0)] | (par == 0)
    usable = (cidx >= 0) & np.isfinite(unary)
    usable[:, 0] = False
    many = untracked & (usable.sum(axis=1) >= 2)
    known = count > 0
    for j in np.flatnonzero(many).tolist():
        q = int(par[j])
        d = np.linalg.norm(cpos[j] - pred[q], axis=1)
        if known[j]:
            tol = p.bone_floor_rel * bl[j] + p.bone_floor_mm + 3.0 * sig[q]
            lo, hi = bl[j] - tol, bl[j] + tol
        else:
            lo = p.prior_range[0] * bl[j] - p.bone_floor_mm - 3.0 * sig[q]
            hi = p.prior_range[1] * bl[j] + p.bone_floor_mm + 3.0 * sig[q]
        fit = usable[j] & (d >= lo) & (d <= hi)
        if int(np.sum(fit)) < 2:
            continue
        gap_min = np.inf
        for k in topo.child_list[topo.child_start[j] : topo.child_start[j + 1]].tolist():
            lo_k = (
                bl[k] - (p.bone_floor_rel * bl[k] + p.bone_floor_mm)
                if known[k]
                else p.prior_range[0] * bl[k] - p.bone_floor_mm
            )
            gap_min = min(gap_min, lo_k)
        idx = np.flatnonzero(fit)
        pts = cpos[j, idx]
        dd = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        np.fill_diagonal(dd, np.inf)
        unary[j, idx[np.any(dd < gap_min, axis=1)]] = np.inf


def test_compiled_wait_if_ambiguous_equals_the_numpy_pass(
    shared_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The compiled wait-if-ambiguous pass against the former numpy code, on every frame of a
    rolling capture with new ids every frame (joints without a track, rival markers)."""
    import service.tracking.robust.tracker as tracker_module
    from bench.bench_robust import apply_condition, restrict_to_skeleton
    from service.tracking.robust.candidates import wait_if_ambiguous

    path = shared_data / "numediart_03_rolling.c3d"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    skeleton = load_skeleton("paper-17")
    items, rate = source_items(str(path), rate=60.0, seconds=8.0)
    items = apply_condition(restrict_to_skeleton(items, skeleton), "new-ids", rate, seed=1)
    tracker = RobustTracker(skeleton, rate_hz=rate)
    calls = changed = 0

    def checked(cidx, cpos, unary, pred, sig, recent, seen_t, before, par, cs, cl, bl, count,
                frel, fmm, plo, phi):  # type: ignore[no-untyped-def]  # fmt: skip
        nonlocal calls, changed
        want = unary.copy()
        _wait_reference(cidx, cpos, want, pred, sig, recent, seen_t, before, tracker.topo, bl,
                        count, tracker.params)  # fmt: skip
        before_unary = unary.copy()
        wait_if_ambiguous(cidx, cpos, unary, pred, sig, recent, seen_t, before, par, cs, cl, bl,
                          count, frel, fmm, plo, phi)  # fmt: skip
        np.testing.assert_array_equal(unary, want)
        calls += 1
        changed += not np.array_equal(unary, before_unary)

    monkeypatch.setattr(tracker_module, "wait_if_ambiguous", checked)
    for it in items:
        res = tracker.update(it.inputs)
        assert "error" not in res.info, res.info  # update() catches a failed comparison
    assert calls > 0
    assert changed > 0


def test_a_frame_without_markers_holds_the_subject_as_predicted() -> None:
    """Every marker occluded for a few frames (or datagrams cut before their markers): the
    subject stays, its joints reported predicted where they were, and labels are right again on
    the first frame with markers. (Before, such a frame raised inside update(): no subject.)"""

    items, rate = source_items("synth:walk", seconds=3.0, seed=1)
    tracker = RobustTracker(S19, rate_hz=rate)
    empty = range(int(1.5 * rate), int(1.5 * rate) + 5)
    acc = []
    for f, it in enumerate(items):
        inputs = it.inputs
        if f in empty:
            inputs = replace(inputs, markers=inputs.markers[:0], marker_ids=inputs.marker_ids[:0])
        res = tracker.update(inputs)
        assert "error" not in res.info, res.info
        if f in empty:
            (subj,) = res.subjects
            assert subj.state == SubjectState.TRACKING
            assert np.all(subj.status[1:] == 1)
            assert np.all(subj.marker_index == -1)
            assert np.all(np.isfinite(subj.positions))
            continue
        ids = inputs.marker_ids
        given = {int(ids[m]): S19.joints[j] for s in res.subjects
                 for j, m in enumerate(s.marker_index.tolist()) if m >= 0}  # fmt: skip
        truth = it.truth.labels
        acc.append(sum(given.get(m) == j for m, j in truth.items()) / max(len(truth), 1))
    assert min(acc[int(1.5 * rate) :]) == 1.0  # right from the first frame after the gap


def test_a_marker_is_at_the_child_end_of_a_predicted_bone_only_near_that_end() -> None:
    from service.tracking.robust.tracker import at_child_end

    joint, child = np.zeros(3), np.array([0.0, 0.0, -200.0])  # a 200 mm bone
    assert at_child_end(np.array([10.0, 0.0, -195.0]), joint, child, 200.0)
    assert not at_child_end(np.array([0.0, 0.0, -5.0]), joint, child, 200.0)  # the joint's end
    assert not at_child_end(np.array([0.0, 0.0, -100.0]), joint, child, 200.0)  # the middle
    # near the child's prediction, but not far from the joint's (the two predicted too close)
    assert not at_child_end(np.array([0.0, 0.0, -160.0]), np.array([0.0, 0.0, -80.0]),
                            child, 200.0)  # fmt: skip


def _tracked_walk() -> tuple[RobustTracker, FrameInput, np.ndarray]:
    """A tracker 60 frames into the synthetic walk (every joint right), the next frame, and
    its labeling."""
    items, rate = source_items("synth:walk", seconds=2.0, seed=1)
    tracker = RobustTracker(S19, rate_hz=rate)
    for it in items[:60]:
        tracker.update(it.inputs)
    frame = items[60].inputs
    midx = tracker.update(frame).subjects[0].marker_index.copy()
    assert np.all(midx[1:] >= 0)
    return tracker, frame, midx


def _second_look(tracker: RobustTracker, frame: FrameInput, midx: np.ndarray):  # type: ignore[no-untyped-def]
    subj = next(iter(tracker._subjects.values()))
    markers = np.asarray(frame.markers, dtype=np.float64)
    return tracker._second_look(subj, midx, markers, np.asarray(frame.marker_ids),
                                np.ones(markers.shape[0], np.bool_), frame.body_positions[0],
                                frame.body_rotations[0], tracker._t_prev)  # fmt: skip


def test_a_start_shifted_along_hidden_joints_is_relabeled_once_the_view_is_complete() -> None:
    """After a start that saw part of the body, tracking's labeling shifted by one joint from
    the left pelvis to the right hand (PiG motion's wrong start: the right pelvis' marker as
    the left pelvis, the right wrist's as the right pelvis, the hand's as the wrist, the left
    pelvis' own unlabeled) is replaced by the start's own labeling of the complete view, once
    that came out the same for ``commit_frames`` frames; not where the state-free solve has
    confirmed a marker the shift gave away."""
    tracker, frame, midx = _tracked_walk()
    subj = next(iter(tracker._subjects.values()))
    chain = [S19.joints.index(j) for j in ("l_pelvis", "r_pelvis", "r_wrist", "r_hand")]
    shifted = midx.copy()
    shifted[chain[:-1]] = midx[chain[1:]]
    shifted[chain[-1]] = -1
    subj.check_start = True
    looks = [_second_look(tracker, frame, shifted) for _ in range(tracker.params.commit_frames)]
    assert all(x is None for x in looks[:-1])
    assert looks[-1] is not None
    assert np.array_equal(looks[-1][1:], midx[1:])
    assert subj.check_start
    subj.second_n = 0
    pelvis = chain[1]  # holds the wrist's marker, under an id confirmed for lost_after_s
    subj.lost_id[pelvis] = frame.marker_ids[shifted[pelvis]]
    subj.agree_n[pelvis] = int(tracker.params.lost_after_s * tracker.rate)
    looks = [_second_look(tracker, frame, shifted) for _ in range(tracker.params.commit_frames)]
    assert looks[-1] is None


def test_a_shift_at_a_limb_end_is_left_to_tracking() -> None:
    """A hand's marker on the wrist, the hand empty: under the prior the two fit about as well
    (the margin is not met), and the check goes on."""
    tracker, frame, midx = _tracked_walk()
    subj = next(iter(tracker._subjects.values()))
    wrist, hand = S19.joints.index("r_wrist"), S19.joints.index("r_hand")
    shifted = midx.copy()
    shifted[wrist], shifted[hand] = midx[hand], -1
    subj.check_start = True
    looks = [_second_look(tracker, frame, shifted) for _ in range(tracker.params.commit_frames)]
    assert all(x is None for x in looks)
    assert subj.check_start


def test_a_start_that_a_complete_view_confirms_stands() -> None:
    """The hand hidden, its marker unlabeled, the rest labeled right: the start's labeling of
    the frame agrees on every joint tracking sees, and the check ends. Every marker labeled:
    nothing to look at, and the check goes on."""
    tracker, frame, midx = _tracked_walk()
    subj = next(iter(tracker._subjects.values()))
    subj.check_start = True
    assert _second_look(tracker, frame, midx) is None
    assert subj.check_start
    hidden = midx.copy()
    hidden[S19.joints.index("r_hand")] = -1
    assert _second_look(tracker, frame, hidden) is None
    assert not subj.check_start


def test_an_upright_start_is_checked_for_the_learning_window() -> None:
    """The check starts with the commit and ends ``learn_window_s`` later."""
    items, rate = source_items("synth:walk", seconds=3.0, seed=1)
    tracker = RobustTracker(S19, rate_hz=rate)
    checked = []
    for it in items:
        tracker.update(it.inputs)
        subj = next(iter(tracker._subjects.values()))
        checked.append(subj.committed and subj.check_start)
    first = checked.index(True)
    assert all(checked[first : first + int(tracker.params.learn_window_s * rate)])
    assert not checked[-1]


def _unreverse(tracker: RobustTracker, frame: FrameInput, midx: np.ndarray):  # type: ignore[no-untyped-def]
    subj = next(iter(tracker._subjects.values()))
    markers = np.asarray(frame.markers, dtype=np.float64)
    return tracker._unreverse(subj, midx, markers, frame.body_positions[0],
                              frame.body_rotations[0])  # fmt: skip


def test_an_ankle_and_foot_swapped_while_standing_are_swapped_back_after_lost_after_s() -> None:
    """The right foot's marker on the ankle and the ankle's on the foot (a start with the ankle
    hidden): the foot points back, and after ``lost_after_s`` of that the two are swapped back
    and the lengths the swap taught forgotten. The feet are the only joints checked."""
    tracker, frame, midx = _tracked_walk()
    subj = next(iter(tracker._subjects.values()))
    assert [S19.joints[j] for j in tracker._feet] == ["l_foot", "r_foot"]
    ankle, foot = S19.joints.index("r_ankle"), S19.joints.index("r_foot")
    swapped = midx.copy()
    swapped[ankle], swapped[foot] = midx[foot], midx[ankle]
    frames = math.ceil(tracker.params.lost_after_s * tracker.rate)
    for _ in range(frames - 1):
        out, n = _unreverse(tracker, frame, swapped)
        assert n == 0
        assert np.array_equal(out, swapped)
    assert np.array_equal(_unreverse(tracker, frame, midx)[0], midx)  # forward: nothing to do
    for _ in range(frames - 1):
        assert _unreverse(tracker, frame, swapped)[1] == 0  # the count started over
    out, n = _unreverse(tracker, frame, swapped)
    assert n == 1
    assert np.array_equal(out, midx)
    assert subj.bones.count[[ankle, foot]].tolist() == [0, 0]


def test_a_foot_pointing_back_while_lying_is_left_alone() -> None:
    """The same swap with the whole scene turned 90 degrees about the room's x axis (the person
    lying): the mean pose's directions do not hold, and nothing is swapped."""
    tracker, frame, midx = _tracked_walk()
    turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    lying = replace(frame, markers=np.asarray(frame.markers) @ turn.T,
                    body_positions=np.asarray(frame.body_positions) @ turn.T,
                    body_rotations=turn @ np.asarray(frame.body_rotations))  # fmt: skip
    ankle, foot = S19.joints.index("r_ankle"), S19.joints.index("r_foot")
    swapped = midx.copy()
    swapped[ankle], swapped[foot] = midx[foot], midx[ankle]
    for _ in range(math.ceil(tracker.params.lost_after_s * tracker.rate) + 2):
        assert _unreverse(tracker, lying, swapped)[1] == 0
