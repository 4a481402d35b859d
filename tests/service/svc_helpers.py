"""Shared pieces of the service tests: a fake tracker, datagram builders, a running service."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import urllib.request
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np

from protocol import Body, Frame, Marker, format_frame
from service.app import Service
from service.config import Settings, load_settings
from service.schema import SCHEMA_FILE
from service.tracking.skeleton import Skeleton, load_skeleton
from service.tracking.types import FrameInput, SubjectResult, SubjectState, TrackResult

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
SCHEMA = json.loads(Path(SCHEMA_FILE).read_text(encoding="utf-8"))
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def validate(message: dict[str, Any]) -> None:
    VALIDATOR.validate(message)


class FakeTracker:
    """Labels markers in datagram order as joints 1..; one subject per tracked body."""

    def __init__(self, skeleton: Skeleton, *, fail_on: int | None = None) -> None:
        self.skeleton = skeleton
        self.fail_on = fail_on
        self.updates = 0
        self.resets = 0

    def update(self, frame: FrameInput) -> TrackResult:
        self.updates += 1
        if self.fail_on is not None and frame.frame == self.fail_on:
            raise RuntimeError("boom")
        n_joints = self.skeleton.n_joints
        subjects = []
        n = len(frame.markers)
        used = min(n, n_joints - 1)
        for k, body_id in enumerate(frame.body_ids):
            positions = np.full((n_joints, 3), np.nan)
            positions[0] = frame.body_positions[k]
            index = np.full(n_joints, -1, np.int64)
            status = np.full(n_joints, 2, np.int64)
            status[0] = 0
            if k == 0:
                index[1 : used + 1] = np.arange(used)
                positions[1 : used + 1] = frame.markers[:used]
                status[1 : used + 1] = 0
            subjects.append(
                SubjectResult(
                    body_id=int(body_id),
                    state=SubjectState.TRACKING,
                    confidence=1.0,
                    positions=positions,
                    marker_index=index,
                    status=status,
                    joint_confidence=np.ones(n_joints),
                )
            )
        unlabeled = np.arange(used, n, dtype=np.int64) if len(frame.body_ids) else np.arange(n)
        return TrackResult(frame=frame.frame, subjects=subjects, unlabeled=unlabeled)

    def reset(self) -> None:
        self.resets += 1


def make_datagram(fr: int, *, n_markers: int = 3, bodies: tuple[int, ...] = (1,)) -> bytes:
    frame = Frame(
        frame=fr,
        timestamp=fr / 100.0,
        bodies=tuple(
            Body(id=b, quality=1.0, position=(100.0 * b, 0.0, 1700.0), rotation=IDENTITY)
            for b in bodies
        ),
        markers=tuple(
            Marker(id=i + 1, quality=1.0, position=(float(i), float(fr), 1000.0))
            for i in range(n_markers)
        ),
    )
    return format_frame(frame)


def service_settings(**overrides: Any) -> Settings:
    base = {"udp": "127.0.0.1:0", "http": "127.0.0.1:0", "tracker": "paper", "rcvbuf": 0}
    base.update(overrides)
    return load_settings(None, base, environ={})


@contextlib.asynccontextmanager
async def running_service(**overrides: Any) -> AsyncIterator[Service]:
    skeleton = load_skeleton(overrides.pop("skeleton", "paper-19"))
    tracker = overrides.pop("fake_tracker", None) or FakeTracker(skeleton)
    service = Service(service_settings(**overrides), tracker=tracker)
    async with service:
        yield service


class UdpSender:
    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)

    def close(self) -> None:
        self.sock.close()


async def http_get(url: str, headers: dict[str, str] | None = None) -> tuple[int, str]:
    def get() -> tuple[int, str]:
        req = urllib.request.Request(url, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=5) as resp:
                return resp.status, resp.read().decode()
        except urllib.error.HTTPError as exc:
            return exc.code, exc.read().decode()

    return await asyncio.to_thread(get)


def metric(text: str, name: str, **labels: str) -> float:
    """The value of one sample in Prometheus text (0 when absent)."""
    want = name
    if labels:
        want += "{" + ",".join(f'{k}="{v}"' for k, v in sorted(labels.items())) + "}"
    for line in text.splitlines():
        if line.startswith(want + " "):
            return float(line.split()[-1])
    return 0.0


def client(url: str, **kwargs: Any) -> Any:
    """A websockets client that buffers everything (tests do not always drain it)."""
    from websockets.asyncio.client import connect

    kwargs.setdefault("max_queue", None)
    kwargs.setdefault("close_timeout", 2)
    return connect(url, **kwargs)
