"""Structured logs: one line per event, ``key=value`` (default) or JSON.

``log_event(logger, "frame_dropped", frame=12, reason="stale")`` writes
``ts=... level=info event=frame_dropped frame=12 reason=stale``. :class:`RateLimitedLog` keeps
noisy events (bad datagrams) to at most one line per key every few seconds, with the count of
the ones it held back.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable
from typing import Any

LOGGER_NAME = "somtrack"


def _kv(value: Any) -> str:
    text = str(value)
    if not text or any(c in text for c in ' "=\n'):
        return json.dumps(text)
    return text


class KeyValueFormatter(logging.Formatter):
    """``ts=<iso> level=<lvl> event=<msg> k=v ...``; extra fields come from ``record.fields``."""

    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        parts = [f"ts={ts}.{int(record.msecs):03d}Z", f"level={record.levelname.lower()}"]
        parts.append(f"event={_kv(record.getMessage())}")
        fields: dict[str, Any] = getattr(record, "fields", {})
        parts.extend(f"{k}={_kv(v)}" for k, v in fields.items())
        if record.exc_info:
            parts.append(f"exc={_kv(self.formatException(record.exc_info))}")
        return " ".join(parts)


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "ts": round(record.created, 3),
            "level": record.levelname.lower(),
            "event": record.getMessage(),
        }
        doc.update(getattr(record, "fields", {}))
        if record.exc_info:
            doc["exc"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str)


def configure_logging(level: str = "info", fmt: str = "kv") -> logging.Logger:
    """Install one stderr handler on the ``somtrack`` logger (idempotent)."""
    logger = logging.getLogger(LOGGER_NAME)
    logger.setLevel(level.upper())
    logger.propagate = False
    for handler in list(logger.handlers):
        if getattr(handler, "_somtrack", False):
            logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if fmt == "json" else KeyValueFormatter())
    handler._somtrack = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    return logger


def get_logger(name: str = "") -> logging.Logger:
    return logging.getLogger(f"{LOGGER_NAME}.{name}" if name else LOGGER_NAME)


def log_event(logger: logging.Logger, event: str, level: int = logging.INFO, **fields: Any) -> None:
    if logger.isEnabledFor(level):
        logger.log(level, event, extra={"fields": fields})


class RateLimitedLog:
    """At most one line per key every ``interval`` seconds; held-back events are counted.

    ``clock`` is injected (monotonic seconds) so tests need no sleeping.
    """

    def __init__(
        self,
        logger: logging.Logger,
        interval: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger = logger
        self.interval = interval
        self.clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def event(self, event: str, key: str, level: int = logging.WARNING, **fields: Any) -> bool:
        """Log ``event`` unless ``key`` was logged less than ``interval`` ago; True if logged."""
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.interval:
            self._held[key] = self._held.get(key, 0) + 1
            return False
        self._last[key] = now
        held = self._held.pop(key, 0)
        log_event(self.logger, event, level, key=key, **fields, suppressed=held)
        return True
