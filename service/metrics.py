"""Prometheus metrics of one service instance (names from DESIGN.md, prefix ``somtrack_``).

Each :class:`Metrics` has its own ``CollectorRegistry`` so several services (tests, the
benchmark) can run in one process. Labeled children used on the hot path are cached in plain
dicts: ``prometheus_client``'s ``labels()`` lookup is slower than the increment itself.
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_LATEST

PREFIX = "somtrack"
CONTENT_TYPE = CONTENT_TYPE_LATEST

# sub-millisecond resolution where the service lives, up to a second for the pathological
LATENCY_BUCKETS = (
    0.00005, 0.0001, 0.0002, 0.0003, 0.0005, 0.00075, 0.001, 0.0015, 0.002, 0.003, 0.005,
    0.0075, 0.01, 0.02, 0.05, 0.1, 0.25, 1.0,
)  # fmt: skip


class Metrics:
    """All counters, gauges and histograms of DESIGN.md, in a private registry."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry if registry is not None else CollectorRegistry()
        r = self.registry
        p = PREFIX
        self.datagrams_received = Counter(
            f"{p}_datagrams_received_total", "UDP datagrams received", registry=r
        )
        self.datagrams_invalid = Counter(
            f"{p}_datagrams_invalid_total",
            "datagrams rejected (foreign source, not DTrack, too large, ...)",
            ["reason"],
            registry=r,
        )
        self.lines_invalid = Counter(
            f"{p}_lines_invalid_total", "bad lines skipped inside datagrams", ["kind"], registry=r
        )
        self.frames_dropped = Counter(
            f"{p}_frames_dropped_total", "frames not tracked", ["reason"], registry=r
        )
        self.frames_published = Counter(
            f"{p}_frames_published_total", "frames published to clients", registry=r
        )
        self.ws_messages_dropped = Counter(
            f"{p}_ws_messages_dropped_total", "frames a client did not get", ["reason"], registry=r
        )
        self.reinitializations = Counter(
            f"{p}_reinitializations_total", "tracker re-initializations", registry=r
        )
        self.ws_clients = Gauge(f"{p}_ws_clients", "connected WebSocket clients", registry=r)
        self.subject_state = Gauge(
            f"{p}_subject_state", "1 for the current state", ["subject", "state"], registry=r
        )
        self.markers_unlabeled = Gauge(
            f"{p}_markers_unlabeled", "unlabeled markers in the last frame", registry=r
        )
        self.frame_latency = Histogram(
            f"{p}_frame_latency_seconds",
            "datagram receipt -> frame written: once a frame for the last direct write of its "
            "fan-out, and once per send to a client that was behind",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.tracker_seconds = Histogram(
            f"{p}_tracker_seconds", "tracker.update time", buckets=LATENCY_BUCKETS, registry=r
        )
        self.parse_seconds = Histogram(
            f"{p}_parse_seconds", "datagram parse time", buckets=LATENCY_BUCKETS, registry=r
        )
        self._invalid: dict[str, Counter] = {}
        self._lines: dict[str, Counter] = {}
        self._dropped: dict[str, Counter] = {}
        self._ws_dropped: dict[str, Counter] = {}
        self._states: dict[str, str] = {}

    def datagram_invalid(self, reason: str) -> None:
        _child(self._invalid, self.datagrams_invalid, reason).inc()

    def line_invalid(self, kind: str, n: int = 1) -> None:
        _child(self._lines, self.lines_invalid, kind).inc(n)

    def frame_dropped(self, reason: str, n: int = 1) -> None:
        _child(self._dropped, self.frames_dropped, reason).inc(n)

    def ws_dropped(self, reason: str, n: int = 1) -> None:
        _child(self._ws_dropped, self.ws_messages_dropped, reason).inc(n)

    def set_subject_state(self, subject: str, state: str) -> None:
        """One-hot ``subject_state{subject,state}``; a no-op when the state did not change."""
        old = self._states.get(subject)
        if old == state:
            return
        if old is not None:
            self.subject_state.labels(subject, old).set(0)
        self.subject_state.labels(subject, state).set(1)
        self._states[subject] = state

    def render(self) -> bytes:
        return generate_latest(self.registry)


def _child(cache: dict[str, Counter], parent: Counter, label: str) -> Counter:
    child = cache.get(label)
    if child is None:
        child = cache[label] = parent.labels(label)
    return child
