"""Synthetic scenarios: subjects, motions and conditions (dropouts, occlusion, ghosts, crowds).

Theory of operation: a :class:`Scene` is built once from ``(scenario, seed, place)``: the
subjects (a random :class:`~replay.body.BodyModel` each, a motion, a placement, a head body id)
and the condition switches. :meth:`Scene.take` evaluates any span of absolute time ``t`` into a
:class:`~replay.stream.Take`: motions are pure functions of ``t``, and random events (dropouts,
ghost reflections, stray-marker flickers) are drawn per 10 s *event block* from
``default_rng([seed, salt, block])``, so a chunk only needs the blocks it touches. Sensor noise
is drawn per block of 256 frames, by frame index. So the arrays do not depend on how a span is
chunked, and for a (scenario, seed, place, rate) the stream is byte-identical on every run.

Markers of the subject are visible from frame 0 (dropouts begin after 1 s, the arm occlusion at
3 s); ghosts may be there from the start, as on a real system.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from replay.body import JOINTS, BodyModel, FloatArray, pose_markers
from replay.motions import EXTENT, MOTIONS, walk
from replay.stream import Take, apply_placement, place_transform

SENSOR_NOISE_MM = 0.3
NOISE_BLOCK = 256  # frames per sensor-noise draw
EVENT_BLOCK_S = 10.0
VOLUME_MM = (2800.0, 3800.0, 2200.0)  # x width, y depth, z height of the capture volume
ARM = ("shoulder", "elbow", "wrist", "hand", "tip")


@dataclass(frozen=True, slots=True)
class Scenario:
    """What a scenario name stands for: one motion per subject plus condition switches."""

    description: str
    motions: tuple[str, ...]
    dropouts: bool = False
    arm_occlusion: bool = False
    ghosts: bool = False
    head_dropouts: bool = False
    layout: str = "single"  # "single" | "circle" (walkers on one circle) | "quadrants"


_SCENARIOS: dict[str, Scenario] = {
    "tpose": Scenario("T-pose held, with breathing sway", ("tpose",)),
    "walk": Scenario("walking a 1.1 m circle at ~1.1 m/s", ("walk",)),
    "arm-raise": Scenario("arms raised sideways, then forward, one at a time", ("arm-raise",)),
    "wave": Scenario("waving, right hand then left, forearm swinging at 2 Hz", ("wave",)),
    "reach": Scenario("reaching for random targets in front, leaning in", ("reach",)),
    "turn": Scenario("turning in place at ~60 deg/s with small steps", ("turn",)),
    "crouch": Scenario("squatting down and up every 5 s", ("crouch",)),
    "device": Scenario("using a hand-held device: hands together, head down", ("device",)),
    "stand-up": Scenario(
        "standing up from a random pose (sitting, bent, arms anywhere)", ("stand-up",)
    ),
    "dropouts": Scenario(
        "walk with random short dropouts (0.05-0.5 s) of every marker", ("walk",), dropouts=True
    ),
    "arm-occlusion": Scenario(
        "reach with a 2 s occlusion of a whole arm every 12 s (first at 3 s)",
        ("reach",),
        arm_occlusion=True,
    ),
    "ghosts": Scenario(
        "walk with 0-3 ghosts a frame: short reflections near the body + a stray marker",
        ("walk",),
        ghosts=True,
    ),
    "two-people": Scenario(
        "two people walking on one circle, half a lap apart", ("walk", "walk"), layout="circle"
    ),
    "crowd": Scenario(
        "four people in place (wave, reach, turn, device), one per quadrant",
        ("wave", "reach", "turn", "device"),
        layout="quadrants",
    ),
    "head-dropouts": Scenario(
        "walk, the head 6DOF body lost for 0.1-0.6 s about every 4 s (from t = 2 s)",
        ("walk",),
        head_dropouts=True,
    ),
    "stress": Scenario(
        "walk with dropouts, the 2 s arm occlusion and ghosts together",
        ("walk",),
        dropouts=True,
        arm_occlusion=True,
        ghosts=True,
    ),
}

#: Scenario name -> one-line description (``somtrack replay --list``).
SCENARIOS: dict[str, str] = {name: s.description for name, s in _SCENARIOS.items()}


class ScenarioError(ValueError):
    """An unknown scenario name or placement; the message lists the valid ones."""


@dataclass(frozen=True, slots=True)
class Subject:
    """One synthetic person: dimensions, motion, placement (heading rad, offset (2,) mm)."""

    body: BodyModel
    motion: str
    body_id: int
    heading: float
    offset: FloatArray
    seed: int
    phase: float = 0.0  # walk: start angle on the circle


@dataclass
class Scene:
    """A scenario instantiated for one seed; see the module docstring."""

    scenario: str
    seed: int = 0
    place: str | None = None
    subjects: list[Subject] = field(init=False)
    spec: Scenario = field(init=False)
    _noise_cache: tuple[int, FloatArray] | None = field(init=False, default=None, repr=False)
    _stray: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.scenario not in _SCENARIOS:
            raise ScenarioError(
                f"unknown scenario {self.scenario!r}; choose one of {', '.join(_SCENARIOS)}"
            )
        if self.place not in (None, "center", "random"):
            raise ScenarioError(f"place must be 'center' or 'random', got {self.place!r}")
        self.spec = _SCENARIOS[self.scenario]
        self.subjects = self._make_subjects()
        rng = np.random.default_rng([self.seed, 5])  # the stray marker: somewhere in the room
        x, y = (rng.uniform(-0.45, 0.45, 2) * VOLUME_MM[:2]).tolist()
        self._stray = np.array([x, y, rng.uniform(0.0, 1200.0)])

    def _make_subjects(self) -> list[Subject]:
        rng = np.random.default_rng([self.seed, 1])
        rand = self.place == "random"
        n = len(self.spec.motions)
        out = []
        whole_heading, whole_offset = place_transform(rng, EXTENT["walk"], VOLUME_MM[:2])
        for i, motion in enumerate(self.spec.motions):
            body = BodyModel.random(rng)
            heading, offset, phase = 0.0, np.zeros(2), 0.0
            if self.spec.layout == "quadrants":
                qx, qy = (-1) ** (i % 2), (-1) ** (i // 2)
                offset = np.array([qx * (VOLUME_MM[0] / 2 - 600), qy * (VOLUME_MM[1] / 2 - 700)])
                heading = float(np.arctan2(-offset[0], offset[1])) + np.pi  # face the centre
                if rand:
                    heading += float(rng.uniform(-1.0, 1.0))
                    offset = offset + rng.uniform(-150.0, 150.0, 2)
            elif self.spec.layout == "circle":
                phase = 2 * np.pi * i / n
                if rand:
                    heading, offset = whole_heading, whole_offset
            elif rand:
                heading, offset = place_transform(rng, EXTENT[motion], VOLUME_MM[:2])
            out.append(Subject(body, motion, i, heading, offset, self.seed * 1000 + i, phase))
        return out

    @property
    def multi_subject(self) -> bool:
        return len(self.subjects) > 1

    def slot_layout(self) -> tuple[tuple[str | None, ...], tuple[int | None, ...]]:
        """Per-slot joint labels and owners: 18 markers per subject, then the ghost slots."""
        labels: list[str | None] = []
        owners: list[int | None] = []
        for s in self.subjects:
            labels += list(JOINTS[1:])
            owners += [s.body_id] * (len(JOINTS) - 1)
        n_ghost = GHOST_SLOTS if self.spec.ghosts else 0
        return tuple(labels + [None] * n_ghost), tuple(owners + [None] * n_ghost)

    def take(self, t: FloatArray, first_frame: int = 0) -> Take:
        """Evaluate the scene at times ``t`` (T,) s, frames ``first_frame ..`` of the stream.

        The frame index (not the chunk) picks the sensor noise, so any chunking gives the same
        stream.
        """
        n = len(t)
        per = len(JOINTS) - 1
        labels, owners = self.slot_layout()
        markers = np.full((n, len(labels), 3), np.nan)
        body_pos = np.zeros((n, len(self.subjects), 3))
        body_rot = np.zeros((n, len(self.subjects), 3, 3))
        joints_all = []
        for i, s in enumerate(self.subjects):
            if s.motion == "walk":
                pose = walk(t, s.seed, s.body, phase=s.phase)
            else:
                pose = MOTIONS[s.motion](t, s.seed, s.body)
            pos, rot = pose_markers(s.body, pose)
            pos, rot2 = apply_placement(s.heading, s.offset, pos, rot)
            assert rot2 is not None
            joints_all.append(pos)
            markers[:, i * per : (i + 1) * per] = pos[:, 1:]
            body_pos[:, i] = pos[:, 0]
            body_rot[:, i] = rot2
        noise = self._noise(first_frame, n, markers.shape[1] + body_pos.shape[1])
        markers += noise[:, : markers.shape[1]]
        body_pos += noise[:, markers.shape[1] :]
        hidden = np.zeros(markers.shape[:2], bool)
        for i, s in enumerate(self.subjects):
            cols = slice(i * per, (i + 1) * per)
            if self.spec.dropouts:
                hidden[:, cols] |= self._dropouts(t, s)
            if self.spec.arm_occlusion:
                hidden[:, cols] |= _arm_occlusion(t, s.body_id)
            if self.spec.head_dropouts:
                body_pos[self._head_dropouts(t, s), i] = np.nan  # the 6d line omits it
        markers[hidden] = np.nan
        if self.spec.ghosts:
            markers[:, -GHOST_SLOTS:] = self._ghosts(t, np.stack(joints_all, axis=1))
        return Take(
            t=t,
            markers=markers,
            labels=labels,
            owners=owners,
            body_ids=tuple(s.body_id for s in self.subjects),
            body_positions=body_pos,
            body_rotations=body_rot,
        )

    def _noise(self, first: int, count: int, points: int) -> FloatArray:
        """(count, points, 3) mm Gaussian noise for frames ``first ..``, drawn per block of
        NOISE_BLOCK frames from ``default_rng([seed, 2, block])`` (the last block is cached)."""
        parts = []
        for block in range(first // NOISE_BLOCK, (first + count - 1) // NOISE_BLOCK + 1):
            if self._noise_cache is None or self._noise_cache[0] != block:
                rng = np.random.default_rng([self.seed, 2, block])
                draw = rng.normal(0.0, SENSOR_NOISE_MM, (NOISE_BLOCK, points, 3))
                self._noise_cache = (block, draw)
            lo = max(first - block * NOISE_BLOCK, 0)
            hi = min(first + count - block * NOISE_BLOCK, NOISE_BLOCK)
            parts.append(self._noise_cache[1][lo:hi])
        return np.concatenate(parts) if parts else np.zeros((0, points, 3))

    def _blocks(self, t: FloatArray) -> range:
        if not len(t):
            return range(0)
        return range(int(t[0] // EVENT_BLOCK_S) - 1, int(t[-1] // EVENT_BLOCK_S) + 1)

    def _head_dropouts(self, t: FloatArray, s: Subject) -> NDArray[np.bool_]:
        """(T,) bool: the head body untracked for 0.1-0.6 s, ~0.25 times a second, from 2 s."""
        hidden = np.zeros(len(t), bool)
        for block in self._blocks(t):
            rng = np.random.default_rng([self.seed, 7, s.body_id, block & 0x7FFFFFFF])
            hidden |= _gaps(t, rng, block, (0.1, 0.6), not_before=2.0)
        return hidden

    def _dropouts(self, t: FloatArray, s: Subject) -> NDArray[np.bool_]:
        """(T, 18) bool: random dropouts, ~0.25 per marker and second, 0.05-0.5 s each, from
        1 s (all markers are visible for the first second)."""
        hidden = np.zeros((len(t), len(JOINTS) - 1), bool)
        for block in self._blocks(t):
            rng = np.random.default_rng([self.seed, 3, s.body_id, block & 0x7FFFFFFF])
            for slot in range(hidden.shape[1]):
                hidden[:, slot] |= _gaps(t, rng, block, (0.05, 0.5), not_before=1.0)
        return hidden

    def _ghosts(self, t: FloatArray, joints: FloatArray) -> FloatArray:
        """(T, GHOST_SLOTS, 3): two reflection slots near the bodies and one stray marker.

        joints : (T, S, 19, 3) mm, every subject's markers (head included) before occlusion.
        Reflections: off 0.1-1.0 s, on 0.03-0.3 s, at 30-120 mm from a random marker and moving
        with it; events end at their block's end so one slot never holds two at once. The stray
        is fixed (a reflective object in the room) and flickers off for 0.05-0.2 s now and then.
        """
        out = np.full((len(t), GHOST_SLOTS, 3), np.nan)
        for block in self._blocks(t):
            rng = np.random.default_rng([self.seed, 4, block & 0x7FFFFFFF])
            b0, b1 = block * EVENT_BLOCK_S, (block + 1) * EVENT_BLOCK_S
            for slot in range(GHOST_SLOTS - 1):
                at = b0 + rng.uniform(0.1, 1.0)
                while at < b1:
                    end = min(at + rng.uniform(0.03, 0.3), b1)
                    who = int(rng.integers(joints.shape[1]))
                    joint = int(rng.integers(joints.shape[2]))
                    direction = rng.normal(size=3)
                    offset = direction / np.linalg.norm(direction) * rng.uniform(30.0, 120.0)
                    sel = (t >= at) & (t < end)
                    out[sel, slot] = joints[sel, who, joint] + offset
                    # Reflections stay above the floor.
                    out[sel, slot, 2] = np.abs(out[sel, slot, 2])
                    at = end + rng.uniform(0.1, 1.0)
            flicker_at = b0 + rng.uniform(0, EVENT_BLOCK_S)
            flicker = (t >= flicker_at) & (t < flicker_at + rng.uniform(0.05, 0.2))
            sel = (t >= b0) & (t < b1) & ~flicker
            out[sel, -1] = self._stray
        return out


GHOST_SLOTS = 3  # two short-lived reflections + one persistent stray: 0-3 ghosts a frame
GAPS_PER_S = 0.25  # dropouts (of a marker, or of the head body) per second


def _gaps(
    t: FloatArray,
    rng: np.random.Generator,
    block: int,
    length: tuple[float, float],
    not_before: float,
) -> NDArray[np.bool_]:
    """(T,) bool: Poisson(GAPS_PER_S) gaps starting in event ``block``, each U(*length) s long;
    gaps starting before ``not_before`` s are skipped (they are drawn all the same, so later
    blocks do not depend on it)."""
    hidden = np.zeros(len(t), bool)
    k = rng.poisson(GAPS_PER_S * EVENT_BLOCK_S)
    start = block * EVENT_BLOCK_S + rng.uniform(0, EVENT_BLOCK_S, k)
    end = start + rng.uniform(*length, k)
    for a, b in zip(start.tolist(), end.tolist(), strict=True):
        if a >= not_before:
            hidden[(t >= a) & (t < b)] = True
    return hidden


def _arm_occlusion(t: FloatArray, body_id: int) -> NDArray[np.bool_]:
    """(T, 18) bool: the whole left (then right, alternating) arm hidden for 2 s every 12 s.

    The first occlusion starts at 3 s (+1.5 s per extra subject, so people differ).
    """
    hidden = np.zeros((len(t), len(JOINTS) - 1), bool)
    rel = t - 3.0 - 1.5 * body_id
    cycle = np.floor(rel / 12.0)
    active = (rel >= 0) & (rel - 12.0 * cycle < 2.0)
    for side, parity in (("l", 0), ("r", 1)):
        cols = [JOINTS.index(f"{side}_{j}") - 1 for j in ARM]
        on = active & (np.mod(cycle, 2) == parity)
        hidden[np.ix_(on, cols)] = True
    return hidden


def frame_times(rate: float, start: int, count: int) -> FloatArray:
    """(count,) s: the times of frames ``start .. start+count-1`` at ``rate`` Hz."""
    out: FloatArray = (start + np.arange(count)) / rate
    return out


def iter_takes(scene: Scene, rate: float, chunk_s: float = 0.1) -> Iterator[Take]:
    """Endless consecutive chunks of ``scene`` at ``rate`` Hz, ``chunk_s`` s (>= 16 frames) each.

    Chunks are short because the replay server generates the next one in the slack before a
    frame's deadline: at 300 Hz a 0.1 s chunk costs ~1-3 ms, under the 3.3 ms period.
    """
    size = max(16, round(rate * chunk_s))  # at low rates, whole chunks amortise their setup
    k = 0
    while True:
        yield scene.take(frame_times(rate, k * size, size), first_frame=k * size)
        k += 1


def generate(
    scenario: str, *, duration: float, rate: float = 60.0, seed: int = 0, place: str | None = None
) -> Take:
    """The whole ``duration`` (s) of a scenario as one :class:`Take` (arrays for offline use).

    The same (scenario, seed, place, rate) gives the same arrays as the streamed source.
    """
    scene = Scene(scenario, seed, place)
    total = round(duration * rate)
    parts = []
    for take in iter_takes(scene, rate, chunk_s=5.0):
        parts.append(take)
        if sum(len(p) for p in parts) >= total:
            break
    return _concat(parts, total)


def _concat(parts: list[Take], total: int) -> Take:
    first = parts[0]
    return Take(
        t=np.concatenate([p.t for p in parts])[:total],
        markers=np.concatenate([p.markers for p in parts])[:total],
        labels=first.labels,
        owners=first.owners,
        body_ids=first.body_ids,
        body_positions=np.concatenate([p.body_positions for p in parts])[:total],
        body_rotations=np.concatenate([p.body_rotations for p in parts])[:total],
    )
