"""Anthropometric input for the tree initializer (paper 4.3): 13 measurements -> segment lengths.

The paper measures 13 values on the subject's right side and derives the reference length of
every skeleton segment from them, "mainly using the theorem of Pythagoras" (upper and lower arm
are given directly). Users without a tape measure get all 13 estimated from body height alone,
with the standard segment ratios of Drillis & Contini (1966) as tabulated by Winter
(*Biomechanics and Motor Control of Human Movement*); body height itself comes from the head
body's height above the floor.

A measurement file is TOML or JSON with one number (mm) per key::

    body_length = 1750              # stature, floor to vertex
    acromial_height = 1430          # floor to acromion (shoulder marker)
    iliocristal_height = 1000       # floor to the iliac crest / front waist marker
    shoulder_width = 350            # acromion to acromion
    pelvic_width = 230              # between the two pelvis markers
    merion_laterale_height = 500    # floor to the lateral knee joint line (knee marker)
    supratarsale_fibulare_height = 70   # floor to the lateral ankle marker
    hand_length = 190               # wrist crease to fingertip
    forward_range_of_hand = 770     # back to fingertip, arm forward
    forward_grasping_range_of_hand = 690    # back to grip centre, arm forward
    foot_length = 265
    upper_arm_length = 325
    lower_arm_length = 255

Skin markers are not joint centres, so every reference length comes with a tolerance: ±15 % on
shoulder-elbow and pelvis-knee (they swing by up to ±50 mm in motion), ±5 % plus a floor on the
others (see ../shared/data/README.md).
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from service.tracking.skeleton import Skeleton

# Fraction of stature (Drillis & Contini 1966 / Winter 2009, Fig. 4.1; shoulder and pelvis
# widths as marker distances, i.e. acromion-acromion and ASIS-ASIS rather than body breadth).
STATURE_RATIOS: dict[str, float] = {
    "acromial_height": 0.818,
    "iliocristal_height": 0.560,
    "shoulder_width": 0.190,
    "pelvic_width": 0.130,
    "merion_laterale_height": 0.285,
    "supratarsale_fibulare_height": 0.039,
    "hand_length": 0.108,
    "forward_range_of_hand": 0.440,
    "forward_grasping_range_of_hand": 0.395,
    "foot_length": 0.152,
    "upper_arm_length": 0.186,
    "lower_arm_length": 0.146,
}

# The head joint is the head body, which sits on the head (a headband or glasses target), not on
# the vertex: its height is about this fraction of stature (between eye level, 0.936, and the
# acromion line, 0.818, plus the neck).
HEAD_BODY_RATIO = 0.93

# Skin markers swing on these by up to ±50 mm (data/README.md); the head body moves on the neck
# relative to shoulders and pelvis just as much (nodding, turning: measured on CMU 85).
WIDE_SEGMENTS = frozenset(
    {("shoulder", "elbow"), ("pelvis", "knee"), ("head", "shoulder"), ("head", "pelvis")}
)
WIDE_TOLERANCE = 0.15
TOLERANCE = 0.05
TOLERANCE_FLOOR = 15.0  # mm
ESTIMATED_TOLERANCE = 0.15


class AnthropometryError(ValueError):
    """A measurement file or value that cannot be used; the message names the problem."""


@dataclass(frozen=True, slots=True)
class Anthropometry:
    """The paper's 13 measurements, mm, right side."""

    body_length: float
    acromial_height: float
    iliocristal_height: float
    shoulder_width: float
    pelvic_width: float
    merion_laterale_height: float
    supratarsale_fibulare_height: float
    hand_length: float
    forward_range_of_hand: float
    forward_grasping_range_of_hand: float
    foot_length: float
    upper_arm_length: float
    lower_arm_length: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise AnthropometryError(f"{f.name} must be a number of mm, got {value!r}")
            if not math.isfinite(value) or not 0 < value < 3000:
                raise AnthropometryError(f"{f.name} = {value!r} mm is not a plausible length")
        order = (
            "supratarsale_fibulare_height",
            "merion_laterale_height",
            "iliocristal_height",
            "acromial_height",
            "body_length",
        )
        for low, high in itertools.pairwise(order):
            if getattr(self, low) >= getattr(self, high):
                raise AnthropometryError(
                    f"{low} = {getattr(self, low)!r} mm must be below "
                    f"{high} = {getattr(self, high)!r} mm"
                )
        if self.forward_grasping_range_of_hand >= self.forward_range_of_hand:
            raise AnthropometryError(
                "forward_grasping_range_of_hand = "
                f"{self.forward_grasping_range_of_hand!r} mm must be below "
                f"forward_range_of_hand = {self.forward_range_of_hand!r} mm"
            )
        if self.hand_length <= self.forward_range_of_hand - self.forward_grasping_range_of_hand:
            raise AnthropometryError(
                f"hand_length = {self.hand_length!r} mm must exceed the fingertip-to-grip "
                "distance (forward_range_of_hand - forward_grasping_range_of_hand)"
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "<mapping>") -> Anthropometry:
        """Build from a dict of the 13 keys; AnthropometryError names missing or unknown keys."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise AnthropometryError(
                f"{source}: unknown measurement {unknown[0]!r}; expected {', '.join(names)}"
            )
        missing = [n for n in names if n not in values]
        if missing:
            raise AnthropometryError(f"{source}: missing measurement(s) {', '.join(missing)}")
        try:
            return cls(**{n: values[n] for n in names})
        except AnthropometryError as exc:
            raise AnthropometryError(f"{source}: {exc}") from None


def load_anthropometry(path: str | Path) -> Anthropometry:
    """Read a TOML or JSON measurement file (by suffix; ``.json`` is JSON, anything else TOML)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise AnthropometryError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        doc = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise AnthropometryError(f"{path}: not valid {kind}: {exc}") from None
    if not isinstance(doc, dict):
        raise AnthropometryError(f"{path}: expected a table of measurements, got {doc!r}")
    return Anthropometry.from_mapping(doc, source=str(path))


def estimate_from_height(body_length: float) -> Anthropometry:
    """All 13 measurements from stature (mm) with the standard ratios in ``STATURE_RATIOS``."""
    if not isinstance(body_length, int | float) or not 500 <= body_length <= 2600:
        raise AnthropometryError(f"body height {body_length!r} mm is not plausible (500..2600)")
    h = float(body_length)
    return Anthropometry(body_length=h, **{k: r * h for k, r in STATURE_RATIOS.items()})


def estimate_from_head(head_z: float, floor_z: float = 0.0) -> Anthropometry:
    """All 13 measurements from the head body's height above the floor (both mm, room z)."""
    return estimate_from_height((head_z - floor_z) / HEAD_BODY_RATIO)


@dataclass(frozen=True, slots=True)
class SegmentLengths:
    """Reference length and tolerance per skeleton segment.

    lengths : (S,) float64, mm, aligned with ``skeleton.segments``
    tolerances : (S,) float64, mm, the accepted |length - marker distance|
    by_child : (J,) float64, mm, the length of the segment ending at each joint (NaN at the head)
    """

    lengths: NDArray[np.float64]
    tolerances: NDArray[np.float64]
    by_child: NDArray[np.float64]
    tolerance_by_child: NDArray[np.float64]


def lengths_from_positions(
    skeleton: Skeleton, positions: NDArray[np.float64], *, relative: float = TOLERANCE
) -> SegmentLengths:
    """Lengths measured on one pose (J, 3) mm, tolerance ``relative`` x length + the floor."""
    pos = np.asarray(positions, np.float64)
    segs = skeleton.segments
    lengths = np.array([np.linalg.norm(pos[c] - pos[p]) for p, c in segs])
    return _by_child(skeleton, lengths, relative * lengths + TOLERANCE_FLOOR)


def _base(name: str) -> str:
    return name[2:] if name[:2] in ("l_", "r_") else name


def _segment_table(a: Anthropometry) -> dict[tuple[str, str], float]:
    """Reference lengths (mm) by (parent, child) joint names without the side prefix."""
    head = a.body_length * HEAD_BODY_RATIO
    tip_to_grip = a.forward_range_of_hand - a.forward_grasping_range_of_hand
    return {
        ("head", "shoulder"): math.hypot(head - a.acromial_height, a.shoulder_width / 2),
        ("shoulder", "elbow"): a.upper_arm_length,
        ("elbow", "wrist"): a.lower_arm_length,
        # the hand marker sits at the grip centre (knuckles), the tip marker on the fingertip
        ("wrist", "hand"): a.hand_length - tip_to_grip,
        ("hand", "tip"): tip_to_grip,
        ("head", "pelvis"): math.hypot(head - a.iliocristal_height, a.pelvic_width / 2),
        ("pelvis", "knee"): a.iliocristal_height - a.merion_laterale_height,
        ("knee", "ankle"): a.merion_laterale_height - a.supratarsale_fibulare_height,
        # lateral malleolus to the toe marker on the metatarsal heads: ~0.6 foot length ahead,
        # most of the ankle height below
        ("ankle", "foot"): math.hypot(0.6 * a.foot_length, 0.75 * a.supratarsale_fibulare_height),
    }


def segment_lengths(
    skeleton: Skeleton, anthropometry: Anthropometry, *, estimated: bool = False
) -> SegmentLengths:
    """Reference lengths with tolerances for every segment of ``skeleton``.

    ``estimated``: the measurements are ratios of body height, not taken on the subject; people
    differ from the mean proportions by ~10 %, so every tolerance is at least
    ``ESTIMATED_TOLERANCE`` x length + the floor.

    Joint names are matched without their ``l_`` / ``r_`` prefix (both sides get the right
    side's values). Raises AnthropometryError for a segment the 13 measurements do not cover.
    """
    table = _segment_table(anthropometry)
    lengths = []
    for parent, child in skeleton.segment_names:
        key = (_base(parent), _base(child))
        if key not in table:
            known = ", ".join(f"{p}-{c}" for p, c in table)
            raise AnthropometryError(
                f"skeleton {skeleton.name!r}: no anthropometric length for segment "
                f"{parent}-{child}; known: {known}"
            )
        lengths.append(table[key])
    return with_tolerances(skeleton, np.array(lengths), estimated=estimated)


def with_tolerances(
    skeleton: Skeleton, lengths: NDArray[np.float64], *, estimated: bool = False
) -> SegmentLengths:
    """Reference lengths (S,) mm aligned with ``skeleton.segments``, plus the tolerance policy.

    ±15 % on shoulder-elbow and pelvis-knee, ±5 % + 15 mm on the others; ``estimated`` widens
    every tolerance to at least ±15 % (+ the floor where it applies).
    """
    lengths = np.asarray(lengths, np.float64)
    if lengths.shape != (len(skeleton.segments),):
        raise ValueError(
            f"need {len(skeleton.segments)} segment lengths, got shape {lengths.shape}"
        )
    tols = []
    for (parent, child), length in zip(skeleton.segment_names, lengths, strict=True):
        wide = (_base(parent), _base(child)) in WIDE_SEGMENTS
        tol = (WIDE_TOLERANCE if wide else TOLERANCE) * length
        floor = ESTIMATED_TOLERANCE * length if estimated else 0.0
        tols.append(max(tol, floor) + (0.0 if wide else TOLERANCE_FLOOR))
    return _by_child(skeleton, lengths, np.array(tols))


def _by_child(
    skeleton: Skeleton, lengths: NDArray[np.float64], tols: NDArray[np.float64]
) -> SegmentLengths:
    by_child = np.full(skeleton.n_joints, np.nan)
    tol_child = np.full(skeleton.n_joints, np.nan)
    for s, (_, child) in enumerate(skeleton.segments):
        by_child[child] = lengths[s]
        tol_child[child] = tols[s]
    return SegmentLengths(lengths, tols, by_child, tol_child)
