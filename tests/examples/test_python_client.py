"""examples/python_client.py against a live demo: two joints printed, and back after a restart."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest
from harness import ROOT, Demo, live_demo

pytestmark = pytest.mark.slow

CLIENT = ROOT / "examples" / "python_client.py"


@pytest.fixture(scope="module")
def demo() -> Iterator[Demo]:
    with live_demo() as d:
        d.wait_tracking()
        yield d


def check_line(line: str) -> None:
    frame, subject, joint, x, y, z, status = line.split()
    int(frame)
    assert subject.startswith("body-")
    assert joint in ("l_wrist", "r_wrist")
    assert status in ("measured", "predicted", "missing")
    for v in (x, y, z):
        float(v)


def run_client(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(CLIENT), *args], capture_output=True, text=True, timeout=60
    )


def test_python_client_prints_two_joints(demo: Demo) -> None:
    proc = run_client("--url", demo.ws_url, "--count", "10")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("# connected to somtrack ")
    frames = [line for line in lines if not line.startswith("#")]
    assert len(frames) >= 10
    for line in frames:
        check_line(line)
    assert {line.split()[2] for line in frames} == {"l_wrist", "r_wrist"}


def test_python_client_rejects_unknown_joints(demo: Demo) -> None:
    proc = run_client("--url", demo.ws_url, "--joints", "tail")
    assert proc.returncode == 2
    assert "unknown joints ['tail']" in proc.stderr


def test_python_client_reconnects_after_a_restart(demo: Demo) -> None:
    client = subprocess.Popen(
        [sys.executable, str(CLIENT), "--url", demo.ws_url],
        stdout=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    assert client.stdout is not None
    reader = threading.Thread(target=lambda: [lines.put(x) for x in client.stdout], daemon=True)
    reader.start()

    def wait_for(pred: object, limit: float = 60.0) -> str:
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if pred(line):  # type: ignore[operator]
                return line
        raise AssertionError("expected output did not come")

    try:
        wait_for(lambda s: not s.startswith("#"))
        demo.stop(kill=True)  # a crash: the kernel closes its sockets
        wait_for(lambda s: s.startswith("# connection lost"))
        demo.start()
        wait_for(lambda s: s.startswith("# connected"))
        check_line(wait_for(lambda s: not s.startswith("#")).strip())
    finally:
        client.terminate()
        client.wait(10)
        reader.join(5)
        client.stdout.close()
