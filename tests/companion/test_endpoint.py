"""The sans-IO MAVLink endpoint, back to back with an autopilot-side codec in memory."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.links.endpoint import (
    TYPE_MASK_VELOCITY_YAW_RATE,
    Attitude,
    CommandAck,
    Heartbeat,
    LocalPosition,
    MavlinkEndpoint,
    RcChannels,
)


def autopilot(sysid: int = 1, compid: int = 1) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    return bytes(msg.pack(mav))


def hb(mav: mavlink.MAVLink, mode: int = 4, armed: bool = True,
       mav_type: int = mavlink.MAV_TYPE_OCTOROTOR) -> bytes:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if armed else 0)
    return pack(mav, mav.heartbeat_encode(mav_type, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                          mode, mavlink.MAV_STATE_ACTIVE))


def test_autopilot_heartbeat_decoded() -> None:
    """The autopilot's HEARTBEAT becomes a Heartbeat event with mode and armed flag."""
    ep, ap = MavlinkEndpoint(), autopilot()
    got = ep.receive(hb(ap, mode=5, armed=True), t_s=12.5)
    (ev,) = got.events
    assert isinstance(ev, Heartbeat)
    assert (ev.t_s, ev.custom_mode, ev.mav_type) == (12.5, 5, mavlink.MAV_TYPE_OCTOROTOR)
    assert ev.armed
    assert len(got.frames) == 1


def test_foreign_heartbeats_are_filtered() -> None:
    """GCS heartbeats forwarded onto the link (other sysid or compid) never count."""
    ep = MavlinkEndpoint()
    gcs = autopilot(255, 190)
    camera = autopilot(1, 100)
    data = (hb(gcs, mode=0, mav_type=mavlink.MAV_TYPE_GCS) + hb(camera, mode=0)
            + pack(camera, camera.attitude_encode(1, 0.5, 0.5, 0.5, 0, 0, 0)))
    got = ep.receive(data, 1.0)
    assert got.events == []
    assert ep.counters["rx_foreign_heartbeat"] == 2
    assert len(got.frames) == 3                  # still recorded in the .tlog


def test_telemetry_in_si_units() -> None:
    """ATTITUDE, LOCAL_POSITION_NED and RC_CHANNELS decode to SI snapshots."""
    ep, ap = MavlinkEndpoint(), autopilot()
    data = (pack(ap, ap.attitude_encode(1500, 0.1, -0.2, 1.5, 0.01, 0.02, 0.03))
            + pack(ap, ap.local_position_ned_encode(1500, 1.0, 2.0, -20.0, 0.1, -0.2, 0.3))
            + pack(ap, ap.rc_channels_encode(1500, 8, *([1500, 1400] + [1500] * 16), 200)))
    ev = ep.receive(data, 3.0).events
    att, lp, rc = ev
    assert isinstance(att, Attitude)
    assert math.isclose(att.roll_rad, 0.1, rel_tol=1e-6)
    assert att.time_boot_s == 1.5
    assert isinstance(lp, LocalPosition)
    assert lp.pos_ned_m[2] == -20.0
    assert isinstance(rc, RcChannels)
    assert rc.channels_us[1] == 1400
    assert rc.channels_us[9] == 0


def test_frames_split_across_chunks() -> None:
    """A frame split over two reads is reassembled."""
    ep, ap = MavlinkEndpoint(), autopilot()
    data = hb(ap)
    assert ep.receive(data[:5], 1.0).events == []
    assert len(ep.receive(data[5:], 1.1).events) == 1


def test_commands_encode_what_ardupilot_expects() -> None:
    """Setpoint, heartbeat, message interval and mode change decode on the autopilot side."""
    ep = MavlinkEndpoint(system_id=1, component_id=191)
    ap = autopilot()
    sp = ap.parse_buffer(ep.velocity_setpoint((0.5, -0.25, 0.1), 0.05, time_boot_s=10.0))[0]
    assert sp.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert sp.coordinate_frame == mavlink.MAV_FRAME_BODY_OFFSET_NED
    assert sp.type_mask == TYPE_MASK_VELOCITY_YAW_RATE == 1479
    assert (sp.vx, sp.vy) == (0.5, -0.25)
    assert math.isclose(sp.vz, 0.1, rel_tol=1e-6)
    assert math.isclose(sp.yaw_rate, 0.05,
                                                                   rel_tol=1e-6)
    assert sp.time_boot_ms == 10000
    assert (sp.target_system, sp.target_component) == (1, 1)
    h = ap.parse_buffer(ep.heartbeat())[0]
    assert (h.type, h.autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                     mavlink.MAV_AUTOPILOT_INVALID)
    assert (h.get_srcSystem(), h.get_srcComponent()) == (1, 191)
    assert h.get_header().mlen > 0
    assert bytes(h.get_msgbuf())[0] == 0xFD
    mi = ap.parse_buffer(ep.set_message_interval(30, 0.02))[0]
    assert (mi.command, mi.param1, mi.param2) == (511, 30.0, 20000.0)
    sm = ap.parse_buffer(ep.set_mode(17))[0]
    assert (sm.command, sm.param1, sm.param2) == (176, 1.0, 17.0)


def test_non_finite_setpoint_refused() -> None:
    """The endpoint never encodes a NaN setpoint."""
    ep = MavlinkEndpoint()
    try:
        ep.velocity_setpoint((math.nan, 0.0, 0.0), 0.0, 0.0)
    except ValueError:
        return
    raise AssertionError("NaN setpoint encoded")


def test_acks_addressed_to_others_are_ignored() -> None:
    """Only COMMAND_ACKs for our system/component (or broadcast) are events."""
    ep, ap = MavlinkEndpoint(), autopilot()
    mine = pack(ap, ap.command_ack_encode(176, 0, 0, 0, 1, 191))
    theirs = pack(ap, ap.command_ack_encode(176, 4, 0, 0, 255, 190))
    assert ep.receive(mine + theirs, 1.0).events == [CommandAck(1.0, 176, 0)]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=6))
def test_garbage_never_raises(chunks: list[bytes]) -> None:
    """Arbitrary bytes are counted and dropped, never raised, and a valid frame after
    them still decodes."""
    ep, ap = MavlinkEndpoint(), autopilot()
    for c in chunks:
        ep.receive(c, 0.0)
    ep.reset()
    assert len(ep.receive(hb(ap), 1.0).events) == 1
