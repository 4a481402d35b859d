"""Where a subject's spare markers sit on its body, so that one back under a new id is known.

A marker set has markers the skeleton does not use (C7, CLAV, a heel, a thigh wand) and a
capture has reflections; DTrack gives each a new id whenever it comes back. The tracker's
memory of which ids sat unlabeled beside measured joints (``coexist_*``) is lost with the id,
so a spare that pops up while a neighbouring joint is occluded looks like that joint's
returning marker. But a spare on a segment keeps its distances to the joints of that segment:
learned under one id (a *template*: up to :data:`REFS` reference joints at rigid distances,
and the joints measured beside it), it is recognised under the next one by those distances,
and inherits what the old id said it is not: the joints measured beside it, but for those whose
own marker sat where the template puts the spare (on its segment, a wrist bar's twin).

Thresholds: a distance is rigid when its spread is within a third of the tolerance a bone of
that length has (``bone_floor_rel`` + ``bone_floor_mm``, which caps at 3 sigma), measured while
the spare moved by three such tolerances (standing still, every distance is constant); a
marker fits a template when its distance to every reference joint measured last frame (at
least :data:`MIN_REFS`) is within that tolerance plus two sigma of the joint's prediction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

REFS = 4  # reference joints per template: four fix a point, two a circle about their axis
MIN_REFS = 3  # ... at least three rigid ones: two leave a circle, and a limb crosses it
MAX_TEMPLATES_PER_JOINT = 2  # memory bound: templates kept, per joint of the skeleton


@dataclass(slots=True)
class SpareMemory:
    """One subject's spare markers: ids being learned, and the templates learned."""

    # per unlabeled id in view: frames with joint j measured, sum and sum of squares of the
    # distance to it (mm), and the bitmask of joints measured while it was in view
    ids: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    n: IntArray = field(default_factory=lambda: np.zeros((0, 0), np.int64))
    s: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    s2: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    bits: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    x0: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # where it was first, mm
    moved: FloatArray = field(default_factory=lambda: np.zeros(0))  # farthest from there, mm
    # templates: reference joints (-1: none), their distances and tolerances (mm), bitmask of
    # joints the spare is not, time last learned or recognised (s)
    refs: IntArray = field(default_factory=lambda: np.zeros((0, REFS), np.int64))
    dist: FloatArray = field(default_factory=lambda: np.zeros((0, REFS)))
    tol: FloatArray = field(default_factory=lambda: np.zeros((0, REFS)))
    not_bits: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    used_t: FloatArray = field(default_factory=lambda: np.zeros(0))

    def learn(
        self,
        markers: FloatArray,
        idx: IntArray,
        ids: IntArray,
        positions: FloatArray,
        measured: BoolArray,
        floor_rel: float,
        floor_mm: float,
        noise_mm: float,
        min_frames: int,
        t: float,
    ) -> None:
        """Add this frame: ``idx`` the unlabeled markers, ``measured`` (J,) the joints whose
        marker is measured and trusted at ``positions``. Ids no longer in view become templates
        (an id that got labeled is dropped: the tracker took it for a joint)."""
        nj = positions.shape[0]
        if self.n.shape[1] != nj:
            self.n = np.zeros((0, nj), np.int64)
            self.s = self.s2 = np.zeros((0, nj))
        gone = ~np.isin(self.ids, ids)
        for r in np.flatnonzero(gone):
            self._finish(int(r), positions, measured, floor_rel, floor_mm, noise_mm, min_frames, t)
        self.ids, self.n, self.s, self.s2, self.bits, self.x0, self.moved = accumulate(
            markers, idx, ids, positions, measured, self.ids, self.n, self.s, self.s2, self.bits,
            self.x0, self.moved,
        )  # fmt: skip

    def _finish(
        self,
        r: int,
        positions: FloatArray,
        measured: BoolArray,
        floor_rel: float,
        floor_mm: float,
        noise_mm: float,
        min_frames: int,
        t: float,
    ) -> None:
        n = self.n[r]
        ok = n >= min_frames
        if ok.sum() < MIN_REFS or self.bits[r] == 0:
            return
        mean = np.where(ok, self.s[r] / np.maximum(n, 1), 0.0)
        var = np.where(ok, self.s2[r] / np.maximum(n, 1) - mean * mean, np.inf)
        std = np.sqrt(np.maximum(var, 0.0))
        rigid = ok & (std <= (floor_rel * mean + floor_mm) / 3.0)
        if rigid.sum() < MIN_REFS:
            return
        cand = np.flatnonzero(rigid)
        pick = cand[np.argsort(mean[cand], kind="stable")[:REFS]]  # nearest: least lever arm
        refs = np.full(REFS, -1, np.int64)
        refs[: pick.shape[0]] = pick
        dist = np.zeros(REFS)
        dist[: pick.shape[0]] = mean[pick]
        tols = np.zeros(REFS)
        tols[: pick.shape[0]] = floor_rel * mean[pick] + floor_mm
        # Distances that stayed put while nothing moved say nothing about what is rigid (a
        # subject standing still at the start: a hanging hand is rigid with the thigh). It
        # must have moved three times the widest band its distances are held to.
        if self.moved[r] <= 3.0 * float(np.max(tols)):
            return
        # The template says nothing about a joint whose marker, now, sits where it puts the
        # spare (from the references but that joint): a marker there may be either (a wrist
        # bar's two markers, at one distance from the elbow and the hand).
        not_bits = int(self.bits[r])
        for j in np.flatnonzero(measured).tolist():
            if (not_bits >> j) & 1 and _fits(positions[j], positions, measured, refs, dist,
                                             tols, j):  # fmt: skip
                not_bits &= ~(1 << j)
        if not_bits == 0:
            return
        same = _same_template(self.refs, self.dist, self.tol, refs, dist)
        if same >= 0:  # the same spare seen again: what it is not adds up
            self.not_bits[same] |= not_bits
            self.refs[same], self.dist[same], self.tol[same] = refs, dist, tols
            self.used_t[same] = t
            return
        cap = MAX_TEMPLATES_PER_JOINT * self.n.shape[1]
        if self.refs.shape[0] >= cap:
            keep = np.argsort(-self.used_t, kind="stable")[: cap - 1]
            self.refs, self.dist, self.tol = self.refs[keep], self.dist[keep], self.tol[keep]
            self.not_bits, self.used_t = self.not_bits[keep], self.used_t[keep]
        self.refs = np.vstack([self.refs, refs[None]])
        self.dist = np.vstack([self.dist, dist[None]])
        self.tol = np.vstack([self.tol, tols[None]])
        self.not_bits = np.append(self.not_bits, not_bits)
        self.used_t = np.append(self.used_t, t)


def _fits(
    x: FloatArray,
    positions: FloatArray,
    measured: BoolArray,
    refs: IntArray,
    dist: FloatArray,
    tol: FloatArray,
    skip: int,
) -> bool:
    """Does the point ``x`` sit at the template's distances from its measured references
    (at least :data:`MIN_REFS` of them, ``skip`` not counted)?"""
    used = 0
    for a in range(REFS):
        j = int(refs[a])
        if j < 0 or j == skip or not measured[j]:
            continue
        used += 1
        if abs(float(np.linalg.norm(x - positions[j])) - dist[a]) > tol[a]:
            return False
    return used >= MIN_REFS


def _same_template(
    refs: IntArray, dist: FloatArray, tol: FloatArray, new_refs: IntArray, new_dist: FloatArray
) -> int:
    """The stored template the new one describes too (two shared references, all shared
    within tolerance), or -1."""
    for k in range(refs.shape[0]):
        shared = 0
        fits = True
        for a in range(REFS):
            j = refs[k, a]
            if j < 0:
                continue
            hit = np.flatnonzero(new_refs == j)
            if hit.shape[0]:
                shared += 1
                fits = fits and abs(new_dist[hit[0]] - dist[k, a]) <= tol[k, a]
        if shared >= MIN_REFS and fits:
            return k
    return -1


@numba.njit(cache=True)
def accumulate(
    markers: FloatArray,
    idx: IntArray,
    ids: IntArray,
    positions: FloatArray,
    measured: BoolArray,
    old_ids: IntArray,
    old_n: IntArray,
    old_s: FloatArray,
    old_s2: FloatArray,
    old_bits: IntArray,
    old_x0: FloatArray,
    old_moved: FloatArray,
) -> tuple[IntArray, IntArray, FloatArray, FloatArray, IntArray, FloatArray, FloatArray]:
    """The per-id sums of :meth:`SpareMemory.learn` for the unlabeled markers ``idx``: an id's
    old row carried, plus this frame's distances to the measured joints."""
    m = idx.shape[0]
    nj = positions.shape[0]
    new_ids = np.empty(m, np.int64)
    n = np.zeros((m, nj), np.int64)
    s = np.zeros((m, nj))
    s2 = np.zeros((m, nj))
    bits = np.zeros(m, np.int64)
    x0 = np.empty((m, 3))
    moved = np.zeros(m)
    here = 0
    for j in range(nj):
        if measured[j]:
            here |= 1 << j
    for k in range(m):
        i = idx[k]
        new_ids[k] = ids[i]
        x0[k] = markers[i]
        for r in range(old_ids.shape[0]):
            if old_ids[r] == ids[i]:
                n[k] = old_n[r]
                s[k] = old_s[r]
                s2[k] = old_s2[r]
                bits[k] = old_bits[r]
                x0[k] = old_x0[r]
                moved[k] = old_moved[r]
        moved[k] = max(moved[k], np.sqrt(((markers[i] - x0[k]) ** 2).sum()))
        bits[k] |= here
        for j in range(nj):
            if not measured[j]:
                continue
            d2 = 0.0
            for c in range(3):
                e = markers[i, c] - positions[j, c]
                d2 += e * e
            d = np.sqrt(d2)
            n[k, j] += 1
            s[k, j] += d
            s2[k, j] += d * d
    return new_ids, n, s, s2, bits, x0, moved


@numba.njit(cache=True)
def recognised_spares(
    markers: FloatArray, available: BoolArray, ids: IntArray, known_ids: IntArray,
    pred: FloatArray, sig: FloatArray, recent: BoolArray, refs: IntArray, dist: FloatArray,
    tol: FloatArray, not_bits: IntArray,
) -> tuple[IntArray, IntArray]:  # fmt: skip
    """Available markers under an id not in ``known_ids`` that fit a template: every reference
    joint measured last frame (``recent``, at least :data:`MIN_REFS`) within its tolerance
    plus 2 sigma of its prediction. Returns their indices and the joints each is not."""
    n = markers.shape[0]
    out_i = np.empty(n, np.int64)
    out_b = np.empty(n, np.int64)
    c = 0
    for i in range(n):
        if not available[i]:
            continue
        known = False
        for r in range(known_ids.shape[0]):
            known = known or known_ids[r] == ids[i]
        if known:
            continue
        b = 0
        for k in range(refs.shape[0]):
            used = 0
            fits = True
            for a in range(refs.shape[1]):
                j = refs[k, a]
                if j < 0 or not recent[j]:
                    continue
                d2 = 0.0
                for q in range(3):
                    e = markers[i, q] - pred[j, q]
                    d2 += e * e
                used += 1
                fits = fits and abs(np.sqrt(d2) - dist[k, a]) <= tol[k, a] + 2.0 * sig[j]
            if used >= MIN_REFS and fits:
                b |= not_bits[k]
        if b != 0:
            out_i[c] = i
            out_b[c] = b
            c += 1
    return out_i[:c], out_b[:c]
