"""The torso loop: the head's children (both shoulders, both pelvis markers) labeled jointly.

The limbs hang off the torso joints as independent subtrees (``chains``), but the torso joints
constrain each other: every two of them have a learned distance (shoulder width, pelvis width,
trunk height, diagonals) and each left/right twin must appear in the right order along the
head's right axis (a *chirality* term, soft, so a turned head does not break it). With at most
four torso joints and ``K1`` slots each, the exact minimum is a branch and bound over the
``K1**4`` combinations (slots sorted by cost; pair costs are >= 0, so partial sums bound);
combinations where two torso joints share a marker cost +inf.

A twin pair the tracking labels *mirrored* (the right joint's marker more than 120 degrees from
the head's right axis, seen from the left's) is no turned head: a head turns less than 90
degrees against its trunk, and in the six captures of ``../shared/data`` the pairs never point
more than 82 degrees from the head's right axis. Only labels taught by a wrong start keep such
a pair (:func:`mirrored_swaps`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.chains import direction_cost, pair_cost
from service.tracking.robust.folds import persisted

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MIRRORED_COS = -0.5  # a twin pair pointing this far against the head's right axis is mirrored


@numba.njit(cache=True, inline="always")
def chirality_cost(
    left: FloatArray, right: FloatArray, axis: FloatArray, width: float, weight: float
) -> float:
    """0 when ``right - left`` points along ``axis`` by half ``width`` or more, up to ``weight``."""
    s = 0.0
    for c in range(3):
        s += (right[c] - left[c]) * axis[c]
    s /= max(width, 1.0)
    return weight * min(max(0.5 - s, 0.0), 1.0)


@numba.njit(cache=True)
def _cross_matrices(
    torso: IntArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    pair_a: IntArray,
    pair_b: IntArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    chir_left: IntArray,
    chir_right: IntArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
    usable: FloatArray,
) -> tuple[FloatArray, IntArray, IntArray]:
    """(P, K1, K1) costs of each torso pair by slots, and the pairs' torso-local indices.

    Only slots with a finite ``usable`` (J, K1) (unary or subtree cost) are filled: the
    enumeration never reads the others (left 0)."""
    k1 = cidx.shape[1]
    npair = pair_a.shape[0]
    m = np.zeros((npair, k1, k1))
    la = np.zeros(npair, np.int64)
    lb = np.zeros(npair, np.int64)
    for p in range(npair):
        i = pair_a[p]
        k = pair_b[p]
        for t in range(torso.shape[0]):
            if torso[t] == i:
                la[p] = t
            if torso[t] == k:
                lb[p] = t
        q = -1
        flip = False
        for qq in range(chir_left.shape[0]):
            if chir_left[qq] == i and chir_right[qq] == k:
                q = qq
            if chir_left[qq] == k and chir_right[qq] == i:
                q = qq
                flip = True
        for a in range(k1):
            if not np.isfinite(usable[i, a]):
                continue
            for b in range(k1):
                if (a == 0 and b == 0) or not np.isfinite(usable[k, b]):
                    continue
                if a > 0 and b > 0 and cidx[i, a] >= 0 and cidx[i, a] == cidx[k, b]:
                    m[p, a, b] = np.inf
                    continue
                c = pair_cost(cpos[i, a], csig[i, a], cpos[k, b], csig[k, b],
                              pair_len[p], pair_sig[p], cap)  # fmt: skip
                if (a == 0) != (b == 0):
                    c += dangle
                if q >= 0:
                    if flip:
                        c += chirality_cost(cpos[k, b], cpos[i, a], axis, pair_len[p], chir_weight)
                    else:
                        c += chirality_cost(cpos[i, a], cpos[k, b], axis, pair_len[p], chir_weight)
                m[p, a, b] = c
    return m, la, lb


@numba.njit(cache=True)
def best_torso(
    torso: IntArray,
    g: FloatArray,
    cidx: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    pair_a: IntArray,
    pair_b: IntArray,
    pair_len: FloatArray,
    pair_sig: FloatArray,
    chir_left: IntArray,
    chir_right: IntArray,
    axis: FloatArray,
    chir_weight: float,
    dangle: float,
    cap: float,
) -> tuple[IntArray, float]:
    """Best slot per torso joint (T,) and the total cost of the whole tree below the head.

    ``g`` holds the subtree costs from :func:`chains.subtree_costs`; the head (joint 0) is
    slot 0 of row 0 of ``cpos``/``csig``.
    """
    nt = torso.shape[0]
    k1 = cidx.shape[1]
    h = np.full((nt, k1), np.inf)
    for t in range(nt):
        j = torso[t]
        for a in range(k1):
            if np.isfinite(g[j, a]):
                h[t, a] = g[j, a] + pair_cost(
                    cpos[j, a], csig[j, a], cpos[0, 0], csig[0, 0], bone_len[j], bone_sig[j], cap
                )
                if dir_weight > 0.0 and a != 0:
                    h[t, a] += direction_cost(cpos[j, a], cpos[0, 0], bone_dir[j], dir_weight)
                if a == 0:
                    h[t, a] += dangle
    m, la, lb = _cross_matrices(torso, cidx, cpos, csig, pair_a, pair_b, pair_len, pair_sig,
                                chir_left, chir_right, axis, chir_weight, dangle,
                                cap, g)  # fmt: skip
    return _enumerate(h, m, la, lb, nt, k1)


@numba.njit(cache=True)
def _enumerate(
    h: FloatArray, m: FloatArray, la: IntArray, lb: IntArray, nt: int, k1: int
) -> tuple[IntArray, float]:
    """Branch and bound over up to four torso joints (slots sorted by cost, cross costs >= 0).

    h (T, K1) per-slot costs; m (P, K1, K1) pair costs between the torso joints la[p], lb[p].
    """
    return enumerate_x(h, cross_x(m, la, lb, k1), nt, k1)


@numba.njit(cache=True)
def cross_x(m: FloatArray, la: IntArray, lb: IntArray, k1: int) -> FloatArray:
    """(4, 4, K1, K1) pair costs by torso-local joint indices (zero where no pair)."""
    x = np.zeros((4, 4, k1, k1))
    for p in range(la.shape[0]):
        x[la[p], lb[p]] = m[p]
    return x


@numba.njit(cache=True)
def _sorted_finite(h: FloatArray, hv: FloatArray, sv: IntArray) -> int:
    """The finite entries of ``h`` (K1,) ascending into ``hv`` with their slots in ``sv``: their
    count, or -1 when two are equal (then ``np.argsort``'s order of ties is used instead)."""
    c = 0
    for a in range(h.shape[0]):
        v = h[a]
        if not np.isfinite(v):
            continue
        r = c
        while r > 0 and hv[r - 1] > v:
            hv[r] = hv[r - 1]
            sv[r] = sv[r - 1]
            r -= 1
        if r > 0 and hv[r - 1] == v:
            return -1
        hv[r] = v
        sv[r] = a
        c += 1
    return c


@numba.njit(cache=True)
def enumerate_x(h: FloatArray, x: FloatArray, nt: int, k1: int) -> tuple[IntArray, float]:
    """:func:`_enumerate` on the pair costs by torso-local indices (:func:`cross_x`)."""
    hv = np.zeros((4, k1))
    sv = np.zeros((4, k1), np.int64)
    nv = np.ones(4, np.int64)
    mn = np.zeros(5)
    for t in range(nt):
        c = _sorted_finite(h[t], hv[t], sv[t])
        if c < 0:
            order = np.argsort(h[t])
            c = 0
            for a in order:
                if np.isfinite(h[t, a]):
                    hv[t, c] = h[t, a]
                    sv[t, c] = a
                    c += 1
        nv[t] = c
        if c == 0:
            return np.zeros(nt, np.int64), np.inf
    for t in range(3, -1, -1):
        mn[t] = mn[t + 1] + hv[t, 0]
    best = np.zeros(4, np.int64)
    best_cost = np.inf
    for r0 in range(nv[0]):
        a0 = sv[0, r0]
        c0 = hv[0, r0]
        if c0 + mn[1] >= best_cost:
            break
        for r1 in range(nv[1]):
            a1 = sv[1, r1]
            if c0 + hv[1, r1] + mn[2] >= best_cost:
                break
            c1 = c0 + hv[1, r1] + x[0, 1, a0, a1]
            if c1 + mn[2] >= best_cost:
                continue
            for r2 in range(nv[2]):
                a2 = sv[2, r2]
                if c1 + hv[2, r2] + mn[3] >= best_cost:
                    break
                c2 = c1 + hv[2, r2] + x[0, 2, a0, a2] + x[1, 2, a1, a2]
                if c2 + mn[3] >= best_cost:
                    continue
                for r3 in range(nv[3]):
                    a3 = sv[3, r3]
                    if c2 + hv[3, r3] >= best_cost:
                        break
                    c3 = c2 + hv[3, r3] + x[0, 3, a0, a3] + x[1, 3, a1, a3] + x[2, 3, a2, a3]
                    if c3 < best_cost:
                        best_cost = c3
                        best[0] = a0
                        best[1] = a1
                        best[2] = a2
                        best[3] = a3
    out = np.zeros(nt, np.int64)
    for t in range(nt):
        out[t] = best[t]
    return best, best_cost


@numba.njit(cache=True)
def mirrored_swaps(
    midx: IntArray,
    markers: FloatArray,
    ids: IntArray,
    chir_left: IntArray,
    chir_right: IntArray,
    axis: FloatArray,
    count: IntArray,
    held: IntArray,
    frames: int,
) -> IntArray:
    """Indices into ``chir_left`` / ``chir_right`` whose two markers to swap this frame: the
    pair labeled mirrored (``MIRRORED_COS``) for ``frames`` frames with the same two ids.

    midx : (J,) marker index per joint (-1: not seen); markers (n, 3) mm; ids (n,) DTrack ids;
    axis (3,) the head's right axis; count (C,) and held (C, 2), updated in place: frames the
    pair has been mirrored in a row and the ids it was mirrored with.
    """
    out = np.empty(chir_left.shape[0], np.int64)
    n = 0
    for q in range(chir_left.shape[0]):
        a, b = midx[chir_left[q]], midx[chir_right[q]]
        ok = a >= 0 and b >= 0
        if ok:
            d2 = 0.0
            s = 0.0
            for c in range(3):
                v = markers[b, c] - markers[a, c]
                d2 += v * v
                s += v * axis[c]
            ok = d2 > 0.0 and s <= MIRRORED_COS * math.sqrt(d2)
        if persisted(ok, count, held, q, ids[a] if ok else -1, ids[b] if ok else -1, frames):
            out[n] = q
            n += 1
    return out[:n]
