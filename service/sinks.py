"""Extra outputs for published frames besides the WebSocket (NATS, LSL): the plug-in contract.

The service calls ``publish(message, payload)`` for every published frame on the event loop;
``message`` is the schema-v1 frame dict (do not mutate it), ``payload`` its JSON bytes. A sink
must not block there: queue the frame (bounded, dropping the oldest) and send it from its own
task started in ``start()``. The sink modules belong to the sinks' authors; they are imported
only when configured, so the service runs without their dependencies.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from service.config import Settings


@runtime_checkable
class FrameSink(Protocol):
    name: str

    async def start(self) -> None: ...

    def publish(self, message: dict[str, Any], payload: bytes) -> None: ...

    async def close(self) -> None: ...


class SinkError(RuntimeError):
    """A configured sink that cannot be built (module missing, bad options)."""


def _load(module: str, cls: str, setting: str) -> Any:
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise SinkError(f"setting {setting!r}: {module} is not available ({exc})") from None
    factory = getattr(mod, cls, None)
    if factory is None:
        raise SinkError(f"setting {setting!r}: {module} has no {cls}")
    return factory


def build_sinks(settings: Settings, skeleton: Any = None, registry: Any = None) -> list[FrameSink]:
    """The sinks ``settings`` asks for: ``NatsSink`` for ``nats``, ``LslSink`` for ``lsl``.

    ``skeleton`` (a ``service.tracking.skeleton.Skeleton``) is loaded from the settings when
    not given. ``registry`` (the service's ``CollectorRegistry``) gets the sinks' own metrics
    (``somtrack_nats_*``). Raises :class:`SinkError` with one line naming the setting.
    """
    sinks: list[FrameSink] = []
    if settings.nats:
        nats_sink = _load("service.nats_bridge", "NatsSink", "nats")
        options: dict[str, Any] = (
            {"subject": settings.nats_subject} if settings.nats_subject else {}
        )
        if registry is not None:
            options["registry"] = registry
        if skeleton is not None:
            options["skeleton"] = skeleton  # the sink answers hello requests of relays
        sinks.append(nats_sink(settings.nats, **options))
    if settings.lsl:
        lsl_sink = _load("service.lsl_outlet", "LslSink", "lsl")
        if skeleton is None:
            from service.tracking.skeleton import load_skeleton

            skeleton = load_skeleton(settings.skeleton)
        sinks.append(lsl_sink(skeleton))
    return sinks
