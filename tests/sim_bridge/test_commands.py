"""COMMAND_LONG / COMMAND_INT handlers: every command is ACKed, whatever its parameters."""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_bridge.fcu.autopilot import MavResult
from sim_bridge.fcu.commands import COMMANDS, MAX_MSG_ID, Command
from sim_bridge.fcu.endpoint import FcuEndpoint, Link
from sim_bridge.fcu.wire import mavlink as mav
from tests.sim_bridge.mavbench import Bench

INT32_MAX = 2**31 - 1


def test_get_message_interval_above_uint16_is_acked_not_raised() -> None:
    """An id MESSAGE_INTERVAL cannot carry (uint16) is FAILED, as ArduPilot, with no
    reply; the link keeps working."""
    b = Bench()
    assert b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 70_000) == MavResult.FAILED
    assert b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, MAX_MSG_ID) == MavResult.FAILED
    assert b.of_type("MESSAGE_INTERVAL") == []
    assert b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT
                     ) == MavResult.ACCEPTED
    assert b.of_type("MESSAGE_INTERVAL")[-1].interval_us == 1_000_000


def test_get_message_interval_of_an_unbuilt_message_is_failed() -> None:
    """A message this FCU never builds: MESSAGE_INTERVAL 0 ("not available") and
    FAILED (``handle_command_get_message_interval``)."""
    b = Bench()
    assert b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 12345) == MavResult.FAILED
    reply = b.of_type("MESSAGE_INTERVAL")[-1]
    assert (reply.message_id, reply.interval_us) == (12345, 0)


@pytest.mark.parametrize("interval_us", [3e9, 1e12, 2**31, 61e6])
def test_huge_interval_is_capped_at_60_s(interval_us: float) -> None:
    """SET_MESSAGE_INTERVAL beyond 60 s is held at 60 s (ArduPilot caps above 60 000 000
    µs), so GET_MESSAGE_INTERVAL answers within MESSAGE_INTERVAL's int32."""
    b = Bench()
    assert b.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE,
                     interval_us) == MavResult.ACCEPTED
    assert b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE
                     ) == MavResult.ACCEPTED
    assert b.of_type("MESSAGE_INTERVAL")[-1].interval_us == 60_000_000


def test_an_encode_error_in_a_handler_is_counted_and_still_acked(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A handler whose reply does not encode (``struct.error``, not a ValueError) is ACKed
    FAILED and counted; the link stays up."""
    def broken(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
        fcu._send(link, fcu.telemetry.factory.message_interval_encode(70_000, 0))
        return MavResult.ACCEPTED

    monkeypatch.setitem(COMMANDS, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, broken)
    b = Bench()
    with pytest.raises(struct.error):
        b.fcu.telemetry.factory.message_interval_encode(70_000, 0).pack(b.peer.mav)
    assert b.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == MavResult.FAILED
    assert b.fcu.counters["cmd_handler_error"] == 1
    assert [e.name for e in b.fcu.events].count("fcu.input_error") == 1
    assert b.command(31337) == MavResult.UNSUPPORTED


_INTEGRAL = st.one_of(
    st.sampled_from([0, 1, -1, 2, 4, 30, 32, 33, 65535, 65536, MAX_MSG_ID, MAX_MSG_ID + 1,
                     21196, 60_000_000, INT32_MAX, 2**31, 2**32 - 1, 2**32, 3e9, 1e12,
                     -(2**31)]),
    st.integers(-(2**40), 2**40),
).map(float)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(sorted(COMMANDS)),
                          st.lists(_INTEGRAL, min_size=7, max_size=7), st.booleans()),
                min_size=1, max_size=10))
def test_every_command_with_integral_params_gets_one_ack(
        cases: list[tuple[int, list[float], bool]]) -> None:
    """Each command the FCU knows, with integral parameters anywhere in range (ids, µs
    intervals, modes...), as COMMAND_LONG or COMMAND_INT: exactly one ACK, and no
    handler error (the validators, not the safety net, refuse what does not fit)."""
    b = Bench()
    b.tick(0.05)
    for cmd, p, as_int in cases:
        if as_int:
            x, y = (int(min(max(v, -(2**31)), INT32_MAX)) for v in p[4:6])
            msg = b.f.command_int_encode(1, 1, 0, cmd, 0, 0, *p[:4], x, y, p[6])
        else:
            msg = b.f.command_long_encode(1, 1, cmd, 0, *p)
        acks = [m for m in b.send(msg) if m.get_type() == "COMMAND_ACK"]
        assert [a.command for a in acks] == [cmd]
    b.tick(0.05)
    assert b.fcu.counters["cmd_handler_error"] == 0
    assert b.fcu.counters["msg_handler_error"] == 0
