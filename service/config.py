"""Configuration of the live service (pydantic-settings, a boundary: read once at start).

Precedence, lowest first: field defaults < TOML file (``--config``) < ``SOMTRACK_*`` environment
variables < CLI flags. :func:`load_settings` builds a :class:`Settings` from all four and turns
any validation problem into one :class:`ConfigError` line that names the setting and what it
accepts, so ``somtrack serve`` can stop with exit code 2 before it opens a socket.

List settings (``heads``, ``allowlist``, ``allowed_origins``) accept a TOML array, JSON
(``SOMTRACK_HEADS='[1, 2]'``) or a comma-separated string (``SOMTRACK_HEADS=1,2``).
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import BeforeValidator, Field, ValidationError, field_validator
from pydantic_settings import (
    BaseSettings,
    NoDecode,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

ENV_PREFIX = "SOMTRACK_"
LOG_LEVELS = ("debug", "info", "warning", "error")
TRACKERS = ("paper", "robust")


class ConfigError(ValueError):
    """A setting that cannot be used; the message is one line naming it and the allowed values."""


def _split_list(value: Any) -> Any:
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            import json

            try:
                return json.loads(text)
            except ValueError:
                return value
        return [part.strip() for part in text.split(",") if part.strip()]
    return value


StrList = Annotated[list[str], NoDecode, BeforeValidator(_split_list)]
IntList = Annotated[list[int], NoDecode, BeforeValidator(_split_list)]


def parse_host_port(text: str) -> tuple[str, int]:
    """``"host:port"`` (or ``"[v6]:port"``, or ``":port"`` for all interfaces) -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r} is not HOST:PORT (e.g. 0.0.0.0:5000; port 0-65535)")
    host = host.strip("[]") or "0.0.0.0"
    return host, int(port)


def is_multicast(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_multicast
    except ValueError:
        return False


class Settings(BaseSettings):
    """Every setting of ``somtrack serve`` (and the parts ``record``/``demo`` reuse)."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, extra="forbid", validate_default=True, case_sensitive=False
    )
    # set by load_settings() for one build; TomlConfigSettingsSource reads it
    _toml_file: ClassVar[Path | None] = None

    udp: str = Field("0.0.0.0:5000", description="DTrack data: HOST:PORT to bind (UDP)")
    http: str = Field("127.0.0.1:8765", description="HTTP + WebSocket: HOST:PORT to bind")
    skeleton: str = Field("paper-19", description="skeleton name or .toml path")
    tracker: Literal["paper", "robust"] | None = Field(
        None, description="tracker kind (default: robust when available, else paper)"
    )
    rate_hz: float | None = Field(
        None, gt=0, le=10000, description="nominal DTrack frame rate, Hz (unset: from ts)"
    )
    heads: IntList = Field(
        default_factory=list, description="6d body ids that are heads (empty: every 6d body)"
    )
    controller: str | None = Field(None, description="DTrack2 controller host (TCP commands)")
    controller_port: int = Field(50105, ge=0, le=65535)
    controller_output: bool = Field(
        False, description="send 'set output net ch01 udp <our ip> <port>' to the controller"
    )
    controller_channel: str = Field("ch01", pattern=r"^ch\d{2}$")
    record: Path | None = Field(None, description="record raw datagrams to this .dtrack file")
    record_max_bytes: int = Field(
        0, ge=0, description="rotate the recording after N bytes (0: never)"
    )
    record_max_seconds: float = Field(0, ge=0, description="rotate after S seconds (0: never)")
    nats: str | None = Field(None, description="NATS server URL for the frame bridge")
    nats_subject: str | None = Field(None, description="NATS subject prefix (sink default)")
    lsl: bool = Field(False, description="publish an LSL outlet")
    rcvbuf: int = Field(4 * 1024 * 1024, ge=0, description="UDP SO_RCVBUF bytes (0: OS default)")
    multicast: str | None = Field(None, description="multicast group to join on the UDP port")
    interface: str = Field("0.0.0.0", description="local interface address for multicast")
    allowlist: StrList = Field(default_factory=list, description="accept datagrams only from these")
    token: str | None = Field(None, description="bearer token for /ws and /metrics")
    allowed_origins: StrList = Field(
        default_factory=list,
        description="browser origins allowed on /ws (empty: this server's own; '*': any)",
    )
    max_message_bytes: int = Field(4096, ge=64, le=1 << 20, description="client message cap")
    max_clients: int = Field(256, ge=1)
    client_send_buffer: int = Field(
        256 * 1024, ge=0, description="kernel send buffer per client, bytes (0: OS autotuning)"
    )
    tracker_thread: bool | Literal["auto"] = Field(
        True,
        description="run the tracker in a worker thread: true, false, or auto (the event loop "
        "while updates are fast, the thread otherwise)",
    )
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    log_format: Literal["kv", "json"] = "kv"

    @field_validator("udp", "http")
    @classmethod
    def _check_host_port(cls, value: str) -> str:
        parse_host_port(value)
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _lower(cls, value: Any) -> Any:
        return value.lower() if isinstance(value, str) else value

    @field_validator("allowlist")
    @classmethod
    def _check_ips(cls, value: list[str]) -> list[str]:
        for item in value:
            try:
                ipaddress.ip_network(item, strict=False)
            except ValueError:
                raise ValueError(f"{item!r} is not an IP address or network") from None
        return value

    @field_validator("multicast")
    @classmethod
    def _check_group(cls, value: str | None) -> str | None:
        if value is not None and not is_multicast(value):
            raise ValueError(f"{value!r} is not a multicast group (224.0.0.0-239.255.255.255)")
        return value

    @field_validator("skeleton")
    @classmethod
    def _check_skeleton(cls, value: str) -> str:
        from service.tracking.skeleton import load_skeleton

        try:
            load_skeleton(value)
        except (ValueError, OSError) as exc:
            raise ValueError(str(exc)) from None
        return value

    @property
    def udp_address(self) -> tuple[str, int]:
        return parse_host_port(self.udp)

    @property
    def http_address(self) -> tuple[str, int]:
        return parse_host_port(self.http)

    @property
    def tracker_kind(self) -> str:
        if self.tracker is not None:
            return self.tracker
        from service.tracking.factory import default_kind

        return default_kind()

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        if cls._toml_file is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=cls._toml_file))
        return tuple(sources)


def load_settings(
    config_file: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    environ: dict[str, str] | None = None,
) -> Settings:
    """Settings from defaults < ``config_file`` (TOML) < ``SOMTRACK_*`` env < ``overrides``.

    ``overrides`` are the CLI flags that were given (None values are ignored). ``environ``
    replaces ``os.environ`` (tests). Raises :class:`ConfigError` with one line.
    """
    path = Path(config_file) if config_file is not None else None
    if path is not None and not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    saved_env = None
    if environ is not None:
        saved_env = {k: v for k, v in os.environ.items() if k.upper().startswith(ENV_PREFIX)}
        for key in saved_env:
            del os.environ[key]
        os.environ.update(environ)
    Settings._toml_file = path
    try:
        return Settings(**given)
    except ValidationError as exc:
        raise ConfigError(_one_line(exc)) from None
    except ValueError as exc:  # a TOML syntax error
        raise ConfigError(f"config file {str(path)!r}: {exc}") from None
    finally:
        Settings._toml_file = None
        if saved_env is not None:
            for key in environ or {}:
                os.environ.pop(key, None)
            os.environ.update(saved_env)


def _one_line(exc: ValidationError) -> str:
    err = exc.errors()[0]
    name = ".".join(str(p) for p in err["loc"] if not isinstance(p, int)) or "settings"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        allowed = ", ".join(sorted(Settings.model_fields))
        return f"unknown setting {name!r} (settings: {allowed})"
    value = err.get("input")
    shown = "" if isinstance(value, dict) else f" (got {value!r})"
    more = f"; and {len(exc.errors()) - 1} more" if len(exc.errors()) > 1 else ""
    env = f"{ENV_PREFIX}{name.upper()}"
    return f"setting {name!r} / {env}: {msg}{shown}{more}"
