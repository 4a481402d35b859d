"""somtrack label / eval end to end on recordings generated at test time."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from protocol.recording import RecordingWriter, TruthFrame, TruthWriter
from replay.sources import open_source
from service import cli
from service.cli import main


@pytest.fixture(autouse=True)
def _only_offline_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    """Build the CLI from service.offline alone: other parts' commands cannot break these tests."""
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("service.offline",))


def _record(spec: str, tmp_path: Path, duration: float, **kw: object) -> tuple[Path, Path]:
    rec, truth = tmp_path / "in.dtrack", tmp_path / "in.truth.jsonl"
    source = open_source(spec, duration=duration, **kw)  # type: ignore[arg-type]
    with RecordingWriter(rec) as w, TruthWriter(truth) as t:
        for item in source:
            w.write(item.datagram)
            assert item.truth is not None
            t.write(item.truth)
    return rec, truth


def _lines(path: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_label_then_eval_a_tpose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, truth = _record("synth:tpose", tmp_path, 1.0, seed=2, place="random")
    out = tmp_path / "out.jsonl"
    assert main(["label", str(rec), "--tracker", "paper", "--out", str(out)]) == 0
    frames = _lines(out)
    assert len(frames) == 60
    first = frames[0]
    assert first["type"] == "frame"
    assert first["schema"] == 1
    subject = first["subjects"][0]  # type: ignore[index]
    assert subject["state"] == "tracking"
    assert set(subject["joints"]) >= {"head", "l_tip", "r_foot"}
    assert all(f["latency_ms"] >= 0 for f in frames)  # type: ignore[operator]
    capsys.readouterr()
    assert main(["eval", str(out), str(truth), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["frames"] == 60
    assert metrics["labels_correct"] == 1.0
    assert metrics["first_fully_correct"] == 0
    assert main(["eval", str(out), str(truth)]) == 0
    table = capsys.readouterr().out
    assert "| marker labels correct | 100.0 % |" in table
    assert "| l_tip | 0 |" in table


def test_label_to_stdout_is_quiet_on_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, _ = _record("synth:walk", tmp_path, 0.5, seed=1)
    assert main(["label", str(rec), "--tracker", "paper", "--init", "tree"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert len(captured.out.splitlines()) == 30


def test_eval_counts_wrong_labels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, truth = _record("synth:tpose", tmp_path, 0.2, seed=3)
    out = tmp_path / "out.jsonl"
    main(["label", str(rec), "--tracker", "paper", "--out", str(out)])
    # swap two joints' markers in the truth: those labels become wrong
    bad = tmp_path / "bad.truth.jsonl"
    lines = []
    for line in truth.read_text().splitlines():
        t = TruthFrame.from_json(line)
        inv = {j: m for m, j in t.labels.items()}
        labels = dict(t.labels)
        labels[inv["l_knee"]], labels[inv["r_knee"]] = "r_knee", "l_knee"
        lines.append(dataclasses.replace(t, labels=labels).to_json())
    bad.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    main(["eval", str(out), str(bad), "--json"])
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["labels_correct"] == pytest.approx(16 / 18)
    assert metrics["frames_fully_correct"] == 0.0
    assert metrics["first_fully_correct"] is None
    assert metrics["longest_wrong_streak"]["l_knee"] == metrics["frames"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["label", "nope.dtrack"], "nope.dtrack: no such file"),
        (["label", "{rec}", "--skeleton", "paper-99"], "neither a built-in name"),
        (["label", "{rec}", "--tracker", "paper", "--anthropometry", "x.toml"], "cannot read"),
        (["eval", "{rec}", "missing.jsonl"], "missing.jsonl: no such file"),
        (["eval", "{rec}", "{truth}"], "not JSON"),
    ],
)
def test_usage_errors(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec, truth = _record("synth:tpose", tmp_path, 0.1)
    args = [a.format(rec=rec, truth=truth) for a in argv]
    assert main(args) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hdm05_bd_05-01_01", "cmu_85_02"])
def test_label_real_capture_excerpt(
    name: str, shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 1 s excerpt of a real capture (random heading), converted at test time, is labeled."""
    rec, truth = _record(
        str(shared_data / f"{name}.c3d"), tmp_path, 1.0, rate=60.0, place="random", seed=4
    )
    out = tmp_path / "out.jsonl"
    assert (
        main(["label", str(rec), "--skeleton", "paper-17", "--tracker", "paper", "--out", str(out)])
        == 0
    )
    frames = _lines(out)
    assert len(frames) == 60
    states = [f["subjects"][0]["state"] for f in frames]  # type: ignore[index]
    assert "tracking" in states
    capsys.readouterr()
    assert main(["eval", str(out), str(truth), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["frames"] == 60
    assert metrics["ghost_appearances"] > 0  # the capture's distractor markers are scored


# -- service.evaluation (pure) ----------------------------------------------------------------
def test_label_score_metrics_by_hand() -> None:
    from service.evaluation import LabelScore

    score = LabelScore(("head", "a", "b"))
    truth = {1: "a", 2: "b"}
    assert score.add({1: ("s", "a"), 2: ("s", "b")}, truth, ghosts=[9])  # all right
    assert not score.add({1: ("s", "b"), 2: ("s", "a")}, truth, ghosts=[9])  # swapped
    assert not score.add({1: ("s", "a"), 2: ("s", "b"), 9: ("s", "a")}, truth, ghosts=[9])
    assert not score.add({1: ("s", "a")}, {**truth, 3: "tip"}, ghosts=[])  # b unlabeled
    s = score.summary()
    assert s.frames == 4
    assert s.labels_correct == pytest.approx(5 / 8)
    assert s.frames_fully_correct == 0.25
    assert s.first_fully_correct == 0
    # ghosts: 9 three times (labeled once) + marker 3 of a joint the skeleton lacks
    assert s.ghost_appearances == 4
    assert s.ghosts_labeled == pytest.approx(1 / 4)
    assert s.longest_wrong_streak == {"a": 2, "b": 1}


def test_label_score_checks_subjects_when_there_are_several() -> None:
    from service.evaluation import LabelScore

    score = LabelScore(("head", "a"))
    truth, owners = {1: "a", 2: "a"}, {1: "body-1", 2: "body-2"}
    score.add({1: ("body-1", "a"), 2: ("body-2", "a")}, truth, subjects=owners)
    score.add({1: ("body-2", "a"), 2: ("body-1", "a")}, truth, subjects=owners)
    s = score.summary()
    assert s.labels_correct == 0.5
    assert s.frames_fully_correct == 0.5
    assert "| marker labels correct | 50.0 % |" in s.table()


def test_label_then_eval_two_people(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, truth = _record("synth:two-people", tmp_path, 1.0, seed=5)
    out = tmp_path / "out.jsonl"
    assert main(["label", str(rec), "--tracker", "paper", "--out", str(out)]) == 0
    frames = _lines(out)
    assert {s["id"] for s in frames[-1]["subjects"]} == {"body-0", "body-1"}  # type: ignore[union-attr,index]
    capsys.readouterr()
    assert main(["eval", str(out), str(truth), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["frames"] == 60
    assert metrics["labels_correct"] > 0.9


def test_progress_bar_only_on_a_terminal() -> None:
    import io

    from service.offline import _Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        bar = _Progress(100, stream)
        bar.step(50)
        bar.close()
    assert "100.0 %  1 frames" in tty.getvalue()
    assert "label [" in tty.getvalue()
    assert pipe.getvalue() == ""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "init", "labels_correct"),
    [("hdm05_bd_05-01_01", "pca", 0.99), ("cmu_85_02", "tree", 0.9)],
)
def test_label_real_capture_with_the_papers_markers(
    name: str,
    init: str,
    labels_correct: float,
    shared_data: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The paper's setup (only the skeleton's markers): a T-pose start (hdm05) goes to PCA and
    is labeled completely; an arms-down start (cmu_85_02) goes to the tree, right at frame 0."""
    import replay

    vicon = Path(replay.__file__).parent / "maps" / "vicon.toml"
    text = vicon.read_text()
    only_joints = tmp_path / "vicon-joints.toml"
    only_joints.write_text(
        text[: text.index("[extras]")] + "[extras]\nmarkers = []\nfragments = false\n"
    )
    rec, truth = _record(
        str(shared_data / f"{name}.c3d"),
        tmp_path,
        1.0,
        rate=60.0,
        place="random",
        seed=1,
        map_path=only_joints,
    )
    out = tmp_path / "out.jsonl"
    assert (
        main(["label", str(rec), "--skeleton", "paper-17", "--tracker", "paper", "--out", str(out)])
        == 0
    )
    capsys.readouterr()
    assert main(["eval", str(out), str(truth), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["ghost_appearances"] == 0
    assert metrics["first_fully_correct"] == 0
    assert metrics["labels_correct"] >= labels_correct
    # and the auto policy chose the initializer the start pose calls for
    from protocol import parse_datagram
    from protocol.recording import iter_datagrams
    from service.messages import frame_to_input
    from service.tracking.init import initialize
    from service.tracking.skeleton import load_skeleton

    first = frame_to_input(parse_datagram(next(iter(iter_datagrams(rec)))))
    got = initialize(
        load_skeleton("paper-17"), first.markers, first.body_positions[0], first.body_rotations[0]
    )
    assert got.method == init
