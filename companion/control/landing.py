"""Landing state machine (DLS and TSLS) + HLPC: one vectorised ``step``.

``step(params, state, obs, t_s) -> (state, outputs)`` advances N trajectories at once:

1. computes every :class:`~companion.control.transitions.Cond` flag from the observations
   (non-finite inputs are replaced by 0 for the arithmetic and flagged ``INPUT_INVALID``),
2. applies the transition table (first matching row per trajectory, by mask),
3. runs the HLPC with the new phase's targets and masks its outputs with the phase's row of
   the command table (so ABORT commands exactly zero, CLIMB_OUT a pure climb, ...),
4. rotates the cable-frame setpoint into the heading-aligned body frame.

The same function runs in the companion (N = 1 at 50 Hz) and in the Monte Carlo study
(N = 10^4–10^5, phases and strategies may differ per trajectory). It never raises on data
and never returns a non-finite setpoint.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from companion.control.estimator import CableFrameState
from companion.control.hlpc import HLPCState, cable_to_body, hlpc_kernel, init_hlpc
from companion.control.params import (
    CMD_MASK,
    CMD_POST,
    CMD_PRE,
    HLPC_ROWS,
    OBS_YAW,
    LandingParams,
)
from companion.control.phases import GateCheck, Phase, Reason, Strategy
from companion.control.transitions import (
    GATE_CONDS,
    HELD_CONDS,
    N_PHASE_ROWS,
    WINDOW_CONDS,
    Cond,
    compile_table,
)

__all__ = ["LandingOutputs", "LandingState", "Observations", "init_state", "observations",
           "step"]

_TABLE = compile_table()
_N_FLOAT = 10          # leading float fields of Observations that must be finite
_N_GATE = len(GateCheck)
_N_COND_ROWS = N_PHASE_ROWS + len(Cond)
_N_WINDOWS = N_PHASE_ROWS + len(WINDOW_CONDS)
_ROW_INPUT_OK = N_PHASE_ROWS + Cond.INPUT_OK
_ROW_IN_GATE = int(Phase.GATE)
_GATE_ROWS = slice(N_PHASE_ROWS + GATE_CONDS[0], N_PHASE_ROWS + GATE_CONDS[-1] + 1)
_GATE_DEV = _GATE_ROWS                         # same rows in the window deviations
_HELD_ROWS = slice(N_PHASE_ROWS + HELD_CONDS[0], N_PHASE_ROWS + HELD_CONDS[-1] + 1)
_ABORT = np.uint8(Phase.ABORT)
_ENGAGED = np.uint8(Reason.ENGAGED)


class Observations(NamedTuple):
    """What the state machine sees, one value per trajectory: every field has shape (N,).

    Floats (the first ten must be finite, else INPUT_INVALID):
        y_m, h_m, yaw_err_rad, x_rate_m_s, y_rate_m_s, h_rate_m_s, yaw_rate_rad_s: the
            cable-frame state (:class:`~companion.control.estimator.CableFrameState`).
        roll_rad: roll, rad.  roll_rate_rad_s: body roll rate p, rad/s.
        pilot_x_m_s: the pilot's along-conductor velocity (pitch stick), m/s.
        cable_age_s: age of the cable estimate, s (NaN/inf = stale, not invalid).
    Booleans:
        cable_valid: the estimator has a fix and the feed is alive.
        pilot_abort: the pilot pressed abort.
        engage: the pilot asks to start (used in IDLE only).
        contact: some part of the drone touches the conductor (from the simulator or a
            contact sensor; the core cannot import the simulator).
        cable_in_legs_zone: the conductor is inside the legs zone.
    """

    y_m: np.ndarray
    h_m: np.ndarray
    yaw_err_rad: np.ndarray
    x_rate_m_s: np.ndarray
    y_rate_m_s: np.ndarray
    h_rate_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    roll_rad: np.ndarray
    roll_rate_rad_s: np.ndarray
    pilot_x_m_s: np.ndarray
    cable_age_s: np.ndarray
    cable_valid: np.ndarray
    pilot_abort: np.ndarray
    engage: np.ndarray
    contact: np.ndarray
    cable_in_legs_zone: np.ndarray


class LandingState(NamedTuple):
    """State of N landings (all arrays, leading axis N).

    Attributes:
        phase: (N,) uint8 :class:`Phase` code.
        strategy: (N,) uint8 :class:`Strategy` code (fixed for the run).
        phase_t0_s: (N,) time the current phase was entered, s.
        engage_t_s: (N,) time of engagement, s (tracks ``t_s`` while IDLE).
        gate_since_s: (N, G) time since which each :class:`GateCheck` has passed
            continuously while in GATE (inf while failing or outside GATE), s.
        reason: (N,) uint8 :class:`Reason` of the last transition.
        abort_reason: (N,) uint8 abort :class:`Reason` that started the abort (NONE before).
        hlpc: derivative-filter state of the controller.
    """

    phase: np.ndarray
    strategy: np.ndarray
    phase_t0_s: np.ndarray
    engage_t_s: np.ndarray
    gate_since_s: np.ndarray
    reason: np.ndarray
    abort_reason: np.ndarray
    hlpc: HLPCState


class LandingOutputs(NamedTuple):
    """Per-tick outputs (leading axis N).

    Attributes:
        vel_body_m_s: (N, 3) velocity setpoint, heading-aligned body frame (MAVLink
            BODY_OFFSET_NED: forward, right, down), m/s. Always finite.
        yaw_rate_rad_s: (N,) yaw-rate setpoint, rad/s (> 0: nose right). Always finite.
        vel_cable_m_s: (N, 3) the velocity setpoint in the cable frame (along, right, down).
        phase: (N,) uint8 phase after this tick.
        reason: (N,) uint8 reason of this tick's transition (NONE: no transition).
        commanding: (N,) bool, stream the setpoint (False in IDLE, LANDED, HANDBACK).
        handback_mode: (N,) uint8 :class:`HandbackMode` to request (NONE but in HANDBACK).
        gate_value: (N, G) value of each :class:`GateCheck` (|x − centre|).
        gate_limit: (G,) its limit (half-width).
        gate_pass: (N, G) bool, the check passes now.
        gate_held_s: (N, G) how long it has passed continuously in GATE, s (0 if not).
    """

    vel_body_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    vel_cable_m_s: np.ndarray
    phase: np.ndarray
    reason: np.ndarray
    commanding: np.ndarray
    handback_mode: np.ndarray
    gate_value: np.ndarray
    gate_limit: np.ndarray
    gate_pass: np.ndarray
    gate_held_s: np.ndarray


def init_state(n: int, strategy: Strategy | int | np.ndarray, t_s: float = 0.0,
               phase: Phase = Phase.IDLE) -> LandingState:
    """State of ``n`` landings in ``phase`` (IDLE: wait for ``engage``) at time ``t_s``.

    ``strategy`` is one :class:`Strategy` or an (n,) array of codes.
    """
    strat = np.broadcast_to(np.asarray(strategy, dtype=np.uint8), (n,)).copy()
    if not np.isin(strat, [int(s) for s in Strategy]).all():
        raise ValueError(f"strategy codes must be in {[int(s) for s in Strategy]}")
    return LandingState(
        phase=np.full(n, int(Phase(phase)), dtype=np.uint8),
        strategy=strat,
        phase_t0_s=np.full(n, float(t_s)),
        engage_t_s=np.full(n, float(t_s)),
        gate_since_s=np.full((n, _N_GATE), np.inf),
        reason=np.zeros(n, dtype=np.uint8),
        abort_reason=np.zeros(n, dtype=np.uint8),
        hlpc=init_hlpc(n),
    )


def observations(cable: CableFrameState, roll_rad, roll_rate_rad_s, *, pilot_x_m_s=0.0,
                 pilot_abort=False, engage=False, contact=False,
                 cable_in_legs_zone=False) -> Observations:
    """Assemble :class:`Observations` from the estimator output and the other inputs
    (scalars broadcast to the batch)."""
    n = np.shape(cable.y_m)[0]

    def f(a) -> np.ndarray:
        return np.broadcast_to(np.asarray(a, dtype=np.float64), (n,))

    def b(a) -> np.ndarray:
        return np.broadcast_to(np.asarray(a, dtype=bool), (n,))

    return Observations(
        f(cable.y_m), f(cable.h_m), f(cable.yaw_err_rad), f(cable.x_rate_m_s),
        f(cable.y_rate_m_s), f(cable.h_rate_m_s), f(cable.yaw_rate_rad_s), f(roll_rad),
        f(roll_rate_rad_s), f(pilot_x_m_s), f(cable.age_s), b(cable.valid), b(pilot_abort),
        b(engage), b(contact), b(cable_in_legs_zone))


def step(params: LandingParams, state: LandingState, obs: Observations,
         t_s: float | np.ndarray) -> tuple[LandingState, LandingOutputs]:
    """Advance every landing by one control tick.

    Args:
        params: landing parameters (thresholds, gains, gate).
        state: from :func:`init_state` or the previous call.
        obs: observations at ``t_s``, every field (N,).
        t_s: current time, s (scalar or (N,)), monotonic.

    Returns:
        (new state, outputs). See :class:`LandingOutputs`.
    """
    p = params
    raw = np.array((*obs, t_s - state.phase_t0_s, t_s - state.engage_t_s, state.strategy,
                    state.phase), dtype=np.float64)                              # (20, N)
    fin = np.isfinite(raw[:_N_FLOAT])
    ok_in = fin.all(0)
    np.logical_not(fin, out=fin)
    np.copyto(raw[:_N_FLOAT], 0.0, where=fin)            # the arithmetic below sees zeros

    # Condition matrix: phase one-hot, window tests |value − centre| <= half, INPUT_OK,
    # gate timers (layout: transitions.N_PHASE_ROWS).
    n = raw.shape[1]
    cond = np.empty((_N_COND_ROWS, n), dtype=bool)
    dev = raw.take(p.window_rows, 0)
    np.subtract(dev, p.window_centre, out=dev)
    np.abs(dev, out=dev)
    np.less_equal(dev, p.window_half, out=cond[:_N_WINDOWS])
    cond[_ROW_INPUT_OK] = ok_in
    gpass = cond[_GATE_ROWS]
    since = np.fmin(state.gate_since_s.T, t_s)           # re-armed (inf) on any violation
    np.copyto(since, np.inf, where=~(gpass & cond[_ROW_IN_GATE]))
    held = t_s - since
    np.greater_equal(held, p.gate.hold_s, out=cond[_HELD_ROWS])

    # Transition: first row with no unmet requirement, one matrix product (transitions.py).
    row = np.dot(_TABLE.coef, cond).argmin(0)
    new_phase = _TABLE.target.take(row)
    reason = _TABLE.reason.take(row)
    changed = reason != 0

    # Controller with the new phase's targets, masked by its row of the command table.
    tbl = p.phase_cmd.take(new_phase, 0, mode="clip").T                          # (12, N)
    yaw = raw[OBS_YAW]
    rate_f, t_h, cmd = hlpc_kernel(p.hlpc, state.hlpc.rate_f, state.hlpc.t_s,
                                   raw.take(HLPC_ROWS, 0), yaw, tbl[CMD_PRE], t_s)
    cmd *= tbl[CMD_MASK]
    cmd += tbl[CMD_POST]

    t0 = state.phase_t0_s.copy()
    np.copyto(t0, t_s, where=changed)
    t_eng = state.engage_t_s.copy()
    np.copyto(t_eng, t_s, where=reason == _ENGAGED)
    last = state.reason.copy()
    np.copyto(last, reason, where=changed)
    abort_reason = state.abort_reason.copy()
    np.copyto(abort_reason, reason, where=new_phase == _ABORT)
    new_state = LandingState(new_phase, state.strategy, t0, t_eng, since.T, last, abort_reason,
                             HLPCState(rate_f, t_h))
    out = LandingOutputs(
        cable_to_body(cmd, yaw), cmd[3], cmd[:3].T, new_phase, reason,
        p.phase_commanding.take(new_phase, mode="clip"),
        p.phase_handback.take(new_phase, mode="clip"),
        dev[_GATE_DEV].T, p.gate.half[:, 0], gpass.T, np.fmax(held, 0.0).T)
    return new_state, out
