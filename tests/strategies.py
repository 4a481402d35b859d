"""Shared Hypothesis strategies (protocol frames first; other parts may add theirs below).

Every number is built on DTrack's own decimal grid (``%.3f`` positions, ``%.6f`` rotations, …)
so that it survives ``format_frame``: ``parse_datagram(format_frame(f)) == f`` exactly.
"""

from __future__ import annotations

import random

from hypothesis import strategies as st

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
    hat_joystick,
)
from protocol.readers import READERS

U32 = 0xFFFFFFFF


def fixed(decimals: int, lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats with at most ``decimals`` decimals in [lo, hi] (exact under ``%.{decimals}f``)."""
    scale = 10**decimals
    return st.integers(round(lo * scale), round(hi * scale)).map(lambda n: n / scale)


def scientific() -> st.SearchStrategy[float]:
    """Floats exact under ``%.3e`` (4 significant digits)."""
    nonzero = st.builds(
        lambda sign, m, e: float(f"{sign}{m // 1000}.{m % 1000:03d}e{e}"),
        st.sampled_from(["", "-"]),
        st.integers(1000, 9999),
        st.integers(-12, 12),
    )
    return st.one_of(st.just(0.0), nonzero)


def grid_vectors(n: int, decimals: int, lo: float, hi: float) -> st.SearchStrategy[tuple]:
    """``n`` grid floats from one draw (a seed): whole frames hold dozens of these, and one
    Hypothesis draw per vector instead of per number keeps the suite fast."""
    scale = 10**decimals
    a, b = round(lo * scale), round(hi * scale)

    def build(seed: int) -> tuple[float, ...]:
        rnd = random.Random(seed)
        return tuple(rnd.randint(a, b) / scale for _ in range(n))

    zeros = tuple(0.0 for _ in range(n))
    return st.one_of(st.just(zeros), st.integers(0, 2**32).map(build))


positions = grid_vectors(3, 3, -1e5, 1e5)
angles = grid_vectors(3, 4, -180, 180)
_EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
rotations = st.one_of(
    st.just(_EYE), grid_vectors(9, 6, -1, 1).map(lambda v: (v[0:3], v[3:6], v[6:9]))
)
qualities = st.one_of(st.just(-1.0), fixed(3, 0, 1))
ids = st.integers(0, 2000)
small = st.integers(0, 5000)


def small_tuples(elements: st.SearchStrategy, max_size: int = 4) -> st.SearchStrategy[tuple]:
    return st.lists(elements, max_size=max_size).map(tuple)


bodies = st.builds(Body, ids, qualities, positions, rotations, angles)
markers = st.builds(Marker, st.integers(1, 100000), qualities, positions)
covariances = st.builds(Covariance, ids, positions, st.tuples(*[scientific()] * 21))


@st.composite
def flystick_lines(draw: st.DrawFn) -> tuple[tuple[Flystick, ...], int | None]:
    """Flysticks of one line: old ``6df`` (calibrated None) or ``6df2``."""
    n = draw(st.integers(0, 3))
    if draw(st.booleans()):  # 6df: 8 buttons from a mask, joystick from its hat bits
        sticks = []
        for i in range(n):
            mask = draw(st.integers(0, 255))
            sticks.append(
                Flystick(
                    i,
                    draw(qualities),
                    draw(positions),
                    draw(rotations),
                    tuple(bool(mask >> j & 1) for j in range(8)),
                    hat_joystick(mask),
                    draw(st.none() | angles),
                )
            )
        return tuple(sticks), None
    sticks = [
        Flystick(
            i,
            draw(qualities),
            draw(positions),
            draw(rotations),
            tuple(draw(st.lists(st.booleans(), max_size=16))),
            tuple(draw(st.lists(fixed(2, -1, 1), max_size=8))),
        )
        for i in range(n)
    ]
    return tuple(sticks), n + draw(st.integers(0, 2))


@st.composite
def tool_lines(draw: st.DrawFn) -> tuple[tuple[MeasurementTool, ...], int | None]:
    """Measurement Tools of one line: old ``6dmt`` (calibrated None) or ``6dmt2``."""
    n = draw(st.integers(0, 3))
    old = draw(st.booleans())
    tools = []
    for i in range(n):
        pose = (draw(qualities), draw(positions), draw(rotations))
        if old:
            tools.append(
                MeasurementTool(
                    i, *pose, tuple(draw(st.lists(st.booleans(), min_size=4, max_size=4)))
                )
            )
        else:
            tools.append(
                MeasurementTool(
                    i,
                    *pose,
                    tuple(draw(st.lists(st.booleans(), max_size=16))),
                    draw(fixed(3, 0, 100)),
                    draw(st.tuples(*[scientific()] * 6)),
                )
            )
    return tuple(tools), (None if old else n + draw(st.integers(0, 2)))


fingers = st.builds(
    Finger,
    positions,
    rotations,
    fixed(3, 0, 100),
    fixed(3, 0, 100),
    fixed(4, -180, 180),
    fixed(3, 0, 100),
    fixed(4, -180, 180),
    fixed(3, 0, 100),
)
hands = st.builds(
    Hand, ids, qualities, st.integers(0, 1), positions, rotations, small_tuples(fingers, 5)
)
joints = st.builds(HumanJoint, ids, qualities, positions, angles, rotations)
inertial_bodies = st.builds(
    InertialBody, ids, st.integers(0, 3), fixed(3, 0, 180), positions, rotations
)
cameras = st.builds(CameraStatus, small, small, small, st.integers(0, 10))


@st.composite
def system_status(draw: st.DrawFn) -> SystemStatus:
    groups = draw(st.integers(0, 3))
    general = [draw(small) for _ in range(3)] if groups >= 1 else [0, 0, 0]
    messages = [draw(small) for _ in range(5)] if groups >= 2 else [0] * 5
    cams = tuple(draw(st.lists(cameras, max_size=4))) if groups >= 3 else ()
    return SystemStatus(*general, *messages, cams, groups)


_keywords = st.text("abcdefghijklmnopqrstuvwxyz0123456789", min_size=1, max_size=6).filter(
    lambda k: k not in READERS
)
unknown_lines = st.builds(
    lambda k, rest: UnknownLine(k, f"{k} {rest}"),
    _keywords,
    st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=30),
)


@st.composite
def frames(draw: st.DrawFn) -> Frame:
    """Any frame the formatter can write and the parser read back unchanged."""
    timing = draw(st.sampled_from(["none", "ts", "ts2"]))
    ts2 = None
    timestamp = None
    if timing == "ts":
        timestamp = draw(fixed(6, 0, 86399.999999))
    elif timing == "ts2":
        ts2 = Ts2(
            draw(st.integers(0, U32)), draw(st.integers(0, 999999)), draw(st.integers(0, U32))
        )
        timestamp = ts2.seconds_since_midnight
    flysticks, ncal_fly = draw(flystick_lines())
    tools, ncal_tools = draw(tool_lines())
    nref = draw(st.none() | st.integers(1, 4))
    refs = ()
    if nref is not None:
        refs = tuple(
            draw(
                st.lists(
                    st.builds(
                        MeasurementReference,
                        st.integers(0, nref - 1),
                        qualities,
                        positions,
                        rotations,
                    ),
                    max_size=nref,
                )
            )
        )
    nhuman = draw(st.none() | st.integers(1, 3))
    humans = ()
    if nhuman is not None:
        humans = tuple(
            draw(
                st.lists(
                    st.builds(HumanModel, st.integers(0, nhuman - 1), small_tuples(joints, 3)),
                    max_size=nhuman,
                )
            )
        )
    return Frame(
        frame=draw(st.integers(0, U32)),
        timestamp=timestamp,
        bodies=draw(small_tuples(bodies)),
        markers=draw(small_tuples(markers, 8)),
        ts2=ts2,
        calibrated_bodies=draw(st.none() | st.integers(0, 20)),
        covariances=draw(small_tuples(covariances, 2)),
        flysticks=flysticks,
        calibrated_flysticks=ncal_fly,
        measurement_tools=tools,
        calibrated_measurement_tools=ncal_tools,
        measurement_references=refs,
        calibrated_measurement_references=nref,
        hands=draw(small_tuples(hands, 2)),
        calibrated_hands=draw(st.none() | st.integers(0, 4)),
        humans=humans,
        calibrated_humans=nhuman,
        inertial_bodies=draw(small_tuples(inertial_bodies, 2)),
        status=draw(st.none() | system_status()),
        unknown_lines=draw(small_tuples(unknown_lines, 2)),
    )


def typical_frames(n_bodies: int = 1, n_markers: int = 18) -> st.SearchStrategy[Frame]:
    """Frames shaped like the tracker's input: ``fr``, ``ts``, ``6d`` heads and ``3d`` markers."""
    return st.builds(
        Frame,
        frame=st.integers(0, U32),
        timestamp=fixed(6, 0, 86399.999999),
        bodies=st.lists(bodies, min_size=n_bodies, max_size=n_bodies).map(tuple),
        markers=st.lists(markers, min_size=n_markers, max_size=n_markers).map(tuple),
    )
