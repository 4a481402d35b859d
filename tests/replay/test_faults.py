"""Fault injection, sans-I/O: spec parsing and rates within statistical tolerance."""

from __future__ import annotations

import math

import pytest

from replay.faults import FaultInjector, FaultSpec, FaultSpecError, parse_faults

N = 20000
DATAGRAM = b"fr 1\r\nts 1.000000\r\n6d 0\r\n3d 1 [1 1.000][1.000 2.000 3.000]\r\n"


def _within(count: float, p: float, n: int = N) -> bool:
    """count ~ Binomial(n, p), 5 sigma."""
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_parse_spec() -> None:
    spec = parse_faults(
        "loss=0.1, dup=0.02,reorder=0.05,truncate=0.01,corrupt=0.01,junk=0.01,"
        "jitter_ms=2,burst=0.001:20,pause=10:2"
    )
    assert spec == FaultSpec(0.1, 0.02, 0.05, 0.01, 0.01, 0.01, 2.0, (0.001, 20), (10.0, 2.0))
    assert parse_faults("") == FaultSpec()
    assert not parse_faults(None).active


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("loss=2", "probability must be in"),
        ("lose=0.1", "KIND one of"),
        ("loss", "KIND=VALUE"),
        ("burst=0.1:0", "burst length"),
        ("pause=1:2", "EVERY > SECONDS"),
        ("jitter_ms=-1", "jitter_ms"),
        ("dup=abc", "bad fault 'dup=abc'"),
    ],
)
def test_bad_specs_say_what_is_wrong(text: str, match: str) -> None:
    with pytest.raises(FaultSpecError, match=match):
        parse_faults(text)


@pytest.mark.parametrize("kind", ["loss", "dup", "reorder", "truncate", "corrupt", "junk"])
def test_each_kind_at_its_rate(kind: str) -> None:
    p = 0.05
    inj = FaultInjector(parse_faults(f"{kind}={p}"), seed=1)
    sends = [s for k in range(N) for s in inj.plan(DATAGRAM, k / 300)]
    sends += inj.flush()
    assert _within(inj.stats[kind], p)
    assert inj.stats["frames"] == N
    on_wire = [s for s in sends if not s.foreign]
    assert len(on_wire) == inj.stats["sent"]
    assert len(on_wire) == N - inj.stats["loss"] + inj.stats["dup"]
    assert sum(s.foreign for s in sends) == inj.stats["junk"]
    changed = sum(s.data != DATAGRAM for s in on_wire)
    if kind == "truncate":
        assert changed == inj.stats["truncate"]
    elif kind == "corrupt":
        # a byte may be overwritten by its own value (1 in 256 per byte)
        assert inj.stats["corrupt"] * 0.97 <= changed <= inj.stats["corrupt"]
    else:
        assert changed == 0


def test_reorder_swaps_with_the_next_frame() -> None:
    inj = FaultInjector(FaultSpec(reorder=1.0), seed=0)
    out = []
    for k in range(6):
        out += [s.data for s in inj.plan(f"fr {k}\r\n".encode(), k)]
    out += [s.data for s in inj.flush()]
    assert out == [f"fr {k}\r\n".encode() for k in (1, 0, 3, 2, 5, 4)]


def test_burst_and_pause() -> None:
    inj = FaultInjector(parse_faults("burst=0.01:20"), seed=2)
    lost = [not inj.plan(DATAGRAM, k / 100) for k in range(N)]
    assert _within(inj.stats["bursts"], 0.01, n=N - inj.stats["burst"])
    runs = "".join("x" if x else "." for x in lost).split(".")
    assert all(len(r) % 20 == 0 for r in runs if r)  # whole bursts of 20 (maybe back to back)
    inj = FaultInjector(parse_faults("pause=10:2"), seed=2)
    kept = [bool(inj.plan(DATAGRAM, k / 100)) for k in range(3000)]
    assert inj.stats["paused"] == 600  # 2 s of every 10 s at 100 Hz
    assert all(kept[:800])
    assert not any(kept[800:1000])
    assert all(kept[1000:1800])


def test_jitter_delays_within_bound_and_is_seeded() -> None:
    a = FaultInjector(parse_faults("jitter_ms=2"), seed=7)
    b = FaultInjector(parse_faults("jitter_ms=2"), seed=7)
    da = [a.plan(DATAGRAM, k)[0].delay for k in range(2000)]
    db = [b.plan(DATAGRAM, k)[0].delay for k in range(2000)]
    assert da == db
    assert min(da) >= 0
    assert max(da) <= 0.002
    assert 0.0009 < sum(da) / len(da) < 0.0011


def test_ratejump_sends_every_nth_frame_in_alternate_periods() -> None:
    inj = FaultInjector(parse_faults("ratejump=2:3"), seed=0)
    kept = [k for k in range(800) if inj.plan(f"fr {k}".encode(), k / 100)]
    assert kept[:200] == list(range(200))  # 0-2 s: full rate
    slow = [k for k in kept if 200 <= k < 400]
    assert slow == [k for k in range(200, 400) if k % 3 == 0]  # 2-4 s: every 3rd frame
    assert [k for k in kept if 400 <= k < 600] == list(range(400, 600))  # 4-6 s: full again
    assert inj.stats["divided"] == 800 - len(kept) == 2 * (200 - 67)

    with pytest.raises(FaultSpecError, match="N >= 2"):
        parse_faults("ratejump=2:1")
