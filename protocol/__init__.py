"""The DTrack wire format, sans-I/O: bytes in, frozen dataclasses out, and back.

    from protocol import parse_datagram, format_frame, Frame, Body, Marker, ProtocolError

``parse_datagram`` is strict (like the official SDK, any malformed line rejects the datagram),
``parse_datagram_lenient`` keeps the good lines and reports the bad ones, and
:class:`Receiver` turns a stream of datagrams into events and counters without ever raising.
"""

from __future__ import annotations

from protocol.errors import (
    BlockError,
    CountError,
    DatagramError,
    DatagramTooLargeError,
    EmptyDatagramError,
    IdError,
    LineError,
    MissingFrameCounterError,
    NonAsciiError,
    NumberError,
    ProtocolError,
)
from protocol.formatter import format_frame
from protocol.frames import (
    Body,
    CameraStatus,
    Covariance,
    Finger,
    Flystick,
    Frame,
    Hand,
    HumanJoint,
    HumanModel,
    InertialBody,
    Marker,
    MeasurementReference,
    MeasurementTool,
    SystemStatus,
    Ts2,
    UnknownLine,
)
from protocol.parser import (
    MAX_DATAGRAM,
    Issue,
    ParseResult,
    padded_bodies,
    parse_datagram,
    parse_datagram_lenient,
)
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
    ReceiverStats,
    peek_frame_counter,
)

__all__ = [
    "MAX_DATAGRAM",
    "BlockError",
    "Body",
    "CameraStatus",
    "CountError",
    "Covariance",
    "DatagramError",
    "DatagramRejected",
    "DatagramTooLargeError",
    "DuplicateFrame",
    "EmptyDatagramError",
    "Event",
    "Finger",
    "Flystick",
    "Frame",
    "FrameCounterReset",
    "FrameReceived",
    "FrameReordered",
    "FrameSkipped",
    "FramesMissed",
    "Hand",
    "HumanJoint",
    "HumanModel",
    "IdError",
    "InertialBody",
    "Issue",
    "LineError",
    "LineRejected",
    "Marker",
    "MeasurementReference",
    "MeasurementTool",
    "MissingFrameCounterError",
    "NonAsciiError",
    "NumberError",
    "ParseResult",
    "ProtocolError",
    "Receiver",
    "ReceiverStats",
    "SystemStatus",
    "Ts2",
    "UnknownLine",
    "format_frame",
    "padded_bodies",
    "parse_datagram",
    "parse_datagram_lenient",
    "peek_frame_counter",
]
