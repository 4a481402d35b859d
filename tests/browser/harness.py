"""Test harness for the viewer and the example clients: a live ``somtrack demo`` and chromium.

Used by ``tests/browser`` and ``tests/examples`` (which puts this folder on ``sys.path``).
Everything binds 127.0.0.1 on free ports; chromium is Debian's ``/usr/bin/chromium`` driven by
the pinned Python Playwright, headless, with background networking off (the machine's network
is closed and chromium would otherwise keep trying Google's hosts).
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = os.environ.get("SOMTRACK_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--disable-dev-shm-usage",
    "--enable-unsafe-swiftshader",  # WebGL on the CPU (no GPU in CI)
]


class Demo:
    """``somtrack demo`` in a subprocess on 127.0.0.1; ``stop()`` and ``start()`` again keep the
    port, so a restarted service is found at the same URL (the reconnect test)."""

    def __init__(self, *extra: str, env: dict[str, str] | None = None, http: str = "127.0.0.1:0"):
        self.extra = extra
        self.env = {**os.environ, **(env or {})}
        self.http = http
        self.url = self.ws_url = ""
        self.output: list[str] = []
        self.proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None

    def start(self, timeout: float = 60.0) -> None:
        cmd = [*somtrack_executable(), "demo", "--http", self.http, *self.extra]
        proc = self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=self.env, cwd=ROOT
        )
        urls: dict[str, str] = {}
        ready = threading.Event()

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                self.output.append(line)
                key, _, value = line.strip().partition(":")
                if key in ("viewer", "websocket"):
                    urls[key] = value.strip()
                if len(urls) == 2:
                    ready.set()
            ready.set()

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        if not ready.wait(timeout) or len(urls) < 2:
            self.stop()
            raise RuntimeError("somtrack demo did not start:\n" + "".join(self.output))
        self.url, self.ws_url = urls["viewer"], urls["websocket"]
        self.http = self.url.removeprefix("http://").rstrip("/")  # the port it got, for restarts

    @property
    def token_query(self) -> str:
        token = self.env.get("SOMTRACK_TOKEN")
        return f"?token={token}" if token else ""

    def health(self) -> dict[str, Any]:
        with urllib.request.urlopen(self.url + "healthz", timeout=5) as response:
            return dict(json.loads(response.read()))

    def wait_tracking(self, limit: float = 60.0) -> None:
        """Until the tracker reports a subject ``tracking`` (slow on a loaded machine)."""
        wait_until(
            lambda: "tracking" in self.health().get("tracker", {}).get("subjects", {}).values(),
            limit,
            "a subject tracking",
        )

    def stop(self, *, kill: bool = False) -> None:
        """SIGTERM (a clean shutdown, clients get 1001) or, with ``kill``, SIGKILL (a crash)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if kill:
            proc.kill()
        else:
            proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        if self._reader is not None:
            self._reader.join(5)
        if proc.stdout is not None:
            proc.stdout.close()


def somtrack_executable() -> list[str]:
    exe = Path(sys.executable).with_name("somtrack")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


# The demo at 30 Hz: enough for every check, and it leaves CPU to chromium's software WebGL.
DEMO_ARGS = ("--rate", "30")


@contextmanager
def live_demo(
    *extra: str, env: dict[str, str] | None = None, http: str = "127.0.0.1:0"
) -> Iterator[Demo]:
    """A started :class:`Demo` until the block ends."""
    demo = Demo(*(extra or DEMO_ARGS), env=env, http=http)
    demo.start()
    try:
        yield demo
    finally:
        demo.stop()


@contextmanager
def chromium_browser() -> Iterator[Any]:
    """Headless Debian chromium under Playwright; each ``new_context()`` is a fresh profile."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is not installed (Debian chromium; .ci/apt-packages)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@contextmanager
def new_page(browser: Any, viewport: tuple[int, int] = (1200, 700)) -> Iterator[Any]:
    """A page in a new, empty browser context; uncaught page errors land in ``page.errors``."""
    context = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    try:
        page = context.new_page()
        page.errors = []
        page.on("pageerror", lambda e: page.errors.append(str(e)))
        yield page
    finally:
        context.close()


# Pixel counting happens in the browser on the PNG Playwright captured: decode it with
# createImageBitmap, read it back with getImageData, count pixels near each colour.
COUNT_COLOURS_JS = """
async ([b64, colours, tol]) => {
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const bmp = await createImageBitmap(new Blob([bytes], {type: "image/png"}));
  const canvas = new OffscreenCanvas(bmp.width, bmp.height);
  const ctx = canvas.getContext("2d");
  ctx.drawImage(bmp, 0, 0);
  const px = ctx.getImageData(0, 0, bmp.width, bmp.height).data;
  const counts = {};
  for (const name of Object.keys(colours)) counts[name] = 0;
  for (let i = 0; i < px.length; i += 4) {
    for (const [name, [r, g, b]] of Object.entries(colours)) {
      if (Math.abs(px[i] - r) <= tol && Math.abs(px[i + 1] - g) <= tol &&
          Math.abs(px[i + 2] - b) <= tol) { counts[name] += 1; break; }
    }
  }
  counts.total = bmp.width * bmp.height;
  return counts;
}
"""


def count_colours(
    page: Any, png: bytes, colours: dict[str, tuple[int, int, int]], tol: int = 12
) -> dict[str, int]:
    import base64

    return dict(page.evaluate(COUNT_COLOURS_JS, [base64.b64encode(png).decode(), colours, tol]))


async def collect_frames(ws_url: str, seconds: float) -> dict[int, dict[str, Any]]:
    """The frame messages a WebSocket client gets in ``seconds``, by frame number."""
    from websockets.asyncio.client import connect

    frames: dict[int, dict[str, Any]] = {}
    async with connect(ws_url) as ws:
        assert json.loads(await ws.recv())["type"] == "hello"
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while (left := end - loop.time()) > 0:
            try:
                msg = json.loads(await asyncio.wait_for(ws.recv(), left))
            except TimeoutError:
                break
            frames[msg["frame"]] = msg
    return frames


def wait_until(predicate: Any, limit: float = 20.0, what: str = "condition") -> None:
    deadline = time.monotonic() + limit
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not met within {limit} s")
        time.sleep(0.05)
