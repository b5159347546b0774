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
def _deriv_t(m, jx, jy, jz, g, vn, ve, vd, qw, qx, qy, qz, p, q, r,  # noqa: PLR0913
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
    x0 = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12])
    k1 = _deriv_t(m, jx, jy, jz, g, x0[3], x0[4], x0[5], x0[6], x0[7], x0[8], x0[9],
                  x0[10], x0[11], x0[12], fx, fy, fz, mx, my, mz)
    h = 0.5 * dt_s
    x1 = [x0[i] + h * k1[i] for i in range(13)]
    k2 = _deriv_t(m, jx, jy, jz, g, x1[3], x1[4], x1[5], x1[6], x1[7], x1[8], x1[9],
                  x1[10], x1[11], x1[12], fx, fy, fz, mx, my, mz)
    x2 = [x0[i] + h * k2[i] for i in range(13)]
    k3 = _deriv_t(m, jx, jy, jz, g, x2[3], x2[4], x2[5], x2[6], x2[7], x2[8], x2[9],
                  x2[10], x2[11], x2[12], fx, fy, fz, mx, my, mz)
    x3 = [x0[i] + dt_s * k3[i] for i in range(13)]
    k4 = _deriv_t(m, jx, jy, jz, g, x3[3], x3[4], x3[5], x3[6], x3[7], x3[8], x3[9],
                  x3[10], x3[11], x3[12], fx, fy, fz, mx, my, mz)
    c = dt_s / 6.0
    for i in range(13):
        s[i] = x0[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    qw, qx, qy, qz = normalize_t(s[6], s[7], s[8], s[9])
    s[6] = qw
    s[7] = qx
    s[8] = qy
    s[9] = qz
    inv = 1.0 / dt_s
    return (s[3] - x0[3]) * inv, (s[4] - x0[4]) * inv, (s[5] - x0[5]) * inv
