"""PCA alignment (paper 4.2): a T-pose at any heading and position is labeled completely."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.pca_init import (
    PcaInitializer,
    assign_markers,
    body_axes,
    looks_like_tpose,
    principal_axes,
)
from service.tracking.skeleton import Skeleton, heading_rotation

from .poses import arms_down, bend_pose, make_pose


@pytest.mark.parametrize("name", ["paper19", "paper17"])
def test_tpose_at_random_headings_and_places_is_labeled(
    name: str, request: pytest.FixtureRequest
) -> None:
    sk: Skeleton = request.getfixturevalue(name)
    rng = np.random.default_rng(11)
    for _ in range(40):
        heading = rng.uniform(-np.pi, np.pi)
        origin = (rng.uniform(-1400, 1400), rng.uniform(-1900, 1900), 0.0)
        pose = make_pose(
            sk, height=rng.uniform(1500, 1950), heading=heading, origin=origin, rng=rng, noise=8.0
        )
        pca = PcaInitializer(sk).fit(pose.markers, pose.head_position, pose.head_rotation)
        assert pca.marker_index_.tolist() == pose.labels().tolist(), heading


def test_head_orientation_decides_left_and_right(paper19: Skeleton) -> None:
    pose = make_pose(paper19, heading=0.4)
    turned = heading_rotation(paper19, 0.4 + np.pi)  # head says: facing the other way
    pca = PcaInitializer(paper19).fit(pose.markers, pose.head_position, turned)
    got = pca.marker_index_
    mirror = paper19.mirror()
    assert got.tolist() == pose.labels()[mirror].tolist()  # every left joint took its twin


def test_body_axes_are_oriented_by_the_head(paper19: Skeleton) -> None:
    pose = make_pose(paper19, heading=2.0)
    cloud = np.vstack([pose.markers, pose.head_position])
    axes = body_axes(cloud, pose.head_rotation, paper19)
    assert np.allclose(axes[0], [np.cos(2.0), np.sin(2.0), 0.0], atol=0.05)
    assert axes[1][2] > 0.99
    assert np.allclose(axes @ axes.T, np.eye(3), atol=1e-9)


def test_principal_axes_signs_are_deterministic() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3)) * [300, 100, 10]
    a1, v1 = principal_axes(pts)
    a2, _ = principal_axes(pts[::-1].copy())
    assert np.allclose(a1, a2)
    assert v1[0] > v1[1] > v1[2]


def test_looks_like_tpose(paper19: Skeleton) -> None:
    rng = np.random.default_rng(2)
    pose = make_pose(paper19, heading=1.0)
    cloud = np.vstack([pose.markers, pose.head_position])
    assert looks_like_tpose(cloud, pose.head_rotation, paper19) > 0.8
    down = arms_down(paper19, heading=1.0)
    cloud = np.vstack([down.markers, down.head_position])
    assert looks_like_tpose(cloud, down.head_rotation, paper19) < 0.2
    bent = make_pose(paper19, joints=bend_pose(paper19, pose.joints, rng, 1.2), heading=1.0)
    assert looks_like_tpose(np.zeros((2, 3)), bent.head_rotation, paper19) == 0.0


def test_assignment_never_shares_a_marker() -> None:
    joints = np.array([[0.0, 0, 0], [0.0, 0, 0], [5.0, 0, 0]])
    markers = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    got = assign_markers(joints, markers, np.array([1, 2]), gate=100.0)
    assert sorted(got[1:].tolist()) == [0, 1]
    assert got[0] == -1


def test_too_few_markers(paper19: Skeleton) -> None:
    with pytest.raises(ValueError, match="at least 2 markers, got 1"):
        PcaInitializer(paper19).fit(np.zeros((1, 3)), np.zeros(3), np.eye(3))
