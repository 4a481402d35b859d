"""``.dtrack`` recordings and their ``.truth.jsonl`` ground-truth sidecars (file I/O only).

A ``.dtrack`` file is the raw datagrams as DTrack sent them, concatenated; each begins with
its ``fr`` line, so a datagram boundary is a line start (after CR, LF or NUL) that begins
with ``fr ``. :func:`iter_datagrams` streams a file in fixed-size chunks and never holds more
than one chunk plus one datagram in memory, so a 1 GB recording is fine.

A sidecar ``X.truth.jsonl`` holds one JSON object per frame::

    {"frame": 12, "labels": {"7": "head", "9": "l_wrist"}, "ghosts": [31],
     "subjects": {"7": "body-1", "9": "body-1"}}

``labels`` maps 3d marker ids of that frame's datagram to joints, ``ghosts`` lists the markers
that belong to no joint, ``subjects`` (only with several people) maps marker ids to
``body-<6d id>``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any, Self

from protocol.errors import RecordingError, TruthFormatError

__all__ = [
    "CHUNK_SIZE",
    "RecordingWriter",
    "TruthFrame",
    "TruthWriter",
    "datagram_timing",
    "iter_datagrams",
    "iter_truth",
]

#: Bytes read per ``read()`` call.
CHUNK_SIZE = 1 << 16
#: A datagram start must be found within this many bytes, or the file is not a recording.
MAX_PENDING = 1 << 20

_START = re.compile(rb"[\r\n\0]fr ")
_TS = re.compile(rb"(?:^|[\r\n])(ts2?) ([^\r\n\0]*)")

StrPath = str | os.PathLike[str]


def iter_datagrams(path: StrPath, *, chunk_size: int = CHUNK_SIZE) -> Iterator[bytes]:
    """The datagrams of a ``.dtrack`` recording, in file order, read in chunks.

    Raises :class:`RecordingError` if the file does not start with an ``fr`` line or holds
    more than :data:`MAX_PENDING` bytes without a datagram start; ``OSError`` as ``open``.
    """
    with open(path, "rb") as f:
        head = f.read(3)
        if head and head != b"fr ":
            raise RecordingError(f"{path}: not a DTrack recording (no 'fr' line at start)")
        pending = head
        offset = 0  # file offset of pending[0]
        while chunk := f.read(chunk_size):
            pending += chunk
            start = 0
            # A boundary may straddle the previous chunk's end, so search all pending bytes.
            for m in _START.finditer(pending):
                cut = m.start() + 1
                yield pending[start:cut]
                start = cut
            pending = pending[start:]
            offset += start
            if len(pending) > MAX_PENDING:
                raise RecordingError(
                    f"{path}: no datagram start within {MAX_PENDING} bytes after offset {offset}"
                )
        if pending:
            yield pending


def datagram_timing(datagram: bytes) -> tuple[int | None, float | None]:
    """``(frame counter, seconds since midnight)`` from a datagram without parsing its data.

    ``ts`` gives the time directly; ``ts2`` as ``sec % 86400 + usec / 1e6``. Either value is
    ``None`` when its line is missing or malformed; this never raises.
    """
    frame: int | None = None
    head = datagram[3:13] if datagram.startswith(b"fr ") else b""
    digits = re.match(rb"\d+", head)
    if digits is not None:
        frame = int(digits.group())
    m = _TS.search(datagram)
    if m is None:
        return frame, None
    values = m.group(2).split()
    try:
        if m.group(1) == b"ts":
            return frame, float(values[0])
        return frame, (int(values[0]) % 86400) + int(values[1]) / 1e6
    except (ValueError, IndexError):
        return frame, None


class _FileWriter:
    """Closing and the context-manager protocol shared by the two writers."""

    _file: IO[bytes] | IO[str]

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class RecordingWriter(_FileWriter):
    """Appends datagrams to a ``.dtrack`` file: ``with RecordingWriter(p) as w: w.write(d)``.

    Each datagram must start with ``fr ``; one that does not end in a line break (or NUL) gets
    CR LF appended, so the next datagram starts a line and the file splits back the same way.
    """

    def __init__(self, path: StrPath) -> None:
        self.path = path
        self.count = 0
        self.bytes_written = 0
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 (closed in close())

    def write(self, datagram: bytes) -> None:
        if not datagram.startswith(b"fr "):
            raise RecordingError("a recorded datagram must start with its 'fr' line")
        if _START.search(datagram):
            raise RecordingError("a recorded datagram may hold only one 'fr' line")
        if not datagram.endswith((b"\n", b"\r", b"\0")):
            datagram += b"\r\n"
        self._file.write(datagram)
        self.count += 1
        self.bytes_written += len(datagram)

    def flush(self) -> None:
        self._file.flush()


# --- ground truth ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TruthFrame:
    """Ground truth for one frame: ``labels`` marker id → joint name, ``ghosts`` the marker
    ids that belong to no joint, ``subjects`` marker id → ``"body-<id>"`` (several people)."""

    frame: int
    labels: dict[int, str]
    ghosts: tuple[int, ...] = ()
    subjects: dict[int, str] | None = None

    def to_json(self) -> str:
        """One sidecar line (without the newline)."""
        obj: dict[str, Any] = {
            "frame": self.frame,
            "labels": {str(k): v for k, v in self.labels.items()},
            "ghosts": list(self.ghosts),
        }
        if self.subjects is not None:
            obj["subjects"] = {str(k): v for k, v in self.subjects.items()}
        return json.dumps(obj, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str, line: int | None = None) -> TruthFrame:
        """Parse one sidecar line; :class:`TruthFormatError` (with ``line``) if invalid."""
        try:
            obj = json.loads(text)
        except ValueError as exc:
            raise TruthFormatError(f"not JSON: {exc}", line=line, text=text[:80]) from None
        if not isinstance(obj, dict):
            raise TruthFormatError("a truth line must be a JSON object", line=line, text=text[:80])
        try:
            frame = _int(obj["frame"])
            labels = _id_map(obj["labels"])
            ghosts = tuple(_int(g) for g in _list(obj.get("ghosts", [])))
            raw_subjects = obj.get("subjects", obj.get("subject"))
            subjects = None if raw_subjects is None else _id_map(raw_subjects)
        except (KeyError, TypeError, ValueError) as exc:
            raise TruthFormatError(
                f"invalid truth frame: {exc!s}", line=line, text=text[:80]
            ) from None
        return cls(frame, labels, ghosts, subjects)


def _int(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{value!r} is not a non-negative integer")
    return value


def _list(value: object) -> list[object]:
    if not isinstance(value, list):
        raise TypeError(f"{value!r} is not a list")
    return value


def _id_map(value: object) -> dict[int, str]:
    if not isinstance(value, dict):
        raise TypeError(f"{value!r} is not an object")
    out = {}
    for key, name in value.items():
        if not isinstance(name, str) or not (key.isascii() and key.isdigit()):
            raise ValueError(f"{key!r}: {name!r} is not '<marker id>': '<name>'")
        out[int(key)] = name
    return out


def iter_truth(path: StrPath) -> Iterator[TruthFrame]:
    """The frames of a ``.truth.jsonl`` sidecar, streamed line by line (blank lines skipped)."""
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            if line.strip():
                yield TruthFrame.from_json(line, number)


class TruthWriter(_FileWriter):
    """Writes a ``.truth.jsonl`` sidecar: ``with TruthWriter(p) as w: w.write(truth)``."""

    def __init__(self, path: StrPath) -> None:
        self.path = path
        self.count = 0
        self._file: IO[str] = open(path, "w", encoding="utf-8")  # noqa: SIM115

    def write(self, truth: TruthFrame) -> None:
        self._file.write(truth.to_json() + "\n")
        self.count += 1
