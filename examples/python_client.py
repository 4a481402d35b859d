"""A minimal somtrack client: two joints at 30 Hz, printed as they arrive; reconnects on loss.

    pip install websockets            # the only dependency (>= 13, asyncio API)
    python examples/python_client.py --url ws://127.0.0.1:8765/ws --joints l_wrist,r_wrist

Each output line is ``<frame> <subject> <joint> <x> <y> <z> <status>`` with positions in DTrack
room coordinates (millimetres, right-handed, Z up). ``--count N`` exits after N frames.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI


def subscribe_message(joints: list[str], rate_hz: float) -> str:
    """Only these joints, at most ``rate_hz`` frames a second, no unlabeled markers."""
    return json.dumps(
        {"type": "subscribe", "joints": joints, "max_rate_hz": rate_hz, "unlabeled": False}
    )


def format_frame(message: dict, joints: list[str]) -> list[str]:
    """One line per subject and joint; frames that arrived before the service applied the
    subscription still carry every joint, so pick ours here too."""
    lines = []
    for subject in message["subjects"]:
        for name in joints:
            joint = subject["joints"].get(name)
            if joint is None:
                continue
            pos = joint["position"]
            xyz = "nan nan nan" if pos is None else " ".join(f"{v:.1f}" for v in pos)
            lines.append(f"{message['frame']} {subject['id']} {name} {xyz} {joint['status']}")
    return lines


async def run(url: str, joints: list[str], rate_hz: float, count: int | None) -> int:
    received = 0
    backoff = 0.5
    while True:
        try:
            async with connect(url, open_timeout=5) as ws:
                hello = json.loads(await ws.recv())
                print(f"# connected to {hello['server']}, units {hello['units']}", flush=True)
                unknown = sorted(set(joints) - set(hello["skeleton"]["joints"]))
                if unknown:
                    print(f"# unknown joints {unknown}", file=sys.stderr)
                    return 2
                await ws.send(subscribe_message(joints, rate_hz))
                backoff = 0.5
                async for text in ws:
                    message = json.loads(text)
                    if message["type"] == "error":
                        print(f"# server: {message['message']}", file=sys.stderr)
                        continue
                    if message["type"] != "frame":
                        continue
                    for line in format_frame(message, joints):
                        print(line, flush=True)
                    received += 1
                    if count is not None and received >= count:
                        return 0
        except (OSError, ConnectionClosed, InvalidHandshake, TimeoutError) as exc:
            print(
                f"# connection lost ({type(exc).__name__}); retrying in {backoff:.1f} s", flush=True
            )
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, 5.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="ws://127.0.0.1:8765/ws", help="the service's /ws")
    parser.add_argument("--joints", default="l_wrist,r_wrist", help="comma-separated joints")
    parser.add_argument("--rate", type=float, default=30.0, help="max frames a second")
    parser.add_argument("--count", type=int, default=None, help="exit after N frames")
    args = parser.parse_args(argv)
    try:
        return asyncio.run(run(args.url, args.joints.split(","), args.rate, args.count))
    except InvalidURI as exc:
        print(f"bad --url: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
