"""Format a :class:`~protocol.frames.Frame` as a DTrack datagram: the inverse of the parser.

Numbers use DTrack's own formats (``%.3f`` positions and qualities, ``%.6f`` rotations and
``ts``, ``%.4f`` Euler angles, ``%.3e`` covariances, ``%.2f`` joystick values, ``%d`` ids and
counts); lines end with CR LF and no NUL follows, as a real controller sends them. One space
separates the items of a line (``[..][..] [..][..]``), as in real captures.

Line order: ``Frame.line_order`` when the frame came from the parser (so odd orders round-trip
byte for byte), else the canonical DTrack order. Data whose line type is missing from
``line_order`` is appended in canonical order, so nothing is silently dropped.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol.frames import (
    Finger,
    Flystick,
    Frame,
    Mat3,
    MeasurementTool,
    Vec3,
)

__all__ = ["CANONICAL_ORDER", "FORMATTERS", "format_frame"]

Formatter = Callable[[Frame], str]


def _pos(p: Vec3) -> str:
    return f"{p[0]:.3f} {p[1]:.3f} {p[2]:.3f}"


def _ang(a: Vec3) -> str:
    return f"{a[0]:.4f} {a[1]:.4f} {a[2]:.4f}"


def _rot(r: Mat3) -> str:
    """Row-major ``R[i][j]`` → the wire's column-wise ``b0 … b8``."""
    (a, b, c), (d, e, f), (g, h, i) = r
    return f"{a:.6f} {d:.6f} {g:.6f} {b:.6f} {e:.6f} {h:.6f} {c:.6f} {f:.6f} {i:.6f}"


def _line(keyword: str, counts: str, items: list[str]) -> str:
    return f"{keyword} {counts} {' '.join(items)}" if items else f"{keyword} {counts}"


def _masks(buttons: tuple[bool, ...]) -> list[str]:
    """Buttons → ``ceil(n/32)`` integer masks (button j = bit j % 32 of mask j // 32)."""
    masks = [0] * ((len(buttons) + 31) // 32)
    for j, pressed in enumerate(buttons):
        if pressed:
            masks[j >> 5] |= 1 << (j & 31)
    return [str(m) for m in masks]


def _mask(buttons: tuple[bool, ...]) -> int:
    return sum(1 << j for j, pressed in enumerate(buttons) if pressed)


def _format_fr(f: Frame) -> str:
    return f"fr {f.frame}"


def _format_ts(f: Frame) -> str:
    return f"ts {f.timestamp if f.timestamp is not None else -1.0:.6f}"


def _format_ts2(f: Frame) -> str:
    t = f.ts2
    return "ts2 0 0 0" if t is None else f"ts2 {t.sec} {t.usec} {t.latency_usec}"


def _format_6dcal(f: Frame) -> str:
    return f"6dcal {f.calibrated_bodies or 0}"


def _format_6d(f: Frame) -> str:
    items = [
        f"[{b.id} {b.quality:.3f}][{_pos(b.position)} {_ang(b.angles)}][{_rot(b.rotation)}]"
        for b in f.bodies
    ]
    return _line("6d", str(len(items)), items)


def _format_6dcov(f: Frame) -> str:
    items = [
        f"[{c.id} {_pos(c.reference)}][{' '.join(f'{v:.3e}' for v in c.upper)}]"
        for c in f.covariances
    ]
    return _line("6dcov", str(len(items)), items)


def _flystick_old(s: Flystick) -> str:
    pos = _pos(s.position) if s.angles is None else f"{_pos(s.position)} {_ang(s.angles)}"
    return f"[{s.id} {s.quality:.3f} {_mask(s.buttons)}][{pos}][{_rot(s.rotation)}]"


def _format_6df(f: Frame) -> str:
    return _line("6df", str(len(f.flysticks)), [_flystick_old(s) for s in f.flysticks])


def _flystick(s: Flystick) -> str:
    controls = " ".join([*_masks(s.buttons), *(f"{j:.2f}" for j in s.joystick)])
    return (
        f"[{s.id} {s.quality:.3f} {len(s.buttons)} {len(s.joystick)}]"
        f"[{_pos(s.position)}][{_rot(s.rotation)}][{controls}]"
    )


def _format_6df2(f: Frame) -> str:
    ncal = f.calibrated_flysticks
    counts = f"{len(f.flysticks) if ncal is None else ncal} {len(f.flysticks)}"
    return _line("6df2", counts, [_flystick(s) for s in f.flysticks])


def _tool_old(t: MeasurementTool) -> str:
    return f"[{t.id} {t.quality:.3f} {_mask(t.buttons)}][{_pos(t.position)}][{_rot(t.rotation)}]"


def _format_6dmt(f: Frame) -> str:
    return _line("6dmt", str(len(f.measurement_tools)), [_tool_old(t) for t in f.measurement_tools])


def _tool(t: MeasurementTool) -> str:
    cov = " ".join(f"{c:.3e}" for c in (t.covariance or (0.0,) * 6))
    return (
        f"[{t.id} {t.quality:.3f} {len(t.buttons)} {t.radius or 0.0:.3f}]"
        f"[{_pos(t.position)}][{_rot(t.rotation)}][{' '.join(_masks(t.buttons))}][{cov}]"
    )


def _format_6dmt2(f: Frame) -> str:
    tools = f.measurement_tools
    ncal = f.calibrated_measurement_tools
    counts = f"{len(tools) if ncal is None else ncal} {len(tools)}"
    return _line("6dmt2", counts, [_tool(t) for t in tools])


def _format_6dmtr(f: Frame) -> str:
    refs = f.measurement_references
    ncal = f.calibrated_measurement_references
    counts = f"{len(refs) if ncal is None else ncal} {len(refs)}"
    items = [f"[{r.id} {r.quality:.3f}][{_pos(r.position)}][{_rot(r.rotation)}]" for r in refs]
    return _line("6dmtr", counts, items)


def _format_glcal(f: Frame) -> str:
    return f"glcal {f.calibrated_hands or 0}"


def _finger(g: Finger) -> str:
    return (
        f"[{_pos(g.position)}][{_rot(g.rotation)}]"
        f"[{g.tip_radius:.3f} {g.outer_length:.3f} {g.outer_middle_angle:.4f}"
        f" {g.middle_length:.3f} {g.middle_inner_angle:.4f} {g.inner_length:.3f}]"
    )


def _format_gl(f: Frame) -> str:
    items = [
        f"[{h.id} {h.quality:.3f} {h.side} {len(h.fingers)}][{_pos(h.position)}]"
        f"[{_rot(h.rotation)}]{''.join(_finger(g) for g in h.fingers)}"
        for h in f.hands
    ]
    return _line("gl", str(len(items)), items)


def _format_6dj(f: Frame) -> str:
    items = [
        f"[{m.id} {len(m.joints)}]"
        + "".join(
            f"[{j.id} {j.quality:.3f}][{_pos(j.position)} {_ang(j.angles)}][{_rot(j.rotation)}]"
            for j in m.joints
        )
        for m in f.humans
    ]
    ncal = f.calibrated_humans
    counts = f"{len(items) if ncal is None else ncal} {len(items)}"
    return _line("6dj", counts, items)


def _format_6di(f: Frame) -> str:
    items = [
        f"[{b.id} {b.state} {b.error:.3f}][{_pos(b.position)}][{_rot(b.rotation)}]"
        for b in f.inertial_bodies
    ]
    return _line("6di", str(len(items)), items)


def _format_3d(f: Frame) -> str:
    items = [f"[{m.id} {m.quality:.3f}][{_pos(m.position)}]" for m in f.markers]
    return _line("3d", str(len(items)), items)


def _format_st(f: Frame) -> str:
    s = f.status
    if s is None:
        return "st 0"
    groups = [
        f"[0 3][{s.cameras} {s.tracked_bodies} {s.tracked_markers}]",
        f"[1 5][{s.camera_errors} {s.camera_warnings} {s.other_errors}"
        f" {s.other_warnings} {s.infos}]",
        f"[2 {len(s.camera_status)} 4]"
        + "".join(
            f"[{c.id} {c.reflections} {c.reflections_used} {c.max_intensity}]"
            for c in s.camera_status
        ),
    ]
    return _line("st", str(s.groups), groups[: s.groups])


#: The formatter of every line type, by keyword.
FORMATTERS: dict[str, Formatter] = {
    "fr": _format_fr,
    "ts": _format_ts,
    "ts2": _format_ts2,
    "6dcal": _format_6dcal,
    "6d": _format_6d,
    "6dcov": _format_6dcov,
    "6df": _format_6df,
    "6df2": _format_6df2,
    "6dmt": _format_6dmt,
    "6dmt2": _format_6dmt2,
    "6dmtr": _format_6dmtr,
    "glcal": _format_glcal,
    "gl": _format_gl,
    "6dj": _format_6dj,
    "6di": _format_6di,
    "3d": _format_3d,
    "st": _format_st,
}

#: The order a controller sends its lines in.
CANONICAL_ORDER = tuple(FORMATTERS)


def _present(f: Frame) -> list[str]:
    """The line types that carry data in ``f``, in canonical order."""
    flags = {
        "fr": True,
        "ts": f.timestamp is not None and f.ts2 is None,
        "ts2": f.ts2 is not None,
        "6dcal": f.calibrated_bodies is not None,
        "6d": True,  # like DTrack with 6d output enabled: "6d 0" when nothing is tracked
        "6dcov": bool(f.covariances),
        "6df": bool(f.flysticks) and f.calibrated_flysticks is None,
        "6df2": f.calibrated_flysticks is not None,
        "6dmt": bool(f.measurement_tools) and f.calibrated_measurement_tools is None,
        "6dmt2": f.calibrated_measurement_tools is not None,
        "6dmtr": f.calibrated_measurement_references is not None or bool(f.measurement_references),
        "glcal": f.calibrated_hands is not None,
        "gl": bool(f.hands),
        "6dj": f.calibrated_humans is not None or bool(f.humans),
        "6di": bool(f.inertial_bodies),
        "3d": True,
        "st": f.status is not None,
    }
    return [k for k, on in flags.items() if on]


def _order(f: Frame) -> list[str]:
    if not f.line_order:
        return [*_present(f), *[""] * len(f.unknown_lines)]
    order = list(f.line_order)
    have = set(order)
    # A replaced field whose line type is missing from line_order is still emitted.
    covered = {"6df": "6df2", "6df2": "6df", "6dmt": "6dmt2", "6dmt2": "6dmt", "ts": "ts2"}
    for k in _present(f):
        if k not in have and covered.get(k) not in have and k not in ("6d", "3d"):
            order.append(k)
    for k, on in (("6d", bool(f.bodies)), ("3d", bool(f.markers))):
        if on and k not in have:
            order.append(k)
    missing = len(f.unknown_lines) - order.count("")
    return order + [""] * max(missing, 0)


def format_frame(frame: Frame) -> bytes:
    """The datagram for ``frame``: ASCII lines, each ended by CR LF, no NUL.

    ``parse_datagram(format_frame(f)) == f`` for every frame whose numbers survive DTrack's
    formats (e.g. positions rounded to 0.001 mm).
    """
    unknown = iter(frame.unknown_lines)
    out = []
    for keyword in _order(frame):
        if keyword:
            out.append(FORMATTERS[keyword](frame))
        else:
            line = next(unknown, None)
            if line is not None:
                out.append(line.text)
    out.append("")
    return "\r\n".join(out).encode("ascii")
