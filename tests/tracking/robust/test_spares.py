"""Spare markers on the body next to a joint (LPSI by LASI, a wrist bar), seeded.

The frames are ``replay``'s synthetic walk, perturbed at test time; scoring is per frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.bench_robust import Item, source_items
from protocol.recording import TruthFrame
from service.tracking.factory import make_tracker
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
