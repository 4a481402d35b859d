"""examples/browser_client.html + .js in chromium, served from another origin, against the demo."""

from __future__ import annotations

import functools
import threading
import urllib.parse
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest
from harness import ROOT, Demo

pytestmark = pytest.mark.browser


class QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:
        pass


@pytest.fixture
def examples_url() -> Iterator[str]:
    handler = functools.partial(QuietHandler, directory=str(ROOT / "examples"))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()
    thread.join(5)


def test_browser_client_subscribes_to_two_joints(demo: Demo, page: Any, examples_url: str) -> None:
    ws = urllib.parse.quote(demo.ws_url + demo.token_query, safe="")
    page.goto(f"{examples_url}/browser_client.html?ws={ws}&joints=l_wrist,r_wrist")
    page.wait_for_function("() => (window.somtrackFrames || []).length >= 10", timeout=60_000)
    assert page.inner_text("#status") == "open"
    # frames sent before the service applied the subscription may carry everything: check the
    # last ones (the subscription takes effect within a frame or two)
    frames = page.evaluate("window.somtrackFrames")[-5:]
    for frame in frames:
        assert frame["type"] == "frame"
        assert frame["unlabeled"] == []  # the example subscribes without unlabeled markers
        for subject in frame["subjects"]:
            assert set(subject["joints"]) == {"l_wrist", "r_wrist"}
    measured = [
        j["position"]
        for f in frames
        for s in f["subjects"]
        for j in s["joints"].values()
        if j["status"] == "measured"
    ]
    assert measured
    assert all(len(p) == 3 for p in measured)
    assert "l_wrist" in page.inner_text("#out")
    assert page.errors == []


def test_browser_client_maps_room_to_three(page: Any, examples_url: str) -> None:
    page.goto(f"{examples_url}/browser_client.html?ws=ws://127.0.0.1:9/ws")
    got = page.evaluate(
        """async (url) => (await import(url)).roomToThree([1000, 2000, 3000])""",
        f"{examples_url}/browser_client.js",
    )
    assert got == [1, 3, -2]  # x stays, room z (up) becomes y, room y becomes -z
