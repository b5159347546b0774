"""The companion's own wind estimate: the lean angle needed to hold station.

The autopilot's WIND message needs EKF drag fusion on a multirotor and is advisory, so
the companion estimates the wind itself from the force balance (NED, horizontal):

    thrust     T = m g / (cos θ cos φ)              (vertical balance)
    F_thrust_h = −T · (b_z)_h                       (b_z: body down axis in NED)
    F_drag     = m a_h − F_thrust_h                 (what the air must be pushing)
    F_drag     = ½ ρ CdA |u| u,  u = wind − v       (flat-plate drag, CdA from config)
    wind       = v + F_drag / |F_drag| · √(2 |F_drag| / (ρ CdA))

The force and the velocity are low-passed (time constant ``tau_s``) before inverting the
drag law, so turbulence and the autopilot's corrections average out. Small biases (CoG
offset, accelerometer trim) show up as a constant wind: ``roll_trim_rad`` and
``pitch_trim_rad`` remove them. Pure arithmetic on floats: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["LeanWindEstimator", "WindParams"]

G_M_S2 = 9.80665


@dataclass(frozen=True, slots=True)
class WindParams:
    """Airframe constants of the estimate."""

    mass_kg: float = 20.0
    drag_area_m2: float = 0.512
    air_density_kg_m3: float = 1.225
    tau_s: float = 3.0
    roll_trim_rad: float = 0.0
    pitch_trim_rad: float = 0.0
    max_dt_s: float = 0.5


class LeanWindEstimator:
    """Running estimate; call :meth:`update` with each attitude + velocity sample."""

    def __init__(self, params: WindParams | None = None) -> None:
        self.params = params or WindParams()
        self._t_s: float | None = None
        self._vel = (0.0, 0.0)
        self._vel_f = (0.0, 0.0)
        self._force_f = (0.0, 0.0)
        self._settled_s = 0.0

    @property
    def settled(self) -> bool:
        """At least two filter time constants of data."""
        return self._settled_s >= 2.0 * self.params.tau_s

    def wind_ned_m_s(self) -> tuple[float, float]:
        """Estimated horizontal wind velocity (where it blows *to*), north and east, m/s."""
        p = self.params
        fn, fe = self._force_f
        mag = math.hypot(fn, fe)
        if mag < 1e-9:
            return self._vel_f
        u = math.sqrt(2.0 * mag / (p.air_density_kg_m3 * p.drag_area_m2))
        return (self._vel_f[0] + fn / mag * u, self._vel_f[1] + fe / mag * u)

    def speed_m_s(self) -> float:
        """Horizontal wind speed, m/s."""
        return math.hypot(*self.wind_ned_m_s())

    def reset(self) -> None:
        """Forget everything (e.g. after landing: no station-keeping to learn from)."""
        self.__init__(self.params)  # type: ignore[misc]

    def update(self, t_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
               vel_ned_m_s: tuple[float, float, float]) -> None:
        """Fuse one sample (non-finite samples are ignored)."""
        vals = (t_s, roll_rad, pitch_rad, yaw_rad, *vel_ned_m_s)
        if not all(math.isfinite(v) for v in vals):
            return
        p = self.params
        vn, ve = vel_ned_m_s[0], vel_ned_m_s[1]
        if self._t_s is None:
            self._t_s, self._vel, self._vel_f = t_s, (vn, ve), (vn, ve)
            return
        dt = min(max(t_s - self._t_s, 0.0), p.max_dt_s)
        if dt <= 0.0:
            return
        an, ae = (vn - self._vel[0]) / dt, (ve - self._vel[1]) / dt
        phi, theta = roll_rad - p.roll_trim_rad, pitch_rad - p.pitch_trim_rad
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        sy, cy = math.sin(yaw_rad), math.cos(yaw_rad)
        bz_n = cy * st * cf + sy * sf
        bz_e = sy * st * cf - cy * sf
        thrust = p.mass_kg * G_M_S2 / max(ct * cf, 0.2)
        fdn = p.mass_kg * an + thrust * bz_n
        fde = p.mass_kg * ae + thrust * bz_e
        k = 1.0 - math.exp(-dt / p.tau_s)
        self._force_f = (self._force_f[0] + k * (fdn - self._force_f[0]),
                         self._force_f[1] + k * (fde - self._force_f[1]))
        self._vel_f = (self._vel_f[0] + k * (vn - self._vel_f[0]),
                       self._vel_f[1] + k * (ve - self._vel_f[1]))
        self._vel = (vn, ve)
        self._t_s = t_s
        self._settled_s += dt
