"""``somtrack replay`` and ``somtrack convert``: the controller emulator and C3D conversion.

somtrack replay synth:walk --to 127.0.0.1:5000
somtrack replay --list
somtrack replay take.dtrack --loop --faults loss=0.05,jitter_ms=1
somtrack convert capture.c3d capture.dtrack --truth capture.truth.jsonl --rate 60
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import socket
import sys
from typing import TYPE_CHECKING, Any

from replay.faults import FaultSpec, FaultSpecError, parse_faults
from service.cli import UsageError

if TYPE_CHECKING:  # the sources (numpy, ezc3d) load when a command runs: `somtrack --help` is quick
    from replay.sources import Source

REPLAY_HELP = """\
Emulate an ART DTrack controller: stream SOURCE as DTrack UDP datagrams (one per frame) and
answer the DTrack2 TCP command channel (tracking start/stop, get/set, getmsg), the DTrack1 UDP
commands and the SDK's firewall hello on the sender port.

SOURCE is a .dtrack recording (paced by its ts/ts2 lines, or --rate), a .c3d file (labeled
markers become unlabeled DTrack markers + the head 6DOF body, see --map) or synth:SCENARIO, a
synthetic subject with ground truth (--list names them).
"""

FAULTS_HELP = (
    "inject faults, comma-separated KIND=VALUE: loss, dup, reorder, truncate, corrupt, junk "
    "(probabilities per frame), jitter_ms=MS, burst=P:FRAMES, pause=EVERY_S:SECONDS, "
    "ratejump=EVERY_S:N (every other period only each N-th frame); e.g. "
    "loss=0.1,dup=0.02,jitter_ms=2. Counts are printed at the end"
)


def register(subparsers: Any) -> None:
    """Add ``replay`` and ``convert`` to the ``somtrack`` argument parser."""
    p = subparsers.add_parser(
        "replay",
        help="emulate a DTrack controller: recordings, C3D files, synthetic subjects, faults",
        description=REPLAY_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "source", nargs="?", metavar="SOURCE", help="FILE.dtrack, FILE.c3d or synth:SCENARIO"
    )
    p.add_argument("--list", action="store_true", help="list the synthetic scenarios and exit")
    p.add_argument(
        "--to",
        default="127.0.0.1:5000",
        metavar="HOST:PORT",
        help="where output channel ch01 sends (default 127.0.0.1:5000; 224-239.x.x.x = multicast)",
    )
    p.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="frame rate (synth default 60; files: their own, resampled for C3D)",
    )
    p.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="playback speed factor (default 1)"
    )
    p.add_argument(
        "--loop",
        action="store_true",
        help="repeat files forever; frame counters and timestamps keep increasing",
    )
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds of source time"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed for synthetic subjects, placement, ids and faults (default 0)",
    )
    p.add_argument(
        "--place",
        choices=["random"],
        help="random heading and position in the 2.8 x 3.8 m volume (synth, C3D)",
    )
    p.add_argument(
        "--map",
        metavar="FILE",
        help="C3D marker map: a TOML file or vicon/numediart (default: picked from the labels)",
    )
    p.add_argument(
        "--truth",
        metavar="FILE",
        help="write the ground-truth sidecar (.truth.jsonl) of every frame",
    )
    p.add_argument("--faults", metavar="SPEC", help=FAULTS_HELP)
    p.add_argument(
        "--command-port",
        type=int,
        default=50105,
        metavar="P",
        help="DTrack2 TCP command port (default 50105; 0 = any free port, printed)",
    )
    p.add_argument(
        "--sender-port",
        type=int,
        default=50107,
        metavar="P",
        help="UDP port data leaves from; takes the firewall hello and DTrack1 commands "
        "(default 50107; 0 = any)",
    )
    p.add_argument(
        "--listen",
        default="127.0.0.1",
        metavar="HOST",
        help="interface for the command and sender ports (default 127.0.0.1; 0.0.0.0 = all)",
    )
    p.add_argument("--ttl", type=int, default=1, metavar="N", help="multicast TTL (default 1)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run with real-time scheduling (SCHED_FIFO; needs root or CAP_SYS_NICE), for "
        "sub-0.1 ms pacing on a busy machine",
    )
    p.add_argument(
        "--autostart",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="start tracking at once (default); --no-autostart waits for 'dtrack2 tracking start'",
    )
    p.set_defaults(func=run_replay)

    c = subparsers.add_parser(
        "convert",
        help="convert a C3D file (or synth:SCENARIO) to a .dtrack recording + truth sidecar",
        description=(
            "Write IN as a DTrack recording: shuffled, unlabeled 3d markers with DTrack-style ids "
            "and the head 6DOF body, plus (with --truth) the ground-truth sidecar."
        ),
    )
    c.add_argument("input", metavar="IN", help="FILE.c3d, or synth:SCENARIO (with --duration)")
    c.add_argument("output", metavar="OUT.dtrack", help="the recording to write")
    c.add_argument(
        "--truth", metavar="FILE", help="ground-truth sidecar to write (OUT.truth.jsonl)"
    )
    c.add_argument(
        "--map",
        metavar="FILE",
        help="marker map (TOML or vicon/numediart); default: picked from the labels",
    )
    c.add_argument(
        "--rate", type=float, metavar="HZ", help="resample to HZ (e.g. 60); default the file's rate"
    )
    c.add_argument(
        "--place", choices=["random"], help="random heading and position in the 2.8 x 3.8 m volume"
    )
    c.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed for placement and id order (default 0)",
    )
    c.add_argument(
        "--duration", type=float, metavar="S", help="only the first S seconds (required for synth:)"
    )
    c.set_defaults(func=run_convert)


def parse_address(text: str, what: str = "--to") -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` too) -> (host, port). Raises UsageError."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"{what} must be HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


def _open(spec: str, args: argparse.Namespace, *, loop: bool) -> Source:
    """``spec`` opened with the shared source options of ``args``. Raises UsageError."""
    from replay.sources import SourceError, open_source

    if args.rate is not None and not args.rate > 0:
        raise UsageError(f"--rate must be > 0 Hz, got {args.rate:g}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration:g}")
    try:
        return open_source(
            spec,
            rate=args.rate,
            seed=args.seed,
            loop=loop,
            place=args.place,
            duration=args.duration,
            map_path=args.map,
        )
    except SourceError as exc:
        raise UsageError(str(exc)) from None


def list_scenarios() -> str:
    from replay.synth import SCENARIOS

    width = max(map(len, SCENARIOS))
    return "\n".join(f"synth:{name:<{width}}  {text}" for name, text in SCENARIOS.items())


def raise_priority() -> str:
    """Put this process on real-time scheduling (SCHED_FIFO 10), else nice -10.

    Returns what was done, for the start-up line. The pacer's short spin yields to the event
    loop but never blocks, so at 300 Hz it takes about a third of one core at this priority.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "real-time scheduling (SCHED_FIFO 10)"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-10)
        return "nice -10 (no permission for SCHED_FIFO)"
    except OSError:
        return "normal priority (no permission to raise it)"


def run_replay(args: argparse.Namespace) -> int:
    """``somtrack replay``: run the emulator until the source ends, --duration, or Ctrl-C."""
    if args.list:
        print(list_scenarios())
        return 0
    if not args.source:
        raise UsageError("give a SOURCE (FILE.dtrack, FILE.c3d or synth:SCENARIO), or --list")
    target = parse_address(args.to)
    if not args.speed > 0:
        raise UsageError(f"--speed must be > 0, got {args.speed:g}")
    for name in ("command_port", "sender_port"):
        port = getattr(args, name)
        if not 0 <= port < 65536:
            raise UsageError(f"--{name.replace('_', '-')} must be in 0..65535, got {port}")
    try:
        faults = parse_faults(args.faults)
    except FaultSpecError as exc:
        raise UsageError(str(exc)) from None
    source = _open(args.source, args, loop=args.loop)
    if args.realtime:
        print(f"somtrack replay: {raise_priority()}", flush=True)
    if args.truth and not source.has_truth:
        raise UsageError(f"{args.source} has no ground truth (no .truth.jsonl beside it)")
    return asyncio.run(_replay(args, source, target, faults))


async def _replay(
    args: argparse.Namespace, source: Source, target: tuple[str, int], faults: FaultSpec
) -> int:
    from replay.server import ReplayServer

    server = ReplayServer(
        source,
        target,
        speed=args.speed,
        faults=faults,
        command_port=args.command_port,
        autostart=args.autostart,
        truth_path=args.truth,
        sender_port=args.sender_port,
        listen_host=args.listen,
        multicast_ttl=args.ttl,
        seed=args.seed,
    )
    try:
        await server.start()
    except socket.gaierror as exc:  # an OSError too, but not a port problem
        await server.close()
        raise UsageError(f"--to {args.to}: cannot resolve the host ({exc.strerror})") from None
    except OSError as exc:
        await server.close()
        raise UsageError(
            f"cannot bind {args.listen} (command port {args.command_port}, sender port "
            f"{args.sender_port}): {exc.strerror}; pass 0 for any free port"
        ) from None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    state = "streaming" if args.autostart else "waiting for 'dtrack2 tracking start'"
    print(
        f"somtrack replay: {source.description}\n"
        f"  {state} to {target[0]}:{target[1]} at {source.rate * args.speed:g} Hz; "
        f"commands tcp {args.listen}:{server.command_port}, "
        f"sender udp {args.listen}:{server.sender_port}",
        flush=True,
    )
    try:
        done = asyncio.ensure_future(server.finished())
        halt = asyncio.ensure_future(stop.wait())
        await asyncio.wait({done, halt}, return_when=asyncio.FIRST_COMPLETED)
        halt.cancel()
    finally:
        await server.close()
    print(f"somtrack replay: {server.summary()}", file=sys.stderr, flush=True)
    return 0


def run_convert(args: argparse.Namespace) -> int:
    """``somtrack convert``: write IN as a .dtrack recording (+ truth)."""
    from protocol.recording import RecordingWriter, TruthWriter

    if not args.output.endswith(".dtrack"):
        raise UsageError(f"OUT must end in .dtrack, got {args.output!r}")
    if args.input.startswith("synth:") and args.duration is None:
        raise UsageError("a synth: source is endless: give --duration S")
    if args.input.endswith(".dtrack"):
        raise UsageError("IN is already a .dtrack recording; convert reads .c3d files or synth:")
    source = _open(args.input, args, loop=False)
    count = 0
    try:
        with RecordingWriter(args.output) as rec, contextlib.ExitStack() as stack:
            truth = stack.enter_context(TruthWriter(args.truth)) if args.truth else None
            for item in source:
                rec.write(item.datagram)
                if truth is not None and item.truth is not None:
                    truth.write(item.truth)
                count += 1
    except OSError as exc:
        raise UsageError(f"cannot write {exc.filename}: {exc.strerror}") from None
    extra = f" and {args.truth}" if args.truth else ""
    print(f"somtrack convert: {count} frames at {source.rate:g} Hz -> {args.output}{extra}")
    return 0
