"""`linelander demo --scripted`: the whole stack flies a TSLS landing with nobody at it."""

from __future__ import annotations

import json

import pytest

from tests.panel.stack import DemoProcess

pytestmark = [pytest.mark.network, pytest.mark.slow]


def test_scripted_demo_lands() -> None:
    """Embedded broker, simulator, companion, panel, scripted ground station: the landing
    started through the panel's API succeeds and the command exits 0."""
    with DemoProcess("--scripted", "--port", "0") as demo:
        assert "(embedded)" in demo.wait_line("linelander demo: broker", 30.0)
        demo.wait_line("panel:", 90.0)
        token = demo.wait_line("token:", 5.0).split()[-1]
        assert len(token) >= 8
        demo.wait_line("ready:", 150.0)
        outcome = json.loads(demo.wait_line('{"outcome"', 200.0))
        rc = demo.finish(30.0)
    assert outcome["outcome"] == "landed", outcome
    assert outcome["success"] is True, outcome
    assert outcome["simulator_verdict"] == "SUCCESS", outcome
    assert outcome["phases"][-3:] == ["DESCEND", "TOUCHDOWN", "LANDED"]
    assert rc == 0, "\n".join(demo.lines)
