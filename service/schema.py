"""The WebSocket wire schema v1 (DESIGN.md) as pydantic models, and the client-message parser.

The models describe the messages; they do not build them (``service.messages`` builds plain
dicts on the per-frame path, where pydantic would cost too much). They are used at the edges:
to validate what clients send (``subscribe``), to generate the JSON Schema file shipped for
client authors (``python -m service.schema`` writes ``service/schema/v1.json``), and in tests.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import parse_qs

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

SCHEMA_VERSION = 1
SCHEMA_FILE = Path(__file__).with_name("schema") / "v1.json"

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3, description="x, y, z in mm")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SkeletonInfo(_Model):
    name: str | None = None
    joints: list[str] = Field(description="joint names; index 0 is the head (root)")
    segments: list[Annotated[list[str], Field(min_length=2, max_length=2)]] = Field(
        description="[parent, child] joint-name pairs"
    )


class Hello(_Model):
    """First message on every connection."""

    type: Literal["hello"]
    schema_: Literal[1] = Field(alias="schema")
    server: str = Field(description="'somtrack X.Y.Z'")
    skeleton: SkeletonInfo
    units: Literal["mm"]


class Joint(_Model):
    position: Vec3 | None = Field(description="room coordinates, mm; null when missing")
    marker: int | None = Field(description="DTrack 3d marker id in this frame's datagram")
    body: int | None = Field(description="DTrack 6d body id (the head)")
    status: Literal["measured", "predicted", "missing"]
    confidence: float | None = Field(None, ge=0, le=1)


class Subject(_Model):
    id: str = Field(description="'body-<6d id>' of the person's head body")
    state: Literal["initializing", "tracking", "lost"]
    confidence: float = Field(ge=0, le=1)
    joints: dict[str, Joint]


class UnlabeledMarker(_Model):
    marker: int
    position: Vec3 | None


class FrameMessage(_Model):
    """One tracked DTrack frame."""

    model_config = ConfigDict(extra="forbid", title="Frame")
    type: Literal["frame"]
    schema_: Literal[1] = Field(alias="schema")
    frame: int = Field(description="DTrack frame counter (fr)")
    timestamp: float | None = Field(description="DTrack ts: seconds since midnight (UTC)")
    received: float = Field(description="host receipt time, Unix seconds")
    latency_ms: float = Field(ge=0, description="datagram receipt -> message sent, ms")
    subjects: list[Subject]
    unlabeled: list[UnlabeledMarker]


class ErrorMessage(_Model):
    """Reply to a client message the server could not use; the connection stays open."""

    model_config = ConfigDict(extra="forbid", title="Error")
    type: Literal["error"]
    message: str


class Subscribe(_Model):
    """Client -> server: what this client wants (absent fields: everything)."""

    type: Literal["subscribe"] = "subscribe"
    subjects: list[str] | None = Field(None, description="subject ids; null: all")
    joints: list[str] | None = Field(None, description="joint names; null: all")
    max_rate_hz: float | None = Field(None, gt=0, description="at most this many frames/s")
    unlabeled: bool = Field(True, description="include unlabeled markers")


Message = Annotated[Hello | FrameMessage | ErrorMessage | Subscribe, Field(discriminator="type")]


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of every v1 message, server and client."""
    schema = TypeAdapter(Message).json_schema(by_alias=True)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://somtrack.invalid/schema/v1.json",
        "title": "somtrack WebSocket messages, schema v1",
        **schema,
    }


def schema_text() -> str:
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"


@dataclass(frozen=True, slots=True)
class Subscription:
    """A client's subscription, as the publisher uses it (None: everything)."""

    subjects: frozenset[str] | None = None
    joints: frozenset[str] | None = None
    max_rate_hz: float | None = None
    unlabeled: bool = True

    @property
    def content_key(self) -> tuple[object, ...]:
        """Clients with equal keys get the same bytes (rate is applied per client)."""
        return (self.subjects, self.joints, self.unlabeled)

    @property
    def is_everything(self) -> bool:
        return self.subjects is None and self.joints is None and self.unlabeled


class ClientMessageError(ValueError):
    """A client message that is not a valid ``subscribe``; the text goes back as an error."""


def _subscription(model: Subscribe) -> Subscription:
    return Subscription(
        subjects=frozenset(model.subjects) if model.subjects is not None else None,
        joints=frozenset(model.joints) if model.joints is not None else None,
        max_rate_hz=model.max_rate_hz,
        unlabeled=model.unlabeled,
    )


def _explain(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "message"
    return f"{where}: {err['msg']}"


def parse_client_message(text: str | bytes) -> Subscription:
    """A ``subscribe`` message -> :class:`Subscription`; raises :class:`ClientMessageError`."""
    try:
        doc = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ClientMessageError(f"bad JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("type") != "subscribe":
        raise ClientMessageError('expected {"type": "subscribe", ...}')
    try:
        return _subscription(Subscribe.model_validate(doc))
    except ValidationError as exc:
        raise ClientMessageError(_explain(exc)) from None


_QUERY_KEYS = ("subjects", "joints", "max_rate_hz", "unlabeled")


def parse_query(query: str) -> Subscription:
    """``subjects=body-1,body-2&joints=head&max_rate_hz=30&unlabeled=0`` -> Subscription.

    Other query keys (``token``) are ignored here; raises :class:`ClientMessageError`.
    """
    params = parse_qs(query, keep_blank_values=True)
    doc: dict[str, Any] = {}
    for key in _QUERY_KEYS:
        if key not in params:
            continue
        value = params[key][-1]
        if key in ("subjects", "joints"):
            doc[key] = [v for v in value.split(",") if v]
        elif key == "unlabeled":
            doc[key] = value.lower() not in ("0", "false", "no", "off")
        else:
            doc[key] = value
    try:
        return _subscription(Subscribe.model_validate(doc))
    except ValidationError as exc:
        raise ClientMessageError(_explain(exc)) from None


def main(argv: list[str] | None = None) -> int:
    """``python -m service.schema [--check]``: write (or check) the shipped schema file."""
    args = sys.argv[1:] if argv is None else argv
    text = schema_text()
    if "--check" in args:
        current = SCHEMA_FILE.read_text(encoding="utf-8") if SCHEMA_FILE.exists() else ""
        if current != text:
            print(f"{SCHEMA_FILE} is out of date: run python -m service.schema", file=sys.stderr)
            return 1
        return 0
    SCHEMA_FILE.parent.mkdir(exist_ok=True)
    SCHEMA_FILE.write_text(text, encoding="utf-8")
    print(f"wrote {SCHEMA_FILE}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
