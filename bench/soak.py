"""Soak: a long run at 300 Hz with faults and 20 clients (``make soak``; not in CI).

    python -m bench.soak --minutes 60            # the issue's target run
    python -m bench.soak --minutes 4 --rate 300  # a short one

One ``somtrack serve`` subprocess; this process streams ``synth:walk`` through the replay fault
injector (loss, duplication, reordering, bursts, pauses and junk from a second socket) and a
shadow receiver, and runs 20 WebSocket clients (10 full rate, 10 subscribed to a few joints at
30 Hz). Every minute it samples the service's RSS, /metrics and the clients' latencies.

Pass criteria (issue 8): RSS growth <= 5 MB (max of the last window vs the end of the first),
no error except the injected ones (the service's error log is empty and /metrics equals the
shadow receiver's counters exactly), p99 latency of the last window within 1.5x (or +1 ms) of
the first. The windows are 10 minutes, or a third of the run when it is shorter than 30 min.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from bench.reliability_kit import (
    Expected,
    ServiceProcess,
    Streamer,
    first_tracking_frame,
    mismatches,
    percentile,
    scrape,
    settle,
    synth_items,
    table,
)

FAULTS = "loss=0.005,dup=0.005,reorder=0.005,burst=0.0005:20,junk=0.005,pause=120:0.5"
_FRAME = re.compile(rb'"frame":(\d+)')
_LATENCY = re.compile(rb'"latency_ms":([0-9.]+)')


@dataclass
class SoakClient:
    """A WebSocket client that keeps per-minute latency samples, not messages."""

    url: str
    streamer: Streamer
    minute: list[int]
    service_ms: dict[int, list[float]] = field(default_factory=dict)
    e2e_ms: dict[int, list[float]] = field(default_factory=dict)
    frames: int = 0
    errors: int = 0
    disconnects: int = 0

    async def run(self, stop: asyncio.Event) -> None:
        from websockets.asyncio.client import connect

        while not stop.is_set():
            try:
                async with connect(self.url, max_queue=64, close_timeout=1) as ws:
                    await ws.recv()  # hello
                    while not stop.is_set():
                        data = await ws.recv(decode=False)
                        self._take(data)
            except Exception:
                if stop.is_set():
                    return
                self.disconnects += 1
                await asyncio.sleep(0.5)

    def _take(self, data: bytes) -> None:
        now = time.perf_counter()
        m = _LATENCY.search(data)
        f = _FRAME.search(data)
        if m is None or f is None:
            self.errors += 1
            return
        self.frames += 1
        minute = self.minute[0]
        self.service_ms.setdefault(minute, []).append(float(m.group(1)))
        sent = self.streamer.sent_at.get(int(f.group(1)))
        if sent is not None:
            self.e2e_ms.setdefault(minute, []).append((now - sent) * 1000)


def warm_kernel_cache(seconds: float = 3.0) -> float:
    """Run the default tracker offline over every synthetic scenario (occlusions, ghosts,
    crowds...), so that numba's on-disk cache holds the rarely used code paths too, as it does
    on a machine that has been tracking for a while. A path first used mid-soak is otherwise
    compiled then, and LLVM's memory shows as an RSS step (bug 8). Returns the time it took."""
    from replay.synth import SCENARIOS
    from service.messages import frame_to_input
    from service.tracking.factory import default_kind, make_tracker
    from service.tracking.skeleton import load_skeleton

    t0 = time.perf_counter()
    skeleton = load_skeleton("paper-19")
    for n, name in enumerate(sorted(SCENARIOS)):
        tracker = make_tracker(default_kind(), skeleton, rate_hz=60.0)
        for item in synth_items(name, rate=60.0, seed=70 + n, count=int(60 * seconds)):
            tracker.update(frame_to_input(item.frame))
    return time.perf_counter() - t0


def compiled_since(wall: float) -> list[tuple[float, str]]:
    """(minutes after ``wall``, kernel) for each numba cache index written since ``wall``."""
    from service.jit_cache import configure

    root = Path(configure() or Path(__file__).resolve().parent.parent / "service")
    out = []
    for index in root.rglob("*.nbi"):
        mtime = index.stat().st_mtime
        if mtime >= wall:
            out.append(((mtime - wall) / 60, index.name.split("-")[0]))
    return sorted(out)


async def soak(minutes: float, rate: float, clients: int, log_dir: Path, warm: bool = True) -> int:
    if warm:
        print(f"soak: numba cache warmed in {warm_kernel_cache():.1f} s", flush=True)
    items = synth_items("walk", rate=rate, seed=61, count=int(rate * 60))
    log_path = log_dir / "soak-service.log"
    svc = ServiceProcess(args=["--log-level", "warning"], log_path=log_path)
    svc.start()
    stop = asyncio.Event()
    minute = [0]
    rows = []
    try:
        await svc.wait_ready()
        streamer = Streamer(items, svc.udp, rate, faults=FAULTS, seed=3, keep=int(rate * 30))
        sending = asyncio.create_task(streamer.run())
        await first_tracking_frame(svc.ws_url, within=60)
        started = time.time()
        urls = [svc.ws_url] * (clients // 2) + [
            svc.ws_url + "?max_rate_hz=30&joints=head,l_hand,r_hand&unlabeled=0"
        ] * (clients - clients // 2)
        soakers = [SoakClient(u, streamer, minute) for u in urls]
        tasks = [asyncio.create_task(c.run(stop)) for c in soakers]
        rss: dict[int, list[int]] = {}
        t0 = time.perf_counter()
        total = minutes * 60
        while time.perf_counter() - t0 < total:
            await asyncio.sleep(min(5.0, total - (time.perf_counter() - t0)))
            m = int((time.perf_counter() - t0) // 60)
            rss.setdefault(minute[0], []).append(svc.rss())
            if m != minute[0]:
                rows.append(_row(minute[0], soakers, rss, await scrape(svc.url)))
                print(table(_HEADER, rows[-1:]).split("\n")[-1], flush=True)
                minute[0] = m
        if len(rss.get(minute[0], [])) >= 6:  # the last minute, unless it is a stub
            rows.append(_row(minute[0], soakers, rss, await scrape(svc.url)))
        streamer.stop.set()
        await sending
        counts = await settle(svc.url, streamer.sent + streamer.foreign, within=30)
        stop.set()
        for task in tasks:  # they wait in recv() for frames that no longer come
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    finally:
        stop.set()
        code = svc.stop()
    diff = mismatches(Expected.from_receiver(streamer.shadow), counts)
    errors = [
        line
        for line in log_path.read_text(errors="replace").splitlines()
        if "level=error" in line or "Traceback" in line
    ]
    code = _report(minutes, rate, clients, rows, rss, soakers, streamer, counts, diff, errors, code)
    compiled = compiled_since(started)
    print(
        f"\nnumba kernels compiled during the soak (cache files written): {len(compiled)}"
        + "".join(f"\n  minute {m:.1f}: {name}" for m, name in compiled)
    )
    return code


_HEADER = ["minute", "frames to clients", "service p50/p99 ms", "end-to-end p99 ms", "RSS MB"]


def _row(
    minute: int,
    soakers: list[SoakClient],
    rss: dict[int, list[int]],
    counts: object,
) -> list[object]:
    svc_ms = [x for c in soakers for x in c.service_ms.get(minute, [])]
    e2e = [x for c in soakers for x in c.e2e_ms.get(minute, [])]
    return [
        minute,
        len(svc_ms),
        f"{percentile(svc_ms, 50):.2f} / {percentile(svc_ms, 99):.2f}",
        f"{percentile(e2e, 99):.2f}",
        f"{max(rss.get(minute, [0])) / 1e6:.1f}",
    ]


def _report(
    minutes: float,
    rate: float,
    clients: int,
    rows: list[list[object]],
    rss: dict[int, list[int]],
    soakers: list[SoakClient],
    streamer: Streamer,
    counts: object,
    diff: list[str],
    errors: list[str],
    code: int | None,
) -> int:
    n = len(rows)
    window = max(1, min(10, n // 3))
    first, last = list(range(window)), list(range(n - window, n))

    def p99(mins: list[int], attr: str) -> float:
        return percentile(
            [x for c in soakers for m in mins for x in getattr(c, attr).get(m, [])], 99
        )

    growth = (max(max(rss.get(m, [0])) for m in last) - max(rss.get(first[-1], [0]))) / 1e6
    p_first, p_last = p99(first, "service_ms"), p99(last, "service_ms")
    e_first, e_last = p99(first, "e2e_ms"), p99(last, "e2e_ms")
    stable = p_last <= max(1.5 * p_first, p_first + 1.0)
    inj = streamer.injector.stats if streamer.injector else {}
    verdicts = [
        ["RSS growth (last window max - first window end)", f"{growth:+.1f} MB", "<= 5 MB",
         "yes" if growth <= 5 else "**NO**"],
        ["p99 service latency, first vs last window", f"{p_first:.2f} -> {p_last:.2f} ms",
         "stable (<= 1.5x or +1 ms)", "yes" if stable else "**NO**"],
        ["p99 end-to-end latency, first vs last window", f"{e_first:.2f} -> {e_last:.2f} ms",
         "(reported)", ""],
        ["/metrics vs shadow receiver (every datagram counted)", "exact" if not diff else diff[0],
         "exact", "yes" if not diff else "**NO**"],
        ["service error log lines", str(len(errors)), "0", "yes" if not errors else "**NO**"],
        ["client disconnects", str(sum(c.disconnects for c in soakers)), "0",
         "yes" if not sum(c.disconnects for c in soakers) else "**NO**"],
        ["service exit on SIGTERM", str(code), "0", "yes" if code == 0 else "**NO**"],
    ]  # fmt: skip
    print(f"\n## Soak: {minutes:g} min at {rate:g} Hz, {clients} clients, faults {FAULTS}\n")
    print(
        f"Sent {streamer.sent} datagrams + {streamer.foreign} junk; injected "
        + ", ".join(f"{k} {v}" for k, v in sorted(inj.items()) if k not in ("frames", "sent"))
        + f"; windows of {window} min.\n"
    )
    print(table(_HEADER, rows))
    print()
    print(table(["check", "measured", "target", "ok"], verdicts))
    for line in errors[:5]:
        print("  error:", line[:300])
    return 0 if all(v[3] in ("yes", "") for v in verdicts) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=300.0)
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument(
        "--cold",
        action="store_true",
        help="do not warm numba's cache first (rare tracker paths then compile mid-soak)",
    )
    args = parser.parse_args(argv)
    log_dir = Path(tempfile.mkdtemp(prefix="somtrack-soak-"))
    print(f"soak: logs in {log_dir}", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        return asyncio.run(soak(args.minutes, args.rate, args.clients, log_dir, not args.cold))
    return 130


if __name__ == "__main__":
    sys.exit(main())
