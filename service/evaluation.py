"""Labeling accuracy against ground truth (pure: no I/O), shared by ``somtrack eval`` and benches.

Feed one frame at a time to :class:`LabelScore`: the predicted labels (marker id -> (subject,
joint)) and the truth (marker id -> joint, ghost ids, and marker id -> subject when there are
several people). Truth labels of joints the skeleton does not have count as ghosts: markers that
belong to no joint of *this* skeleton.

Metrics (:class:`ScoreSummary`):

* ``labels_correct``: of the truth-labeled marker appearances, the fraction given their joint
  (and, with several people, their subject);
* ``frames_fully_correct``: frames where every truth-labeled marker is right and no other marker
  has a label;
* ``ghosts_labeled``: of the ghost marker appearances, the fraction given a joint label;
* ``first_fully_correct``: frames before the first fully correct frame (None: never);
* ``longest_wrong_streak``: per joint, the most consecutive frames in which it was wrong (its
  marker labeled otherwise or not at all, or it took a marker that is not its own).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

Predicted = Mapping[int, tuple[str | None, str]]


def labels_from_message(message: Mapping[str, Any]) -> dict[int, tuple[str | None, str]]:
    """marker id -> (subject id, joint) from a schema-v1 ``frame`` message."""
    out: dict[int, tuple[str | None, str]] = {}
    for subject in message.get("subjects", []):
        for joint, value in subject.get("joints", {}).items():
            marker = value.get("marker")
            if marker is not None:
                out[int(marker)] = (subject.get("id"), joint)
    return out


@dataclass
class ScoreSummary:
    frames: int
    labels_correct: float | None
    frames_fully_correct: float | None
    ghosts_labeled: float | None
    first_fully_correct: int | None
    longest_wrong_streak: dict[str, int]
    marker_appearances: int
    ghost_appearances: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "labels_correct": self.labels_correct,
            "frames_fully_correct": self.frames_fully_correct,
            "ghosts_labeled": self.ghosts_labeled,
            "first_fully_correct": self.first_fully_correct,
            "longest_wrong_streak": dict(self.longest_wrong_streak),
            "marker_appearances": self.marker_appearances,
            "ghost_appearances": self.ghost_appearances,
        }

    def table(self) -> str:
        """Markdown tables: the headline metrics, then the longest wrong streak per joint."""

        def pct(v: float | None) -> str:
            return "n/a" if v is None else f"{100 * v:.1f} %"

        first = "never" if self.first_fully_correct is None else str(self.first_fully_correct)
        rows = [
            ("frames scored", str(self.frames)),
            ("marker labels correct", pct(self.labels_correct)),
            ("fully correct frames", pct(self.frames_fully_correct)),
            ("ghost markers given a joint label", pct(self.ghosts_labeled)),
            ("frames until the first fully correct frame", first),
        ]
        lines = ["| metric | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in rows]
        lines += ["", "| joint | longest wrong streak (frames) |", "|---|---|"]
        lines += [f"| {j} | {n} |" for j, n in self.longest_wrong_streak.items()]
        return "\n".join(lines)


@dataclass
class LabelScore:
    """Accumulates accuracy over frames; ``joints`` are the skeleton's joint names."""

    joints: tuple[str, ...]
    frames: int = 0
    correct: int = 0
    scored: int = 0
    ghosts: int = 0
    ghosts_labeled: int = 0
    full: int = 0
    first_full: int | None = None
    _streak: dict[tuple[str | None, str], int] = field(default_factory=dict)
    _longest: dict[str, int] = field(default_factory=dict)

    def add(
        self,
        predicted: Predicted,
        labels: Mapping[int, str],
        ghosts: Iterable[int] = (),
        subjects: Mapping[int, str] | None = None,
    ) -> bool:
        """Score one frame; returns True when it was fully correct."""
        known = set(self.joints)
        truth = {m: j for m, j in labels.items() if j in known}
        ghost_ids = set(ghosts) | {m for m, j in labels.items() if j not in known}

        def owner(m: int) -> str | None:
            return subjects.get(m) if subjects is not None else None

        ok = True
        wrong: set[tuple[str | None, str]] = set()
        for m, joint in truth.items():
            self.scored += 1
            got = predicted.get(m)
            if got is not None and got[1] == joint and (subjects is None or got[0] == owner(m)):
                self.correct += 1
            else:
                ok = False
                wrong.add((owner(m), joint))
                if got is not None:
                    wrong.add((got[0] if subjects is not None else None, got[1]))
        for m, (subj, joint) in predicted.items():
            if m in ghost_ids or (m not in truth):
                ok = False
                wrong.add((subj if subjects is not None else None, joint))
        for m in ghost_ids:
            self.ghosts += 1
            self.ghosts_labeled += m in predicted
        self._update_streaks(wrong)
        if ok:
            self.full += 1
            if self.first_full is None:
                self.first_full = self.frames
        self.frames += 1
        return ok

    def _update_streaks(self, wrong: set[tuple[str | None, str]]) -> None:
        for key in list(self._streak):
            if key not in wrong:
                self._streak[key] = 0
        for key in wrong:
            n = self._streak.get(key, 0) + 1
            self._streak[key] = n
            if n > self._longest.get(key[1], 0):
                self._longest[key[1]] = n

    def summary(self) -> ScoreSummary:
        def ratio(a: int, b: int) -> float | None:
            return a / b if b else None

        return ScoreSummary(
            frames=self.frames,
            labels_correct=ratio(self.correct, self.scored),
            frames_fully_correct=ratio(self.full, self.frames),
            ghosts_labeled=ratio(self.ghosts_labeled, self.ghosts),
            first_fully_correct=self.first_full,
            longest_wrong_streak={j: self._longest.get(j, 0) for j in self.joints if j != "head"},
            marker_appearances=self.scored,
            ghost_appearances=self.ghosts,
        )


def labels_from_result(
    marker_ids: Iterable[int], result: Any, joints: tuple[str, ...]
) -> dict[int, tuple[str | None, str]]:
    """marker id -> (subject id, joint) from a :class:`service.tracking.types.TrackResult`.

    marker_ids : the frame's DTrack marker ids (``FrameInput.marker_ids``), indexed by the
    result's ``marker_index``.
    """
    ids = list(marker_ids)
    out: dict[int, tuple[str | None, str]] = {}
    for subject in result.subjects:
        for j, k in enumerate(subject.marker_index):
            if k >= 0:
                out[int(ids[int(k)])] = (subject.subject_id, joints[j])
    return out
