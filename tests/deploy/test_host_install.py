"""The install without containers (deploy/README.md, "Without containers"): the systemd
units and Mosquitto's conf.d snippet under Debian's own mosquitto.conf."""

from __future__ import annotations

import getpass
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from tests.companion.conftest import free_port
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
    port = free_port()
    etc = tmp_path / "etc"
    (etc / "conf.d").mkdir(parents=True)
    (etc / "linelander").mkdir()
    (tmp_path / "lib").mkdir()
    shutil.copy2(ROOT / "deploy" / "mosquitto" / "acl", etc / "linelander" / "acl")
    subprocess.run(["mosquitto_passwd", "-c", "-b", str(etc / "linelander" / "passwd"),
                    "health", "h-secret"], check=True, capture_output=True, timeout=10)
    snippet = (SNIPPET.read_text().replace("listener 1883", f"listener {port} 127.0.0.1")
               .replace("/etc/mosquitto/linelander/", f"{etc}/linelander/"))
    (etc / "conf.d" / "linelander.conf").write_text(snippet)
    main = (DEBIAN_MOSQUITTO_CONF.replace("/run/mosquitto/", f"{tmp_path}/")
            .replace("/var/lib/mosquitto/", f"{tmp_path}/lib/")
            .replace("/var/log/mosquitto/", f"{tmp_path}/")
            .replace("/etc/mosquitto/conf.d", f"{etc}/conf.d"))
    # Run as root, mosquitto drops to user "mosquitto", which cannot read tmp_path.
    (etc / "mosquitto.conf").write_text(f"user {getpass.getuser()}\n{main}")
    log = tmp_path / "stderr.log"

    def logs() -> str:
        return "".join(f.read_text() for f in (log, tmp_path / "mosquitto.log") if f.exists())
    with log.open("wb") as err:
        proc = subprocess.Popen(["mosquitto", "-c", str(etc / "mosquitto.conf"), "-v"],
                                stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 5.0
        while True:
            assert proc.poll() is None, logs()
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the broker never listened"
                time.sleep(0.1)

        def sub(*auth: str) -> int:
            return subprocess.run(["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), *auth,
                                   "-t", "$SYS/broker/uptime", "-C", "1", "-W", "3"],
                                  capture_output=True, timeout=10, check=False).returncode
        assert sub("-u", "health", "-P", "h-secret") == 0
        assert sub() != 0
    finally:
        proc.kill()
        proc.wait(timeout=5)
