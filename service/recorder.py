"""Raw recording of the datagrams as they arrived (``serve --record``, ``somtrack record``).

Files are written by ``protocol.recording.RecordingWriter`` (the ``.dtrack`` format: datagrams
unchanged, concatenated). :class:`RotatingRecorder` starts a new file after ``max_bytes`` or
``max_seconds`` (0: never): ``OUT.dtrack``, then ``OUT.001.dtrack``, ``OUT.002.dtrack``, ...
Writes are buffered; :meth:`close` flushes and closes the current file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from protocol.errors import RecordingError
from protocol.recording import RecordingWriter
from service.logs import get_logger, log_event

_log = get_logger("recorder")


def _open_writer(path: Path) -> RecordingWriter:
    return RecordingWriter(path)


class RotatingRecorder:
    """``write(datagram)`` to ``path``, rotating by size and/or age; ``clock`` is injected."""

    def __init__(
        self,
        path: str | Path,
        *,
        max_bytes: int = 0,
        max_seconds: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.max_seconds = max_seconds
        self.clock = clock
        self.files: list[Path] = []
        self.datagrams = 0
        self.skipped = 0
        self._writer: RecordingWriter | None = None
        self._bytes = 0
        self._opened = 0.0
        self._open()

    def _next_path(self) -> Path:
        n = len(self.files)
        if n == 0:
            return self.path
        return self.path.with_name(f"{self.path.stem}.{n:03d}{self.path.suffix}")

    def _open(self) -> None:
        path = self._next_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = _open_writer(path)
        self.files.append(path)
        self._bytes = 0
        self._opened = self.clock()
        log_event(_log, "recording_opened", path=str(path))

    def _close_writer(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.flush()
        writer.close()
        log_event(_log, "recording_closed", path=str(self.files[-1]), bytes=self._bytes)

    def write(self, datagram: bytes) -> None:
        if self._writer is None:
            return
        if self._bytes and (
            (self.max_bytes and self._bytes + len(datagram) > self.max_bytes)
            or (self.max_seconds and self.clock() - self._opened >= self.max_seconds)
        ):
            self._close_writer()
            self._open()
        try:
            self._writer.write(datagram)
        except RecordingError:  # not a DTrack frame: the .dtrack format cannot hold it
            self.skipped += 1
            return
        self._bytes += len(datagram)
        self.datagrams += 1

    def close(self) -> None:
        self._close_writer()
