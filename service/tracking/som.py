"""The self-organizing map of the paper (section 5): neurons are the skeleton's joints.

Theory of operation
-------------------
The map holds one prototype vector ``m_i`` (a 3D position, mm) per joint. Each frame every
marker ``x`` is presented in turn (one *iteration* presents all markers once):

1. the winner is the nearest prototype, ``b = argmin_i ||x - m_i||``  (paper eq. 2);
2. every prototype moves towards ``x``: ``m_i += eps_i * H_bi * (x - m_i)`` with the Gaussian
   kernel ``H_bi = exp(-||m_b - m_i||^2 / (2 sigma_i^2))``  (eqs. 3, 4) -- the winner with the
   learning rate ``epsilon`` and radius ``sigma``, the other neurons with the "much lower"
   ``epsilon_others`` / ``sigma_others``.

Iterations repeat until the mean marker-to-winner distance changes by less than ``tolerance``
mm or ``iterations`` is reached (the paper's "abort criteria"). Fixed neurons (the head, given by
its 6DOF body) never win and never move. After adaptation, the *reference model* keeps bone
lengths for joints no marker claimed (:func:`restore_lengths`): they keep their direction from the
parent but get back their reference length, so an occluded limb does not collapse onto its
neighbours. Labels come from nearest neighbours (:func:`match_nearest`).

``backend="numpy"`` is vectorised over neurons (one stimulus at a time, because the online rule
is sequential); ``backend="numba"`` runs the same loops compiled (the per-stimulus numpy calls
cost ~10 us each, which dominates at ~19 neurons); ``"auto"`` is numba.
``adapt_reference`` is the algorithm as plain Python loops, kept for the tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba  # a declared dependency; compiled kernel ~10x faster than numpy calls here
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def pairwise_sq_distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """(n, m) float64, mm^2: squared Euclidean distances between rows of a (n, 3) and b (m, 3).

    Uses the expansion ||a||^2 - 2 a.b + ||b||^2 (one matrix product instead of an (n, m, 3)
    temporary). Rounding hazard: with room coordinates of a few metres the three terms are ~1e7
    mm^2 and cancel, so equal points can come out a few 1e-6 mm^2 off zero, even negative; the
    result is clipped at 0 and is fine for ranking, not for exact-zero tests.
    """
    aa = np.einsum("ij,ij->i", a, a)
    bb = np.einsum("ij,ij->i", b, b)
    d2: FloatArray = aa[:, None] - 2.0 * (a @ b.T) + bb[None, :]
    np.maximum(d2, 0.0, out=d2)
    return d2


class SelfOrganizingMap:
    """The paper's SOM with the skeleton's joints as neurons.

    Parameters (defaults from ../shared/tracking-notes.md): ``epsilon`` winner learning rate,
    ``epsilon_others`` the other neurons' rate, ``sigma`` / ``sigma_others`` (mm) kernel radii,
    ``iterations`` maximum passes over the markers per frame, ``tolerance`` (mm) the change of the
    mean winner distance below which a frame is converged.
    """

    def __init__(
        self,
        *,
        epsilon: float = 0.5,
        epsilon_others: float = 0.05,
        sigma: float = 100.0,
        sigma_others: float | None = None,
        iterations: int = 4,
        tolerance: float = 0.5,
        stimulus_gate: float | None = None,
        backend: str = "auto",
    ) -> None:
        self.epsilon = epsilon
        self.epsilon_others = epsilon_others
        self.sigma = sigma
        self.sigma_others = sigma_others
        self.iterations = iterations
        self.tolerance = tolerance
        self.stimulus_gate = stimulus_gate
        self.backend = backend

    def _check(self) -> None:
        for name in ("epsilon", "epsilon_others"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        for name in ("sigma", "sigma_others"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 mm, got {value!r}")
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"iterations must be an int >= 1, got {self.iterations!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")

    def fit(
        self, prototypes: FloatArray, fixed: NDArray[np.bool_] | None = None
    ) -> SelfOrganizingMap:
        """Start from ``prototypes`` (J, 3) mm; ``fixed`` (J,) bool marks neurons that never move.

        Sets ``prototypes_`` (J, 3), ``fixed_`` (J,) and ``n_iter_`` (0). Returns self.
        """
        self._check()
        protos = np.array(prototypes, dtype=np.float64)
        if protos.ndim != 2 or protos.shape[1] != 3 or not np.all(np.isfinite(protos)):
            raise ValueError(f"prototypes must be a finite (J, 3) array, got shape {protos.shape}")
        self.prototypes_ = protos
        self.fixed_ = (
            np.zeros(len(protos), bool) if fixed is None else np.asarray(fixed, bool).copy()
        )
        if self.fixed_.shape != (len(protos),):
            raise ValueError(f"fixed must have shape ({len(protos)},), got {self.fixed_.shape}")
        self.n_iter_ = 0
        return self

    def _rates(self) -> tuple[float, float, float]:
        # The winner's kernel is H_bb = exp(0) = 1 whatever its radius, so sigma only matters
        # as the others' radius unless sigma_others is set.
        s_other = self.sigma if self.sigma_others is None else self.sigma_others
        return self.epsilon, self.epsilon_others, 1.0 / (2.0 * s_other**2)

    def _stimuli(self, markers: FloatArray) -> FloatArray:
        x = np.asarray(markers, np.float64).reshape(-1, 3)
        if self.stimulus_gate is None or not len(x):
            return x
        free = self.prototypes_[~self.fixed_]
        if not len(free):
            return x
        near = pairwise_sq_distances(x, free).min(axis=1) <= self.stimulus_gate**2
        out: FloatArray = x[near]
        return out

    def adapt(self, markers: FloatArray, iterations: int | None = None) -> FloatArray:
        """Adapt to one frame's markers (n, 3) mm (finite rows); returns ``prototypes_``."""
        m = self.prototypes_
        x_all = self._stimuli(markers)
        n_iter = self.iterations if iterations is None else iterations
        self.n_iter_ = 0
        if len(x_all) == 0 or self.fixed_.all():
            return m
        eps_b, eps_o, k_o = self._rates()
        if self.backend in ("numba", "auto"):
            kernel = _compiled_kernel()
            self.n_iter_ = int(
                kernel(m, x_all, self.fixed_, eps_b, eps_o, k_o, n_iter, self.tolerance)
            )
            return m
        free = ~self.fixed_
        eps = np.where(free, eps_o, 0.0)
        blocked = np.where(free, 0.0, np.inf)  # fixed neurons never win
        previous = math.inf
        for _ in range(n_iter):
            total = 0.0
            for x in x_all:
                diff = x - m  # (J, 3)
                d2 = np.einsum("ij,ij->i", diff, diff) + blocked
                b = int(np.argmin(d2))
                total += math.sqrt(d2[b])
                g = m - m[b]
                g2 = np.einsum("ij,ij->i", g, g)
                rate = eps * np.exp(-k_o * g2)
                rate[b] = eps_b  # H_bb = exp(0) = 1 with any sigma
                m += rate[:, None] * diff
            self.n_iter_ += 1
            mean = total / len(x_all)
            if abs(previous - mean) < self.tolerance:
                break
            previous = mean
        return m

    def adapt_reference(self, markers: FloatArray, iterations: int | None = None) -> FloatArray:
        """The same as :meth:`adapt`, written as plain loops (slow; for tests)."""
        m = [list(map(float, row)) for row in self.prototypes_]
        eps_b, eps_o, k_o = self._rates()
        n_iter = self.iterations if iterations is None else iterations
        self.n_iter_ = 0
        pts = [list(map(float, row)) for row in self._stimuli(markers)]
        if not pts or self.fixed_.all():
            return self.prototypes_
        previous = math.inf
        for _ in range(n_iter):
            total = 0.0
            for x in pts:
                best, best_d = -1, math.inf
                for i, mi in enumerate(m):
                    if self.fixed_[i]:
                        continue
                    d = math.dist(x, mi)
                    if d < best_d:
                        best, best_d = i, d
                total += best_d
                mb = list(m[best])
                for i, mi in enumerate(m):
                    if self.fixed_[i]:
                        continue
                    rate = eps_b if i == best else eps_o * math.exp(-k_o * math.dist(mb, mi) ** 2)
                    for k in range(3):
                        mi[k] += rate * (x[k] - mi[k])
            self.n_iter_ += 1
            mean = total / len(pts)
            if abs(previous - mean) < self.tolerance:
                break
            previous = mean
        self.prototypes_ = np.array(m, dtype=np.float64)
        return self.prototypes_


BACKENDS = ("auto", "numpy", "numba")


def _adapt_kernel(
    m: FloatArray,
    x_all: FloatArray,
    fixed: NDArray[np.bool_],
    eps_b: float,
    eps_o: float,
    k_o: float,
    n_iter: int,
    tolerance: float,
) -> int:
    """The online rule as scalar loops over (J, 3) ``m`` in place; returns the passes made."""
    n_j = m.shape[0]
    previous = np.inf
    done = 0
    g2 = np.empty(n_j)
    for _ in range(n_iter):
        total = 0.0
        for xi in range(x_all.shape[0]):
            best, best_d = -1, np.inf
            for i in range(n_j):
                if fixed[i]:
                    continue
                d = 0.0
                for k in range(3):
                    diff = x_all[xi, k] - m[i, k]
                    d += diff * diff
                if d < best_d:
                    best, best_d = i, d
            total += math.sqrt(best_d)
            for i in range(n_j):
                g = 0.0
                for k in range(3):
                    diff = m[i, k] - m[best, k]
                    g += diff * diff
                g2[i] = g
            for i in range(n_j):
                if fixed[i]:
                    continue
                rate = eps_b if i == best else eps_o * math.exp(-k_o * g2[i])
                for k in range(3):
                    m[i, k] += rate * (x_all[xi, k] - m[i, k])
        done += 1
        mean = total / x_all.shape[0]
        if abs(previous - mean) < tolerance:
            break
        previous = mean
    return done


_KERNEL: list[Callable[..., Any]] = []


def _compiled_kernel() -> Callable[..., Any]:
    """The numba-compiled ``_adapt_kernel``, compiled (or loaded from numba's disk cache) once.

    Where no cache directory is writable (a read-only install) it compiles without caching.
    """
    if not _KERNEL:
        args = (np.zeros((2, 3)), np.ones((1, 3)), np.zeros(2, np.bool_), 0.5, 0.05, 1e-4, 1, 0.5)
        try:
            kernel = numba.njit(cache=True, nogil=True)(_adapt_kernel)
            kernel(*args)
        except (RuntimeError, OSError):  # pragma: no cover - depends on the install
            kernel = numba.njit(cache=False, nogil=True)(_adapt_kernel)
            kernel(*args)
        _KERNEL.append(kernel)
    return _KERNEL[0]


def warm_up() -> None:
    """Compile or load the numba kernel now, so the first tracked frame does not pay for it."""
    _compiled_kernel()


def match_nearest(positions: FloatArray, markers: FloatArray, gate: float) -> IntArray:
    """(J,) marker index per joint, -1 where none: nearest neighbours, each marker used once.

    Pairs are taken in order of increasing distance (a greedy nearest-neighbour matching), so a
    joint gets its nearest marker unless a nearer joint already took it. NaN positions and pairs
    farther than ``gate`` mm stay unmatched.
    """
    out = np.full(len(positions), -1, dtype=np.int64)
    if len(markers) == 0 or len(positions) == 0:
        return out
    d2 = pairwise_sq_distances(np.nan_to_num(positions, nan=1e12), markers)
    d2[~np.all(np.isfinite(positions), axis=1)] = np.inf
    order = np.argsort(d2, axis=None, kind="stable")
    used = np.zeros(len(markers), bool)
    gate2 = gate * gate
    for flat in order:
        j, k = divmod(int(flat), len(markers))
        if d2[j, k] > gate2:
            break
        if out[j] < 0 and not used[k]:
            out[j] = k
            used[k] = True
    return out


def restore_lengths(
    positions: FloatArray, parents: IntArray, lengths: FloatArray, free: NDArray[np.bool_]
) -> FloatArray:
    """Give ``free`` joints back their reference bone length (the paper's reference model).

    positions : (J, 3) mm, parents before children; lengths : (J,) mm, the segment ending at each
    joint (ignored at the root); free : (J,) bool, joints no marker gives this frame. Each free
    joint keeps its direction from its (already corrected) parent. Returns a new array.
    """
    out = np.array(positions, dtype=np.float64)
    for j in np.flatnonzero(free):
        p = int(parents[j])
        if p < 0 or not np.isfinite(lengths[j]):
            continue
        v = out[j] - out[p]
        norm = float(np.linalg.norm(v))
        if norm > 1e-9:
            out[j] = out[p] + v * (lengths[j] / norm)
    return out
