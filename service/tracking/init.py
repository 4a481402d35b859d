"""Choosing and running an initializer: ``pca`` (paper 4.2), ``tree`` (4.3) or ``auto``.

``auto`` (the default) runs PCA alignment when the cloud looks like the reference T-pose
(:func:`service.tracking.pca_init.looks_like_tpose` >= ``tpose_threshold``) and the tree
otherwise; :class:`InitResult` says which one ran.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from service.tracking.anthropometry import (
    Anthropometry,
    SegmentLengths,
    estimate_from_head,
    segment_lengths,
)
from service.tracking.pca_init import PcaInitializer, looks_like_tpose
from service.tracking.skeleton import Skeleton
from service.tracking.som import SelfOrganizingMap
from service.tracking.tree_init import TreeInitializer, widths_from_anthropometry
from service.tracking.types import INIT_METHODS

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

METHODS = INIT_METHODS


@dataclass(slots=True)
class InitResult:
    """What an initializer found.

    method : "pca" or "tree", the one that ran
    marker_index : (J,) int64, marker per joint (-1 for the head and unassigned joints)
    positions : (J, 3) float64, mm, initial joint positions (the SOM's prototypes)
    success : every non-head joint got a marker
    cost : mean joint-marker distance (pca) or accumulated length error (tree), mm
    tpose_score : the auto policy's score for this cloud
    """

    method: str
    marker_index: IntArray
    positions: FloatArray
    success: bool
    cost: float
    tpose_score: float
    info: dict[str, object] = field(default_factory=dict)


def reference_lengths(
    skeleton: Skeleton, anthropometry: Anthropometry | None, head_position: FloatArray
) -> SegmentLengths:
    """Lengths from measurements, or estimated from the head body's height (room z, mm)."""
    if anthropometry is not None:
        return segment_lengths(skeleton, anthropometry)
    # clamp: a subject who starts crouched or sitting must not give an implausible height
    head_z = float(np.clip(head_position[2], 1000.0, 2200.0))
    estimate = estimate_from_head(head_z)
    return segment_lengths(skeleton, estimate, estimated=True)


def reference_widths(
    anthropometry: Anthropometry | None, head_position: FloatArray
) -> dict[tuple[str, str], tuple[float, float]]:
    """Shoulder and pelvic widths (mm, tolerance mm) for the tree's cross-chain constraints."""
    if anthropometry is not None:
        return widths_from_anthropometry(anthropometry)
    head_z = float(np.clip(head_position[2], 1000.0, 2200.0))
    return widths_from_anthropometry(estimate_from_head(head_z), estimated=True)


def initialize(
    skeleton: Skeleton,
    markers: FloatArray,
    head_position: FloatArray,
    head_rotation: FloatArray,
    *,
    method: str = "auto",
    anthropometry: Anthropometry | None = None,
    som: SelfOrganizingMap | None = None,
    tpose_threshold: float = 0.5,
    constraints: bool = True,
    node_budget: int = 200_000,
) -> InitResult:
    """Label one frame from scratch. markers : (n, 3) mm, finite; head : (3,) mm, (3, 3).

    Raises ValueError for an unknown method; never for a cloud it cannot label (then
    ``success`` is False).
    """
    if method not in METHODS:
        raise ValueError(f"unknown init method {method!r}; use one of {', '.join(METHODS)}")
    markers = np.asarray(markers, np.float64).reshape(-1, 3)
    head_position = np.asarray(head_position, np.float64)
    cloud = np.vstack([markers, head_position])
    score = looks_like_tpose(cloud, head_rotation, skeleton)
    chosen = method if method != "auto" else ("pca" if score >= tpose_threshold else "tree")
    need = skeleton.n_joints - 1
    if len(markers) < need:
        return InitResult(
            chosen,
            np.full(skeleton.n_joints, -1, np.int64),
            np.full((skeleton.n_joints, 3), np.nan),
            False,
            float("inf"),
            score,
            {"reason": f"{len(markers)} markers for {need} joints"},
        )
    if chosen == "pca":
        pca = PcaInitializer(skeleton, som=som).fit(markers, head_position, head_rotation)
        took = pca.marker_index_ >= 0
        return InitResult(
            "pca",
            pca.marker_index_,
            pca.positions_,
            bool(took.sum() == need),
            pca.cost_,
            score,
        )
    lengths = reference_lengths(skeleton, anthropometry, head_position)
    widths = reference_widths(anthropometry, head_position)
    tree = TreeInitializer(
        skeleton, lengths, constraints=constraints, node_budget=node_budget, widths=widths
    )
    tree.fit(markers, head_position, head_rotation)
    return InitResult(
        "tree",
        tree.marker_index_,
        tree.positions_,
        tree.success_,
        tree.cost_,
        score,
        {"nodes_expanded": tree.nodes_expanded_, "truncated": tree.truncated_},
    )
