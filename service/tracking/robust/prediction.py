"""Per-joint motion model of one subject: damped constant velocity, then parent + head offset.

Theory of operation: every joint keeps its last measured position and time, a velocity, the
measured noise of its one-frame prediction (running mean of squared innovations) and its offset
from its parent: a torso joint's (a child of the head) in the head body's frame, every other
joint's in the head's yaw frame (its heading on the floor). A joint seen last frame is predicted
at constant velocity. An occluded joint's velocity decays (``damping_s``); after ``long_gap_s`` it
is predicted from its parent's prediction plus the remembered offset, which keeps an occluded arm
with the body when the person turns or walks. Limbs keep their heading and gravity, not the
head's pitch and roll: in the head's frame a person looking down into a squat swung a hidden leg
with the nod, and put its planted ankle 0.7 m off (CMU 85_12). The prediction's std grows with the
time unseen (``speed_typ_mm_s``) up to the joint's reach from the torso. Finally predicted
joints are moved onto their bone lengths (:func:`keep_bones`), so reported positions stay
plausible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.params import Params
from service.tracking.robust.topology import Topology

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

ATTACK = 0.5  # weight of a prediction error above the current noise: half-way in one frame


@numba.njit(cache=True)
def keep_bones(
    pos: FloatArray,
    seen: BoolArray,
    parents: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    bone_len: FloatArray,
    iterations: int,
) -> None:
    """Move unseen joints of ``pos`` (J, 3) mm onto their bone lengths, in place.

    Each pass puts an unseen joint at its bone length from a seen child (if any), then from its
    parent (FABRIK-like); seen joints never move.
    """
    nj = parents.shape[0]
    for _ in range(iterations):
        for j in range(1, nj):
            if seen[j]:
                continue
            for ci in range(child_start[j], child_start[j + 1]):
                k = child_list[ci]
                if seen[k]:
                    _place(pos, j, k, bone_len[k])
            _place(pos, j, parents[j], bone_len[j])


@numba.njit(cache=True)
def _place(pos: FloatArray, j: int, anchor: int, length: float) -> None:
    # Element by element, in the order of ``d = pos[j] - pos[anchor]; np.sum(d * d)``: the
    # same bits, without the four temporary arrays (a heap allocation each, ~50 a frame).
    d0 = pos[j, 0] - pos[anchor, 0]
    d1 = pos[j, 1] - pos[anchor, 1]
    d2 = pos[j, 2] - pos[anchor, 2]
    n = np.sqrt(0.0 + d0 * d0 + d1 * d1 + d2 * d2)
    if n > 1e-9 and np.isfinite(n):
        s = length / n
        pos[j, 0] = pos[anchor, 0] + d0 * s
        pos[j, 1] = pos[anchor, 1] + d1 * s
        pos[j, 2] = pos[anchor, 2] + d2 * s


@dataclass(slots=True)
class MotionModel:
    """Motion state of one subject's joints.

    pos : (J, 3) mm, current estimate; vel : (J, 3) mm/s; seen_pos : (J, 3) mm last measured
    seen_t : (J,) s last measured (-inf: never); innov : (J,) mm^2 per-axis prediction noise
    offset : (J, 3) mm, joint minus parent in the head frame; known : (J,) offset valid
    last_id : (J,) DTrack id of the marker last frame (-1: none)
    """

    pos: FloatArray
    vel: FloatArray
    seen_pos: FloatArray
    seen_t: FloatArray
    innov: FloatArray
    offset: FloatArray
    known: BoolArray
    last_id: IntArray
    t: float

    @classmethod
    def empty(cls, n_joints: int) -> MotionModel:
        z = np.zeros((n_joints, 3))
        return cls(
            pos=z.copy(), vel=z.copy(), seen_pos=z.copy(),
            seen_t=np.full(n_joints, -np.inf), innov=np.zeros(n_joints), offset=z.copy(),
            known=np.zeros(n_joints, np.bool_), last_id=np.full(n_joints, -1, np.int64),
            t=-np.inf,
        )  # fmt: skip

    def predict(
        self,
        t: float,
        head_pos: FloatArray,
        head_rot: FloatArray,
        yaw: FloatArray,
        topo: Topology,
        params: Params,
        dt_frame: float,
        reach: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Predicted positions (J, 3) mm, their std (J,) mm and the std of a joint seen last
        frame (J,) mm (the measured one-frame prediction noise) at time ``t`` (s).

        head_pos (3,) and head_rot (3, 3) are this frame's head body (room = R @ body + pos),
        yaw (3, 3) its yaw frame.
        reach (J,) mm bounds the std: the joint's distance along the tree from the head.
        """
        sig0 = params.prediction_sigma0(dt_frame)
        pred: FloatArray
        sigma: FloatArray
        noise: FloatArray
        pred, sigma, noise = predict_joints(
            float(t), self.seen_pos, self.seen_t, self.vel, self.innov, self.offset, self.known,
            head_pos, head_rot, yaw, topo.parents, reach, float(params.damping_s),
            float(params.long_gap_s), float(sig0), float(params.speed_typ_mm_s),
            float(dt_frame), float(params.noise_mm),
        )  # fmt: skip
        return pred, sigma, noise

    def update(
        self,
        t: float,
        measured: FloatArray,
        seen: BoolArray,
        ids: IntArray,
        pred: FloatArray,
        head_rot: FloatArray,
        yaw: FloatArray,
        topo: Topology,
        params: Params,
        alpha: float,
    ) -> None:
        """Take this frame's labeling: measured (J, 3) mm where ``seen``, ids (J,) (-1 unseen);
        head_rot (3, 3) the head body, yaw (3, 3) its yaw frame (:func:`init.yaw_frame`).

        One compiled pass (:func:`update_motion`); ``pos`` becomes a new array.
        """
        self.pos = np.empty_like(self.pos)
        update_motion(
            float(t), float(self.t), measured, seen, ids, pred, head_rot, yaw, topo.parents,
            float(params.damping_s), float(alpha), self.pos, self.vel, self.seen_pos,
            self.seen_t, self.innov, self.offset, self.known, self.last_id,
        )  # fmt: skip
        self.t = t


@numba.njit(cache=True)
def update_motion(
    t: float,
    t_prev: float,
    measured: FloatArray,
    seen: BoolArray,
    ids: IntArray,
    pred: FloatArray,
    head_rot: FloatArray,
    yaw: FloatArray,
    parents: IntArray,
    damping_s: float,
    alpha: float,
    pos: FloatArray,
    vel: FloatArray,
    seen_pos: FloatArray,
    seen_t: FloatArray,
    innov: FloatArray,
    offset: FloatArray,
    known: BoolArray,
    last_id: IntArray,
) -> None:
    """The motion model's update, in place (see :meth:`MotionModel.update`).

    A joint seen now and at the previous frame (gap < 2.5 frame steps) updates its prediction
    noise (running mean of the squared innovation per axis, weight ``alpha``) and its velocity
    (half the new finite difference); a joint seen again after a gap restarts at zero velocity;
    an unseen joint's velocity decays with ``damping_s``. Offsets to the parent (a torso joint's
    in the head frame, room = R @ body; the others' in the yaw frame) are blended 0.3 towards
    each measurement with both ends seen.
    """
    nj = parents.shape[0]
    step = max(t - t_prev, 1e-6)
    decay = np.exp(-max(t - t_prev, 0.0) / damping_s) if np.isfinite(t_prev) else 0.0
    for j in range(nj):
        if seen[j]:
            gap = t - seen_t[j]
            if np.isfinite(seen_t[j]) and gap < 2.5 * step:
                e2 = 0.0
                for c in range(3):
                    e = measured[j, c] - pred[j, c]
                    e2 += e * e
                e2 /= 3.0
                # Fast attack, slow release: a sudden manoeuvre (a handspring's take-off) makes
                # errors of several sigma in a row, and a noise that needed ~learn_window_s to
                # follow them priced the whole trunk out of its own markers.
                a = alpha if e2 <= innov[j] else max(alpha, ATTACK)
                innov[j] = e2 if innov[j] == 0 else (1.0 - a) * innov[j] + a * e2
                g = max(gap, 1e-6)
                for c in range(3):
                    vel[j, c] = 0.5 * (measured[j, c] - seen_pos[j, c]) / g + 0.5 * vel[j, c]
            else:
                vel[j, :] = 0.0
            seen_pos[j, :] = measured[j]
            seen_t[j] = t
            pos[j, :] = measured[j]
            last_id[j] = ids[j]
        else:
            for c in range(3):
                vel[j, c] *= decay
            pos[j, :] = pred[j]
            last_id[j] = -1
    for j in range(1, nj):
        p = parents[j]
        if p < 0 or not (seen[j] and seen[p]):
            continue
        w = 0.3 if known[j] else 1.0
        rot = head_rot if p == 0 else yaw
        for c in range(3):
            rel = 0.0
            for r in range(3):
                rel += (measured[j, r] - measured[p, r]) * rot[r, c]
            offset[j, c] = (1.0 - w) * offset[j, c] + w * rel
        known[j] = True


@numba.njit(cache=True)
def predict_joints(
    t: float,
    seen_pos: FloatArray,
    seen_t: FloatArray,
    vel: FloatArray,
    innov: FloatArray,
    offset: FloatArray,
    known: BoolArray,
    head_pos: FloatArray,
    head_rot: FloatArray,
    yaw: FloatArray,
    parents: IntArray,
    reach: FloatArray,
    damping_s: float,
    long_gap_s: float,
    sig0: float,
    speed_typ: float,
    dt_frame: float,
    noise_mm: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The prediction of :meth:`MotionModel.predict` in one pass (parents before children)."""
    nj = parents.shape[0]
    pred = np.empty((nj, 3))
    sigma = np.empty(nj)
    noise = np.empty(nj)
    for j in range(nj):
        gap = max(t - seen_t[j], 0.0)
        travel = damping_s * (1.0 - np.exp(-gap / damping_s))
        if j == 0:
            pred[j, :] = head_pos
        elif gap > long_gap_s and known[j]:
            p = parents[j]
            rot = head_rot if p == 0 else yaw
            for c in range(3):
                rel = 0.0
                for r in range(3):
                    rel += rot[c, r] * offset[j, r]
                pred[j, c] = pred[p, c] + rel
        else:
            for c in range(3):
                pred[j, c] = seen_pos[j, c] + vel[j, c] * travel
        nz = np.sqrt(max(innov[j], sig0 * sig0))
        noise[j] = nz
        grow = speed_typ * max(gap - dt_frame, 0.0)
        sigma[j] = min(np.sqrt(nz * nz + grow * grow), max(reach[j], nz))
    for j in range(nj):  # after the pass: a child may follow a never-seen parent's old estimate
        if not np.isfinite(seen_t[j]):
            if not known[j]:  # no offset either (a start pose's guess gives one)
                pred[j, :] = head_pos
            sigma[j] = reach[j]
    sigma[0] = noise_mm
    return pred, sigma, noise
