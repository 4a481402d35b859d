"""The SOM: vectorised fast path == plain reference loop; distances; matching; reference model."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.som import (
    SelfOrganizingMap,
    match_nearest,
    pairwise_sq_distances,
    restore_lengths,
)


def test_distance_expansion_matches_direct_differences() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-3000, 3000, (20, 3))
    b = np.vstack([rng.uniform(-3000, 3000, (7, 3)), a[:2]])
    direct = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    fast = pairwise_sq_distances(a, b)
    assert np.allclose(fast, direct, rtol=1e-9, atol=1e-3)
    assert fast.min() >= 0.0  # clipped: equal points never come out negative


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("seed", range(5))
def test_vectorised_adapt_equals_reference_loop(seed: int, backend: str) -> None:
    rng = np.random.default_rng(seed)
    protos = rng.uniform(-800, 800, (12, 3))
    markers = protos[1:] + rng.normal(0, 60, (11, 3))
    markers = np.vstack([markers, rng.uniform(-800, 800, (3, 3))])  # ghosts too
    fixed = np.zeros(12, bool)
    fixed[0] = True
    kw = {"epsilon": 0.5, "epsilon_others": 0.05, "sigma": 100.0, "iterations": 6}
    fast = SelfOrganizingMap(**kw, backend=backend).fit(protos, fixed)
    slow = SelfOrganizingMap(**kw).fit(protos, fixed)
    fast.adapt(markers)
    slow.adapt_reference(markers)
    assert fast.n_iter_ == slow.n_iter_
    assert np.allclose(fast.prototypes_, slow.prototypes_, atol=1e-9)
    assert np.array_equal(fast.prototypes_[0], protos[0])  # fixed neuron never moves
    assert not np.allclose(fast.prototypes_[1:], protos[1:])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_winner_moves_by_epsilon_and_others_much_less(backend: str) -> None:
    protos = np.array([[0.0, 0, 0], [100.0, 0, 0], [2000.0, 0, 0]])
    som = SelfOrganizingMap(iterations=1, backend=backend).fit(protos)
    som.adapt(np.array([[0.0, 200.0, 0.0]]))
    m = som.prototypes_
    assert np.allclose(m[0], [0, 100, 0])  # winner: eps 0.5 of the way
    h = np.exp(-(100.0**2) / (2 * 100.0**2))
    assert np.allclose(m[1], [100 - 0.05 * h * 100, 0.05 * h * 200, 0])
    assert np.allclose(m[2], protos[2], atol=1e-6)  # far neuron: kernel ~ 0


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_iterations_stop_when_converged(backend: str) -> None:
    protos = np.array([[0.0, 0, 0], [500.0, 0, 0]])
    som = SelfOrganizingMap(iterations=50, tolerance=0.5, backend=backend).fit(protos)
    som.adapt(np.array([[10.0, 0, 0], [510.0, 0, 0]]))
    assert 1 < som.n_iter_ < 50
    assert np.allclose(som.prototypes_, [[10, 0, 0], [510, 0, 0]], atol=1.0)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"epsilon": 1.5}, "epsilon must be in \\[0, 1\\], got 1.5"),
        ({"sigma": 0.0}, "sigma must be > 0 mm, got 0.0"),
        ({"iterations": 0}, "iterations must be an int >= 1, got 0"),
        ({"backend": "gpu"}, "backend must be one of auto, numpy, numba, got 'gpu'"),
    ],
)
def test_bad_parameters(kw: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SelfOrganizingMap(**kw).fit(np.zeros((3, 3)))


def test_bad_prototypes() -> None:
    with pytest.raises(ValueError, match="finite \\(J, 3\\)"):
        SelfOrganizingMap().fit(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="fixed must have shape"):
        SelfOrganizingMap().fit(np.zeros((3, 3)), np.zeros(2, bool))


def test_match_nearest_uses_each_marker_once_and_gates() -> None:
    joints = np.array([[0.0, 0, 0], [10.0, 0, 0], [1000.0, 0, 0], [np.nan, 0, 0]])
    markers = np.array([[4.0, 0, 0], [30.0, 0, 0]])
    got = match_nearest(joints, markers, gate=100.0)
    # joint 0 is nearest to marker 0 (4 mm) -> joint 1 takes marker 1; joint 2 is beyond the gate
    assert got.tolist() == [0, 1, -1, -1]
    assert match_nearest(joints, np.zeros((0, 3)), 100.0).tolist() == [-1] * 4


def test_restore_lengths_keeps_direction_and_length() -> None:
    pos = np.array([[0.0, 0, 0], [300.0, 0, 0], [300.0, 10.0, 0]])
    parents = np.array([-1, 0, 1])
    lengths = np.array([np.nan, 300.0, 250.0])
    out = restore_lengths(pos, parents, lengths, np.array([False, False, True]))
    assert np.allclose(out[2], [300.0, 250.0, 0.0])
    assert np.array_equal(out[:2], pos[:2])


def test_stimulus_gate_skips_far_markers() -> None:
    protos = np.array([[0.0, 0, 0], [300.0, 0, 0]])
    near, far = np.array([[20.0, 0, 0]]), np.array([[0.0, 3000.0, 0]])
    for backend in ("numpy", "numba"):
        gated = SelfOrganizingMap(iterations=1, stimulus_gate=500.0, backend=backend).fit(protos)
        gated.adapt(np.vstack([near, far]))
        assert np.allclose(gated.prototypes_[0], [10.0, 0, 0])  # only the near marker pulled
        paper = SelfOrganizingMap(iterations=1, backend=backend).fit(protos)
        paper.adapt(np.vstack([near, far]))
        assert paper.prototypes_[0][1] > 1000  # the paper's SOM follows the stray marker
