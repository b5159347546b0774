"""ArduPilot's control primitives (AP_Math/control.cpp, AC_PID*, AC_P*), as numba kernels.

Faithful scalar ports of the functions the LLFC cascade is built from, in SI units:

* ``sqrt_controller_t`` / ``inv_sqrt_controller_t``: the piecewise linear/square-root
  controller and its inverse (stopping distance);
* the kinematic shapers ``shape_accel*``, ``shape_vel_accel*``, ``shape_pos_vel_accel*``
  and the forward integrators ``update_pos_vel_accel*`` with the limit-vector anti-windup;
* ``limit_accel_corner_xy_t`` (braking/along-track versus cross-track priority);
* the PID updates of AC_PID (target/error/derivative filters, integrator frozen while the
  output is saturated), AC_PID_Basic and AC_PID_2D, operating in place on columns of the
  LLFC state row (no allocation).

All functions are pure on scalars (``*_t``) or update a state row in place (``pid_*``).
"""

from __future__ import annotations

import math

from sim_bridge.physics._jit import jit


@jit
def clamp_t(x, lo, hi):
    """min(max(x, lo), hi) (ArduPilot constrain_float)."""
    return min(max(x, lo), hi)


@jit
def lowpass_alpha_t(dt, cutoff_hz):
    """First-order low-pass coefficient dt / (dt + 1/(2π f)); 1 (no filter) for f <= 0."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (dt + rc)


@jit
def sqrt_controller_t(error, p, second_ord_lim, dt):
    """ArduPilot sqrt_controller: linear ``p·e`` near zero, ``sqrt(2 a (|e| − a/(2p²)))`` beyond
    ``a/p²``; pure ``sqrt(2 a |e|)`` for p = 0, pure linear for a <= 0. Clamped to |e|/dt so
    the last step never overshoots (dt <= 0 disables the clamp)."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        if error > 0.0:
            rate = math.sqrt(2.0 * second_ord_lim * error)
        elif error < 0.0:
            rate = -math.sqrt(-2.0 * second_ord_lim * error)
        else:
            rate = 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(max(2.0 * second_ord_lim * (error - 0.5 * linear_dist), 0.0))
        elif error < -linear_dist:
            rate = -math.sqrt(max(2.0 * second_ord_lim * (-error - 0.5 * linear_dist), 0.0))
        else:
            rate = error * p
    if dt > 0.0:
        lim = abs(error) / dt
        rate = clamp_t(rate, -lim, lim)
    return rate


@jit
def sqrt_controller_xy_t(ex, ey, p, second_ord_lim, dt):
    """Vector sqrt_controller: the scalar law on the error's length, along its direction."""
    length = math.sqrt(ex * ex + ey * ey)
    if not length > 0.0:
        return 0.0, 0.0
    k = sqrt_controller_t(length, p, second_ord_lim, dt) / length
    return ex * k, ey * k


@jit
def inv_sqrt_controller_t(output, p, d_max):
    """The error at which sqrt_controller gives ``output`` (stopping distance for a speed)."""
    if d_max > 0.0 and p == 0.0:
        return output * output / (2.0 * d_max)
    if d_max <= 0.0 and p != 0.0:
        return output / p
    if d_max <= 0.0 and p == 0.0:
        return 0.0
    linear_velocity = d_max / p
    if abs(output) < linear_velocity:
        return output / p
    linear_dist = d_max / (p * p)
    stopping = 0.5 * linear_dist + output * output / (2.0 * d_max)
    return stopping if output > 0.0 else -stopping


@jit
def limit_length_t(x, y, max_length):
    """Scale (x, y) down to ``max_length`` if longer; returns (x, y, limited)."""
    n2 = x * x + y * y
    if max_length > 0.0 and n2 > max_length * max_length:
        k = max_length / math.sqrt(n2)
        return x * k, y * k, True
    return x, y, False


@jit
def limit_accel_corner_xy_t(vx, vy, ax, ay, accel_max):
    """control.cpp limit_accel_corner_xy: limit |a| to accel_max; when the along-track part
    dominates, keep at least accel_max/√2 for the cross-track part."""
    if not accel_max > 0.0:
        return ax, ay
    vn = math.sqrt(vx * vx + vy * vy)
    if not vn > 0.0:
        ax, ay, _ = limit_length_t(ax, ay, accel_max)
        return ax, ay
    ux, uy = vx / vn, vy / vn
    a_dir = ux * ax + uy * ay
    cx, cy = ax - ux * a_dir, ay - uy * a_dir
    if a_dir * a_dir <= cx * cx + cy * cy:
        ax, ay, _ = limit_length_t(ax, ay, accel_max)
        return ax, ay
    cx, cy, _ = limit_length_t(cx, cy, accel_max / math.sqrt(2.0))
    a_dir_max = math.sqrt(max(accel_max * accel_max - (cx * cx + cy * cy), 0.0))
    a_dir = clamp_t(a_dir, -a_dir_max, a_dir_max)
    return cx + ux * a_dir, cy + uy * a_dir


# ---- kinematic shaping (control.cpp) ------------------------------------------------------


@jit
def update_pos_vel_accel_t(pos, vel, accel, dt, limit, pos_error, vel_error):
    """Integrate (pos, vel) one step at ``accel``; motion that would grow the error along a
    set ``limit`` direction is suppressed (velocity may still shrink toward zero)."""
    delta_pos = vel * dt + 0.5 * accel * dt * dt
    if delta_pos * limit > 0.0 and pos_error * limit > 0.0:
        delta_pos = 0.0
    delta_vel = accel * dt
    if delta_vel * limit > 0.0 and vel_error * limit > 0.0:
        delta_vel = clamp_t(delta_vel, -abs(vel), abs(vel)) if vel * limit < 0.0 else 0.0
    return pos + delta_pos, vel + delta_vel


@jit
def update_pos_vel_accel_xy_t(px, py, vx, vy, ax, ay, dt, lx, ly, pex, pey, vex, vey):
    """2-D update_pos_vel_accel_xy (limit vector (lx, ly), error directions pe, ve)."""
    dpx = vx * dt + 0.5 * ax * dt * dt
    dpy = vy * dt + 0.5 * ay * dt * dt
    limited = lx * lx + ly * ly > 0.0
    if limited and dpx * lx + dpy * ly > 0.0 and pex * lx + pey * ly > 0.0:
        dpx = 0.0
        dpy = 0.0
    dvx, dvy = ax * dt, ay * dt
    if (limited and (dvx != 0.0 or dvy != 0.0) and dvx * lx + dvy * ly > 0.0
            and vex * lx + vey * ly > 0.0 and not vx * lx + vy * ly < 0.0):
        dvx = 0.0
        dvy = 0.0
    return px + dpx, py + dpy, vx + dvx, vy + dvy


@jit
def shape_accel_t(accel_in, accel, jerk_max, dt):
    """Move ``accel`` toward ``accel_in`` by at most jerk_max·dt."""
    step = jerk_max * dt
    return accel + clamp_t(accel_in - accel, -step, step)


@jit
def shape_accel_xy_t(ax_in, ay_in, ax, ay, jerk_max, dt):
    """Vector shape_accel: the change of (ax, ay) is length-limited to jerk_max·dt."""
    dx, dy, _ = limit_length_t(ax_in - ax, ay_in - ay, jerk_max * dt)
    return ax + dx, ay + dy


@jit
def shape_vel_accel_t(vel_in, accel_in, vel, accel, accel_min, accel_max, jerk_max, dt,
                      limit_total):
    """Jerk-limited acceleration that brings ``vel`` to ``vel_in`` (sqrt law, k = j/a)."""
    vel_error = vel_in - vel
    kpa = jerk_max / accel_max if vel_error > 0.0 else jerk_max / (-accel_min)
    a_t = sqrt_controller_t(vel_error, kpa, jerk_max, dt)
    a_t = clamp_t(a_t, accel_min, accel_max) + accel_in
    if limit_total:
        a_t = clamp_t(a_t, accel_min, accel_max)
    return shape_accel_t(a_t, accel, jerk_max, dt)


@jit
def shape_vel_accel_xy_t(vx_in, vy_in, ax_in, ay_in, vx, vy, ax, ay, accel_max, jerk_max,
                         dt, limit_total):
    """2-D shape_vel_accel_xy with the corner limit on the correction acceleration."""
    kpa = jerk_max / accel_max
    tx, ty = sqrt_controller_xy_t(vx_in - vx, vy_in - vy, kpa, jerk_max, dt)
    tx, ty = limit_accel_corner_xy_t(vx_in, vy_in, tx, ty, accel_max)
    tx += ax_in
    ty += ay_in
    if limit_total:
        tx, ty, _ = limit_length_t(tx, ty, accel_max)
    return shape_accel_xy_t(tx, ty, ax, ay, jerk_max, dt)


@jit
def shape_pos_vel_accel_t(pos_in, vel_in, accel_in, pos, vel, accel, vel_min, vel_max,
                          accel_min, accel_max, jerk_max, dt, limit_total):
    """Jerk-limited acceleration toward a position (sqrt law on position, then velocity)."""
    pos_error = pos_in - pos
    if pos_error > 0.0:
        accel_tc_max = -0.5 * accel_min
        kpv = 0.5 * jerk_max / (-accel_min)
    else:
        accel_tc_max = 0.5 * accel_max
        kpv = 0.5 * jerk_max / accel_max
    v_t = sqrt_controller_t(pos_error, kpv, accel_tc_max, dt)
    if vel_min < 0.0 or vel_max > 0.0:
        v_t = clamp_t(v_t, vel_min, vel_max)
    v_t += vel_in
    if limit_total and vel_max > vel_min:
        v_t = clamp_t(v_t, vel_min, vel_max)
    return shape_vel_accel_t(v_t, accel_in, vel, accel, accel_min, accel_max, jerk_max, dt,
                             limit_total)


@jit
def shape_pos_vel_accel_xy_t(px_in, py_in, vx_in, vy_in, ax_in, ay_in, px, py, vx, vy,
                             ax, ay, vel_max, accel_max, jerk_max, dt, limit_total):
    """2-D shape_pos_vel_accel_xy."""
    kpv = 0.5 * jerk_max / accel_max
    tx, ty = sqrt_controller_xy_t(px_in - px, py_in - py, kpv, 0.5 * accel_max, dt)
    if vel_max > 0.0:
        tx, ty, _ = limit_length_t(tx, ty, vel_max)
    tx += vx_in
    ty += vy_in
    if limit_total and vel_max > 0.0:
        tx, ty, _ = limit_length_t(tx, ty, vel_max)
    return shape_vel_accel_xy_t(tx, ty, ax_in, ay_in, vx, vy, ax, ay, accel_max, jerk_max, dt,
                                limit_total)


# ---- PIDs on state-row columns (AC_PID, AC_PID_Basic, AC_PID_2D) --------------------------


@jit
def pid_update(s, i_tgt, i_err, i_der, i_int, target, meas, kp, ki, kd, kff, imax,
               fltt_hz, flte_hz, fltd_hz, dt, limit, reset):
    """AC_PID::update_all (+ FF): filtered target, filtered error, filtered derivative of the
    error; the integrator may only shrink while ``limit`` (output saturated) is set.

    State columns: filtered target ``i_tgt``, error ``i_err``, derivative ``i_der``, integrator
    ``i_int``. ``reset`` re-seeds the filters from this sample. Returns P + I + D + FF.
    """
    if reset:
        s[i_tgt] = target
        s[i_err] = target - meas
        s[i_der] = 0.0
    else:
        err_last = s[i_err]
        s[i_tgt] += lowpass_alpha_t(dt, fltt_hz) * (target - s[i_tgt])
        s[i_err] += lowpass_alpha_t(dt, flte_hz) * ((s[i_tgt] - meas) - s[i_err])
        s[i_der] += lowpass_alpha_t(dt, fltd_hz) * ((s[i_err] - err_last) / dt - s[i_der])
    err = s[i_err]
    if ki != 0.0:
        integ = s[i_int]
        if not limit or (integ > 0.0 and err < 0.0) or (integ < 0.0 and err > 0.0):
            s[i_int] = clamp_t(integ + err * ki * dt, -imax, imax)
    else:
        s[i_int] = 0.0
    return err * kp + s[i_int] + s[i_der] * kd + s[i_tgt] * kff


@jit
def pid_basic_update(s, i_err, i_der, i_int, target, meas, kp, ki, kd, imax, flte_hz,
                     fltd_hz, dt, limit_neg, limit_pos, reset):
    """AC_PID_Basic::update_all: the integrator is frozen while the output is limited in the
    direction the error would push it."""
    if reset:
        s[i_err] = target - meas
        s[i_der] = 0.0
    else:
        err_last = s[i_err]
        s[i_err] += lowpass_alpha_t(dt, flte_hz) * ((target - meas) - s[i_err])
        s[i_der] += lowpass_alpha_t(dt, fltd_hz) * ((s[i_err] - err_last) / dt - s[i_der])
    err = s[i_err]
    if ki != 0.0:
        if not ((limit_neg and err < 0.0) or (limit_pos and err > 0.0)):
            s[i_int] = clamp_t(s[i_int] + err * ki * dt, -imax, imax)
    else:
        s[i_int] = 0.0
    return err * kp + s[i_int] + s[i_der] * kd


@jit
def pid_2d_update(s, i_err, i_der, i_int, tx, ty, mx, my, kp, ki, kd, kff, imax, flte_hz,
                  fltd_hz, dt, lx, ly, reset):
    """AC_PID_2D::update_all: vector PID; columns ``i_* , i_*+1`` hold x, y. The integrator
    may not grow in length while its increment points along the limit vector (lx, ly), and
    its length is capped at ``imax``."""
    if reset:
        s[i_err] = tx - mx
        s[i_err + 1] = ty - my
        s[i_der] = 0.0
        s[i_der + 1] = 0.0
    else:
        ae = lowpass_alpha_t(dt, flte_hz)
        ad = lowpass_alpha_t(dt, fltd_hz)
        ex_last, ey_last = s[i_err], s[i_err + 1]
        s[i_err] += ae * ((tx - mx) - s[i_err])
        s[i_err + 1] += ae * ((ty - my) - s[i_err + 1])
        s[i_der] += ad * ((s[i_err] - ex_last) / dt - s[i_der])
        s[i_der + 1] += ad * ((s[i_err + 1] - ey_last) / dt - s[i_der + 1])
    ex, ey = s[i_err], s[i_err + 1]
    dix, diy = ex * ki * dt, ey * ki * dt
    ix, iy = s[i_int], s[i_int + 1]
    length_before = math.sqrt(ix * ix + iy * iy)
    ix += dix
    iy += diy
    if dix * lx + diy * ly > 0.0:
        ix, iy, _ = limit_length_t(ix, iy, length_before)
        if length_before == 0.0:
            ix, iy = 0.0, 0.0
    ix, iy, _ = limit_length_t(ix, iy, imax)
    if imax <= 0.0:
        ix, iy = 0.0, 0.0
    s[i_int] = ix
    s[i_int + 1] = iy
    return (ex * kp + ix + s[i_der] * kd + tx * kff,
            ey * kp + iy + s[i_der + 1] * kd + ty * kff)
