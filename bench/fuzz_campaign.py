"""A long fuzz campaign over the DTrack parser, the stateful receiver and the tracker.

    python -m bench.fuzz_campaign --inputs 1000000 [--workers 2] [--seed 0] [--tracker-every 500]

Inputs are real datagrams (``format_frame`` of synthetic frames from several replay scenarios)
run through :func:`mutate` (byte flips, inserts of protocol-shaped tokens, deletions, splices of
lines from other datagrams, count and number swaps, truncation), plus one in eight of pure random
bytes. For every input the campaign checks the contract of ``protocol``:

* ``parse_datagram`` returns a Frame or raises ``ProtocolError``: anything else is a *crash*;
* ``parse_datagram_lenient`` never raises, and gives a frame or at least one issue;
* when the strict parse succeeds, the lenient one gives the same frame and no issue, and
  ``format_frame`` writes it back as a datagram that parses again;
* ``Receiver.feed`` never raises (one receiver per worker sees the whole stream);
* every ``tracker_every``-th accepted frame also goes through ``frame_to_input`` and the default
  tracker, which must not raise.

Failing inputs are written to ``--out`` (default ``/tmp/somtrack-fuzz``) for a regression test.
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol import (
    Frame,
    ProtocolError,
    Receiver,
    format_frame,
    parse_datagram,
    parse_datagram_lenient,
)

SCENARIOS = ("walk", "two-people", "ghosts", "crowd")
TOKENS = [
    b"nan", b"inf", b"-inf", b"1e309", b"-0", b"0x1f", b"99999999999999999999", b"4294967296",
    b"-1", b"1e-400", b"[", b"]", b"[]", b"[[", b"]]", b"\0", b"\r", b"\n", b"\r\n", b" ", b"\t",
    b"fr ", b"ts ", b"ts2 ", b"3d ", b"6d ", b"6dcal ", b"6df ", b"6df2 ", b"6dmt ", b"6dmt2 ",
    b"6dmtr ", b"gl ", b"glcal ", b"6dj ", b"6di ", b"st ", b"6dcov ", b"\xff", b"\x80", b"65535",
    b"65536", b"1.#INF", b"1_000", b"\xc3\xa9",
]  # fmt: skip


def real_datagrams(per_scenario: int = 40, seed: int = 0) -> list[bytes]:
    """Datagrams as the replay server sends them: synthetic frames through ``format_frame``."""
    from replay.sources import open_source

    out = []
    for name in SCENARIOS:
        source = open_source(f"synth:{name}", rate=60.0, seed=seed)
        out += [format_frame(i.frame) for i in itertools.islice(source, 0, per_scenario * 5, 5)]
    return out


def mutate(data: bytes, rng: np.random.Generator, corpus: list[bytes]) -> bytes:
    """One to four random mutations of ``data`` (or, one time in eight, random bytes)."""
    if rng.random() < 0.125:
        return bytes(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tolist())
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 9))
        n = len(buf)
        i = int(rng.integers(0, n + 1))
        if op == 0 and n:  # overwrite a byte
            buf[min(i, n - 1)] = int(rng.integers(0, 256))
        elif op == 1:  # insert a protocol-shaped token
            buf[i:i] = TOKENS[int(rng.integers(len(TOKENS)))]
        elif op == 2 and n:  # delete a span
            buf[i : i + int(rng.integers(1, 40))] = b""
        elif op == 3:  # truncate
            del buf[i:]
        elif op == 4:  # splice a line of another datagram
            other = corpus[int(rng.integers(len(corpus)))].split(b"\n")
            buf[i:i] = other[int(rng.integers(len(other)))] + b"\n"
        elif op == 5:  # swap a number for a strange one
            _swap_number(buf, rng)
        elif op == 6 and n:  # duplicate a span
            j = min(n, i + int(rng.integers(1, 80)))
            buf[j:j] = buf[i:j]
        elif op == 7:  # swap two lines
            lines = bytes(buf).split(b"\n")
            a, b = rng.integers(0, len(lines), 2)
            lines[a], lines[b] = lines[b], lines[a]
            buf = bytearray(b"\n".join(lines))
        elif op == 8 and n:  # flip one bit
            k = min(i, n - 1)
            buf[k] ^= 1 << int(rng.integers(0, 8))
    return bytes(buf)


def _swap_number(buf: bytearray, rng: np.random.Generator) -> None:
    starts = [k for k in range(1, len(buf)) if buf[k - 1] in b" [" and 48 <= buf[k] <= 57]
    if not starts:
        return
    k = starts[int(rng.integers(len(starts)))]
    end = k
    while end < len(buf) and buf[end] not in b" ]\r\n":
        end += 1
    buf[k:end] = TOKENS[int(rng.integers(0, 10))]


@dataclass
class Outcome:
    """Counts of one worker; ``failures``: (kind, input, traceback) of contract breaks."""

    inputs: int = 0
    accepted: int = 0  # strict parse gave a frame
    rejected: Counter[str] = field(default_factory=Counter)  # by ProtocolError reason
    lenient_frames: int = 0
    tracked: int = 0
    failures: list[tuple[str, bytes, str]] = field(default_factory=list)

    def merge(self, other: Outcome) -> None:
        self.inputs += other.inputs
        self.accepted += other.accepted
        self.rejected.update(other.rejected)
        self.lenient_frames += other.lenient_frames
        self.tracked += other.tracked
        self.failures += other.failures


def check(data: bytes, rx: Receiver, out: Outcome) -> Frame | None:
    """Run one input through the contract; returns the strict frame (or None)."""
    out.inputs += 1
    frame: Frame | None = None
    try:
        frame = parse_datagram(data)
    except ProtocolError as exc:
        out.rejected[exc.reason] += 1
    except Exception:
        out.failures.append(("strict_crash", data, traceback.format_exc()))
    try:
        result = parse_datagram_lenient(data)
        if result.frame is not None:
            out.lenient_frames += 1
        elif not result.issues:
            out.failures.append(("lenient_no_issue", data, ""))
        # repr, not ==: a NaN value never equals itself
        if frame is not None and (repr(result.frame) != repr(frame) or result.issues):
            out.failures.append(("lenient_disagrees", data, repr(result.issues)[:500]))
    except Exception:
        out.failures.append(("lenient_crash", data, traceback.format_exc()))
    try:
        rx.feed(data)
    except Exception:
        out.failures.append(("receiver_crash", data, traceback.format_exc()))
    if frame is not None:
        out.accepted += 1
        try:
            parse_datagram(format_frame(frame))
        except Exception:
            out.failures.append(("format_roundtrip", data, traceback.format_exc()))
    return frame


def run_worker(args: tuple[int, int, int]) -> Outcome:
    """``count`` inputs from seed ``seed``; every ``tracker_every``-th strict frame is tracked."""
    seed, count, tracker_every = args
    from service.messages import frame_to_input
    from service.tracking.factory import default_kind, make_tracker
    from service.tracking.skeleton import load_skeleton

    corpus = real_datagrams(seed=seed)
    rng = np.random.default_rng([seed, 8])
    rx = Receiver()
    out = Outcome()
    tracker = make_tracker(default_kind(), load_skeleton("paper-19")) if tracker_every else None
    for _ in range(count):
        data = mutate(corpus[int(rng.integers(len(corpus)))], rng, corpus)
        frame = check(data, rx, out)
        if tracker is not None and frame is not None and out.accepted % tracker_every == 0:
            try:
                tracker.update(frame_to_input(frame))
                out.tracked += 1
            except Exception:
                out.failures.append(("tracker_crash", data, traceback.format_exc()))
        if len(out.failures) > 50:
            break
    return out


def campaign(inputs: int, workers: int = 2, seed: int = 0, tracker_every: int = 500) -> Outcome:
    """Split ``inputs`` over ``workers`` processes (chunks of 50 000) and merge the outcomes."""
    chunk = 50_000
    jobs = [
        (seed * 1000 + k, min(chunk, inputs - k * chunk), tracker_every)
        for k in range((inputs + chunk - 1) // chunk)
    ]
    total = Outcome()
    if workers <= 1:
        for job in jobs:
            total.merge(run_worker(job))
        return total
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers) as pool:
        for part in pool.imap_unordered(run_worker, jobs):
            total.merge(part)
    return total


def save_failures(out: Outcome, directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, (kind, data, tb) in enumerate(out.failures):
        path = directory / f"{kind}-{k:03d}.bin"
        path.write_bytes(data)
        path.with_suffix(".txt").write_text(tb)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.fuzz_campaign", description=__doc__)
    parser.add_argument("--inputs", type=int, default=1_000_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tracker-every", type=int, default=500)
    parser.add_argument("--out", type=Path, default=Path("/tmp/somtrack-fuzz"))
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    out = campaign(args.inputs, args.workers, args.seed, args.tracker_every)
    dt = time.perf_counter() - t0
    kinds = Counter(kind for kind, _, _ in out.failures)
    print(f"fuzz campaign: {out.inputs} inputs in {dt:.1f} s ({out.inputs / dt:,.0f}/s)")
    print(f"  strict accepted {out.accepted}, rejected {sum(out.rejected.values())}")
    print(f"  rejected by reason: {dict(out.rejected.most_common())}")
    print(f"  lenient frames {out.lenient_frames}, tracked {out.tracked}")
    print(f"  failures: {dict(kinds) or 0}")
    if out.failures:
        paths = save_failures(out, args.out)
        print(f"  inputs written to {paths[0].parent}")
        print(out.failures[0][2][-1500:])
    return 1 if out.failures else 0


if __name__ == "__main__":
    sys.exit(main())
