"""Parse throughput of ``protocol.parse_datagram`` against the "split + float()" lower bound.

    python -m bench parse

The lower bound splits the datagram into lines, blanks out the brackets, splits into tokens
and ``float()``s every number, which any parser has to do at least; it builds no objects and
checks nothing. The goal is a parser at >= 0.7x of its throughput.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

from protocol import Body, Frame, Marker, format_frame, parse_datagram, parse_datagram_lenient

_BRACKETS = str.maketrans("[]", "  ")


def lower_bound(data: bytes) -> int:
    """Split into lines and float() every number; returns the count (so nothing is skipped)."""
    n = 0
    for line in data.decode("ascii").split("\r\n"):
        n += len(list(map(float, line.translate(_BRACKETS).split()[1:])))
    return n


def _rotation(rnd: random.Random) -> tuple[tuple[float, float, float], ...]:
    a, b = rnd.uniform(-math.pi, math.pi), rnd.uniform(-math.pi, math.pi)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    return ((ca, -sa * cb, sa * sb), (sa, ca * cb, -ca * sb), (0.0, sb, cb))


def make_frame(n_bodies: int, n_markers: int, seed: int = 1) -> Frame:
    """A frame like DTrack sends it: ``fr``, ``ts``, ``6dcal``, ``6d`` and ``3d`` lines."""
    rnd = random.Random(seed)

    def pos() -> tuple[float, float, float]:
        return (rnd.uniform(-3000, 3000), rnd.uniform(-3000, 3000), rnd.uniform(0, 2000))

    bodies = tuple(
        Body(i, 1.0, pos(), _rotation(rnd), (rnd.uniform(-180, 180), 12.5, -3.25))
        for i in range(n_bodies)
    )
    markers = tuple(Marker(i + 1, 1.0, pos()) for i in range(n_markers))
    frame = Frame(
        frame=518169,
        timestamp=30331.359222,
        bodies=bodies,
        markers=markers,
        calibrated_bodies=n_bodies,
    )
    return parse_datagram(format_frame(frame))  # numbers on DTrack's grid


def _batch(func: Callable[[bytes], object], data: bytes) -> int:
    """Calls per timed batch so that one batch takes about 10 ms."""
    n = 1
    while True:
        t0 = time.process_time()
        for _ in range(n):
            func(data)
        if time.process_time() - t0 > 0.01:
            return n
        n *= 2


def measure(funcs: list[Callable[[bytes], object]], data: bytes, rounds: int = 40) -> list[float]:
    """Best seconds per call of each function; the functions alternate batch by batch so a
    busy machine slows all of them alike, and the minimum filters out the interruptions."""
    sizes = [_batch(f, data) for f in funcs]
    best = [math.inf] * len(funcs)
    for _ in range(rounds):
        for k, (f, n) in enumerate(zip(funcs, sizes, strict=True)):
            t0 = time.process_time()
            for _ in range(n):
                f(data)
            best[k] = min(best[k], (time.process_time() - t0) / n)
    return best


CASES = [("typical: 1 body + 18 markers", 1, 18), ("large: 10 bodies + 200 markers", 10, 200)]


def rows() -> list[tuple[str, int, float, float, float]]:
    """(case, bytes, parser s/datagram, lenient s/datagram, lower bound s/datagram)."""
    out = []
    for name, nb, nm in CASES:
        data = format_frame(make_frame(nb, nm))
        strict, lenient, bound = measure(
            [parse_datagram, parse_datagram_lenient, lower_bound], data
        )
        out.append((name, len(data), strict, lenient, bound))
    return out


def main() -> None:
    print("## Parse throughput (protocol.parse_datagram)\n")
    print(
        "| frame | bytes | parse_datagram | lenient | lower bound (split + float) "
        "| parser / bound |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, size, strict, lenient, bound in rows():
        print(
            f"| {name} | {size} | {1 / strict:,.0f}/s ({strict * 1e6:.1f} µs) "
            f"| {1 / lenient:,.0f}/s ({lenient * 1e6:.1f} µs) "
            f"| {1 / bound:,.0f}/s ({bound * 1e6:.1f} µs) | {bound / strict:.2f}x |"
        )


if __name__ == "__main__":
    main()
