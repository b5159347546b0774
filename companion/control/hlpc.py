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

from companion.control import _validate as chk
from companion.control.angles import TWO_PI

__all__ = ["CABLE", "CMD_DN", "CMD_NEG_X", "CMD_R", "CMD_X", "CMD_Y", "CMD_Y2", "N_CMD",
           "HLPCInput", "HLPCOutput",
           "HLPCParams", "HLPCState", "HLPCTarget", "cable_to_body", "heading_phasor",
           "hlpc_kernel", "hlpc_step", "init_hlpc"]

_PI = np.pi
# Rows of the kernel's input matrix w: the six HLPCInput fields, the two filtered rates,
# the wrapped yaw error.
_W_Y, _W_H, _W_YAW, _W_YR, _W_YAWR, _W_PILOT, _W_FY, _W_FYAW, _W_E = range(9)
CMD_Y2, CMD_NEG_X, CMD_X, CMD_Y, CMD_DN, CMD_R = range(6)
"""Columns of the (N, 6) cable-frame command: v_y, −v_x, v_x, v_y, v_down, yaw rate. The
repeats make (v_x, v_y, v_down) = [2:5] and (v_y, −v_x, ·) = [0:3] contiguous, so the
rotation into the heading frame is two products and a sum (:func:`cable_to_body`)."""
CABLE = slice(CMD_X, CMD_DN + 1)
"""The (v_x, v_y, v_down) columns."""
N_CMD = 6


@dataclass(frozen=True, slots=True)
class HLPCParams:
    """Gains and output limits (all finite; gains >= 0, limits > 0).

    Attributes:
        kp_y_1_s: lateral proportional gain, (m/s)/m. Default 0.8.
        kd_y: lateral derivative gain, (m/s)/(m/s). Default 0.3.
        kp_yaw_1_s: yaw proportional gain, (rad/s)/rad. Default 1.0.
        kd_yaw: yaw derivative gain, (rad/s)/(rad/s). Default 0.1.
        kp_h_1_s: altitude proportional gain, (m/s)/m. Default 0.4.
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
    kp_h_1_s: float = 0.4
    d_filter_tau_s: float = 0.1
    max_lateral_m_s: float = 1.0
    max_climb_m_s: float = 1.0
    max_descent_m_s: float = 0.5
    max_yaw_rate_rad_s: float = 0.5
    max_along_m_s: float = 3.0
    term_rows: np.ndarray = field(init=False, repr=False, compare=False)
    """(2, 6) kernel input row of each command column's two terms (derived)."""
    term_gains: np.ndarray = field(init=False, repr=False, compare=False)
    """(2, 6) their gains (0 for a column with one term): command column
    c = w[rows[0, c]] · gains[0, c] + w[rows[1, c]] · gains[1, c] (derived)."""
    lo: np.ndarray = field(init=False, repr=False, compare=False)
    """(6,) lower output bounds of the command columns (derived)."""
    hi: np.ndarray = field(init=False, repr=False, compare=False)
    """(6,) upper output bounds (derived)."""
    tau_s: float = field(init=False, repr=False, compare=False)
    """d_filter_tau_s, floored at 1e-9 s (derived)."""

    def __post_init__(self) -> None:
        for name in ("kp_y_1_s", "kd_y", "kp_yaw_1_s", "kd_yaw", "kp_h_1_s", "d_filter_tau_s"):
            object.__setattr__(self, name, chk.non_negative(name, getattr(self, name)))
        for name in ("max_lateral_m_s", "max_climb_m_s", "max_descent_m_s",
                     "max_yaw_rate_rad_s", "max_along_m_s"):
            object.__setattr__(self, name, chk.positive(name, getattr(self, name)))
        k = np.zeros((N_CMD, 9))
        k[CMD_X, _W_PILOT] = 1.0
        k[CMD_Y, _W_Y], k[CMD_Y, _W_FY] = -self.kp_y_1_s, -self.kd_y
        k[CMD_Y2] = k[CMD_Y]
        k[CMD_NEG_X] = -k[CMD_X]
        k[CMD_DN, _W_H] = self.kp_h_1_s
        k[CMD_R, _W_E], k[CMD_R, _W_FYAW] = -self.kp_yaw_1_s, -self.kd_yaw
        hi = np.array([self.max_lateral_m_s, self.max_along_m_s, self.max_along_m_s,
                       self.max_lateral_m_s, self.max_descent_m_s, self.max_yaw_rate_rad_s])
        lo = -hi
        lo[CMD_DN] = -self.max_climb_m_s
        # k: (6, 9) map from the kernel input rows to the command columns. Each column has
        # at most two terms (P and D): elementwise products and one sum, so a trajectory's
        # command is bit-identical whatever the batch size (a BLAS product is not: its
        # summation order and FMA use depend on N).
        rows = np.zeros((2, N_CMD), dtype=np.intp)
        gains = np.zeros((2, N_CMD))
        for c in range(N_CMD):
            nz = np.flatnonzero(k[c])
            if len(nz) > 2:  # pragma: no cover - the layout above has at most two
                raise AssertionError("an HLPC command column has more than two terms")
            rows[:len(nz), c] = nz
            gains[:len(nz), c] = k[c, nz]
        for a in (hi, lo, rows, gains):
            a.setflags(write=False)
        object.__setattr__(self, "term_rows", rows)
        object.__setattr__(self, "term_gains", gains)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "tau_s", max(self.d_filter_tau_s, 1e-9))

    def target_offset(self, y_t_m: np.ndarray | float, h_t_m: np.ndarray | float) -> np.ndarray:
        """(N, 6) (or (6,) for scalar targets) pre-saturation offset of the command columns
        that brings the targets in: kp_y y_t on the v_y columns, −kp_h h_t on v_down."""
        y, h = np.broadcast_arrays(np.asarray(y_t_m, dtype=np.float64),
                                   np.asarray(h_t_m, dtype=np.float64))
        zero = np.zeros_like(y)
        vy = self.kp_y_1_s * y
        return np.stack([vy, zero, zero, vy, -self.kp_h_1_s * h, zero], axis=-1)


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


def hlpc_kernel(p: HLPCParams, rate_f: np.ndarray, dt_s: np.ndarray, w: np.ndarray,
                mask: np.ndarray | float, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller arithmetic, shared by :func:`hlpc_step` and the landing ``step``.

    ``command = sat(mask ⊙ (K w) + offset)``: ``mask`` switches loops off (0) per column and
    ``offset`` carries the targets (premultiplied by the gains) or, where the loop is off, a
    fixed rate (the state machine's descent and climb).

    Args:
        p: gains and limits.
        rate_f: (N, 2) filter state.
        dt_s: (N,) time since the last update, s (inf on the first call).
        w: (9, N) work matrix: rows 0–5 the :class:`HLPCInput` fields (finite), row 8 the
            yaw error minus its target, wrapped to [−π, π]; rows 6–7 are filled here with
            the filtered rates.
        mask: (N, 6), (6,) or scalar per command column (CMD_*).
        offset: (N, 6) or (6,), see :meth:`HLPCParams.target_offset`.

    Returns:
        (new rate_f (N, 2), (N, 6) saturated cable-frame command, CMD_* columns).
    """
    # First-order low-pass, backward Euler (stable for any step):
    # f = r + τ/(τ + dt) (f_prev − r); dt = inf takes the raw rate, dt <= 0 holds.
    decay = p.tau_s / (np.fmax(dt_s, 0.0) + p.tau_s)
    rates = w[_W_YR:_W_PILOT]
    f = w[_W_FY:_W_E]
    np.subtract(rate_f.T, rates, out=f)
    f *= decay
    f += rates
    terms = w.T.take(p.term_rows, 1)                  # (N, 2, 6)
    terms *= p.term_gains
    cmd = np.add(terms[:, 0], terms[:, 1])            # = K w, the same bits for any N
    cmd *= mask
    cmd += offset
    # fmax/fmin: even an overflow of absurd finite inputs cannot leave the limits.
    np.fmax(cmd, p.lo, out=cmd)
    np.fmin(cmd, p.hi, out=cmd)
    return f.T, cmd


_ROT_GAIN = np.array([1.0, 1.0, 0.0, 1.0, 1.0, 0.0])
_ROT_PHASE = np.array([0.5 * np.pi, 0.5 * np.pi, 0.5 * np.pi, 0.0, 0.0, 0.0])


def heading_phasor(yaw_err_rad: np.ndarray) -> np.ndarray:
    """(N, 6) rotation weights [cψ, cψ, 1, sψ, sψ, 0] of the yaw error (one sine call)."""
    return np.sin(yaw_err_rad.reshape(-1, 1) * _ROT_GAIN + _ROT_PHASE)


def cable_to_body(cmd: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(N, 6) cable-frame command (CMD_* columns) → (N, 3) heading-aligned body velocity:
    the horizontal part rotated by −ψ about the vertical,
    x_b = cψ v_x + sψ v_y,  y_b = cψ v_y − sψ v_x,  z_b = v_down,
    i.e. ``cmd[:, 2:5] · [cψ, cψ, 1] + cmd[:, 0:3] · [sψ, sψ, 0]`` (``rot`` from
    :func:`heading_phasor`)."""
    body = cmd[:, CMD_X:CMD_R] * rot[:, :3]
    body += cmd[:, :CMD_X + 1] * rot[:, 3:]
    return body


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
        non-finite input gives NaN setpoints for that trajectory and leaves its state
        untouched (the landing ``step`` instead replaces such inputs by zero and aborts).
    """
    z = np.array(inp, dtype=np.float64)
    n = z.shape[1]
    t = np.broadcast_to(np.asarray(t_s, dtype=np.float64), (n,))
    ok = np.isfinite(z).all(0) & np.isfinite(t)
    w = np.zeros((9, n))
    w[:6] = np.where(ok, z, 0.0)
    e = np.subtract(w[_W_YAW], target.yaw_rad)
    w[_W_E] = np.where(np.isfinite(e), np.remainder(e + _PI, TWO_PI) - _PI, 0.0)
    rate_f, cmd = hlpc_kernel(params, state.rate_f, np.where(ok, t - state.t_s, 0.0), w, 1.0,
                              params.target_offset(target.y_m, target.h_m))
    cmd[~ok] = np.nan
    new_state = HLPCState(np.where(ok[:, None], rate_f, state.rate_f), np.where(ok, t, state.t_s))
    return new_state, HLPCOutput(cable_to_body(cmd, heading_phasor(w[_W_YAW])), cmd[:, CMD_R],
                                 cmd[:, CABLE])
