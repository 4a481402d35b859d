"""Reliability and performance figures (issue 8): faults, fuzzing, clients, overload, restart.

    python -m bench reliability                   # full version (part of `make bench`)
    python -m bench.bench_reliability --quick     # shorter runs, same tables

Every live figure comes from a separate ``somtrack serve`` process on 127.0.0.1 (ephemeral
ports) driven by this process: a paced UDP sender through ``replay.faults.FaultInjector`` whose
datagrams also go through a shadow ``protocol.Receiver`` (what the service must count), and
WebSocket clients. Bad clients run in a child process of their own so that their cost does not
land on the good clients' latency measurement. Each table says what was tried, what was lost
(and whether every loss was counted) and the figures against the targets of issue 8.
"""

from __future__ import annotations

import argparse
import asyncio
import compileall
import contextlib
import json
import multiprocessing
import os
import socket
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.reliability_kit import (
    ROOT,
    Collector,
    Counts,
    Expected,
    Sampler,
    ServiceProcess,
    Streamer,
    abort,
    counted,
    crowded,
    expected_from_faults,
    first_tracking_frame,
    health,
    http_get,
    mismatches,
    percentile,
    raw_ws_handshake,
    recovery_frames,
    scored,
    scrape,
    settle,
    synth_items,
    table,
    track_offline,
)

QUICK = bool(os.environ.get("SOMTRACK_BENCH_QUICK"))
NOMINAL_HZ = 300.0
CLEAN = "loss=0.02,dup=0.02,reorder=0.02,burst=0.002:30,junk=0.02,pause=10:0.15,ratejump=7:3"
DIRTY = "truncate=0.02,corrupt=0.02,junk=0.02,loss=0.01,jitter_ms=2"
KINDS = ("loss", "burst", "paused", "divided", "dup", "reorder", "truncate", "corrupt", "junk")


def _scale(full: float, quick: float) -> float:
    return quick if QUICK else full


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x != x else f"{x:.{digits}f}"


def _ok(cond: bool) -> str:
    return "yes" if cond else "**NO**"


def _truth_of(items: Sequence[Any]) -> list[Any]:
    return [i.truth for i in items]


# -- 1. network faults -----------------------------------------------------------------------


async def faults_bench(log_dir: Path) -> str:
    seconds = _scale(30, 8)
    items = synth_items("walk", rate=NOMINAL_HZ, seed=21, count=int(NOMINAL_HZ * seconds))
    rows = []
    recovery_rows = []
    svc = ServiceProcess(log_path=log_dir / "faults.log")
    svc.start()
    try:
        await svc.wait_ready()
        await _warm(svc, items[:60])
        for name, spec in (("clean kinds", CLEAN), ("damaging kinds", DIRTY)):
            before = await scrape(svc.url)
            client = await Collector(svc.ws_url).start()
            streamer = Streamer(items, svc.udp, NOMINAL_HZ, faults=spec, seed=5)
            t0 = time.perf_counter()
            await streamer.run(seconds)
            counts = _minus(await settle(svc.url, before.received + streamer.sent), before)
            await client.stop()
            elapsed = time.perf_counter() - t0
            exp = Expected.from_receiver(streamer.shadow)
            diff = mismatches(exp, counts)
            inj = streamer.injector.stats if streamer.injector else {}
            injected = ", ".join(f"{k} {inj[k]}" for k in KINDS if inj.get(k))
            want = expected_from_faults(inj) if name == "clean kinds" else None
            uncounted = counts.received - (
                counts.invalid_total
                + counts.dropped.get("duplicate", 0)
                + counts.dropped.get("reordered", 0)
                + counts.accepted
            )
            faulty = streamer.faulty
            acc = scored(client.messages, _frame_truth(items, client.messages), faulty)
            rec = recovery_frames(acc, faulty)
            rows.append(
                [
                    name,
                    f"{streamer.frames} frames at {NOMINAL_HZ:g} Hz, {elapsed:.0f} s",
                    injected,
                    f"{counts.received} / {streamer.sent + streamer.foreign}",
                    f"{uncounted}",
                    _ok(not diff) + ("" if not diff else f" ({diff[0]})"),
                    _ok(_matches(want, counts)) if want else "n/a (shadow only)",
                    f"{_fmt(percentile(rec, 50), 0)} / {_fmt(percentile(rec, 95), 0)} / "
                    f"{max(rec) if rec else 'n/a'}",
                ]
            )
        stop_s = await _stop_detection(svc, items)
    finally:
        svc.stop()
    # deterministic label recovery per kind (no sockets, every frame tracked)
    walk = synth_items("walk", rate=120.0, seed=3, count=int(_scale(1800, 600)))
    for kind, spec in (
        ("loss", "loss=0.05"),
        ("burst of 6", "burst=0.02:6"),
        ("dup", "dup=0.05"),
        ("reorder", "reorder=0.05"),
        ("truncate", "truncate=0.05"),
        ("corrupt", "corrupt=0.05"),
        ("pause 0.2 s", "pause=2:0.2"),
        ("pause 1 s", "pause=2:1"),
    ):
        acc, faulty = track_offline(walk, spec, seed=3)
        rec = recovery_frames(acc, faulty)
        within = sum(r <= 3 for r in rec)
        recovery_rows.append(
            [
                kind,
                len(rec),
                f"{within} ({100 * within / max(len(rec), 1):.0f} %)",
                max(rec) if rec else "n/a",
                _ok(bool(rec) and max(rec) <= 3),
            ]
        )
    out = [
        "## Network faults (live service, 300 Hz synth:walk, fault injector of replay)\n",
        table(
            [
                "faults",
                "tried",
                "injected",
                "received / sent",
                "uncounted",
                "/metrics == shadow receiver",
                "/metrics == injected",
                "label recovery p50/p95/max (frames)",
            ],
            rows,
        ),
        "",
        f"/healthz reported the stopped source {stop_s:.3f} s after its last datagram "
        f"(target <= 1 s; {_ok(stop_s <= 1.0)}).",
        "",
        "### Label recovery after each fault, deterministic (every frame tracked, target <= 3)\n",
        table(["fault", "faults", "recovered <= 3 frames", "worst", "meets target"], recovery_rows),
    ]
    return "\n".join(out)


def _minus(a: Counts, b: Counts) -> Counts:
    def sub(x: dict[str, int], y: dict[str, int]) -> dict[str, int]:
        return {k: x.get(k, 0) - y.get(k, 0) for k in set(x) | set(y) if x.get(k, 0) - y.get(k, 0)}

    return Counts(
        received=a.received - b.received,
        invalid=sub(a.invalid, b.invalid),
        dropped=sub(a.dropped, b.dropped),
        published=a.published - b.published,
        ws_dropped=sub(a.ws_dropped, b.ws_dropped),
        lines_invalid=sub(a.lines_invalid, b.lines_invalid),
        latency_count=a.latency_count - b.latency_count,
    )


def _matches(want: dict[str, int] | None, c: Counts) -> bool:
    return want is None or counted(c) == want


def _frame_truth(items: Sequence[Any], messages: Sequence[dict[str, Any]]) -> dict[int, Any]:
    n = len(items)
    return {int(m["frame"]): items[(int(m["frame"]) - 1) % n].truth for m in messages}


async def _warm(svc: ServiceProcess, _items: Sequence[Any] = ()) -> None:
    """A few clean frames so the tracker's JIT parts are compiled before anything is measured;
    their counters are far ahead, so the measured stream starts as a counter reset (not inside
    the reorder window)."""
    items = synth_items("walk", rate=60.0, seed=77, count=3600)
    streamer = Streamer(items, svc.udp, 60.0, offset=10_000_000)
    task = asyncio.create_task(streamer.run(60.0))
    try:
        await first_tracking_frame(svc.ws_url, within=60.0)
        await asyncio.sleep(1.0)  # the tracking path compiles on its first frames too
    finally:
        streamer.stop.set()
        await task


async def _stop_detection(svc: ServiceProcess, items: Sequence[Any]) -> float:
    streamer = Streamer(items, svc.udp, NOMINAL_HZ, keep=10)
    await streamer.run(1.0)
    last = max(streamer.sent_at.values())
    while time.perf_counter() - last < 5:
        doc = await health(svc.url)
        if doc["status"] != "ok":
            return time.perf_counter() - last
        await asyncio.sleep(0.005)
    return float("nan")


# -- 2. fuzzing ----------------------------------------------------------------------------


async def live_fuzz(log_dir: Path, n: int, *, flood: bool = False) -> list[Any]:
    """``n`` mutated datagrams into a live service. Paced at ~1 kHz (a DTrack rate): /metrics
    must equal a shadow receiver exactly. ``flood``: as fast as the socket buffer allows, so
    that the service is behind and skims (counted ``backlog``, unparsed): then every datagram
    must still be counted exactly once, in some bucket."""
    import numpy as np

    from bench.fuzz_campaign import mutate, real_datagrams
    from protocol import Receiver

    corpus = real_datagrams(per_scenario=20)
    rng = np.random.default_rng(99)
    shadow = Receiver()
    svc = ServiceProcess(log_path=log_dir / ("fuzz-flood.log" if flood else "fuzz.log"))
    svc.start()
    burst, pause = (100, 0.002) if flood else (5, 0.005)
    try:
        await svc.wait_ready()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.perf_counter()
        for k in range(n):
            data = mutate(corpus[k % len(corpus)], rng, corpus)
            sock.sendto(data, svc.udp)
            shadow.feed(data)
            if k % burst == burst - 1:
                await asyncio.sleep(pause)
        sock.close()
        counts = await settle(svc.url, n, within=30)
        dt = time.perf_counter() - t0
        alive = (await health(svc.url))["_status"] == 200
    finally:
        code = svc.stop()
    skimmed = counts.dropped.get("backlog", 0)
    if flood:
        diff = [] if counts.received == counts.accounted == n else [
            f"received {counts.received}, accounted {counts.accounted} of {n}"
        ]  # fmt: skip
    else:
        diff = mismatches(Expected.from_receiver(shadow), counts)
    return [
        "live UDP, flood (service behind)" if flood else "live UDP, ~1 kHz (mutated datagrams)",
        f"{n} datagrams in {dt:.0f} s ({n / dt:,.0f}/s)",
        f"{counts.invalid_total} rejected (shadow {sum(shadow.stats.rejected.values())}), "
        f"{skimmed} skimmed unparsed (`backlog`)",
        f"{counts.dropped.get('tracker_error', 0)} tracker errors",
        _ok(not diff and alive and code == 0) + ("" if not diff else f" {diff[0]}"),
    ]


def fuzz_bench(log_dir: Path) -> str:
    from bench.fuzz_campaign import campaign

    n = int(_scale(1_000_000, 100_000))
    t0 = time.perf_counter()
    out = campaign(n, workers=2, seed=1, tracker_every=100)
    dt = time.perf_counter() - t0
    rows = [
        [
            "parser + receiver + formatter (+ tracker on every 100th frame)",
            f"{out.inputs:,} inputs in {dt:.0f} s ({out.inputs / dt:,.0f}/s), 2 processes",
            f"{out.accepted:,} strict frames, {sum(out.rejected.values()):,} ProtocolError, "
            f"{out.lenient_frames:,} lenient frames, {out.tracked} tracked",
            f"{len(out.failures)} crashes / contract breaks",
            _ok(not out.failures and out.inputs >= 1_000_000) if not QUICK else "quick run",
        ]
    ]
    rows.append(asyncio.run(live_fuzz(log_dir, int(_scale(50_000, 10_000)))))
    rows.append(asyncio.run(live_fuzz(log_dir, int(_scale(50_000, 10_000)), flood=True)))
    return "\n".join(
        [
            "## Fuzzing (mutated real datagrams + random bytes)\n",
            table(["target", "tried", "outcome", "failures", "meets target"], rows),
            "",
            "Long campaign alone: `python -m bench.fuzz_campaign --inputs 1000000`.",
        ]
    )


# -- 3. clients ----------------------------------------------------------------------------


def bad_clients_main(port: int, seconds: float, crowd: int, result: Any) -> None:
    """Child process: stalled, slow, resetting, malformed and oversized clients plus a crowd
    of idle connections, for ``seconds``. Puts a summary dict into ``result``.

    Runs at nice 10: on a 2-core machine the bad clients' own CPU would otherwise be measured
    as the service's failure to isolate them; the service still does all the work they ask of
    it (handshakes, error replies, sends).
    """
    os.nice(10)
    asyncio.run(_bad_clients(port, seconds, crowd, result))


async def _bad_clients(port: int, seconds: float, crowd: int, result: Any) -> None:
    from websockets.asyncio.client import connect

    url = f"ws://127.0.0.1:{port}/ws"
    summary = {"stalled": 0, "crowd": 0, "resets": 0, "errors": 0, "oversized_closed": 0}
    socks = []
    for _ in range(8):
        socks.append(await asyncio.to_thread(raw_ws_handshake, port, rcvbuf=4096))
        summary["stalled"] += 1
    for _ in range(crowd):
        with contextlib.suppress(OSError, ConnectionError):
            socks.append(await asyncio.to_thread(raw_ws_handshake, port))
            summary["crowd"] += 1
    result.put("ready")
    stop = time.perf_counter() + seconds

    async def slow() -> None:
        async with connect(url, max_queue=2) as ws:
            while time.perf_counter() < stop:
                await ws.recv()
                await asyncio.sleep(0.2)

    async def churn() -> None:
        while time.perf_counter() < stop:
            with contextlib.suppress(OSError, ConnectionError):
                abort(await asyncio.to_thread(raw_ws_handshake, port))
                summary["resets"] += 1
            await asyncio.sleep(0.01)

    async def malformed() -> None:
        async with connect(url) as ws:
            while time.perf_counter() < stop:
                await ws.send("{not json")
                for _ in range(1000):
                    msg = json.loads(await ws.recv())
                    if msg["type"] == "error":
                        summary["errors"] += 1
                        break
                await asyncio.sleep(0.05)

    async def oversized() -> None:
        while time.perf_counter() < stop:
            try:
                async with connect(url) as ws:
                    await ws.send("x" * 100_000)
                    while True:
                        await ws.recv()
            except Exception as exc:
                if getattr(getattr(exc, "rcvd", None), "code", None) == 1009:
                    summary["oversized_closed"] += 1
            await asyncio.sleep(0.1)

    tasks = [slow(), slow(), slow(), churn(), churn(), malformed(), oversized()]
    await asyncio.gather(*tasks, return_exceptions=True)
    for s in socks:
        abort(s)
    result.put(summary)


async def clients_bench(log_dir: Path) -> str:
    seconds = _scale(15, 6)
    items = synth_items("walk", rate=NOMINAL_HZ, seed=31, count=int(NOMINAL_HZ * 20))
    svc = ServiceProcess(log_path=log_dir / "clients.log", args=["--max-clients", "256"])
    svc.start()
    rows = []
    try:
        await svc.wait_ready()
        await _warm(svc, items[:60])
        streamer = Streamer(items, svc.udp, NOMINAL_HZ)
        sending = asyncio.create_task(streamer.run())
        phases: list[dict[str, Any]] = []
        for phase, crowd in (
            ("good clients only", None),
            ("with misbehaving clients", 0),
            ("with misbehaving clients + 200 idle connections", 200),
        ):
            goods = [await Collector(svc.ws_url, keep=False).start() for _ in range(3)]
            child = None
            queue: Any = None
            if crowd is not None:
                ctx = multiprocessing.get_context("spawn")
                queue = ctx.Queue()
                child = ctx.Process(
                    target=bad_clients_main, args=(svc.http_port, seconds, crowd, queue)
                )
                child.start()
                assert queue.get(timeout=180) == "ready"
            for c in goods:  # measure from here on
                c.frames.clear()
                c.arrival.clear()
                c.latencies_ms.clear()
            before = await scrape(svc.url)
            sampler = Sampler(svc.pid, period=0.2).start()
            await asyncio.sleep(seconds)
            await sampler.stop()
            after = await scrape(svc.url)
            summary = queue.get(timeout=60) if queue is not None else {}
            if child is not None:
                child.join(30)
            e2e = []
            service_lat = []
            got = 0
            for c in goods:
                await c.stop()
                for f, arr, lat in zip(c.frames, c.arrival, c.latencies_ms, strict=True):
                    if f in streamer.sent_at:
                        e2e.append((arr - streamer.sent_at[f]) * 1000)
                    service_lat.append(lat)
                got += len(c.frames)
            published = after.published - before.published
            phases.append(
                {
                    "phase": phase,
                    "e2e": e2e,
                    "lat": service_lat,
                    "got": got / len(goods),
                    "published": published,
                    "rss": sampler.rss,
                    "summary": summary,
                }
            )
        streamer.stop.set()
        await sending
    finally:
        svc.stop()
    base = phases[0]
    for p in phases:
        s = p["summary"]
        tried = (
            "3 good clients"
            if not s
            else f"3 good + {s['stalled']} never-read, 3 slow (5/s), "
            + (f"{s['crowd']} idle connections (never read), " if s["crowd"] else "")
            + f"{s['resets']} TCP resets, {s['errors']} malformed (all answered "
            f"`error`), {s['oversized_closed']} oversized (closed 1009)"
        )
        p99 = percentile(p["e2e"], 99)
        rows.append(
            [
                p["phase"],
                tried,
                f"{p['got'] / max(p['published'], 1) * 100:.1f} %",
                f"{_fmt(percentile(p['lat'], 50))} / {_fmt(percentile(p['lat'], 99))}",
                f"{_fmt(percentile(p['e2e'], 50))} / {_fmt(p99)}",
                f"{max(p['rss']) / 1e6:.0f}",
                "baseline"
                if p is base
                else _ok(
                    p99 <= max(2 * percentile(base["e2e"], 99), percentile(base["e2e"], 99) + 2)
                ),
            ]
        )
    return "\n".join(
        [
            f"## Clients (live service, {NOMINAL_HZ:g} Hz, {seconds:g} s per phase, one run)\n",
            table(
                [
                    "phase",
                    "clients",
                    "good clients got (of published)",
                    "service latency p50/p99 (ms)",
                    "end-to-end p50/p99 (ms)",
                    "service RSS max (MB)",
                    "p99 unchanged",
                ],
                rows,
            ),
            "",
            "End-to-end: UDP send -> the good client's receipt, same clock. 'Unchanged' means "
            "p99 within 2x or +2 ms of the baseline. The bad clients run in a child process at "
            "nice 10.",
        ]
    )


# -- 4. overload ---------------------------------------------------------------------------


async def overload_bench(log_dir: Path) -> str:
    seconds = _scale(15, 5)
    walk = synth_items("walk", rate=NOMINAL_HZ, seed=41, count=int(NOMINAL_HZ * 10))
    heavy = crowded(walk[: int(NOMINAL_HZ * 4)], extra=162)
    rows = []
    svc = ServiceProcess(log_path=log_dir / "overload.log")
    svc.start()
    try:
        await svc.wait_ready()
        await _warm(svc, walk[:60])
        for name, items, rate in (
            ("nominal: 300 Hz, 18 markers", walk, NOMINAL_HZ),
            ("10x rate: 3000 Hz, 18 markers", walk, 10 * NOMINAL_HZ),
            ("10x rate and 10x markers: 3000 Hz, 180 markers", heavy, 10 * NOMINAL_HZ),
        ):
            client = await Collector(svc.ws_url, keep=False).start()
            before = await settle(svc.url, 0)
            sampler = Sampler(svc.pid, period=0.2).start()
            streamer = Streamer(items, svc.udp, rate, use_shadow=False)
            await streamer.run(seconds)
            counts = _minus(await settle(svc.url, before.received + streamer.sent), before)
            await sampler.stop()
            await asyncio.sleep(0.3)
            await client.stop()
            e2e = [
                (a - streamer.sent_at[f]) * 1000
                for f, a in zip(client.frames, client.arrival, strict=True)
                if f in streamer.sent_at
            ]
            lost = counts.received - counts.accepted
            kernel = streamer.sent - counts.received
            missed = counts.dropped.get("missed", 0)
            third = max(len(sampler.rss) // 3, 1)
            growth = (max(sampler.rss[-third:]) - max(sampler.rss[:third])) / 1e6
            p99 = percentile(e2e, 99)
            rows.append(
                [
                    name,
                    f"{streamer.sent} datagrams, {streamer.sent / seconds:,.0f}/s offered",
                    f"{counts.received} ({kernel} dropped by the kernel, {missed} counted missed)",
                    f"{counts.published} published, {counts.dropped.get('stale', 0)} stale, "
                    f"{counts.dropped.get('backlog', 0)} skipped unparsed (backlog)",
                    f"{lost}",
                    f"{_fmt(percentile(client.latencies_ms, 50))} / "
                    f"{_fmt(percentile(client.latencies_ms, 99))} / "
                    f"{_fmt(max(client.latencies_ms, default=float('nan')))}",
                    f"{_fmt(percentile(e2e, 50))} / {_fmt(p99)}",
                    f"{max(sampler.rss) / 1e6:.0f} ({growth:+.1f})",
                    _ok(p99 <= 100 and growth <= 5 and lost == 0 and missed >= kernel),
                ]
            )
    finally:
        svc.stop()
    return "\n".join(
        [
            f"## Overload (live service, {seconds:g} s each, latest wins)\n",
            table(
                [
                    "load",
                    "tried",
                    "received by the service",
                    "tracked",
                    "received but uncounted",
                    "service latency p50/p99/max (ms)",
                    "end-to-end p50/p99 (ms)",
                    "RSS max MB (growth, last vs first third)",
                    "bounded (e2e p99 <= 100 ms, RSS +5 MB, all counted)",
                ],
                rows,
            ),
            "",
            "Service latency is `latency_ms` (from the kernel's arrival stamp of the datagram); "
            "end-to-end is UDP send -> client receipt. Both include the time a datagram waits in "
            "the kernel's receive buffer (`rcvbuf`, 4 MiB) while the loop is busy; when it waited "
            "over 50 ms the service is behind and skims to the newest datagram (`backlog`).",
        ]
    )


# -- 6. restart ----------------------------------------------------------------------------


async def restart_bench(log_dir: Path) -> str:
    cycles = int(_scale(5, 2))
    # as installed (pip, the Docker image, `make venv`): byte-compiled. A checkout edited since,
    # with PYTHONDONTWRITEBYTECODE set, would compile ~50 modules on every start instead.
    for package in ("protocol", "replay", "service"):
        compileall.compile_dir(ROOT / package, quiet=1)
    items = synth_items("walk", rate=NOMINAL_HZ, seed=51, count=int(NOMINAL_HZ * 10))
    first = ServiceProcess(log_path=log_dir / "restart-0.log")
    first.start()
    await first.wait_ready()
    streamer = Streamer(items, first.udp, NOMINAL_HZ)
    sending = asyncio.create_task(streamer.run())
    await first_tracking_frame(first.ws_url)
    rows = []
    times: list[float] = []
    current = first
    try:
        for k in range(cycles):
            await asyncio.sleep(1.0)
            current.kill9()
            current.stop()
            current = ServiceProcess(
                udp_port=first.udp_port,
                http_port=first.http_port,
                log_path=log_dir / f"restart-{k + 1}.log",
            )
            t0 = current.start()
            ready = await current.wait_ready()
            tracking, _ = await first_tracking_frame(current.ws_url)
            times.append(tracking - t0)
            rows.append(
                [k + 1, f"{ready - t0:.2f}", f"{tracking - t0:.2f}", f"{tracking - ready:.2f}"]
            )
    finally:
        streamer.stop.set()
        await sending
        current.stop()
    worst = max(times)
    return "\n".join(
        [
            f"## Restart (kill -9 during a {NOMINAL_HZ:g} Hz replay, same ports)\n",
            table(
                [
                    "cycle",
                    "spawn -> /healthz (s)",
                    "spawn -> tracking frame (s)",
                    "healthz -> tracking (s)",
                ],
                rows,
            ),
            "",
            f"Worst spawn -> tracking {worst:.2f} s (target 1 s: {_ok(worst <= 1.0)}).",
        ]
    )


def main(argv: list[str] | None = None) -> None:
    global QUICK
    parser = argparse.ArgumentParser(prog="python -m bench.bench_reliability")
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    parser.add_argument(
        "--only", nargs="*", default=None, help="faults fuzz clients overload restart"
    )
    args = parser.parse_args(argv if argv is not None else [])
    QUICK = QUICK or args.quick
    log_dir = Path(tempfile.mkdtemp(prefix="somtrack-reliability-"))
    parts = {
        "faults": lambda: asyncio.run(faults_bench(log_dir)),
        "fuzz": lambda: fuzz_bench(log_dir),
        "clients": lambda: asyncio.run(clients_bench(log_dir)),
        "overload": lambda: asyncio.run(overload_bench(log_dir)),
        "restart": lambda: asyncio.run(restart_bench(log_dir)),
    }
    print(f"# Reliability{' (quick)' if QUICK else ''}\n")
    for name in args.only or list(parts):
        t0 = time.perf_counter()
        print(parts[name](), flush=True)
        print(f"\n({name}: {time.perf_counter() - t0:.0f} s; service logs in {log_dir})\n")
    _ = http_get  # re-exported for interactive use


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
