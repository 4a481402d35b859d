"""The user-created skeleton model (paper 4.1): joints, parent links, subchains, reference pose.

A skeleton is a tree rooted at the joint a 6DOF body gives (the head). Every other joint is one
3DOF marker. Files are TOML; two ship with the package (``paper-19``, ``paper-17``) and any path
to a ``.toml`` file works the same way::

    name = "my-skeleton"
    [head]
    joint = "head"          # the root; given by a 6DOF body
    right = "+x"            # the head body's axis that points to the subject's right
    forward = "+y"          # ... forward
    up = "+z"               # ... up
    [[joints]]
    name = "head"
    parent = ""
    tpose = [0.5, 1.0]      # normalized reference pose: x left(0)->right(1), y feet(0)->head(1)
    [[joints]]
    name = "l_shoulder"
    parent = "head"
    chain = "left_arm"      # subchain name (paper: the branches ending in an end joint)
    tpose = [0.37, 0.82]

A joint may also give ``max_bend``: the largest angle, in degrees, its limb can bend at it
(between the bone into the joint and a bone out of it; 180, the default, is no limit). The
shipped skeletons give it for the wrists, which a hand cannot fold back over.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

_AXES = {"x": 0, "y": 1, "z": 2}


class SkeletonError(ValueError):
    """A skeleton file or name that cannot be used; the message names the problem."""


@dataclass(frozen=True, slots=True)
class Skeleton:
    """A validated skeleton.

    joints : joint names, parents before children (index 0 is the root / head)
    parents : (J,) int64, parent index per joint, -1 for the root
    tpose : (J, 2) float64, normalized reference pose (x left->right, y feet->head)
    chains : subchain name -> joint indices from the head's child outwards
    head_axes : (3, 3) float64, rows are the head body's axis vectors for
        (right, forward, up) expressed in body coordinates, so ``R @ head_axes[0]`` is the
        subject's right in room coordinates
    max_bend : (J,) float64, degrees: the largest bend of the limb at each joint (180: none)
    """

    name: str
    joints: tuple[str, ...]
    parents: NDArray[np.int64]
    tpose: NDArray[np.float64]
    chains: dict[str, tuple[int, ...]]
    head_axes: NDArray[np.float64]
    max_bend: NDArray[np.float64]
    description: str = ""

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def head(self) -> int:
        """Index of the root joint (the one the head body gives)."""
        return 0

    @property
    def segments(self) -> tuple[tuple[int, int], ...]:
        """(parent, child) index pairs, one per non-root joint."""
        return tuple((int(p), c) for c, p in enumerate(self.parents) if p >= 0)

    @property
    def segment_names(self) -> tuple[tuple[str, str], ...]:
        return tuple((self.joints[p], self.joints[c]) for p, c in self.segments)

    def index(self, joint: str) -> int:
        try:
            return self.joints.index(joint)
        except ValueError:
            raise SkeletonError(
                f"unknown joint {joint!r}; skeleton {self.name!r} has {', '.join(self.joints)}"
            ) from None

    def mirror(self) -> NDArray[np.int64]:
        """(J,) index of each joint's left/right twin (``l_x`` <-> ``r_x``), itself if none."""
        out = np.arange(self.n_joints, dtype=np.int64)
        for i, name in enumerate(self.joints):
            for a, b in (("l_", "r_"), ("r_", "l_")):
                if name.startswith(a) and (b + name[2:]) in self.joints:
                    out[i] = self.joints.index(b + name[2:])
        return out

    def children(self, joint: int) -> tuple[int, ...]:
        return tuple(int(c) for c in np.flatnonzero(self.parents == joint))

    def chain_of(self) -> NDArray[np.int64]:
        """(J,) index into ``list(chains)`` of each joint's subchain, -1 for the head."""
        out = np.full(self.n_joints, -1, dtype=np.int64)
        for k, joints in enumerate(self.chains.values()):
            out[list(joints)] = k
        return out

    def mirror_chains(self) -> tuple[tuple[str, str], ...]:
        """(left, right) subchain name pairs whose first joints are ``l_x`` / ``r_x`` twins."""
        mirror = self.mirror()
        first = {chain: joints[0] for chain, joints in self.chains.items()}
        pairs = []
        for a, ja in first.items():
            for b, jb in first.items():
                if mirror[ja] == jb and self.joints[ja].startswith("l_"):
                    pairs.append((a, b))
        return tuple(pairs)


def head_frame(rotation: NDArray[np.float64], skeleton: Skeleton) -> NDArray[np.float64]:
    """(3, 3) rows = the subject's right, forward and up in room coordinates.

    rotation : (3, 3) head body rotation, ``room = R @ body + position``.
    """
    frame: NDArray[np.float64] = skeleton.head_axes @ np.asarray(rotation, np.float64).T
    return frame


def tpose_positions(
    skeleton: Skeleton,
    height: float = 1750.0,
    *,
    heading: float = 0.0,
    origin: tuple[float, float, float] | NDArray[np.float64] = (0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """(J, 3) float64, mm: the reference pose (``skeleton.tpose``) as a standing 3D T-pose.

    height : mm, the head joint's height above the floor (``tpose`` y = 1 at the head).
    heading : rad, rotation about the room's +z; at 0 the subject's right is +x, forward +y.
    origin : mm, the point on the floor between the feet (``tpose`` x = 0.5, y = 0).
    """
    if not np.isfinite(height) or height <= 0:
        raise ValueError(f"height must be a positive number of mm, got {height!r}")
    c, s = np.cos(heading), np.sin(heading)
    right = np.array([c, s, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    t = skeleton.tpose
    pose: NDArray[np.float64] = (
        np.asarray(origin, np.float64)
        + ((t[:, 0] - 0.5) * height)[:, None] * right
        + (t[:, 1] * height)[:, None] * up
    )
    return pose


def heading_rotation(skeleton: Skeleton, heading: float) -> NDArray[np.float64]:
    """(3, 3) head body rotation R for an upright subject facing ``heading`` (rad about +z).

    Built so that ``R @ skeleton.head_axes[k]`` is the subject's right / forward / up.
    """
    c, s = np.cos(heading), np.sin(heading)
    room = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rows: right, forward, up
    # R @ head_axes[k] = room[k]  for k = 0..2  <=>  R @ head_axes.T = room.T
    rot: NDArray[np.float64] = room.T @ skeleton.head_axes  # head_axes is orthogonal
    return rot


def builtin_skeletons() -> tuple[str, ...]:
    """Names of the skeletons shipped with the package."""
    folder = resources.files("service.tracking") / "skeletons"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_skeleton(name_or_path: str | Path) -> Skeleton:
    """Load a built-in skeleton by name (``paper-19``) or a TOML file by path.

    Raises SkeletonError with one line naming the problem.
    """
    text_name = str(name_or_path)
    if text_name in builtin_skeletons():
        res = resources.files("service.tracking") / "skeletons" / f"{text_name}.toml"
        return parse_skeleton(res.read_text(encoding="utf-8"), source=text_name)
    path = Path(name_or_path)
    if not path.is_file():
        raise SkeletonError(
            f"skeleton {text_name!r} is neither a built-in name "
            f"({', '.join(builtin_skeletons())}) nor a readable file"
        )
    return parse_skeleton(path.read_text(encoding="utf-8"), source=str(path))


def parse_skeleton(text: str, source: str = "<string>") -> Skeleton:
    """Parse and validate skeleton TOML text. Raises SkeletonError."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SkeletonError(f"{source}: not valid TOML: {exc}") from None
    return _build(doc, source)


def _build(doc: dict[str, Any], source: str) -> Skeleton:
    raw = doc.get("joints")
    if not isinstance(raw, list) or not raw:
        raise SkeletonError(f"{source}: no [[joints]] tables")
    head = doc.get("head", {})
    head_joint = head.get("joint", "head") if isinstance(head, dict) else "head"
    entries: dict[str, dict[str, Any]] = {}
    for i, j in enumerate(raw):
        name = j.get("name") if isinstance(j, dict) else None
        if not isinstance(name, str) or not name:
            raise SkeletonError(f"{source}: joint #{i + 1} has no name")
        if name in entries:
            raise SkeletonError(f"{source}: joint {name!r} is defined twice")
        entries[name] = j
    if head_joint not in entries:
        raise SkeletonError(f"{source}: missing head joint {head_joint!r} (set [head] joint)")
    order = _topological_order(entries, head_joint, source)
    index = {n: i for i, n in enumerate(order)}
    parents = np.array(
        [index[entries[n].get("parent") or ""] if n != head_joint else -1 for n in order],
        dtype=np.int64,
    )
    tpose = np.array([_tpose(entries[n], n, source) for n in order], dtype=np.float64)
    max_bend = np.array([_max_bend(entries[n], n, source) for n in order], dtype=np.float64)
    chains: dict[str, list[int]] = {}
    for n in order:
        chain = entries[n].get("chain")
        if n != head_joint:
            chains.setdefault(str(chain or _root_child(n, entries, head_joint)), []).append(
                index[n]
            )
    _check_chains(chains, parents, order, source)
    if len(order) < 2:
        raise SkeletonError(f"{source}: only the head joint {head_joint!r}; add marker joints")
    return Skeleton(
        name=str(doc.get("name", source)),
        joints=tuple(order),
        parents=parents,
        tpose=tpose,
        chains={k: tuple(v) for k, v in chains.items()},
        head_axes=_head_axes(head if isinstance(head, dict) else {}, source),
        description=str(doc.get("description", "")),
        max_bend=max_bend,
    )


def _topological_order(entries: dict[str, dict[str, Any]], root: str, source: str) -> list[str]:
    for name, j in entries.items():
        parent = j.get("parent") or ""
        if name == root:
            if parent:
                raise SkeletonError(f"{source}: head joint {root!r} must have no parent")
        elif not parent:
            raise SkeletonError(f"{source}: joint {name!r} has no parent (only {root!r} may)")
        elif parent not in entries:
            raise SkeletonError(f"{source}: joint {name!r} has unknown parent {parent!r}")
    # Keep the file's order where parents come first; otherwise place each joint after its parent.
    order = [root]
    placed = {root}
    progress = True
    while progress and len(order) < len(entries):
        progress = False
        for n, j in entries.items():
            if n not in placed and (j.get("parent") or "") in placed:
                order.append(n)
                placed.add(n)
                progress = True
    if len(order) != len(entries):
        stuck = sorted(set(entries) - set(order))
        raise SkeletonError(f"{source}: cycle in parent links among {', '.join(stuck)}")
    return order


def _check_chains(
    chains: dict[str, list[int]], parents: NDArray[np.int64], order: list[str], source: str
) -> None:
    """Every joint of a subchain hangs off the head or off an earlier joint of the same chain."""
    for chain, joints in chains.items():
        seen: set[int] = set()
        for j in joints:
            p = int(parents[j])
            if p != 0 and p not in seen:
                raise SkeletonError(
                    f"{source}: joint {order[j]!r} is in chain {chain!r} but its parent "
                    f"{order[p]!r} is not (a subchain starts at the head and stays connected)"
                )
            seen.add(j)


def _root_child(name: str, entries: dict[str, dict[str, Any]], root: str) -> str:
    while (entries[name].get("parent") or "") != root:
        name = entries[name]["parent"]
    return name


def _tpose(j: dict[str, Any], name: str, source: str) -> tuple[float, float]:
    value = j.get("tpose")
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise SkeletonError(f"{source}: joint {name!r} needs tpose = [x, y], got {value!r}")
    if not all(0.0 <= float(v) <= 1.0 for v in value):
        raise SkeletonError(
            f"{source}: joint {name!r} tpose = {value!r} is outside the normalized range 0..1"
        )
    return float(value[0]), float(value[1])


def _max_bend(j: dict[str, Any], name: str, source: str) -> float:
    value = j.get("max_bend", 180.0)
    if not isinstance(value, int | float) or isinstance(value, bool) or not 0 < value <= 180:
        raise SkeletonError(
            f"{source}: joint {name!r} max_bend = {value!r}; give degrees in (0, 180]"
        )
    return float(value)


def _head_axes(head: dict[str, Any], source: str) -> NDArray[np.float64]:
    axes = np.zeros((3, 3))
    for row, key, default in ((0, "right", "+x"), (1, "forward", "+y"), (2, "up", "+z")):
        spec = str(head.get(key, default)).strip().lower()
        if len(spec) != 2 or spec[0] not in "+-" or spec[1] not in _AXES:
            raise SkeletonError(f"{source}: [head] {key} = {spec!r}; use one of +x -x +y -y +z -z")
        axes[row, _AXES[spec[1]]] = 1.0 if spec[0] == "+" else -1.0
    if abs(abs(np.linalg.det(axes)) - 1.0) > 1e-9:
        raise SkeletonError(f"{source}: [head] right/forward/up must be three different axes")
    return axes
