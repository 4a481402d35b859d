"""Offline commands: ``somtrack label`` (a recording -> labeled frames) and ``somtrack eval``.

``label`` runs the same path as the live service: ``protocol.parse_datagram_lenient`` ->
``service.messages.frame_to_input`` -> the tracker -> ``service.messages.frame_message``, one JSON
object per frame (schema v1; ``latency_ms`` is the per-frame processing time). ``eval`` scores
such a file against a ground-truth sidecar with :mod:`service.evaluation`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from protocol import ProtocolError, parse_datagram_lenient
from protocol.errors import RecordingError
from protocol.recording import datagram_timing, iter_datagrams, iter_truth
from service.evaluation import LabelScore, ScoreSummary, labels_from_message
from service.messages import frame_message, frame_to_input
from service.tracking.anthropometry import AnthropometryError, load_anthropometry
from service.tracking.factory import KINDS, default_kind, make_tracker
from service.tracking.skeleton import SkeletonError, load_skeleton
from service.tracking.types import INIT_METHODS, Tracker


def register(subparsers: Any) -> None:
    """Add ``label`` and ``eval`` to the ``somtrack`` argparse tree."""
    label = subparsers.add_parser(
        "label",
        help="label a .dtrack recording offline (one JSON frame message per line)",
        description="Label a .dtrack recording with the same tracker and message building "
        "as `somtrack serve`; writes one schema-v1 frame message per line.",
    )
    label.add_argument("input", metavar="IN.dtrack", help="a .dtrack recording")
    label.add_argument("--skeleton", default="paper-19", help="built-in name or TOML file")
    label.add_argument(
        "--tracker",
        choices=KINDS,
        default=None,
        help="tracker kind (default: robust when available, else paper)",
    )
    label.add_argument("--init", choices=INIT_METHODS, default="auto", help="paper tracker's init")
    label.add_argument("--anthropometry", metavar="FILE", help="13 measurements (TOML/JSON)")
    label.add_argument("--rate", type=float, help="frame rate in Hz (default: from ts lines)")
    label.add_argument("--out", metavar="OUT.jsonl", help="output file (default: stdout)")
    label.set_defaults(func=run_label)

    ev = subparsers.add_parser(
        "eval",
        help="score labeled frames against ground truth",
        description="Accuracy of `somtrack label` output against a truth sidecar.",
    )
    ev.add_argument("output", metavar="OUT.jsonl", help="frames written by `somtrack label`")
    ev.add_argument("truth", metavar="TRUTH.jsonl", help="ground truth (X.truth.jsonl)")
    ev.add_argument("--json", action="store_true", help="print the metrics as JSON")
    ev.set_defaults(func=run_eval)


def _usage(message: str) -> Exception:
    from service.cli import UsageError

    return UsageError(message)


def _build_tracker(args: argparse.Namespace, rate: float | None) -> Tracker:
    try:
        skeleton = load_skeleton(args.skeleton)
    except SkeletonError as exc:
        raise _usage(str(exc)) from None
    kind = args.tracker or default_kind()
    options: dict[str, Any] = {}
    if kind == "paper":
        options["init"] = args.init
        if args.anthropometry:
            try:
                options["anthropometry"] = load_anthropometry(args.anthropometry)
            except AnthropometryError as exc:
                raise _usage(str(exc)) from None
    elif args.anthropometry or args.init != "auto":
        raise _usage("--init and --anthropometry apply to --tracker paper only")
    try:
        return make_tracker(kind, skeleton, rate_hz=rate, **options)
    except ValueError as exc:
        raise _usage(str(exc)) from None


def _estimate_rate(head: list[bytes]) -> float | None:
    """Hz from the ``ts`` spacing of the first datagrams, None when they carry no time."""
    times = [t for _, t in map(datagram_timing, head) if t is not None]
    steps = [b - a for a, b in itertools.pairwise(times) if b > a]
    if not steps:
        return None
    steps.sort()
    return 1.0 / steps[len(steps) // 2]


class _Progress:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, total_bytes: int, stream: IO[str]) -> None:
        self.total = max(total_bytes, 1)
        self.stream = stream
        self.enabled = stream.isatty()
        self.done = 0
        self.frames = 0
        self._last = 0.0

    def step(self, nbytes: int) -> None:
        self.done += nbytes
        self.frames += 1
        now = time.monotonic()
        if self.enabled and now - self._last > 0.1:
            self._last = now
            frac = min(self.done / self.total, 1.0)
            bar = "#" * int(30 * frac)
            self.stream.write(f"\rlabel [{bar:<30}] {100 * frac:5.1f} %  {self.frames} frames")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write(f"\rlabel [{'#' * 30}] 100.0 %  {self.frames} frames\n")
            self.stream.flush()


def iter_label_messages(
    datagrams: Iterator[bytes], tracker: Tracker, progress: _Progress | None = None
) -> Iterator[dict[str, Any]]:
    """Frame messages for a stream of datagrams (unparseable datagrams are skipped)."""
    for datagram in datagrams:
        if progress is not None:
            progress.step(len(datagram))
        parsed = parse_datagram_lenient(datagram)
        if parsed.frame is None:
            continue
        received = time.time()
        t0 = time.perf_counter()
        inputs = frame_to_input(parsed.frame)
        result = tracker.update(inputs)
        latency = (time.perf_counter() - t0) * 1e3
        yield frame_message(inputs, result, tracker.skeleton, received=received, latency_ms=latency)


def run_label(args: argparse.Namespace) -> int:
    path = Path(args.input)
    if not path.is_file():
        raise _usage(f"{path}: no such file")
    try:
        datagrams = iter_datagrams(path)
        head = list(itertools.islice(datagrams, 50))
    except (RecordingError, OSError) as exc:
        raise _usage(str(exc)) from None
    if args.rate is not None and not args.rate > 0:
        raise _usage(f"--rate must be a positive number of Hz, got {args.rate!r}")
    rate = args.rate if args.rate is not None else _estimate_rate(head)
    tracker = _build_tracker(args, rate)
    progress = _Progress(path.stat().st_size, sys.stderr)
    out: IO[str]
    out = open(args.out, "w", encoding="utf-8") if args.out else sys.stdout  # noqa: SIM115
    try:
        stream = itertools.chain(head, datagrams)
        for message in iter_label_messages(stream, tracker, progress):
            out.write(json.dumps(message, separators=(",", ":")) + "\n")
    except RecordingError as exc:
        raise _usage(str(exc)) from None
    except BrokenPipeError:  # `somtrack label x | head`: the reader left, which is fine
        _quiet_stdout()
        return 0
    finally:
        progress.close()
        if out is not sys.stdout:
            out.close()
    return 0


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot raise again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def _read_messages(path: Path) -> Iterator[dict[str, Any]]:
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                message = json.loads(line)
            except json.JSONDecodeError as exc:
                raise _usage(f"{path}:{n}: not JSON ({exc.msg})") from None
            if isinstance(message, dict) and message.get("type") == "frame":
                yield message


def score_files(output: Path, truth: Path) -> ScoreSummary:
    """Score a ``label`` output file against a truth sidecar (frames matched by number)."""
    try:
        truths = {t.frame: t for t in iter_truth(truth)}
    except (OSError, ProtocolError) as exc:
        raise _usage(f"{truth}: {exc}") from None
    messages = list(_read_messages(output))
    joints: list[str] = []
    for message in messages:
        for subject in message.get("subjects", []):
            joints = list(subject.get("joints", {}))
            break
        if joints:
            break
    if not joints:
        joints = sorted({j for t in truths.values() for j in t.labels.values()})
    score = LabelScore(tuple(joints))
    for message in messages:
        t = truths.get(int(message.get("frame", -1)))
        if t is not None:
            score.add(labels_from_message(message), t.labels, t.ghosts, t.subjects)
    return score.summary()


def run_eval(args: argparse.Namespace) -> int:
    output, truth = Path(args.output), Path(args.truth)
    for p in (output, truth):
        if not p.is_file():
            raise _usage(f"{p}: no such file")
    summary = score_files(output, truth)
    try:
        print(json.dumps(summary.to_dict(), indent=2) if args.json else summary.table())
        sys.stdout.flush()
    except BrokenPipeError:
        _quiet_stdout()
    return 0 if summary.frames else 1
