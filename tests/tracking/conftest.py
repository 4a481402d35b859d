"""Fixtures for the tracking tests (poses are built in ``poses.py``)."""

from __future__ import annotations

import pytest

from service.tracking.skeleton import Skeleton, load_skeleton

from .poses import Pose, make_pose


@pytest.fixture(scope="session")
def paper19() -> Skeleton:
    return load_skeleton("paper-19")


@pytest.fixture(scope="session")
def paper17() -> Skeleton:
    return load_skeleton("paper-17")


@pytest.fixture
def tpose(paper19: Skeleton) -> Pose:
    return make_pose(paper19, heading=0.7, origin=(300.0, -200.0, 0.0))
