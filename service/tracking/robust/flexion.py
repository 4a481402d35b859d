"""Limb-root bones whose length follows the limb's direction: markers off the joint centre.

Theory of operation: a shoulder or waist marker sits on the skin, off the centre about which the
upper arm or the thigh turns, so its distance to the elbow or knee marker changes as the limb
swings (CMU 85_12's squat: waist to knee 312 mm against 469 mm standing; an arm overhead, 270
against 306). For a marker at offset ``o`` from the centre and a limb of length ``L`` along the
unit direction ``u`` (in the trunk's frame), the squared distance is
``|L u - o|^2 = L^2 + |o|^2 - 2 L o.u``: linear in ``u``. Each bone from a torso joint to a limb
joint keeps the least-squares fit of ``d^2 = a + b.u`` over the frames where both ends were
measured and agreed with the state-free solve, and a candidate of that joint is charged its bone
cost at the length the fit gives for its own direction from the parent's prediction, not at the
one learned length. The fit is physical, so it is bounded (``sqrt(a -+ |b|)``), and it
extrapolates to postures it never saw (``python -m bench flexion``: CMU 85_12's knees, fitted on
the first three quarters, predicted in the squat of the last with an rms error of 24-26 mm,
against 74-79 mm for one learned length). Until the limb has moved, the ridge keeps ``b`` at 0
(the learned length). The fit's residual is also the bone's spread at a given direction: a
knee's learned spread holds all its flexions (CMU 85_12: 33 mm), the fit's only what the
direction leaves unexplained, so a spare marker on the thigh of a hidden knee pays for its short
distance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

# A spread of the limb's direction below ~2 degrees (0.03 rad, a few mm of skin motion at the
# end of an upper arm) carries no information on ``b``: the ridge weight per sample, in units
# of u^2 (scale-free, the same at every rate). Without it a limb that never moved has no fit.
RIDGE_PER_SAMPLE = 0.001


@dataclass(slots=True)
class FlexionModel:
    """Normal equations of ``d^2 = a + b.u`` per limb-root bone.

    bones : (R,) joint index of each limb-root bone (its parent is a torso joint)
    xtx : (R, 4, 4) sum of x x^T with x = (1, u); xty : (R, 4) sum of x d^2 (mm^2)
    yty : (R,) sum of d^4 (mm^4), for the residual
    """

    bones: IntArray
    xtx: FloatArray
    xty: FloatArray
    yty: FloatArray
    # this frame's (:meth:`RobustTracker._tracking_problem` writes them in place): the fit,
    # the joints measured last frame (J,), the trunk frame
    coef: FloatArray = field(default_factory=lambda: np.full((0, 5), np.nan))
    measured: BoolArray = field(default_factory=lambda: np.zeros(0, np.bool_))
    frame: FloatArray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def empty(cls, bones: IntArray, n_joints: int = 0) -> FlexionModel:
        r = bones.shape[0]
        return cls(bones.copy(), np.zeros((r, 4, 4)), np.zeros((r, 4)), np.zeros(r),
                   np.full((r, 5), np.nan), np.zeros(n_joints, np.bool_))  # fmt: skip


def limb_root_bones(parents: IntArray, torso: IntArray) -> IntArray:
    """(R,) the joints whose parent is a torso joint and which are not torso joints themselves."""
    tset = set(torso.tolist())
    return np.array(
        [j for j in range(1, parents.shape[0]) if int(parents[j]) in tset and j not in tset],
        np.int64,
    )


@numba.njit(cache=True)
def trunk_frame(
    head: FloatArray,
    pos: FloatArray,
    use: BoolArray,
    torso: IntArray,
    left: IntArray,
    right: IntArray,
    fallback: FloatArray,
) -> FloatArray:
    """(3, 3) columns (right, forward, up): up from the centroid of the torso joints ``use``
    (J,) of ``pos`` (J, 3) to the head, right along their left -> right twins; ``fallback``
    where they do not define one. Also the frame of a lying person's start.

    Component by component, in the order of the array expressions it replaces (``c / n``,
    ``np.sum(up * up)`` from 0, ``r - np.sum(r * up) * up``, ``np.cross(up, r)``): the same
    bits without a dozen temporary arrays and row views (it runs twice a frame)."""
    c0 = c1 = c2 = 0.0
    n = 0
    for t in range(torso.shape[0]):
        j = torso[t]
        if use[j]:
            c0 += pos[j, 0]
            c1 += pos[j, 1]
            c2 += pos[j, 2]
            n += 1
    if n == 0:
        return fallback
    u0 = head[0] - c0 / n
    u1 = head[1] - c1 / n
    u2 = head[2] - c2 / n
    nu = np.sqrt(0.0 + u0 * u0 + u1 * u1 + u2 * u2)
    if nu < 1e-6:
        return fallback
    u0, u1, u2 = u0 / nu, u1 / nu, u2 / nu
    r0 = r1 = r2 = 0.0
    npair = 0
    for q in range(left.shape[0]):
        a, b = left[q], right[q]
        if use[a] and use[b]:
            r0 += pos[b, 0] - pos[a, 0]
            r1 += pos[b, 1] - pos[a, 1]
            r2 += pos[b, 2] - pos[a, 2]
            npair += 1
    if npair == 0:
        return fallback
    dot = 0.0 + r0 * u0 + r1 * u1 + r2 * u2
    r0, r1, r2 = r0 - dot * u0, r1 - dot * u1, r2 - dot * u2
    nr = np.sqrt(0.0 + r0 * r0 + r1 * r1 + r2 * r2)
    if nr < 1e-6:
        return fallback
    r0, r1, r2 = r0 / nr, r1 / nr, r2 / nr
    out = np.empty((3, 3))
    out[0, 0], out[1, 0], out[2, 0] = r0, r1, r2
    out[0, 1] = u1 * r2 - u2 * r1
    out[1, 1] = u2 * r0 - u0 * r2
    out[2, 1] = u0 * r1 - u1 * r0
    out[0, 2], out[1, 2], out[2, 2] = u0, u1, u2
    return out


@numba.njit(cache=True)
def learn_flexion(
    midx: IntArray,
    markers: FloatArray,
    agree: BoolArray,
    head: FloatArray,
    parents: IntArray,
    torso: IntArray,
    left: IntArray,
    right: IntArray,
    fallback: FloatArray,
    bones: IntArray,
    xtx: FloatArray,
    xty: FloatArray,
    yty: FloatArray,
) -> None:
    """Add this frame's limb-root bones (both ends labeled and agreed) to the fit, in place.

    The trunk frame is the one of this frame's agreed torso markers."""
    nj = parents.shape[0]
    pos = np.zeros((nj, 3))
    use = np.zeros(nj, np.bool_)
    for t in range(torso.shape[0]):
        j = torso[t]
        if midx[j] >= 0 and agree[j]:
            for c in range(3):  # element-wise: a row view is a refcounted array
                pos[j, c] = markers[midx[j], c]
            use[j] = True
    frame = trunk_frame(head, pos, use, torso, left, right, fallback)
    x = np.empty(4)
    d = np.empty(3)  # one buffer for every bone, filled as ``markers[a] - markers[b]`` would be
    for i in range(bones.shape[0]):
        j = bones[i]
        q = parents[j]
        if midx[j] < 0 or midx[q] < 0 or not (agree[j] and agree[q]):
            continue
        for c in range(3):
            d[c] = markers[midx[j], c] - markers[midx[q], c]
        d2 = 0.0 + d[0] * d[0] + d[1] * d[1] + d[2] * d[2]  # np.sum(d * d)'s order
        if d2 < 1e-12:
            continue
        n = np.sqrt(d2)
        x[0] = 1.0
        for k in range(3):
            x[k + 1] = (d[0] * frame[0, k] + d[1] * frame[1, k] + d[2] * frame[2, k]) / n
        yty[i] += d2 * d2
        for a in range(4):
            xty[i, a] += x[a] * d2
            for b in range(4):
                xtx[i, a, b] += x[a] * x[b]


@numba.njit(cache=True)
def _solve_spd(m: FloatArray, b: FloatArray) -> FloatArray:
    """``m^-1 b`` for a small symmetric positive definite ``m`` (Cholesky; LAPACK's call costs
    more than the solve at 4 x 4)."""
    k = m.shape[0]
    low = np.zeros((k, k))
    for r in range(k):
        for c in range(r + 1):
            acc = m[r, c]
            for q in range(c):
                acc -= low[r, q] * low[c, q]
            if r == c:
                low[r, r] = np.sqrt(max(acc, 1e-300))
            else:
                low[r, c] = acc / low[c, c]
    y = np.empty(k)
    for r in range(k):
        acc = b[r]
        for q in range(r):
            acc -= low[r, q] * y[q]
        y[r] = acc / low[r, r]
    x = np.empty(k)
    for r in range(k - 1, -1, -1):
        acc = y[r]
        for q in range(r + 1, k):
            acc -= low[q, r] * x[q]
        x[r] = acc / low[r, r]
    return x


@numba.njit(cache=True)
def flexion_coefficients(
    xtx: FloatArray, xty: FloatArray, yty: FloatArray, min_count: float
) -> FloatArray:
    """(R, 5) ``(a, b)`` of each bone's fit and the rms of its residual in ``d^2`` (mm^2);
    NaN rows where fewer than ``min_count`` samples."""
    r = xtx.shape[0]
    out = np.full((r, 5), np.nan)
    for i in range(r):
        n = xtx[i, 0, 0]
        if n < min_count:
            continue
        m = xtx[i].copy()
        for k in range(1, 4):
            m[k, k] += RIDGE_PER_SAMPLE * n
        c = _solve_spd(m, xty[i])
        v = xtx[i] @ c
        # np.sum(c * xty[i]) and np.sum(c * v) in their order, without the temporaries
        s_xy = 0.0
        s_xx = 0.0
        for k in range(4):
            out[i, k] = c[k]
            s_xy += c[k] * xty[i, k]
        for k in range(4):
            s_xx += c[k] * v[k]
        rss = yty[i] - 2.0 * s_xy + s_xx
        out[i, 4] = np.sqrt(max(rss, 0.0) / n)
    return out


@numba.njit(cache=True)
def flexion_frame(
    pred: FloatArray,
    measured: BoolArray,
    head: FloatArray,
    torso: IntArray,
    left: IntArray,
    right: IntArray,
    fallback: FloatArray,
) -> FloatArray:
    """This frame's trunk frame for the fit: that of the predictions of the torso joints
    ``measured`` (J,) last frame (a torso predicted through a gap drifts)."""
    use = np.zeros(pred.shape[0], np.bool_)
    for t in range(torso.shape[0]):
        use[torso[t]] = measured[torso[t]] and np.isfinite(pred[torso[t], 0])
    return trunk_frame(head, pred, use, torso, left, right, fallback)


@numba.njit(cache=True, inline="always")  # coef's row, not a row view (see chains)
def _at_direction(
    coef: FloatArray,
    row: int,
    d: FloatArray,
    n: float,
    frame: FloatArray,
    bone_len: float,
    bone_sig: float,
    lo_rel: float,
    hi_rel: float,
    floor_rel: float,
    floor_mm: float,
    cap: float,
) -> tuple[float, float]:
    """(length, sigma) mm of a bone whose fit is ``coef[row]`` (5,) along ``d`` (3,) of norm ``n``.

    The length is clipped to ``lo_rel..hi_rel`` of the learned one; the sigma is the fit's own
    spread (its rms in d^2 over 2 L: d(d^2) = 2 L dd) on the learned lengths' floor, never wider
    than the learned sigma (which holds every flexion the bone went through)."""
    l2 = coef[row, 0]
    for k in range(3):
        l2 += coef[row, k + 1] * (d[0] * frame[0, k] + d[1] * frame[1, k] + d[2] * frame[2, k]) / n
    length = np.sqrt(min(max(l2, (lo_rel * bone_len) ** 2), (hi_rel * bone_len) ** 2))
    sd = max(floor_rel * length + floor_mm, 1.5 * coef[row, 4] / length) / np.sqrt(2.0 * cap)
    return length, min(sd, bone_sig)


@numba.njit(cache=True)
def flexed_unary(
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    pred: FloatArray,
    measured: BoolArray,
    frame: FloatArray,
    parents: IntArray,
    bones: IntArray,
    coef: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    noise: float,
    lo_rel: float,
    hi_rel: float,
    cap: float,
    floor_rel: float,
    floor_mm: float,
) -> None:
    """Re-price each limb-root bone candidate at its direction's length, in place.

    ``unary`` (J, K1) of a candidate of bone ``bones[i]`` gains its bone cost against the parent's
    prediction at the direction's length and sigma (:func:`_at_direction`, ``frame`` from
    :func:`flexion_frame`) minus the same cost at the learned length, which the solver charges:
    the sum is the bone cost at the direction's length wherever the parent takes the marker it is
    predicted at. A bone whose parent was not ``measured`` (J,) last frame keeps its learned
    length (its prediction drifts, and so would the directions)."""
    k1 = cidx.shape[1]
    d = np.empty(3)  # one buffer, filled as ``cpos[j, a] - pred[q]`` would be
    for i in range(bones.shape[0]):
        j = bones[i]
        q = parents[j]
        if not np.isfinite(coef[i, 0]) or not measured[q]:
            continue
        for a in range(1, k1):
            if cidx[j, a] < 0 or not np.isfinite(unary[j, a]):
                continue
            for c in range(3):
                d[c] = cpos[j, a, c] - pred[q, c]
            n = np.sqrt(0.0 + d[0] * d[0] + d[1] * d[1] + d[2] * d[2])  # np.sum(d * d)'s order
            if n < 1e-6:
                continue
            length, sd = _at_direction(coef, i, d, n, frame, bone_len[j], bone_sig[j], lo_rel,
                                       hi_rel, floor_rel, floor_mm, cap)  # fmt: skip
            s2 = bone_sig[j] ** 2 + csig[j, a] ** 2 + noise * noise
            s2d = sd * sd + csig[j, a] ** 2 + noise * noise
            e_dir = n - length
            e_ref = n - bone_len[j]
            unary[j, a] += min(0.5 * e_dir * e_dir / s2d, cap) - min(0.5 * e_ref * e_ref / s2, cap)


@numba.njit(cache=True)
def flexed_bones(
    midx: IntArray,
    markers: FloatArray,
    measured: BoolArray,
    frame: FloatArray,
    parents: IntArray,
    bones: IntArray,
    coef: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    lo_rel: float,
    hi_rel: float,
    cap: float,
    floor_rel: float,
    floor_mm: float,
) -> tuple[FloatArray, FloatArray]:
    """(J,) bone lengths and sigmas for the structural cost of labeling ``midx`` (J,): copies of
    ``bone_len``, ``bone_sig`` with each limb-root bone whose both ends ``midx`` labels (and
    whose parent was ``measured`` last frame) at its direction's length and sigma, as the
    tracking solve prices it (:func:`flexed_unary`)."""
    bl = bone_len.copy()
    bs = bone_sig.copy()
    d = np.empty(3)  # one buffer, filled as ``markers[a] - markers[b]`` would be
    for i in range(bones.shape[0]):
        j = bones[i]
        q = parents[j]
        if not np.isfinite(coef[i, 0]) or not measured[q] or midx[j] < 0 or midx[q] < 0:
            continue
        for c in range(3):
            d[c] = markers[midx[j], c] - markers[midx[q], c]
        n = np.sqrt(0.0 + d[0] * d[0] + d[1] * d[1] + d[2] * d[2])  # np.sum(d * d)'s order
        if n < 1e-6:
            continue
        bl[j], bs[j] = _at_direction(coef, i, d, n, frame, bone_len[j], bone_sig[j], lo_rel,
                                     hi_rel, floor_rel, floor_mm, cap)  # fmt: skip
    return bl, bs
