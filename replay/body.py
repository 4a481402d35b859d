"""A parametric human at marker level: anthropometry, forward kinematics, skin wobble.

Theory of operation: the paper's skeleton (paper-19) is a tree of *markers*, not of anatomical
joint centres, so the model is built directly on marker positions. A :class:`BodyModel` holds
marker-to-marker lengths derived from body height with standard anthropometric ratios (Drillis &
Contini 1966, as tabulated by Winter, *Biomechanics and Motor Control of Human Movement*), scaled
so the mean segment lengths match those measured on real captures (../shared/data/README.md).
:func:`pose_markers` turns per-frame joint angles (a :class:`Pose`) into marker positions in one
vectorised pass over all frames; the pelvis height is chosen per frame so the lowest foot
marker rests on the floor, which gives a natural pelvis bob when walking and lowers the body in a
crouch without any extra kinematics.

Skin markers slide over bones: the distal marker of each segment is placed at
``length * (1 + amplitude * w(t))`` along the segment, ``w`` a smooth bounded noise in [-1, 1]
(:func:`smooth_noise`, a function of absolute time so chunks join seamlessly). The amplitudes in
:data:`WOBBLE` are those seen in real data: about ±12 % for shoulder-elbow and pelvis-knee, ±4 % for
forearm and shank.

Frames: room x/y on the floor, z up, mm. The subject's own frame is x right, y forward, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: The 18 marker joints of paper-19 plus the head (the 6DOF body), in skeleton order.
JOINTS: tuple[str, ...] = (
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "l_hand",
    "l_tip",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "r_hand",
    "r_tip",
    "l_pelvis",
    "l_knee",
    "l_ankle",
    "l_foot",
    "r_pelvis",
    "r_knee",
    "r_ankle",
    "r_foot",
)
J = {name: i for i, name in enumerate(JOINTS)}
#: Parent index per joint (the paper-19 tree): arms and pelvis markers hang off the head.
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 0, 15, 16, 17)

#: Nominal marker-to-marker lengths as fractions of body height (Drillis/Contini/Winter ratios,
#: adjusted from joint centres to skin-marker sites so a 1.75 m subject matches real captures).
RATIOS: dict[str, float] = {
    "upper_arm": 0.174,  # shoulder (acromion) - elbow (lat. epicondyle): ~305 mm at 1.75 m
    "forearm": 0.146,  # elbow - wrist (radial styloid)
    "hand": 0.060,  # wrist - back of hand (3rd metacarpal)
    "finger": 0.050,  # back of hand - fingertip
    "thigh": 0.268,  # pelvis (ASIS) - knee (lat. epicondyle)
    "shank": 0.246,  # knee - ankle (lat. malleolus)
    "foot": 0.088,  # ankle - toe (2nd metatarsal head)
    "shoulder_width": 0.180,  # acromion to acromion
    "pelvis_width": 0.130,  # ASIS to ASIS
    "trunk": 0.268,  # ASIS line to acromion line, vertical
    "neck": 0.110,  # acromion line to the head body's origin (head centre)
    "ankle_height": 0.040,  # lateral malleolus above the floor
}

#: Relative amplitude of the skin-marker length wobble per segment (see module docstring).
WOBBLE: dict[str, float] = {
    "upper_arm": 0.12,
    "forearm": 0.04,
    "hand": 0.05,
    "finger": 0.04,
    "thigh": 0.12,
    "shank": 0.04,
    "foot": 0.03,
}

#: (segment, proximal joint, distal joint) for every length-wobbled chain segment.
SEGMENTS: tuple[tuple[str, str, str], ...] = tuple(
    (seg, f"{side}_{a}", f"{side}_{b}")
    for side in ("l", "r")
    for seg, a, b in (
        ("upper_arm", "shoulder", "elbow"),
        ("forearm", "elbow", "wrist"),
        ("hand", "wrist", "hand"),
        ("finger", "hand", "tip"),
        ("thigh", "pelvis", "knee"),
        ("shank", "knee", "ankle"),
        ("foot", "ankle", "foot"),
    )
)

TOE_HEIGHT = 25.0  # mm, toe marker centre above the floor when the foot is flat
PROXIMAL_WOBBLE = 12.0  # mm, amplitude of the shoulder/pelvis markers' slide over the trunk

#: Pose channels (radians unless noted); missing channels default to 0.
CHANNELS: tuple[str, ...] = (
    "x",  # mm, pelvis centre in the room
    "y",  # mm
    "yaw",  # heading about +z; 0 faces +y
    "lean",  # trunk flexion forward at the hips
    "side",  # trunk lateral bend, positive to the subject's right
    "head_yaw",
    "head_pitch",  # positive looks down
    *(
        f"{side}_{dof}"
        for side in ("l", "r")
        for dof in (
            "sh_flex",  # shoulder flexion: arm forward
            "sh_abd",  # shoulder abduction: arm sideways
            "sh_rot",  # external rotation about the upper-arm axis
            "elbow",  # elbow flexion
            "wrist",  # wrist flexion
            "finger",  # finger flexion
            "hip_flex",  # thigh forward
            "hip_abd",  # thigh outward
            "knee",  # knee flexion
            "ankle",  # dorsiflexion (toes up)
        )
    ),
)


@dataclass(frozen=True, slots=True)
class Pose:
    """Joint angles over T frames: ``channels[name]`` is (T,) float64 (rad, or mm for x/y)."""

    t: FloatArray
    channels: dict[str, FloatArray] = field(default_factory=dict)

    def get(self, name: str) -> FloatArray:
        value = self.channels.get(name)
        return np.zeros_like(self.t) if value is None else value


@dataclass(frozen=True, slots=True)
class BodyModel:
    """One subject's dimensions.

    height : mm, standing height (top of head)
    lengths : segment name -> mm (keys of :data:`RATIOS`)
    wobble_seed : seeds the subject's skin-marker wobble
    """

    height: float
    lengths: dict[str, float]
    wobble_seed: int

    @classmethod
    def random(cls, rng: np.random.Generator, height: float | None = None) -> BodyModel:
        """A subject with height ~ U(1550, 1950) mm and each ratio scaled by N(1, 0.04) (±8 %)."""
        h = float(rng.uniform(1550.0, 1950.0)) if height is None else float(height)
        scale = np.clip(rng.normal(1.0, 0.04, len(RATIOS)), 0.92, 1.08)
        # Left and right share a length: asymmetry comes from the wobble, as on real subjects.
        lengths = {k: h * r * float(s) for (k, r), s in zip(RATIOS.items(), scale, strict=True)}
        return cls(height=h, lengths=lengths, wobble_seed=int(rng.integers(2**31)))

    def nominal_lengths(self) -> dict[tuple[str, str], tuple[float, float]]:
        """(proximal, distal) -> (nominal mm, relative wobble amplitude) for every segment."""
        return {(a, b): (self.lengths[s], WOBBLE[s]) for s, a, b in SEGMENTS}


def smooth_noise(t: FloatArray, seed: int, channels: int) -> FloatArray:
    """(T, channels) float64 in [-1, 1]: a sum of three sinusoids per channel (0.1-1.2 Hz).

    A pure function of absolute time ``t`` (s), so consecutive chunks join without a seam.
    """
    rng = np.random.default_rng([seed, 7919])
    freq = rng.uniform(0.1, 1.2, (3, channels))
    phase = rng.uniform(0.0, 2 * np.pi, (3, channels))
    amp = rng.uniform(0.3, 1.0, (3, channels))
    amp /= amp.sum(axis=0)  # the sum of |amp| is 1, so the result stays within [-1, 1]
    arg = 2 * np.pi * freq[None] * t[:, None, None] + phase[None]
    out: FloatArray = (amp[None] * np.sin(arg)).sum(axis=1)
    return out


def rotation(axis: int, angle: FloatArray) -> FloatArray:
    """(T, 3, 3) right-handed rotations by ``angle`` (T,) rad about room axis 0=x, 1=y, 2=z."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = ((1, 2), (2, 0), (0, 1))[axis]
    r = np.zeros((*angle.shape, 3, 3))
    r[..., axis, axis] = 1.0
    r[..., i, i] = c
    r[..., j, j] = c
    r[..., i, j] = -s
    r[..., j, i] = s
    return r


def _apply(r: FloatArray, v: FloatArray | tuple[float, float, float]) -> FloatArray:
    """(T, 3): each (3, 3) of ``r`` (T, 3, 3) applied to ``v`` (3,) or (T, 3)."""
    vec = np.asarray(v, np.float64)
    if vec.ndim == 1:
        out: FloatArray = r @ vec
        return out
    res: FloatArray = np.einsum("tij,tj->ti", r, vec)
    return res


DOWN = (0.0, 0.0, -1.0)
FOOT_DIR = (0.0, 0.95, -0.31)  # ankle -> toe marker on a flat foot (toe lower than malleolus)


def pose_markers(body: BodyModel, pose: Pose) -> tuple[FloatArray, FloatArray]:
    """Marker positions and head rotations for every frame of ``pose``.

    Returns ``(positions, head_rotation)``: (T, 19, 3) float64 mm in :data:`JOINTS` order (index
    0 is the head body's origin) and (T, 3, 3) float64 with ``room = R @ body + position`` and the
    head body's x/y/z = the subject's right/forward/up.
    """
    t = pose.t
    n = len(t)
    g = pose.get
    L = body.lengths
    w = smooth_noise(t, body.wobble_seed, len(SEGMENTS) + 12)
    wobble = {
        (a, b): 1.0 + WOBBLE[s] * w[:, k] for k, (s, a, b) in enumerate(SEGMENTS)
    }  # (T,) length factor per segment
    # The shoulder markers slide over the trunk by up to PROXIMAL_WOBBLE; the pelvis markers
    # (on the bony ASIS) by a quarter of that, before the thigh wobble moves them (_wobble_leg).
    prox = (
        PROXIMAL_WOBBLE
        * w[:, len(SEGMENTS) :].reshape(n, 4, 3)
        * np.array([1, 1, 0.25, 0.25])[None, :, None]
    )

    yaw = rotation(2, g("yaw"))
    trunk = yaw @ rotation(0, -g("lean")) @ rotation(1, g("side"))
    pelvis = yaw @ rotation(0, -0.3 * g("lean"))  # the pelvis tilts a little with the trunk
    out = np.zeros((n, len(JOINTS), 3))

    shoulder_mid = _apply(trunk, (0.0, -0.02 * body.height, L["trunk"]))
    head_rot = trunk @ rotation(2, g("head_yaw")) @ rotation(0, -g("head_pitch"))
    out[:, J["head"]] = shoulder_mid + _apply(head_rot, (0.0, 0.02 * body.height, L["neck"]))
    for k, (side, sign) in enumerate((("l", -1.0), ("r", 1.0))):
        sh = shoulder_mid + _apply(trunk, (sign * L["shoulder_width"] / 2, 0.0, 0.0))
        out[:, J[f"{side}_shoulder"]] = sh + prox[:, k]
        pel = _apply(pelvis, (sign * L["pelvis_width"] / 2, 0.0, 0.0))
        out[:, J[f"{side}_pelvis"]] = pel + prox[:, k + 2]
        _arm(out, body, pose, trunk, side, sign, wobble)
        _leg(out, body, pose, yaw, side, sign)

    # Ground the lowest foot marker: pelvis height = what keeps min(ankle, toe) on the floor,
    # computed on the nominal legs so skin wobble never moves the whole body.
    lowest = np.minimum(
        np.minimum(out[:, J["l_ankle"], 2], out[:, J["r_ankle"], 2]) - L["ankle_height"],
        np.minimum(out[:, J["l_foot"], 2], out[:, J["r_foot"], 2]) - TOE_HEIGHT,
    )
    out[:, :, 2] -= lowest[:, None]
    for side in ("l", "r"):
        _wobble_leg(out, side, wobble)
    out[:, :, 0] += g("x")[:, None]
    out[:, :, 1] += g("y")[:, None]
    return out, head_rot


def _arm(
    out: FloatArray,
    body: BodyModel,
    pose: Pose,
    trunk: FloatArray,
    side: str,
    sign: float,
    wobble: dict[tuple[str, str], FloatArray],
) -> None:
    """Fill elbow, wrist, hand, tip of one arm in ``out`` (relative to the pelvis centre)."""
    g, L = pose.get, body.lengths
    # Abduction: Ry(+a) swings (0,0,-1) to the left, so the right arm uses -a; likewise the
    # external rotation, so that positive values mean the same anatomical motion on both sides.
    upper = (
        trunk
        @ rotation(0, g(f"{side}_sh_flex"))
        @ rotation(1, -sign * g(f"{side}_sh_abd"))
        @ rotation(2, -sign * g(f"{side}_sh_rot"))
    )
    fore = upper @ rotation(0, g(f"{side}_elbow"))
    hand = fore @ rotation(0, g(f"{side}_wrist"))
    tip = hand @ rotation(0, g(f"{side}_finger"))
    prev = out[:, J[f"{side}_shoulder"]]
    for frame, seg, joint in (
        (upper, "upper_arm", "elbow"),
        (fore, "forearm", "wrist"),
        (hand, "hand", "hand"),
        (tip, "finger", "tip"),
    ):
        name = f"{side}_{joint}"
        parent = JOINTS[PARENTS[J[name]]]
        length = L[seg] * wobble[(parent, name)]
        prev = prev + _apply(frame, DOWN) * length[:, None]
        out[:, J[name]] = prev


def _leg(
    out: FloatArray, body: BodyModel, pose: Pose, yaw: FloatArray, side: str, sign: float
) -> None:
    """Fill knee, ankle, foot of one leg in ``out`` with *nominal* lengths (no wobble yet)."""
    g, L = pose.get, body.lengths
    thigh = yaw @ rotation(0, g(f"{side}_hip_flex")) @ rotation(1, -sign * g(f"{side}_hip_abd"))
    shank = thigh @ rotation(0, -g(f"{side}_knee"))
    foot = shank @ rotation(0, g(f"{side}_ankle"))
    prev = out[:, J[f"{side}_pelvis"]]
    for frame, seg, joint, direction in (
        (thigh, "thigh", "knee", DOWN),
        (shank, "shank", "ankle", DOWN),
        (foot, "foot", "foot", FOOT_DIR),
    ):
        unit = np.asarray(direction) / np.linalg.norm(direction)
        prev = prev + _apply(frame, unit) * L[seg]
        out[:, J[f"{side}_{joint}"]] = prev


def _wobble_leg(out: FloatArray, side: str, wobble: dict[tuple[str, str], FloatArray]) -> None:
    """Apply the skin wobble to a grounded leg from the ankle *upwards* (and out to the toe).

    Done this way round because leg wobble propagated down the chain would lift and drop the
    whole body by the thigh's +-12 %; upwards, the ankle stays put, the knee marker slides along
    the shank and the pelvis marker along the thigh, and every segment keeps its own wobble.
    """
    pelvis, knee, ankle, foot = (J[f"{side}_{j}"] for j in ("pelvis", "knee", "ankle", "foot"))
    nominal = out[:, [pelvis, knee, ankle, foot]].copy()
    out[:, foot] = nominal[:, 2] + (nominal[:, 3] - nominal[:, 2]) * _f(wobble, ankle, foot)
    out[:, knee] = nominal[:, 2] + (nominal[:, 1] - nominal[:, 2]) * _f(wobble, knee, ankle)
    out[:, pelvis] = out[:, knee] + (nominal[:, 0] - nominal[:, 1]) * _f(wobble, pelvis, knee)


def _f(wobble: dict[tuple[str, str], FloatArray], a: int, b: int) -> FloatArray:
    return wobble[(JOINTS[a], JOINTS[b])][:, None]
