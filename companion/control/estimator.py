"""Cable-frame state estimator: LiDAR cable pose + autopilot attitude/velocity → (y, h, ψ).

Frames (all right-handed, z down)::

      body FRD (b)               heading frame (H)            cable frame (C)
      x forward, y right,        body frame levelled:         origin on the conductor, below
      z down, rotates with       x = heading (horizontal),    or beside the drone; x along
      roll, pitch, yaw           y right (horizontal), z down the conductor, nearest to the
                                 (= MAVLink BODY_OFFSET_NED)  heading; y horizontal, right of
                                                              x; z down

    Seen from above (north up)                  Cross-section, looking along +x_C

            x_C (conductor, nearest heading)                 drone ──  h_m > 0
            ▲       x_H (heading)                              :       (height above
            │     ↗                                            :        the cable)
            │ ψ  /   yaw_err_rad = ψ = heading − x_C           :
            │  /     (> 0: nose turned right of x_C)  y_m < 0  :
            │/                                        ◄────────●───────► y_C
     drone ●·········► y_C                                conductor
            │   y_m < 0: the drone is left of the             │
      ══════╪════════ conductor                               ▼ z_C (down)
            O (origin of C)

``y_m`` is the drone's coordinate along y_C (drone 1 m left of the conductor: −1.0);
``h_m`` its height above the conductor (−z_C); ``yaw_err_rad`` the drone heading minus the
direction of x_C, folded to [−π/2, π/2) because a conductor has no direction (x_C flips
when the drone turns past perpendicular; nothing in the control needs a direction). Rates:
``y_rate_m_s`` = dy/dt, ``h_rate_m_s`` = dh/dt = −v_down, ``x_rate_m_s`` along x_C,
``yaw_rate_rad_s`` = heading rate (the conductor does not move).

Measurement model (DESIGN.md, cable pose): the conductor passes through the body-frame
point (0, ``y_frd_m``, ``z_frd_m``) (its crossing of the body y–z plane, relative to the
body origin: the shell removes the LiDAR's mounting offset) and its projection on the body
x–y plane makes the angle ``yaw_frd_rad`` ∈ (−π/2, π/2] with body x. The conductor is
taken as locally horizontal (sag slope neglected). Levelling with roll φ and pitch θ
(ZYX Euler, R_Hb = R_y(θ) R_x(φ)):

    p_H   = (sθ (sφ y + cφ z),  cφ y − sφ z,  cθ (sφ y + cφ z))
    α     = atan2(cθ sin ψ_b − sφ sθ cos ψ_b,  cφ cos ψ_b)     conductor direction in H
    ψ     = fold(−α),   y_m = −p_Hx sin ψ − p_Hy cos ψ,   h_m = p_Hz

Latency: a measurement ``age_s`` old is propagated to now with the current cable-frame
rates (y += ẏ age, h += ḣ age, ψ += ψ̇ age). Filter: between scans the state is
dead-reckoned with the velocity; a new scan (detected from its timestamp ``t_s − age_s``
moving forward) is blended in with per-axis gains (1 = take the scan as is). Non-finite
telemetry gives non-finite outputs (the state machine aborts on them) but never enters the
filter state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.control import _validate as chk
from companion.control.angles import fold_half_pi

__all__ = [
    "CableFrameState",
    "CableMeasurement",
    "EstimatorParams",
    "EstimatorState",
    "Telemetry",
    "estimate",
    "init_estimator",
    "level_measurement",
]


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Estimator tuning.

    Attributes:
        gain_y: weight of a new scan's lateral offset, (0, 1]; 1 = no filtering. Default 0.6.
        gain_h: weight of a new scan's height, (0, 1]. Default 0.6.
        gain_yaw: weight of a new scan's yaw error, (0, 1]. Default 0.5.
        max_dt_s: longest dead-reckoning step between two calls, s (a longer gap is
            clamped). Default 0.5 s.
        max_age_s: scans older than this are not fused (the state machine's staleness
            rule then fires), s. Default 1.0 s.
    """

    gain_y: float = 0.6
    gain_h: float = 0.6
    gain_yaw: float = 0.5
    max_dt_s: float = 0.5
    max_age_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("gain_y", "gain_h", "gain_yaw"):
            v = chk.in_range(name, getattr(self, name), 0.0, 1.0)
            if v == 0.0:
                raise chk.ParameterError(f"{name} must be > 0 (0 would never fuse a scan)")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "max_dt_s", chk.positive("max_dt_s", self.max_dt_s))
        object.__setattr__(self, "max_age_s", chk.positive("max_age_s", self.max_age_s))


class CableMeasurement(NamedTuple):
    """One LiDAR cable pose per trajectory, body FRD. Every field has shape (N,).

    Attributes:
        y_frd_m: conductor crossing of the body y–z plane, body y (right), m.
        z_frd_m: same point, body z (down), m (> 0: conductor below the drone).
        yaw_frd_rad: conductor direction relative to body x in the body x–y plane,
            (−π/2, π/2], rad.
        age_s: age of the scan at ``t_s`` (sensor latency + transport), s, >= 0.
        valid: False when the shell holds no usable measurement (no conductor tracked,
            feed declared dead). A missed scan should keep the last one with its growing
            age instead: staleness is the state machine's rule.
    """

    y_frd_m: np.ndarray
    z_frd_m: np.ndarray
    yaw_frd_rad: np.ndarray
    age_s: np.ndarray
    valid: np.ndarray


class Telemetry(NamedTuple):
    """Autopilot state (MAVLink ATTITUDE + LOCAL_POSITION_NED). Shapes (N,) unless noted.

    Attributes:
        roll_rad, pitch_rad, yaw_rad: ZYX Euler angles of q_ned_frd, rad.
        roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s: body rates p, q, r (FRD), rad/s.
        vel_ned_m_s: (N, 3) velocity north, east, down, m/s.
    """

    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    roll_rate_rad_s: np.ndarray
    pitch_rate_rad_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    vel_ned_m_s: np.ndarray


class EstimatorState(NamedTuple):
    """Filter state, shapes (N,).

    Attributes:
        y_m, h_m, yaw_err_rad: filtered cable-frame state at ``t_s`` (NaN before the first
            fused scan).
        t_s: time of the last call (−inf before the first).
        meas_t_s: sensor time (``t_s − age_s``) of the last fused scan (−inf if none).
    """

    y_m: np.ndarray
    h_m: np.ndarray
    yaw_err_rad: np.ndarray
    t_s: np.ndarray
    meas_t_s: np.ndarray


class CableFrameState(NamedTuple):
    """Estimator output, shapes (N,). See the module docstring for frames and signs.

    Attributes:
        y_m: lateral offset of the drone from the conductor along y_C, m.
        h_m: height of the drone above the conductor, m (> 0 above).
        yaw_err_rad: heading − conductor direction, [−π/2, π/2), rad.
        x_rate_m_s: velocity along the conductor (x_C), m/s.
        y_rate_m_s: dy_m/dt, m/s.
        h_rate_m_s: dh_m/dt (= −v_down), m/s.
        yaw_rate_rad_s: d yaw_err/dt (heading rate), rad/s.
        valid: a scan has been fused and the shell still holds a valid measurement.
        age_s: time since the sensor time of the last fused scan, s (inf if none).
    """

    y_m: np.ndarray
    h_m: np.ndarray
    yaw_err_rad: np.ndarray
    x_rate_m_s: np.ndarray
    y_rate_m_s: np.ndarray
    h_rate_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    valid: np.ndarray
    age_s: np.ndarray


def init_estimator(n: int) -> EstimatorState:
    """Empty filter state for ``n`` trajectories (no scan fused yet)."""
    nan = np.full(n, np.nan)
    return EstimatorState(nan, nan.copy(), nan.copy(), np.full(n, -np.inf), np.full(n, -np.inf))


def level_measurement(
    y_frd_m: np.ndarray, z_frd_m: np.ndarray, yaw_frd_rad: np.ndarray,
    roll_rad: np.ndarray, pitch_rad: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Level a body-frame cable pose: returns (y_m, h_m, yaw_err_rad) in the cable frame.

    Pure geometry, no filter and no latency compensation; broadcasts over its inputs.
    """
    sr, cr = np.sin(roll_rad), np.cos(roll_rad)
    sp, cp = np.sin(pitch_rad), np.cos(pitch_rad)
    down = sr * y_frd_m + cr * z_frd_m
    p_hx = sp * down
    p_hy = cr * y_frd_m - sr * z_frd_m
    alpha = np.arctan2(cp * np.sin(yaw_frd_rad) - sr * sp * np.cos(yaw_frd_rad),
                       cr * np.cos(yaw_frd_rad))
    yaw_err = fold_half_pi(-alpha)
    y_m = -p_hx * np.sin(yaw_err) - p_hy * np.cos(yaw_err)
    return y_m, cp * down, yaw_err


def estimate(
    params: EstimatorParams, state: EstimatorState, meas: CableMeasurement, tel: Telemetry,
    t_s: float | np.ndarray,
) -> tuple[EstimatorState, CableFrameState]:
    """Advance the filter to ``t_s`` and fuse ``meas`` if it is a new scan.

    Args:
        params: tuning.
        state: filter state from the previous call (or :func:`init_estimator`).
        meas: latest LiDAR cable pose, body FRD, with its age at ``t_s``.
        tel: autopilot attitude, body rates and NED velocity at ``t_s``.
        t_s: current time, s (scalar or (N,)), same clock as the previous call.

    Returns:
        (new state, cable-frame state at ``t_s``), all arrays (N,).
    """
    roll, pitch = tel.roll_rad, tel.pitch_rad
    sr, cr = np.sin(roll), np.cos(roll)
    dt = np.fmin(np.fmax(t_s - state.t_s, 0.0), params.max_dt_s)

    # Heading rate from body rates: ψ̇ = (q sinφ + r cosφ) / cosθ.
    psi_dot = (tel.pitch_rate_rad_s * sr + tel.yaw_rate_rad_s * cr) / np.cos(pitch)

    # The scan, levelled, then propagated over its age.
    y_meas, h_meas, yaw_meas = level_measurement(meas.y_frd_m, meas.z_frd_m, meas.yaw_frd_rad,
                                                 roll, pitch)
    age = meas.age_s
    meas_t = t_s - age
    has_fix = state.meas_t_s > -np.inf
    new = (meas.valid & (meas_t > state.meas_t_s) & (age <= params.max_age_s) & (age >= 0.0)
           & np.isfinite(y_meas + h_meas + yaw_meas))
    # An infinite/NaN age (no scan) is never fused; keep it out of the arithmetic too.
    age = np.where(new, age, 0.0)

    # Cable-frame rates, using the predicted yaw error (the scan's before the first fix).
    yaw_pred = fold_half_pi(state.yaw_err_rad + psi_dot * dt)
    yaw_ref = np.where(has_fix, yaw_pred, yaw_meas + psi_dot * age)
    chi = tel.yaw_rad - yaw_ref                                   # conductor direction, NED
    sc, cc = np.sin(chi), np.cos(chi)
    v = tel.vel_ned_m_s
    vn, ve = v[..., 0], v[..., 1]
    x_rate = vn * cc + ve * sc
    y_rate = ve * cc - vn * sc
    h_rate = -v[..., 2]

    # Predict (dead reckoning) and correct with the compensated scan.
    pred = np.array([state.y_m + y_rate * dt, state.h_m + h_rate * dt, yaw_pred])
    zmeas = np.array([y_meas + y_rate * age, h_meas + h_rate * age, yaw_meas + psi_dot * age])
    innov = zmeas - pred
    innov[2] = fold_half_pi(innov[2])
    gain = np.array([[params.gain_y], [params.gain_h], [params.gain_yaw]])
    # NaN-safe: without a new scan the prediction stands; the first scan is taken as is.
    upd = np.where(new & has_fix, pred + gain * innov, np.where(new, zmeas, pred))
    upd[2] = fold_half_pi(upd[2])

    ok = np.isfinite(upd)
    new_state = EstimatorState(
        y_m=np.where(ok[0], upd[0], state.y_m),
        h_m=np.where(ok[1], upd[1], state.h_m),
        yaw_err_rad=np.where(ok[2], upd[2], state.yaw_err_rad),
        t_s=np.where(np.isfinite(dt * psi_dot * x_rate * h_rate), np.broadcast_to(t_s, dt.shape),
                     state.t_s),
        meas_t_s=np.where(new, meas_t, state.meas_t_s),
    )
    fixed = has_fix | new
    out = CableFrameState(
        y_m=upd[0], h_m=upd[1], yaw_err_rad=upd[2],
        x_rate_m_s=x_rate, y_rate_m_s=y_rate, h_rate_m_s=h_rate, yaw_rate_rad_s=psi_dot,
        valid=fixed & meas.valid,
        age_s=np.where(fixed, t_s - new_state.meas_t_s, np.inf),
    )
    return new_state, out
