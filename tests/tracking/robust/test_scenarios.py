"""Each failure mode of the paper, short and seeded: the robust tracker passes, the paper fails.

Frames come from ``replay`` (synthetic scenarios, and short excerpts of the real captures in
../shared/data converted with random heading); scoring is the bench's (``bench.bench_robust``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.bench_robust import Item, apply_condition, run, source_items
from service.tracking.factory import make_tracker
from service.tracking.skeleton import load_skeleton

S19 = load_skeleton("paper-19")
S17 = load_skeleton("paper-17")


def _synth(name: str, seconds: float, seed: int = 1):
    return source_items(f"synth:{name}", seconds=seconds, seed=seed)


def test_arm_occlusion_two_seconds_is_survived_and_the_paper_is_not() -> None:
    items, rate = _synth("arm-occlusion", 8.0)  # the 2 s arm gap starts at 3 s
    robust = run("robust", S19, items, rate)
    paper = run("paper", S19, items, rate)
    assert robust.correct >= 0.995
    assert robust.longest_wrong <= 3
    assert paper.correct < robust.correct - 0.05


def test_ghosts_are_left_unlabeled() -> None:
    items, rate = _synth("ghosts", 8.0)
    robust = run("robust", S19, items, rate)
    paper = run("paper", S19, items, rate)
    assert robust.ghosts <= 0.005
    assert robust.correct >= 0.995
    assert paper.ghosts > 0.1


def test_dropouts_are_reacquired() -> None:
    items, rate = _synth("dropouts", 8.0)
    robust = run("robust", S19, items, rate)
    paper = run("paper", S19, items, rate)
    assert robust.correct >= 0.995
    assert robust.longest_wrong <= 3
    assert paper.correct < 0.9


def test_self_initialization_from_any_pose_within_half_a_second() -> None:
    for seed in (1, 2):
        items, rate = _synth("stand-up", 3.0, seed=seed)
        robust = run("robust", S19, items, rate)
        assert robust.first_correct_s <= 0.5
        assert robust.correct >= 0.99


def test_two_people_keep_their_labels() -> None:
    items, rate = _synth("two-people", 6.0)
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.995


def test_head_body_dropouts_keep_the_labels() -> None:
    items, rate = _synth("head-dropouts", 8.0)
    robust = run("robust", S19, items, rate)
    paper = run("paper", S19, items, rate)
    assert robust.correct >= 0.995
    assert paper.correct < robust.correct - 0.1


def test_a_torso_joint_hidden_long_keeps_lengths_it_measured_long() -> None:
    """``stress`` seed 2: the left shoulder, tracked 3 s and hidden 2 s, forgot its lengths
    when any torso joint unseen for 1 s did, took a ghost, and the ghost's length kept its own
    marker out for 0.9 s (98.87 %). Only lengths measured for less than a learning window are
    forgotten."""
    items, rate = _synth("stress", 8.0, seed=2)
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.995


def test_new_ids_every_frame_change_nothing_on_clean_motion() -> None:
    items, rate = _synth("walk", 5.0)
    fresh = apply_condition(items, "new-ids", rate, seed=2)
    robust = run("robust", S19, fresh, rate)
    assert robust.correct >= 0.995


def _capture(shared_data: Path, name: str, seconds: float, rate: float | None = None):
    path = shared_data / f"{name}.c3d"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return source_items(str(path), seconds=seconds, rate=rate)


def _robust_on(
    shared_data: Path,
    name: str,
    condition: str,
    seed: int,
    seconds: float = 8.0,
    rate: float | None = None,
):
    """The robust tracker's score on a real capture under one bench condition and seed."""
    base, hz = _capture(shared_data, name, seconds, rate)
    return run("robust", S17, apply_condition(base, condition, hz, seed=seed), hz)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cmu_85_02", "hdm05_bd_05-01_01"])
def test_real_capture_cold_start_clean(shared_data: Path, name: str) -> None:
    base, rate = _capture(shared_data, name, 6.0)
    items = apply_condition(base, "clean", rate)
    robust = run("robust", S17, items, rate)
    paper = run("paper", S17, items, rate)
    assert robust.first_correct_s <= 0.5
    assert robust.correct >= 0.995
    assert robust.correct >= paper.correct


@pytest.mark.slow
def test_real_capture_occlusion_beats_the_paper(shared_data: Path) -> None:
    base, rate = _capture(shared_data, "cmu_85_02", 6.8)
    items = apply_condition(base, "occlusion", rate, seed=1)
    robust = run("robust", S17, items, rate)
    paper = run("paper", S17, items, rate)
    # The fastest capture (a handspring at 4.3 s); the 99.5 % target is not met here yet. 0.86
    # before links across the neck were given the neck's range and unmeasured lengths a
    # guess's tolerance, 0.93 before candidates were chosen among the markers a joint may take
    # (and not among those that coexisted with its own marker).
    assert robust.correct >= 0.96
    assert robust.correct > paper.correct + 0.1


def _lying(items: list, seed: int) -> list:
    """``items`` with the whole scene tipped over: the person lies on the floor (z up)."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(0.0, 2.0 * np.pi)
    # 90 degrees about the room x axis (standing -> lying on the back or front), then a heading
    tip = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ tip
    out = []
    for it in items:
        f = it.inputs
        lift = np.array([0.0, 0.0, 150.0])  # the back on the floor, not under it
        inputs = replace(
            f,
            markers=f.markers @ rot.T + lift,
            body_positions=f.body_positions @ rot.T + lift,
            body_rotations=np.einsum("ij,bjk->bik", rot, f.body_rotations),
        )
        out.append(Item(inputs, it.truth))
    return out


@pytest.mark.parametrize("scenario", ["tpose", "walk"])
def test_a_person_lying_on_the_floor_starts(scenario: str) -> None:
    """The mean pose hangs below the head; lying, the start must find the trunk instead."""
    for seed in (1, 2):
        items, rate = _synth(scenario, 3.0, seed=seed)
        robust = run("robust", S19, _lying(items, seed), rate)
        assert robust.first_correct_s <= 0.5
        assert robust.correct >= 0.99


def test_a_head_body_missing_for_two_seconds_is_carried_by_the_trunk() -> None:
    """The head body drops out for longer than ``lost_after_s`` while the markers stay."""
    items, rate = _synth("walk", 6.0)
    gap = range(int(2.0 * rate), int(4.0 * rate))
    cut = _without_head(items, gap)
    robust = run("robust", S19, cut, rate)
    assert robust.correct >= 0.99
    assert robust.reinits == 0


def test_a_missing_head_body_with_its_trunk_hidden_coasts_from_its_last_pose() -> None:
    """Head body and torso markers gone for 0.5 s, limbs in view: nothing carries the head.

    Its coasted pose must stay where it was, moved at most by its damped last velocity (it used
    to compound frame after frame, reaching km within 0.1 s: numediart_03_rolling).
    """
    items, rate = _synth("walk", 5.0)
    torso = {"l_shoulder", "r_shoulder", "l_pelvis", "r_pelvis"}
    gap = range(int(2.0 * rate), int(2.5 * rate))
    cut = _without_head(_hide(items, torso, gap), gap)
    tracker = make_tracker("robust", S19, rate_hz=rate)
    errors = []
    for f, (it, full) in enumerate(zip(cut, items, strict=True)):
        res = tracker.update(it.inputs)
        if f in gap:
            assert len(res.subjects) == 1
            head = res.subjects[0].positions[0]
            errors.append(np.linalg.norm(head - full.inputs.body_positions[0]))
    # walking at ~1.3 m/s for 0.5 s
    assert max(errors) < 1000.0
    assert run("robust", S19, cut, rate).correct >= 0.99


def test_a_leg_hidden_at_the_start_is_acquired_when_it_appears() -> None:
    """Joints unseen when the subject starts are predicted where the start pose hangs them."""
    items, rate = _synth("walk", 5.0)
    leg = {"l_knee", "l_ankle", "l_foot"}
    cut = _hide(items, leg, range(int(1.0 * rate)))
    robust = run("robust", S19, cut, rate)
    assert robust.correct >= 0.99
    assert robust.longest_wrong <= 3


def _move_marker(items: list[Item], joint: str, toward: str, share: float) -> list[Item]:
    """``joint``'s marker moved ``share`` of the way to ``toward``'s in every frame."""
    out = []
    for it in items:
        inv = {j: m for m, j in it.truth.labels.items()}
        ids = it.inputs.marker_ids.tolist()
        markers = it.inputs.markers.copy()
        if joint in inv and toward in inv:
            a, b = ids.index(inv[joint]), ids.index(inv[toward])
            markers[a] += share * (markers[b] - markers[a])
        out.append(Item(replace(it.inputs, markers=markers), it.truth))
    return out


def _without_head(items: list[Item], frames: range) -> list[Item]:
    """``items`` with no 6DOF body in ``frames``."""
    out = []
    for f, it in enumerate(items):
        if f in frames:
            no_body = replace(
                it.inputs, body_ids=it.inputs.body_ids[:0],
                body_positions=it.inputs.body_positions[:0],
                body_rotations=it.inputs.body_rotations[:0],
            )  # fmt: skip
            it = Item(no_body, it.truth)
        out.append(it)
    return out


def _hide(items: list[Item], joints: set[str], frames: range) -> list[Item]:
    """``items`` with the markers of ``joints`` gone (and out of the truth) in ``frames``."""
    out = []
    for f, it in enumerate(items):
        if f in frames:
            ids = it.inputs.marker_ids
            keep = np.array([it.truth.labels.get(int(m)) not in joints for m in ids], np.bool_)
            inputs = replace(it.inputs, marker_ids=ids[keep], markers=it.inputs.markers[keep])
            labels = {m: j for m, j in it.truth.labels.items() if j not in joints}
            it = Item(inputs, replace(it.truth, labels=labels))
        out.append(it)
    return out


def test_a_joint_unseen_at_the_start_is_acquired_though_shorter_than_its_twin() -> None:
    """Its length is only a guess (the twin's): the left hand marker sits 30 % nearer the
    wrist than the right one, beyond what a measured length tolerates."""
    items, rate = _synth("walk", 5.0)
    hand = {"l_hand", "l_tip"}
    items = _hide(_move_marker(items, "l_hand", "l_wrist", 0.3), hand, range(int(rate)))
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.99
    assert robust.longest_wrong <= 3


@pytest.mark.parametrize(
    ("scenario", "joint", "parent"), [("walk", "l_foot", "l_ankle"), ("wave", "r_hand", "r_wrist")]
)
def test_a_marker_back_while_its_parent_stays_hidden_is_taken(
    scenario: str, joint: str, parent: str
) -> None:
    """The leaf comes back 0.5 s into a 2 s gap of its parent: its distance to the grandparent
    tells it from a stray marker (before, it waited for the parent)."""
    items, rate = _synth(scenario, 5.0)
    items = _hide(items, {parent}, range(int(1.5 * rate), int(3.5 * rate)))
    items = _hide(items, {joint}, range(int(1.5 * rate), int(2.0 * rate)))
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.995
    assert robust.longest_wrong <= 3


def test_a_leaf_never_seen_is_taken_while_its_parent_stays_hidden() -> None:
    """Ankle and foot hidden from the start; the foot comes back at 1 s, the ankle at 2.5 s.
    No grandparent distance was ever measured, but the foot marker lies within the triangle
    the shank and the foot make from the knee (PiG motion: a foot never seen took exactly what
    "not seen" costs, and waited 0.5 s for its ankle)."""
    items, rate = _synth("walk", 4.0)
    items = _hide(items, {"l_ankle"}, range(int(2.5 * rate)))
    items = _hide(items, {"l_foot"}, range(int(1.0 * rate)))
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.995
    assert robust.longest_wrong <= 3


@pytest.mark.slow
def test_a_joint_holding_a_wrong_marker_does_not_bar_its_own(shared_data: Path) -> None:
    """HDM05, occlusion seed 3: the wrist takes the hand's marker for 0.4 s; the unlabeled
    hand marker next to the "hand" must not be remembered as a spare marker that coexisted
    with the hand (it was, before: the hand stayed unlabeled for 5 s, 94.6 %)."""
    base, rate = _capture(shared_data, "hdm05_bd_05-01_01", 8.0)
    items = apply_condition(base, "occlusion", rate, seed=3)
    robust = run("robust", S17, items, rate)
    assert robust.correct >= 0.99


def test_an_occluded_joint_does_not_take_a_marker_that_was_in_view_beside_its_own() -> None:
    """A stray marker under one id from 1 s, 300 mm from the hand, moves onto the hand's place
    when the hand is hidden (2-4 s): it was in view next to the hand's own marker, so it is not
    the hand's (DTrack gives a returning marker a new id). Before, the hand took it (67 %)."""
    items, rate = _synth("wave", 5.0)
    stray = 7_000_000
    out = []
    for f, it in enumerate(items):
        t = f / rate
        inv = {j: m for m, j in it.truth.labels.items()}
        ids = it.inputs.marker_ids.tolist()
        if t >= 1.0 and "l_hand" in inv:
            lift = 300.0 if t < 2.0 else 15.0
            p = it.inputs.markers[ids.index(inv["l_hand"])] + np.array([0.0, 0.0, lift])
            inputs = replace(
                it.inputs,
                markers=np.vstack([it.inputs.markers, p[None]]),
                marker_ids=np.append(it.inputs.marker_ids, stray),
            )
            it = Item(inputs, replace(it.truth, ghosts=(*it.truth.ghosts, stray)))
        out.append(it)
    out = _hide(out, {"l_hand", "l_tip"}, range(int(2.0 * rate), int(4.0 * rate)))
    robust = run("robust", S19, out, rate)
    assert robust.ghosts <= 0.01
    assert robust.correct >= 0.995


def test_a_limb_end_seen_without_its_joint_at_the_start_goes_by_the_twin_limb() -> None:
    """An ankle hidden for the first second: the lone foot marker is the foot's, as the twin
    leg's shank-plus-foot distance says (before, the start gave it to the ankle and the bones
    learned at commit kept it so: 90 %)."""
    items, rate = _synth("walk", 4.0)
    items = _hide(items, {"l_ankle"}, range(int(1.0 * rate)))
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.99
    assert robust.longest_wrong <= 3


@pytest.mark.parametrize(("scenario", "hidden"), [("wave", "r_wrist"), ("reach", "l_elbow")])
def test_a_limb_with_a_joint_hidden_at_the_start_takes_the_twin_limbs_lengths(
    scenario: str, hidden: str
) -> None:
    """A wrist (elbow) hidden for the first second: the markers below it fit the anthropometric
    ranges shifted by one joint as well (hand and tip swapped, or wrist-hand-tip labeled
    hand-tip-nothing); the twin arm, seen whole, says which (before: 90.7 / 94.7 %)."""
    items, rate = _synth(scenario, 4.0)
    items = _hide(items, {hidden}, range(int(1.0 * rate)))
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.99
    assert robust.longest_wrong <= 3


@pytest.mark.slow
def test_an_arm_held_out_at_the_start_with_spares_by_the_chest_is_labeled(
    shared_data: Path,
) -> None:
    """HDM05 (near a T-pose at the start), ghosts seed 2: three spare markers by the chest and
    the right elbow at the first frame. Ranked by the arms-down mean pose, the seven best start
    candidates of the left wrist were torso markers and spares, not its own: the start took
    the chest's markers for the left arm and the arm stayed wrong for the whole capture
    (81.2 %, never fully correct). With ten candidates and deeper branching at the start it is
    right at once."""
    robust = _robust_on(shared_data, "hdm05_bd_05-01_01", "ghosts", seed=2)
    assert robust.first_correct_s <= 0.5
    assert robust.correct >= 0.995


def test_a_seated_start_that_stands_up_is_labeled() -> None:
    """``stand-up`` seed 3 starts seated, the knees at hip height: with the greedy duplicate
    resolution of the start the left pelvis and knee swapped markers until a
    re-initialization 0.67 s later (98.9 %; 88.7 % in the bench). The start now branches on
    duplicates ``Params.start_depth`` deep."""
    items, rate = _synth("stand-up", 8.0, seed=3)
    robust = run("robust", S19, items, rate)
    assert robust.correct >= 0.995


# Real-capture failure modes, each fixed by one change and failing on the code before it:
# id -> (capture, condition, seed, seconds, rate (None: native), least correct share).
_REAL_CASES = {
    # PiG motion, the left wrist hidden at the start: its hand marker started as the wrist, and
    # when the wrist's came back the hand took it, the arm folded back at the wrist for 2.3 s
    # (84.7 %). A limb folded past its joint's max_bend swaps the two markers.
    "a-hand-marker-shifted-to-a-hidden-wrist-swaps-back-when-the-wrist-returns": (
        "btk_pig_motion_flatfoot_full", "occlusion", 5, 8.0, None, 0.92),
    # CMU 85_12, the left pelvis marker hidden at the start: the left wrist's, hanging by the
    # hip, started as the left pelvis, and once the wrist took it back the lengths it taught
    # kept the pelvis' own marker unlabeled for 4 s (91.0 %). A torso joint unseen for 1 s
    # while tracked forgets the lengths it cannot confirm.
    "a-torso-joint-forgets-lengths-a-wrong-start-taught-it": (
        "cmu_85_12", "occlusion", 5, 8.0, None, 0.93),
    # Both hands hidden at the start (PiG motion): with "not seen" at two saturated terms the
    # exact start solve shifted the left arm down a joint (a spare as elbow, the elbow's marker
    # as wrist, the pelvis marker as hand, the wrist's as pelvis) and the wrong lengths it
    # taught kept it (65.8 %). At the start "not seen" costs one saturated term.
    "start-with-both-hands-hidden-does-not-shift-an-arm": (
        "btk_pig_motion_flatfoot_full", "both", 3, 8.0, None, 0.97),
    # In CMU 85_02's handspring the re-identification moved a shoulder's marker, under one id
    # for seconds, to a knee hidden a frame before (the shoulder's stretched torso pairs cost
    # more than "not seen"): 97.1 % before moves obeyed the candidates' rule.
    "re-identification-gives-no-hidden-joint-a-marker-seen-beside-its-own": (
        "cmu_85_02", "occlusion", 1, 6.8, None, 0.98),
    # The left shoulder held a spare for 0.2 s while its own marker sat unlabeled beside it;
    # when the spare went, that marker had been in view since before the shoulder's last
    # measurement, and both the candidates and the re-identification barred it (90.4 %). The
    # marker a joint held before its last is not barred.
    "a-joint-that-held-a-spare-takes-its-own-marker-back": (
        "cmu_85_02", "both", 2, 6.8, 60.0, 0.95),
    # The right pelvis held a spare for 0.1 s while its own marker sat unlabeled beside it,
    # which marked that marker as a spare of the pelvis: unlabeled for 2 s (97.9 %).
    "a-joint-that-held-a-spare-does-not-mark-its-own-as-a-spare": (
        "cmu_85_02", "ghosts", 3, 6.8, 60.0, 0.99),
    # The grown-sigma term was measured against each joint's own tracked noise, so slow joints
    # paid more than fast ones for the same uncertainty; with the subject's median as the
    # floor of that scale the handspring's wrong run is shorter (97.0 % before).
    "occluded-joints-compare-their-uncertainty-on-one-scale": (
        "cmu_85_02", "occlusion", 3, 6.8, 60.0, 0.985),
    # PiG motion, the right pelvis marker hidden at the start: the left pelvis' marker started
    # as the right pelvis, and when the right one came back the left pelvis took it. The
    # lengths the start taught kept the pair mirrored for 2.5 s (86.0 %). A twin pair labeled
    # mirrored for three frames swaps its markers.
    "a-mirrored-pelvis-pair-swaps-back": (
        "btk_pig_motion_flatfoot_full", "occlusion", 67, 8.0, None, 0.95),
    # CMU 85_02 at 60 Hz with ghosts: a pelvis pair swapped back still had the shoulder-to-
    # pelvis diagonals the mirror taught, which priced it as the mirror (88.5 %). A swap
    # forgets the torso pairs of the joints it moves.
    "a-swapped-back-pelvis-forgets-the-diagonals-the-mirror-taught": (
        "cmu_85_02", "both", 80, 6.8, 60.0, 0.92),
    # CMU 85_12: the hidden right ankle took a heel-side spare and kept it by its id once its
    # own marker came back (the state-free solve labeled that one the ankle for 8 frames); the
    # foot, hidden next, took the ankle's marker, and the two stayed swapped for 1.3 s
    # (91.5 %). Re-identification replaces a marker the state-free solve never confirmed.
    # Later the whole left leg is hidden while the subject looks down into a squat: predicted
    # from the pelvis by offsets kept in the head's frame, the leg swung with the nod and the
    # planted ankle's prediction drifted 0.7 m (95.7 %). Limbs keep their offsets in the yaw
    # frame.
    "a-spare-taken-while-the-joints-own-marker-was-hidden-gives-way-to-it": (
        "cmu_85_12", "both", 2, 8.0, 60.0, 0.975),
    # HDM05: knee, ankle and foot hidden, the ankle's marker came back first and the foot took
    # it: floating, with a smaller grown sigma than the ankle's, it paid less for the same
    # marker; the two stayed swapped to the end (96.2 %). An occluded joint pays the growth in
    # every dimension no seen neighbour pins.
    "a-floating-joint-pays-its-growth-in-three-dimensions": (
        "hdm05_bd_05-01_01", "occlusion", 2, 8.0, 60.0, 0.99),
    # CMU 85_12: ankle and foot hidden, the planted foot's marker came back 3 mm from its
    # prediction and 150 mm from the ankle's, at a knee distance that fits the shank; the
    # ankle took it and the pair stayed swapped for 0.8 s (97.5 %). A marker at the child's
    # end of a bone whose both ends are predicted is the child's.
    "a-marker-at-the-child-end-of-a-predicted-bone-is-the-childs": (
        "cmu_85_12", "occlusion", 1, 8.0, 60.0, 0.99),
    # CMU 85_02's handspring, ghosts at 60 Hz: the right pelvis gave up its own marker, under
    # its id and 8 mm from the prediction, for a spare 20 cm away that fit the stretched
    # trunk's pairs better, for 6 frames twice (99.2 %). A joint takes the marker its id
    # reserves for it, or none.
    "a-joint-keeps-the-marker-its-id-reserves-for-it": (
        "cmu_85_02", "ghosts", 1, 6.8, 60.0, 0.998),
    # HDM05, ghosts at 60 Hz: the start took a spare 10 cm from the left toe marker for the
    # foot (the toe marker was its rival); the spare went after 0.2 s, but the foot length it
    # had taught kept the toe marker unlabeled for another 0.8 s (99.2 %). A start marker gone
    # while a rival of it is in view forgets what it taught.
    "a-start-marker-gone-beside-its-rival-forgets-its-lengths": (
        "hdm05_bd_05-01_01", "ghosts", 2, 8.0, 60.0, 0.995),
    # CMU 85_12: a hidden joint's bone across a ball joint (waist or shoulder marker to the next
    # joint) shrinks with a flexion its measured twin shows; with the learned length alone a
    # returning knee was priced out for as long as the flexion lasted (99.5 %). The bone is
    # expected between the learned length and the twin's present ratio.
    "a-hidden-joints-bone-follows-its-twins-flexion": (
        "cmu_85_12", "occlusion", 1, 8.0, None, 0.997),
    # CMU 85_12, the end of the squat: the left leg comes back with the right one hidden, so no
    # twin shows the flexion; waist to knee 312-353 mm against 469 learned standing, the leg
    # stayed unlabeled for 0.4 s and then came back with ankle and foot swapped (97.2 %). A
    # limb-root bone is priced at the length its direction fit gives (`flexion.py`).
    "a-returning-knee-is-priced-at-its-directions-length": (
        "cmu_85_12", "occlusion", 2, 8.0, None, 0.99),
    # CMU 85_02's handspring, 120 Hz: a re-identification move gave the hidden left knee the
    # right shoulder's marker (a trunk diagonal as long as a thigh) and the torso unravelled for
    # 1.5 s (94.5 %). The moves are priced with the limb-root bones at their direction's length,
    # and a thigh pointing up the trunk is far too long.
    "a-re-identification-move-prices-limb-roots-at-their-directions-length": (
        "cmu_85_02", "occlusion", 3, 8.0, None, 0.975),
    # The same handspring later on: the squeezed trunk's torso pairs cost more than "not
    # seen", and a re-identification move gave the left shoulder's marker, confirmed by the
    # state-free solve for seconds, to the hidden left knee for 0.45 s (98.3 %). A move may
    # not leave empty a torso joint whose marker was confirmed for ``lost_after_s``.
    "a-confirmed-torso-marker-stays-with-its-joint": (
        "cmu_85_02", "occlusion", 3, 8.0, None, 0.99),
    # Seed 2 of the same: a move emptied the left shoulder as the trunk squeezed (the state-free
    # solve had left it out for 8 frames, so the guard above did not hold); its track started
    # over, tracking priced its own marker, in view, with the whole growth term, and left it
    # unlabeled for 1.1 s (98.6 %). A torso joint without a track takes the marker the
    # state-free solve gives it.
    "an-untracked-torso-joint-takes-the-state-free-solves-marker": (
        "cmu_85_02", "occlusion", 2, 8.0, None, 0.99),
    # CMU 85_12 seed 23: the left arm came back from its 2 s gap with the wrist and hand
    # markers in the same frame, swapped; the elbow's marker, back 0.26 s later, was a hand's
    # length too far from the "wrist" and stayed unlabeled, and with the elbow unseen no fold
    # could be measured: 2.7 s wrong (91.8 %). The bend is measured from the state-free solve's
    # elbow, and markers back in the same frame may be swapped.
    "a-swapped-wrist-and-hand-back-together-unfold-from-the-state-free-elbow": (
        "cmu_85_12", "occlusion", 23, 8.0, None, 0.99),
    # CMU 85_12 seed 28 with ghosts: the right wrist and hand swapped after a dropout, which kept
    # the elbow's returning marker out (a "wrist" a hand's length too far); the state-free
    # solve labeled all three right, but the swap alone costs the same both ways: 2.2 s wrong
    # (94.7 %). A joint-child swap is judged with the parent the state-free solve gives.
    "a-swapped-wrist-and-hand-are-judged-with-the-state-free-elbow": (
        "cmu_85_12", "both", 28, 8.0, None, 0.985),
    # CMU 85_12 seed 25 at 60 Hz: every joint right in the first two frames, the right ankle
    # hidden in the third, whose start labeling gave the foot's marker to the ankle and
    # committed; the two stayed swapped for 6 s (87.0 %). A start committing on a frame that
    # lost a joint and moved a marker takes last frame's complete labeling.
    "a-start-committing-as-a-joint-hides-keeps-last-frames-labeling": (
        "cmu_85_12", "occlusion", 25, 8.0, 60.0, 0.99),
    # CMU 85_02's handspring, seed 5 at 60 Hz: the squeezed trunk's torso pairs priced the left
    # shoulder's marker, in view under the id the shoulder had held and the state-free solve
    # had confirmed for seconds, above "not seen": unlabeled for 0.65 s (97.2 %). A joint the
    # solve leaves empty keeps the marker its confirmed id continues, where the solve was
    # offered it.
    "a-joint-keeps-the-marker-its-confirmed-id-continues": (
        "cmu_85_02", "occlusion", 5, 6.8, 60.0, 0.99),
    # CMU 85_12, seed 22 at 60 Hz: a re-identification move gave the right wrist's marker,
    # under one id and confirmed by the state-free solve for seconds, to the right elbow and the
    # left hand's to the right wrist; the arm was wrong for 0.5 s (98.3 %). A move may not give
    # away a marker its joint has confirmed for ``lost_after_s``.
    "a-move-does-not-give-away-a-confirmed-marker": (
        "cmu_85_12", "occlusion", 22, 8.0, 60.0, 0.99),
    # PiG motion, the right pelvis marker hidden at the start: the right wrist's marker started
    # as the right pelvis, and once a move gave it back to the wrist, the head distance it had
    # taught the pelvis (33 % long) kept both pelvis markers unlabeled for 2.6 s (86.3 %). A
    # joint whose marker a move gives away forgets what that marker taught it.
    "a-joint-whose-marker-a-move-gives-away-forgets-what-it-taught": (
        "btk_pig_motion_flatfoot_full", "occlusion", 83, 8.0, None, 0.97),
    # PiG motion at 60 Hz, the left wrist hidden at the start: the hand's marker started as the
    # wrist; the hand hidden next, the wrist's marker came back first and the hand took it,
    # then the hand's came back and the wrist took it. The arm stayed folded for 1.8 s, but the
    # hand held the older marker, which the fold repair's age test read as a spare at the wrist
    # (87.6 %). Where the state-free solve confirms the elbow's marker, the age test is waived.
    "a-fold-whose-child-holds-the-older-marker-swaps-back": (
        "btk_pig_motion_flatfoot_full", "occlusion", 81, 8.0, 60.0, 0.93),
    # PiG motion at 60 Hz, the right pelvis hidden at the start: the right wrist's marker
    # started as the pelvis; the state-free solve gave it to the wrist in every frame, but
    # tracking priced that move with the lengths the start taught, and the pelvis' own marker,
    # back at 0.8 s, stayed unlabeled to the end (85.2 %). A move that empties only torso
    # joints the state-free solve never confirmed is adopted once proposed for 1 s.
    "a-torso-joint-the-state-free-solve-never-confirmed-gives-its-marker-away": (
        "btk_pig_motion_flatfoot_full", "occlusion", 90, 8.0, 60.0, 0.94),
    # PiG motion at 60 Hz, the left pelvis, left wrist, left foot and right ankle hidden at the
    # start: the right pelvis' marker started as the left pelvis, the right wrist's as the
    # right pelvis, the right hand's as the wrist, and the lengths they taught kept the left
    # pelvis' own marker, back at 0.6 s, unlabeled for 2 s (60.6 %). Once every joint is in
    # view, the start's own solve labels them right and the subject starts over from it.
    "a-start-shifted-along-hidden-joints-is-redone-on-a-complete-view": (
        "btk_pig_motion_flatfoot_full", "occlusion", 104, 8.0, 60.0, 0.85),
    # PiG motion at 60 Hz, the right ankle hidden at the start: the ankle started on the foot's
    # marker, and when its own came back the foot took it; the lengths the start taught kept
    # the pair swapped to the end (86.9 %). A foot pointing back for 1 s while the subject
    # stands swaps them.
    "an-ankle-and-foot-swapped-by-the-start-swap-back": (
        "btk_pig_motion_flatfoot_full", "occlusion", 130, 8.0, 60.0, 0.93),
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "condition", "seed", "seconds", "rate", "least"),
    list(_REAL_CASES.values()),
    ids=list(_REAL_CASES),
)
def test_real_capture_failure_mode_is_fixed(
    shared_data: Path,
    name: str,
    condition: str,
    seed: int,
    seconds: float,
    rate: float | None,
    least: float,
) -> None:
    robust = _robust_on(shared_data, name, condition, seed=seed, seconds=seconds, rate=rate)
    assert robust.correct >= least


@pytest.mark.slow
def test_real_capture_spares_by_a_hidden_limb_stay_unlabeled(shared_data: Path) -> None:
    """CMU 85_12 under occlusion and ghosts: spare markers showing up by a limb whose joints
    were all hidden were taken by them, a grown sigma costing one log in place of three
    (21.1 % of the ghosts labeled)."""
    robust = _robust_on(shared_data, "cmu_85_12", "both", seed=3, rate=60.0)
    assert robust.ghosts <= 0.15
    assert robust.correct >= 0.98
