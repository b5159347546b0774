"""Settings: defaults, files, environment, validation with clear messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.config import landing_params, load_settings
from companion.control.params import GateParams
from companion.control.phases import HandbackMode
from companion.errors import ConfigError


def test_defaults_are_valid_and_safe() -> None:
    """With nothing configured the settings validate, with the DESIGN.md defaults."""
    s = load_settings(environ={})
    assert s.mavlink.component_id == 191
    assert s.watchdogs.heartbeat_timeout_s == 1.5
    assert s.watchdogs.cable_stale_s == 0.5
    assert s.mqtt.pose_topic == "linelander/drone1/cable_pose"
    p = landing_params(s, GateParams())
    assert p.aborts.max_cable_age_s == 0.5
    assert p.handback_mode is HandbackMode.LOITER


def test_yaml_file_then_environment(tmp_path: Path) -> None:
    """A YAML file overrides the defaults and environment variables override the file."""
    f = tmp_path / "c.yaml"
    f.write_text("mavlink:\n  url: udpin:0.0.0.0:14550\nmqtt:\n  vehicle: alpha\n"
                 "control:\n  hlpc:\n    kp_y_1_s: 1.1\n")
    s = load_settings(f, environ={"LINELANDER_MQTT__VEHICLE": "bravo"})
    assert s.mavlink.url == "udpin:0.0.0.0:14550"
    assert s.mqtt.vehicle == "bravo"
    assert landing_params(s, GateParams()).hlpc.kp_y_1_s == 1.1


def test_toml_file_named_by_environment(tmp_path: Path) -> None:
    """LINELANDER_CONFIG names the file; TOML works like YAML."""
    f = tmp_path / "c.toml"
    f.write_text('[mavlink]\nurl = "serial:/dev/ttyAMA0:921600"\n[control]\nrate_hz = 25\n')
    s = load_settings(environ={"LINELANDER_CONFIG": str(f)})
    assert s.mavlink.parsed_url().device == "/dev/ttyAMA0"
    assert s.control.rate_hz == 25


@pytest.mark.parametrize(("env", "key"), [
    ({"LINELANDER_WATCHDOGS__HEARTBEAT_TIMEOUT_S": "4"}, "watchdogs.heartbeat_timeout_s"),
    ({"LINELANDER_WATCHDOGS__CABLE_STALE_S": "2"}, "watchdogs.cable_stale_s"),
    ({"LINELANDER_MAVLINK__URL": "http://x:1"}, "mavlink.url"),
    ({"LINELANDER_CONTROL__RATE_HZ": "500"}, "control.rate_hz"),
    ({"LINELANDER_MQTT__VEHICLE": "Has Spaces"}, "mqtt.vehicle"),
])
def test_unsafe_or_malformed_values_name_the_key(env: dict[str, str], key: str) -> None:
    """A refused value fails at start with a message naming its key."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_settings(environ=env)


def test_unknown_keys_are_refused(tmp_path: Path) -> None:
    """Typos do not pass silently: unknown sections, keys and core overrides are refused."""
    f = tmp_path / "c.yaml"
    f.write_text("mavlnk:\n  url: tcp:1.2.3.4:5\n")
    with pytest.raises(ConfigError, match="mavlnk"):
        load_settings(f, environ={})
    with pytest.raises(ConfigError, match="kp_yy"):
        load_settings(environ={}, control={"hlpc": {"kp_yy": 1.0}})
    with pytest.raises(ConfigError, match="max_descent"):
        load_settings(environ={}, control={"hlpc": {"max_descent_m_s": -1.0}})


def test_missing_or_unreadable_file(tmp_path: Path) -> None:
    """A named file that is missing, of an unknown kind, or unparsable is an error."""
    with pytest.raises(ConfigError, match="not found"):
        load_settings(tmp_path / "nope.yaml", environ={})
    (tmp_path / "c.ini").write_text("x")
    with pytest.raises(ConfigError, match="yaml"):
        load_settings(tmp_path / "c.ini", environ={})
    bad = tmp_path / "bad.yaml"
    bad.write_text("mavlink: [unclosed\n")
    with pytest.raises(ConfigError):
        load_settings(bad, environ={})


def test_secrets_are_redacted() -> None:
    """The MQTT password never appears in the dumped (logged) settings."""
    s = load_settings(environ={"LINELANDER_MQTT__PASSWORD": "hunter2"})
    assert "hunter2" not in str(s.model_dump(mode="json"))
    assert s.mqtt.password is not None
    assert s.mqtt.password.get_secret_value() == "hunter2"


def test_shipped_example_config_loads() -> None:
    """The example settings file in companion/data validates."""
    from companion.gating import DEFAULT_MAP

    s = load_settings(DEFAULT_MAP.parent / "companion.example.yaml", environ={})
    assert s.mavlink.parsed_url().device == "/dev/ttyAMA0"
    assert s.control.landed_policy == "land"
