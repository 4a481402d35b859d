"""The data path between the socket and the publisher: parse, latest-wins hand-off, tracking.

Theory of operation: :meth:`Pipeline.on_datagram` runs on the event loop for every datagram
(allowlist, raw recording, lenient parse, counters) and puts the parsed frame into a
:class:`LatestSlot`. The tracker takes the newest frame from the slot; a frame it never took is
*stale*, dropped and counted (``frames_dropped_total{reason="stale"}``), so the hand-off never
grows. With ``threaded=True`` the tracker, the message building and the JSON encoding run in one
worker thread, and only the finished frame comes back to the loop (``call_soon_threadsafe``), so
a slow tracker cannot block the loop for longer than it takes to publish; with
``threaded=False`` they run in a loop callback (no thread hand-off: lower latency, fewer stale
frames, but the loop waits for every ``update``). ``threaded=None`` (auto) starts
threaded (first updates may compile) and moves to the loop after ``FAST_RUN`` frames in a row
that took at most half of ``budget`` seconds; any frame over ``budget`` moves it back to the
thread at once. The per-datagram path uses plain objects only.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from protocol import Frame
from protocol.receiver import (
    DatagramRejected,
    DuplicateFrame,
    Event,
    FrameCounterReset,
    FrameReceived,
    FrameReordered,
    FrameSkipped,
    FramesMissed,
    LineRejected,
    Receiver,
    peek_frame_counter,
)
from service.logs import RateLimitedLog, get_logger, log_event
from service.messages import frame_message, frame_to_input
from service.metrics import Metrics
from service.publisher import EncodedFrame
from service.receiver import Allowlist
from service.tracking.skeleton import Skeleton
from service.tracking.types import FrameInput, SubjectState, Tracker, TrackResult

T = TypeVar("T")
_log = get_logger("pipeline")
_STATE_NAMES = {int(s): s.name.lower() for s in SubjectState}
FAST_RUN = 200  # frames in a row under budget/2 before auto mode tracks on the loop


class RawSink(Protocol):
    def write(self, datagram: bytes) -> None: ...


class LatestSlot(Generic[T]):
    """A one-item hand-off between threads: ``put`` replaces, ``take`` waits for an item."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._closed = False

    def put(self, item: T) -> T | None:
        """Store ``item``; return the item it replaced (not taken in time), if any."""
        with self._cond:
            old, self._item = self._item, item
            self._cond.notify()
        return old

    def take(self, timeout: float | None = None) -> T | None:
        """The newest item (waiting for one); None when closed or on timeout."""
        with self._cond:
            if self._item is None and not self._closed:
                self._cond.wait(timeout)
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


@dataclasses.dataclass(slots=True)
class Pending:
    """A parsed frame waiting for the tracker; ``t0`` is the receipt time (perf counter)."""

    frame: Frame
    received: float
    t0: float
    resets: int = 0  # counter resets of the source seen so far


Publish = Callable[[dict[str, Any], EncodedFrame], None]


class Pipeline:
    """Datagrams in (:meth:`on_datagram`), published frames out (``publish`` callback)."""

    def __init__(
        self,
        tracker: Tracker,
        skeleton: Skeleton,
        metrics: Metrics,
        publish: Publish,
        *,
        heads: Iterable[int] = (),
        allowlist: Allowlist | None = None,
        recorder: RawSink | None = None,
        threaded: bool | None = True,
        budget: float = 0.001,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.tracker = tracker
        self.skeleton = skeleton
        self.metrics = metrics
        self.publish = publish
        self.heads = np.array(sorted(set(heads)), np.int64)
        self.allowlist = allowlist or Allowlist()
        self.recorder = recorder
        self.auto = threaded is None
        self.threaded = True if threaded is None else threaded
        self.budget = budget
        self.clock = clock
        self.ratelog = RateLimitedLog(_log, interval=5.0, clock=clock)
        self.last_datagram: float | None = None  # perf-counter time of the last good datagram
        self.last_frame: int | None = None
        self.subject_states: dict[str, str] = {}
        self.frames_tracked = 0
        self._arrivals: deque[float] = deque(maxlen=4096)
        self._slot: LatestSlot[Pending] = LatestSlot()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._drain_scheduled = False
        self._resets = 0
        self._resets_seen = 0
        self._fast_run = 0  # auto mode: frames in a row that took <= budget / 2
        self._elapsed = 0.0  # the last _track's time, s
        self.sequencer = Receiver()

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        if self.threaded:
            self._start_worker()

    def _start_worker(self) -> None:
        self._thread = threading.Thread(target=self._work, name="tracker", daemon=True)
        self._thread.start()

    def _become_threaded(self) -> None:
        """Auto mode, on the loop: an update took longer than the budget."""
        self.threaded = True
        self._fast_run = 0
        self._start_worker()
        log_event(
            _log,
            "tracker_mode",
            mode="thread",
            frame=self.last_frame,
            elapsed_ms=round(self._elapsed * 1000, 3),
        )

    def _become_inline(self) -> None:
        """Auto mode, on the loop, after the worker returned: updates are fast enough."""
        if self._slot.closed:
            return
        self.threaded = False
        self._thread = None
        log_event(_log, "tracker_mode", mode="inline", frame=self.last_frame)
        if not self._drain_scheduled and self._loop is not None:
            self._drain_scheduled = True
            self._loop.call_soon(self._drain)

    async def close(self) -> None:
        self._slot.close()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 5.0)
            self._thread = None

    # -- event loop side ---------------------------------------------------------------------

    def on_datagram(self, data: bytes, addr: tuple[str, int], received: float, t0: float) -> None:
        """Handle one datagram (receiver callback); never raises on input."""
        metrics = self.metrics
        metrics.datagrams_received.inc()
        if not self.allowlist.allows(addr[0]):
            metrics.datagram_invalid("foreign_source")
            self.ratelog.event(
                "datagram_refused", "foreign_source", reason="foreign_source", source=addr[0]
            )
            return
        if self.recorder is not None:
            self.recorder.write(data)
        p0 = self.clock()
        events = self.sequencer.feed(data, t0)
        metrics.parse_seconds.observe(self.clock() - p0)
        for event in events:
            if isinstance(event, FrameReceived):
                self._accept(event.frame, received, t0)
            else:
                self._count(event, addr)

    def skim_datagram(self, data: bytes, addr: tuple[str, int], received: float, t0: float) -> None:
        """Handle one datagram the receiver found behind a newer one after waiting too long:
        counted and sequenced by its ``fr`` counter, recorded, but not parsed or tracked
        (``frames_dropped_total{reason="backlog"}``); never raises on input."""
        if peek_frame_counter(data) is None:  # no frame (junk): rejecting it is cheap, and exact
            self.on_datagram(data, addr, received, t0)
            return
        metrics = self.metrics
        metrics.datagrams_received.inc()
        if not self.allowlist.allows(addr[0]):
            metrics.datagram_invalid("foreign_source")
            return
        if self.recorder is not None:
            self.recorder.write(data)
        for event in self.sequencer.skip(data, t0):
            if isinstance(event, FrameSkipped):
                metrics.frame_dropped("backlog")
                self.last_datagram = t0
                self._arrivals.append(t0)
                if event.frame is not None:
                    self.last_frame = event.frame
                self.ratelog.event("frames_backlog", "backlog", frame=event.frame, bytes=event.size)
            else:
                self._count(event, addr)

    def _accept(self, frame: Frame, received: float, t0: float) -> None:
        self.last_datagram = t0
        self.last_frame = frame.frame
        self._arrivals.append(t0)
        if self._slot.put(Pending(frame, received, t0, self._resets)) is not None:
            self.metrics.frame_dropped("stale")
        if not self.threaded and not self._drain_scheduled and self._loop is not None:
            self._drain_scheduled = True
            self._loop.call_soon(self._drain)

    def _count(self, event: Event, addr: tuple[str, int]) -> None:
        """Counters and (rate-limited) log lines for everything that is not a new frame."""
        metrics, log = self.metrics, self.ratelog
        if isinstance(event, DatagramRejected):
            metrics.datagram_invalid(event.reason)
            detail = event.issues[-1].message if event.issues else ""
            log.event(
                "datagram_invalid",
                event.reason,
                reason=event.reason,
                source=addr[0],
                bytes=event.size,
                detail=detail,
            )
        elif isinstance(event, LineRejected):
            issue = event.issue
            metrics.line_invalid(issue.kind)
            log.event(
                "line_invalid",
                f"line:{issue.kind}:{issue.reason}",
                kind=issue.kind,
                reason=issue.reason,
                frame=event.frame,
                line=issue.line,
                detail=issue.message,
            )
        elif isinstance(event, FramesMissed):
            metrics.frame_dropped("missed", event.count)
            log.event(
                "frames_missed",
                "missed",
                logging.INFO,
                after=event.after,
                before=event.before,
                count=event.count,
            )
        elif isinstance(event, DuplicateFrame):
            metrics.frame_dropped("duplicate")
            log.event("frame_duplicate", "duplicate", logging.INFO, frame=event.frame.frame)
        elif isinstance(event, FrameReordered):
            metrics.frame_dropped("reordered")
            log.event(
                "frame_reordered",
                "reordered",
                logging.INFO,
                frame=event.frame.frame,
                latest=event.latest,
            )
        elif isinstance(event, FrameCounterReset):
            self._resets += 1
            log_event(_log, "frame_counter_reset", previous=event.previous, frame=event.frame)

    def _drain(self) -> None:
        self._drain_scheduled = False
        if self.threaded:  # switched while this callback waited
            return
        item = self._slot.take(timeout=0)
        if item is not None:
            out = self._track(item)
            if out is not None:
                self.publish(*out)
            if self.auto and self._elapsed > self.budget:
                self._become_threaded()

    def frame_rate(self, now: float | None = None, window: float = 1.0) -> float:
        """Datagrams with a frame per second over the last ``window`` seconds."""
        now = self.clock() if now is None else now
        n = 0
        for t in reversed(self._arrivals):
            if now - t > window:
                break
            n += 1
        return n / window

    # -- tracker side (worker thread, or the loop when not threaded) --------------------------

    def _work(self) -> None:
        loop = self._loop
        assert loop is not None
        while True:
            item = self._slot.take()
            if item is None:
                if self._slot.closed:
                    return
                continue
            out = self._track(item)
            try:
                if out is not None:
                    loop.call_soon_threadsafe(self.publish, *out)
                if self.auto and self._fast_run >= FAST_RUN:
                    loop.call_soon_threadsafe(self._become_inline)
                    return
            except RuntimeError:  # loop closed during shutdown
                return

    def _track(self, item: Pending) -> tuple[dict[str, Any], EncodedFrame] | None:
        metrics, clock = self.metrics, self.clock
        start = clock()
        try:
            if item.resets != self._resets_seen:  # the source restarted: forget the subjects
                self._resets_seen = item.resets
                self.tracker.reset()
            inputs = self._only_heads(frame_to_input(item.frame))
            s0 = clock()
            result = self.tracker.update(inputs)
            metrics.tracker_seconds.observe(clock() - s0)
        except Exception:
            self._failed(item, "tracker_error")
            self.tracker.reset()
            return None
        try:
            message = frame_message(
                inputs, result, self.skeleton, received=item.received, latency_ms=0.0
            )
            encoded = EncodedFrame.encode(message, item.t0)
        except Exception:  # e.g. a NaN where JSON allows none: the tracker state is fine
            self._failed(item, "message_error")
            return None
        self._account(result)
        self._elapsed = elapsed = clock() - start
        self._fast_run = self._fast_run + 1 if elapsed <= self.budget / 2 else 0
        return message, encoded

    def _failed(self, item: Pending, reason: str) -> None:
        self.metrics.frame_dropped(reason)
        if self.ratelog.event("frame_failed", reason, logging.ERROR, frame=item.frame.frame):
            _log.exception("frame_failed_traceback", extra={"fields": {"reason": reason}})

    def _only_heads(self, inputs: FrameInput) -> FrameInput:
        if not len(self.heads) or not len(inputs.body_ids):
            return inputs
        keep = np.isin(inputs.body_ids, self.heads)
        if keep.all():
            return inputs
        return dataclasses.replace(
            inputs,
            body_ids=inputs.body_ids[keep],
            body_positions=inputs.body_positions[keep],
            body_rotations=inputs.body_rotations[keep],
        )

    def _account(self, result: TrackResult) -> None:
        metrics = self.metrics
        self.frames_tracked += 1
        if result.reinitializations:
            metrics.reinitializations.inc(result.reinitializations)
        metrics.markers_unlabeled.set(len(result.unlabeled))
        states = {}
        for subj in result.subjects:
            state = _STATE_NAMES.get(int(subj.state), "unknown")
            states[subj.subject_id] = state
            if self.subject_states.get(subj.subject_id) != state:
                metrics.set_subject_state(subj.subject_id, state)
                log_event(
                    _log, "subject_state", subject=subj.subject_id, state=state, frame=result.frame
                )
        self.subject_states = states
