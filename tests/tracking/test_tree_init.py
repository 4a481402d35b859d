"""Tree-based initialization (paper 4.3): costs, pruning, node budget, the extra constraints."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.anthropometry import lengths_from_positions
from service.tracking.skeleton import Skeleton, tpose_positions
from service.tracking.tree_init import TreeInitializer, widths_from_anthropometry

from .poses import Pose, bend_pose, make_pose


def _bent(sk: Skeleton, rng: np.random.Generator, ghosts: int = 0) -> tuple[Pose, object]:
    heading = rng.uniform(-np.pi, np.pi)
    base = tpose_positions(sk, rng.uniform(1550, 1900), heading=heading)
    lengths = lengths_from_positions(sk, base)
    joints = bend_pose(sk, base, rng)
    return make_pose(sk, joints=joints, heading=heading, rng=rng, noise=5.0, ghosts=ghosts), lengths


def test_bent_poses_with_constraints_are_labeled(paper19: Skeleton) -> None:
    rng = np.random.default_rng(5)
    right = 0
    for _ in range(40):
        pose, lengths = _bent(paper19, rng, ghosts=2)
        tree = TreeInitializer(paper19, lengths).fit(
            pose.markers, pose.head_position, pose.head_rotation
        )
        right += tree.marker_index_.tolist() == pose.labels().tolist()
        used = tree.marker_index_[tree.marker_index_ >= 0]
        assert len(set(used.tolist())) == len(used)  # a marker in one subchain only
    assert right >= 36  # random bends sometimes cross the legs, which side_joints=2 rejects


def test_without_constraints_chains_may_share_markers(paper19: Skeleton) -> None:
    rng = np.random.default_rng(5)
    shared = right_with = right_without = 0
    for _ in range(40):
        pose, lengths = _bent(paper19, rng, ghosts=2)
        args = (pose.markers, pose.head_position, pose.head_rotation)
        free = TreeInitializer(paper19, lengths, constraints=False).fit(*args)
        used = free.marker_index_[free.marker_index_ >= 0]
        shared += len(set(used.tolist())) < len(used)
        right_without += free.marker_index_.tolist() == pose.labels().tolist()
        right_with += (
            TreeInitializer(paper19, lengths).fit(*args).marker_index_.tolist()
            == pose.labels().tolist()
        )
    assert shared > 0
    assert right_with > right_without


def test_pruning_and_budget(paper19: Skeleton) -> None:
    rng = np.random.default_rng(9)
    pose, lengths = _bent(paper19, rng)
    args = (pose.markers, pose.head_position, pose.head_rotation)
    tree = TreeInitializer(paper19, lengths).fit(*args)
    n = len(pose.markers)
    unpruned = sum(n - d for joints in paper19.chains.values() for d in range(len(joints)))
    assert 0 < tree.nodes_expanded_ < unpruned  # pruning keeps far fewer than one level's worth
    assert tree.nodes_evaluated_ > tree.nodes_expanded_
    assert not tree.truncated_
    tight = TreeInitializer(paper19, lengths, node_budget=8).fit(*args)
    assert tight.truncated_
    assert tight.nodes_expanded_ <= 8
    assert not tight.success_
    wide = TreeInitializer(paper19, lengths, prune=4.0).fit(*args)
    assert wide.nodes_expanded_ > tree.nodes_expanded_
    assert wide.marker_index_.tolist() == tree.marker_index_.tolist()


def test_left_and_right_come_from_the_head(paper19: Skeleton) -> None:
    rng = np.random.default_rng(1)
    pose, lengths = _bent(paper19, rng)
    heading = np.arctan2(pose.head_rotation[1, 0], pose.head_rotation[0, 0])
    from service.tracking.skeleton import heading_rotation

    turned = heading_rotation(paper19, heading + np.pi)
    tree = TreeInitializer(paper19, lengths).fit(pose.markers, pose.head_position, turned)
    assert tree.marker_index_.tolist() == pose.labels()[paper19.mirror()].tolist()


def test_missing_markers_fail_cleanly(paper19: Skeleton) -> None:
    rng = np.random.default_rng(2)
    pose, lengths = _bent(paper19, rng)
    keep = pose.truth != paper19.index("l_wrist")
    tree = TreeInitializer(paper19, lengths).fit(
        pose.markers[keep], pose.head_position, pose.head_rotation
    )
    assert not tree.success_
    assert tree.cost_ == float("inf")


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"prune": 0.0}, "prune must be > 0, got 0.0"),
        ({"node_budget": 0}, "node_budget must be an int >= 1, got 0"),
        ({"k_best": 0}, "k_best must be an int >= 1, got 0"),
    ],
)
def test_bad_parameters(paper19: Skeleton, kw: dict[str, float], message: str) -> None:
    lengths = lengths_from_positions(paper19, tpose_positions(paper19))
    with pytest.raises(ValueError, match=message):
        TreeInitializer(paper19, lengths, **kw).fit(np.zeros((20, 3)), np.zeros(3), np.eye(3))


def test_widths_from_the_anthropometry() -> None:
    from service.tracking.anthropometry import estimate_from_height

    a = estimate_from_height(1800.0)
    w = widths_from_anthropometry(a)
    assert w[("l_shoulder", "r_shoulder")] == pytest.approx(
        (a.shoulder_width, 0.15 * a.shoulder_width + 15)
    )
    assert w[("l_pelvis", "r_pelvis")] == pytest.approx(
        (a.pelvic_width, 0.05 * a.pelvic_width + 15)
    )
    wide = widths_from_anthropometry(a, estimated=True)
    assert wide[("l_pelvis", "r_pelvis")][1] == pytest.approx(0.15 * a.pelvic_width + 15)


def test_widths_enter_the_combination(paper19: Skeleton) -> None:
    rng = np.random.default_rng(3)
    pose, lengths = _bent(paper19, rng)
    args = (pose.markers, pose.head_position, pose.head_rotation)
    pelvis = np.linalg.norm(
        pose.markers[pose.labels()[paper19.index("l_pelvis")]]
        - pose.markers[pose.labels()[paper19.index("r_pelvis")]]
    )
    plain = TreeInitializer(paper19, lengths).fit(*args)
    right = TreeInitializer(paper19, lengths, widths={("l_pelvis", "r_pelvis"): (pelvis, 10.0)})
    wrong = TreeInitializer(
        paper19, lengths, widths={("l_pelvis", "r_pelvis"): (pelvis + 100.0, 10.0)}
    )
    right.fit(*args)
    wrong.fit(*args)
    assert right.marker_index_.tolist() == pose.labels().tolist()
    assert right.combination_cost_ == pytest.approx(plain.combination_cost_, abs=1e-9)
    # the same labels cost 10 tolerances more when the width is 100 mm off (or another
    # combination is chosen that is cheaper than that)
    assert wrong.combination_cost_ > plain.combination_cost_ + 1.0
    assert wrong.combination_cost_ <= plain.combination_cost_ + 10.0 + 1e-9


def test_toe_cue_breaks_an_ankle_toe_tie(paper19: Skeleton) -> None:
    """Toe placed so knee-toe = reference shank and the ankle 4 mm off: by lengths alone the
    swapped assignment (ankle <- toe marker, foot <- ankle marker) fits better."""
    from service.tracking.skeleton import head_frame

    rng = np.random.default_rng(4)
    fooled = tested = 0
    for trial in range(12):
        pose, lengths = _bent(paper19, rng)
        labels = pose.labels()
        _, fwd, up = head_frame(pose.head_rotation, paper19)
        down_ahead = fwd - up  # where the cue says a toe is: forward of and below the ankle
        markers = pose.markers.copy()
        cue_holds = True
        for side in "lr":
            k, a, f = (paper19.index(f"{side}_{j}") for j in ("knee", "ankle", "foot"))
            knee = markers[labels[k]]
            shank = lengths.by_child[a]
            axis = markers[labels[a]] - knee
            axis /= np.linalg.norm(axis)
            ankle = knee + (shank + 4.0) * axis
            ahead = down_ahead - (down_ahead @ axis) * axis
            ahead /= np.linalg.norm(ahead)
            # the toe on the sphere of radius `shank` around the knee, `foot` from the ankle
            angle = 2 * np.arcsin(lengths.by_child[f] / (2 * shank))
            toe = knee + shank * (np.cos(angle) * axis + np.sin(angle) * ahead)
            markers[labels[a]], markers[labels[f]] = ankle, toe
            along = (toe - ankle) @ down_ahead / np.linalg.norm(toe - ankle) / np.sqrt(2)
            cue_holds &= bool(along > 0.3)  # clearly: a near-tie needs a clear cue
        if not cue_holds:  # a shank swung far forward puts the toe above the ankle: no tie-break
            continue
        tested += 1
        args = (markers, pose.head_position, pose.head_rotation)
        ankles = [paper19.index(f"{side}_ankle") for side in "lr"]
        feet = [paper19.index(f"{side}_foot") for side in "lr"]

        def took(tree: TreeInitializer, joints: list[int]) -> set[int]:
            return set(tree.marker_index_[joints].tolist())

        # (legs may also cross in a random bend, a separate matter: compare marker sets)
        blind = TreeInitializer(paper19, lengths, cue_weight=0.0).fit(*args)
        fooled += took(blind, ankles) == set(labels[feet].tolist())
        cued = TreeInitializer(paper19, lengths).fit(*args)
        assert took(cued, ankles) == set(labels[ankles].tolist()), trial
        assert took(cued, feet) == set(labels[feet].tolist()), trial
    assert tested >= 5
    assert fooled >= tested - 1  # lengths alone prefer the swap


def test_relative_costs_and_shortfall(paper19: Skeleton) -> None:
    """Errors count per tolerance, and a too-short distance half as much as a too-long one."""
    pose = make_pose(paper19, heading=0.4)
    lengths = lengths_from_positions(paper19, pose.joints)
    labels = pose.labels()
    costs = {}
    for name, step in (("long", 6.0), ("short", -6.0)):
        markers = pose.markers.copy()
        ankle, foot = labels[paper19.index("l_ankle")], labels[paper19.index("l_foot")]
        along = markers[foot] - markers[ankle]
        markers[foot] += step * along / np.linalg.norm(along)
        tree = TreeInitializer(paper19, lengths).fit(
            markers, pose.head_position, pose.head_rotation
        )
        assert tree.marker_index_.tolist() == labels.tolist()
        assert tree.cost_ == pytest.approx(6.0)  # mm, whatever the sign
        costs[name] = tree.combination_cost_
    tol = lengths.tolerance_by_child[paper19.index("l_foot")]
    assert costs["long"] == pytest.approx(6.0 / tol)
    assert costs["short"] == pytest.approx(0.5 * 6.0 / tol)


def test_crossed_legs_cost_but_are_allowed(paper19: Skeleton) -> None:
    """Left knee swung across to the right of the right knee (lengths kept): the soft side
    rule labels it; the hard rule (``side_penalty=inf``) cannot."""
    from service.tracking.skeleton import head_frame

    pose = make_pose(paper19, heading=1.1, origin=(200.0, 100.0, 0.0))
    labels = pose.labels()
    right_axis, fwd, _ = head_frame(pose.head_rotation, paper19)
    markers = pose.markers.copy()
    pelvis = markers[labels[paper19.index("l_pelvis")]]
    r_knee = markers[labels[paper19.index("r_knee")]]
    leg = [labels[paper19.index(f"l_{j}")] for j in ("knee", "ankle", "foot")]
    for angle in np.linspace(0.0, -1.0, 101):  # swing the leg to the right, about forward
        c, s = np.cos(angle), np.sin(angle)
        k = fwd / np.linalg.norm(fwd)
        rel = markers[leg] - pelvis
        turned = rel * c + np.cross(k, rel) * s + np.outer(rel @ k, k) * (1 - c)
        if (pelvis + turned[0] - r_knee) @ right_axis > 30.0:
            break
    else:
        raise AssertionError("could not cross the legs")
    markers[leg] = pelvis + turned
    args = (markers, pose.head_position, pose.head_rotation)
    lengths = lengths_from_positions(paper19, pose.joints)
    soft = TreeInitializer(paper19, lengths).fit(*args)
    assert soft.marker_index_.tolist() == labels.tolist()
    assert soft.combination_cost_ == pytest.approx(2.0, abs=0.01)  # one joint on the wrong side
    hard = TreeInitializer(paper19, lengths, side_penalty=float("inf")).fit(*args)
    assert hard.marker_index_.tolist() != labels.tolist()


def test_straight_limbs_pass_the_joint_limits(paper19: Skeleton) -> None:
    """A noise-free T-pose (every elbow and knee at exactly 180 degrees) is labeled."""
    for heading in np.linspace(-3.0, 3.0, 7):
        pose = make_pose(paper19, heading=float(heading))
        lengths = lengths_from_positions(paper19, pose.joints)
        tree = TreeInitializer(paper19, lengths).fit(
            pose.markers, pose.head_position, pose.head_rotation
        )
        assert tree.marker_index_.tolist() == pose.labels().tolist()
