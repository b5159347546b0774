"""deploy/compose.yaml against the Compose Specification's JSON schema (no container engine
runs here, so ``docker compose config`` cannot), plus the deployment rules the schema
cannot express (profiles, health checks, log rotation, non-root, host network)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "deploy" / "compose.yaml"
SCHEMA = Path(__file__).with_name("compose_spec.json")
"""The Compose Specification schema, vendored from the docker-compose 1.29.2 wheel
(compose/config/compose_spec.json, Apache-2.0)."""

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?])([^}]*))?\}")


def interpolate(value: Any, env: dict[str, str]) -> Any:
    """Compose's variable interpolation: ${VAR}, ${VAR:-default}, ${VAR:?error}, $$."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def sub(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3)
        got = env.get(name)
        if op in (":-", "-"):
            return got if got else (arg or "")
        if op in (":?", "?"):
            if not got:
                raise KeyError(f"required variable {name}: {arg}")
            return got
        return got or ""
    return _VAR.sub(sub, value.replace("$$", "\0")).replace("\0", "$")


def env_example() -> dict[str, str]:
    env = {}
    for line in (ROOT / "deploy" / "env.example").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, _, v = line.partition("=")
            env[k.strip()] = v.strip()
    return env


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    doc = yaml.safe_load(COMPOSE.read_text())
    return interpolate(doc, env_example())


def _services(compose: dict[str, Any], profile: str) -> dict[str, dict[str, Any]]:
    return {n: s for n, s in compose["services"].items() if profile in s.get("profiles", [])}


def test_compose_file_validates_against_the_compose_spec(compose: dict[str, Any]) -> None:
    """The interpolated compose file is valid under the Compose Specification schema."""
    jsonschema_rs = pytest.importorskip("jsonschema_rs")
    schema = json.loads(SCHEMA.read_text())
    validator = jsonschema_rs.Draft201909Validator(schema)
    errors = [f"{'/'.join(map(str, e.instance_path))}: {e.message}"
              for e in validator.iter_errors(compose)]
    assert not errors, errors


def test_the_schema_catches_a_broken_file(compose: dict[str, Any]) -> None:
    """The validator is not vacuous: a misspelt key and a bad restart type are refused."""
    jsonschema_rs = pytest.importorskip("jsonschema_rs")
    validator = jsonschema_rs.Draft201909Validator(json.loads(SCHEMA.read_text()))
    bad = json.loads(json.dumps(compose))
    bad["services"]["companion"]["helthcheck"] = {"test": "true"}
    assert not validator.is_valid(bad)
    bad = json.loads(json.dumps(compose))
    bad["services"]["companion"]["restart"] = ["always"]
    assert not validator.is_valid(bad)


def test_a_missing_secret_is_refused_at_interpolation() -> None:
    """Without MQTT_COMPANION_PASSWORD the file does not interpolate (compose refuses too)."""
    env = {k: v for k, v in env_example().items() if k != "MQTT_COMPANION_PASSWORD"}
    with pytest.raises(KeyError, match="MQTT_COMPANION_PASSWORD"):
        interpolate(yaml.safe_load(COMPOSE.read_text()), env)


@pytest.mark.parametrize(("profile", "expected"), [
    ("bench", {"mosquitto", "sim", "companion-bench"}),
    ("field", {"mosquitto-field", "mavlink-router", "companion"}),
])
def test_profiles_hold_the_stack(compose: dict[str, Any], profile: str,
                                 expected: set[str]) -> None:
    """Each profile holds its stack and depends only on services of the same profile."""
    svcs = _services(compose, profile)
    assert set(svcs) == expected
    for name, s in svcs.items():
        for dep in s.get("depends_on", {}):
            assert dep in svcs, f"{name} depends on {dep} outside profile {profile}"
        assert s["restart"] == "unless-stopped", name
        log = s["logging"]
        assert log["driver"] == "json-file"
        assert log["options"]["max-size"], name
        assert log["options"]["max-file"], name


def test_companion_services_are_safe_to_run(compose: dict[str, Any]) -> None:
    """Companions: non-root, no privileges, a health check on /healthz, the config mounted,
    waiting for a healthy broker; the field one on the host network with the serial group."""
    for name in ("companion", "companion-bench"):
        s = compose["services"][name]
        assert s["user"] == "10001:10001"
        assert not s.get("privileged")
        assert s["cap_drop"] == ["ALL"]
        assert s["healthcheck"]["test"][:2] == ["CMD", "python"]
        assert s["healthcheck"]["test"][2].endswith("healthcheck.py")
        assert any(v.endswith(":/etc/linelander/companion.yaml:ro") for v in s["volumes"])
        broker = next(d for d in s["depends_on"] if d.startswith("mosquitto"))
        assert s["depends_on"][broker]["condition"] == "service_healthy"
        assert s["environment"]["LINELANDER_MQTT__PASSWORD"] == "change-me"
        for v in s["volumes"]:
            src = v.split(":")[0]
            if src.startswith("./"):
                assert (COMPOSE.parent / src).exists(), src
    field = compose["services"]["companion"]
    assert field["network_mode"] == "host"
    assert field["group_add"] == [env_example()["DIALOUT_GID"]]
    router = compose["services"]["mavlink-router"]
    assert router["devices"][0].endswith(":/dev/ttyFCU")
    assert router["network_mode"] == "host"


def test_no_secret_reaches_the_image() -> None:
    """Password files and deploy/.env are made on the board and never enter the image."""
    ignore = (ROOT / ".dockerignore").read_text().splitlines()
    assert "**" in ignore
    assert "deploy/**/*.passwd" in ignore
    assert "!deploy/.env" not in ignore


def test_field_profile_needs_no_bench_secret() -> None:
    """Compose interpolates every service before it picks a profile: a field .env without
    the bench-only simulator password must still interpolate (the bench sim gets "" and
    refuses to start, loudly)."""
    doc = yaml.safe_load(COMPOSE.read_text())
    field_env = {k: v for k, v in env_example().items() if k != "MQTT_LIDAR_PASSWORD"}
    out = interpolate(doc, field_env)
    assert out["services"]["sim"]["environment"]["LINELANDER_SIM_MQTT_PASSWORD"] == ""
