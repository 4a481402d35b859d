"""C3D import: round trip against the file's own labels, head body, maps, resampling, placement.

Real files come from ../shared/data (skipped where absent); excerpts are cut at test time.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from protocol import parse_datagram
from protocol.recording import iter_datagrams, iter_truth
from replay.c3d import (
    C3DData,
    C3DError,
    bare_label,
    builtin_maps,
    c3d_take,
    head_pose,
    load_map,
    pick_map,
    read_c3d,
    resample,
)
from replay.sources import TakeSource, open_source
from service.cli import main as cli_main


def _excerpt(path: Path, frames: int, start: int = 0) -> C3DData:
    data = read_c3d(path)
    return dataclasses.replace(data, points=data.points[start : start + frames].copy())


def _items(take, seed: int = 0):
    source = TakeSource(lambda: iter([take]), rate=120.0, seed=seed, description="test")
    return list(source)


@pytest.mark.parametrize(
    ("name", "map_name", "start"),
    [
        ("cmu_85_02.c3d", "vicon", 0),
        ("hdm05_bd_05-01_01.c3d", "vicon", 0),
        ("btk_pig_motion_flatfoot_full.c3d", "vicon", 0),
        ("numediart_03_rolling.c3d", "numediart", 400),
    ],
)
def test_round_trip_against_the_c3d_labels(
    shared_data: Path, name: str, map_name: str, start: int
) -> None:
    data = _excerpt(shared_data / name, 120, start)
    map_ = pick_map(data.labels)
    assert map_.name == map_name
    where = map_.resolve(data.labels)
    assert where is not None
    items = _items(c3d_take(data, map_))
    assert len(items) == 120
    extras = {i for i, lab in enumerate(data.labels) if bare_label(lab) in set(map_.extras)}
    for k, item in enumerate(items):
        frame = parse_datagram(item.datagram)
        truth = item.truth
        assert truth is not None
        by_id = {m.id: np.array(m.position) for m in frame.markers}
        labeled = {joint: by_id[i] for i, joint in truth.labels.items()}
        for joint, col in where.items():
            if joint.startswith("head:"):
                continue
            expected = data.points[k, col]
            if np.isfinite(expected).all():
                np.testing.assert_allclose(labeled[joint], expected, atol=1e-3)
            else:
                assert joint not in labeled  # occluded in the C3D -> absent from the stream
        visible_extras = sum(np.isfinite(data.points[k, i]).all() for i in extras)
        assert len(truth.ghosts) >= visible_extras  # distractors are there, unlabeled
        head = data.points[k, [where[f"head:{j}"] for j in range(4)]]
        if np.isfinite(head).all():
            (body,) = frame.bodies
            np.testing.assert_allclose(body.position, head.mean(axis=0), atol=2e-3)
        else:
            assert frame.bodies == ()


def test_numediart_gaps_are_absent_and_ids_renew(shared_data: Path) -> None:
    data = _excerpt(shared_data / "numediart_03_rolling.c3d", 700)
    take = c3d_take(data, load_map("numediart"))
    assert np.isnan(take.markers).any()  # this file has real gaps
    items = _items(take)
    last: dict[str, int] = {}
    seen_before: set[str] = set()
    renewed = 0
    for item in items:
        now = {lab: i for i, lab in item.truth.labels.items()}  # type: ignore[union-attr]
        for lab, marker_id in now.items():
            if lab in seen_before:
                assert marker_id == last[lab]
            elif lab in last:
                assert marker_id != last[lab]
                renewed += 1
            last[lab] = marker_id
        seen_before = set(now)
    assert renewed > 0


def test_head_frame_axes_point_right_forward_up() -> None:
    vicon = load_map("vicon")
    # Subject facing +y: left markers at -x, front ones at +y, all at head height.
    head = np.array([[[-80, 60, 1700], [80, 60, 1700], [-70, -90, 1690], [70, -90, 1690]]], float)
    pos, rot = head_pose(vicon, head)
    np.testing.assert_allclose(pos[0], head[0].mean(axis=0))
    np.testing.assert_allclose(rot[0] @ rot[0].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rot[0][:, 0], [1, 0, 0], atol=0.05)  # right = +x
    np.testing.assert_allclose(rot[0][:, 1], [0, 1, 0], atol=0.1)  # forward = +y
    # A map whose body axes differ: x forward, y left -> R maps those body axes to the subject's.
    other = dataclasses.replace(vicon, head_axes=np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    _, rot2 = head_pose(other, head)
    np.testing.assert_allclose(rot2[0] @ other.head_axes[0], rot[0][:, 0], atol=1e-12)


def test_resample_keeps_exact_frames_and_never_bridges_gaps() -> None:
    pts = np.arange(10 * 3, dtype=float).reshape(10, 1, 3)
    pts[5] = np.nan
    t, out = resample(pts, 120.0, 60.0)
    np.testing.assert_allclose(t, np.arange(5) / 60.0)
    np.testing.assert_allclose(out[:, 0, 0], [0, 6, 12, 18, 24])
    _t3, out3 = resample(pts, 120.0, 80.0)  # 1.5 source frames per frame: interpolated
    assert np.isnan(out3[3]).all()  # between frames 4 and 5 (a gap)
    np.testing.assert_allclose(out3[1, 0], (pts[1, 0] + pts[2, 0]) / 2)


def test_random_placement_is_rigid_and_seeded(shared_data: Path) -> None:
    data = _excerpt(shared_data / "cmu_85_02.c3d", 30)
    vicon = load_map("vicon")
    a = c3d_take(data, vicon)
    b = c3d_take(data, vicon, place="random", seed=4)
    c = c3d_take(data, vicon, place="random", seed=4)
    np.testing.assert_array_equal(b.markers, c.markers)
    da = np.linalg.norm(a.markers[:, 0] - a.markers[:, 5], axis=1)
    db = np.linalg.norm(b.markers[:, 0] - b.markers[:, 5], axis=1)
    np.testing.assert_allclose(da, db, atol=1e-9)
    np.testing.assert_allclose(b.markers[..., 2], a.markers[..., 2])  # heights kept
    assert np.abs(np.nanmean(b.body_positions[:, 0, :2], axis=0)).max() < 1400


def test_map_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(C3DError, match="no shipped marker map fits"):
        pick_map(["A", "B", "C"])
    bad = tmp_path / "bad.toml"
    bad.write_text('[head]\nmarkers = ["a", "b"]\n[joints]\n')
    with pytest.raises(C3DError, match="needs 4 labels"):
        load_map(bad)
    bad.write_text('[head]\nmarkers = ["a", "b", "c", "d"]\n[joints]\nl_nose = "X"\n')
    with pytest.raises(C3DError, match="unknown joints"):
        load_map(bad)
    with pytest.raises(C3DError, match="neither a shipped map"):
        load_map(tmp_path / "missing.toml")
    assert set(builtin_maps()) == {"vicon", "numediart"}


def test_convert_cli_writes_a_recording_and_truth(shared_data: Path, tmp_path: Path) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(shared_data / "cmu_85_02.c3d"))
    n = 120  # a 1 s excerpt, cut here, never committed
    c["data"]["points"] = c["data"]["points"][:, :, :n]
    for key in ("residuals", "camera_masks"):
        c["data"]["meta_points"][key] = c["data"]["meta_points"][key][:, :, :n]
    c["data"]["analogs"] = c["data"]["analogs"][:, :, :0]
    excerpt = tmp_path / "excerpt.c3d"
    c.write(str(excerpt))
    out, truth = tmp_path / "excerpt.dtrack", tmp_path / "excerpt.truth.jsonl"
    code = cli_main(
        ["convert", str(excerpt), str(out), "--truth", str(truth), "--rate", "60", "--seed", "1"]
    )
    assert code == 0
    frames = [parse_datagram(d) for d in iter_datagrams(out)]
    truths = list(iter_truth(truth))
    assert len(frames) == len(truths) == 60
    for f, t in zip(frames, truths, strict=True):
        assert t.frame == f.frame
        assert set(t.labels) | set(t.ghosts) == {m.id for m in f.markers}
        assert len(t.labels) == 16
    # The recording replays with its sidecar attached and its own 60 Hz pacing.
    src = open_source(str(out))
    assert src.rate == pytest.approx(60.0)
    assert [i.truth for i in src] == truths


def test_y_up_files_are_turned_z_up(shared_data: Path) -> None:
    from replay.c3d import to_z_up

    data = _excerpt(shared_data / "cmu_85_02.c3d", 20)
    vicon = load_map("vicon")
    # The same capture stored y-up: the file's (x, y, z) are the room's (y, z, x).
    y_up = data.points[..., [1, 2, 0]]
    back = to_z_up(y_up, "+y")
    np.testing.assert_allclose(back, data.points)
    a = c3d_take(data, vicon)
    b = c3d_take(dataclasses.replace(data, points=y_up), dataclasses.replace(vicon, up="+y"))
    np.testing.assert_allclose(a.markers, b.markers, atol=1e-9)
    np.testing.assert_allclose(a.body_rotations, b.body_rotations, atol=1e-9)
    with pytest.raises(C3DError, match="axis must be one of"):
        to_z_up(y_up, "up")


def test_looped_c3d_keeps_counting_with_fresh_ids(shared_data: Path) -> None:
    data = _excerpt(shared_data / "cmu_85_02.c3d", 12)
    take = c3d_take(data, load_map("vicon"))
    source = TakeSource(lambda: iter([take]), rate=120.0, seed=0, description="t", loop=True)
    items = [i for _, i in zip(range(30), source, strict=False)]
    assert [i.frame.frame for i in items] == list(range(1, 31))
    stamps = [i.timestamp for i in items]
    assert all(b - a == pytest.approx(1 / 120) for a, b in itertools.pairwise(stamps))
    before = {m.id for m in items[11].frame.markers}
    after = {m.id for m in items[12].frame.markers}
    assert not before & after  # the loop seam is a jump: no trajectory continues across it
    np.testing.assert_allclose(
        sorted(m.position for m in items[12].frame.markers),
        sorted(m.position for m in items[0].frame.markers),
    )
