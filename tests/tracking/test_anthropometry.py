"""Anthropometric measurements: validated at load, turned into segment lengths with tolerances."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.tracking.anthropometry import (
    Anthropometry,
    AnthropometryError,
    estimate_from_head,
    estimate_from_height,
    load_anthropometry,
    segment_lengths,
)
from service.tracking.skeleton import Skeleton, parse_skeleton

MEASURED = {
    "body_length": 1750,
    "acromial_height": 1430,
    "iliocristal_height": 1000,
    "shoulder_width": 350,
    "pelvic_width": 230,
    "merion_laterale_height": 500,
    "supratarsale_fibulare_height": 70,
    "hand_length": 190,
    "forward_range_of_hand": 770,
    "forward_grasping_range_of_hand": 690,
    "foot_length": 265,
    "upper_arm_length": 325,
    "lower_arm_length": 255,
}


def test_toml_and_json_files_load(tmp_path: Path) -> None:
    toml = tmp_path / "a.toml"
    toml.write_text("\n".join(f"{k} = {v}" for k, v in MEASURED.items()))
    js = tmp_path / "a.json"
    js.write_text(json.dumps(MEASURED))
    assert load_anthropometry(toml) == load_anthropometry(js)
    assert load_anthropometry(js).upper_arm_length == 325


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"elbow_span": 3}, "unknown measurement 'elbow_span'"),
        ({"foot_length": None}, "missing measurement\\(s\\) foot_length"),
        ({"hand_length": "long"}, "hand_length must be a number of mm, got 'long'"),
        ({"pelvic_width": -5}, "pelvic_width = -5 mm is not a plausible length"),
        ({"acromial_height": 1900}, "acromial_height = 1900 mm must be below body_length"),
        ({"forward_range_of_hand": 600}, "forward_grasping_range_of_hand = 690 mm must be below"),
    ],
)
def test_bad_measurements_are_named(
    tmp_path: Path, change: dict[str, object], message: str
) -> None:
    values = {**MEASURED, **change}
    values = {k: v for k, v in values.items() if v is not None}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(values))
    with pytest.raises(AnthropometryError, match=message):
        load_anthropometry(path)


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(AnthropometryError, match="cannot read"):
        load_anthropometry(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("body_length = = 3")
    with pytest.raises(AnthropometryError, match="not valid TOML"):
        load_anthropometry(bad)
    arr = tmp_path / "arr.json"
    arr.write_text("[1, 2]")
    with pytest.raises(AnthropometryError, match="expected a table"):
        load_anthropometry(arr)


def test_segment_lengths_follow_the_measurements(paper19: Skeleton) -> None:
    a = Anthropometry.from_mapping(MEASURED)
    seg = segment_lengths(paper19, a)
    by = {paper19.joints[c]: seg.by_child[c] for _, c in paper19.segments}
    assert by["r_elbow"] == 325  # upper arm is given
    assert by["l_wrist"] == 255  # lower arm is given
    assert by["r_knee"] == pytest.approx(1000 - 500)
    assert by["r_ankle"] == pytest.approx(500 - 70)
    assert by["r_tip"] == pytest.approx(770 - 690)
    assert by["r_hand"] == pytest.approx(190 - 80)
    head = 1750 * 0.93
    assert by["r_shoulder"] == pytest.approx(((head - 1430) ** 2 + 175**2) ** 0.5)  # Pythagoras
    tol = {paper19.joints[c]: seg.tolerance_by_child[c] for _, c in paper19.segments}
    assert tol["r_elbow"] == pytest.approx(0.15 * 325)
    assert tol["r_knee"] == pytest.approx(0.15 * 500)
    assert tol["r_wrist"] == pytest.approx(0.05 * 255 + 15)


def test_estimates_from_height_are_plausible(paper19: Skeleton) -> None:
    a = estimate_from_height(1750)
    assert 1350 < a.acromial_height < 1500
    assert 280 < a.upper_arm_length < 360
    assert estimate_from_head(1750 * 0.93 + 20, floor_z=20).body_length == pytest.approx(1750)
    seg = segment_lengths(paper19, a)
    assert all(50 < v < 800 for v in seg.lengths)
    with pytest.raises(AnthropometryError, match="body height 90 mm is not plausible"):
        estimate_from_height(90)


def test_unknown_segment_is_an_error() -> None:
    sk = parse_skeleton(
        '[[joints]]\nname = "head"\nparent = ""\ntpose = [0.5, 1.0]\n'
        '[[joints]]\nname = "neck"\nparent = "head"\ntpose = [0.5, 0.9]\n'
    )
    with pytest.raises(AnthropometryError, match="no anthropometric length for segment head-neck"):
        segment_lengths(sk, estimate_from_height(1700))
