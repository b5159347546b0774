"""PanelServer's console banner: where a tablet on the field network reaches the panel."""

from __future__ import annotations

import ipaddress

from companion.panel.server import PanelServer, lan_addresses
from companion.service import CompanionService
from tests.panel.conftest import panel_settings


def test_bound_to_any_interface_the_banner_gives_lan_addresses(
        service: CompanionService) -> None:
    """On 0.0.0.0 the first URL printed is a LAN address, and the line says it listens on
    any interface; loopback is only listed as an extra."""
    p = PanelServer(service, panel_settings(host="0.0.0.0", port=8080))
    line = p.banner(["192.168.4.1", "10.3.0.7"])
    assert line.startswith("panel:  http://192.168.4.1:8080/")
    assert "any interface" in line
    assert "http://10.3.0.7:8080/" in line
    bare = p.banner([])
    assert "any interface" in bare
    assert "no LAN address found" in bare


def test_bound_to_one_address_the_banner_is_that_url(service: CompanionService) -> None:
    """A specific bind address is printed as it is (the demo and tests parse the URL)."""
    p = PanelServer(service, panel_settings(host="127.0.0.1", port=8080))
    assert p.banner().split()[-1] == "http://127.0.0.1:8080/"


def test_lan_addresses_are_real_non_loopback_ipv4() -> None:
    """Whatever the host has, the list holds only usable IPv4 addresses (maybe none)."""
    for a in lan_addresses():
        ip = ipaddress.ip_address(a)
        assert ip.version == 4
        assert not ip.is_loopback
        assert not ip.is_unspecified
