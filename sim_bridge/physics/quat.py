"""Quaternion and rotation helpers.

Convention (everywhere in linelander): Hamilton quaternion, scalar first ``[w, x, y, z]``
as MAVLink, ``q_ned_frd`` maps body FRD vectors to NED: ``v_ned = R(q) v_frd``. Euler
angles are ZYX (yaw, then pitch, then roll), radians. SciPy's ``Rotation`` is scalar-last:
convert at that boundary only.

The ``*_t`` functions are numba kernels on scalars returning tuples (no allocation, inlined
into the batch drivers); the ``*_batch`` functions are numpy wrappers over (N, 4) arrays for
Python-level code and tests.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.physics._jit import jit


@jit
def quat_mul_t(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a ⊗ b; returns (w, x, y, z)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@jit
def rotate_t(qw, qx, qy, qz, vx, vy, vz):
    """R(q) v: body FRD vector to NED for q = q_ned_frd."""
    # v' = v + 2 w (u × v) + 2 u × (u × v), u = (x, y, z)
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (
        vx + qw * tx + (qy * tz - qz * ty),
        vy + qw * ty + (qz * tx - qx * tz),
        vz + qw * tz + (qx * ty - qy * tx),
    )


@jit
def rotate_inv_t(qw, qx, qy, qz, vx, vy, vz):
    """R(q)ᵀ v: NED vector to body FRD for q = q_ned_frd."""
    return rotate_t(qw, -qx, -qy, -qz, vx, vy, vz)


@jit
def normalize_t(qw, qx, qy, qz):
    """Unit quaternion with w >= 0 (shortest-path representative); identity if degenerate."""
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not n > 1e-12:
        return 1.0, 0.0, 0.0, 0.0
    if qw < 0.0:
        n = -n
    return qw / n, qx / n, qy / n, qz / n


@jit
def from_rotvec_t(rx, ry, rz):
    """Exponential map: rotation vector (rad) to quaternion; series for small angles."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-12:
        s = 0.5 - a2 / 48.0
        return 1.0 - a2 / 8.0, rx * s, ry * s, rz * s
    a = math.sqrt(a2)
    s = math.sin(0.5 * a) / a
    return math.cos(0.5 * a), rx * s, ry * s, rz * s


@jit
def to_rotvec_t(qw, qx, qy, qz):
    """Logarithm map (shortest path): quaternion to rotation vector (rad)."""
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    s = math.sqrt(qx * qx + qy * qy + qz * qz)
    if s < 1e-9:
        return 2.0 * qx, 2.0 * qy, 2.0 * qz
    a = 2.0 * math.atan2(s, qw)
    k = a / s
    return qx * k, qy * k, qz * k


@jit
def to_euler_t(qw, qx, qy, qz):
    """ZYX Euler angles (roll, pitch, yaw), rad, of q_ned_frd."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sp = 2.0 * (qw * qy - qz * qx)
    sp = min(1.0, max(-1.0, sp))
    pitch = math.asin(sp)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@jit
def from_euler_t(roll, pitch, yaw):
    """q_ned_frd from ZYX Euler angles (rad)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@jit
def wrap_pi_t(a):
    """Wrap an angle to [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ---- numpy batch wrappers (Python-level use, tests) -------------------------------------


def euler_from_quat_batch(q_ned_frd: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions → (N, 3) roll, pitch, yaw (rad)."""
    q = np.asarray(q_ned_frd, dtype=np.float64).reshape(-1, 4)
    out = np.empty((q.shape[0], 3))
    for i in range(q.shape[0]):
        out[i] = to_euler_t(q[i, 0], q[i, 1], q[i, 2], q[i, 3])
    return out


def quat_from_euler_batch(roll_rad: np.ndarray, pitch_rad: np.ndarray, yaw_rad: np.ndarray
                          ) -> np.ndarray:
    """Broadcast ZYX Euler angles (rad) → (N, 4) q_ned_frd."""
    r, p, y = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=np.float64))
                                    for a in (roll_rad, pitch_rad, yaw_rad)))
    out = np.empty((r.size, 4))
    for i, (ri, pi, yi) in enumerate(zip(r.ravel(), p.ravel(), y.ravel(), strict=True)):
        out[i] = from_euler_t(ri, pi, yi)
    return out


def rotate_batch(q_ned_frd: np.ndarray, v_frd: np.ndarray) -> np.ndarray:
    """(N, 4), (N, 3) → R(q) v, (N, 3)."""
    q = np.asarray(q_ned_frd, dtype=np.float64).reshape(-1, 4)
    v = np.asarray(v_frd, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(v)
    for i in range(v.shape[0]):
        out[i] = rotate_t(q[i, 0], q[i, 1], q[i, 2], q[i, 3], v[i, 0], v[i, 1], v[i, 2])
    return out
