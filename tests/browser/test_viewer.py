"""The viewer in Debian chromium against a live ``somtrack demo``: connects, draws, reconnects."""

from __future__ import annotations

from typing import Any

import pytest
from harness import ROOT, Demo, count_colours

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ARTIFACTS = ROOT / "artifacts"
BACKGROUND = (0x10, 0x13, 0x18)
MEASURED = (0x2E, 0xCC, 0x71)
PREDICTED = (0xF5, 0xA6, 0x23)


def wait_tracking(page: Any, frames: int = 30) -> None:
    page.wait_for_function(
        f"""() => {{ const v = window.somtrackViewer;
            return v && v.connected && v.frames > {frames} &&
              Object.values(v.subjects).some((s) => s.state === "tracking"); }}""",
        timeout=60_000,
    )


def test_viewer_draws_the_live_skeleton(demo: Demo, page: Any) -> None:
    page.goto(demo.url + demo.token_query)
    wait_tracking(page)
    page.wait_for_timeout(500)  # a few more frames and the panel's 250 ms refresh

    # the side panel: stream connected, a subject tracking, frame rate and source filled
    assert page.get_attribute("#conn", "data-state") == "open"
    row = page.locator("#subjects tbody tr").first
    assert "tracking" in row.inner_text()
    assert page.inner_text("#fps").endswith("Hz")
    assert "receiving" in page.inner_text("#source")
    assert page.inner_text("#server").startswith("somtrack ")

    # the canvas: mostly background, and a few hundred pixels of joint colours
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "viewer.png"))
    png = page.locator("#view canvas").screenshot()
    counts = count_colours(
        page, png, {"background": BACKGROUND, "measured": MEASURED, "predicted": PREDICTED}
    )
    assert counts["background"] > 0.3 * counts["total"], counts
    joints = counts["measured"] + counts["predicted"]
    assert joints > 300, counts  # 19 spheres, the head 7 cm across
    assert joints < 0.2 * counts["total"], counts

    # hover: the head joint's name and its source show in the tooltip (the subject walks, so
    # aim again until the pointer lands on it)
    subject = next(iter(page.evaluate("Object.keys(window.somtrackViewer.subjects)")))
    for attempt in range(40):
        pos = page.evaluate(f"window.somtrackViewer.project('{subject}', 'head')")
        assert pos is not None
        page.mouse.move(pos["x"] + attempt % 2, pos["y"])
        if page.is_visible("#tooltip"):
            break
        page.wait_for_timeout(50)
    assert page.is_visible("#tooltip"), "no tooltip over the head joint"
    tip = page.inner_text("#tooltip")
    assert tip.startswith(f"head ({subject})")
    assert "body" in tip or "marker" in tip
    assert page.errors == []


def test_viewer_reconnects_when_the_service_restarts(demo: Demo, page: Any) -> None:
    page.goto(demo.url + demo.token_query)
    wait_tracking(page, frames=5)
    demo.stop(kill=True)  # a crash: the kernel closes its sockets
    page.wait_for_function("() => !window.somtrackViewer.connected", timeout=10_000)
    assert page.get_attribute("#conn", "data-state") in ("closed", "connecting")
    before = page.evaluate("window.somtrackViewer.frames")
    demo.start()  # same port
    page.wait_for_function(
        f"() => window.somtrackViewer.connects >= 2 && "
        f"window.somtrackViewer.frames > {before + 10}",
        timeout=60_000,
    )
    assert page.get_attribute("#conn", "data-state") == "open"
    assert page.errors == []


def test_viewer_passes_the_token_on(demo: Demo, page: Any) -> None:
    page.goto(demo.url + demo.token_query)
    page.wait_for_function(
        "() => window.somtrackViewer.frames > 0 && window.somtrackViewer.dropped !== null",
        timeout=60_000,
    )
    page.goto(demo.url)  # without it the stream is refused and the page keeps retrying
    page.wait_for_timeout(1500)
    assert page.evaluate("window.somtrackViewer.frames") == 0
    assert page.get_attribute("#conn", "data-state") != "open"
