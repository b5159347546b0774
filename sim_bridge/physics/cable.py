"""Power-line conductors, the drone's landing geometry and cable contact.

Conductors (``CableParams``)
----------------------------
``M`` parallel conductors run along a horizontal span direction ``d = (cos ψ, sin ψ, 0)``
NED, ``ψ = span_yaw_rad`` (0: north–south along NED x). Conductor ``j`` lies in the
vertical plane offset by ``conductor_offsets_m[j]`` along ``n = (−sin ψ, cos ψ, 0)``
(east for ψ = 0) from the span axis through the NED origin. With ``s`` the station along
the span (m from mid-span, towers at ``s = ±span_length_m / 2``) its centre line is the
parabola ``z(s) = −height_m + sag_m (1 − 4 s² / L²)`` (NED z down, ground at z = 0):
``height_m`` at the towers, ``sag_m`` lower at mid-span. Beyond the towers there is no
conductor (contact ignores it, ``conductor_poses_body`` returns NaN there). The cable is
rigid and static: its own compliance under the drone (≈ 4 T / L, a few hundred N/m for a
300 m span) and its motion are not modelled.

Cable pose in the body frame (``cable_in_body_t``, what a perfect LiDAR reports)
---------------------------------------------------------------------------------
The point where the conductor's centre line pierces the body y–z plane through the centre
of mass (body x = 0), in body FRD: ``y_b`` (right), ``z_b`` (down), m; and ``yaw_b``, the
angle of the conductor's tangent there projected onto the body x–y plane, measured from
body +x towards body +y (clockwise seen from above, the FRD yaw sense), rad. A line has
no direction, so ``yaw_b`` is wrapped to (−π/2, π/2]. A drone whose nose is yawed by
+ε from a north–south conductor sees ``yaw_b = −ε``: yawing by ``yaw_b`` aligns it. The
plane/parabola intersection is solved in closed form (the root nearest the drone). When
the body y–z plane contains the conductor's direction (``|yaw_b| = π/2``) there is no
intersection and every output is NaN; close to it ``y_b`` grows as ``1 / cos yaw_b``.

Drone geometry (``DroneGeometry``) — cross-section in the body y–z plane
------------------------------------------------------------------------
Seen from behind (looking along +x: body y to the right, body z down the page), metres
from the centre of mass::

     z = cage_top_z      ┌───────────────────────────────────────────┐
                         │                  cage                     │
                         │                    + CoM (y = 0, z = 0)   │
     z = cage_bottom_z   └─────────────┬──┬───────────┬──┬───────────┘
                                       │L │  legs     │L │
                                       │E │  zone     │E │
                                       │G │           │G │
     z = legs_bottom_z                 └──┘           └──┘
                                       ←t→←── 2 w ──→←t→
                         ←────────── 2 × cage_half_width ─────────────→

``w = legs_zone_half_width_m``: the legs zone is the open slot ``|y| < w`` between
``cage_bottom_z_m`` (its top, where a landed drone sits on the cable) and
``legs_bottom_z_m`` (its open mouth); the struts ("legs") fill ``w ≤ |y| ≤ w + t`` over
the same z range, ``t = leg_thickness_m``. The cross-section is extruded along body x;
contact is evaluated in ``N_CONTACT_STATIONS = 3`` planes ``x = −a, 0, +a``
(``a = legs_half_length_m``), which gives the seated drone a line contact: pitch and yaw
are restrained by the cable; roll about the cable is not, the struts only stop the drone
sliding sideways off it.

Contact (``contact_t``)
-----------------------
In each station plane the conductor is a circle of radius ``radius_m`` about its pierce
point, tested against three boxes: the cage and the two struts. The part code of a
station is LEGS_ZONE when the circle's centre is inside the slot column
(``|y| < w``, ``cage_top_z ≤ z ≤ legs_bottom_z``, touching or not), otherwise LEG when
it overlaps a strut, otherwise CAGE when it overlaps the cage, otherwise NONE; the
reported part is the highest code over stations and conductors (CAGE > LEG >
LEGS_ZONE: a cable only partly in the slot counts as hitting what it hits), and
``conductor`` is the index of the conductor giving it (−1 for NONE). A cable that grazes
a strut's lower corner on its way into the slot therefore reports LEG first.

Each overlap gives a Kelvin–Voigt normal force ``F_n = max(0, k δ + c δ̇)`` (no
adhesion) along the box's outward normal, with penetration δ and its rate from the
material velocity of the contact point, plus friction opposing the tangential slip
velocity ``v_t``: ``|F_t| = min(μ F_n, c |v_t|)`` (viscous below the Coulomb limit, so it
stays stable at the physics step). ``k`` and ``c`` are split equally over the stations,
so the totals are the ``CableParams`` values for a cable lying along the slot (a cable
touching at one station only, e.g. crossing at a large yaw, meets k/3). The wrench is
returned in body FRD about the centre of mass. The cross-section treats the cable as
perpendicular to the station planes (exact for ``yaw_b = 0``; the ellipse widening
1/cos yaw_b is ignored, fine for |yaw_b| ≲ 0.3 rad; beyond ~60° the pierce points leave
the cage and contact is missed).

Stability at the vehicle's explicit step (dt = 1/400 s, wrench held over the step):
defaults k = 4e4 N/m, c = 1789 N·s/m (critical for 20 kg) give ω·dt = √(k/m)·dt = 0.11
for the vertical seat and ≈ 0.18 in the stiffest mode (the cable on a strut tip,
0.55 m below the CoM, effective mass 1/(1/m + z²/I_xx) ≈ 7.4 kg, ζ ≈ 1.65). For a
spring-damper held over the step, x ← x + v dt + F dt²/2m, v ← v + F dt/m, the step is
stable up to ω·dt ≈ 1.0 at ζ = 1 and ≈ 0.6 at ζ = 1.65, so the margin is > 3; without
damping it gains energy at any step (|λ|² = 1 + (ω dt)²/2), hence damping must stay
well above ζ = ω·dt / 4. Static seat penetration is m g / k = 4.9 mm < radius_m.
``contact_omega_dt`` computes ω·dt for other choices.

Passive equilibrium: seated with the CoM above the cable, the drone is an inverted
pendulum in roll about the conductor (no cross-section contact resists rotation about
the cable itself); it stays upright while the flight controller holds attitude, as after
an armed touchdown. Disarmed and left alone it tips over about the cable.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from enum import IntEnum
from typing import Any, NamedTuple

import numpy as np

from sim_bridge.physics import _validate
from sim_bridge.physics._jit import PARALLEL_MIN_BATCH, batch_drivers, jit
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.quat import rotate_inv_t, rotate_t

N_CONTACT_STATIONS = 3
"""Cross-section planes along body x where contact is evaluated (x = −a, 0, +a)."""


class ContactPart(IntEnum):
    """Which part of the drone touches a conductor (codes returned by ``contact_t``)."""

    NONE = 0
    LEGS_ZONE = 1
    """The conductor is inside the slot between the legs (touching its top/walls or not)."""
    LEG = 2
    """A strut (outside face, lower end, or its corner on the way into the slot)."""
    CAGE = 3
    """The body/cage box, outside the slot."""


# ---- parameters ---------------------------------------------------------------------------


def _readonly_int_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    try:
        raw = np.asarray(value)
        arr = raw.astype(np.int64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of integers, got {value!r}") from exc
    if arr.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {arr.shape}")
    if raw.dtype.kind not in "iu" and not (raw.dtype.kind == "f" and np.array_equal(raw, arr)):
        raise ParameterError(f"{name} must hold integers, got {value!r}")
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


class _CableParamsFields(NamedTuple):
    conductor_offsets_m: np.ndarray = (0.0,)  # type: ignore[assignment]
    conductor_ids: np.ndarray = (0,)  # type: ignore[assignment]
    span_yaw_rad: float = 0.0
    height_m: float = 20.0
    sag_m: float = 0.0
    span_length_m: float = 300.0
    radius_m: float = 0.015
    contact_stiffness_n_m: float = 4.0e4
    contact_damping_n_s_m: float = 1789.0
    friction_coefficient: float = 0.4


class CableParams(_CableParamsFields):
    """Parallel conductors of one span and their contact properties.

    Fields (module docstring for the geometry):

    * ``conductor_offsets_m`` — (M,) lateral offset of each conductor from the span axis
      through the NED origin, along ``(−sin ψ, cos ψ, 0)``, m; M ≥ 1. Default ``[0.0]``.
    * ``conductor_ids`` — (M,) distinct integer ids, the ``id`` of the MQTT cable-pose
      message (DESIGN.md). Default ``[0]``.
    * ``span_yaw_rad`` — direction of the span from north, clockwise, rad. Default 0.
    * ``height_m`` — conductor height above ground at the towers, m, > 0. Default 20.
    * ``sag_m`` — mid-span sag below the towers' height, m, in [0, height_m). Default 0.
    * ``span_length_m`` — tower-to-tower distance, centred on the NED origin, m, > 0.
      Default 300.
    * ``radius_m`` — conductor radius, m, > 0. Default 0.015 (a 30 mm ACSR conductor).
    * ``contact_stiffness_n_m`` — total normal contact stiffness k, N/m, > 0. Default
      4e4: ω = 44.7 rad/s on 20 kg, ω·dt = 0.11 at 400 Hz, 4.9 mm static seat
      penetration (estimate: stiff enough to seat, soft enough for the explicit step).
    * ``contact_damping_n_s_m`` — total normal contact damping c, N·s/m, > 0 (the
      explicit step needs ζ ≳ ω·dt/4, module docstring); also the viscous slope of
      friction below the Coulomb limit. Default 1789 = 2 √(k · 20 kg) (critical for the
      vehicle's mass: a landing does not bounce).
    * ``friction_coefficient`` — Coulomb coefficient μ between the conductor and the
      drone, ≥ 0. Default 0.4 (estimate, aluminium strands on a composite pad).
    """

    __slots__ = ()

    def __new__(cls, *args: Any, **kwargs: Any) -> CableParams:
        self = super().__new__(cls, *args, **kwargs)
        offsets = _validate.finite_array("conductor_offsets_m", self.conductor_offsets_m)
        if offsets.ndim != 1 or offsets.size < 1:
            raise ParameterError(
                f"conductor_offsets_m must be a non-empty 1-D array, got shape {offsets.shape}")
        offsets = np.ascontiguousarray(offsets)
        offsets.setflags(write=False)
        ids = _readonly_int_array("conductor_ids", self.conductor_ids, offsets.shape)
        if np.unique(ids).size != ids.size:
            raise ParameterError(f"conductor_ids must be distinct, got {ids!r}")
        height = _validate.positive("height_m", self.height_m)
        sag = _validate.non_negative("sag_m", self.sag_m)
        if sag >= height:
            raise ParameterError(f"sag_m ({sag}) must be below height_m ({height})")
        return super().__new__(
            cls,
            offsets,
            ids,
            _validate.finite("span_yaw_rad", self.span_yaw_rad),
            height,
            sag,
            _validate.positive("span_length_m", self.span_length_m),
            _validate.positive("radius_m", self.radius_m),
            _validate.positive("contact_stiffness_n_m", self.contact_stiffness_n_m),
            _validate.positive("contact_damping_n_s_m", self.contact_damping_n_s_m),
            _validate.non_negative("friction_coefficient", self.friction_coefficient),
        )

    # so that _replace validates too; mypy's synthesized NamedTuple._make admits no override
    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> CableParams:  # type: ignore[override]
        return cls(*iterable)


class _DroneGeometryFields(NamedTuple):
    cage_half_width_m: float = 0.75
    cage_top_z_m: float = -0.35
    cage_bottom_z_m: float = 0.20
    legs_zone_half_width_m: float = 0.20
    legs_bottom_z_m: float = 0.55
    leg_thickness_m: float = 0.03
    legs_half_length_m: float = 0.30
    latch_roll_stiffness_nm_rad: float = 400.0
    latch_roll_damping_nms_rad: float = 75.0


class DroneGeometry(_DroneGeometryFields):
    """Landing geometry of the drone, body FRD, metres from the centre of mass.

    Fields (module docstring has the drawing; all estimates for the 20 kg X8 until CAD):

    * ``cage_half_width_m`` — the cage box spans ``|y| ≤`` this, > 0. Default 0.75.
    * ``cage_top_z_m`` — top of the cage (z up is negative), m. Default −0.35.
    * ``cage_bottom_z_m`` — bottom of the cage = top of the legs zone, where the seated
      drone rests on the cable, m; > ``cage_top_z_m``. Default 0.20.
    * ``legs_zone_half_width_m`` — half the clear width w of the slot between the struts,
      m, > 0. Default 0.20.
    * ``legs_bottom_z_m`` — lower end of the struts (mouth of the slot), m;
      > ``cage_bottom_z_m``. Default 0.55.
    * ``leg_thickness_m`` — strut thickness t (across y), m, > 0; ``w + t`` must not
      exceed ``cage_half_width_m``. Default 0.03.
    * ``legs_half_length_m`` — half length a of the struts along body x; contact stations
      at x = −a, 0, +a, m, > 0. Default 0.30.
    * ``latch_roll_stiffness_nm_rad`` — roll stiffness of the legs' latch once the drone
      is seated (cable touching the top of the slot), N·m/rad, >= 0. Seated on a round
      conductor with its CoM 0.2 m above it the drone is an inverted pendulum (m g h ≈
      42 N·m/rad of destabilising stiffness): without a latch it can only stay up while the
      flight controller holds attitude. Default 400 (net restoring ≈ 360 N·m/rad); 0 turns
      the latch off.
    * ``latch_roll_damping_nms_rad`` — its damping, N·m·s/rad, >= 0. Default 75 (ζ ≈ 1 with
      the 3.52 kg·m² roll inertia).
    """

    __slots__ = ()

    def __new__(cls, *args: float, **kwargs: float) -> DroneGeometry:
        self = super().__new__(cls, *args, **kwargs)
        half_width = _validate.positive("cage_half_width_m", self.cage_half_width_m)
        top = _validate.finite("cage_top_z_m", self.cage_top_z_m)
        bottom = _validate.finite("cage_bottom_z_m", self.cage_bottom_z_m)
        w = _validate.positive("legs_zone_half_width_m", self.legs_zone_half_width_m)
        legs_bottom = _validate.finite("legs_bottom_z_m", self.legs_bottom_z_m)
        t = _validate.positive("leg_thickness_m", self.leg_thickness_m)
        a = _validate.positive("legs_half_length_m", self.legs_half_length_m)
        k_latch = _validate.non_negative("latch_roll_stiffness_nm_rad",
                                         self.latch_roll_stiffness_nm_rad)
        c_latch = _validate.non_negative("latch_roll_damping_nms_rad",
                                         self.latch_roll_damping_nms_rad)
        if not top < bottom:
            raise ParameterError(f"cage_top_z_m ({top}) must be above (<) cage_bottom_z_m "
                                 f"({bottom})")
        if not bottom < legs_bottom:
            raise ParameterError(f"legs_bottom_z_m ({legs_bottom}) must be below (>) "
                                 f"cage_bottom_z_m ({bottom})")
        if w + t > half_width:
            raise ParameterError(f"legs_zone_half_width_m + leg_thickness_m ({w + t}) must not "
                                 f"exceed cage_half_width_m ({half_width})")
        return super().__new__(cls, half_width, top, bottom, w, legs_bottom, t, a, k_latch,
                               c_latch)

    # so that _replace validates too; mypy's synthesized NamedTuple._make admits no override
    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> DroneGeometry:  # type: ignore[override]
        return cls(*iterable)


def contact_omega_dt(cable: CableParams, mass_kg: float = 20.0, dt_s: float = 1.0 / 400.0
                     ) -> float:
    """ω·dt of the seated drone's vertical contact mode, ω = √(k / m) (keep ≲ 0.2)."""
    m = _validate.positive("mass_kg", mass_kg)
    dt = _validate.time_step("dt_s", dt_s)
    return math.sqrt(cable.contact_stiffness_n_m / m) * dt


# ---- kernels ------------------------------------------------------------------------------


@jit
def _pierce_t(C, j, px, py, pz, qw, qx, qy, qz, x_plane, cpsi, spsi):
    """Conductor j through the body plane x_b = x_plane: (y_b, z_b, yaw_b, s_along);
    ``cpsi``, ``spsi`` = cos, sin of the span yaw."""
    nan = math.nan
    bxx, bxy, bxz = rotate_t(qw, qx, qy, qz, 1.0, 0.0, 0.0)
    off = C.conductor_offsets_m[j]
    half = 0.5 * C.span_length_m
    kappa = C.sag_m / (half * half)  # z(s) = −h + sag − κ s²
    z_mid = -C.height_m + C.sag_m
    # (c(s) − p) · b_x = x_plane  →  a s² + b s + c0 = 0
    a = -kappa * bxz
    b = cpsi * bxx + spsi * bxy
    c0 = (off * (-spsi * bxx + cpsi * bxy) + z_mid * bxz
          - (px * bxx + py * bxy + pz * bxz) - x_plane)
    disc = b * b - 4.0 * a * c0
    if not disc >= 0.0:
        return nan, nan, nan, nan
    den = b + math.copysign(math.sqrt(disc), b)
    if not abs(den) > 1e-12:
        return nan, nan, nan, nan
    s = -2.0 * c0 / den  # the root nearest the drone (stable form of the quadratic)
    rx = -off * spsi + s * cpsi - px
    ry = off * cpsi + s * spsi - py
    rz = z_mid - kappa * s * s - pz
    _, yb, zb = rotate_inv_t(qw, qx, qy, qz, rx, ry, rz)
    tx, ty, _ = rotate_inv_t(qw, qx, qy, qz, cpsi, spsi, -2.0 * kappa * s)
    yaw = math.atan2(ty, tx)
    if yaw > 0.5 * math.pi:
        yaw -= math.pi
    elif yaw <= -0.5 * math.pi:
        yaw += math.pi
    return yb, zb, yaw, s


@jit
def cable_in_body_t(C, j, px, py, pz, qw, qx, qy, qz):
    """Pose of conductor j relative to the drone, body FRD (module docstring).

    Returns ``(y_b_m, z_b_m, yaw_b_rad, x_along_m)``: the pierce point of the body y–z
    plane through the CoM, the conductor's yaw from body x wrapped to (−π/2, π/2], and
    ``x_along_m``, that point's station along the span from mid-span (beyond
    ±span_length_m/2 the conductor does not exist). NaN when undefined or on NaN input.
    """
    return _pierce_t(C, j, px, py, pz, qw, qx, qy, qz, 0.0, math.cos(C.span_yaw_rad),
                     math.sin(C.span_yaw_rad))


@jit
def _box_t(yc, zc, rad, y0, y1, z0, z1):
    """Circle vs box [y0, y1]×[z0, z1]: (depth, n_y, n_z, p_y, p_z); depth ≤ 0: apart.

    n is the box's outward normal towards the circle, p the contact point on the box.
    """
    py = min(max(yc, y0), y1)
    pz = min(max(zc, z0), z1)
    dy = yc - py
    dz = zc - pz
    d = math.sqrt(dy * dy + dz * dz)
    if d > 0.0:
        return rad - d, dy / d, dz / d, py, pz
    # centre inside: push out through the nearest face
    m = yc - y0
    ny, nz, py, pz = -1.0, 0.0, y0, zc
    if y1 - yc < m:
        m = y1 - yc
        ny, nz, py, pz = 1.0, 0.0, y1, zc
    if zc - z0 < m:
        m = zc - z0
        ny, nz, py, pz = 0.0, -1.0, yc, z0
    if z1 - zc < m:
        m = z1 - zc
        ny, nz, py, pz = 0.0, 1.0, yc, z1
    return rad + m, ny, nz, py, pz


@jit
def contact_constants_t(C, G):
    """What ``contact_core_t`` needs of the parameters alone (a batch computes it once):
    cos and sin of the span yaw, the squared reach (every point of the cage and legs lies
    within ``reach`` of the CoM, plus the conductor radius) and the conductors' z range."""
    a = G.legs_half_length_m
    wmax = max(G.cage_half_width_m, G.legs_zone_half_width_m + G.leg_thickness_m)
    zmax = max(abs(G.cage_top_z_m), abs(G.legs_bottom_z_m))
    reach = math.sqrt(a * a + wmax * wmax + zmax * zmax) + C.radius_m
    z_lo = min(-C.height_m, -C.height_m + C.sag_m)
    z_hi = max(-C.height_m, -C.height_m + C.sag_m)
    return math.cos(C.span_yaw_rad), math.sin(C.span_yaw_rad), reach * reach, z_lo, z_hi


@jit
def contact_t(C, G, px, py, pz, qw, qx, qy, qz, vn, ve, vd, p, q, r):
    """Current contact between the drone and the conductors.

    Inputs: position NED (m), q_ned_frd, velocity NED (m/s), body rates FRD (rad/s).
    Returns ``(part, conductor, fx, fy, fz, mx, my, mz)``: the ``ContactPart`` code, the
    index of the conductor giving it (−1 for NONE), and the contact wrench on the drone
    in body FRD (N, N·m about the CoM). NaN input: part NONE, conductor −1, NaN wrench.
    """
    cpsi, spsi, reach2, z_lo, z_hi = contact_constants_t(C, G)
    return contact_core_t(C, G, cpsi, spsi, reach2, z_lo, z_hi, px, py, pz, qw, qx, qy, qz,
                          vn, ve, vd, p, q, r)


@jit
def contact_core_t(C, G, cpsi, spsi, reach2, z_lo, z_hi, px, py, pz, qw, qx, qy, qz,
                   vn, ve, vd, p, q, r):
    """``contact_t`` with ``contact_constants_t(C, G)`` passed in."""
    nan = math.nan
    total = px + py + pz + qw + qx + qy + qz + vn + ve + vd + p + q + r
    if not math.isfinite(total):
        return 0, -1, nan, nan, nan, nan, nan, nan
    vbx, vby, vbz = rotate_inv_t(qw, qx, qy, qz, vn, ve, vd)
    ks = C.contact_stiffness_n_m / N_CONTACT_STATIONS
    cs = C.contact_damping_n_s_m / N_CONTACT_STATIONS
    mu = C.friction_coefficient
    rad = C.radius_m
    half_span = 0.5 * C.span_length_m
    wy = G.legs_zone_half_width_m
    wt = wy + G.leg_thickness_m
    cw = G.cage_half_width_m
    zt = G.cage_top_z_m
    zb = G.cage_bottom_z_m
    zl = G.legs_bottom_z_m
    part = 0
    cond = -1
    seated = False
    fx = fy = fz = mx = my = mz = 0.0
    # Broad phase: every point of the cage and legs lies within ``reach`` of the CoM, and
    # conductor j lies at lateral offset ``off`` with z in [−h, −h + sag]; a conductor
    # farther than reach (radius included) cannot touch (skipping it changes no number).
    lateral = -spsi * px + cpsi * py
    dv = max(z_lo - pz, pz - z_hi, 0.0)
    for j in range(C.conductor_offsets_m.shape[0]):
        dh = lateral - C.conductor_offsets_m[j]
        if dh * dh + dv * dv > reach2:
            continue
        for k in range(N_CONTACT_STATIONS):
            xk = (k - 1) * G.legs_half_length_m
            yc, zc, _, s = _pierce_t(C, j, px, py, pz, qw, qx, qy, qz, xk, cpsi, spsi)
            if not abs(s) <= half_span:
                continue
            if abs(yc) > cw + rad or zc < zt - rad or zc > zl + rad:
                continue
            code = 1 if (abs(yc) < wy and zt <= zc <= zl) else 0
            for box in range(3):
                if box == 0:
                    d, ny, nz, cy, cz = _box_t(yc, zc, rad, -cw, cw, zt, zb)
                elif box == 1:
                    d, ny, nz, cy, cz = _box_t(yc, zc, rad, wy, wt, zb, zl)
                else:
                    d, ny, nz, cy, cz = _box_t(yc, zc, rad, -wt, -wy, zb, zl)
                if not d > 0.0:
                    continue
                if code != 1:
                    code = max(code, 3 if box == 0 else 2)
                elif box == 0:
                    seated = True  # the cable, inside the slot, presses on its top
                # material velocity of the contact point (xk, cy, cz)
                ux = vbx + (q * cz - r * cy)
                uy = vby + (r * xk - p * cz)
                uz = vbz + (p * cy - q * xk)
                vnorm = uy * ny + uz * nz  # penetration rate
                fn = ks * d + cs * vnorm
                if not fn > 0.0:
                    continue
                tx = ux
                ty = uy - vnorm * ny
                tz = uz - vnorm * nz
                vt = math.sqrt(tx * tx + ty * ty + tz * tz)
                gx = gy = gz = 0.0
                if vt > 1e-12:
                    ft = min(mu * fn, cs * vt) / vt
                    gx, gy, gz = -ft * tx, -ft * ty, -ft * tz
                gy -= fn * ny
                gz -= fn * nz
                fx += gx
                fy += gy
                fz += gz
                mx += cy * gz - cz * gy
                my += cz * gx - xk * gz
                mz += xk * gy - cy * gx
            if code > part:
                part = code
                cond = j
    if seated and part == 1:
        # the legs' latch: roll about body x (≈ the conductor) back to upright
        gy, gz = rotate_inv_t(qw, qx, qy, qz, 0.0, 0.0, 1.0)[1:]
        roll = math.atan2(gy, gz)
        mx -= G.latch_roll_stiffness_nm_rad * roll + G.latch_roll_damping_nms_rad * p
    return part, cond, fx, fy, fz, mx, my, mz


# ---- batch drivers ------------------------------------------------------------------------


def _poses_driver(lo, hi, C, pos, quat, out):
    for i in range(lo, hi):
        half = 0.5 * C.span_length_m
        for j in range(C.conductor_offsets_m.shape[0]):
            y, z, yaw, s = cable_in_body_t(C, j, pos[i, 0], pos[i, 1], pos[i, 2],
                                           quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
            if not abs(s) <= half:
                y = z = yaw = math.nan
            out[i, j, 0] = y
            out[i, j, 1] = z
            out[i, j, 2] = yaw


_poses_serial, _poses_parallel = batch_drivers(_poses_driver)


def _contact_driver(lo, hi, C, G, pos, quat, vel, rate, part, cond, wrench):
    cpsi, spsi, reach2, z_lo, z_hi = contact_constants_t(C, G)   # once, not per row
    for i in range(lo, hi):
        part[i], cond[i], fx, fy, fz, mx, my, mz = contact_core_t(
            C, G, cpsi, spsi, reach2, z_lo, z_hi, pos[i, 0], pos[i, 1], pos[i, 2],
            quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], vel[i, 0], vel[i, 1], vel[i, 2],
            rate[i, 0], rate[i, 1], rate[i, 2])
        wrench[i, 0] = fx
        wrench[i, 1] = fy
        wrench[i, 2] = fz
        wrench[i, 3] = mx
        wrench[i, 4] = my
        wrench[i, 5] = mz


_contact_serial, _contact_parallel = batch_drivers(_contact_driver)


def _rows(name: str, value: np.ndarray, width: int) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}), got {np.shape(value)}")
    return arr


def conductor_poses_body(cable: CableParams, pos_ned_m: np.ndarray, q_ned_frd: np.ndarray,
                         parallel: bool | None = None) -> np.ndarray:
    """Perfect-sensor conductor poses: (N, 3), (N, 4) → (N, M, 3) of (y_m, z_m, yaw_rad).

    Body FRD as ``cable_in_body_t``; NaN where a conductor has no pierce point within the
    span. ``parallel=None`` threads the batch from ``PARALLEL_MIN_BATCH`` trajectories.
    """
    pos = _rows("pos_ned_m", pos_ned_m, 3)
    quat = _rows("q_ned_frd", q_ned_frd, 4)
    if pos.shape[0] != quat.shape[0]:
        raise ValueError(f"batch sizes differ: {pos.shape[0]} positions, {quat.shape[0]} "
                         "attitudes")
    out = np.empty((pos.shape[0], cable.conductor_offsets_m.shape[0], 3))
    use_parallel = pos.shape[0] >= PARALLEL_MIN_BATCH if parallel is None else parallel
    (_poses_parallel if use_parallel else _poses_serial)(pos.shape[0], cable, pos, quat, out)
    return out


def contact_batch(cable: CableParams, geometry: DroneGeometry, pos_ned_m: np.ndarray,
                  q_ned_frd: np.ndarray, vel_ned_m_s: np.ndarray, rate_frd_rad_s: np.ndarray,
                  parallel: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``contact_t`` over a batch: (N, 3), (N, 4), (N, 3), (N, 3) → part (N,) int64,
    conductor (N,) int64, wrench_frd (N, 6) = (fx, fy, fz, mx, my, mz) in N and N·m."""
    pos = _rows("pos_ned_m", pos_ned_m, 3)
    quat = _rows("q_ned_frd", q_ned_frd, 4)
    vel = _rows("vel_ned_m_s", vel_ned_m_s, 3)
    rate = _rows("rate_frd_rad_s", rate_frd_rad_s, 3)
    n = pos.shape[0]
    if not quat.shape[0] == vel.shape[0] == rate.shape[0] == n:
        raise ValueError("pos, q, vel and rate must share the batch size")
    part = np.empty(n, dtype=np.int64)
    cond = np.empty(n, dtype=np.int64)
    wrench = np.empty((n, 6))
    use_parallel = n >= PARALLEL_MIN_BATCH if parallel is None else parallel
    (_contact_parallel if use_parallel else _contact_serial)(
        n, cable, geometry, pos, quat, vel, rate, part, cond, wrench)
    return part, cond, wrench
