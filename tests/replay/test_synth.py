"""Synthetic scenarios: every one runs, parses, and its ground truth is consistent."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from protocol import parse_datagram
from replay.body import JOINTS, WOBBLE, BodyModel, Pose, pose_markers
from replay.sources import open_source
from replay.synth import SCENARIOS, SENSOR_NOISE_MM, Scene, generate


def _items(name: str, seconds: float, rate: float = 60.0, seed: int = 0):
    return list(open_source(f"synth:{name}", rate=rate, seed=seed, duration=seconds))


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_parses_and_truth_matches_ids(name: str) -> None:
    items = _items(name, 3.0)
    assert len(items) == 180
    scene = Scene(name, 0)
    n_subjects = len(scene.subjects)
    for item in items:
        frame = parse_datagram(item.datagram)
        assert frame == item.frame
        ids = [m.id for m in frame.markers]
        assert len(set(ids)) == len(ids)
        truth = item.truth
        assert truth is not None
        assert truth.frame == frame.frame
        assert set(truth.labels) | set(truth.ghosts) == set(ids)
        assert not set(truth.labels) & set(truth.ghosts)
        if name == "head-dropouts":
            assert {b.id for b in frame.bodies} <= {0}
        else:
            assert {b.id for b in frame.bodies} == set(range(n_subjects))
        if n_subjects > 1:
            assert truth.subjects is not None
            assert set(truth.subjects) == set(truth.labels)
            pairs = [(truth.subjects[i], lab) for i, lab in truth.labels.items()]
            assert len(set(pairs)) == len(pairs)  # a joint at most once per person
        else:
            assert truth.subjects is None
            assert len(set(truth.labels.values())) == len(truth.labels)
    first = items[0].truth
    assert first is not None
    assert len(first.labels) == 18 * n_subjects
    stamps = np.array([i.timestamp for i in items])
    np.testing.assert_allclose(np.diff(stamps), 1 / 60.0, atol=1e-9)
    frames = [i.frame.frame for i in items]
    assert frames == list(range(frames[0], frames[0] + len(items)))


@pytest.mark.parametrize("name", ["walk", "crouch", "stand-up", "crowd"])
def test_bone_lengths_stay_within_the_wobble(name: str) -> None:
    take = generate(name, duration=30.0, rate=30.0, seed=3)
    scene = Scene(name, 3)
    per = len(JOINTS) - 1
    for i, subject in enumerate(scene.subjects):
        pts = take.markers[:, i * per : (i + 1) * per]
        for (a, b), (nominal, amp) in subject.body.nominal_lengths().items():
            d = np.linalg.norm(pts[:, JOINTS.index(a) - 1] - pts[:, JOINTS.index(b) - 1], axis=1)
            tol = 4 * SENSOR_NOISE_MM * np.sqrt(2)
            assert d.min() >= nominal * (1 - amp) - tol, (a, b)
            assert d.max() <= nominal * (1 + amp) + tol, (a, b)
            # ... and the wobble is really there: a good part of its range is used in 30 s.
            assert d.max() - d.min() > 0.6 * nominal * amp, (a, b)


def test_wobble_amplitudes_follow_real_data() -> None:
    # ../shared/data/README.md: +-15 % for shoulder-elbow and pelvis-knee, +-5 % forearm, shank
    assert 0.10 <= WOBBLE["upper_arm"] <= 0.15
    assert 0.10 <= WOBBLE["thigh"] <= 0.15
    assert 0.03 <= WOBBLE["forearm"] <= 0.05
    assert 0.03 <= WOBBLE["shank"] <= 0.05


def test_tpose_geometry_faces_plus_y_with_right_at_plus_x() -> None:
    body = BodyModel.random(np.random.default_rng(0), height=1750.0)
    t = np.zeros(1)
    pose = Pose(t, {"l_sh_abd": np.radians([90.0]), "r_sh_abd": np.radians([90.0])})
    pos, rot = pose_markers(body, pose)
    p = {name: pos[0, k] for k, name in enumerate(JOINTS)}
    assert p["r_tip"][0] > p["r_wrist"][0] > p["r_shoulder"][0] > 0 > p["l_shoulder"][0]
    assert abs(p["r_tip"][2] - p["r_shoulder"][2]) < 50  # arms horizontal
    assert p["l_foot"][1] > p["l_ankle"][1]  # toes point forward (+y)
    assert min(p["l_foot"][2], p["r_foot"][2]) == pytest.approx(25.0, abs=3.0)  # on the floor
    np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-12)
    assert 1400 < p["head"][2] < 1750


def test_scenarios_are_deterministic_by_seed() -> None:
    a = [i.datagram for i in _items("stress", 2.0, seed=5)]
    b = [i.datagram for i in _items("stress", 2.0, seed=5)]
    c = [i.datagram for i in _items("stress", 2.0, seed=6)]
    assert a == b
    assert a != c


def test_generate_matches_the_streamed_source() -> None:
    take = generate("ghosts", duration=5.0, rate=100.0, seed=2)
    items = _items("ghosts", 5.0, rate=100.0, seed=2)
    assert len(take) == len(items) == 500
    for k in (0, 15, 16, 499):  # across a chunk boundary (16 frames at 100 Hz)
        truth = items[k].truth
        assert truth is not None
        got = {lab: m.position for m in items[k].frame.markers if (lab := truth.labels.get(m.id))}
        for slot, lab in enumerate(take.labels):
            if lab is not None and np.isfinite(take.markers[k, slot]).all():
                np.testing.assert_allclose(got[lab], take.markers[k, slot], atol=1e-3)


def test_arm_occlusion_hides_a_whole_arm_for_two_seconds() -> None:
    items = _items("arm-occlusion", 18.0)
    arm = {f"l_{j}" for j in ("shoulder", "elbow", "wrist", "hand", "tip")}
    for item in items:
        assert item.truth is not None
        seen = set(item.truth.labels.values())
        t = item.timestamp
        if 3.02 <= t < 4.98:
            assert not seen & arm, t
        elif t < 2.98 or 5.02 <= t < 14.98:
            assert len(seen) == 18, t  # nothing else is hidden in this scenario
    right = {j.replace("l_", "r_") for j in arm}
    during = [i for i in items if 15.1 <= i.timestamp < 16.9]
    assert during
    assert all(not set(i.truth.labels.values()) & right for i in during)


def test_dropouts_give_fresh_ids_only_after_a_gap() -> None:
    items = _items("dropouts", 20.0)
    last: dict[str, int] = {}
    prev_seen: set[str] = set()
    gaps = changes = 0
    for item in items:
        assert item.truth is not None
        now = {lab: i for i, lab in item.truth.labels.items()}
        for lab, marker_id in now.items():
            if lab in prev_seen:
                assert marker_id == last[lab], lab  # continuing trajectory keeps its id
            elif lab in last:
                changes += marker_id != last[lab]
                gaps += 1
            last[lab] = marker_id
        prev_seen = set(now)
    assert gaps > 50
    assert changes == gaps
    missing = [18 - len(i.truth.labels) for i in items]  # type: ignore[union-attr]
    assert max(missing[:60]) == 0  # the first second is complete
    assert 0.02 < np.mean(missing) / 18 < 0.2


def test_ghosts_zero_to_three_per_frame_never_labeled() -> None:
    items = _items("ghosts", 30.0)
    counts = np.array([len(i.truth.ghosts) for i in items])  # type: ignore[union-attr]
    assert counts.max() == 3
    assert counts.min() == 0
    assert 0.5 < counts.mean() < 2.5
    lifetimes: dict[int, int] = {}
    for item in items:
        for g in item.truth.ghosts:  # type: ignore[union-attr]
            lifetimes[g] = lifetimes.get(g, 0) + 1
    short = [n for n in lifetimes.values() if n <= 20]
    assert len(short) > 20  # reflections live a few frames
    assert max(lifetimes.values()) > 60 * 5  # ... and a persistent stray marker


def test_random_placement_stays_in_the_volume() -> None:
    for seed in range(4):
        for name in ("walk", "reach", "two-people", "crowd"):
            take = generate(name, duration=8.0, rate=20.0, seed=seed, place="random")
            pts = take.markers[np.isfinite(take.markers).all(axis=2)]
            # Four people fill the volume: a waving hand may reach out of it.
            margin = 450 if name == "crowd" else 200
            assert np.all(np.abs(pts[:, 0]) <= 1400 + margin), name
            assert np.all(np.abs(pts[:, 1]) <= 1900 + margin), name
            # Hands waving overhead may leave the 2.2 m volume; bodies stay in it.
            top = 2450 if name == "crowd" else 2200
            assert pts[:, 2].min() > -5
            assert pts[:, 2].max() < top


def test_unknown_scenario_lists_the_choices() -> None:
    from replay.sources import SourceError

    with pytest.raises(SourceError, match="choose one of tpose, walk"):
        open_source("synth:moonwalk")


def test_synth_is_fast_enough_to_stream() -> None:
    # Not a timing assertion: the stream must at least be endless and lazily generated.
    source = open_source("synth:walk", rate=300)
    assert len(list(itertools.islice(source, 1000))) == 1000


def test_head_dropouts_lose_only_the_body() -> None:
    items = _items("head-dropouts", 30.0)
    lost = [not i.frame.bodies for i in items]
    assert not any(lost[:120])  # tracked for the first 2 s
    assert 0.02 < np.mean(lost) < 0.2
    assert all(len(i.truth.labels) == 18 for i in items)  # type: ignore[union-attr]
