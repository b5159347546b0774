"""Types shared by the fake FCU's parts: the vehicle snapshot in, the flight demand out.

``VehicleSnapshot`` is what the FCU knows of the vehicle at one instant, SI units, in the
EKF frame (NED from the EKF origin, which is where the centre of mass was at boot).
``FlightDemand`` is what the FCU asks of the low-level flight controller; its
``DemandKind`` codes equal the physics core's ``LLFCMode`` codes on purpose (the world
checks it), so the mapping is the identity. ``MavResult`` and ``Severity`` are the
MAVLink enums the FCU answers with; ``Event`` is one entry of the sim's own log.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = ["DemandKind", "Event", "FlightDemand", "MavResult", "Severity", "Vec3",
           "VehicleSnapshot"]

Vec3 = tuple[float, float, float]


class MavResult:
    """``MAV_RESULT`` values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class Severity:
    """``MAV_SEVERITY`` values."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened, for the sim's own log (``name`` is a stable event name)."""

    name: str
    t_s: float
    detail: dict[str, object]


class DemandKind(IntEnum):
    """What the low-level controller is asked to do (codes of ``LLFCMode``)."""

    MOTORS_OFF = 0
    GROUND_IDLE = 1
    VELOCITY = 2
    POSITION = 3
    HOLD = 4
    LAND = 5


@dataclass(frozen=True, slots=True)
class FlightDemand:
    """A command for the low-level controller, EKF-frame NED."""

    kind: DemandKind
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    yaw_rate_rad_s: float = 0.0
    pos_ned_m: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    """The vehicle at time ``t_s`` (s since boot), SI, EKF frame."""

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    accel_ned_m_s2: Vec3
    q_ned_frd: tuple[float, float, float, float]
    rate_frd_rad_s: Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    wind_ned_m_s: Vec3
    on_ground: bool
    contact_part: int
    pwm_us: tuple[float, ...]
    throttle: float
    """Mean motor output, 0..1."""
    battery_voltage_v: float
    battery_current_a: float
    battery_consumed_mah: float
    battery_remaining_pct: float
    diverged: bool = False
    perched: bool = False
    """Resting on a conductor with the cable in the legs zone (held by the landing gear)."""

    @property
    def touching(self) -> bool:
        """Something carries the vehicle: the ground or a conductor."""
        return self.on_ground or self.contact_part != 0 or self.perched


def resting_snapshot(t_s: float = 0.0) -> VehicleSnapshot:
    """A level vehicle at rest on the ground at the origin (tests and start-up)."""
    return VehicleSnapshot(
        t_s=t_s, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
        accel_ned_m_s2=(0.0, 0.0, 0.0), q_ned_frd=(1.0, 0.0, 0.0, 0.0),
        rate_frd_rad_s=(0.0, 0.0, 0.0), roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0,
        wind_ned_m_s=(0.0, 0.0, 0.0), on_ground=True, contact_part=0,
        pwm_us=(1200.0,) * 8, throttle=0.0, battery_voltage_v=50.4,
        battery_current_a=0.5, battery_consumed_mah=0.0, battery_remaining_pct=100.0)
