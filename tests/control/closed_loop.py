"""Closed-loop harness: the control core flying the physics core (tests only).

50 Hz control, 8 physics steps (400 Hz) per tick. A perfect LiDAR (the conductor's true
pose in the body frame) scans at 20 Hz; each scan reaches the estimator with its age. The
body-frame velocity setpoint is rotated by the current yaw into NED, as ArduPilot does at
intake of a BODY_OFFSET_NED setpoint; outside the commanding phases the LLFC holds
position (what BRAKE/LOITER would do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control import (
    CableMeasurement,
    EstimatorParams,
    LandingParams,
    Phase,
    Strategy,
    Telemetry,
    estimate,
    init_estimator,
    init_state,
    observations,
    step,
)
from companion.control.angles import fold_half_pi
from sim_bridge.physics.cable import ContactPart, conductor_poses_body
from sim_bridge.physics.llfc import LLFCMode
from sim_bridge.physics.quat import euler_from_quat_batch
from sim_bridge.physics.vehicle import SimParams, Simulator

CONTROL_DT_S = 0.02
PHYSICS_STEPS = 8
SCAN_PERIOD_S = 0.05


@dataclass
class Flight:
    """What a closed-loop run produced (one trajectory)."""

    phases: list[Phase]
    reasons: list[int]
    t_s: list[float]
    first_contact_part: ContactPart
    first_contact_rb: np.ndarray
    y_m: list[float]
    h_m: list[float]


def fly(strategy: Strategy, y0_m: float, h0_m: float, *, params: LandingParams | None = None,
        yaw0_rad: float = 0.0, max_s: float = 60.0, sim_params: SimParams | None = None,
        stop_at_contact: bool = False) -> Flight:
    """Fly one landing from (y0, h0) in still air, engaging on the first tick."""
    lp = params if params is not None else LandingParams()
    sim = Simulator(sim_params if sim_params is not None else SimParams(), n=1, seed=0)
    cable = sim.params.cable
    top = -cable.height_m
    # Cable along north through the origin: y_C = east, so the drone's y is its east offset.
    sim.reset(np.array([[0.0, y0_m, top - h0_m]]), yaw0_rad)
    est = init_estimator(1)
    core = init_state(1, strategy)
    ep = EstimatorParams()
    scan = None
    scan_t = -np.inf
    flight = Flight([], [], [], ContactPart.NONE, np.zeros(13), [], [])
    for k in range(int(max_s / CONTROL_DT_S)):
        t = k * CONTROL_DT_S
        s = sim.state
        pos, q = s.pos_ned_m.copy(), s.q_ned_frd.copy()
        if t >= scan_t + SCAN_PERIOD_S - 1e-9:
            scan = conductor_poses_body(cable, pos, q)[:, 0, :]
            scan_t = t
        eul = euler_from_quat_batch(q)
        rates = s.rate_frd_rad_s
        tel = Telemetry(eul[:, 0], eul[:, 1], eul[:, 2], rates[:, 0].copy(), rates[:, 1].copy(),
                        rates[:, 2].copy(), s.vel_ned_m_s.copy())
        meas = CableMeasurement(scan[:, 0], scan[:, 1], scan[:, 2], np.array([t - scan_t]),
                                np.isfinite(scan).all(1))
        est, cab = estimate(ep, est, meas, tel, t)
        part = int(s.contact_part[0])
        obs = observations(cab, eul[:, 0], rates[:, 0].copy(), engage=True,
                           contact=part != ContactPart.NONE,
                           cable_in_legs_zone=part == ContactPart.LEGS_ZONE)
        core, out = step(lp, core, obs, t)
        flight.phases.append(Phase(int(out.phase[0])))
        flight.reasons.append(int(out.reason[0]))
        flight.t_s.append(t)
        flight.y_m.append(float(cab.y_m[0]))
        flight.h_m.append(float(cab.h_m[0]))
        if out.commanding[0]:
            yaw = eul[0, 2]
            vb = out.vel_body_m_s[0]
            c, sn = np.cos(yaw), np.sin(yaw)
            v_ned = np.array([[c * vb[0] - sn * vb[1], sn * vb[0] + c * vb[1], vb[2]]])
            sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=v_ned,
                           yaw_rate_cmd_rad_s=out.yaw_rate_rad_s.copy())
        else:
            sim.set_inputs(mode=LLFCMode.HOLD)
        sim.advance(PHYSICS_STEPS)
        if flight.first_contact_part == ContactPart.NONE and sim.state.first_contact_part[0]:
            flight.first_contact_part = ContactPart(int(sim.state.first_contact_part[0]))
            flight.first_contact_rb = sim.state.first_contact_rb[0].copy()
            if stop_at_contact:
                break
        if flight.phases[-1] in (Phase.LANDED, Phase.HANDBACK):
            break
    return flight


def contact_quantities(rb: np.ndarray, cable_top_down_m: float) -> dict[str, np.ndarray]:
    """Success-function inputs from the 13-state snapshot at first contact (cable along N)."""
    pos, vel, q, rate = rb[0:3], rb[3:6], rb[6:10], rb[10:13]
    roll, pitch, yaw = euler_from_quat_batch(q[None, :])[0]
    yaw_err = float(fold_half_pi(yaw))
    psi_dot = (rate[1] * np.sin(roll) + rate[2] * np.cos(roll)) / np.cos(pitch)
    a = lambda v: np.array([float(v)])  # noqa: E731
    return {
        "roll_rad": a(roll), "roll_rate_rad_s": a(rate[0]), "x_rate_m_s": a(vel[0]),
        "y_rate_m_s": a(vel[1]), "h_rate_m_s": a(-vel[2]), "y_m": a(pos[1]),
        "h_m": a(cable_top_down_m - pos[2]), "yaw_err_rad": a(yaw_err),
        "yaw_rate_rad_s": a(psi_dot),
    }
