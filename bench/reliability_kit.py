"""Shared pieces of the reliability suite (issue 8): the tests in ``tests/reliability`` and the
campaigns in ``bench/bench_reliability.py``, ``bench/soak.py`` and ``bench/fuzz_campaign.py``.

Theory of operation
-------------------
*Faults* come from ``replay.faults.FaultInjector`` (the replay server's own injector), driven by
:func:`send_with_faults`, a paced UDP sender that also feeds every datagram it puts on the wire,
in wire order, to a *shadow* ``protocol.Receiver``. On 127.0.0.1 nothing is lost or reordered
by the kernel at these rates, so the shadow's counters are exactly what the service must report
in /metrics; the injector's own summary says what was injected, and :func:`expected_from_faults`
turns it into the counters a correct receiver reports.

*Services* run in-process (:func:`service_settings` + ``service.app.Service``) when a test needs
its internals, or as ``.venv/bin/somtrack serve`` subprocesses (:class:`ServiceProcess`) where a
separate process matters (kill -9, RSS of the service alone, latency not shared with clients).

*Clients* are websockets clients (:class:`Collector` records every frame message it gets) or raw
sockets for the misbehaving kinds.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from protocol import Receiver
from protocol.recording import TruthFrame
from replay.faults import FaultInjector, FaultSpec, Send, parse_faults
from replay.sources import ReplayItem, open_source

ROOT = Path(__file__).resolve().parent.parent
SOMTRACK = ROOT / ".venv" / "bin" / "somtrack"
LOCALHOST = "127.0.0.1"

# -- metrics --------------------------------------------------------------------------------

_SAMPLE = re.compile(r"^([a-zA-Z_:][a-zA-Z0-9_:]*)(\{[^}]*\})?\s+(\S+)$")


def parse_metrics(text: str) -> dict[str, dict[str, float]]:
    """Prometheus text -> ``{name: {label_text: value}}`` (label_text ``""`` when unlabeled,
    else e.g. ``'reason="stale"'``)."""
    out: dict[str, dict[str, float]] = {}
    for line in text.splitlines():
        m = _SAMPLE.match(line)
        if m is None or line.startswith("#"):
            continue
        out.setdefault(m.group(1), {})[(m.group(2) or "{}")[1:-1]] = float(m.group(3))
    return out


@dataclass(frozen=True)
class Counts:
    """The counters of one /metrics scrape that the reliability checks compare."""

    received: int
    invalid: dict[str, int]
    dropped: dict[str, int]
    published: int
    ws_dropped: dict[str, int]
    lines_invalid: dict[str, int]
    latency_count: int = 0

    @property
    def invalid_total(self) -> int:
        return sum(self.invalid.values())

    @property
    def accepted(self) -> int:
        """Frames handed to the tracker slot (published, or dropped stale / by a tracker error)
        or skipped unparsed behind a newer one while the service was behind (``backlog``)."""
        d = self.dropped
        return self.published + d.get("stale", 0) + d.get("tracker_error", 0) + d.get("backlog", 0)

    @property
    def accounted(self) -> int:
        """Datagrams with a known fate: rejected, duplicate, reordered or accepted."""
        d = self.dropped
        return self.invalid_total + d.get("duplicate", 0) + d.get("reordered", 0) + self.accepted

    @classmethod
    def from_text(cls, text: str) -> Counts:
        m = parse_metrics(text)

        def by(name: str, label: str) -> dict[str, int]:
            pre = f'{label}="'
            return {
                k[len(pre) : -1]: int(v)
                for k, v in m.get(name, {}).items()
                if k.startswith(pre) and v
            }

        def one(name: str) -> int:
            return int(m.get(name, {}).get("", 0))

        return cls(
            received=one("somtrack_datagrams_received_total"),
            invalid=by("somtrack_datagrams_invalid_total", "reason"),
            dropped=by("somtrack_frames_dropped_total", "reason"),
            published=one("somtrack_frames_published_total"),
            ws_dropped=by("somtrack_ws_messages_dropped_total", "reason"),
            lines_invalid=by("somtrack_lines_invalid_total", "kind"),
            latency_count=one("somtrack_frame_latency_seconds_count"),
        )


def http_get(url: str, timeout: float = 5.0) -> tuple[int, str]:
    """(status, body) of a GET; blocking (wrap in ``asyncio.to_thread`` on a loop)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as resp:
            return int(resp.status), resp.read().decode()
    except urllib.error.HTTPError as exc:
        return int(exc.code), exc.read().decode()


async def scrape(base_url: str) -> Counts:
    status, text = await asyncio.to_thread(http_get, base_url + "metrics")
    if status != 200:
        raise RuntimeError(f"/metrics answered {status}")
    return Counts.from_text(text)


async def health(base_url: str) -> dict[str, Any]:
    status, text = await asyncio.to_thread(http_get, base_url + "healthz")
    doc: dict[str, Any] = json.loads(text)
    doc["_status"] = status
    return doc


# -- what the shadow receiver expects ------------------------------------------------------


@dataclass
class Expected:
    """Counters a correct service reports after receiving ``datagrams`` (in this order)."""

    datagrams: int = 0
    frames: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    missed: int = 0
    duplicates: int = 0
    reordered: int = 0
    resets: int = 0
    lines_invalid: Counter[str] = field(default_factory=Counter)

    @classmethod
    def from_receiver(cls, rx: Receiver) -> Expected:
        s = rx.stats
        return cls(
            datagrams=s.datagrams,
            frames=s.frames,
            rejected=Counter(s.rejected),
            missed=s.missed,
            duplicates=s.duplicates,
            reordered=s.reordered,
            resets=s.resets,
            lines_invalid=Counter(s.lines_invalid),
        )


def mismatches(exp: Expected, got: Counts, *, foreign: int = 0) -> list[str]:
    """Every way ``got`` (a /metrics scrape) differs from the shadow's ``exp``; empty = exact.

    ``foreign``: datagrams the service refuses by source (allowlist) before parsing; they are
    counted as ``foreign_source`` and never reach the shadow.
    """
    out: list[str] = []

    def check(what: str, want: int, have: int) -> None:
        if want != have:
            out.append(f"{what}: expected {want}, /metrics says {have}")

    check("datagrams_received", exp.datagrams + foreign, got.received)
    want_invalid = dict(exp.rejected)
    if foreign:
        want_invalid["foreign_source"] = foreign
    for reason in sorted(set(want_invalid) | set(got.invalid)):
        check(f"invalid{{{reason}}}", want_invalid.get(reason, 0), got.invalid.get(reason, 0))
    check("dropped{duplicate}", exp.duplicates, got.dropped.get("duplicate", 0))
    check("dropped{reordered}", exp.reordered, got.dropped.get("reordered", 0))
    check("dropped{missed}", exp.missed, got.dropped.get("missed", 0))
    check("accepted (published+stale+tracker_error)", exp.frames, got.accepted)
    for kind in sorted(set(exp.lines_invalid) | set(got.lines_invalid)):
        check(f"lines_invalid{{{kind}}}", exp.lines_invalid[kind], got.lines_invalid.get(kind, 0))
    return out


def expected_from_faults(stats: Mapping[str, float], clean: int = 0) -> dict[str, int]:
    """What the injector's summary implies for a receiver, for the *clean* kinds only (loss,
    burst, pause, ratejump, dup, reorder, junk; no truncate/corrupt), a clean start and a clean
    end: a lost, withheld, divided-out or reordered frame is counted missed when the gap is
    seen; a reordered one then arrives late (``reordered``); every junk datagram is invalid.
    ``clean``: frames sent outside the injector (a clean head and tail). ``stats``:
    ``FaultInjector.stats`` or ``ReplayServer.stats``."""
    g = {k: int(stats.get(k, 0)) for k in ("sent", "junk", "dup", "reorder", "loss", "burst")}
    paused = int(stats.get("paused", 0)) + int(stats.get("divided", 0))
    return {
        "datagrams": clean + g["sent"] + g["junk"],
        "invalid": g["junk"],
        "duplicate": g["dup"],
        "reordered": g["reorder"],
        "missed": g["loss"] + g["burst"] + paused + g["reorder"],
        "accepted": clean + g["sent"] - g["dup"] - g["reorder"],
    }


# -- the faulty sender ---------------------------------------------------------------------


def counted(c: Counts) -> dict[str, int]:
    """A scrape in the shape of :func:`expected_from_faults`."""
    return {
        "datagrams": c.received,
        "invalid": c.invalid_total,
        "duplicate": c.dropped.get("duplicate", 0),
        "reordered": c.dropped.get("reordered", 0),
        "missed": c.dropped.get("missed", 0),
        "accepted": c.accepted,
    }


def synth_items(
    scenario: str = "walk", *, rate: float = 60.0, seed: int = 1, count: int = 600
) -> list[ReplayItem]:
    """``count`` frames of ``synth:scenario`` (datagram, frame, truth)."""
    return list(itertools.islice(open_source(f"synth:{scenario}", rate=rate, seed=seed), count))


async def send_with_faults(
    items: Sequence[ReplayItem],
    target: tuple[str, int],
    faults: str | None,
    *,
    rate: float,
    seed: int = 0,
    clean_head: int = 30,
    clean_tail: int = 30,
) -> Streamer:
    """Send ``items`` once to ``target`` at ``rate`` Hz through the fault injector; the first
    ``clean_head`` and last ``clean_tail`` frames go out unharmed (a clean start and end make
    the injected counts exact). Returns the finished :class:`Streamer`."""
    streamer = Streamer(
        items, target, rate, faults=faults, seed=seed, loop=False,
        clean_head=clean_head, clean_tail=clean_tail,
    )  # fmt: skip
    return await streamer.run()


# -- clients -------------------------------------------------------------------------------


@dataclass
class Collector:
    """A well-behaved WebSocket client: keeps every frame message (or just its numbers)."""

    url: str
    keep: bool = True
    frames: list[int] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)
    arrival: list[float] = field(default_factory=list)
    messages: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    hello: dict[str, Any] | None = None
    closed: int | None = None
    _task: asyncio.Task[None] | None = None
    _ready: asyncio.Event = field(default_factory=asyncio.Event)

    async def start(self) -> Collector:
        self._task = asyncio.create_task(self._run())
        await asyncio.wait_for(self._ready.wait(), 10)
        return self

    async def _run(self) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        try:
            async with connect(self.url, max_queue=None, close_timeout=2) as ws:
                self.hello = json.loads(await ws.recv())
                self._ready.set()
                async for text in ws:
                    msg = json.loads(text)
                    if msg.get("type") != "frame":
                        self.errors.append(str(msg.get("message", msg)))
                        continue
                    self.frames.append(int(msg["frame"]))
                    self.latencies_ms.append(float(msg["latency_ms"]))
                    self.arrival.append(time.perf_counter())
                    if self.keep:
                        self.messages.append(msg)
        except ConnectionClosed as exc:
            self.closed = exc.rcvd.code if exc.rcvd is not None else -1
        finally:
            self._ready.set()

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


def raw_ws_handshake(port: int, *, rcvbuf: int = 0, path: str = "/ws") -> socket.socket:
    """A blocking TCP socket after a WebSocket upgrade that will never read again (stalled)."""
    sock = socket.socket()
    if rcvbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.settimeout(10)
    sock.connect((LOCALHOST, port))
    sock.sendall(
        f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = sock.recv(1)
        if not chunk:
            break
        head += chunk
    if not head.startswith(b"HTTP/1.1 101"):
        sock.close()
        raise ConnectionError(f"no upgrade: {head[:60]!r}")
    return sock


def abort(sock: socket.socket) -> None:
    """Close with RST (SO_LINGER 0): the abrupt disconnect of a crashed client."""
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    sock.close()


# -- accuracy vs ground truth --------------------------------------------------------------


def label_accuracy(message: dict[str, Any], truth: TruthFrame) -> float:
    """Fraction of the truth's labeled markers that the message gives the right joint (1.0 when
    the frame has no labeled marker)."""
    labels: dict[int, str] = {}
    for subject in message["subjects"]:
        for joint, j in subject["joints"].items():
            if j["marker"] is not None:
                labels[int(j["marker"])] = joint
    if not truth.labels:
        return 1.0
    return sum(labels.get(m) == name for m, name in truth.labels.items()) / len(truth.labels)


def scored(
    messages: Sequence[dict[str, Any]], truth: dict[int, TruthFrame], faulty: set[int]
) -> dict[int, float]:
    """Label accuracy of the messages that stand for a clean source frame: its number has truth,
    is not faulty, and is no spike or dip against its neighbours (a corrupted ``fr`` digit
    publishes a frame under a wrong number once)."""
    nums = [int(m["frame"]) for m in messages]
    out: dict[int, float] = {}
    for i, (f, m) in enumerate(zip(nums, messages, strict=True)):
        if f in faulty or f not in truth or f in out:
            continue
        if (i > 0 and nums[i - 1] > f) or (i + 1 < len(nums) and nums[i + 1] < f):
            continue
        out[f] = label_accuracy(m, truth[f])
    return out


def recovery_frames(acc: dict[int, float], faulty: set[int], *, good: float = 0.95) -> list[int]:
    """For each fault (a run of consecutive faulty frame numbers), how many published frames
    after it had wrong labels before they were right again: the index of the first scored frame
    from which two scored frames in a row are ``good`` (0: the first frame published after the
    fault was right). Frames the tracker skipped (latest wins) are not counted: they were never
    labeled. When the labels are not right again before the next fault, every scored frame up to
    it counts.

    ``acc``: frame number -> label accuracy (:func:`scored`).
    """
    if not acc or not faulty:
        return []
    runs: list[int] = []  # last frame of each faulty run
    for f in sorted(faulty):
        if runs and f == runs[-1] + 1:
            runs[-1] = f
        else:
            runs.append(f)
    starts = sorted(faulty)
    frames = sorted(acc)
    out = []
    for end in runs:
        nxt = next((s for s in starts if s > end), frames[-1] + 1)
        window = [f for f in frames if end < f < nxt]
        if not window:
            continue
        ok = [a >= good for a in (acc[f] for f in window)]
        first = next((i for i in range(len(ok)) if ok[i] and (i + 1 == len(ok) or ok[i + 1])), None)
        out.append(len(window) if first is None else first)
    return out


# -- a service subprocess ------------------------------------------------------------------


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


class ServiceProcess:
    """``somtrack serve`` on 127.0.0.1 (fixed ports so a restart listens where the first did)."""

    def __init__(
        self,
        *,
        udp_port: int | None = None,
        http_port: int | None = None,
        args: Sequence[str] = (),
        log_path: Path | None = None,
    ) -> None:
        self.udp_port = udp_port or free_port(socket.SOCK_DGRAM)
        self.http_port = http_port or free_port()
        self.args = list(args)
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None

    @property
    def url(self) -> str:
        return f"http://{LOCALHOST}:{self.http_port}/"

    @property
    def ws_url(self) -> str:
        return f"ws://{LOCALHOST}:{self.http_port}/ws"

    @property
    def udp(self) -> tuple[str, int]:
        return (LOCALHOST, self.udp_port)

    def start(self) -> float:
        """Spawn; returns the spawn time (perf counter)."""
        cmd = [
            str(SOMTRACK) if SOMTRACK.exists() else sys.executable,
            *([] if SOMTRACK.exists() else ["-m", "service.cli"]),
            "serve",
            "--udp",
            f"{LOCALHOST}:{self.udp_port}",
            "--http",
            f"{LOCALHOST}:{self.http_port}",
            "--log-level",
            "warning",
            *self.args,
        ]
        self._log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL  # noqa: SIM115
        env = {k: v for k, v in os.environ.items() if not k.startswith("SOMTRACK_")}
        t = time.perf_counter()
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=self._log, env=env, cwd=ROOT)
        return t

    async def wait_ready(self, within: float = 20.0) -> float:
        """Wait until /healthz answers; returns the time (perf counter) it first did."""
        deadline = time.perf_counter() + within
        while time.perf_counter() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"somtrack serve exited with {self.proc.returncode}")
            try:
                status, _ = await asyncio.to_thread(http_get, self.url + "healthz", 0.5)
                if status == 200:
                    return time.perf_counter()
            except OSError:
                pass
            await asyncio.sleep(0.02)
        raise TimeoutError("somtrack serve did not answer /healthz")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def rss(self) -> int:
        """Resident set size of the service process, bytes."""
        import psutil  # type: ignore[import-untyped]

        return int(psutil.Process(self.pid).memory_info().rss)

    def kill9(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> int | None:
        """SIGTERM, then SIGKILL after 10 s; returns the exit code."""
        code = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(10)
                except subprocess.TimeoutExpired:
                    self.kill9()
            code = self.proc.returncode
        if self._log not in (None, subprocess.DEVNULL):
            self._log.close()
            self._log = None
        return code


# -- figures -------------------------------------------------------------------------------


def percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if len(values) else float("nan")


def table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def chunks(items: Sequence[Any], size: int) -> Iterator[Sequence[Any]]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


async def settle(base_url: str, datagrams: int, *, within: float = 10.0) -> Counts:
    """Scrape /metrics until the service has received ``datagrams`` and its tracker is idle
    (every received datagram is accounted: invalid, duplicate, reordered, published or dropped
    by the tracker), or the counts stood still for 1 s, or ``within`` s have passed.

    Equal counts on two scrapes alone are not enough: on a loaded machine one tracker step can
    outlast the scrape interval, and the frame in it is neither published nor dropped yet.
    """
    deadline = time.perf_counter() + within
    counts = await scrape(base_url)
    previous, still_since = None, time.perf_counter()
    while time.perf_counter() < deadline:
        now = time.perf_counter()
        if counts != previous:
            still_since = now
        elif counts.received >= datagrams and (
            counts.accounted == counts.received or now - still_since >= 1.0
        ):
            break
        previous = counts
        await asyncio.sleep(0.1)
        counts = await scrape(base_url)
    return counts


def track_offline(
    items: Sequence[ReplayItem],
    faults: str | None,
    *,
    seed: int = 0,
    kind: str | None = None,
    clean_head: int = 30,
    clean_tail: int = 30,
) -> tuple[dict[int, float], set[int]]:
    """The service's data path without sockets or threads, frame by frame: the injector's
    datagrams in wire order -> ``protocol.Receiver`` -> ``frame_to_input`` -> the tracker ->
    ``frame_message``. Deterministic (no latest-wins skipping), so label recovery after each
    fault is a property of the tracker, not of the machine's load.

    Returns (frame -> label accuracy of the clean frames, the faulty frame numbers).
    """
    from protocol import FrameReceived
    from service.messages import frame_message, frame_to_input
    from service.tracking.factory import default_kind, make_tracker
    from service.tracking.skeleton import load_skeleton

    skeleton = load_skeleton("paper-19")
    tracker = make_tracker(kind or default_kind(), skeleton)
    injector, rx = FaultInjector(parse_faults(faults), seed=seed), Receiver()
    messages: list[dict[str, Any]] = []
    faulty: set[int] = set()
    truth: dict[int, TruthFrame] = {}
    n, resets = len(items), 0
    for k, item in enumerate(items):
        if item.truth is not None:
            truth[item.frame.frame] = item.truth
        sends = (
            injector.plan(item.datagram, item.timestamp)
            if clean_head <= k < n - clean_tail
            else [Send(item.datagram)]
        )
        if [s.data for s in sends if not s.foreign] != [item.datagram]:
            faulty.add(item.frame.frame)
        for s in sends:
            for event in rx.feed(s.data):
                if isinstance(event, FrameReceived):
                    if rx.stats.resets != resets:  # as the pipeline: a counter reset resets
                        resets = rx.stats.resets
                        tracker.reset()
                    inputs = frame_to_input(event.frame)
                    result = tracker.update(inputs)
                    messages.append(
                        frame_message(inputs, result, skeleton, received=0.0, latency_ms=0.0)
                    )
    return scored(messages, truth, faulty), faulty


def crowded(items: Sequence[ReplayItem], extra: int, *, seed: int = 0) -> list[ReplayItem]:
    """``items`` with ``extra`` random stray markers added to every frame (ids from 100 000,
    fixed per slot, positions in the capture volume): the 10x-markers overload."""
    import dataclasses

    from protocol import Marker, format_frame

    rng = np.random.default_rng([seed, 10])
    base = rng.uniform((-1400, -1900, 0), (1400, 1900, 2200), (extra, 3))
    out = []
    for item in items:
        pos = np.round(base + rng.normal(0.0, 2.0, base.shape), 3).tolist()
        strays = tuple(Marker(100_000 + k, 1.0, (p[0], p[1], p[2])) for k, p in enumerate(pos))
        frame = dataclasses.replace(item.frame, markers=item.frame.markers + strays)
        out.append(dataclasses.replace(item, datagram=format_frame(frame), frame=frame))
    return out


@dataclass
class Sampler:
    """Samples the service process's RSS (and optional probes) every ``period`` s."""

    pid: int
    period: float = 0.05
    probes: dict[str, Any] = field(default_factory=dict)
    rss: list[int] = field(default_factory=list)
    peaks: dict[str, float] = field(default_factory=dict)
    _task: asyncio.Task[None] | None = None

    def start(self) -> Sampler:
        self._task = asyncio.create_task(self._run())
        return self

    async def _run(self) -> None:
        import psutil

        proc = psutil.Process(self.pid)
        while True:
            self.rss.append(int(proc.memory_info().rss))
            for name, probe in self.probes.items():
                self.peaks[name] = max(self.peaks.get(name, 0.0), float(probe()))
            await asyncio.sleep(self.period)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


@dataclass
class Streamer:
    """A paced UDP sender through the replay fault injector, with a shadow receiver.

    Sends ``items`` at ``rate`` Hz: once (``loop=False``; the first ``clean_head`` and last
    ``clean_tail`` frames unharmed, ground truth kept in ``truth``), or round and round until
    stopped, as a controller that runs on (counters keep rising across rounds; ``offset`` is
    added to every counter). Junk goes out from a second ("foreign") socket. Every datagram
    also goes, in wire order, through ``shadow`` (unless ``use_shadow`` is off: it costs the
    sender ~0.1 ms a frame); ``faulty`` holds the frame numbers that did not go out once,
    intact and in order; ``sent_at`` their send times (perf counter, the last ``keep``).
    """

    items: Sequence[ReplayItem]
    target: tuple[str, int]
    rate: float
    faults: str | None = None
    seed: int = 0
    loop: bool = True
    clean_head: int = 0
    clean_tail: int = 0
    offset: int = 0
    keep: int = 100_000
    use_shadow: bool = True
    stop: asyncio.Event = field(default_factory=asyncio.Event)
    injector: FaultInjector = field(init=False)
    shadow: Receiver = field(default_factory=Receiver)
    sent_at: dict[int, float] = field(default_factory=dict)
    truth: dict[int, TruthFrame] = field(default_factory=dict)
    faulty: set[int] = field(default_factory=set)
    sent: int = 0  # datagrams from the main socket
    foreign: int = 0  # junk datagrams from the foreign socket
    frames: int = 0  # source frames handled
    clean: int = 0  # frames of the clean head and tail (outside the injector's stats)
    late: int = 0  # frames sent more than 5 ms after their deadline (the sender was behind)
    duration: float = 0.0

    @property
    def stats(self) -> Counter[str]:
        return self.injector.stats

    async def run(self, seconds: float | None = None) -> Streamer:
        """Send until done, ``stop`` is set or ``seconds`` have passed."""
        self.injector = FaultInjector(parse_faults(self.faults), seed=self.seed)
        clean = FaultInjector(FaultSpec())
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for sock in socks:
            sock.bind((LOCALHOST, 0))
        n = len(self.items)
        span = self.items[-1].timestamp - self.items[0].timestamp + 1 / self.rate
        t0 = time.perf_counter()
        end = None if seconds is None else t0 + seconds
        k = 0
        try:
            while not self.stop.is_set() and (self.loop or k < n):
                now = time.perf_counter()
                if end is not None and now >= end:
                    break
                delay = t0 + k / self.rate - now
                if delay > 0:
                    await asyncio.sleep(delay)
                elif delay < -0.005:
                    self.late += 1
                    if k % 64 == 0:
                        await asyncio.sleep(0)
                self._frame(k, n, span, clean, socks)
                k += 1
            self._send(self.injector.flush(), socks)
        finally:
            for sock in socks:
                sock.close()
            self.duration = time.perf_counter() - t0
        return self

    def _frame(
        self, k: int, n: int, span: float, clean: FaultInjector, socks: list[socket.socket]
    ) -> None:
        item, rounds = self.items[k % n], k // n
        data = item.datagram
        number = item.frame.frame + rounds * n + self.offset
        if number != item.frame.frame:  # a new counter: rewrite the fr line only
            data = b"fr %d" % number + data[data.index(b"\r\n") :]
        if not self.loop and item.truth is not None:
            self.truth[number] = item.truth
        harmless = not self.loop and (k < self.clean_head or k >= n - self.clean_tail)
        if not self.loop and k == n - self.clean_tail:
            self._send(self.injector.flush(), socks)  # a held-back frame goes before the tail
        self.clean += harmless
        injector = clean if harmless else self.injector
        sends = injector.plan(data, item.timestamp + rounds * span)
        if [x.data for x in sends if not x.foreign] != [data]:
            self.faulty.add(number)
        self._send(sends, socks)
        self.sent_at[number] = time.perf_counter()
        if len(self.sent_at) > self.keep:
            self.sent_at.pop(number - self.keep, None)
        self.frames = k + 1

    def _send(self, sends: Iterable[Send], socks: list[socket.socket]) -> None:
        for s in sends:
            with contextlib.suppress(OSError):  # e.g. ICMP port unreachable while it restarts
                socks[s.foreign].sendto(s.data, self.target)
            if self.use_shadow:
                self.shadow.feed(s.data)
            self.foreign += s.foreign
            self.sent += not s.foreign


async def stream_forever(
    items: Sequence[ReplayItem], target: tuple[str, int], rate: float, stop: asyncio.Event
) -> int:
    """Send ``items`` round and round at ``rate`` Hz until ``stop``; returns datagrams sent."""
    streamer = Streamer(items, target, rate, stop=stop)
    await streamer.run()
    return streamer.sent


async def first_tracking_frame(ws_url: str, within: float = 20.0) -> tuple[float, dict[str, Any]]:
    """Connect (retrying) and wait for a frame whose subjects all track; returns the time
    (perf counter) it arrived and the message."""
    from websockets.asyncio.client import connect

    deadline = time.perf_counter() + within
    while time.perf_counter() < deadline:
        try:
            async with connect(ws_url, open_timeout=2, close_timeout=1) as ws:
                while time.perf_counter() < deadline:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 2))
                    subjects = msg.get("subjects") or []
                    if subjects and all(s["state"] == "tracking" for s in subjects):
                        return time.perf_counter(), msg
        except (OSError, TimeoutError):
            await asyncio.sleep(0.02)
        except Exception as exc:  # websockets' handshake errors while the server starts
            if type(exc).__module__.startswith("websockets"):
                await asyncio.sleep(0.02)
                continue
            raise
    raise TimeoutError("no tracking frame")
