"""Settings precedence (defaults < TOML < env < flags) and one-line errors."""

from __future__ import annotations

import pytest

from service.cli import main
from service.config import ConfigError, Settings, load_settings


def test_defaults_are_safe() -> None:
    s = load_settings(environ={})
    assert s.udp_address == ("0.0.0.0", 5000)
    assert s.http_address == ("127.0.0.1", 8765)  # loopback only by default
    assert s.skeleton == "paper-19"
    assert s.token is None
    assert s.heads == []
    assert s.max_message_bytes == 4096


def test_precedence_defaults_file_env_flags(tmp_path) -> None:
    toml = tmp_path / "somtrack.toml"
    toml.write_text(
        'udp = "0.0.0.0:6000"\nhttp = "127.0.0.1:9000"\nlog_level = "debug"\n'
        "heads = [3, 4]\nrcvbuf = 1234\n"
    )
    env = {"SOMTRACK_HTTP": "127.0.0.1:9100", "SOMTRACK_HEADS": "5,6", "SOMTRACK_LSL": "true"}
    s = load_settings(toml, {"http": "127.0.0.1:9200", "rcvbuf": None}, environ=env)
    assert s.udp == "0.0.0.0:6000"  # file beats default
    assert s.log_level == "debug"
    assert s.heads == [5, 6]  # env beats file
    assert s.lsl is True
    assert s.http == "127.0.0.1:9200"  # flag beats env
    assert s.rcvbuf == 1234  # a flag not given (None) does not override
    only_file = load_settings(toml, environ={})
    assert only_file.http == "127.0.0.1:9000"
    assert only_file.heads == [3, 4]


def test_env_accepts_json_lists() -> None:
    s = load_settings(environ={"SOMTRACK_ALLOWLIST": '["10.0.0.0/8", "127.0.0.1"]'})
    assert s.allowlist == ["10.0.0.0/8", "127.0.0.1"]


@pytest.mark.parametrize(
    ("overrides", "env", "needle"),
    [
        ({"udp": "nowhere"}, {}, "'udp'"),
        ({"http": "127.0.0.1:99999"}, {}, "'http'"),
        ({"log_level": "loud"}, {}, "'debug', 'info', 'warning' or 'error'"),
        ({"tracker": "magic"}, {}, "'paper' or 'robust'"),
        ({"skeleton": "no-such-skeleton"}, {}, "paper-19"),
        ({"multicast": "10.0.0.1"}, {}, "multicast"),
        ({"allowlist": "not-an-ip"}, {}, "'allowlist'"),
        ({}, {"SOMTRACK_HEADS": "a,b"}, "'heads'"),
        ({}, {"SOMTRACK_MAX_MESSAGE_BYTES": "1"}, "'max_message_bytes'"),
    ],
)
def test_bad_settings_give_one_line_naming_the_setting(overrides, env, needle) -> None:
    with pytest.raises(ConfigError) as info:
        load_settings(None, overrides, environ=env)
    message = str(info.value)
    assert "\n" not in message
    assert needle in message


def test_unknown_setting_in_file_is_named(tmp_path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text('colour = "red"\n')
    with pytest.raises(ConfigError, match="unknown setting 'colour'"):
        load_settings(toml, environ={})


def test_missing_and_broken_config_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_settings(tmp_path / "absent.toml", environ={})
    bad = tmp_path / "bad.toml"
    bad.write_text("udp = \n")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_settings(bad, environ={})


def test_load_settings_restores_environment(monkeypatch) -> None:
    monkeypatch.setenv("SOMTRACK_UDP", "0.0.0.0:7777")
    assert load_settings(environ={}).udp == "0.0.0.0:5000"
    assert load_settings().udp == "0.0.0.0:7777"


def test_every_setting_has_a_flag() -> None:
    from service.cli import build_parser

    parser = build_parser()
    serve = parser._subparsers._group_actions[0].choices["serve"]  # type: ignore[union-attr]
    dests = {a.dest for a in serve._actions}
    assert set(Settings.model_fields) <= dests


def test_cli_config_error_exits_2_with_one_line(capsys) -> None:
    assert main(["serve", "--udp", "nonsense"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert err.startswith("somtrack serve: error: setting 'udp'")


def test_cli_env_error_exits_2(monkeypatch, capsys) -> None:
    monkeypatch.setenv("SOMTRACK_LOG_LEVEL", "chatty")
    assert main(["serve"]) == 2
    assert "SOMTRACK_LOG_LEVEL" in capsys.readouterr().err
