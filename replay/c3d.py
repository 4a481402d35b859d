"""C3D motion-capture files as DTrack input: marker maps, head body, resampling, placement.

A C3D file is read with ezc3d (never by hand). A *marker map* (TOML, ``replay/maps/*.toml``) says
which labels become which skeleton joints, which four markers form the head 6DOF body and which
other labels are emitted as unlabeled distractors; see ``replay/maps/vicon.toml`` for the format.
:func:`pick_map` chooses the shipped map that covers a file's labels when none is given.

The result is a :class:`~replay.stream.Take`: joints first (in skeleton order), then extras and
fragments (labels ``None``); invalid samples (NaN, all-zero, residual < 0) are NaN, so they are
simply absent from the stream. Units are converted to mm; C3D files here are z-up.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from replay.body import JOINTS, FloatArray
from replay.stream import Take, apply_placement, place_transform

_AXES = {"x": 0, "y": 1, "z": 2}
_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_FRAGMENT = re.compile(r"^\*\d+$")
HEAD_BODY_ID = 0
VOLUME_MM = (2800.0, 3800.0)


class C3DError(ValueError):
    """A C3D file or marker map that cannot be used; the message names the file and problem."""


@dataclass(frozen=True, slots=True)
class MarkerMap:
    """A parsed marker map.

    head : the four head labels (left-front, right-front, left-back, right-back)
    head_offset : (3,) mm, the body origin relative to the head markers' centroid, head frame
    head_axes : (3, 3) rows = the body axes that point right, forward, up (as in skeletons)
    joints : joint name -> candidate labels, first present wins
    extras : labels emitted as unlabeled distractors
    fragments : also emit unlabeled fragments (``*N``)
    up : the file's vertical axis (``"+z"``, or e.g. ``"+y"`` for y-up captures)
    """

    name: str
    description: str
    head: tuple[str, str, str, str]
    head_offset: FloatArray
    head_axes: FloatArray
    joints: dict[str, tuple[str, ...]]
    extras: tuple[str, ...]
    fragments: bool
    up: str = "+z"

    def resolve(self, labels: list[str]) -> dict[str, int] | None:
        """joint (and ``head:k``) -> index into ``labels``; None if any of them is missing."""
        index = {bare_label(lab): i for i, lab in enumerate(labels)}
        out: dict[str, int] = {}
        for k, lab in enumerate(self.head):
            if lab not in index:
                return None
            out[f"head:{k}"] = index[lab]
        for joint, cands in self.joints.items():
            found = [index[c] for c in cands if c in index]
            if not found:
                return None
            out[joint] = found[0]
        return out


def bare_label(label: str) -> str:
    """``"Male:LSHO"`` -> ``"LSHO"``: the subject prefix of CMU/HDM05 labels dropped."""
    return label.rsplit(":", 1)[-1].strip()


def _axis(text: str, where: str) -> FloatArray:
    m = re.fullmatch(r"([+-])([xyz])", str(text).strip())
    if not m:
        raise C3DError(f"{where}: axis must be one of +x -x +y -y +z -z, got {text!r}")
    v = np.zeros(3)
    v[_AXES[m.group(2)]] = 1.0 if m.group(1) == "+" else -1.0
    return v


def parse_map(doc: dict[str, Any], source: str) -> MarkerMap:
    """Validate a marker-map TOML document. Raises C3DError."""
    try:
        head = doc["head"]
        markers = tuple(str(m) for m in head["markers"])
        if len(markers) != 4:
            raise C3DError(f"{source}: [head] markers needs 4 labels, got {len(markers)}")
        axes = np.stack([_axis(head.get(k, d), source) for k, d in _HEAD_DEFAULTS])
        if abs(abs(np.linalg.det(axes)) - 1.0) > 1e-9:
            raise C3DError(f"{source}: [head] right/forward/up must be three different axes")
        joints = {
            str(j): (v,) if isinstance(v, str) else tuple(str(x) for x in v)
            for j, v in doc["joints"].items()
        }
    except KeyError as exc:
        raise C3DError(f"{source}: missing key {exc.args[0]!r}") from None
    unknown = sorted(set(joints) - set(JOINTS[1:]))
    if unknown:
        raise C3DError(f"{source}: unknown joints {unknown}; known: {', '.join(JOINTS[1:])}")
    extras = doc.get("extras", {})
    return MarkerMap(
        name=str(doc.get("name", Path(source).stem)),
        description=str(doc.get("description", "")),
        head=(markers[0], markers[1], markers[2], markers[3]),
        head_offset=np.asarray(head.get("offset", [0.0, 0.0, 0.0]), np.float64),
        head_axes=axes,
        up=_up(doc.get("up", "+z"), source),
        joints=joints,
        extras=tuple(str(x) for x in extras.get("markers", [])),
        fragments=bool(extras.get("fragments", False)),
    )


_HEAD_DEFAULTS = (("right", "+x"), ("forward", "+y"), ("up", "+z"))


def _up(text: str, source: str) -> str:
    _axis(text, f"{source}: up")
    return str(text).strip()


def to_z_up(points: FloatArray, up: str) -> FloatArray:
    """(..., 3) points from a file whose vertical axis is ``up`` to z-up (a proper rotation).

    The rows are (successor of the up axis, up x that, up): for ``+y`` the new x, y, z are the
    old z, x, y.
    """
    u = _axis(up, "up")
    i = int(np.flatnonzero(u)[0])
    r0 = np.eye(3)[(i + 1) % 3]
    rot = np.stack([r0, np.cross(u, r0), u])
    out: FloatArray = points @ rot.T
    return out


def builtin_maps() -> dict[str, MarkerMap]:
    """The maps shipped in ``replay/maps``, by name."""
    folder = resources.files("replay") / "maps"
    out = {}
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            m = parse_map(tomllib.loads(entry.read_text(encoding="utf-8")), entry.name)
            out[m.name] = m
    return out


def load_map(name_or_path: str | Path) -> MarkerMap:
    """A shipped map by name (``vicon``, ``numediart``) or a TOML file by path."""
    maps = builtin_maps()
    if str(name_or_path) in maps:
        return maps[str(name_or_path)]
    path = Path(name_or_path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise C3DError(
            f"marker map {str(path)!r} is neither a shipped map ({', '.join(maps)}) "
            f"nor a readable file: {exc.strerror}"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise C3DError(f"{path}: not valid TOML: {exc}") from None
    return parse_map(doc, str(path))


def pick_map(labels: list[str], source: str = "C3D file") -> MarkerMap:
    """The shipped map that resolves every head and joint label of ``labels``. Raises C3DError."""
    for m in builtin_maps().values():
        if m.resolve(labels) is not None:
            return m
    raise C3DError(
        f"{source}: no shipped marker map fits its labels ({', '.join(labels[:8])}, ...); "
        "pass one with --map"
    )


@dataclass(frozen=True, slots=True)
class C3DData:
    """Marker trajectories of a C3D file: labels (N,), rate Hz, points (T, N, 3) mm, NaN invalid."""

    labels: list[str]
    rate: float
    points: FloatArray


def read_c3d(path: str | Path) -> C3DData:
    """Read a C3D file with ezc3d; invalid samples (NaN, exactly 0, residual < 0) become NaN."""
    import ezc3d  # a compiled extension: loaded only when a C3D file is used

    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError for unreadable files
        raise C3DError(f"{path}: cannot read as C3D: {exc}") from None
    point = c["parameters"]["POINT"]
    labels = [str(x) for x in point["LABELS"]["value"]]
    rate = float(np.asarray(point["RATE"]["value"]).ravel()[0])
    units = str(point.get("UNITS", {}).get("value", ["mm"])[0]).strip().lower() or "mm"
    if units not in _UNITS:
        raise C3DError(f"{path}: unknown POINT:UNITS {units!r} (expected mm, cm or m)")
    pts = np.asarray(c["data"]["points"][:3], np.float64).transpose(2, 1, 0) * _UNITS[units]
    res = np.asarray(c["data"]["meta_points"]["residuals"][0], np.float64).T  # (T, N)
    bad = ~np.isfinite(pts).all(axis=2) | (pts == 0).all(axis=2) | (res < 0)
    pts[bad] = np.nan
    if not rate > 0:
        raise C3DError(f"{path}: POINT:RATE is {rate}, not a frame rate")
    return C3DData(labels=labels, rate=rate, points=pts)


def resample(points: FloatArray, rate: float, new_rate: float) -> tuple[FloatArray, FloatArray]:
    """Linear resampling of (T, N, 3) ``points`` from ``rate`` to ``new_rate`` Hz.

    A sample is valid only where both bracketing source frames are valid (no bridging of gaps).
    Returns (t (T',) s, points (T', N, 3)).
    """
    n = points.shape[0]
    t = np.arange(int(np.floor((n - 1) * new_rate / rate)) + 1) / new_rate
    x = t * rate
    i0 = np.minimum(np.floor(x).astype(np.int64), n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    f = (x - i0)[:, None, None]
    out: FloatArray = points[i0] * (1 - f) + points[i1] * f  # NaN spreads from either side
    exact = f[:, 0, 0] < 1e-9
    out[exact] = points[i0[exact]]  # on a source frame, only that frame counts
    return t, out


def head_pose(map_: MarkerMap, head: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Head body position (T, 3) mm and rotation (T, 3, 3) from the four head markers (T, 4, 3).

    Subject axes: right = mean(right markers) - mean(left), forward = mean(front) - mean(back)
    made orthogonal to right, up = right x forward. ``R @ head_axes[k]`` is the k-th subject axis.
    """
    lf, rf, lb, rb = (head[:, k] for k in range(4))
    right = (rf + rb - lf - lb) / 2
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    fwd = (lf + rf - lb - rb) / 2
    fwd -= (fwd * right).sum(axis=1, keepdims=True) * right
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    up = np.cross(right, fwd)
    subject = np.stack([right, fwd, up], axis=2)  # columns: right, forward, up in room
    rot: FloatArray = subject @ map_.head_axes  # R @ axes.T = subject, axes orthogonal
    pos: FloatArray = head.mean(axis=1) + subject @ map_.head_offset
    return pos, rot


def c3d_take(
    data: C3DData,
    map_: MarkerMap,
    *,
    rate: float | None = None,
    place: str | None = None,
    seed: int = 0,
) -> Take:
    """The whole file as one :class:`Take` (see the module docstring). Raises C3DError."""
    where = map_.resolve(data.labels)
    if where is None:
        raise C3DError(f"marker map {map_.name!r} does not fit this file's labels")
    joints = [j for j in JOINTS[1:] if j in where]
    bare = [bare_label(x) for x in data.labels]
    extra_set = set(map_.extras)
    extras = [i for i, b in enumerate(bare) if b in extra_set]
    if map_.fragments:
        extras += [i for i, b in enumerate(bare) if _FRAGMENT.match(b)]
    head_cols = [where[f"head:{k}"] for k in range(4)]
    cols = [where[j] for j in joints] + extras + head_cols
    pts = data.points[:, cols]
    if map_.up != "+z":
        pts = to_z_up(pts, map_.up)
    if rate is not None and rate != data.rate:
        t, pts = resample(pts, data.rate, rate)
    else:
        t = np.arange(len(pts)) / data.rate
    body_pos, body_rot = head_pose(map_, pts[:, -4:])
    markers = pts[:, :-4]
    if place == "random":
        rng = np.random.default_rng([seed, 6])
        centre = np.nanmean(body_pos[:, :2], axis=0)
        markers[..., :2] -= centre
        body_pos[..., :2] -= centre
        heading, offset = place_transform(rng, _reach(body_pos), VOLUME_MM)
        markers, _ = apply_placement(heading, offset, markers)
        body_pos, rot = apply_placement(heading, offset, body_pos, body_rot)
        assert rot is not None
        body_rot = rot
    elif place not in (None, "center"):
        raise C3DError(f"place must be 'random', got {place!r}")
    n_extra = len(extras)
    return Take(
        t=t,
        markers=markers,
        labels=tuple(joints) + (None,) * n_extra,
        owners=(HEAD_BODY_ID,) * len(joints) + (None,) * n_extra,
        body_ids=(HEAD_BODY_ID,),
        body_positions=body_pos[:, None],
        body_rotations=body_rot[:, None],
    )


def _reach(body_pos: FloatArray) -> float:
    """mm: how far the head strays from its mean position, plus an arm's length."""
    d = np.linalg.norm(body_pos[:, :2] - np.nanmean(body_pos[:, :2], axis=0), axis=1)
    return float(np.nanmax(d, initial=0.0)) + 900.0
