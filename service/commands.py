"""``somtrack serve``, ``record`` and ``demo`` (and ``relay``, registered from ``service.relay``).

Every ``serve`` option is a :class:`~service.config.Settings` field: the flags are generated
from the fields (``--record-max-bytes`` for ``record_max_bytes``), so a setting can always come
from the TOML file, the environment or the command line.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import importlib
import signal
import socket
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from service.config import ConfigError, Settings, load_settings
from service.logs import configure_logging, get_logger, log_event

_log = get_logger("commands")

# shorter help for the settings DESIGN.md lists first; the rest use the field description
_METAVARS = {"udp": "HOST:PORT", "http": "HOST:PORT", "skeleton": "NAME|FILE", "record": "FILE"}


def _usage_error(message: str) -> Exception:
    from service.cli import UsageError

    return UsageError(message)


def add_settings_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--flag`` per Settings field (default None: 'not given', so lower layers win)."""
    parser.add_argument("--config", metavar="FILE", help="TOML file with settings")
    for name, field in Settings.model_fields.items():
        flag = "--" + name.replace("_", "-")
        help_text = field.description or name.replace("_", " ")
        annotation = field.annotation
        args = get_args(annotation)
        if annotation is bool:
            parser.add_argument(
                flag, dest=name, action=argparse.BooleanOptionalAction, default=None, help=help_text
            )
            continue
        choices = None
        literals = [a for a in (annotation, *args) if get_origin(a) is Literal]
        others = [a for a in args if get_origin(a) is not Literal and a is not type(None)]
        if literals and not others:
            choices = list(get_args(literals[0]))
        parser.add_argument(
            flag,
            dest=name,
            default=None,
            metavar=_METAVARS.get(name, name.upper()),
            choices=choices,
            help=help_text,
        )


def settings_from_args(args: argparse.Namespace, **forced: Any) -> Settings:
    overrides = {name: getattr(args, name, None) for name in Settings.model_fields}
    overrides.update(forced)
    try:
        return load_settings(getattr(args, "config", None), overrides)
    except ConfigError as exc:
        raise _usage_error(str(exc)) from None


def register(subparsers: Any) -> None:
    serve = subparsers.add_parser(
        "serve",
        help="the live service: DTrack UDP -> labeled skeletons -> WebSocket",
        description="Receive DTrack UDP, label markers as skeleton joints, publish on /ws. "
        "Settings: defaults < --config TOML < SOMTRACK_* env < flags.",
    )
    add_settings_arguments(serve)
    serve.set_defaults(func=run_serve, settles_gc=True)

    record = subparsers.add_parser("record", help="capture live DTrack datagrams unchanged")
    record.add_argument("out", metavar="OUT.dtrack", type=Path)
    record.add_argument("--port", type=int, required=True, help="UDP port to listen on")
    record.add_argument("--host", default="0.0.0.0", help="address to bind (default 0.0.0.0)")
    record.add_argument("--multicast", default=None, help="multicast group to join")
    record.add_argument("--rcvbuf", type=int, default=4 * 1024 * 1024)
    record.add_argument("--max-bytes", type=int, default=0, help="rotate after N bytes")
    record.add_argument("--max-seconds", type=float, default=0, help="rotate after S seconds")
    record.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    record.add_argument(
        "--log-level", default="info", choices=["debug", "info", "warning", "error"]
    )
    record.set_defaults(func=run_record)

    demo = subparsers.add_parser(
        "demo", help="replay a synthetic scenario into the service; prints the viewer URL"
    )
    demo.add_argument("--scenario", default="walk", help="synthetic scenario (default walk)")
    demo.add_argument("--duration", type=float, default=None, help="exit after S seconds")
    demo.add_argument("--http", default=None, help="HOST:PORT (default 127.0.0.1:8765 or free)")
    demo.add_argument("--rate", type=float, default=None, help="frame rate, Hz")
    demo.add_argument("--tracker", default=None, choices=["paper", "robust"])
    demo.add_argument(
        "--log-level", default="warning", choices=["debug", "info", "warning", "error"]
    )
    demo.set_defaults(func=run_demo)

    try:  # `somtrack relay` lives with the sinks (issue 7), built on this module's parts
        relay = importlib.import_module("service.relay")
    except ModuleNotFoundError as exc:
        if exc.name != "service.relay":
            raise
    else:
        hook = getattr(relay, "register_relay", None) or getattr(relay, "register", None)
        if hook is not None:
            hook(subparsers)


# -- running --------------------------------------------------------------------------------


def run_until_signal(main: Callable[[asyncio.Event], Awaitable[int]]) -> int:
    """Run ``main(stop)`` where ``stop`` is set by SIGINT/SIGTERM; returns its exit code."""

    async def runner() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        return await main(stop)

    return asyncio.run(runner())


async def _wait(stop: asyncio.Event, duration: float | None) -> None:
    if duration is None:
        await stop.wait()
        return
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), duration)


def _build_service(settings: Settings) -> Any:
    from service.app import Service
    from service.sinks import SinkError

    try:
        return Service(settings)
    except (ValueError, SinkError) as exc:
        raise _usage_error(str(exc)) from None


async def _start(service: Any) -> None:
    try:
        await service.start()
    except OSError as exc:
        raise _usage_error(f"cannot start: {exc}") from None


GC_SETTLE_SECONDS = 10.0
"""The garbage collector is back on after the first tracked frame, or after this long."""


async def _settle_gc(service: Any) -> None:
    """Turn the garbage collector back on once the tracker has run once (its first update loads
    the compiled code) or after GC_SETTLE_SECONDS, and freeze what start-up allocated.

    Start-up makes about a million long-lived objects (imports, numba's registries), none of
    them garbage: collecting while they are made cost ~0.15 s of the ~1.3 s to the first tracked
    frame (a kill -9 restart, README reliability). Frozen, later collections skip them too.
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + GC_SETTLE_SECONDS
    try:
        # a counter the tracker thread bumps; polling it needs no hook in the pipeline
        while service.pipeline.frames_tracked == 0 and loop.time() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.02)
    finally:
        gc.freeze()
        gc.enable()


def run_serve(args: argparse.Namespace) -> int:
    gc.disable()  # (service.cli did already) until the service has tracked once: _settle_gc
    try:
        settings = settings_from_args(args)
        configure_logging(settings.log_level, settings.log_format)
        service = _build_service(settings)
    except BaseException:
        gc.enable()
        raise

    async def main(stop: asyncio.Event) -> int:
        settle = asyncio.create_task(_settle_gc(service), name="gc-settle")
        try:
            await _start(service)
            try:
                await stop.wait()
                log_event(_log, "shutdown_requested")
            finally:
                await service.close()
        finally:
            settle.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await settle
        return 0

    return run_until_signal(main)


def run_record(args: argparse.Namespace) -> int:
    from service.receiver import UdpReceiver, make_udp_socket
    from service.recorder import RotatingRecorder

    configure_logging(args.log_level)
    try:
        sock = make_udp_socket(args.host, args.port, rcvbuf=args.rcvbuf, multicast=args.multicast)
    except OSError as exc:
        raise _usage_error(f"cannot listen on {args.host}:{args.port}: {exc}") from None
    recorder = RotatingRecorder(args.out, max_bytes=args.max_bytes, max_seconds=args.max_seconds)

    async def main(stop: asyncio.Event) -> int:
        receiver = UdpReceiver(sock, lambda data, addr, wall, t0: recorder.write(data))
        await receiver.start()
        try:
            await _wait(stop, args.duration)
        finally:
            await receiver.close()
            recorder.close()
        files = ", ".join(str(p) for p in recorder.files)
        print(f"recorded {recorder.datagrams} datagrams to {files}", file=sys.stderr)
        return 0

    return run_until_signal(main)


def _free_or_default(host: str, port: int) -> int:
    with socket.socket() as probe:
        try:
            probe.bind((host, port))
        except OSError:
            return 0
    return port


def run_demo(args: argparse.Namespace) -> int:
    """Replay server (synthetic scenario, looping) + the service, wired like a real lab: the
    service tells the emulated controller over its DTrack2 command channel where to send and to
    start tracking."""
    from replay.server import ReplayServer
    from replay.sources import open_source

    http = args.http or f"127.0.0.1:{_free_or_default('127.0.0.1', 8765)}"
    forced: dict[str, Any] = {"udp": "127.0.0.1:0", "http": http, "log_level": args.log_level}
    if args.tracker:
        forced["tracker"] = args.tracker
    settings = settings_from_args(argparse.Namespace(), **forced)
    configure_logging(settings.log_level)
    try:
        source = open_source(f"synth:{args.scenario}", rate=args.rate, loop=True)
    except (ValueError, KeyError, OSError) as exc:
        raise _usage_error(f"scenario {args.scenario!r}: {exc}") from None

    async def main(stop: asyncio.Event) -> int:
        replay = ReplayServer(source, target=("127.0.0.1", 9), command_port=0, autostart=False)
        async with replay:
            control = {
                "rate_hz": source.rate,
                "controller": "127.0.0.1",
                "controller_port": replay.command_port,
                "controller_output": True,
            }
            service = _build_service(settings.model_copy(update=control))
            await _start(service)
            try:
                print(f"somtrack demo: synth:{args.scenario} at {source.rate:g} Hz", flush=True)
                print(f"  viewer:    {service.web.url}", flush=True)
                print(f"  websocket: {service.web.ws_url}", flush=True)
                print("  Ctrl-C to stop", flush=True)
                started = time.monotonic()
                await _wait(stop, args.duration)
                log_event(_log, "demo_stopping", seconds=round(time.monotonic() - started, 1))
            finally:
                await service.close()
        frames = service.publisher.frames_published
        print(f"somtrack demo: stopped after {frames} frames", flush=True)
        return 0

    return run_until_signal(main)
