"""Bone and torso-pair lengths: anthropometric priors, then learned online from the stream.

Theory of operation: before a subject is committed, every bone (parent-child) and torso pair
(every two torso joints) has a reference length from anthropometry at a mid stature and a wide
range around it (``Params.prior_range``), which covers adults of 1.5-2.0 m; a length inside the
range costs nearly nothing. At commit, the measured lengths replace the references, and from then
on each length and its spread are running means (memory ``Params.learn_window_s``) over frames
where both ends are measured and fit. The tolerance is ``max(floor, 3 * std)`` with the floor
``7 % of the length + 10 mm`` (skin markers stretch); the pair cost reaches its cap there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.anthropometry import (
    AnthropometryError,
    estimate_from_height,
    segment_lengths,
)
from service.tracking.robust.params import Params
from service.tracking.robust.topology import Topology
from service.tracking.skeleton import Skeleton

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

REFERENCE_STATURE_MM = 1750.0


def reference_lengths(skeleton: Skeleton, topo: Topology) -> tuple[FloatArray, FloatArray]:
    """Anthropometric reference lengths, mm: (J,) bone to parent (0 at the root), (P,) pairs.

    Segments anthropometry does not know (custom skeletons) fall back to the skeleton's
    normalized T-pose scaled to the reference stature.
    """
    a = estimate_from_height(REFERENCE_STATURE_MM)
    tpose = np.asarray(skeleton.tpose, dtype=np.float64) * REFERENCE_STATURE_MM
    bone = np.zeros(topo.n_joints)
    try:
        bone[1:] = segment_lengths(skeleton, a).by_child[1:]
    except AnthropometryError:
        bone[1:] = np.nan
    for j in range(1, topo.n_joints):
        if not np.isfinite(bone[j]):
            bone[j] = float(np.linalg.norm(tpose[j] - tpose[topo.parents[j]]))
    # Torso pairs: left/right twins are a width, same side a trunk height, else a diagonal.
    widths = {"shoulder": a.shoulder_width, "pelvis": a.pelvic_width}
    trunk = a.acromial_height - a.iliocristal_height
    pairs = np.zeros(topo.pair_a.shape[0])
    for p, (i, k) in enumerate(zip(topo.pair_a, topo.pair_b, strict=True)):
        ni, nk = skeleton.joints[i], skeleton.joints[k]
        bi, bk = ni[2:] if ni[:2] in ("l_", "r_") else ni, nk[2:] if nk[:2] in ("l_", "r_") else nk
        if bi == bk and bi in widths:
            pairs[p] = widths[bi]
        elif {bi, bk} == {"shoulder", "pelvis"}:
            sign = -1.0 if ni[:2] == nk[:2] else 1.0  # same side: only the width difference
            dx = 0.5 * (widths["shoulder"] + sign * widths["pelvis"])
            pairs[p] = float(np.hypot(trunk, dx))
        else:
            pairs[p] = float(np.linalg.norm(tpose[i] - tpose[k]))
    return bone, pairs


@dataclass(slots=True)
class LengthModel:
    """Learned lengths of a set of distances (bones or torso pairs).

    mean : (m,) mm; var : (m,) mm^2 measured spread; count : (m,) samples seen
    """

    mean: FloatArray
    var: FloatArray
    count: FloatArray
    flex: FloatArray  # (m,) tolerance floor as a share of the length (links across the neck)
    _sigma: FloatArray | None = None  # cache of sigma(), cleared when the model changes

    @classmethod
    def from_reference(cls, ref: FloatArray, flex: FloatArray | None = None) -> LengthModel:
        f = np.zeros_like(ref) if flex is None else np.asarray(flex, dtype=np.float64).copy()
        return cls(ref.copy(), np.zeros_like(ref), np.zeros_like(ref), f)

    def sigma(self, params: Params) -> FloatArray:
        """(m,) mm: the scale of the pair cost, so that it caps at the tolerance.

        A length not measured yet (a left/right twin's, or the reference scaled to the subject:
        :meth:`fill_unmeasured`) is a guess, as uncertain as two twins may differ
        (``symmetry_rel`` + ``symmetry_mm``): the tight learned floor on it kept a hand marker
        14 % shorter than its twin's from ever being taken.
        """
        if self._sigma is not None:
            return self._sigma
        scale: FloatArray = length_sigma(
            self.mean, self.var, self.count, self.flex, float(params.bone_floor_rel),
            float(params.bone_floor_mm), float(params.symmetry_rel), float(params.symmetry_mm),
            float(params.pair_cap),
        )  # fmt: skip
        self._sigma = scale
        return scale

    def commit(self, measured: FloatArray) -> None:
        """Replace the references by lengths measured at commit (NaN where not measured)."""
        ok = np.isfinite(measured)
        self._sigma = None
        self.mean[ok] = measured[ok]
        self.var[ok] = 0.0
        self.count[ok] = 1.0

    def fill_unmeasured(self, ref: FloatArray, mirror: IntArray, spread: float = 0.0) -> None:
        """Lengths not measured at commit: the left/right twin's if that was, else the
        reference scaled to this subject (median measured / reference ratio), whose 3 std
        are then ``spread`` of it (the anthropometric range: where a marker sits on a
        segment is not anthropometry, a toe marker 130 mm from the ankle marker against a
        215 mm reference foot).

        The anthropometric reference is a 1.75 m adult's; a small subject's shank or hand
        can be 20-25 % off it, beyond the learned tolerance, so that the joint's own marker
        would never fit when it appears.
        """
        self._sigma = None
        meas = self.count > 0
        ok = meas & (ref > 0)
        scale = float(np.median(self.mean[ok] / ref[ok])) if ok.any() else 1.0
        twin = mirror
        use_twin = ~meas & meas[twin] & (twin != np.arange(twin.shape[0]))
        self.mean[use_twin] = self.mean[twin[use_twin]]
        rest = ~meas & ~use_twin
        self.mean[rest] = ref[rest] * scale
        self.var[rest] = (spread * self.mean[rest] / 3.0) ** 2

    def forget(self, mask: NDArray[np.bool_], ref: FloatArray | None = None) -> None:
        """The lengths at ``mask`` (m,) back to never measured: mean ``ref`` (as
        :meth:`from_reference` starts), or 0 (no guess; a bone's guess is then
        :meth:`fill_unmeasured`'s)."""
        self._sigma = None
        self.mean[mask] = 0.0 if ref is None else ref[mask]
        self.var[mask] = 0.0
        self.count[mask] = 0.0

    def learn(self, measured: FloatArray, params: Params, rate_hz: float) -> None:
        """Running mean/variance update with the lengths of this frame (NaN: not measured).

        Deviations are clipped to the tolerance (winsorized): one wrong marker moves the mean
        little, while a lasting change of the body (a shrug, a bent back: skin markers are not
        joint centres) is followed within about ``learn_window_s``. One compiled pass
        (:func:`learn_lengths`).
        """
        self._sigma = None
        learn_lengths(
            self.mean, self.var, self.count, self.flex, measured, float(params.bone_floor_rel),
            float(params.bone_floor_mm), float(params.symmetry_rel), float(params.symmetry_mm),
            float(params.learn_alpha(rate_hz)),
        )  # fmt: skip


@numba.njit(cache=True)
def length_sigma(
    mean: FloatArray,
    var: FloatArray,
    count: FloatArray,
    flex: FloatArray,
    floor_rel: float,
    floor_mm: float,
    guess_rel: float,
    guess_mm: float,
    cap: float,
) -> FloatArray:
    """(m,) mm: :meth:`LengthModel.sigma`: the tolerance ``max(floor_rel * mean + floor_mm,
    flex * mean, 3 std)`` (and at least ``guess_rel * mean + guess_mm`` while unmeasured),
    scaled so that the pair cost caps there."""
    out = np.empty(mean.shape[0])
    root = np.sqrt(2.0 * cap)
    for k in range(mean.shape[0]):
        floor = max(floor_rel * mean[k] + floor_mm, flex[k] * mean[k])
        if not count[k] > 0:
            floor = max(floor, guess_rel * mean[k] + guess_mm)
        out[k] = max(floor, 3.0 * np.sqrt(var[k])) / root
    return out


@numba.njit(cache=True)
def learn_lengths(
    mean: FloatArray,
    var: FloatArray,
    count: FloatArray,
    flex: FloatArray,
    measured: FloatArray,
    floor_rel: float,
    floor_mm: float,
    guess_rel: float,
    guess_mm: float,
    alpha_min: float,
) -> None:
    """In place: winsorized running mean/variance of each length (NaN in ``measured``: skip).

    The clip is the tolerance ``max(floor_rel * mean + floor_mm, flex * mean, 3 std)`` (where
    the pair cost reaches its cap); the weight is ``max(1 / (count + 1), alpha_min)``. The
    first measurement of a length replaces its guess (weight 1), clipped to the guess'
    tolerance ``max(guess_rel * mean + guess_mm, 3 std)``, or not at all where there is no
    guess (mean 0).
    """
    for k in range(mean.shape[0]):
        x = measured[k]
        if not np.isfinite(x):
            continue
        if count[k] > 0:
            tol = max(floor_rel * mean[k] + floor_mm, flex[k] * mean[k], 3.0 * np.sqrt(var[k]))
        elif mean[k] > 0:
            tol = max(guess_rel * mean[k] + guess_mm, 3.0 * np.sqrt(var[k]))
        else:
            tol = np.inf
        dev = min(max(x - mean[k], -tol), tol)
        a = max(1.0 / (count[k] + 1.0), alpha_min)
        mean[k] += a * dev
        var[k] = (1.0 - a) * (var[k] + a * dev * dev)
        count[k] += 1.0


@numba.njit(cache=True)
def twin_scaled_bones(
    bone_len: FloatArray,
    bone_sig: FloatArray,
    seen_pos: FloatArray,
    seen_t: FloatArray,
    t_prev: float,
    parents: IntArray,
    mirror: IntArray,
) -> tuple[FloatArray, FloatArray]:
    """The bones (J,) a tracking frame expects: a hidden limb joint's bone is expected anywhere
    between its learned length and that length scaled as its left/right twin's bone measures
    now against its own learned length.

    Markers on the skin are off the ball joints' centres, so the distance from a pelvis or a
    shoulder marker to the next joint's shrinks with flexion (CMU 85_12's squat: waist to knee
    318 against 459 mm learned). A hidden joint has no measurement of its own, and one posture
    often moves both sides alike (the twin's waist to knee 423 against 529 mm there): where the
    twin's bone, both ends seen last frame, puts the two lengths more than two of the hidden
    bone's sigma apart, the expectation covers both (centre between them, sigma half their
    gap). Joints seen last frame, torso joints (the head's children) and joints without a twin
    keep the learned bone. Returns the inputs themselves when nothing changes.
    """
    bl, bs = bone_len, bone_sig
    copied = False
    for j in range(1, parents.shape[0]):
        k = mirror[j]
        if k == j or parents[j] <= 0 or seen_t[j] >= t_prev - 1e-9:
            continue
        q = parents[k]
        if q < 0 or seen_t[k] < t_prev - 1e-9 or seen_t[q] < t_prev - 1e-9 or bone_len[k] <= 0:
            continue
        d = 0.0
        for c in range(3):
            e = seen_pos[k, c] - seen_pos[q, c]
            d += e * e
        r = np.sqrt(d) / bone_len[k]
        half = 0.5 * abs(1.0 - r) * bone_len[j]
        if half <= bone_sig[j]:
            continue
        if not copied:
            bl, bs = bone_len.copy(), bone_sig.copy()
            copied = True
        bl[j] = 0.5 * (1.0 + r) * bone_len[j]
        bs[j] = half
    return bl, bs


@numba.njit(cache=True)
def distances(pos: FloatArray, seen: BoolArray, a: IntArray, b: IntArray) -> FloatArray:
    """(m,) mm |pos[a] - pos[b]| where both ends are seen (and a, b >= 0), else NaN."""
    out = np.full(a.shape[0], np.nan)
    for k in range(a.shape[0]):
        i, j = a[k], b[k]
        if i < 0 or j < 0 or not (seen[i] and seen[j]):
            continue
        d = 0.0
        for c in range(3):
            e = pos[i, c] - pos[j, c]
            d += e * e
        out[k] = np.sqrt(d)
    return out


@numba.njit(cache=True)
def skip_lengths(
    pos: FloatArray, seen: BoolArray, grandparents: IntArray, joints: IntArray, parents: IntArray
) -> FloatArray:
    """(J,) mm each joint's distance to its grandparent where both and the parent between them
    are seen (NaN elsewhere): without the parent nothing checks that the two markers belong to
    one limb (a mislabeled start taught a wrist-to-fingertip distance of the other arm)."""
    out = distances(pos, seen, grandparents, joints)
    for j in range(1, out.shape[0]):
        if not seen[max(parents[j], 0)]:
            out[j] = np.nan
    return out


def prior_sigma(ref: FloatArray, params: Params) -> FloatArray:
    """(m,) mm: the pair-cost scale of the wide anthropometric prior (before commit)."""
    lo, hi = params.prior_range
    half_width = max(1.0 - lo, hi - 1.0) * ref
    scale: FloatArray = half_width / np.sqrt(2.0 * params.pair_cap) + params.bone_floor_mm
    return scale


def prior_center(ref: FloatArray, params: Params) -> FloatArray:
    """(m,) mm: the centre of the prior cost: the reference itself."""
    return ref.copy()
