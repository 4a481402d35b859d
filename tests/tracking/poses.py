"""Test poses for the tracking tests: the reference T-pose of a skeleton as a 1.75 m subject.

Not a synthetic-human generator (that is ``replay.synth``): only ``skeleton.tpose`` in 3D,
rotated and moved, with the markers shuffled so labels are not given by order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from service.tracking.skeleton import (
    Skeleton,
    heading_rotation,
    tpose_positions,
)


@dataclass
class Pose:
    """markers (n, 3) shuffled; truth (n,) joint index per marker (-1 = ghost); head body."""

    skeleton: Skeleton
    joints: NDArray[np.float64]  # (J, 3) true joint positions
    markers: NDArray[np.float64]
    truth: NDArray[np.int64]
    head_position: NDArray[np.float64]
    head_rotation: NDArray[np.float64]

    def labels(self) -> NDArray[np.int64]:
        """(J,) the true marker index per joint (-1 for the head)."""
        out = np.full(self.skeleton.n_joints, -1, np.int64)
        for k, j in enumerate(self.truth):
            if j >= 0:
                out[j] = k
        return out


def make_pose(
    skeleton: Skeleton,
    *,
    height: float = 1750.0,
    heading: float = 0.0,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rng: np.random.Generator | None = None,
    noise: float = 0.0,
    ghosts: int = 0,
    joints: NDArray[np.float64] | None = None,
) -> Pose:
    rng = rng if rng is not None else np.random.default_rng(0)
    pos = (
        tpose_positions(skeleton, height, heading=heading, origin=origin)
        if joints is None
        else joints
    )
    body = [j for j in range(skeleton.n_joints) if j != skeleton.head]
    pts = pos[body] + rng.normal(0.0, noise, (len(body), 3)) if noise else pos[body].copy()
    truth = np.array(body, np.int64)
    if ghosts:
        extra = pos[skeleton.head] + rng.uniform(-800, 800, (ghosts, 3)) - [0, 0, 700]
        pts = np.vstack([pts, extra])
        truth = np.concatenate([truth, np.full(ghosts, -1, np.int64)])
    perm = rng.permutation(len(pts))
    return Pose(
        skeleton,
        pos,
        pts[perm],
        truth[perm],
        pos[skeleton.head].copy(),
        heading_rotation(skeleton, heading),
    )


def bend_pose(
    skeleton: Skeleton, joints: NDArray[np.float64], rng: np.random.Generator, amount: float = 0.8
) -> NDArray[np.float64]:
    """(J, 3) the pose with every bone turned by a random rotation (radians up to ``amount``),
    lengths kept: a non-T-pose with the same segment lengths. Bones off the head (the torso)
    turn by at most 0.15 rad: shoulders and pelvis stay on their side."""
    out = joints.copy()
    for j in range(skeleton.n_joints):
        p = int(skeleton.parents[j])
        if p < 0:
            continue
        bone = joints[j] - joints[p]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        limit = 0.15 if p == skeleton.head else amount
        ang = rng.uniform(-limit, limit)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rot = np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k
        out[j] = out[p] + rot @ bone
    return out


def arms_down(skeleton: Skeleton, heading: float = 0.0, height: float = 1750.0) -> Pose:
    """The T-pose with both arms hanging straight down from the shoulders (bone lengths kept)."""
    joints = tpose_positions(skeleton, height, heading=heading)
    for side in ("l_", "r_"):
        chain = [j for j in skeleton.chains.values() if skeleton.joints[j[0]] == side + "shoulder"]
        for arm in chain:
            for j in arm[1:]:
                p = int(skeleton.parents[j])
                bone = np.linalg.norm(
                    tpose_positions(skeleton, height)[j] - tpose_positions(skeleton, height)[p]
                )
                joints[j] = joints[p] - [0.0, 0.0, bone]
    return make_pose(skeleton, joints=joints, heading=heading)
