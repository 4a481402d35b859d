"""The auto policy: PCA for a T-pose, the tree otherwise; it reports which one ran."""

from __future__ import annotations

import pytest

from service.tracking.anthropometry import estimate_from_height
from service.tracking.init import initialize
from service.tracking.skeleton import Skeleton

from .poses import Pose, arms_down


def test_auto_runs_pca_on_a_tpose(tpose: Pose, paper19: Skeleton) -> None:
    res = initialize(paper19, tpose.markers, tpose.head_position, tpose.head_rotation)
    assert res.method == "pca"
    assert res.success
    assert res.marker_index.tolist() == tpose.labels().tolist()
    assert res.tpose_score > 0.5


def test_auto_runs_the_tree_otherwise(paper19: Skeleton) -> None:
    bent = arms_down(paper19, heading=0.3)
    res = initialize(
        paper19,
        bent.markers,
        bent.head_position,
        bent.head_rotation,
        anthropometry=estimate_from_height(1750),
    )
    assert res.tpose_score < 0.5
    assert res.method == "tree"
    assert "nodes_expanded" in res.info


def test_forced_methods_and_errors(tpose: Pose, paper19: Skeleton) -> None:
    args = (paper19, tpose.markers, tpose.head_position, tpose.head_rotation)
    assert initialize(*args, method="tree").method == "tree"
    assert initialize(*args, method="pca").method == "pca"
    with pytest.raises(ValueError, match="unknown init method 'magic'"):
        initialize(*args, method="magic")
    few = initialize(paper19, tpose.markers[:5], tpose.head_position, tpose.head_rotation)
    assert not few.success
    assert few.info["reason"] == "5 markers for 18 joints"
