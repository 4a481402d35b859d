"""Motions for the synthetic subject: joint-angle channels as pure functions of absolute time.

Each motion maps ``(t, seed, body)`` to a :class:`replay.body.Pose`; ``t`` is (T,) float64 s on
an absolute timeline, so a stream generated in chunks is seamless, and the same seed gives the
same motion. Random choices (reach targets, the arbitrary start poses of ``stand-up``) come from
keyframes whose values are drawn from ``np.random.default_rng([seed, salt, k])`` for keyframe
``k``: any chunk can evaluate any keyframe without replaying the ones before it.

Every motion is centred on the room origin facing +y; placement (heading and position) is applied
afterwards (:mod:`replay.scene`). ``EXTENT`` gives each motion's horizontal reach (mm) around its
origin so a placement can keep the subject inside the capture volume.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from replay.body import BodyModel, FloatArray, Pose, smooth_noise

MotionFn = Callable[[FloatArray, int, BodyModel], Pose]
Draw = Callable[[np.random.Generator], FloatArray]
D = np.pi / 180.0  # degrees -> rad

WALK_RADIUS = 1100.0  # mm, the walking circle: fits the 2.8 m width of the volume
WALK_SPEED = 1100.0  # mm/s along the circle


def _smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    out: FloatArray = x * x * (3.0 - 2.0 * x)
    return out


def keyframes(t: FloatArray, period: float, seed: int, salt: int, draw: Draw) -> FloatArray:
    """(T, K) values eased between random keyframes at ``t = k * period`` (smoothstep)."""
    k0 = np.floor(t / period).astype(np.int64)
    a, b = _table(k0, seed, salt, draw), _table(k0 + 1, seed, salt, draw)
    f = _smoothstep(t / period - k0)[:, None]
    out: FloatArray = a + (b - a) * f
    return out


def _table(k: FloatArray | NDArray[np.int64], seed: int, salt: int, draw: Draw) -> FloatArray:
    """(T, K): ``draw`` evaluated once per distinct keyframe index in ``k`` (T,), then gathered."""
    ks, inverse = np.unique(np.asarray(k, np.int64), return_inverse=True)
    if len(ks) == 0:
        return np.zeros((0, 0))
    rows = [draw(np.random.default_rng([seed, salt, int(i) & 0x7FFFFFFF])) for i in ks]
    out: FloatArray = np.stack(rows)[inverse.reshape(-1)]
    return out


def _idle(t: FloatArray, seed: int) -> dict[str, FloatArray]:
    """Natural standing sway: ±15 mm, ±3° heading, ±1° lean, head looking around."""
    n = smooth_noise(t * 0.5, seed + 11, 6)
    return {
        "x": 15.0 * n[:, 0],
        "y": 15.0 * n[:, 1],
        "yaw": 3 * D * n[:, 2],
        "lean": 1 * D * n[:, 3],
        "head_yaw": 15 * D * n[:, 4],
        "head_pitch": 8 * D * n[:, 5],
        "l_sh_abd": np.full_like(t, 8 * D),  # arms hang a little away from the hips
        "r_sh_abd": np.full_like(t, 8 * D),
        "l_elbow": np.full_like(t, 12 * D),
        "r_elbow": np.full_like(t, 12 * D),
        "l_knee": np.full_like(t, 3 * D),
        "r_knee": np.full_like(t, 3 * D),
    }


def _pose(t: FloatArray, ch: dict[str, FloatArray]) -> Pose:
    return Pose(t=t, channels=ch)


def tpose(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Arms straight out sideways, held, with breathing sway."""
    ch = _idle(t, seed)
    n = smooth_noise(t, seed + 12, 4)
    ch.update(
        l_sh_abd=(88 + 3 * n[:, 0]) * D,
        r_sh_abd=(88 + 3 * n[:, 1]) * D,
        l_elbow=(4 + 2 * n[:, 2]) * D,
        r_elbow=(4 + 2 * n[:, 3]) * D,
        head_yaw=0.3 * ch["head_yaw"],
        head_pitch=0.3 * ch["head_pitch"],
    )
    return _pose(t, ch)


def walk(t: FloatArray, seed: int, body: BodyModel, phase: float = 0.0) -> Pose:
    """Walking counter-clockwise on a circle of WALK_RADIUS around the origin at ~1.1 m/s."""
    ch = _idle(t, seed)
    theta = phase + WALK_SPEED * t / WALK_RADIUS
    stride = 0.78 * body.height  # a full gait cycle (two steps)
    phi = 2 * np.pi * WALK_SPEED * t / stride
    ch["x"] = WALK_RADIUS * np.cos(theta)
    ch["y"] = WALK_RADIUS * np.sin(theta)
    ch["yaw"] = theta  # the tangent of a CCW circle at angle theta faces theta + 90°, yaw 0 = +y
    for side, off in (("l", 0.0), ("r", np.pi)):
        p = phi + off
        ch[f"{side}_hip_flex"] = (4 + 22 * np.sin(p)) * D
        # The knee flexes in swing, i.e. while the hip moves forward (cos > 0), peaking ~60°.
        ch[f"{side}_knee"] = (6 + 55 * np.clip(np.cos(p - 0.4), 0, None) ** 1.5) * D
        ch[f"{side}_ankle"] = (5 * np.sin(p + 1.0)) * D
        ch[f"{side}_sh_flex"] = (-18 * np.sin(p)) * D  # arms swing against the same-side leg
        ch[f"{side}_elbow"] = (20 + 10 * np.sin(p + np.pi)) * D
        ch[f"{side}_sh_abd"] = np.full_like(t, 10 * D)
    ch["lean"] = ch["lean"] + 4 * D
    ch["head_yaw"] = 0.4 * ch["head_yaw"]
    return _pose(t, ch)


def arm_raise(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """A 12 s cycle: both arms up sideways, then the left, then the right arm up in front."""
    ch = _idle(t, seed)
    c = np.mod(t, 12.0)
    up = np.sin(np.pi * np.mod(t, 4.0) / 4.0) ** 2  # 0 -> 1 -> 0 every 4 s
    both, left, right = c < 4, (c >= 4) & (c < 8), c >= 8
    ch["l_sh_abd"] = ch["l_sh_abd"] + np.where(both, 160 * D * up, 0)
    ch["r_sh_abd"] = ch["r_sh_abd"] + np.where(both, 160 * D * up, 0)
    ch["l_sh_flex"] = np.where(left, 165 * D * up, 0)
    ch["r_sh_flex"] = np.where(right, 165 * D * up, 0)
    ch["l_elbow"] = ch["l_elbow"] * (1 - up)
    ch["r_elbow"] = ch["r_elbow"] * (1 - up)
    return _pose(t, ch)


def wave(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Waving: 6 s with the right hand, 6 s with the left, arm raised, forearm swinging ~2 Hz."""
    ch = _idle(t, seed)
    c = np.mod(t, 12.0)
    for side, active in (("r", c < 6), ("l", c >= 6)):
        local = np.mod(c, 6.0)
        lift = _smoothstep(local / 0.8) * _smoothstep((6.0 - local) / 0.8)
        lift = np.where(active, lift, 0.0)
        swing = 25 * np.sin(2 * np.pi * 2.0 * t)
        ch[f"{side}_sh_abd"] = ch[f"{side}_sh_abd"] + lift * 90 * D
        ch[f"{side}_sh_rot"] = lift * 85 * D
        ch[f"{side}_elbow"] = ch[f"{side}_elbow"] + lift * (55 + swing) * D
        ch[f"{side}_sh_flex"] = lift * 15 * D
    return _pose(t, ch)


def reach(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Reaching for random targets in front, alternating arms, leaning in for the far ones."""

    def draw(rng: np.random.Generator) -> FloatArray:
        flex, abd, lean = rng.uniform(30, 120), rng.uniform(-10, 40), rng.uniform(0, 30)
        return np.array([flex, abd, lean, rng.uniform(-30, 30)]) * D

    ch = _idle(t, seed)
    period = 1.6
    key = keyframes(t, period, seed, 31, draw)
    # Even keyframes are rest poses, odd ones targets: the arm goes out and back each 3.2 s.
    k = np.floor(t / period)
    out_phase = np.where(
        np.mod(k, 2) == 0, _smoothstep(t / period - k), 1 - _smoothstep(t / period - k)
    )
    arm = np.where(np.mod(np.floor(t / (2 * period)), 2) == 0, 0, 1)  # alternate arms
    for idx, side in enumerate(("l", "r")):
        active = (arm == idx) * out_phase
        ch[f"{side}_sh_flex"] = active * key[:, 0]
        ch[f"{side}_sh_abd"] = ch[f"{side}_sh_abd"] + active * key[:, 1]
        ch[f"{side}_elbow"] = ch[f"{side}_elbow"] * (1 - active) + active * 8 * D
    ch["lean"] = ch["lean"] + out_phase * key[:, 2]
    ch["yaw"] = ch["yaw"] + out_phase * key[:, 3] * 0.3
    return _pose(t, ch)


def turn(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Turning in place at ~60°/s with small steps, reversing direction every 8 s."""
    ch = _idle(t, seed)
    c = np.mod(t, 16.0)
    ch["yaw"] = np.where(c < 8, c, 16 - c) * 60 * D + ch["yaw"]
    step = 2 * np.pi * 1.6 * t
    for side, off in (("l", 0.0), ("r", np.pi)):
        lift = np.clip(np.sin(step + off), 0, None)
        ch[f"{side}_hip_flex"] = 18 * D * lift
        ch[f"{side}_knee"] = ch[f"{side}_knee"] + 30 * D * lift
    return _pose(t, ch)


def crouch(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Squatting down and up again every 5 s, arms forward for balance."""
    ch = _idle(t, seed)
    s = np.sin(np.pi * np.mod(t, 5.0) / 5.0) ** 2
    for side in ("l", "r"):
        ch[f"{side}_hip_flex"] = 100 * D * s
        ch[f"{side}_knee"] = ch[f"{side}_knee"] + 125 * D * s
        ch[f"{side}_ankle"] = 25 * D * s
        ch[f"{side}_hip_abd"] = 12 * D * s
        ch[f"{side}_sh_flex"] = 70 * D * s
    ch["lean"] = ch["lean"] + 40 * D * s
    return _pose(t, ch)


def device(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """Using a hand-held device: both hands together in front of the chest, head down."""
    ch = _idle(t, seed)
    n = smooth_noise(t * 2.0, seed + 13, 6)
    look_up = _smoothstep((np.mod(t, 9.0) - 7.0) / 0.4) * _smoothstep((9.0 - np.mod(t, 9.0)) / 0.4)
    for k, side in enumerate(("l", "r")):
        ch[f"{side}_sh_flex"] = (25 + 5 * n[:, k]) * D
        ch[f"{side}_sh_abd"] = (12 + 3 * n[:, k + 2]) * D
        ch[f"{side}_sh_rot"] = -30 * D * np.ones_like(t)  # internal rotation brings hands in
        ch[f"{side}_elbow"] = (95 + 5 * n[:, k + 4]) * D
        ch[f"{side}_wrist"] = (10 * np.sin(2 * np.pi * 3.1 * t + k)) * D  # thumbs typing
        ch[f"{side}_finger"] = np.full_like(t, 30 * D)
    ch["head_pitch"] = (35 * (1 - look_up)) * D + 0.3 * ch["head_pitch"]
    return _pose(t, ch)


def stand_up(t: FloatArray, seed: int, body: BodyModel) -> Pose:
    """From an arbitrary random pose (sitting, bent, arms anywhere) to standing, every 8 s.

    Each 8 s cycle starts in a new random pose, rises to standing in 2.5 s, stands, and falls into
    the next cycle's pose in the last 2 s.
    """
    names = (
        "lean", "l_hip_flex", "r_hip_flex", "l_knee", "r_knee", "l_sh_flex", "r_sh_flex",
        "l_sh_abd", "r_sh_abd", "l_elbow", "r_elbow", "head_pitch",
    )  # fmt: skip

    def draw(rng: np.random.Generator) -> FloatArray:
        hip = rng.uniform(0, 100)
        lo = np.array([0, hip, hip * 0.5, hip * 0.8, hip * 0.4, -30, -30, 0, 0, 0, 0, -20])
        hi = np.array([60, hip, 100, 130, 130, 150, 150, 100, 100, 130, 130, 40])
        return rng.uniform(lo, hi) * D

    ch = _idle(t, seed)
    k = np.floor(t / 8.0)
    c = t - 8.0 * k
    this = _table(k, seed, 41, draw)
    nxt = _table(k + 1, seed, 41, draw)
    rise = _smoothstep(c / 2.5)  # random pose -> standing
    fall = _smoothstep((c - 6.0) / 2.0)  # standing -> the next random pose
    for i, name in enumerate(names):
        stand = ch.get(name, np.zeros_like(t))
        ch[name] = np.where(
            c < 6.0, this[:, i] + (stand - this[:, i]) * rise, stand + (nxt[:, i] - stand) * fall
        )
    return _pose(t, ch)


MOTIONS: dict[str, MotionFn] = {
    "tpose": tpose,
    "walk": walk,
    "arm-raise": arm_raise,
    "wave": wave,
    "reach": reach,
    "turn": turn,
    "crouch": crouch,
    "device": device,
    "stand-up": stand_up,
}

#: mm, horizontal radius around the motion's origin that the subject's markers can reach.
EXTENT: dict[str, float] = {name: 1000.0 for name in MOTIONS} | {"walk": WALK_RADIUS + 950.0}
