"""Structural (parasitic) drag of the airframe, applied at a centre of drag above the CoM.

Per body axis an equivalent flat plate (C_D = 1) of area S_j (DESIGN.md: 0.512 m² in each
axis): ``F_j = −½ ρ S_j |v_j| v_j`` with ``v`` the body's velocity relative to the air in
FRD. The force acts at ``r_cd`` (FRD, default 0.15 m above the CoM, PHYSICS.md 2.7), so a
crosswind rolls the vehicle downwind: ``M = r_cd × F``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_bridge.physics import _validate
from sim_bridge.physics._jit import jit
from sim_bridge.physics.constants import AIR_DENSITY_KG_M3
from sim_bridge.physics.errors import ParameterError


class _DragFields(NamedTuple):
    flat_plate_area_frd_m2: np.ndarray = np.array([0.512, 0.512, 0.512])
    centre_of_drag_frd_m: np.ndarray = np.array([0.0, 0.0, -0.15])
    air_density_kg_m3: float = AIR_DENSITY_KG_M3


class DragParams(_DragFields):
    """Structural drag parameters.

    Attributes:
        flat_plate_area_frd_m2: (3,) equivalent flat-plate area C_D·A per body axis, m²
            (DESIGN.md: 0.512 m² each, C_D = 1).
        centre_of_drag_frd_m: (3,) point of application in body FRD relative to the CoM, m
            (z < 0 is above; PHYSICS.md 2.7 estimate h_cd = 0.1–0.2 m, default 0.15 m).
        air_density_kg_m3: ρ, kg/m³ (ISA sea level).
    """

    __slots__ = ()

    def __new__(cls, *args: object, **kwargs: object) -> DragParams:
        raw = _DragFields(*args, **kwargs)  # type: ignore[arg-type]
        area = _validate.finite_array("flat_plate_area_frd_m2", raw.flat_plate_area_frd_m2, (3,))
        if np.any(area < 0.0):
            raise ParameterError(
                f"flat_plate_area_frd_m2 must be >= 0, got {area!r}")
        return super().__new__(
            cls,
            area,
            _validate.finite_array("centre_of_drag_frd_m", raw.centre_of_drag_frd_m, (3,)),
            _validate.positive("air_density_kg_m3", raw.air_density_kg_m3),
        )


@jit
def body_drag_t(D, vax, vay, vaz):
    """Drag wrench on the body, FRD, about the CoM.

    Args:
        D: DragParams.
        vax, vay, vaz: velocity of the body relative to the air, FRD, m/s.

    Returns:
        (fx, fy, fz, mx, my, mz): force in N and moment about the CoM in N·m, body FRD.
    """
    k = 0.5 * D.air_density_kg_m3
    fx = -k * D.flat_plate_area_frd_m2[0] * abs(vax) * vax
    fy = -k * D.flat_plate_area_frd_m2[1] * abs(vay) * vay
    fz = -k * D.flat_plate_area_frd_m2[2] * abs(vaz) * vaz
    rx = D.centre_of_drag_frd_m[0]
    ry = D.centre_of_drag_frd_m[1]
    rz = D.centre_of_drag_frd_m[2]
    return fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx
