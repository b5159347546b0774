"""The fake FCU's MAVLink endpoint, back to back with a peer codec in memory (no sockets)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_bridge.fcu.autopilot import MavResult
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.state import resting_snapshot
from sim_bridge.fcu.wire import Codec
from sim_bridge.fcu.wire import mavlink as mav
from tests.sim_bridge.mavbench import Bench


def test_heartbeat_1hz_and_nothing_else_until_asked() -> None:
    """A new link gets ArduPilot Copter heartbeats at 1 Hz and no other stream."""
    b = Bench()
    b.tick(5.0)
    beats = b.of_type("HEARTBEAT")
    assert 4 <= len(beats) <= 6
    hb = beats[-1]
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_OCTOROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == CopterMode.STABILIZE
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    kinds = {m.get_type() for m in b.inbox}
    assert kinds <= {"HEARTBEAT", "STATUSTEXT", "HOME_POSITION"}


def test_param_list_read_set() -> None:
    """PARAM_REQUEST_LIST streams all; READ by name and index; SET echoes PARAM_VALUE."""
    b = Bench()
    b.send(b.f.param_request_list_encode(1, 1))
    values = b.of_type("PARAM_VALUE")
    n = len(b.fcu.params)
    assert len(values) == n
    assert {v.param_index for v in values} == set(range(n))
    assert all(v.param_count == n for v in values)
    got = b.send(b.f.param_request_read_encode(1, 1, b"GUID_TIMEOUT", -1))
    assert got[0].param_id == "GUID_TIMEOUT"
    assert got[0].param_value == 3.0
    idx = b.fcu.params.index_of("DISARM_DELAY")
    got = b.send(b.f.param_request_read_encode(1, 1, b"", idx))
    assert (got[0].param_id, got[0].param_type) == ("DISARM_DELAY", mav.MAV_PARAM_TYPE_INT8)
    got = b.send(b.f.param_set_encode(1, 1, b"GUID_TIMEOUT", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert got[-1].param_id == "GUID_TIMEOUT"
    assert got[-1].param_value == 1.0
    assert b.fcu.params["GUID_TIMEOUT"] == 1.0


def test_param_set_refused_echoes_unchanged_value() -> None:
    """A refused PARAM_SET says why (STATUSTEXT) and echoes the value kept."""
    b = Bench()
    got = b.send(b.f.param_set_encode(1, 1, b"GUID_TIMEOUT", 50.0, mav.MAV_PARAM_TYPE_REAL32))
    assert [m.get_type() for m in got] == ["STATUSTEXT", "PARAM_VALUE"]
    assert got[-1].param_value == 3.0
    got = b.send(b.f.param_set_encode(1, 1, b"SYSID_THISMAV", 7, mav.MAV_PARAM_TYPE_INT16))
    assert got[0].text == "Param write denied (SYSID_THISMAV)"
    got = b.send(b.f.param_set_encode(1, 1, b"NO_SUCH", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert got == []
    assert b.fcu.counters["param_unknown"] == 1
    assert b.fcu.counters["param_out_of_range"] == 1


def test_every_command_is_acked_unknown_unsupported() -> None:
    """Unknown commands get COMMAND_ACK UNSUPPORTED and are counted."""
    b = Bench()
    assert b.command(31337) == MavResult.UNSUPPORTED
    assert b.command(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == MavResult.UNSUPPORTED
    assert b.fcu.counters["cmd_unsupported"] == 2
    ack = b.of_type("COMMAND_ACK")[-1]
    assert (ack.target_system, ack.target_component) == (255, 190)


def test_mode_change_by_command_and_set_mode_heartbeat_at_once() -> None:
    """DO_SET_MODE and SET_MODE change the mode; a HEARTBEAT goes out immediately."""
    b = Bench()
    b.tick(3.0)
    assert b.command(mav.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED) == MavResult.ACCEPTED
    assert b.of_type("HEARTBEAT")[-1].custom_mode == CopterMode.GUIDED
    got = b.send(b.f.set_mode_encode(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                     CopterMode.LOITER))
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert acks[0].command == mav.MAVLINK_MSG_ID_SET_MODE
    assert acks[0].result == MavResult.ACCEPTED
    assert any(m.get_type() == "HEARTBEAT" and m.custom_mode == CopterMode.LOITER for m in got)
    assert b.command(mav.MAV_CMD_DO_SET_MODE, 1, 99) == MavResult.FAILED
    assert b.command(mav.MAV_CMD_DO_SET_MODE, 1, math.nan) == MavResult.DENIED


def test_set_mode_without_custom_mode_flag_is_denied() -> None:
    """No MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: DENIED, as ``GCS_MAVLINK::_set_mode_common``
    ("command is invalid"), by command and by SET_MODE; the mode stays."""
    b = Bench()
    b.tick(3.0)
    assert b.command(mav.MAV_CMD_DO_SET_MODE, 0, CopterMode.GUIDED) == MavResult.DENIED
    got = b.send(b.f.set_mode_encode(1, mav.MAV_MODE_FLAG_SAFETY_ARMED, CopterMode.GUIDED))
    assert [m.result for m in got if m.get_type() == "COMMAND_ACK"] == [MavResult.DENIED]
    assert b.fcu.autopilot.mode is CopterMode.STABILIZE


def test_arm_refusal_reason_goes_out_as_statustext() -> None:
    """A refused arm is ACKed FAILED with the pre-arm reason in a STATUSTEXT."""
    b = Bench()
    b.command(mav.MAV_CMD_DO_SET_MODE, 1, CopterMode.LAND)
    assert b.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MavResult.FAILED
    assert b.of_type("STATUSTEXT")[-1].text == "Arm: Mode not armable"


def test_message_intervals_are_per_link() -> None:
    """SET_MESSAGE_INTERVAL on one link does not stream on another."""
    b = Bench()
    other = b.fcu.open_link("other")
    assert b.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE,
                     20_000) == MavResult.ACCEPTED
    b.tick(1.0)
    assert 45 <= len(b.of_type("ATTITUDE")) <= 55
    assert not [m for m in b.peer.decode(b.fcu.data_to_send(other))
                if m.get_type() == "ATTITUDE"]
    assert b.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE,
                     -1) == MavResult.ACCEPTED
    before = len(b.of_type("ATTITUDE"))
    b.tick(0.5)
    assert len(b.of_type("ATTITUDE")) == before
    assert b.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1e5) == MavResult.FAILED
    assert b.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 1.5, 1e5) == MavResult.DENIED


def test_get_message_interval() -> None:
    """GET_MESSAGE_INTERVAL replies MESSAGE_INTERVAL (−1 when not streamed)."""
    b = Bench()
    b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_WIND)
    assert b.of_type("MESSAGE_INTERVAL")[-1].interval_us == -1
    b.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT)
    assert b.of_type("MESSAGE_INTERVAL")[-1].interval_us == 1_000_000


def test_request_data_stream_sets_groups() -> None:
    """REQUEST_DATA_STREAM POSITION at 10 Hz streams GLOBAL_POSITION_INT and LOCAL_POSITION_NED."""
    b = Bench()
    b.send(b.f.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_POSITION, 10, 1))
    b.tick(1.0)
    assert 9 <= len(b.of_type("GLOBAL_POSITION_INT")) <= 11
    assert 9 <= len(b.of_type("LOCAL_POSITION_NED")) <= 11
    b.send(b.f.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_ALL, 2, 1))
    b.tick(1.0)
    kinds = {m.get_type() for m in b.inbox}
    assert {"SYS_STATUS", "GPS_RAW_INT", "ATTITUDE", "VFR_HUD", "WIND", "RC_CHANNELS",
            "BATTERY_STATUS", "EKF_STATUS_REPORT"} <= kinds
    b.send(b.f.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0))
    n = len(b.inbox)
    b.tick(2.0)
    assert {m.get_type() for m in b.inbox[n:]} <= {"HEARTBEAT"}


@pytest.mark.parametrize("msg_id", [
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MAVLINK_MSG_ID_HOME_POSITION,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mav.MAVLINK_MSG_ID_BATTERY_STATUS,
    mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_WIND, mav.MAVLINK_MSG_ID_RC_CHANNELS,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_VFR_HUD, mav.MAVLINK_MSG_ID_SYSTEM_TIME,
])
def test_request_message_once(msg_id: int) -> None:
    """REQUEST_MESSAGE sends the message once and ACKs ACCEPTED."""
    b = Bench()
    b.tick(2.5)
    n = len(b.inbox)
    assert b.command(mav.MAV_CMD_REQUEST_MESSAGE, msg_id) == MavResult.ACCEPTED
    assert [m.get_msgId() for m in b.inbox[n:]].count(msg_id) == 1


def test_autopilot_version_identifies_ardupilot() -> None:
    """AUTOPILOT_VERSION claims MAVLink 2 and a 4.5.7 official firmware."""
    b = Bench()
    b.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    av = b.of_type("AUTOPILOT_VERSION")[-1]
    assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.flight_sw_version >> 8 == (4 << 16) | (5 << 8) | 7


def test_other_system_targets_and_gcs_heartbeats_are_not_commands() -> None:
    """Commands for another system id are ignored (no ACK) and counted."""
    b = Bench()
    assert b.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2) is None
    assert b.fcu.counters["msg_other_target"] == 1
    b.send(b.f.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 4, 0))
    assert b.fcu.autopilot.mode is CopterMode.STABILIZE


def test_rc_override_only_from_sysid_mygcs() -> None:
    """RC_CHANNELS_OVERRIDE from the companion (sysid 1) is refused; from 255 it applies."""
    companion = Bench(sysid=1, compid=191)
    companion.send(companion.f.rc_channels_override_encode(1, 1, *([1700] * 8)))
    assert companion.fcu.counters["rc_not_from_gcs"] == 1
    gcs = Bench()
    gcs.send(gcs.f.rc_channels_override_encode(1, 1, 1600, 65535, 0, 65535, 65535, 65535,
                                               65535, 65535))
    assert gcs.fcu.autopilot.rc.pwm(1, gcs.t) == 1600
    gcs.send(gcs.f.rc_channels_override_encode(1, 1, 3000, *([65535] * 7)))
    assert gcs.fcu.counters["rc_bad_value"] == 1
    assert gcs.fcu.autopilot.rc.pwm(1, gcs.t) == 1600


def test_manual_control_maps_like_ardupilot() -> None:
    """MANUAL_CONTROL x forward → low pitch PWM; z 0..1000 → throttle range."""
    b = Bench()
    b.send(b.f.manual_control_encode(1, 1000, 0, 500, 0, 0))
    rc = b.fcu.autopilot.rc
    assert rc.pwm(2, b.t) == 1100
    assert rc.pwm(3, b.t) == 1500
    b.send(b.f.manual_control_encode(1, 0, 0, 2000, 0, 0))
    assert b.fcu.counters["manual_control_out_of_range"] == 1


def test_manual_control_zero_is_a_stick_position_and_int16_max_releases() -> None:
    """``GCS_MAVLINK::manual_override``: 0 is mid stick (roll, pitch, yaw) and the bottom
    (throttle), overriding the channel; INT16_MAX releases the channel to the radio."""
    lopsided = {f"RC{ch}_MIN": 1000 for ch in (1, 2, 4)}  # mid stick 1450, radio 1500
    b = Bench(**lopsided)
    rc = b.fcu.autopilot.rc
    b.send(b.f.manual_control_encode(1, 0, 0, 0, 0, 0))
    assert [rc.pwm(ch, b.t) for ch in (1, 2, 3, 4)] == [1450, 1450, 1100, 1450]
    b.send(b.f.manual_control_encode(1, -1000, 1000, 1000, -1000, 0))
    assert [rc.pwm(ch, b.t) for ch in (1, 2, 3, 4)] == [1900, 1900, 1900, 1000]
    b.send(b.f.manual_control_encode(1, 32767, 32767, 32767, 32767, 0))
    assert [rc.pwm(ch, b.t) for ch in (1, 2, 3, 4)] == [1500, 1500, 1000, 1500]


def test_manual_control_negative_throttle_drops_the_message() -> None:
    """Copter ignores a MANUAL_CONTROL with z < 0 entirely ("no negative thrust")."""
    b = Bench()
    rc = b.fcu.autopilot.rc
    b.send(b.f.manual_control_encode(1, 1000, 1000, -1, 1000, 0))
    assert [rc.pwm(ch, b.t) for ch in (1, 2, 3, 4)] == [1500, 1500, 1000, 1500]
    assert b.fcu.counters["manual_control_negative_z"] == 1


def test_velocity_setpoint_only_in_guided() -> None:
    """SET_POSITION_TARGET_LOCAL_NED outside GUIDED is counted and ignored."""
    b = Bench()
    b.send(b.f.set_position_target_local_ned_encode(0, 1, 1, 9, 1479, 0, 0, 0, 1, 0, 0, 0, 0,
                                                    0, 0, 0))
    assert b.fcu.counters["setpoint_not_guided"] == 1
    b.tick(2.5)
    b.command(mav.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    b.send(b.f.set_position_target_local_ned_encode(0, 1, 1, 9, 1479, 0, 0, 0, 1, 0, 0, 0, 0,
                                                    0, 0, 0))
    assert b.fcu.counters["setpoint_accepted"] == 1
    b.send(b.f.set_position_target_local_ned_encode(0, 1, 1, 9, 1479, 0, 0, 0, math.inf, 0, 0,
                                                    0, 0, 0, 0, 0))
    b.send(b.f.set_position_target_local_ned_encode(0, 1, 1, 9, 1479, 0, 0, 0, 5000.0, 0, 0,
                                                    0, 0, 0, 0, 0))
    assert b.fcu.counters["setpoint_not_finite"] == 1
    assert b.fcu.counters["setpoint_out_of_range"] == 1


def test_timesync_reply() -> None:
    """TIMESYNC with tc1 = 0 is answered with our time and the request's ts1."""
    b = Bench()
    b.tick(1.0)
    got = b.send(b.f.timesync_encode(0, 123456789))
    sync = next(m for m in got if m.get_type() == "TIMESYNC")
    assert sync.ts1 == 123456789
    assert sync.tc1 == pytest.approx(1.0e9, rel=1e-3)


def test_mission_request_list_answers_empty() -> None:
    """Mission download (MAVProxy asks on connect) gets MISSION_COUNT 0."""
    b = Bench()
    got = b.send(b.f.mission_request_list_encode(1, 1))
    assert got[0].get_type() == "MISSION_COUNT"
    assert got[0].count == 0


def test_stream_rate_params_apply_to_new_links() -> None:
    """SR0_* rates seed a new link's streams (for clients that never ask)."""
    b = Bench(SR0_EXT_STAT=2)
    link = b.fcu.open_link("late")
    for i in range(100):
        b.fcu.tick(dataclasses.replace(resting_snapshot(i * 0.01)))
    got = {m.get_type() for m in b.peer.decode(b.fcu.data_to_send(link))}
    assert {"SYS_STATUS", "GPS_RAW_INT"} <= got


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(sorted(mav.mavlink_map)),
                          st.randoms(use_true_random=False)), max_size=12))
def test_any_valid_message_with_random_fields_never_raises(cases: list[tuple[int, Any]]
                                                            ) -> None:
    """Every message type, with random field values, is handled or refused, never raised."""
    b = Bench()
    for msg_id, rnd in cases:
        cls = mav.mavlink_map[msg_id]
        payload = bytes(rnd.getrandbits(8) for _ in range(cls.unpacker.size))
        frame = _frame(b.peer, msg_id, payload, cls.crc_extra)
        b.fcu.receive(b.link, frame)
        b.pump()
    b.tick(0.05)


def _frame(codec: Codec, msg_id: int, payload: bytes, crc_extra: int) -> bytes:
    """A MAVLink 2 frame with a valid CRC around arbitrary payload bytes."""
    import struct

    from pymavlink.generator.mavcrc import x25crc

    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190,
                         msg_id & 0xFFFF, msg_id >> 16)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


def test_routing_forwards_gcs_heartbeats_to_the_companion_link() -> None:
    """As ArduPilot routes: a GCS heartbeat reaches the companion's link unchanged; a
    command for the companion's component is delivered to its link only."""
    b = Bench()
    companion_link = b.fcu.open_link("companion")
    companion = Codec(1, 191)
    b.fcu.receive(companion_link, companion.encode(companion.mav.heartbeat_encode(
        mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)))
    b.send(b.f.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    b.send(b.f.command_long_encode(1, 191, 31010, 0, 0, 0, 0, 0, 0, 0, 0))
    got = companion.decode(b.fcu.data_to_send(companion_link))
    hb = [m for m in got if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255]
    assert len(hb) == 1
    assert hb[0].type == mav.MAV_TYPE_GCS
    cmds = [m for m in got if m.get_type() == "COMMAND_LONG"]
    assert [(c.target_component, c.command) for c in cmds] == [(191, 31010)]
    assert not any(m.get_type() == "COMMAND_ACK" and m.command == 31010 for m in b.inbox)
    assert any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191 for m in b.inbox)
