"""Physical constants (SI) shared by every physics module."""

GRAVITY_M_S2 = 9.80665
"""Standard gravity, m/s² (ArduPilot GRAVITY_MSS)."""

AIR_DENSITY_KG_M3 = 1.225
"""ISA sea-level air density, kg/m³."""

FT_PER_M = 1.0 / 0.3048
"""Feet per metre (the MIL turbulence formulas take heights in feet)."""
