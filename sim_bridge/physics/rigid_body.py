"""6-DOF rigid body in NED with a body-FRD quaternion attitude, and its fixed-step integrator.

Equations (PHYSICS.md 4.1), with the body wrench held constant over the step (ZOH):

    ṗ_ned = v_ned
    v̇_ned = R(q) F_frd / m + g e_down
    q̇     = ½ q ⊗ [0, ω_frd]
    J ω̇   = M_frd − ω × (J ω)

Classical RK4 at a fixed step (400 Hz is well inside its stability region: the fastest
rigid-body modes of the closed loop are ≲ 30 rad/s, ω·dt ≈ 0.08), quaternion renormalised
after every step. The gyroscopic term of the rotors is neglected: in a counter-rotating
coaxial pair the rotor angular momenta nearly cancel (PHYSICS.md 4.1).

State row layout (13 floats): ``[pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, p, q, r]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_bridge.physics import _validate
from sim_bridge.physics._jit import jit
from sim_bridge.physics.constants import GRAVITY_M_S2
from sim_bridge.physics.quat import normalize_t, rotate_t

RB_SIZE = 13
"""Length of a rigid-body state row."""


class _RigidBodyFields(NamedTuple):
    mass_kg: float = 20.0
    inertia_diag_kg_m2: np.ndarray = np.array([3.52, 3.31, 3.84])
    gravity_m_s2: float = GRAVITY_M_S2


class RigidBodyParams(_RigidBodyFields):
    """Mass properties.

    Attributes:
        mass_kg: total mass, kg (DESIGN.md: 20 kg).
        inertia_diag_kg_m2: (3,) principal inertia about body x, y, z, kg·m² (DESIGN.md,
            measured: 3.52, 3.31, 3.84). Must satisfy the triangle inequalities.
        gravity_m_s2: g, m/s².
    """

    __slots__ = ()

    def __new__(cls, *args: object, **kwargs: object) -> RigidBodyParams:
        raw = _RigidBodyFields(*args, **kwargs)  # type: ignore[arg-type]
        j = _validate.positive_array("inertia_diag_kg_m2", raw.inertia_diag_kg_m2, (3,))
        jx, jy, jz = (float(v) for v in j)
        if jx + jy < jz or jy + jz < jx or jz + jx < jy:
            raise _validate.ParameterError(
                f"inertia_diag_kg_m2 violates the triangle inequality: {j!r}")
        return super().__new__(
            cls,
            _validate.positive("mass_kg", raw.mass_kg),
            j,
            _validate.positive("gravity_m_s2", raw.gravity_m_s2),
        )


@jit
def _deriv_t(m, jx, jy, jz, g, vn, ve, vd, qw, qx, qy, qz, p, q, r,
             fx, fy, fz, mx, my, mz):
    an, ae, ad = rotate_t(qw, qx, qy, qz, fx / m, fy / m, fz / m)
    dqw = 0.5 * (-qx * p - qy * q - qz * r)
    dqx = 0.5 * (qw * p + qy * r - qz * q)
    dqy = 0.5 * (qw * q - qx * r + qz * p)
    dqz = 0.5 * (qw * r + qx * q - qy * p)
    dp = (mx - (jz - jy) * q * r) / jx
    dq = (my - (jx - jz) * r * p) / jy
    dr = (mz - (jy - jx) * p * q) / jz
    return vn, ve, vd, an, ae, ad + g, dqw, dqx, dqy, dqz, dp, dq, dr


@jit
def rigid_body_rk4_t(B, s, fx, fy, fz, mx, my, mz, dt_s):
    """Advance one rigid-body state row ``s`` (13,) in place by ``dt_s``.

    Args:
        B: RigidBodyParams.
        s: (13,) state row ``[p_ned (m), v_ned (m/s), q_ned_frd, ω_frd (rad/s)]``.
        fx, fy, fz: total non-gravitational force on the body, FRD, N (held over the step).
        mx, my, mz: total moment about the CoM, FRD, N·m (held over the step).
        dt_s: step, s.

    Returns:
        (an, ae, ad): mean kinematic acceleration over the step, NED, m/s² (gravity included,
        i.e. what the velocity did: (v_new − v_old)/dt).
    """
    m = B.mass_kg
    jx = B.inertia_diag_kg_m2[0]
    jy = B.inertia_diag_kg_m2[1]
    jz = B.inertia_diag_kg_m2[2]
    g = B.gravity_m_s2
    pn, pe, pd = s[0], s[1], s[2]
    vn, ve, vd = s[3], s[4], s[5]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    p, q, r = s[10], s[11], s[12]
    # Position does not enter the derivative: stages carry (v, q, ω) only.
    a1 = _deriv_t(m, jx, jy, jz, g, vn, ve, vd, qw, qx, qy, qz, p, q, r, fx, fy, fz, mx, my, mz)
    h = 0.5 * dt_s
    a2 = _deriv_t(m, jx, jy, jz, g, vn + h * a1[3], ve + h * a1[4], vd + h * a1[5],
                  qw + h * a1[6], qx + h * a1[7], qy + h * a1[8], qz + h * a1[9],
                  p + h * a1[10], q + h * a1[11], r + h * a1[12], fx, fy, fz, mx, my, mz)
    a3 = _deriv_t(m, jx, jy, jz, g, vn + h * a2[3], ve + h * a2[4], vd + h * a2[5],
                  qw + h * a2[6], qx + h * a2[7], qy + h * a2[8], qz + h * a2[9],
                  p + h * a2[10], q + h * a2[11], r + h * a2[12], fx, fy, fz, mx, my, mz)
    a4 = _deriv_t(m, jx, jy, jz, g, vn + dt_s * a3[3], ve + dt_s * a3[4], vd + dt_s * a3[5],
                  qw + dt_s * a3[6], qx + dt_s * a3[7], qy + dt_s * a3[8], qz + dt_s * a3[9],
                  p + dt_s * a3[10], q + dt_s * a3[11], r + dt_s * a3[12],
                  fx, fy, fz, mx, my, mz)
    c = dt_s / 6.0
    s[0] = pn + c * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
    s[1] = pe + c * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
    s[2] = pd + c * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
    s[3] = vn + c * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
    s[4] = ve + c * (a1[4] + 2.0 * a2[4] + 2.0 * a3[4] + a4[4])
    s[5] = vd + c * (a1[5] + 2.0 * a2[5] + 2.0 * a3[5] + a4[5])
    s[6] = qw + c * (a1[6] + 2.0 * a2[6] + 2.0 * a3[6] + a4[6])
    s[7] = qx + c * (a1[7] + 2.0 * a2[7] + 2.0 * a3[7] + a4[7])
    s[8] = qy + c * (a1[8] + 2.0 * a2[8] + 2.0 * a3[8] + a4[8])
    s[9] = qz + c * (a1[9] + 2.0 * a2[9] + 2.0 * a3[9] + a4[9])
    s[10] = p + c * (a1[10] + 2.0 * a2[10] + 2.0 * a3[10] + a4[10])
    s[11] = q + c * (a1[11] + 2.0 * a2[11] + 2.0 * a3[11] + a4[11])
    s[12] = r + c * (a1[12] + 2.0 * a2[12] + 2.0 * a3[12] + a4[12])
    qw, qx, qy, qz = normalize_t(s[6], s[7], s[8], s[9])
    s[6] = qw
    s[7] = qx
    s[8] = qy
    s[9] = qz
    inv = 1.0 / dt_s
    return (s[3] - vn) * inv, (s[4] - ve) * inv, (s[5] - vd) * inv
