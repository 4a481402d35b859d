"""deploy/: the files parse, name only real metrics and settings, and the example config loads."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from service.config import Settings, load_settings
from service.metrics import Metrics
from service.nats_bridge import NatsMetrics

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
METRIC = re.compile(r"\bsomtrack_[a-z_]+")


def known_metric_names() -> set[str]:
    """Every family and sample name the service (and its NATS bridge) can expose."""
    metrics = Metrics()
    NatsMetrics(metrics.registry)
    names: set[str] = set()
    for family in metrics.registry.collect():
        names.add(family.name)
        kind = family.type
        if kind == "counter":
            names.add(family.name + "_total")
        if kind == "histogram":
            names.update(family.name + s for s in ("_bucket", "_sum", "_count"))
        names.update(sample.name for sample in family.samples)
    return names


def dashboard() -> dict:
    return json.loads((DEPLOY / "grafana/dashboards/somtrack.json").read_text())


def test_dashboard_queries_name_only_real_metrics() -> None:
    exprs = [t["expr"] for p in dashboard()["panels"] for t in p["targets"]]
    used = {m for e in exprs for m in METRIC.findall(e)}
    assert used, "the dashboard queries no somtrack metric"
    assert used - known_metric_names() == set()


def test_dashboard_shows_what_operators_need() -> None:
    text = json.dumps(dashboard())
    for metric in (
        "somtrack_frames_published_total",
        "somtrack_frame_latency_seconds_bucket",
        "somtrack_frames_dropped_total",
        "somtrack_ws_clients",
        "somtrack_subject_state",
    ):
        assert metric in text
    panels = dashboard()["panels"]
    assert len({p["id"] for p in panels}) == len(panels)
    assert any(p["type"] == "heatmap" for p in panels)


def compose_services(text: str) -> dict[str, list[str]]:
    """The top-level ``services:`` of a compose file: name -> its indented lines.

    A tiny reader for the subset compose.yaml uses (PyYAML is not a dependency): two-space
    indentation, no tabs, no flow mappings at the top level.
    """
    assert "\t" not in text
    services: dict[str, list[str]] = {}
    current: str | None = None
    in_services = False
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if not line.startswith(" "):
            in_services = line.rstrip() == "services:"
            current = None
            continue
        if in_services and re.fullmatch(r"  [a-z][a-z0-9_-]*:", line):
            current = line.strip()[:-1]
            services[current] = []
        elif in_services and current is not None:
            assert line.startswith("    "), f"bad indentation: {line!r}"
            services[current].append(line)
    return services


def test_compose_has_the_stack() -> None:
    text = (DEPLOY / "compose.yaml").read_text()
    services = compose_services(text)
    assert set(services) >= {"somtrack", "replay", "nats", "relay", "prometheus", "grafana"}
    somtrack = "\n".join(services["somtrack"])
    assert '"5000:5000/udp"' in somtrack  # UDP published explicitly
    assert "SOMTRACK_NATS" in somtrack
    # every SOMTRACK_* variable is a real setting
    for var in re.findall(r"\bSOMTRACK_([A-Z_]+)", text):
        assert var.lower() in Settings.model_fields, var
    # every file the compose file mounts exists
    for src in re.findall(r"- (\./[^:]+):", text):
        assert (DEPLOY / src).exists(), src


def test_prometheus_scrapes_the_service() -> None:
    text = (DEPLOY / "prometheus/prometheus.yml").read_text()
    assert "metrics_path: /metrics" in text
    assert '"somtrack:8765"' in text
    datasource = (DEPLOY / "grafana/provisioning/datasources/prometheus.yaml").read_text()
    uid = re.search(r"uid: (\S+)", datasource)
    assert uid is not None
    panel_uids = {p["datasource"]["uid"] for p in dashboard()["panels"]}
    assert panel_uids == {uid.group(1)}


def test_dockerfile_is_non_root_with_healthcheck_and_udp() -> None:
    text = (DEPLOY / "Dockerfile").read_text()
    final = text[text.rindex("\nFROM ") :]
    assert re.search(r"^USER (?!0\b|root\b)\S+", final, re.M)
    assert "HEALTHCHECK" in final
    assert "/healthz" in final
    assert re.search(r"^EXPOSE .*5000/udp", final, re.M)
    assert "network_mode: host" in text or "--network host" in text


def test_dockerfile_copies_files_that_exist() -> None:
    root = DEPLOY.parent
    for line in (DEPLOY / "Dockerfile").read_text().splitlines():
        if not line.startswith("COPY ") or "--from=" in line:
            continue
        *sources, _dest = line.split()[1:]
        for src in sources:
            assert (root / src).exists(), src
    lock = (root / "requirements.lock").read_text().lower()
    text = (DEPLOY / "Dockerfile").read_text()
    removed = re.search(r"pip uninstall -y ([^\n]+\\\n[^\n]+)", text)
    assert removed is not None
    for name in removed.group(1).replace("\\", " ").split():
        assert f"\n{name}==" in lock, name  # only dev tools the lock really installs


def test_example_config_loads_and_names_every_setting(tmp_path: Path) -> None:
    path = DEPLOY / "somtrack.toml"
    settings = load_settings(path, environ={})
    assert settings.http == "0.0.0.0:8765"
    text = path.read_text()
    keys = set(re.findall(r"^#? ?([a-z_]+) = ", text, re.M))
    assert keys == set(Settings.model_fields)
    # and the commented values are valid too: uncomment everything and load again
    uncommented = re.sub(r"^# ([a-z_]+ = )", r"\1", text, flags=re.M)
    full = tmp_path / "all.toml"
    full.write_text(uncommented)
    every = load_settings(full, environ={})
    assert every.heads == [1, 2]
    assert every.nats == "nats://127.0.0.1:4222"


def test_env_file_names_real_settings() -> None:
    text = (DEPLOY / "somtrack.env").read_text()
    for var in re.findall(r"^#?SOMTRACK_([A-Z_]+)=", text, re.M):
        assert var.lower() in Settings.model_fields, var


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not found")
def test_systemd_unit_verifies(tmp_path: Path) -> None:
    somtrack = shutil.which("somtrack") or str(Path(__file__).parents[2] / ".venv/bin/somtrack")
    if not Path(somtrack).exists():
        pytest.skip("no somtrack executable to point ExecStart at")
    unit = (DEPLOY / "somtrack.service").read_text()
    assert "Restart=on-failure" in unit
    assert "DynamicUser=yes" in unit
    assert "EnvironmentFile=" in unit
    # ExecStart must name an executable that exists here; the rest is verified as shipped
    unit = unit.replace("/opt/somtrack/bin/somtrack", somtrack)
    path = tmp_path / "somtrack.service"
    path.write_text(unit)
    proc = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    # verify exits 0 on unknown keys and bad values; it names the file and line for each
    problems = [line for line in (proc.stdout + proc.stderr).splitlines() if str(path) in line]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert problems == [], problems
