"""Per-joint motion model of one subject: damped constant velocity, then parent + head offset.

Theory of operation: every joint keeps its last measured position and time, a velocity, the
measured noise of its one-frame prediction (running mean of squared innovations) and its offset
from its parent expressed in the head body's frame. A joint seen last frame is predicted at
constant velocity. An occluded joint's velocity decays (``damping_s``); after ``long_gap_s`` it is
predicted from its parent's prediction plus the remembered head-frame offset, which keeps an
occluded arm with the body when the person turns or walks. The prediction's std grows with the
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
    d = pos[j] - pos[anchor]
    n = np.sqrt(np.sum(d * d))
    if n > 1e-9 and np.isfinite(n):
        pos[j] = pos[anchor] + d * (length / n)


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
        topo: Topology,
        params: Params,
        dt_frame: float,
        reach: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Predicted positions (J, 3) mm, their std (J,) mm and the std of a joint seen last
        frame (J,) mm (the measured one-frame prediction noise) at time ``t`` (s).

        head_pos (3,) and head_rot (3, 3) are this frame's head body (room = R @ body + pos).
        reach (J,) mm bounds the std: the joint's distance along the tree from the head.
        """
        gap = np.maximum(t - self.seen_t, 0.0)
        tau = params.damping_s
        travel = tau * (1.0 - np.exp(-gap / tau))
        pred = self.seen_pos + self.vel * travel[:, None]
        pred[0] = head_pos
        follow = (gap > params.long_gap_s) & self.known
        follow[0] = False
        if follow.any():
            for j in np.flatnonzero(follow):
                pred[j] = pred[topo.parents[j]] + head_rot @ self.offset[j]
        sig0 = params.prediction_sigma0(dt_frame)
        noise = np.sqrt(np.maximum(self.innov, sig0 * sig0))
        grow = params.speed_typ_mm_s * np.maximum(gap - dt_frame, 0.0)
        sigma = np.minimum(np.sqrt(noise * noise + grow * grow), np.maximum(reach, noise))
        never = ~np.isfinite(self.seen_t)
        pred[never] = head_pos
        sigma[never] = reach[never]
        sigma[0] = params.noise_mm
        return pred, sigma, noise

    def update(
        self,
        t: float,
        measured: FloatArray,
        seen: BoolArray,
        ids: IntArray,
        pred: FloatArray,
        head_rot: FloatArray,
        topo: Topology,
        params: Params,
        alpha: float,
    ) -> None:
        """Take this frame's labeling: measured (J, 3) mm where ``seen``, ids (J,) (-1 unseen)."""
        gap = t - self.seen_t
        fresh = seen & (gap < 2.5 * max(t - self.t, 1e-6)) & np.isfinite(self.seen_t)
        e = measured - pred
        e2 = np.einsum("ij,ij->i", e, e) / 3.0
        a = np.where(fresh, alpha, 0.0)
        self.innov = np.where(fresh & (self.innov == 0), e2, (1 - a) * self.innov + a * e2)
        v_new = (measured - self.seen_pos) / np.maximum(gap, 1e-6)[:, None]
        self.vel = np.where(fresh[:, None], 0.5 * v_new + 0.5 * self.vel, self.vel)
        back = seen & ~fresh
        self.vel[back] = 0.0
        decay = np.exp(-max(t - self.t, 0.0) / params.damping_s) if np.isfinite(self.t) else 0.0
        self.vel[~seen] *= decay
        self.seen_pos[seen] = measured[seen]
        self.seen_t[seen] = t
        self.pos = np.where(seen[:, None], measured, pred)
        both = seen & seen[np.maximum(topo.parents, 0)]
        both[0] = False
        if both.any():
            rel = (measured[both] - measured[topo.parents[both]]) @ head_rot  # R^T d per row
            w = np.where(self.known[both], 0.3, 1.0)[:, None]
            self.offset[both] = (1 - w) * self.offset[both] + w * rel
            self.known[both] = True
        self.last_id = np.where(seen, ids, -1)
        self.t = t
