"""HTTP and WebSocket on one port (websockets' server with ``process_request`` routes).

Routes: ``/ws`` (the stream; subscription in the query), ``/healthz`` (JSON), ``/metrics``
(Prometheus text), ``/`` (the viewer's ``index.html``, or a placeholder page), ``/static/...``
(files under ``service/viewer/``). With a token set, ``/ws`` and ``/metrics`` need
``Authorization: Bearer <token>`` or ``?token=<token>`` (browsers cannot set headers on a
WebSocket). Browser origins on ``/ws`` are checked against ``allowed_origins`` (empty: this
server's own origin; ``*``: any); clients that send no ``Origin`` (non-browsers) are allowed.
Per-message compression is off: it would cost CPU per client and defeat encoding once.
"""

from __future__ import annotations

import hmac
import json
import mimetypes
from collections.abc import Callable, Iterable
from http import HTTPStatus
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from service import __version__
from service.logs import get_logger, log_event
from service.metrics import CONTENT_TYPE as METRICS_CONTENT_TYPE
from service.metrics import Metrics
from service.publisher import Publisher
from service.schema import ClientMessageError, parse_query

VIEWER_DIR = Path(__file__).with_name("viewer")
_log = get_logger("http")

PLACEHOLDER = """<!doctype html>
<html><head><meta charset="utf-8"><title>somtrack</title></head>
<body><h1>somtrack</h1>
<p>The viewer is not installed. The frame stream is at <code>/ws</code> (WebSocket, schema v1),
health at <a href="healthz">/healthz</a>, metrics at <a href="metrics">/metrics</a>.</p>
</body></html>
"""


class WebServer:
    """Serves a :class:`Publisher` on ``host:port``; ``health()`` gives the /healthz document."""

    def __init__(
        self,
        publisher: Publisher,
        metrics: Metrics,
        health: Callable[[], dict[str, Any]],
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        allowed_origins: Iterable[str] = (),
        max_message_bytes: int = 4096,
        viewer_dir: Path = VIEWER_DIR,
    ) -> None:
        self.publisher = publisher
        self.metrics = metrics
        self.health = health
        self.host = host
        self.port = port
        self.token = token
        self.allowed_origins = list(allowed_origins)
        self.max_message_bytes = max_message_bytes
        self.viewer_dir = viewer_dir
        self._server: Server | None = None

    async def start(self) -> None:
        self._server = await serve(
            self._handler,
            self.host,
            self.port,
            process_request=self._route,
            max_size=self.max_message_bytes,
            compression=None,
            server_header=f"somtrack/{__version__}",
            ping_interval=20,
            ping_timeout=20,
            close_timeout=2,
        )
        sock = next(iter(self._server.sockets))
        self.port = int(sock.getsockname()[1])
        log_event(_log, "http_listening", url=self.url)

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/"

    @property
    def ws_url(self) -> str:
        return self.url.replace("http://", "ws://", 1) + "ws"

    async def close(self) -> None:
        if self._server is not None:
            self._server.close(close_connections=False)
            await self.publisher.close(1001)
            self._server.close()
            await self._server.wait_closed()
            self._server = None

    # -- routes ------------------------------------------------------------------------------

    def _route(self, conn: ServerConnection, request: Request) -> Response | None:
        parts = urlsplit(request.path)
        path = parts.path
        if path == "/ws":
            denied = self._check_token(conn, request, parts.query) or self._check_origin(
                conn, request
            )
            if denied is not None:
                return denied
            try:
                self.publisher.check(parse_query(parts.query))
            except ClientMessageError as exc:
                return conn.respond(HTTPStatus.BAD_REQUEST, f"bad subscription: {exc}\n")
            return None
        if path == "/healthz":
            return _response(200, json.dumps(self.health()).encode(), "application/json")
        if path == "/metrics":
            denied = self._check_token(conn, request, parts.query)
            return denied or _response(200, self.metrics.render(), METRICS_CONTENT_TYPE)
        if path in ("/", "/index.html"):
            index = self.viewer_dir / "index.html"
            if index.is_file():
                return _response(200, index.read_bytes(), "text/html; charset=utf-8")
            return _response(200, PLACEHOLDER.encode(), "text/html; charset=utf-8")
        if path.startswith("/static/"):
            return self._static(conn, path.removeprefix("/static/"))
        return conn.respond(HTTPStatus.NOT_FOUND, "not found\n")

    def _static(self, conn: ServerConnection, rel: str) -> Response:
        root = self.viewer_dir.resolve()
        try:
            target = (root / rel).resolve()
        except (OSError, ValueError):
            target = root
        if not target.is_relative_to(root) or not target.is_file():
            return conn.respond(HTTPStatus.NOT_FOUND, "not found\n")
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if target.suffix in (".js", ".mjs"):
            ctype = "text/javascript"
        if ctype.startswith("text/"):
            ctype += "; charset=utf-8"
        return _response(200, target.read_bytes(), ctype)

    def _check_token(self, conn: ServerConnection, request: Request, query: str) -> Response | None:
        if self.token is None:
            return None
        given = request.headers.get("Authorization", "")
        supplied = given.removeprefix("Bearer ").strip() if given.startswith("Bearer ") else ""
        if not supplied:
            supplied = parse_qs(query).get("token", [""])[-1]
        if supplied and hmac.compare_digest(supplied.encode(), self.token.encode()):
            return None
        response = conn.respond(HTTPStatus.UNAUTHORIZED, "missing or wrong bearer token\n")
        response.headers["WWW-Authenticate"] = 'Bearer realm="somtrack"'
        return response

    def _check_origin(self, conn: ServerConnection, request: Request) -> Response | None:
        origin = request.headers.get("Origin")
        if origin is None or "*" in self.allowed_origins:
            return None
        allowed = self.allowed_origins or self._own_origins(request)
        if origin in allowed:
            return None
        log_event(_log, "origin_refused", origin=origin)
        return conn.respond(HTTPStatus.FORBIDDEN, f"origin {origin} is not allowed\n")

    def _own_origins(self, request: Request) -> list[str]:
        hosts = {f"127.0.0.1:{self.port}", f"localhost:{self.port}", f"[::1]:{self.port}"}
        if self.host not in ("0.0.0.0", "", "::"):
            hosts.add(f"{self.host}:{self.port}")
        host_header = request.headers.get("Host")
        if host_header:  # the page was served by us under this name
            hosts.add(host_header)
        return [f"{scheme}://{h}" for h in hosts for scheme in ("http", "https")]

    async def _handler(self, conn: ServerConnection) -> None:
        query = urlsplit(conn.request.path).query if conn.request is not None else ""
        await self.publisher.serve(conn, parse_query(query))


def _response(status: int, body: bytes, content_type: str) -> Response:
    phrase = HTTPStatus(status).phrase
    headers = Headers(
        [
            ("Content-Type", content_type),
            ("Content-Length", str(len(body))),
            ("Cache-Control", "no-store"),
            ("Server", f"somtrack/{__version__}"),
        ]
    )
    return Response(status, phrase, headers, body)
