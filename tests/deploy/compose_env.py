"""deploy/compose.yaml as compose reads it: its variable interpolation and the variables of
deploy/env.example (shared by test_compose.py and test_image_recipe.py), and Mosquitto's
config format (shared by test_compose.py and test_host_install.py)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "deploy" / "compose.yaml"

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
    """The variables of deploy/env.example (what deploy/.env starts from)."""
    env = {}
    for line in (ROOT / "deploy" / "env.example").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, _, v = line.partition("=")
            env[k.strip()] = v.strip()
    return env


def load_compose(env: dict[str, str] | None = None) -> dict[str, Any]:
    """compose.yaml, YAML merge keys resolved, interpolated with ``env`` (env.example's)."""
    return interpolate(yaml.safe_load(COMPOSE.read_text()),
                       env_example() if env is None else env)


def mosquitto_options(text: str) -> dict[str, list[str]]:
    """A Mosquitto config's options: each name with the values it is given, in order
    (comments and blank lines skipped)."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        words = line.split(None, 1)
        if words and not words[0].startswith("#"):
            out.setdefault(words[0], []).append(words[1] if len(words) > 1 else "")
    return out
