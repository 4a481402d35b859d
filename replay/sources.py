"""Where replayed frames come from: ``.dtrack`` recordings, ``.c3d`` files, ``synth:SCENARIO``.

    source = open_source("synth:walk", rate=300, seed=1)
    for item in itertools.islice(source, 10):
        item.datagram, item.frame, item.timestamp, item.truth

``ReplayItem.timestamp`` is the item's time in seconds on the source's own timeline (it starts
near 0 and only increases, also across loops and midnight); the server paces datagrams by it.
Synthetic sources are endless unless ``duration`` is given; files end unless ``loop``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol import Frame, Ts2, format_frame, parse_datagram_lenient
from protocol.recording import TruthFrame, iter_datagrams, iter_truth
from replay.stream import FrameBuilder, Take
from replay.synth import ScenarioError, Scene, iter_takes

DEFAULT_SYNTH_RATE = 60.0  # Hz; a common DTrack setting, and what the tracking notes used
DEFAULT_RECORDING_RATE = 60.0  # Hz, for recordings without ts/ts2 lines and no --rate


class SourceError(ValueError):
    """A source spec that cannot be opened; the message says why in one line."""


@dataclass(frozen=True, slots=True)
class ReplayItem:
    """One frame to send: the datagram, its parsed frame, its time (s) and ground truth."""

    datagram: bytes
    frame: Frame
    timestamp: float
    truth: TruthFrame | None


class Source:
    """An iterable of :class:`ReplayItem` at a nominal ``rate`` (Hz)."""

    rate: float
    description: str
    has_truth: bool

    def __iter__(self) -> Iterator[ReplayItem]:  # pragma: no cover - abstract
        raise NotImplementedError


def _limit(
    items: Iterator[ReplayItem], duration: float | None, rate: float
) -> Iterator[ReplayItem]:
    """The first ``round(duration * rate)`` items (all of them for ``duration=None``)."""
    if duration is None:
        return items
    return itertools.islice(items, max(0, round(duration * rate)))


class TakeSource(Source):
    """Frames built from :class:`Take` chunks (synthetic scenes and C3D files).

    takes : called once per iteration, returns the chunks of one pass; ``loop`` repeats finite
        passes with time shifted on (fresh marker ids, as after a real tracking restart)
    """

    def __init__(
        self,
        takes: Callable[[], Iterator[Take]],
        *,
        rate: float,
        seed: int,
        description: str,
        multi_subject: bool = False,
        loop: bool = False,
        duration: float | None = None,
    ) -> None:
        self._takes = takes
        self.rate = rate
        self._seed = seed
        self.description = description
        self._multi = multi_subject
        self._loop = loop
        self._duration = duration
        self.has_truth = True

    def __iter__(self) -> Iterator[ReplayItem]:
        return _limit(self._items(), self._duration, self.rate)

    def _items(self) -> Iterator[ReplayItem]:
        builder = FrameBuilder(np.random.default_rng([self._seed, 8]), multi_subject=self._multi)
        shift = 0.0
        while True:
            end = shift
            for take in self._takes():
                if shift:
                    take = dataclasses.replace(take, t=take.t + shift)
                for tk, (frame, truth) in zip(take.t.tolist(), builder.build(take), strict=True):
                    yield ReplayItem(format_frame(frame), frame, tk, truth)
                    end = tk
            if not self._loop or end == shift:
                return
            shift = end + 1.0 / self.rate
            builder.restart()


class RecordingSource(Source):
    """A ``.dtrack`` recording, paced by its ``ts``/``ts2`` values or by ``rate``.

    The first pass sends the recorded bytes unchanged. With ``loop`` every further pass is
    re-formatted with ``fr`` and the timestamps shifted on, so a client sees one continuous
    stream. A ground-truth sidecar ``NAME.truth.jsonl`` next to ``NAME.dtrack`` is attached.
    ``skipped`` counts datagrams that were not DTrack frames at all (never sent).
    """

    def __init__(
        self,
        path: Path,
        *,
        rate: float | None = None,
        loop: bool = False,
        duration: float | None = None,
    ) -> None:
        self.path = path
        self._fixed_rate = rate
        self._loop = loop
        self._duration = duration
        self.skipped = 0
        self.truth_path = path.with_suffix(".truth.jsonl")
        self.has_truth = self.truth_path.is_file()
        self.rate = rate if rate is not None else self._estimate_rate()
        self.description = f"recording {path.name}"

    def _frames(self) -> Iterator[tuple[bytes, Frame]]:
        for data in iter_datagrams(self.path):
            frame = parse_datagram_lenient(data).frame
            if frame is None:
                self.skipped += 1
                continue
            yield data, frame

    def _estimate_rate(self) -> float:
        stamps = [f.timestamp for _, f in itertools.islice(self._frames(), 500)]
        self.skipped = 0
        diffs = np.diff([s for s in stamps if s is not None])
        diffs = diffs[(diffs > 0) & (diffs < 1.0)]
        if not len(diffs):
            return DEFAULT_RECORDING_RATE
        # The mean of the regular spacings: ts has 1 us resolution, so one spacing is too coarse.
        median = np.median(diffs)
        return float(1.0 / diffs[np.abs(diffs - median) < 0.2 * median].mean())

    def __iter__(self) -> Iterator[ReplayItem]:
        return _limit(self._items(), self._duration, self.rate)

    def _items(self) -> Iterator[ReplayItem]:
        truth = {t.frame: t for t in iter_truth(self.truth_path)} if self.has_truth else {}
        passes = itertools.count() if self._loop else range(1)
        frame_shift, time_shift = 0, 0.0
        for n in passes:
            first_fr: int | None = None
            last_fr, last_t = 0, 0.0
            timeline = _Timeline(self.rate, fixed=self._fixed_rate is not None)
            for k, (data, frame) in enumerate(self._frames()):
                t = timeline.seconds(k, frame.timestamp)
                first_fr = frame.frame if first_fr is None else first_fr
                last_fr, last_t = frame.frame, t
                tr = truth.get(frame.frame)
                if n:
                    frame = _shifted(frame, frame_shift, time_shift)
                    data = format_frame(frame)
                    tr = None if tr is None else dataclasses.replace(tr, frame=frame.frame)
                yield ReplayItem(data, frame, t + time_shift, tr)
            if first_fr is None:
                return  # an empty recording: nothing to loop
            frame_shift += last_fr - first_fr + 1
            time_shift += last_t + 1.0 / self.rate


class _Timeline:
    """Seconds since a recording's first frame: from ``ts`` (unwrapped at midnight) or k/rate."""

    def __init__(self, rate: float, *, fixed: bool) -> None:
        self._rate = rate
        self._fixed = fixed
        self._origin: float | None = None
        self._last = 0.0
        self._wrap = 0.0

    def seconds(self, k: int, timestamp: float | None) -> float:
        if self._fixed or timestamp is None:
            return k / self._rate
        if self._origin is None:
            self._origin = self._last = timestamp
        if timestamp + self._wrap < self._last - 43200.0:  # the clock passed midnight
            self._wrap += 86400.0
        self._last = timestamp + self._wrap
        return self._last - self._origin


def _shifted(frame: Frame, frames: int, seconds: float) -> Frame:
    """``frame`` with ``fr`` advanced by ``frames`` and its timestamps by ``seconds``."""
    ts2 = frame.ts2
    if ts2 is not None:
        total = ts2.sec + ts2.usec / 1e6 + seconds
        ts2 = Ts2(int(total), round((total % 1.0) * 1e6) % 1_000_000, ts2.latency_usec)
    stamp = None if frame.timestamp is None else (frame.timestamp + seconds) % 86400.0
    if ts2 is not None:
        stamp = ts2.seconds_since_midnight
    return dataclasses.replace(
        frame, frame=(frame.frame + frames) & 0xFFFFFFFF, timestamp=stamp, ts2=ts2
    )


def open_source(
    spec: str,
    *,
    rate: float | None = None,
    seed: int = 0,
    loop: bool = False,
    place: str | None = None,
    duration: float | None = None,
    map_path: str | Path | None = None,
) -> Source:
    """Open ``spec``: a ``.dtrack`` path, a ``.c3d`` path or ``synth:SCENARIO``.

    rate : Hz; synthetic default 60, C3D default the file's own rate (resampled otherwise),
        recordings default their ``ts`` spacing
    seed : synthetic subjects, placement, id order and shuffling
    loop : repeat files forever (counters and timestamps keep increasing)
    place : ``"random"`` heading and position in the 2.8 x 3.8 m volume (synth and C3D)
    duration : s, stop after this much source time
    map_path : C3D marker map (name or TOML path); auto-picked from the labels when None

    Raises SourceError (one line) for anything that cannot be opened.
    """
    if rate is not None and not (rate > 0 and np.isfinite(rate)):
        raise SourceError(f"rate must be a positive number of Hz, got {rate!r}")
    if duration is not None and not duration >= 0:
        raise SourceError(f"duration must be >= 0 s, got {duration!r}")
    if spec.startswith("synth:"):
        return _synth(spec[6:], rate or DEFAULT_SYNTH_RATE, seed, place, duration)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix not in (".dtrack", ".c3d"):
        raise SourceError(
            f"{spec!r} is not a source: give a .dtrack recording, a .c3d file or synth:SCENARIO"
        )
    if not path.is_file():
        raise SourceError(f"{spec}: no such file")
    if suffix == ".dtrack":
        if place is not None:
            raise SourceError("--place works with C3D files and synth: sources, not recordings")
        return RecordingSource(path, rate=rate, loop=loop, duration=duration)
    return _c3d(path, rate, seed, loop, place, duration, map_path)


def _synth(name: str, rate: float, seed: int, place: str | None, duration: float | None) -> Source:

    try:
        scene = Scene(name, seed, place)
    except ScenarioError as exc:
        raise SourceError(str(exc)) from None
    return TakeSource(
        lambda: iter_takes(scene, rate),
        rate=rate,
        seed=seed,
        description=f"synth:{name} (seed {seed}, {rate:g} Hz): {scene.spec.description}",
        multi_subject=scene.multi_subject,
        duration=duration,
    )


def _c3d(
    path: Path,
    rate: float | None,
    seed: int,
    loop: bool,
    place: str | None,
    duration: float | None,
    map_path: str | Path | None,
) -> Source:
    from replay.c3d import C3DError, c3d_take, load_map, pick_map, read_c3d

    try:
        data = read_c3d(path)
        map_ = load_map(map_path) if map_path is not None else pick_map(data.labels, str(path))
        take = c3d_take(data, map_, rate=rate, place=place, seed=seed)
    except C3DError as exc:
        raise SourceError(str(exc)) from None
    native = data.rate if rate is None else rate
    return TakeSource(
        lambda: iter([take]),
        rate=native,
        seed=seed,
        description=f"{path.name} ({len(take)} frames at {native:g} Hz)",
        loop=loop,
        duration=duration,
    )
