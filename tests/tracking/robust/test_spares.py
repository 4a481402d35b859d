"""Spare markers on the body next to a joint (LPSI by LASI, a wrist bar), seeded.

The frames are ``replay``'s synthetic walk, perturbed at test time; scoring is per frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.bench_robust import Item, source_items
from protocol.recording import TruthFrame
from service.tracking.factory import make_tracker
from service.tracking.robust.spares import SpareMemory, recognised_spares
from service.tracking.skeleton import load_skeleton

S19 = load_skeleton("paper-19")
SPARE_ID = 9_000_000


def _spare_at_the_start(
    joint: str, rate: float, seed: int, shift_mm: float
) -> tuple[list[Item], float, int]:
    """The walk with a spare marker exactly on ``joint`` for the first second while the joint's
    own marker sits ``shift_mm`` behind it (a start among spares: the spare is the better fit);
    the spare is gone from 1 s, the own marker stays off the joint for 3 more frames (beyond the
    one-frame gate of the joint, which followed the spare) and is on the joint after that.
    Returns the frames, the rate and the first frame with the own marker back on the joint."""
    items, r = source_items("synth:walk", rate=rate, seconds=2.5, seed=seed)
    with_spare = range(0, int(1.0 * r))
    off = range(0, with_spare.stop + 3)
    out = []
    for f, it in enumerate(items):
        ids = it.inputs.marker_ids
        markers = it.inputs.markers.copy()
        ghosts = tuple(it.truth.ghosts)
        own = [k for k, m in enumerate(ids.tolist()) if it.truth.labels.get(int(m)) == joint]
        if own and f in off:
            k = own[0]
            back = -(it.inputs.body_rotations[0] @ S19.head_axes[1])  # the head's backward
            back[2] = 0.0
            back *= shift_mm / np.linalg.norm(back)
            spare = markers[k].copy()
            markers[k] = markers[k] + back
            if f in with_spare:
                ids = np.append(ids, SPARE_ID)
                markers = np.vstack([markers, spare])
                ghosts = (*ghosts, SPARE_ID)
        inputs = replace(it.inputs, marker_ids=ids, markers=markers)
        truth = TruthFrame(it.truth.frame, dict(it.truth.labels), ghosts, it.truth.subjects)
        out.append(Item(inputs, truth))
    return out, r, off.stop


def _labels_of(joint: str, items: list[Item], rate: float) -> list[int | None]:
    """Per frame, the marker id the robust tracker gives ``joint`` (None: not seen)."""
    tracker = make_tracker("robust", S19, rate_hz=rate)
    j = S19.joints.index(joint)
    out: list[int | None] = []
    for it in items:
        res = tracker.update(it.inputs)
        m = int(res.subjects[0].marker_index[j]) if res.subjects else -1
        out.append(int(it.inputs.marker_ids[m]) if m >= 0 else None)
    return out


def test_a_marker_that_lost_the_start_to_a_spare_is_taken_when_the_spare_goes() -> None:
    """The start's prior cannot tell a spare marker from the joint's own when both fit (PiG
    motion: LPSI and LASI for the left pelvis marker). The marker that lost is not "a spare that
    sat by the joint": when the spare goes, the joint takes its own marker within 3 frames and
    keeps it (before: the joint stayed "not seen" for as long as its marker kept its id)."""
    for joint, seed in (("l_pelvis", 1), ("r_pelvis", 2)):
        items, rate, back = _spare_at_the_start(joint, 120.0, seed, 150.0)
        got = _labels_of(joint, items, rate)
        own = next(m for m, j in items[back].truth.labels.items() if j == joint)
        assert SPARE_ID in got[: back - 3]  # the setup: the start took the spare
        after = got[back + 2 :]  # from the third frame with the marker back on the joint
        assert after
        assert all(m == own for m in after), (joint, after[:10])


# -- the memory of where spare markers sit (``spares.SpareMemory``) ---------------------------

_FLOOR_REL, _FLOOR_MM, _FRAMES = 0.07, 10.0, 5
_SEGMENT = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -400.0], [80.0, 0.0, -420.0]])  # 3 joints
_ON_SEGMENT = np.array([40.0, 60.0, -200.0])  # a spare fixed to them


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Five joints (the first three one rigid segment moved at random, the last two anywhere)
    and the spare on the segment, mm."""
    rot, shift = _rotation(rng), rng.uniform(-1000, 1000, 3)
    joints = np.vstack([_SEGMENT @ rot.T + shift, rng.uniform(-1000, 1000, (2, 3))])
    return joints, _ON_SEGMENT @ rot.T + shift


def _learn(
    memory: SpareMemory, rng: np.random.Generator, spare_id: int, frames: int,
    measured: np.ndarray, t0: float = 0.0, rigid: bool = True, twin: int | None = None,
) -> float:  # fmt: skip
    """``frames`` frames with the spare unlabeled under ``spare_id``, then one without it
    (where joint ``twin``, if given, sits where the spare would)."""
    t = t0
    for _ in range(frames):
        joints, spare = _frame(rng)
        if not rigid:
            spare = rng.uniform(-1000, 1000, 3)
        memory.learn(spare[None], np.array([0]), np.array([spare_id]), joints, measured,
                     _FLOOR_REL, _FLOOR_MM, 2.0, _FRAMES, t)  # fmt: skip
        t += 0.01
    joints, spare = _frame(rng)
    if twin is not None:
        joints[twin] = spare
    memory.learn(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), joints,
                 measured, _FLOOR_REL, _FLOOR_MM, 2.0, _FRAMES, t)  # fmt: skip
    return t


def _recognised(memory: SpareMemory, rng: np.random.Generator, shift_mm: float = 0.0,
                known: tuple[int, ...] = ()) -> dict[int, int]:  # fmt: skip
    joints, spare = _frame(rng)
    markers = np.vstack([spare + np.array([shift_mm, 0.0, 0.0]), joints])
    ids = np.arange(markers.shape[0], dtype=np.int64) + 500
    got, bits = recognised_spares(
        markers, np.ones(markers.shape[0], np.bool_), ids, np.array(known, np.int64), joints,
        np.zeros(joints.shape[0]), np.ones(joints.shape[0], np.bool_), memory.refs,
        memory.dist, memory.tol, memory.not_bits,
    )  # fmt: skip
    return {int(ids[i]): int(b) for i, b in zip(got, bits, strict=True)}


def test_a_spare_learned_under_one_id_is_recognised_under_the_next() -> None:
    rng = np.random.default_rng(1)
    memory = SpareMemory()
    measured = np.array([True, True, True, True, False])
    _learn(memory, rng, 7, 10, measured)
    assert memory.refs.shape[0] == 1
    refs = set(memory.refs[0][memory.refs[0] >= 0].tolist())
    assert refs == {0, 1, 2}  # the segment's joints; joint 3 moved, joint 4 was not measured
    # Under a new id it inherits what it was not: the joints measured beside it.
    assert _recognised(memory, rng) == {500: 0b01111}
    assert _recognised(memory, rng, known=(500,)) == {}  # an id the memory has is not new
    assert _recognised(memory, rng, shift_mm=60.0) == {}  # away from the spare's place


def test_a_joint_whose_marker_sat_where_the_spare_does_is_not_ruled_out() -> None:
    """A marker at the template's place may be that joint's own (a wrist bar's twin)."""
    rng = np.random.default_rng(4)
    memory = SpareMemory()
    _learn(memory, rng, 7, 10, np.ones(5, np.bool_), twin=4)
    assert _recognised(memory, rng) == {500: 0b01111}


def test_a_spare_seen_again_adds_to_one_template() -> None:
    rng = np.random.default_rng(2)
    memory = SpareMemory()
    t = _learn(memory, rng, 7, 10, np.array([True, True, True, True, False]))
    _learn(memory, rng, 8, 10, np.array([True, True, True, False, True]), t0=t)
    assert memory.refs.shape[0] == 1
    assert int(memory.not_bits[0]) == 0b11111


def test_no_template_from_a_marker_that_moves_freely_or_too_briefly_or_got_labeled() -> None:
    rng = np.random.default_rng(3)
    measured = np.ones(5, np.bool_)
    memory = SpareMemory()
    _learn(memory, rng, 7, 20, measured, rigid=False)
    _learn(memory, rng, 8, _FRAMES - 1, measured)
    assert memory.refs.shape[0] == 0
    still = _frame(rng)
    for moving in (False, True):
        # Standing still, every distance is constant: that says nothing about what is rigid.
        # Moving, but labeled in its last frame (not among the unlabeled): the tracker took it
        # for a joint.
        for k in range(10):
            joints, spare = _frame(rng) if moving else still
            idx = np.zeros(0, np.int64) if moving and k == 9 else np.array([0])
            memory.learn(spare[None], idx, np.array([9]), joints, measured, _FLOOR_REL,
                         _FLOOR_MM, 2.0, _FRAMES, 0.0)  # fmt: skip
        memory.learn(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), joints,
                     measured, _FLOOR_REL, _FLOOR_MM, 2.0, _FRAMES, 1.0)  # fmt: skip
    assert memory.refs.shape[0] == 0
