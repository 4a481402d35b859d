"""The ``somtrack`` command: one argparse tree; the packages that own the subcommands register them.

Each module in ``COMMAND_MODULES`` has ``register(subparsers)`` adding its subcommands; every
subcommand sets ``func(args) -> int`` as its default. Errors the user can fix are printed as one
line on stderr with exit code 2; they never show a traceback.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import sys
from collections.abc import Sequence

from service import __version__

COMMAND_MODULES = (
    "service.commands",  # serve, record, demo, relay
    "replay.commands",  # replay, convert
    "service.offline",  # label, eval
)


class UsageError(Exception):
    """A problem with the user's input (arguments, files); shown as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="somtrack",
        description=(
            "Labeled human skeletons from ART DTrack marker streams: receive DTrack UDP, label "
            "the 3DOF markers as skeleton joints, publish frames over WebSocket."
        ),
    )
    parser.add_argument("--version", action="version", version=f"somtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Start-up (imports, building the parser) makes long-lived objects only, so collecting
    # meanwhile is wasted work; `serve` keeps the collector off until it has tracked once
    # (service.commands._settle_gc: a restart is back sooner), every other command gets it back
    # right after parsing.
    gc.disable()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    finally:
        gc.enable()
    if getattr(args, "settles_gc", False):
        gc.disable()
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return int(func(args) or 0)
    except UsageError as exc:
        print(f"somtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    # Run the imported module's main, so that UsageError raised by subcommands (which import
    # service.cli, not __main__) is the class caught there.
    from service.cli import main as _main

    sys.exit(_main())
