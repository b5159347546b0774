"""High-level position controller (HLPC): cable-frame errors → autopilot setpoints.

Three decoupled loops in the cable frame (frames and signs: :mod:`companion.control.estimator`):

* lateral, PD:   v_y  = sat(kp_y (y_t − y) − kd_y ẏ_f,                ±max_lateral)
* yaw, PD:       r    = sat(−kp_yaw wrap(ψ − ψ_t) − kd_yaw ψ̇_f,       ±max_yaw_rate)
* altitude, P:   v_dn = sat(kp_h (h − h_t),                  −max_climb … +max_descent)
* along-cable:   v_x  = sat(pilot_x, ±max_along) — the pilot's input, passed through.

The derivative acts on the measurement, not on the error (a target step gives no
derivative kick). Its source is the rate the estimator gives (velocity-derived, latency
compensated), low-passed here by a first-order filter of time constant ``d_filter_tau_s``
whose state is :class:`HLPCState`. The yaw error is wrapped to [−π, π) after the target is
subtracted, so the command is 2π-periodic in ψ and ψ_t. (The estimator already folds ψ to
[−π/2, π/2) because a conductor has no direction; the wrap makes the HLPC correct for any
yaw target or for a directed yaw error a study may feed it.)

The cable-frame command (v_x, v_y, v_dn) is rotated by −ψ about the vertical into the
drone's heading-aligned frame (MAVLink BODY_OFFSET_NED: x forward, y right, z down), which
is what the autopilot takes; the yaw rate needs no rotation.

The default gains are stable in closed loop with the ArduPilot-like velocity loop of
``sim_bridge.physics`` (tests/control/test_closed_loop.py) and nothing more: the gains
study of the envelope (Kp 0.1–5, Kd 0.01–3) is where the flight gains get chosen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from companion.control import _validate as V
from companion.control.angles import TWO_PI

__all__ = ["HLPCInput", "HLPCOutput", "HLPCParams", "HLPCState", "HLPCTarget", "hlpc_step",
           "init_hlpc"]

_PI = np.pi
# Rows of the kernel's input matrix w: the six HLPCInput fields, the two filtered rates,
# the wrapped yaw error.
_W_Y, _W_H, _W_YAW, _W_YR, _W_YAWR, _W_PILOT, _W_FY, _W_FYAW, _W_E = range(9)


@dataclass(frozen=True, slots=True)
class HLPCParams:
    """Gains and output limits (all finite; gains >= 0, limits > 0).

    Attributes:
        kp_y_1_s: lateral proportional gain, (m/s)/m. Default 0.8.
        kd_y: lateral derivative gain, (m/s)/(m/s). Default 0.3.
        kp_yaw_1_s: yaw proportional gain, (rad/s)/rad. Default 1.0.
        kd_yaw: yaw derivative gain, (rad/s)/(rad/s). Default 0.1.
        kp_h_1_s: altitude proportional gain, (m/s)/m. Default 0.5.
        d_filter_tau_s: time constant of the derivative low-pass, s (0 = none). Default 0.1.
        max_lateral_m_s: |v_y| limit, m/s. Default 1.0.
        max_climb_m_s: upward speed limit, m/s. Default 1.0.
        max_descent_m_s: downward speed limit, m/s. Default 0.5.
        max_yaw_rate_rad_s: |yaw rate| limit, rad/s. Default 0.5.
        max_along_m_s: |v_x| limit on the pilot's pass-through, m/s. Default 3.0.
    """

    kp_y_1_s: float = 0.8
    kd_y: float = 0.3
    kp_yaw_1_s: float = 1.0
    kd_yaw: float = 0.1
    kp_h_1_s: float = 0.5
    d_filter_tau_s: float = 0.1
    max_lateral_m_s: float = 1.0
    max_climb_m_s: float = 1.0
    max_descent_m_s: float = 0.5
    max_yaw_rate_rad_s: float = 0.5
    max_along_m_s: float = 3.0
    gain_matrix: np.ndarray = field(init=False, repr=False, compare=False)
    """(4, 9) map from the kernel input rows to [v_x, v_y, v_dn, r] (derived)."""
    lo: np.ndarray = field(init=False, repr=False, compare=False)
    """(4, 1) lower output bounds [v_x, v_y, v_dn, r] (derived)."""
    hi: np.ndarray = field(init=False, repr=False, compare=False)
    """(4, 1) upper output bounds (derived)."""
    neg_inv_tau: float = field(init=False, repr=False, compare=False)
    """−1 / d_filter_tau_s (−1e9 for 0), 1/s (derived)."""

    def __post_init__(self) -> None:
        for name in ("kp_y_1_s", "kd_y", "kp_yaw_1_s", "kd_yaw", "kp_h_1_s", "d_filter_tau_s"):
            object.__setattr__(self, name, V.non_negative(name, getattr(self, name)))
        for name in ("max_lateral_m_s", "max_climb_m_s", "max_descent_m_s",
                     "max_yaw_rate_rad_s", "max_along_m_s"):
            object.__setattr__(self, name, V.positive(name, getattr(self, name)))
        k = np.zeros((4, 9))
        k[0, _W_PILOT] = 1.0
        k[1, _W_Y], k[1, _W_FY] = -self.kp_y_1_s, -self.kd_y
        k[2, _W_H] = self.kp_h_1_s
        k[3, _W_E], k[3, _W_FYAW] = -self.kp_yaw_1_s, -self.kd_yaw
        hi = np.array([[self.max_along_m_s], [self.max_lateral_m_s], [self.max_descent_m_s],
                       [self.max_yaw_rate_rad_s]])
        lo = -hi
        lo[2, 0] = -self.max_climb_m_s
        for a in (k, hi, lo):
            a.setflags(write=False)
        object.__setattr__(self, "gain_matrix", k)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "neg_inv_tau", -1.0 / max(self.d_filter_tau_s, 1e-9))

    def target_offset(self, y_t_m: np.ndarray | float, h_t_m: np.ndarray | float) -> np.ndarray:
        """(4, N) or (4, 1) pre-saturation offset that brings the targets in."""
        y, h = np.broadcast_arrays(np.asarray(y_t_m, dtype=np.float64),
                                   np.asarray(h_t_m, dtype=np.float64))
        zero = np.zeros_like(y)
        return np.array([zero, self.kp_y_1_s * y, -self.kp_h_1_s * h, zero]).reshape(4, -1)


class HLPCState(NamedTuple):
    """Derivative-filter state.

    Attributes:
        rate_f: (N, 2) filtered measured rates [lateral m/s, yaw rad/s].
        t_s: (N,) time of the last update (−inf before the first: the filter then starts at
            the raw rate).
    """

    rate_f: np.ndarray
    t_s: np.ndarray


class HLPCInput(NamedTuple):
    """Measured cable-frame state and the pilot's input, shapes (N,).

    Attributes:
        y_m, h_m, yaw_err_rad: from the estimator.
        y_rate_m_s, yaw_rate_rad_s: measured rates (the derivative source).
        pilot_x_m_s: pilot's along-conductor velocity, m/s.
    """

    y_m: np.ndarray
    h_m: np.ndarray
    yaw_err_rad: np.ndarray
    y_rate_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    pilot_x_m_s: np.ndarray


class HLPCTarget(NamedTuple):
    """Setpoints in the cable frame (scalars or (N,)).

    Attributes:
        y_m: lateral target (0 = over the conductor), m.
        h_m: height target above the conductor, m.
        yaw_rad: yaw-error target (0 = aligned), rad.
    """

    y_m: np.ndarray | float = 0.0
    h_m: np.ndarray | float = 0.0
    yaw_rad: np.ndarray | float = 0.0


class HLPCOutput(NamedTuple):
    """Setpoints for the autopilot.

    Attributes:
        vel_body_m_s: (N, 3) velocity in the heading-aligned body frame (BODY_OFFSET_NED:
            forward, right, down), m/s.
        yaw_rate_rad_s: (N,) yaw rate, rad/s (> 0 turns the nose right).
        vel_cable_m_s: (N, 3) the same velocity in the cable frame (x_C, y_C, down), m/s.
    """

    vel_body_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    vel_cable_m_s: np.ndarray


def init_hlpc(n: int) -> HLPCState:
    """Fresh filter state for ``n`` trajectories."""
    return HLPCState(np.zeros((n, 2)), np.full(n, -np.inf))


def hlpc_kernel(p: HLPCParams, rate_f: np.ndarray, t_prev_s: np.ndarray, z: np.ndarray,
                yaw_e_rad: np.ndarray, offset: np.ndarray, t_s: float | np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The controller arithmetic, shared by :func:`hlpc_step` and the landing ``step``.

    Args:
        p: gains and limits.
        rate_f: (N, 2) filter state.  t_prev_s: (N,) time of the last update.
        z: (6, N) rows in :class:`HLPCInput` order (finite).
        yaw_e_rad: (N,) yaw error minus its target (wrapped here).
        offset: (4, N) or (4, 1) from :meth:`HLPCParams.target_offset`.
        t_s: now, s.

    Returns:
        (new rate_f (N, 2), new t_s (N,), (4, N) saturated [v_x, v_y, v_dn, r], cable frame).
    """
    dt = np.fmax(t_s - t_prev_s, 0.0)
    alpha = 1.0 - np.exp(dt * p.neg_inv_tau)
    f_prev = rate_f.T
    f = f_prev + alpha * (z[3:5] - f_prev)
    e = np.remainder(yaw_e_rad + _PI, TWO_PI) - _PI
    w = np.concatenate((z, f, e[None]))
    cmd = np.dot(p.gain_matrix, w) + offset
    # fmax/fmin: even an overflow of absurd finite inputs cannot leave the limits.
    np.fmax(cmd, p.lo, out=cmd)
    np.fmin(cmd, p.hi, out=cmd)
    t_new = np.empty_like(dt)
    t_new[...] = t_s
    return f.T, t_new, cmd


def cable_to_body(cmd: np.ndarray, yaw_err_rad: np.ndarray) -> np.ndarray:
    """(≥3, N) cable-frame [v_x, v_y, v_dn, ...] → (N, 3) heading-aligned body velocity."""
    s, c = np.sin(yaw_err_rad), np.cos(yaw_err_rad)
    vx, vy = cmd[0], cmd[1]
    return np.array([c * vx + s * vy, c * vy - s * vx, cmd[2]]).T


def hlpc_step(
    params: HLPCParams, state: HLPCState, inp: HLPCInput, target: HLPCTarget,
    t_s: float | np.ndarray,
) -> tuple[HLPCState, HLPCOutput]:
    """One controller update.

    Args:
        params: gains and limits.
        state: derivative-filter state (from :func:`init_hlpc` or the previous call).
        inp: measured cable-frame state, rates and the pilot's input, (N,) each.
        target: cable-frame setpoints.
        t_s: current time, s (scalar or (N,)).

    Returns:
        (new state, setpoints). Finite inputs give finite setpoints within the limits; a
        non-finite input gives non-finite setpoints (the landing ``step`` replaces such
        inputs by zero and aborts).
    """
    z = np.array(inp, dtype=np.float64)
    ok = np.isfinite(z).all(0) & np.isfinite(np.add(t_s, 0.0))
    z = np.where(ok, z, 0.0)
    yaw = z[2]
    rate_f, t_new, cmd = hlpc_kernel(params, state.rate_f, state.t_s, z,
                                     np.subtract(yaw, target.yaw_rad),
                                     params.target_offset(target.y_m, target.h_m), t_s)
    cmd = np.where(ok, cmd, np.nan)
    new_state = HLPCState(np.where(ok[:, None], rate_f, state.rate_f),
                          np.where(ok, t_new, state.t_s))
    return new_state, HLPCOutput(cable_to_body(cmd, yaw), cmd[3], cmd[:3].T)
