"""Lab Streaming Layer outlet (``serve --lsl``): one LSL stream per tracked person.

Labs record somtrack next to EEG or eye tracking with LabRecorder. Each subject (``body-<id>``)
gets its own stream, created when the subject first appears:

- name ``somtrack <subject>``, type ``Mocap``, ``source_id`` ``somtrack-<host>-<subject>`` (stable,
  so LabRecorder re-attaches after a restart), irregular rate unless ``nominal_rate`` is given;
- channels (double64): ``<joint>_x``, ``<joint>_y``, ``<joint>_z`` for every skeleton joint in
  skeleton order, then ``frame`` (the DTrack frame counter); positions in millimetres in DTrack
  room coordinates (right-handed, Z up), NaN where the joint is ``missing``;
- the description holds channel labels, units and types (XDF mocap conventions), the skeleton
  segments and the coordinate frame.

Timestamps: each sample is stamped on the LSL clock with the time DTrack measured it, not the
time we got it. :class:`ClockMap` maps DTrack's ``ts`` (seconds since midnight, controller
clock) to the LSL clock with an offset ``lsl_receipt - ts`` taken as the minimum over a sliding
window: the minimum is the frame that met the least network and scheduling delay, so jitter
is not copied into the timestamps, while the window lets the offset follow clock drift. Frames
without ``ts`` are stamped at receipt (``local_clock() - latency``).

``publish`` calls ``push_sample`` directly: liblsl copies the sample into its own buffer and
never waits for consumers, so it does not block the event loop.
"""

from __future__ import annotations

import math
import socket
from collections import deque
from collections.abc import Callable
from typing import Any

import pylsl

from service.tracking.skeleton import Skeleton

DAY = 86400.0


class ClockMap:
    """DTrack ``ts`` (seconds since midnight) -> LSL clock seconds.

    ``window`` frames of ``receipt - ts`` are kept; the offset is their minimum (a monotonic
    deque gives it in O(1)). ``ts`` wrapping at midnight adds a day.
    """

    def __init__(self, window: int = 512) -> None:
        self.window = window
        self._days = 0.0
        self._last_ts: float | None = None
        self._n = 0
        self._mins: deque[tuple[int, float]] = deque()  # (index, offset), offsets increasing

    def unwrap(self, ts: float) -> float:
        if self._last_ts is not None and ts < self._last_ts - DAY / 2:
            self._days += DAY
        self._last_ts = ts
        return ts + self._days

    def map(self, ts: float, receipt: float) -> float:
        """The LSL time of a frame DTrack stamped ``ts`` and we received at ``receipt`` (LSL)."""
        t = self.unwrap(ts)
        offset = receipt - t
        while self._mins and self._mins[-1][1] >= offset:
            self._mins.pop()
        self._mins.append((self._n, offset))
        while self._mins[0][0] <= self._n - self.window:
            self._mins.popleft()
        self._n += 1
        return t + self._mins[0][1]


def channel_labels(skeleton: Skeleton) -> list[str]:
    return [f"{j}_{axis}" for j in skeleton.joints for axis in "xyz"] + ["frame"]


class LslSink:
    """A :class:`service.sinks.FrameSink` with one LSL outlet per subject (module docstring)."""

    name = "lsl"

    def __init__(
        self,
        skeleton: Skeleton,
        *,
        source_prefix: str | None = None,
        nominal_rate: float = pylsl.IRREGULAR_RATE,
        clock: Callable[[], float] = pylsl.local_clock,
        window: int = 512,
    ) -> None:
        self.skeleton = skeleton
        self.source_prefix = source_prefix or f"somtrack-{socket.gethostname()}"
        self.nominal_rate = nominal_rate
        self.clock = clock
        self.outlets: dict[str, pylsl.StreamOutlet] = {}
        self.clock_map = ClockMap(window)  # one DTrack clock for all subjects
        self.samples = 0
        self._labels = channel_labels(skeleton)

    async def start(self) -> None:
        return None

    async def close(self) -> None:
        self.outlets.clear()  # liblsl closes an outlet when it is collected

    def source_id(self, subject: str) -> str:
        return f"{self.source_prefix}-{subject}"

    def stream_info(self, subject: str) -> pylsl.StreamInfo:
        info = pylsl.StreamInfo(
            f"somtrack {subject}",
            "Mocap",
            len(self._labels),
            self.nominal_rate,
            pylsl.cf_double64,
            self.source_id(subject),
        )
        desc = info.desc()
        channels = desc.append_child("channels")
        for label in self._labels:
            ch = channels.append_child("channel")
            ch.append_child_value("label", label)
            if label == "frame":
                ch.append_child_value("unit", "count")
                ch.append_child_value("type", "FrameNumber")
                continue
            joint, axis = label.rsplit("_", 1)
            ch.append_child_value("marker", joint)
            ch.append_child_value("type", f"Position{axis.upper()}")
            ch.append_child_value("unit", "millimeters")
        setup = desc.append_child("setup")
        setup.append_child_value("subject", subject)
        setup.append_child_value("skeleton", self.skeleton.name)
        frame = setup.append_child("coordinate_frame")
        frame.append_child_value("name", "DTrack room")
        frame.append_child_value("handedness", "right")
        frame.append_child_value("up", "+z")
        frame.append_child_value("unit", "millimeters")
        segments = setup.append_child("segments")
        for parent, child in self.skeleton.segment_names:
            seg = segments.append_child("segment")
            seg.append_child_value("parent", parent)
            seg.append_child_value("child", child)
        acq = desc.append_child("acquisition")
        acq.append_child_value("manufacturer", "somtrack")
        acq.append_child_value("model", "ART DTrack, labeled by somtrack")
        return info

    def sample(self, subject: dict[str, Any], frame: int) -> list[float]:
        """The channel values of one subject in one frame (NaN where no position)."""
        values: list[float] = []
        joints = subject.get("joints", {})
        for name in self.skeleton.joints:
            pos = joints.get(name, {}).get("position")
            values.extend([math.nan] * 3 if pos is None else (float(v) for v in pos))
        values.append(float(frame))
        return values

    def publish(self, message: dict[str, Any], payload: bytes) -> None:
        subjects = message.get("subjects") or ()
        if not subjects:
            return
        receipt = self.clock() - float(message.get("latency_ms") or 0.0) / 1000.0
        ts = message.get("timestamp")
        stamp = receipt if ts is None else self.clock_map.map(float(ts), receipt)
        frame = int(message.get("frame", -1))
        for subject in subjects:
            sid = str(subject["id"])
            outlet = self.outlets.get(sid)
            if outlet is None:
                outlet = self.outlets[sid] = pylsl.StreamOutlet(self.stream_info(sid))
            outlet.push_sample(self.sample(subject, frame), stamp)
            self.samples += 1
