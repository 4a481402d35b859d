"""One running ``somtrack serve``: wires receiver -> pipeline -> publisher -> web server.

Theory of operation: :meth:`Service.start` builds everything from :class:`Settings` (the
skeleton, the tracker, the sockets), opens the recording and the sinks, then tells the DTrack2
controller to start tracking. :meth:`Service.close` undoes it in reverse: controller stop first
(the source goes quiet), then the receiver and the tracker thread, then the clients get a close
frame (1001 going away), then sinks and the recording are flushed and closed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from service import __version__
from service.config import Settings
from service.http import WebServer
from service.logs import get_logger, log_event
from service.messages import hello_message
from service.metrics import Metrics
from service.pipeline import Pipeline
from service.publisher import Publisher
from service.receiver import Allowlist, UdpReceiver, make_udp_socket
from service.recorder import RotatingRecorder
from service.sinks import FrameSink, build_sinks
from service.tracking.factory import make_tracker
from service.tracking.skeleton import load_skeleton
from service.tracking.types import Tracker

_log = get_logger("service")
ALIVE_SECONDS = 0.5  # a source silent this long is reported stopped (issue 8: within 1 s)


class Service:
    """The live service. ``async with Service(settings) as svc:`` or ``start()``/``close()``."""

    def __init__(
        self,
        settings: Settings,
        *,
        tracker: Tracker | None = None,
        sinks: list[FrameSink] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self.clock = clock
        self.wall_clock = wall_clock
        self.metrics = Metrics()
        self.skeleton = load_skeleton(settings.skeleton)
        self.tracker_kind = settings.tracker_kind if tracker is None else type(tracker).__name__
        self.tracker = tracker or make_tracker(
            settings.tracker_kind, self.skeleton, rate_hz=settings.rate_hz
        )
        self.sinks = (
            build_sinks(settings, self.skeleton, self.metrics.registry) if sinks is None else sinks
        )
        self.recorder: RotatingRecorder | None = None
        self.publisher = Publisher(
            hello_message(self.skeleton),
            self.metrics,
            sinks=self.sinks,
            max_clients=settings.max_clients,
            send_buffer=settings.client_send_buffer,
            clock=clock,
        )
        self.pipeline = Pipeline(
            self.tracker,
            self.skeleton,
            self.metrics,
            self.publisher.publish,
            heads=settings.heads,
            allowlist=Allowlist(settings.allowlist),
            threaded=None if settings.tracker_thread == "auto" else bool(settings.tracker_thread),
            budget=0.3 / (settings.rate_hz or 300.0),  # 30 % of a frame period
            clock=clock,
        )
        host, port = settings.http_address
        self.web = WebServer(
            self.publisher,
            self.metrics,
            self.health,
            host=host,
            port=port,
            token=settings.token,
            allowed_origins=settings.allowed_origins,
            max_message_bytes=settings.max_message_bytes,
        )
        self.receiver: UdpReceiver | None = None
        self.controller: Any = None
        self.started_at = 0.0

    async def __aenter__(self) -> Service:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def udp_address(self) -> tuple[str, int]:
        assert self.receiver is not None, "not started"
        return self.receiver.address

    async def start(self) -> None:
        s = self.settings
        host, port = s.udp_address
        sock = make_udp_socket(
            host, port, rcvbuf=s.rcvbuf, multicast=s.multicast, interface=s.interface
        )
        if s.record is not None:
            self.recorder = RotatingRecorder(
                s.record, max_bytes=s.record_max_bytes, max_seconds=s.record_max_seconds
            )
            self.pipeline.recorder = self.recorder
        self.receiver = UdpReceiver(
            sock,
            self.pipeline.on_datagram,
            skim=self.pipeline.skim_datagram,
            clock=self.clock,
            wall_clock=self.wall_clock,
        )
        try:
            self.pipeline.start()
            await self.web.start()
            for sink in self.sinks:
                await sink.start()
            await self.receiver.start()
            if s.controller:
                from service.control import Controller

                self.controller = Controller(s.controller, s.controller_port)
                await self.controller.start_tracking(
                    output=(self.udp_address[1], s.controller_channel)
                    if s.controller_output
                    else None
                )
        except BaseException:
            await self.close()
            raise
        self.started_at = self.clock()
        log_event(
            _log,
            "service_started",
            version=__version__,
            udp=f"{self.udp_address[0]}:{self.udp_address[1]}",
            http=self.web.url,
            skeleton=self.skeleton.name,
            tracker=self.tracker_kind,
            threaded=s.tracker_thread,
        )

    async def close(self) -> None:
        if self.controller is not None:
            try:
                await self.controller.stop_tracking()
            except Exception as exc:
                log_event(_log, "controller_stop_failed", error=str(exc))
            await self.controller.close()
            self.controller = None
        if self.receiver is not None:
            await self.receiver.close()
            self.receiver = None
        await self.pipeline.close()
        await self.web.close()
        for sink in self.sinks:
            try:
                await sink.close()
            except Exception as exc:
                log_event(_log, "sink_close_failed", sink=sink.name, error=str(exc))
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        log_event(
            _log,
            "service_stopped",
            frames=self.publisher.frames_published,
            last_frame=self.pipeline.last_frame,
        )

    def health(self) -> dict[str, Any]:
        """The /healthz document."""
        now = self.clock()
        last = self.pipeline.last_datagram
        age = None if last is None else now - last
        alive = age is not None and age <= ALIVE_SECONDS
        return {
            "status": "ok" if alive else "no_source",
            "version": __version__,
            "source": {
                "alive": alive,
                "last_datagram_age_s": None if age is None else round(age, 3),
                "last_frame": self.pipeline.last_frame,
                "frame_rate_hz": round(self.pipeline.frame_rate(now), 1),
            },
            "tracker": {
                "kind": self.tracker_kind,
                "frames": self.pipeline.frames_tracked,
                "subjects": dict(self.pipeline.subject_states),
            },
            "clients": len(self.publisher.clients),
            "uptime_s": round(now - self.started_at, 1) if self.started_at else 0.0,
        }
