"""The world: physics core + fake FCU + LiDAR on simulated time (in memory, no sockets)."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from sim_bridge.fcu.autopilot import MavResult
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.state import DemandKind
from sim_bridge.fcu.wire import Codec
from sim_bridge.fcu.wire import mavlink as mav
from sim_bridge.physics.cable import CableParams, ContactPart, conductor_poses_body
from sim_bridge.physics.lidar import LidarParams
from sim_bridge.physics.llfc import LLFCMode
from sim_bridge.world import World, WorldConfig


class Pilot:
    """A GCS talking to a world's FCU in memory."""

    def __init__(self, world: World, sysid: int = 255, compid: int = 190) -> None:
        self.w = world
        self.link = world.fcu.open_link("pilot")
        self.codec = Codec(sysid, compid)
        self.f = self.codec.mav
        self.inbox: list[Any] = []

    def send(self, msg: Any) -> None:
        self.w.fcu.receive(self.link, self.codec.encode(msg))
        self.pump()

    def pump(self) -> None:
        self.inbox += self.codec.decode(self.w.fcu.data_to_send(self.link))

    def command(self, cmd: int, *p: float) -> int:
        params = [float(v) for v in p] + [0.0] * (7 - len(p))
        n = len(self.inbox)
        self.send(self.f.command_long_encode(1, 1, cmd, 0, *params))
        return next(int(m.result) for m in self.inbox[n:]
                    if m.get_type() == "COMMAND_ACK" and m.command == cmd)

    def run(self, seconds: float) -> None:
        self.w.step_for(seconds)
        self.pump()

    def texts(self) -> list[str]:
        return [m.text for m in self.inbox if m.get_type() == "STATUSTEXT"]


def test_demand_codes_are_llfc_modes() -> None:
    """The FCU's demand kinds are the physics core's LLFC modes, code for code."""
    assert [(d.name, int(d)) for d in DemandKind] == [
        ("MOTORS_OFF", LLFCMode.DISARMED), ("GROUND_IDLE", LLFCMode.SPIN_ARMED),
        ("VELOCITY", LLFCMode.VELOCITY), ("POSITION", LLFCMode.POSITION),
        ("HOLD", LLFCMode.HOLD), ("LAND", LLFCMode.LAND)]


def test_starts_on_the_ground_disarmed_near_the_span() -> None:
    """The default world: on its feet 5 m east of a 20 m conductor, disarmed, STABILIZE."""
    w = World()
    w.step_for(1.0)
    s = w.snapshot()
    assert s.on_ground
    assert abs(s.pos_ned_m[2]) < 0.02
    assert w.sim.state.pos_ned_m[0, 1] == pytest.approx(5.0)
    assert not w.fcu.autopilot.armed
    assert w.fcu.autopilot.mode is CopterMode.STABILIZE


@pytest.mark.slow
def test_guided_takeoff_hover_land_disarm() -> None:
    """GUIDED take-off to 5 m, hold, LAND, automatic disarm on the ground."""
    w = World(WorldConfig(wind_speed_m_s=3.0, wind_sigma_m_s=0.5))
    p = Pilot(w)
    p.run(2.5)
    assert p.command(mav.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED) == MavResult.ACCEPTED
    assert p.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED
    assert p.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == MavResult.ACCEPTED
    p.run(8.0)
    s = w.snapshot()
    assert s.pos_ned_m[2] == pytest.approx(-5.0, abs=0.3)
    assert math.hypot(s.pos_ned_m[0], s.pos_ned_m[1]) < 0.5
    assert w.fcu.autopilot.landed_state == 2
    assert p.command(mav.MAV_CMD_NAV_LAND) == MavResult.ACCEPTED
    p.run(14.0)
    assert w.snapshot().on_ground
    assert not w.fcu.autopilot.armed
    assert "Disarming motors" in p.texts()


def test_wind_parameters_reach_the_physics() -> None:
    """PARAM_SET SIM_WIND_SPD/DIR re-designs the wind the vehicle feels."""
    w = World()
    p = Pilot(w)
    p.send(p.f.param_set_encode(1, 1, b"SIM_WIND_SPD", 8.0, mav.MAV_PARAM_TYPE_REAL32))
    p.send(p.f.param_set_encode(1, 1, b"SIM_WIND_DIR", 270.0, mav.MAV_PARAM_TYPE_REAL32))
    p.run(0.5)
    wind = w.snapshot().wind_ned_m_s
    assert wind[1] == pytest.approx(8.0, abs=1e-6)  # from the west: blowing east


def test_llfc_gain_parameter_reaches_the_physics() -> None:
    """PARAM_SET of a controller gain changes the LLFC parameters the kernels use."""
    w = World()
    p = Pilot(w)
    p.send(p.f.param_set_encode(1, 1, b"PSC_VELXY_P", 1.7, mav.MAV_PARAM_TYPE_REAL32))
    p.run(0.02)
    assert w.sim.params.llfc.psc_velxy_p == pytest.approx(1.7, rel=1e-6)
    p.send(p.f.param_set_encode(1, 1, b"WPNAV_SPEED", 500.0, mav.MAV_PARAM_TYPE_REAL32))
    p.run(0.02)
    assert w.sim.params.llfc.wpnav_speed_m_s == pytest.approx(5.0)
    n = len(p.inbox)
    p.send(p.f.param_set_encode(1, 1, b"ATC_RAT_RLL_P", -1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert w.fcu.counters["param_rejected"] == 1
    assert next(m for m in p.inbox[n:] if m.get_type() == "PARAM_VALUE").param_value > 0


def hover_world(y0: float, z0: float, **kw: Any) -> World:
    cable = CableParams()
    return World(WorldConfig(start_east_m=y0, start_hover_down_m=-cable.height_m - z0,
                             **kw))


def test_hover_start_is_armed_guided_in_flight() -> None:
    """The scenario start hovers armed in GUIDED, home on the ground below."""
    w = hover_world(1.0, 2.0)
    w.step_for(2.0)
    ap = w.fcu.autopilot
    assert (ap.armed, ap.mode, ap.land_complete) == (True, CopterMode.GUIDED, False)
    assert w.snapshot().pos_ned_m[2] == pytest.approx(-21.45, abs=0.05)
    assert ap.home_ned_m == (0.0, 0.0, 0.0)


def test_lidar_poses_match_the_geometry() -> None:
    """Delivered cable poses are the conductor's body-frame pose, within the noise."""
    lidar = LidarParams(dropout_probability=0.0, latency_s=0.05)
    w = hover_world(1.0, 2.0, lidar=lidar, seed=3)
    w.step_for(4.0)
    msgs = w.drain_lidar()
    assert 55 <= len(msgs) <= 61  # 15 Hz for 4 s
    st = w.sim.state
    truth = conductor_poses_body(w.config.cable, st.pos_ned_m, st.q_ned_frd)[0, 0]
    ys = np.array([m["cables"][0]["y"] for m in msgs[-20:]])
    zs = np.array([m["cables"][0]["z"] for m in msgs[-20:]])
    assert ys.mean() == pytest.approx(truth[0], abs=4 * lidar.noise_y_m / math.sqrt(20) + 0.02)
    assert zs.mean() == pytest.approx(truth[1], abs=4 * lidar.noise_z_m / math.sqrt(20) + 0.02)
    assert truth[0] == pytest.approx(-1.0, abs=0.05)
    assert truth[1] == pytest.approx(2.0, abs=0.1)
    seqs = [m["seq"] for m in msgs]
    assert seqs == sorted(seqs)
    stamps = [m["stamp"] for m in msgs]
    assert all(b > a for a, b in itertools.pairwise(stamps))


def _descend_onto_cable(w: World, p: Pilot, vz: float) -> None:
    p.run(1.0)
    for _ in range(400):
        p.send(p.f.set_position_target_local_ned_encode(
            0, 1, 1, mav.MAV_FRAME_BODY_OFFSET_NED, 1479, 0, 0, 0, 0, 0, vz, 0, 0, 0, 0, 0))
        p.run(0.05)
        if w.perched:
            return


@pytest.mark.slow
def test_gentle_descent_onto_the_cable_scores_success() -> None:
    """Straight down onto the conductor at 0.15 m/s: the success function says SUCCESS."""
    w = hover_world(0.0, 1.0)
    p = Pilot(w, sysid=1, compid=191)
    _descend_onto_cable(w, p, 0.15)
    assert w.perched
    assert w.touchdown_verdict is True
    assert "Touchdown verdict: SUCCESS" in p.texts()


@pytest.mark.slow
def test_guided_descent_onto_the_cable_reports_contact_and_perches() -> None:
    """Descending in GUIDED onto the conductor too fast: contact reported, verdict FAIL
    (speed), landed, resting on it."""
    w = hover_world(0.0, 1.5)
    p = Pilot(w, sysid=1, compid=191)
    _descend_onto_cable(w, p, 0.4)
    assert w.perched
    assert w.touchdown is not None
    assert w.touchdown.part.name == "LEGS_ZONE"
    assert w.touchdown.speed_m_s == pytest.approx(0.4, abs=0.1)
    texts = p.texts()
    assert "Cable contact: LEGS_ZONE (conductor 0)" in texts
    assert "Touchdown verdict: FAIL" in texts
    assert any(t.startswith("Touchdown: SPEED") for t in texts)
    assert w.touchdown_verdict is False
    assert "Landed on the conductor" in texts
    z = w.snapshot().pos_ned_m[2]
    p.run(12.0)  # DISARM_DELAY: disarmed, still on the cable
    assert not w.fcu.autopilot.armed
    snap = w.snapshot()
    # motors off, the full weight on the seat: it settles by mm, never falls through
    assert snap.pos_ned_m[2] == pytest.approx(z, abs=0.01)
    assert float(np.linalg.norm(snap.vel_ned_m_s)) < 1e-3
    assert int(w.sim.state.contact_part[0]) == ContactPart.LEGS_ZONE
    events = {e.name for e in w.drain_events()}
    assert {"world.cable_contact", "world.perched", "fcu.landed", "fcu.disarmed"} <= events


def test_battery_drains_with_rotor_power() -> None:
    """Hovering draws tens of amperes; on the ground disarmed only the avionics."""
    w = hover_world(3.0, 3.0)
    w.step_for(2.0)
    s = w.snapshot()
    assert 20.0 < s.battery_current_a < 80.0
    assert s.battery_voltage_v < 50.4
    ground = World()
    ground.step_for(1.0)
    assert ground.snapshot().battery_current_a < 1.0


@pytest.mark.slow
def test_loiter_sticks_fly_the_vehicle() -> None:
    """In LOITER the GCS's RC override flies it: throttle up takes off, pitch forward
    moves it along the heading, centred sticks hold."""
    w = World()
    p = Pilot(w)
    p.run(2.5)
    assert p.command(mav.MAV_CMD_DO_SET_MODE, 1, CopterMode.LOITER) == MavResult.ACCEPTED
    assert p.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED

    def sticks(roll: int, pitch: int, throttle: int, yaw: int, seconds: float) -> None:
        for _ in range(round(seconds * 10)):
            p.send(p.f.rc_channels_override_encode(1, 1, roll, pitch, throttle, yaw,
                                                   *([65535] * 4)))
            p.run(0.1)

    sticks(1500, 1500, 1800, 1500, 3.0)  # climb
    sticks(1500, 1500, 1500, 1500, 3.0)  # mid throttle: the climb is arrested
    z_up = w.snapshot().pos_ned_m[2]
    assert z_up < -3.0
    sticks(1500, 1300, 1500, 1500, 4.0)  # pitch forward, nose north
    s = w.snapshot()
    assert s.vel_ned_m_s[0] > 2.0
    assert s.pos_ned_m[2] == pytest.approx(z_up, abs=0.5)
    sticks(1500, 1500, 1500, 1500, 6.0)  # centred: brakes and holds
    assert math.hypot(*w.snapshot().vel_ned_m_s[:2]) < 0.3


def test_guided_ignores_pitch_stick_but_reports_it() -> None:
    """In GUIDED the pitch stick does not fly the vehicle (the companion reads it from
    RC_CHANNELS as the along-cable input)."""
    w = hover_world(3.0, 3.0)
    p = Pilot(w)
    p.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_RC_CHANNELS, 1e5)
    for _ in range(20):
        p.send(p.f.rc_channels_override_encode(1, 1, 65535, 1300, 65535, 65535,
                                               *([65535] * 4)))
        p.run(0.1)
    assert [m.chan2_raw for m in p.inbox if m.get_type() == "RC_CHANNELS"][-1] == 1300
    assert math.hypot(*w.snapshot().vel_ned_m_s[:2]) < 0.1


def test_touchdown_along_the_conductor_is_judged_like_the_study() -> None:
    """Seated while drifting 0.1 m/s along the conductor (nothing across or down): the
    sim's verdict is the study's — a success — since the velocity direction is judged on
    the cross-section speed, not on the 3-D speed."""
    from sim_bridge.touchdown import load_scorer, touchdown_state

    rb = np.zeros(13)
    rb[2], rb[3], rb[6] = -(20.0 + 0.3), 0.1, 1.0        # 0.3 m above, moving north, level
    td = touchdown_state(CableParams(), rb, int(ContactPart.LEGS_ZONE), 0, 1.0)
    assert td.speed_m_s == pytest.approx(0.1)
    assert td.cross_speed_m_s == pytest.approx(0.0, abs=1e-12)
    scorer = load_scorer()
    assert scorer is not None
    assert scorer(td) == (True, "success")
    rb[5] = 0.15                                         # and descending: still aimed at it
    assert scorer(touchdown_state(CableParams(), rb, 1, 0, 1.0)) == (True, "success")
