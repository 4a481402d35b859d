"""Min-sum dynamic programming over the limbs: the subtree below every torso joint.

``g[j, a]`` is the least cost of the subtree rooted at joint ``j`` when ``j`` takes slot ``a``
(its unary plus, for every child, the best child slot's bone cost and subtree cost);
``arg[k, a]`` remembers that best slot of child ``k`` for parent slot ``a``. A bone between two
"not seen" joints costs nothing; otherwise its cost is the squared length error in units of
``sqrt(bone_sigma^2 + sigma_a^2 + sigma_b^2)`` (virtual markers are uncertain), capped, plus
``dangle`` when exactly one end is "not seen": that is neutral for a limb seen from the torso out
(every labeling of it has one such bone), but a marker taken by a joint whose neighbours are all
unseen pays it twice: a floating ghost in an occluded limb must fit clearly better.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


# Inlined into their callers (the solvers call them ~10^4 times a frame): a call passes each
# array argument, here a row view, as a refcounted array object, two atomic updates per
# argument per call (perf on the re-identification solve: 70 -> 45 us a frame inlined). The
# kernels copy rows element by element for the same reason.
@numba.njit(cache=True, inline="always")
def pair_cost(
    pa: FloatArray, sa: float, pb: FloatArray, sb: float, length: float, sigma: float, cap: float
) -> float:
    """Cost of two points (mm, with stds sa, sb) being ``length`` +- ``sigma`` mm apart."""
    d2 = 0.0
    for c in range(3):
        t = pa[c] - pb[c]
        d2 += t * t
    e = math.sqrt(d2) - length
    s2 = sigma * sigma + sa * sa + sb * sb
    return min(0.5 * e * e / s2, cap)


@numba.njit(cache=True, inline="always")
def direction_cost(
    child: FloatArray, parent: FloatArray, direction: FloatArray, weight: float
) -> float:
    """``weight * (1 - cos) / 2`` of the bone ``child - parent`` against a unit ``direction``."""
    d2 = 0.0
    dot = 0.0
    for c in range(3):
        t = child[c] - parent[c]
        d2 += t * t
        dot += t * direction[c]
    if d2 <= 0.0:
        return weight
    return weight * 0.5 * (1.0 - dot / math.sqrt(d2))


@numba.njit(cache=True)
def subtree_costs(
    order: IntArray,
    child_start: IntArray,
    child_list: IntArray,
    cpos: FloatArray,
    csig: FloatArray,
    unary: FloatArray,
    bone_len: FloatArray,
    bone_sig: FloatArray,
    bone_dir: FloatArray,
    dir_weight: float,
    dangle: float,
    cap: float,
) -> tuple[FloatArray, IntArray]:
    """(J, K1) subtree costs and (J, K1) best child slots, leaves first (root row unused)."""
    nj, k1 = unary.shape
    g = np.full((nj, k1), np.inf)
    arg = np.zeros((nj, k1), np.int64)
    for r in range(nj - 1, 0, -1):
        j = order[r]
        for a in range(k1):
            g[j, a] = unary[j, a]
        for ci in range(child_start[j], child_start[j + 1]):
            k = child_list[ci]
            for a in range(k1):
                if not np.isfinite(g[j, a]):
                    continue
                best = np.inf
                bb = 0
                for b in range(k1):
                    if not np.isfinite(g[k, b]):
                        continue
                    c = g[k, b]
                    if a != 0 or b != 0:
                        c += pair_cost(
                            cpos[k, b], csig[k, b], cpos[j, a], csig[j, a],
                            bone_len[k], bone_sig[k], cap,
                        )  # fmt: skip
                        if dir_weight > 0.0 and a != 0 and b != 0:
                            c += direction_cost(cpos[k, b], cpos[j, a], bone_dir[k], dir_weight)
                        if (a == 0) != (b == 0):
                            c += dangle
                    if c < best:
                        best = c
                        bb = b
                g[j, a] += best
                arg[k, a] = bb
    return g, arg


@numba.njit(cache=True)
def backtrack(
    order: IntArray, child_start: IntArray, child_list: IntArray, arg: IntArray, slots: IntArray
) -> None:
    """Fill ``slots`` (J,) below the torso/root slots already set, in topological order."""
    for r in range(1, order.shape[0]):
        j = order[r]
        if slots[j] < 0:
            continue
        for ci in range(child_start[j], child_start[j + 1]):
            k = child_list[ci]
            slots[k] = arg[k, slots[j]]
