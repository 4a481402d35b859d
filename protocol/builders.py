"""Fast construction of the frame dataclasses for the parser's hot paths (no I/O).

The ``3d`` line of a large frame builds hundreds of Markers per datagram. A frozen dataclass
``__init__`` stores each field through ``object.__setattr__(self, "name", value)``, about three
times the cost of storing through the slot descriptor directly; these builders do the latter
and give objects equal in every way to the normal constructor's (the classes have no
``__post_init__``). ``tests/protocol`` compares them with the normal constructors through the
round-trip properties.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import fields
from itertools import repeat
from typing import Any

from protocol.frames import Body, Frame, Marker, Mat3, Vec3

__all__ = ["new_body", "new_frame", "new_markers"]


def _slot_setters(cls: type, *names: str) -> list[Callable[[object, object], None]]:
    return [getattr(cls, name).__set__ for name in names]


_new = object.__new__
_consume: Callable[[Iterable[object]], None] = deque[object](maxlen=0).extend
_set_marker_id, _set_marker_q, _set_marker_pos = _slot_setters(Marker, "id", "quality", "position")
_set_body_id, _set_body_q, _set_body_pos, _set_body_rot, _set_body_ang = _slot_setters(
    Body, "id", "quality", "position", "rotation", "angles"
)
# (name, slot setter, default) of every Frame field; "frame" has no default but is always given.
_FRAME_FIELDS = [(f.name, getattr(Frame, f.name).__set__, f.default) for f in fields(Frame)]


def new_markers(
    ids: list[int], qualities: Iterable[float], positions: Iterable[Vec3]
) -> tuple[Marker, ...]:
    """Markers built column by column with C-level loops (map, consumed by a 0-length deque):
    no Python bytecode runs per marker."""
    markers = tuple(map(_new, repeat(Marker, len(ids))))
    _consume(map(_set_marker_id, markers, ids))
    _consume(map(_set_marker_q, markers, qualities))
    _consume(map(_set_marker_pos, markers, positions))
    return markers


def new_body(ident: int, quality: float, position: Vec3, rotation: Mat3, angles: Vec3) -> Body:
    """``Body(ident, quality, position, rotation, angles)``, faster."""
    b = _new(Body)
    _set_body_id(b, ident)
    _set_body_q(b, quality)
    _set_body_pos(b, position)
    _set_body_rot(b, rotation)
    _set_body_ang(b, angles)
    return b


def new_frame(values: dict[str, Any]) -> Frame:
    """``Frame(**values)``, faster; ``values`` must hold ``"frame"``."""
    frame = _new(Frame)
    get = values.get
    for name, setter, default in _FRAME_FIELDS:
        setter(frame, get(name, default))
    return frame
