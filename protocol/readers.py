"""One small reader per DTrack line type, picked from :data:`READERS` by the first token.

A reader gets the text after ``"<keyword> "`` and stores what it found in a dict of
:class:`~protocol.frames.Frame` fields. It signals malformed input by raising
:class:`LineFault` (or by letting a ``ValueError`` from ``int()``/``float()`` escape, which the
parser turns into a :class:`~protocol.errors.NumberError` with the offending token).

Semantics follow the official DTrackSDK: extra values inside a block and text after the last
expected block are ignored; a block runs from a ``[`` to the next ``]``; ids, counts and
per-item limits are checked as the SDK checks them. One deliberate difference: blocks are
looked for *within their line* (the SDK searches the rest of the datagram).

The ``6d`` and ``3d`` readers have a fast path for DTrack's canonical layout (see
:func:`_fixed_items`); any other layout, and every error, goes through the plain
block-by-block reader, which the tests check the fast path against.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from itertools import repeat
from typing import Any

from protocol.builders import new_body, new_markers
from protocol.errors import BlockError, CountError, IdError, LineError, NumberError
from protocol.frames import (
    ZERO3,
    Body,
    CameraStatus,
    Covariance,
    Finger,
    Flystick,
    Hand,
    HumanJoint,
    HumanModel,
    InertialBody,
    Marker,
    Mat3,
    MeasurementReference,
    MeasurementTool,
    SystemStatus,
    Ts2,
    Vec3,
    hat_joystick,
)

__all__ = ["MAX_COUNT", "READERS", "Fields", "LineFault", "Reader"]

#: SDK limits (``DTrackDataTypes.hpp``).
MAX_FLYSTICK_BUTTONS = 16
MAX_FLYSTICK_JOYSTICKS = 8
MAX_MEATOOL_BUTTONS = 16
MAX_FINGERS = 5
MAX_HUMAN_JOINTS = 200
_U32 = 0xFFFFFFFF
#: Counts and ids above this are rejected: a datagram under 64 KiB cannot list more items, and
#: the calibrated counts size vectors (``padded_bodies``), so they must stay small.
MAX_COUNT = 0xFFFF

# A block runs from a "[" to the next "]", as the SDK's strchr() finds it (a stray "[" inside
# stays in the block and fails its number conversion, as in the SDK).
_BLOCK = re.compile(r"\[([^\]]*)\]")
# Values per block of one item in DTrack's canonical layout (what the SDK reads, no extras).
_LAYOUT_3D = (2, 3)
_LAYOUT_6D = (2, 6, 9)


def _fixed_items(rest: str, layout: tuple[int, ...]) -> list[str] | None:
    """The tokens of ``rest`` when it is a count and exactly that many items laid out as
    ``layout`` (values per block), else ``None``. ``tokens[0]`` is the count, item k starts
    at ``1 + k * width``; brackets are tokens of their own.

    One C-level ``split`` tokenises the line and a few slice comparisons prove the layout:
    each block holds exactly its values, whatever the spacing between items. That is about
    twice as fast as a regex over the line.
    """
    toks = rest.replace("[", " [ ").replace("]", " ] ").split()
    width = sum(layout) + 2 * len(layout)
    try:
        n = int(toks[0])
    except (ValueError, IndexError):
        return None
    if not 0 < n <= MAX_COUNT or len(toks) != 1 + width * n:
        return None
    opening, closing = ["["] * n, ["]"] * n
    pos = 1
    for k in layout:
        if toks[pos::width] != opening or toks[pos + k + 1 :: width] != closing:
            return None
        pos += k + 2
    return toks


Fields = dict[str, Any]
Reader = Callable[[str, Fields], None]


class LineFault(Exception):
    """Raised by a reader: the error class to report, a message and the offending token."""

    def __init__(self, cls: type[LineError], message: str, token: str | None = None) -> None:
        super().__init__(message)
        self.cls = cls
        self.message = message
        self.token = token


# --- small helpers shared by the readers -------------------------------------------------------


def _header(rest: str, n: int) -> tuple[list[str], list[str]]:
    """Split a line's tail into its ``n`` leading counts and its ``[...]`` block contents."""
    i = rest.find("[")
    head = (rest if i < 0 else rest[:i]).split()
    if len(head) < n:
        raise LineFault(CountError, f"expected {n} number(s) after the keyword, found {len(head)}")
    return head, ([] if i < 0 else _BLOCK.findall(rest, i))


def _first(rest: str) -> str:
    """The single value of a one-number line (``fr``, ``ts``, ``6dcal``, ``glcal``)."""
    head = rest.split(None, 1)
    token = head[0].partition("[")[0] if head else ""
    if not token:
        raise LineFault(CountError, "expected a number after the keyword")
    return token


def _count(token: str, limit: int = MAX_COUNT) -> int:
    """A non-negative count (or id), ``ValueError`` when not an integer."""
    n = int(token)
    if not 0 <= n <= limit:
        raise LineFault(CountError, f"count or id out of range 0..{limit}", token)
    return n


def _u32(token: str) -> int:
    n = int(token)
    if not 0 <= n <= _U32:
        raise LineFault(NumberError, "not an unsigned 32-bit integer", token)
    return n


def _need_blocks(blocks: list[str], n: int, what: str) -> None:
    if len(blocks) < n:
        raise LineFault(CountError, f"expected {n} {what} blocks, found {len(blocks)}")


def _values(block: str, n: int, what: str) -> list[str]:
    """The values of one block, at least ``n`` of them (extra values are ignored, as the SDK)."""
    parts = block.split()
    if len(parts) < n:
        raise LineFault(
            BlockError, f"{what} block needs {n} values, has {len(parts)}", f"[{block}]"
        )
    return parts


def _vec3(block: str) -> Vec3:
    p = _values(block, 3, "position")
    return (float(p[0]), float(p[1]), float(p[2]))


def _rotation(block: str) -> Mat3:
    """Column-wise ``b0 … b8`` on the wire → row-major ``R[i][j]``."""
    b = _values(block, 9, "rotation")
    return (
        (float(b[0]), float(b[3]), float(b[6])),
        (float(b[1]), float(b[4]), float(b[7])),
        (float(b[2]), float(b[5]), float(b[8])),
    )


def _check_sequential(ident: int, i: int, token: str) -> None:
    if ident != i:
        raise LineFault(IdError, f"id {ident} where {i} is required (ids must run 0..N-1)", token)


def _masks_to_buttons(masks: list[int], n: int) -> tuple[bool, ...]:
    """Button j is bit j % 32 of mask j // 32."""
    return tuple(bool(masks[j >> 5] >> (j & 31) & 1) for j in range(n))


# --- readers, one per line type ----------------------------------------------------------------


def _read_fr(rest: str, out: Fields) -> None:
    out["frame"] = _u32(_first(rest))


def _read_ts(rest: str, out: Fields) -> None:
    out["timestamp"] = float(_first(rest))


def _read_ts2(rest: str, out: Fields) -> None:
    head = _header(rest, 3)[0]
    ts2 = Ts2(_u32(head[0]), _u32(head[1]), _u32(head[2]))
    out["ts2"] = ts2
    out["timestamp"] = ts2.seconds_since_midnight


def _read_6dcal(rest: str, out: Fields) -> None:
    out["calibrated_bodies"] = _count(_first(rest))


def _read_6d(rest: str, out: Fields) -> None:
    # Fast path for the canonical layout (see _fixed_items); anything else, including every
    # error, takes the general block-by-block path.
    toks = _fixed_items(rest, _LAYOUT_6D)
    if toks:
        ids = list(map(int, toks[2::23]))
        if min(ids) >= 0 and max(ids) <= MAX_COUNT:
            out["bodies"] = tuple(
                map(_body_from_tokens, ids, repeat(toks), range(1, len(toks), 23))
            )
            return
    _read_6d_blocks(rest, out)


def _body_from_tokens(ident: int, toks: list[str], k: int) -> Body:
    """The body whose ``[`` is ``toks[k]``: ``[ id q ] [ x y z η θ φ ] [ b0 … b8 ]``."""
    v = list(map(float, toks[k + 5 : k + 11] + toks[k + 13 : k + 22]))
    return new_body(
        ident,
        float(toks[k + 2]),
        (v[0], v[1], v[2]),
        ((v[6], v[9], v[12]), (v[7], v[10], v[13]), (v[8], v[11], v[14])),
        (v[3], v[4], v[5]),
    )


def _read_6d_blocks(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 3 * n, "6d")
    bodies = []
    for k in range(0, 3 * n, 3):
        idq = _values(blocks[k], 2, "id/quality")
        pos = _values(blocks[k + 1], 3, "position")
        angles = (float(pos[3]), float(pos[4]), float(pos[5])) if len(pos) >= 6 else ZERO3
        bodies.append(
            Body(
                _count(idq[0]),
                float(idq[1]),
                (float(pos[0]), float(pos[1]), float(pos[2])),
                _rotation(blocks[k + 2]),
                angles,
            )
        )
    out["bodies"] = tuple(bodies)


def _read_6dcov(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 2 * n, "6dcov")
    items = []
    for k in range(0, 2 * n, 2):
        ref = _values(blocks[k], 4, "id/reference")
        cov = _values(blocks[k + 1], 21, "covariance")
        items.append(
            Covariance(
                _count(ref[0]),
                (float(ref[1]), float(ref[2]), float(ref[3])),
                tuple(float(c) for c in cov[:21]),
            )
        )
    out["covariances"] = tuple(items)


def _read_6df(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 3 * n, "6df")
    sticks = []
    for i in range(n):
        idqb = _values(blocks[3 * i], 3, "id/quality/buttons")
        _check_sequential(int(idqb[0]), i, idqb[0])
        mask = int(idqb[2])
        pos = _values(blocks[3 * i + 1], 3, "position")
        angles = (float(pos[3]), float(pos[4]), float(pos[5])) if len(pos) >= 6 else None
        sticks.append(
            Flystick(
                i,
                float(idqb[1]),
                (float(pos[0]), float(pos[1]), float(pos[2])),
                _rotation(blocks[3 * i + 2]),
                _masks_to_buttons([mask], 8),
                hat_joystick(mask),
                angles,
            )
        )
    out["flysticks"] = tuple(sticks)
    out["calibrated_flysticks"] = None


def _read_6df2(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 2)
    ncal, n = _count(head[0]), _count(head[1])
    if n > ncal:
        raise LineFault(CountError, f"{n} Flysticks listed but only {ncal} calibrated", head[1])
    _need_blocks(blocks, 4 * n, "6df2")
    sticks = []
    for i in range(n):
        hdr = _values(blocks[4 * i], 4, "id/quality/buttons/joysticks")
        _check_sequential(int(hdr[0]), i, hdr[0])
        nbt, nct = int(hdr[2]), int(hdr[3])
        if not (0 <= nbt <= MAX_FLYSTICK_BUTTONS and 0 <= nct <= MAX_FLYSTICK_JOYSTICKS):
            raise LineFault(IdError, f"{nbt} buttons / {nct} joystick values exceed 16 / 8", hdr[2])
        nmask = (nbt + 31) // 32
        ctl = _values(blocks[4 * i + 3], nmask + nct, "buttons/joystick")
        sticks.append(
            Flystick(
                i,
                float(hdr[1]),
                _vec3(blocks[4 * i + 1]),
                _rotation(blocks[4 * i + 2]),
                _masks_to_buttons([int(m) for m in ctl[:nmask]], nbt),
                tuple(float(c) for c in ctl[nmask : nmask + nct]),
            )
        )
    out["flysticks"] = tuple(sticks)
    out["calibrated_flysticks"] = ncal


def _read_6dmt(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 3 * n, "6dmt")
    tools = []
    for i in range(n):
        idqb = _values(blocks[3 * i], 3, "id/quality/buttons")
        _check_sequential(int(idqb[0]), i, idqb[0])
        mask = int(idqb[2])
        tools.append(
            MeasurementTool(
                i,
                float(idqb[1]),
                _vec3(blocks[3 * i + 1]),
                _rotation(blocks[3 * i + 2]),
                _masks_to_buttons([mask], 4),
            )
        )
    out["measurement_tools"] = tuple(tools)
    out["calibrated_measurement_tools"] = None


def _read_6dmt2(rest: str, out: Fields) -> None:
    # The SDK reads Ncal and then overwrites it with N; we keep both.
    head, blocks = _header(rest, 2)
    ncal, n = _count(head[0]), _count(head[1])
    _need_blocks(blocks, 5 * n, "6dmt2")
    tools = []
    for i in range(n):
        hdr = _values(blocks[5 * i], 4, "id/quality/buttons/radius")
        _check_sequential(int(hdr[0]), i, hdr[0])
        # The SDK clamps (rather than rejects) too many buttons.
        nbt = min(_count(hdr[2]), MAX_MEATOOL_BUTTONS)
        nmask = (nbt + 31) // 32
        masks = _values(blocks[5 * i + 3], nmask, "buttons")
        cov = _values(blocks[5 * i + 4], 6, "covariance")
        tools.append(
            MeasurementTool(
                i,
                float(hdr[1]),
                _vec3(blocks[5 * i + 1]),
                _rotation(blocks[5 * i + 2]),
                _masks_to_buttons([int(m) for m in masks[:nmask]], nbt),
                float(hdr[3]),
                tuple(float(c) for c in cov[:6]),
            )
        )
    out["measurement_tools"] = tuple(tools)
    out["calibrated_measurement_tools"] = ncal


def _read_6dmtr(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 2)
    ncal, n = _count(head[0]), _count(head[1])
    _need_blocks(blocks, 3 * n, "6dmtr")
    refs = []
    for k in range(0, 3 * n, 3):
        idq = _values(blocks[k], 2, "id/quality")
        ident = int(idq[0])
        if not 0 <= ident < ncal:
            raise LineFault(IdError, f"reference id {ident} outside 0..{ncal - 1}", idq[0])
        refs.append(
            MeasurementReference(
                ident, float(idq[1]), _vec3(blocks[k + 1]), _rotation(blocks[k + 2])
            )
        )
    out["measurement_references"] = tuple(refs)
    out["calibrated_measurement_references"] = ncal


def _read_glcal(rest: str, out: Fields) -> None:
    out["calibrated_hands"] = _count(_first(rest))


def _read_finger(blocks: list[str], k: int) -> Finger:
    v = _values(blocks[k + 2], 6, "finger")
    return Finger(
        _vec3(blocks[k]),
        _rotation(blocks[k + 1]),
        float(v[0]),
        float(v[1]),
        float(v[2]),
        float(v[3]),
        float(v[4]),
        float(v[5]),
    )


def _read_gl(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 3 * n, "gl")
    hands = []
    k = 0
    for _ in range(n):
        _need_blocks(blocks, k + 3, "gl")
        hdr = _values(blocks[k], 4, "id/quality/side/fingers")
        nf = int(hdr[3])
        if not 0 <= nf <= MAX_FINGERS:
            raise LineFault(IdError, f"{nf} fingers (at most {MAX_FINGERS})", hdr[3])
        _need_blocks(blocks, k + 3 + 3 * nf, "gl")
        fingers = tuple(_read_finger(blocks, k + 3 + 3 * f) for f in range(nf))
        hands.append(
            Hand(
                _count(hdr[0]),
                float(hdr[1]),
                int(hdr[2]),
                _vec3(blocks[k + 1]),
                _rotation(blocks[k + 2]),
                fingers,
            )
        )
        k += 3 + 3 * nf
    out["hands"] = tuple(hands)


def _read_6dj(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 2)
    ncal, n = _count(head[0]), _count(head[1])
    _need_blocks(blocks, n, "6dj")
    humans = []
    k = 0
    for _ in range(n):
        _need_blocks(blocks, k + 1, "6dj")
        hdr = _values(blocks[k], 2, "id/joints")
        ident, nj = int(hdr[0]), int(hdr[1])
        if not 0 <= ident < ncal:
            raise LineFault(IdError, f"human model id {ident} outside 0..{ncal - 1}", hdr[0])
        if not 0 <= nj <= MAX_HUMAN_JOINTS:
            raise LineFault(IdError, f"{nj} joints (at most {MAX_HUMAN_JOINTS})", hdr[1])
        _need_blocks(blocks, k + 1 + 3 * nj, "6dj")
        joints = []
        for j in range(k + 1, k + 1 + 3 * nj, 3):
            idq = _values(blocks[j], 2, "joint id/quality")
            pa = _values(blocks[j + 1], 6, "joint position/angles")
            joints.append(
                HumanJoint(
                    int(idq[0]),
                    float(idq[1]),
                    (float(pa[0]), float(pa[1]), float(pa[2])),
                    (float(pa[3]), float(pa[4]), float(pa[5])),
                    _rotation(blocks[j + 2]),
                )
            )
        humans.append(HumanModel(ident, tuple(joints)))
        k += 1 + 3 * nj
    out["humans"] = tuple(humans)
    out["calibrated_humans"] = ncal


def _read_6di(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 3 * n, "6di")
    items = []
    for k in range(0, 3 * n, 3):
        hdr = _values(blocks[k], 3, "id/state/error")
        items.append(
            InertialBody(
                _count(hdr[0]),
                int(hdr[1]),
                float(hdr[2]),
                _vec3(blocks[k + 1]),
                _rotation(blocks[k + 2]),
            )
        )
    out["inertial_bodies"] = tuple(items)


def _read_3d(rest: str, out: Fields) -> None:
    # Fast path for the canonical layout (see _fixed_items): numbers converted column by
    # column and Markers built by C-level loops; anything else takes the general path.
    toks = _fixed_items(rest, _LAYOUT_3D)
    if toks:
        positions = zip(
            map(float, toks[6::9]), map(float, toks[7::9]), map(float, toks[8::9]), strict=True
        )
        out["markers"] = new_markers(list(map(_u32, toks[2::9])), map(float, toks[3::9]), positions)
        return
    _read_3d_blocks(rest, out)


def _read_3d_blocks(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    n = _count(head[0])
    _need_blocks(blocks, 2 * n, "3d")
    markers = []
    for k in range(0, 2 * n, 2):
        idq = _values(blocks[k], 2, "id/quality")
        markers.append(Marker(_u32(idq[0]), float(idq[1]), _vec3(blocks[k + 1])))
    out["markers"] = tuple(markers)


_ST_GROUP_SIZES = (3, 5, 3)


def _read_st(rest: str, out: Fields) -> None:
    head, blocks = _header(rest, 1)
    ngrp = min(_count(head[0]), 3)  # the SDK ignores future status groups
    values: list[int] = [0] * 8
    cameras: list[CameraStatus] = []
    k = 0
    for g in range(ngrp):
        _need_blocks(blocks, k + 1, "st")
        hdr = _values(blocks[k], 3 if g == 2 else 2, "status group")
        if int(hdr[0]) != g:
            raise LineFault(IdError, f"status group {hdr[0]} where {g} is required", hdr[0])
        if int(hdr[-1]) < _ST_GROUP_SIZES[g]:
            raise LineFault(
                BlockError, f"status group {g} needs {_ST_GROUP_SIZES[g]} values", hdr[-1]
            )
        if g < 2:
            _need_blocks(blocks, k + 2, "st")
            vals = _values(blocks[k + 1], _ST_GROUP_SIZES[g], "status")
            start = 0 if g == 0 else 3
            for j in range(_ST_GROUP_SIZES[g]):
                values[start + j] = int(vals[j])
            k += 2
        else:
            ncam = _count(hdr[1])
            _need_blocks(blocks, k + 1 + ncam, "st")
            for c in range(k + 1, k + 1 + ncam):
                v = _values(blocks[c], 4, "camera status")
                cameras.append(CameraStatus(int(v[0]), int(v[1]), int(v[2]), int(v[3])))
            k += 1 + ncam
    c, b, m, ce, cw, oe, ow, inf = values
    out["status"] = SystemStatus(c, b, m, ce, cw, oe, ow, inf, tuple(cameras), ngrp)


#: The reader of every line type the official SDK parses, by keyword.
READERS: dict[str, Reader] = {
    "fr": _read_fr,
    "ts": _read_ts,
    "ts2": _read_ts2,
    "6dcal": _read_6dcal,
    "6d": _read_6d,
    "6dcov": _read_6dcov,
    "6df": _read_6df,
    "6df2": _read_6df2,
    "6dmt": _read_6dmt,
    "6dmt2": _read_6dmt2,
    "6dmtr": _read_6dmtr,
    "glcal": _read_glcal,
    "gl": _read_gl,
    "6dj": _read_6dj,
    "6di": _read_6di,
    "3d": _read_3d,
    "st": _read_st,
}
