"""A flight battery for the fake FCU's telemetry: 12S LiPo, internal resistance, coulomb count.

Electrical power follows the rotors' aerodynamic power: ``P = P_hover (Σ Ω³ / Σ Ω_hover³)
+ P_avionics`` (rotor power ∝ Ω³ at fixed pitch), with ``P_hover`` the pack power in a
still-air hover. Open-circuit voltage is linear in the state of charge between 3.5 and
4.2 V per cell; terminal voltage sags by ``I R``. Pure: the caller passes ``dt_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Battery", "BatteryParams"]


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Pack and load parameters (estimates for a 20 kg coaxial X8 on 2 x 12S 22 Ah)."""

    cells: int = 12
    capacity_mah: float = 44000.0
    internal_resistance_ohm: float = 0.025
    hover_power_w: float = 2400.0
    avionics_power_w: float = 25.0
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.5

    def __post_init__(self) -> None:
        for name in ("capacity_mah", "hover_power_w", "cell_full_v", "cell_empty_v"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if self.cells < 1 or self.internal_resistance_ohm < 0 or self.avionics_power_w < 0:
            raise ValueError("cells >= 1, internal_resistance_ohm >= 0, avionics_power_w >= 0")


class Battery:
    """State of charge, current, terminal voltage."""

    def __init__(self, params: BatteryParams, hover_omega_cubed_sum: float) -> None:
        self.p = params
        self._hover = max(hover_omega_cubed_sum, 1e-9)
        self.consumed_mah = 0.0
        self.current_a = params.avionics_power_w / (params.cells * params.cell_full_v)
        self.voltage_v = params.cells * params.cell_full_v

    @property
    def remaining_pct(self) -> float:
        """Remaining capacity, %."""
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.p.capacity_mah))

    def open_circuit_v(self) -> float:
        """Pack open-circuit voltage at the present state of charge."""
        soc = self.remaining_pct / 100.0
        p = self.p
        return p.cells * (p.cell_empty_v + (p.cell_full_v - p.cell_empty_v) * soc)

    def update(self, omega_cubed_sum: float, dt_s: float, capacity_mah: float | None = None
               ) -> None:
        """Draw the power of rotors turning with ``Σ Ω³`` for ``dt_s``."""
        if capacity_mah is not None and capacity_mah > 0:
            self.p = BatteryParams(self.p.cells, capacity_mah, self.p.internal_resistance_ohm,
                                   self.p.hover_power_w, self.p.avionics_power_w,
                                   self.p.cell_full_v, self.p.cell_empty_v)
        power = self.p.hover_power_w * max(omega_cubed_sum, 0.0) / self._hover
        power += self.p.avionics_power_w
        ocv = self.open_circuit_v()
        r = self.p.internal_resistance_ohm
        # terminal V = OCV − I R and P = V I  →  I = (OCV − √(OCV² − 4 R P)) / 2R
        disc = ocv * ocv - 4.0 * r * power
        current = (ocv - math.sqrt(disc)) / (2.0 * r) if r > 0 and disc > 0 else power / ocv
        self.current_a = current
        self.voltage_v = ocv - current * r
        self.consumed_mah += current * max(dt_s, 0.0) / 3.6
