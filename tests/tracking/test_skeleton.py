"""Skeleton files: the shipped ones load, bad ones give one clear error; pose helpers."""

from __future__ import annotations

import numpy as np
import pytest

from service.tracking.skeleton import (
    SkeletonError,
    builtin_skeletons,
    head_frame,
    heading_rotation,
    load_skeleton,
    parse_skeleton,
    tpose_positions,
)

GOOD = """
name = "mini"
[head]
joint = "head"
[[joints]]
name = "head"
parent = ""
tpose = [0.5, 1.0]
[[joints]]
name = "l_shoulder"
parent = "head"
chain = "left_arm"
tpose = [0.3, 0.8]
[[joints]]
name = "l_elbow"
parent = "l_shoulder"
chain = "left_arm"
tpose = [0.1, 0.8]
[[joints]]
name = "r_shoulder"
parent = "head"
chain = "right_arm"
tpose = [0.7, 0.8]
"""


def test_builtins_load() -> None:
    assert {"paper-17", "paper-19"} <= set(builtin_skeletons())
    sk = load_skeleton("paper-19")
    assert sk.n_joints == 19
    assert sk.joints[0] == "head"
    assert set(sk.chains) == {"left_arm", "right_arm", "left_leg", "right_leg"}
    assert load_skeleton("paper-17").n_joints == 17
    assert sorted(sk.mirror_chains()) == [("left_arm", "right_arm"), ("left_leg", "right_leg")]


def test_good_file_parses_and_orders_parents_first() -> None:
    sk = parse_skeleton(GOOD)
    assert sk.joints == ("head", "l_shoulder", "l_elbow", "r_shoulder")
    assert sk.parents.tolist() == [-1, 0, 1, 0]
    assert sk.chain_of().tolist() == [-1, 0, 0, 1]


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('parent = "l_shoulder"', 'parent = "nobody"', "unknown parent 'nobody'"),
        ('name = "head"\nparent = ""', 'name = "top"\nparent = ""', "missing head joint 'head'"),
        ('[head]\njoint = "head"', '[head]\njoint = "head"\nup = "+w"', "up = '+w'"),
        ('[head]\njoint = "head"', '[head]\njoint = "head"\nup = "+x"', "three different axes"),
        ("tpose = [0.1, 0.8]", "tpose = [1.4, 0.8]", "outside the normalized range"),
        ("tpose = [0.1, 0.8]", "tpose = [0.1]", "needs tpose = [x, y]"),
        ('name = "r_shoulder"', 'name = "l_elbow"', "defined twice"),
        (
            'name = "l_elbow"\nparent = "l_shoulder"\nchain = "left_arm"',
            'name = "l_elbow"\nparent = "l_shoulder"\nchain = "right_arm"',
            "is in chain 'right_arm'",
        ),
        (
            'name = "r_shoulder"\nparent = "head"',
            'name = "r_shoulder"\nparent = ""',
            "has no parent",
        ),
        ("not toml at all", "= =", "not valid TOML"),
        ("tpose = [0.1, 0.8]", "tpose = [0.1, 0.8]\nmax_bend = 0", "max_bend = 0"),
        ("tpose = [0.1, 0.8]", "tpose = [0.1, 0.8]\nmax_bend = 200", "max_bend = 200"),
        ("tpose = [0.1, 0.8]", 'tpose = [0.1, 0.8]\nmax_bend = "90"', "max_bend = '90'"),
    ],
)
def test_bad_files_name_the_problem(old: str, new: str, message: str) -> None:
    text = GOOD.replace(old, new) if old in GOOD else new
    with pytest.raises(SkeletonError, match=message.replace("[", r"\[").replace("+", r"\+")):
        parse_skeleton(text, source="bad.toml")


def test_max_bend_defaults_to_no_limit_and_the_shipped_wrists_have_one() -> None:
    assert parse_skeleton(GOOD).max_bend.tolist() == [180.0] * 4
    bent = parse_skeleton(GOOD.replace("tpose = [0.1, 0.8]", "tpose = [0.1, 0.8]\nmax_bend = 90"))
    assert bent.max_bend.tolist() == [180.0, 180.0, 90.0, 180.0]
    for name in ("paper-17", "paper-19"):
        sk = load_skeleton(name)
        limited = {sk.joints[j] for j in np.flatnonzero(sk.max_bend < 180.0)}
        assert limited == {"l_wrist", "r_wrist"}


def test_cycle_is_reported() -> None:
    text = GOOD.replace('parent = "l_shoulder"', 'parent = "r_shoulder"').replace(
        'name = "r_shoulder"\nparent = "head"', 'name = "r_shoulder"\nparent = "l_elbow"'
    )
    with pytest.raises(SkeletonError, match="cycle in parent links among l_elbow, r_shoulder"):
        parse_skeleton(text)


def test_only_head_and_no_joints() -> None:
    with pytest.raises(SkeletonError, match="only the head joint"):
        parse_skeleton('[[joints]]\nname = "head"\nparent = ""\ntpose = [0.5, 1.0]\n')
    with pytest.raises(SkeletonError, match="no \\[\\[joints\\]\\]"):
        parse_skeleton('name = "x"\n')


def test_unknown_name_or_path() -> None:
    with pytest.raises(SkeletonError, match="neither a built-in name"):
        load_skeleton("paper-99")
    with pytest.raises(SkeletonError, match="unknown joint 'neck'"):
        load_skeleton("paper-19").index("neck")


def test_tpose_positions_and_head_rotation_agree() -> None:
    sk = load_skeleton("paper-19")
    for heading in (0.0, 1.0, -2.5):
        pose = tpose_positions(sk, 1750.0, heading=heading, origin=(100.0, 50.0, 0.0))
        right, forward, up = head_frame(heading_rotation(sk, heading), sk)
        assert pose[sk.head] @ up == pytest.approx(1750.0)
        lr = pose[sk.index("r_hand")] - pose[sk.index("l_hand")]
        assert lr @ right > 1000
        assert abs(lr @ forward) < 1e-9
        assert np.allclose(np.cross(right, forward), up)
    with pytest.raises(ValueError, match="height must be a positive"):
        tpose_positions(sk, -3.0)


def test_custom_head_axes_are_honoured() -> None:
    sk = parse_skeleton(
        GOOD.replace('joint = "head"', 'joint = "head"\nright = "-y"\nforward = "+x"')
    )
    rot = heading_rotation(sk, 0.3)
    assert np.allclose(rot @ rot.T, np.eye(3))
    assert np.allclose(rot @ sk.head_axes[0], [np.cos(0.3), np.sin(0.3), 0.0])
