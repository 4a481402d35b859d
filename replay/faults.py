"""Fault injection for the replayed stream, sans-I/O: what to send for each datagram.

    spec = parse_faults("loss=0.1,dup=0.02,reorder=0.05,jitter_ms=2,burst=0.01:20,pause=10:2")
    injector = FaultInjector(spec, seed=1)
    for send in injector.plan(datagram, t):   # t: the item's source time, s
        send.data, send.delay, send.foreign

Kinds (each frame draws independently, in this order):

=============  ==============================================================================
``pause=E:D``  every ``E`` s of source time, withhold ``D`` s of frames (the controller's output
               stops and resumes; ``fr`` jumps afterwards)
``ratejump=E:N`` in every other ``E`` s of source time only every ``N``-th frame goes out, as
               with a reduced output divisor: the rate drops to 1/N and ``fr`` steps by N
``burst=P:N``  with probability ``P`` a frame starts a burst loss of ``N`` frames
``loss=P``     drop the frame
``truncate=P`` cut the datagram at a random byte (it is still sent)
``corrupt=P``  overwrite 1-3 random bytes with random values
``reorder=P``  hold the frame back and send it right after the next one
``dup=P``      send the frame twice
``junk=P``     also send a datagram of random bytes, from a second ("foreign") socket
``jitter_ms=J`` delay each datagram by U(0, J) ms past its deadline (the schedule stays absolute,
               so jitter never accumulates into drift)
=============  ==============================================================================

``stats`` counts every injected fault by kind, plus ``frames`` (offered) and ``sent``
(datagrams handed to the socket, junk excluded), so tests can compare counts with rates.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, fields

import numpy as np

KINDS = ("loss", "dup", "reorder", "truncate", "corrupt", "junk")


class FaultSpecError(ValueError):
    """A ``--faults`` string that cannot be parsed; the message names the bad item."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """Probabilities per frame (0..1), jitter in ms, burst (probability, frames), pause (s, s)."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    truncate: float = 0.0
    corrupt: float = 0.0
    junk: float = 0.0
    jitter_ms: float = 0.0
    burst: tuple[float, int] = (0.0, 0)
    pause: tuple[float, float] = (0.0, 0.0)
    ratejump: tuple[float, int] = (0.0, 1)

    @property
    def active(self) -> bool:
        return self != FaultSpec()


def parse_faults(text: str | None) -> FaultSpec:
    """``"loss=0.1,dup=0.02,burst=0.01:20,pause=10:2,ratejump=5:2"`` -> FaultSpec.

    Raises FaultSpecError (one line, naming the bad item).
    """
    if not text:
        return FaultSpec()
    names = {f.name for f in fields(FaultSpec)}
    values: dict[str, object] = {}
    for item in text.split(","):
        key, sep, value = item.strip().partition("=")
        if not sep or key not in names:
            kinds = ", ".join(sorted(names))
            raise FaultSpecError(f"bad fault {item.strip()!r}: use KIND=VALUE, KIND one of {kinds}")
        try:
            values[key] = _value(key, value)
        except ValueError as exc:
            raise FaultSpecError(f"bad fault {item.strip()!r}: {exc}") from None
    return FaultSpec(**values)  # type: ignore[arg-type]


def _value(key: str, value: str) -> object:
    if key == "burst":
        p, _, n = value.partition(":")
        prob, length = _probability(p), int(n or "10")
        if length < 1:
            raise ValueError("the burst length must be >= 1 frame")
        return (prob, length)
    if key == "pause":
        every, _, seconds = value.partition(":")
        e, d = float(every), float(seconds or "1")
        if not (e > d > 0):
            raise ValueError("pause=EVERY:SECONDS needs EVERY > SECONDS > 0")
        return (e, d)
    if key == "ratejump":
        every, _, n = value.partition(":")
        e, divisor = float(every), int(n or "2")
        if not (e > 0 and divisor >= 2):
            raise ValueError("ratejump=EVERY_S:N needs EVERY_S > 0 and N >= 2")
        return (e, divisor)
    if key == "jitter_ms":
        j = float(value)
        if not 0 <= j < 1000:
            raise ValueError("jitter_ms must be in [0, 1000)")
        return j
    return _probability(value)


def _probability(text: str) -> float:
    p = float(text)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"a probability must be in [0, 1], got {p:g}")
    return p


@dataclass(frozen=True, slots=True)
class Send:
    """One datagram to send: ``delay`` s after the frame's deadline; ``foreign``: junk socket."""

    data: bytes
    delay: float = 0.0
    foreign: bool = False


class FaultInjector:
    """Decides, frame by frame, what goes on the wire (see the module docstring)."""

    def __init__(self, spec: FaultSpec, seed: int = 0) -> None:
        self.spec = spec
        self.stats: Counter[str] = Counter()
        self._rng = np.random.default_rng([seed, 9])
        self._burst_left = 0
        self._held: bytes | None = None

    def plan(self, datagram: bytes, t: float) -> list[Send]:
        """The datagrams to send for a frame at source time ``t`` (s), in order."""
        s, rng = self.spec, self._rng
        self.stats["frames"] += 1
        out: list[Send] = []
        if s.junk and rng.random() < s.junk:
            self.stats["junk"] += 1
            out.append(Send(_junk(rng), foreign=True))
        if self._withheld(t):
            return out
        data = datagram
        if s.truncate and rng.random() < s.truncate and len(data) > 1:
            self.stats["truncate"] += 1
            data = data[: int(rng.integers(1, len(data)))]
        if s.corrupt and rng.random() < s.corrupt:
            self.stats["corrupt"] += 1
            data = _corrupt(rng, data)
        delay = float(rng.uniform(0.0, s.jitter_ms / 1000.0)) if s.jitter_ms else 0.0
        if s.reorder and self._held is None and rng.random() < s.reorder:
            self.stats["reorder"] += 1
            self._held = data  # goes out right after the next frame
            return out
        copies = 2 if s.dup and rng.random() < s.dup else 1
        self.stats["dup"] += copies - 1
        out += [Send(data, delay)] * copies
        if self._held is not None:
            out.append(Send(self._held, delay))
            self._held = None
        self.stats["sent"] += sum(not x.foreign for x in out)
        return out

    def flush(self) -> list[Send]:
        """Whatever is still held back, at the end of the stream. Nothing was sent after it, so
        it goes out in order after all: it no longer counts as reordered."""
        held, self._held = self._held, None
        if held is None:
            return []
        self.stats["sent"] += 1
        self.stats["reorder"] -= 1
        return [Send(held)]

    def _withheld(self, t: float) -> bool:
        """Pause, burst and loss: True if this frame is not sent (and counted)."""
        s, rng = self.spec, self._rng
        every, length = s.pause
        if every and (t % every) >= every - length:
            self.stats["paused"] += 1
            return True
        every, divisor = s.ratejump
        if every and int(t // every) % 2 == 1 and (self.stats["frames"] - 1) % divisor:
            self.stats["divided"] += 1
            return True
        if self._burst_left:
            self._burst_left -= 1
            self.stats["burst"] += 1
            return True
        prob, n = s.burst
        if prob and rng.random() < prob:
            self._burst_left = n - 1
            self.stats["burst"] += 1
            self.stats["bursts"] += 1
            return True
        if s.loss and rng.random() < s.loss:
            self.stats["loss"] += 1
            return True
        return False


def _junk(rng: np.random.Generator) -> bytes:
    """Random bytes, or (half the time) printable text that is not a DTrack frame."""
    n = int(rng.integers(1, 200))
    if rng.random() < 0.5:
        return bytes(rng.integers(0, 256, n, dtype=np.uint8).tolist())
    return bytes(rng.integers(32, 127, n, dtype=np.uint8).tolist())


def _corrupt(rng: np.random.Generator, data: bytes) -> bytes:
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        buf[int(rng.integers(len(buf)))] = int(rng.integers(0, 256))
    return bytes(buf)
