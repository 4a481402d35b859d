"""From labeled marker arrays to what a DTrack controller sends: unlabeled, shuffled, with ids.

Theory of operation: every source (synthetic scene, C3D file) produces :class:`Take` chunks:
per *slot* a (T, 3) trajectory with NaN where the marker is not seen, the slot's joint label (or
``None`` for a ghost / distractor) and its owner. A :class:`FrameBuilder` turns chunks into
``(Frame, TruthFrame)`` pairs the way a controller numbers markers:

- a marker keeps its id while it stays visible; each time it reappears it gets a fresh id from a
  running counter (DTrack ids start at 1), so an id never names two trajectories;
- markers that appear in the same frame get their new ids in random order, so the id order
  never leaks the labels (frame 0 would otherwise always number the head chain first);
- the ``3d`` line lists the visible markers in a new random order every frame.

The builder keeps the visibility/id state between chunks, so a stream generated chunk by chunk
is identical to one generated in one piece (with the same chunk boundaries for the noise).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from protocol import Body, Frame, Marker
from protocol.frames import Mat3, Vec3
from protocol.recording import TruthFrame

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: ``ts`` of the first frame when a source has no clock of its own: 10:00:00 (s since midnight).
#: Fixed, not the wall clock, so that the same seed gives byte-identical recordings.
DEFAULT_START_TS = 36000.0


@dataclass(frozen=True, slots=True)
class Take:
    """A chunk of labeled capture.

    t : (T,) float64, s, strictly increasing (relative to the source's start)
    markers : (T, M, 3) float64, mm, room coordinates; NaN where the slot is not visible
    labels : (M,) joint name per slot, ``None`` for ghosts and distractor markers
    owners : (M,) head body id of the subject a slot belongs to, ``None`` for ghosts
    body_ids : (B,) DTrack 6d ids of the head bodies
    body_positions : (T, B, 3) float64, mm; NaN where the body is not tracked
    body_rotations : (T, B, 3, 3) float64, ``room = R @ body + position``
    """

    t: FloatArray
    markers: FloatArray
    labels: tuple[str | None, ...]
    owners: tuple[int | None, ...]
    body_ids: tuple[int, ...]
    body_positions: FloatArray
    body_rotations: FloatArray

    def __len__(self) -> int:
        return len(self.t)


class FrameBuilder:
    """Numbers, shuffles and formats the frames of consecutive :class:`Take` chunks.

    rng : shuffling and id-order randomness (seeded by the caller)
    first_frame : the ``fr`` counter of the first frame
    start_ts : s since midnight of ``t = 0``
    multi_subject : write ``subjects`` in the truth (marker id -> ``"body-<id>"``)
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        first_frame: int = 1,
        start_ts: float = DEFAULT_START_TS,
        multi_subject: bool = False,
    ) -> None:
        self._rng = rng
        self._frame = first_frame
        self._start_ts = start_ts
        self._multi = multi_subject
        self._next_id = 1
        self._last_ids: IntArray | None = None  # (M,) id at the last frame, 0 = not visible

    def restart(self) -> None:
        """Forget which markers were visible: every marker gets a fresh id in the next chunk."""
        self._last_ids = None

    def build(self, take: Take) -> Iterator[tuple[Frame, TruthFrame]]:
        """Yield one ``(Frame, TruthFrame)`` per frame of ``take``."""
        visible = np.asarray(np.isfinite(take.markers).all(axis=2))  # (T, M)
        ids = self._assign_ids(visible)
        order = np.argsort(np.where(visible, self._rng.random(visible.shape), np.inf), axis=1)
        counts = visible.sum(axis=1)
        body_ok = np.asarray(np.isfinite(take.body_positions).all(axis=2))  # (T, B)
        positions = np.round(take.markers, 3).tolist()  # Python floats once, not per marker
        body_pos = np.round(take.body_positions, 3).tolist()
        body_rot = np.round(take.body_rotations, 6).tolist()
        body_ang = np.round(euler_angles(take.body_rotations), 4).tolist()
        for k in range(len(take)):
            slots = order[k, : counts[k]].tolist()
            row_ids = ids[k].tolist()
            pos = positions[k]
            markers = tuple(Marker(row_ids[s], 1.0, cast(Vec3, tuple(pos[s]))) for s in slots)
            bodies = tuple(
                Body(
                    bid,
                    1.0,
                    cast(Vec3, tuple(body_pos[k][b])),
                    cast(Mat3, tuple(map(tuple, body_rot[k][b]))),
                    cast(Vec3, tuple(body_ang[k][b])),
                )
                for b, bid in enumerate(take.body_ids)
                if body_ok[k, b]
            )
            ts = (self._start_ts + float(take.t[k])) % 86400.0
            frame = Frame(
                frame=self._frame,
                timestamp=round(ts, 6),
                bodies=bodies,
                markers=markers,
                calibrated_bodies=len(take.body_ids),
            )
            yield frame, self._truth(take, slots, row_ids)
            self._frame += 1

    def _truth(self, take: Take, slots: list[int], row_ids: list[int]) -> TruthFrame:
        labels = {row_ids[s]: lab for s in slots if (lab := take.labels[s]) is not None}
        ghosts = tuple(sorted(row_ids[s] for s in slots if take.labels[s] is None))
        subjects = None
        if self._multi:
            subjects = {
                row_ids[s]: f"body-{own}" for s in slots if (own := take.owners[s]) is not None
            }
        return TruthFrame(frame=self._frame, labels=labels, ghosts=ghosts, subjects=subjects)

    def _assign_ids(self, visible: NDArray[np.bool_]) -> IntArray:
        """(T, M) int64 DTrack ids (0 where not visible); see the module docstring."""
        n, m = visible.shape
        prev = np.zeros((1, m), bool) if self._last_ids is None else (self._last_ids > 0)[None]
        was = np.concatenate([prev, visible[:-1]], axis=0)
        starts = visible & ~was
        # New ids in (frame, random key) order: shuffled within a frame, increasing over time.
        key = np.where(starts, self._rng.random((n, m)), np.inf)
        order = np.lexsort((key.ravel(), np.repeat(np.arange(n), m)))
        flat_starts = starts.ravel()[order]
        new_ids = np.zeros(n * m, np.int64)
        new_ids[order[flat_starts]] = self._next_id + np.arange(int(flat_starts.sum()))
        self._next_id += int(flat_starts.sum())
        new_ids = new_ids.reshape(n, m)
        # Forward-fill each run's id; runs continuing from the last chunk keep their old id.
        row = np.where(starts, np.arange(n)[:, None], -1)
        last_start = np.maximum.accumulate(row, axis=0)
        carried = np.zeros(m, np.int64) if self._last_ids is None else self._last_ids
        filled = np.where(
            last_start >= 0,
            np.take_along_axis(new_ids, np.maximum(last_start, 0), axis=0),
            carried[None, :],
        )
        ids = np.where(visible, filled, 0)
        if n:
            self._last_ids = ids[-1].copy()
        return ids


def euler_angles(r: FloatArray) -> FloatArray:
    """(..., 3) DTrack η θ φ in degrees for (..., 3, 3) rotations, ``R = Rx(η) @ Ry(θ) @ Rz(φ)``."""
    theta = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    eta = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    phi = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    out: FloatArray = np.degrees(np.stack([eta, theta, phi], axis=-1))
    return out


def place_transform(
    rng: np.random.Generator, extent: float, volume: tuple[float, float] = (2800.0, 3800.0)
) -> tuple[float, FloatArray]:
    """A random heading (rad about +z) and floor offset (2,) mm keeping a disc of ``extent`` mm
    radius inside a ``volume`` (x width, y depth, mm) centred on the room origin; where the disc
    is larger than the volume the offset is 0 along that axis."""
    heading = float(rng.uniform(0.0, 2 * np.pi))
    half = np.maximum(np.asarray(volume) / 2 - extent, 0.0)
    return heading, rng.uniform(-half, half)


def apply_placement(
    heading: float, offset: FloatArray, points: FloatArray, rotations: FloatArray | None = None
) -> tuple[FloatArray, FloatArray | None]:
    """Rotate (..., 3) ``points`` by ``heading`` about +z, then shift by ``offset`` (2,) mm.

    ``rotations`` (..., 3, 3), if given, are rotated too (``R' = Rz @ R``).
    """
    c, s = np.cos(heading), np.sin(heading)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = points @ rz.T
    out[..., :2] += offset
    rot = None if rotations is None else np.einsum("ij,...jk->...ik", rz, rotations)
    return out, rot
