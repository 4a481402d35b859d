"""The torso loop: the head's children (both shoulders, both pelvis markers) labeled jointly.

The limbs hang off the torso joints as independent subtrees (``chains``), but the torso joints
constrain each other: every two of them have a learned distance (shoulder width, pelvis width,
trunk height, diagonals) and each left/right twin must appear in the right order along the
head's right axis (a *chirality* term, soft, so a turned head does not break it). With at most
four torso joints and ``K1`` slots each, the exact minimum is a plain enumeration of ``K1**4``
combinations, which is cheap in compiled code; combinations where two torso joints share a
marker are skipped.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from service.tracking.robust.chains import direction_cost, pair_cost

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@numba.njit(cache=True)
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
    cap: float,
) -> tuple[FloatArray, IntArray, IntArray]:
    """(P, K1, K1) costs of each torso pair by slots, and the pairs' torso-local indices."""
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
            for b in range(k1):
                if a == 0 and b == 0:
                    continue
                if a > 0 and b > 0 and cidx[i, a] >= 0 and cidx[i, a] == cidx[k, b]:
                    m[p, a, b] = np.inf
                    continue
                c = pair_cost(cpos[i, a], csig[i, a], cpos[k, b], csig[k, b],
                              pair_len[p], pair_sig[p], cap)  # fmt: skip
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
    m, la, lb = _cross_matrices(torso, cidx, cpos, csig, pair_a, pair_b, pair_len, pair_sig,
                                chir_left, chir_right, axis, chir_weight, cap)  # fmt: skip
    best = np.zeros(nt, np.int64)
    best_cost = np.inf
    cur = np.zeros(nt, np.int64)
    total = 1
    for _ in range(nt):
        total *= k1
    for code in range(total):
        r = code
        s = 0.0
        for t in range(nt):
            cur[t] = r % k1
            r //= k1
            s += h[t, cur[t]]
        if not s < best_cost:
            continue
        for p in range(pair_a.shape[0]):
            s += m[p, cur[la[p]], cur[lb[p]]]
        if s < best_cost:
            best_cost = s
            best[:] = cur
    return best, best_cost
