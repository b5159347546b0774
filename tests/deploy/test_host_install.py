"""The install without containers (deploy/README.md, "Without containers"): the systemd
units and Mosquitto's conf.d snippet under Debian's own mosquitto.conf."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.companion.conftest import AuthBroker
from tests.deploy.compose_env import mosquitto_options

ROOT = Path(__file__).resolve().parents[2]
UNITS = ROOT / "deploy" / "systemd"
SNIPPET = ROOT / "deploy" / "mosquitto" / "conf.d" / "linelander.conf"
README = ROOT / "deploy" / "README.md"

DEBIAN_MOSQUITTO_CONF = """\
# Place your local configuration in /etc/mosquitto/conf.d/
#
# A full description of the configuration file is at
# /usr/share/doc/mosquitto/examples/mosquitto.conf.example

pid_file /run/mosquitto/mosquitto.pid

persistence true
persistence_location /var/lib/mosquitto/

log_dest file /var/log/mosquitto/mosquitto.log

include_dir /etc/mosquitto/conf.d
"""
"""/etc/mosquitto/mosquitto.conf as Debian 12 ships it (mosquitto 2.0.11-1.2+deb12u2, the
package's conffile, md5 9cdb6b0ea869818b4e3dc5ee610d1fb4); Raspberry Pi OS ships the same."""

HARDENING = ("NoNewPrivileges", "ProtectSystem", "ProtectHome", "PrivateTmp",
             "ProtectKernelTunables", "ProtectKernelModules", "ProtectControlGroups",
             "RestrictSUIDSGID", "LockPersonality", "CapabilityBoundingSet")


def _unit(name: str) -> dict[str, list[str]]:
    """key → values of a unit file (continuation lines joined)."""
    out: dict[str, list[str]] = {}
    text = (UNITS / name).read_text().replace("\\\n", " ")
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


def test_sim_unit_is_hardened_like_the_companion_unit() -> None:
    """The bench simulator's unit carries every hardening setting of the companion's, with
    the same values, and gives numba a writable cache (ProtectSystem=strict)."""
    companion, sim = _unit("linelander-companion.service"), _unit("linelander-sim.service")
    for key in HARDENING:
        assert key in companion, key
        assert sim.get(key) == companion[key], f"linelander-sim.service: {key}"
    (cache,) = [v.split("=", 1)[1] for v in sim["Environment"]
                if v.startswith("NUMBA_CACHE_DIR=")]
    dirs = " ".join(sim["CacheDirectory"]).split()
    assert cache.removeprefix("/var/cache/") in dirs, cache


@pytest.mark.parametrize("name", ["linelander-companion.service", "linelander-sim.service"])
def test_unit_documentation_is_installed(name: str) -> None:
    """Every file:// Documentation= of a unit is a path the README's procedure installs."""
    docs = _unit(name).get("Documentation", [])
    assert docs, f"{name} has no Documentation="
    readme = README.read_text()
    for url in " ".join(docs).split():
        if url.startswith("file://"):
            path = url.removeprefix("file://")
            assert re.search(rf"install\b[^\n]*\s{re.escape(path)}\b", readme), (
                f"{name}: {path} is not installed by deploy/README.md")


def test_snippet_repeats_nothing_debian_sets() -> None:
    """conf.d/linelander.conf sets none of the options Debian's mosquitto.conf sets (Mosquitto
    refuses a duplicate persistence_location, and a second pid file or log is wrong)."""
    clash = (mosquitto_options(SNIPPET.read_text()).keys()
             & mosquitto_options(DEBIAN_MOSQUITTO_CONF).keys())
    assert not clash, clash


@pytest.mark.network
def test_mosquitto_starts_with_the_snippet_under_debians_config(tmp_path: Path) -> None:
    """Debian's stock mosquitto.conf plus conf.d/linelander.conf (paths made local): the
    broker starts, refuses anonymous clients and lets the health user read its uptime."""
    if shutil.which("mosquitto") is None or shutil.which("mosquitto_sub") is None:
        pytest.skip("mosquitto / mosquitto_sub not installed")
    paths = {"/run/mosquitto/": "", "/var/lib/mosquitto/": "lib/", "/var/log/mosquitto/": "",
             "/etc/mosquitto/conf.d": "etc/conf.d"}
    with AuthBroker(tmp_path, {"health": "h-secret"}, main=DEBIAN_MOSQUITTO_CONF,
                    paths=paths, args=["-v"]) as b:
        def sub(*auth: str) -> int:
            return subprocess.run(["mosquitto_sub", "-h", "127.0.0.1", "-p", str(b.port),
                                   *auth, "-t", "$SYS/broker/uptime", "-C", "1", "-W", "3"],
                                  capture_output=True, timeout=10, check=False).returncode
        assert sub("-u", "health", "-P", "h-secret") == 0
        assert sub() != 0
