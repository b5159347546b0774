"""The parameter set of the fake Copter and the store behind the parameter protocol.

``ParamSpec`` describes one ArduPilot parameter (name ≤ 16 characters, MAVLink type,
default, accepted range, unit). ``ParamStore`` holds the values, in ArduPilot's wire
form (the unit in the spec: cm/s, cdeg, ...): conversion to SI happens where a value is
used, through the ``si`` helpers. ``ParamStore.set`` validates at the boundary (finite,
in range, integral types rounded) and refuses read-only parameters; a refused set leaves
the value unchanged, and the protocol echoes the unchanged value, so a ground station
sees that the set did not take. ``check`` hooks let the owner of a parameter veto values
its model cannot take (the physics core validates its own parameter NamedTuples).

``copter_param_specs()`` is the vehicle's own table (arming, GUIDED, pilot input, RC,
failsafes, battery, EKF, the SITL-style ``SIM_*`` world parameters); the low-level
controller's gains are added by the world from the physics core's ArduPilot names.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum

__all__ = [
    "ParamSpec",
    "ParamStore",
    "ParamType",
    "SetOutcome",
    "copter_param_specs",
]


class ParamType(IntEnum):
    """``MAV_PARAM_TYPE`` values ArduPilot uses."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    REAL32 = 9


_INT_RANGE = {
    ParamType.INT8: (-128, 127),
    ParamType.INT16: (-32768, 32767),
    ParamType.INT32: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: name, MAVLink type, default, accepted range [lo, hi], unit, meaning."""

    name: str
    default: float
    type: ParamType = ParamType.REAL32
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    doc: str = ""
    read_only: bool = False

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name must be 1-16 ASCII characters: {self.name!r}")
        if not (self.lo <= self.default <= self.hi):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.lo}, "
                             f"{self.hi}]")


class SetOutcome(Enum):
    """Result of ``ParamStore.set``."""

    OK = "ok"
    UNKNOWN = "unknown parameter"
    NOT_FINITE = "value not finite"
    OUT_OF_RANGE = "value out of range"
    READ_ONLY = "read-only"
    REJECTED = "rejected by the model"


Check = Callable[[str, float], str | None]
"""A veto hook: returns None to accept ``(name, value)`` or a reason to refuse it."""


class ParamStore:
    """Parameter values in wire units, listed in name order (``index`` is that order)."""

    def __init__(self, specs: Iterable[ParamSpec],
                 overrides: Mapping[str, float] | None = None) -> None:
        by_name: dict[str, ParamSpec] = {}
        for spec in specs:
            if spec.name in by_name:
                raise ValueError(f"duplicate parameter {spec.name}")
            by_name[spec.name] = spec
        self._specs = dict(sorted(by_name.items()))
        self._names = tuple(self._specs)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._values = {n: float(s.default) for n, s in self._specs.items()}
        self._checks: list[Check] = []
        for name, value in (overrides or {}).items():
            outcome, _ = self.set(name, value, force=True)
            if outcome is not SetOutcome.OK:
                raise ValueError(f"cannot set {name}={value}: {outcome.value}")

    def add_check(self, check: Check) -> None:
        """Register a veto hook consulted by ``set``."""
        self._checks.append(check)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float) -> float:
        """The value of ``name``, or ``default`` if there is no such parameter."""
        return self._values.get(name, default)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in index order."""
        return self._names

    def spec(self, name: str) -> ParamSpec:
        """The spec of ``name`` (KeyError if unknown)."""
        return self._specs[name]

    def index_of(self, name: str) -> int:
        """The index of ``name`` in the list (KeyError if unknown)."""
        return self._index[name]

    def values(self) -> dict[str, float]:
        """A copy of every value."""
        return dict(self._values)

    def set(self, name: str, value: float, *, force: bool = False
            ) -> tuple[SetOutcome, float]:
        """Validate and store; returns the outcome and the value now held.

        ``force`` bypasses read-only (start-up configuration), never the range checks.
        """
        spec = self._specs.get(name)
        if spec is None:
            return SetOutcome.UNKNOWN, math.nan
        current = self._values[name]
        try:
            v = float(value)
        except (TypeError, ValueError):
            return SetOutcome.NOT_FINITE, current
        if not math.isfinite(v):
            return SetOutcome.NOT_FINITE, current
        if spec.read_only and not force:
            return SetOutcome.READ_ONLY, current
        if spec.type is not ParamType.REAL32:
            lo, hi = _INT_RANGE[spec.type]
            v = float(round(v))
            if not lo <= v <= hi:
                return SetOutcome.OUT_OF_RANGE, current
        if not spec.lo <= v <= spec.hi:
            return SetOutcome.OUT_OF_RANGE, current
        for check in self._checks:
            if check(name, v) is not None:
                return SetOutcome.REJECTED, current
        self._values[name] = v
        return SetOutcome.OK, v

    def reason(self, name: str, value: float) -> str | None:
        """The first veto reason for ``(name, value)`` from the hooks, if any."""
        for check in self._checks:
            why = check(name, value)
            if why is not None:
                return why
        return None


# ---- the vehicle's own parameters ----------------------------------------------------------

I8, I16, I32, F = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32


def _rc_specs() -> list[ParamSpec]:
    out = []
    for ch in range(1, 9):
        trim = 1500.0
        dz = 30.0 if ch == 3 else (20.0 if ch in (1, 2, 4) else 0.0)
        out += [
            ParamSpec(f"RC{ch}_MIN", 1100, I16, 800, 2200, "PWM", f"RC{ch} minimum"),
            ParamSpec(f"RC{ch}_MAX", 1900, I16, 800, 2200, "PWM", f"RC{ch} maximum"),
            ParamSpec(f"RC{ch}_TRIM", trim, I16, 800, 2200, "PWM", f"RC{ch} trim (centre)"),
            ParamSpec(f"RC{ch}_DZ", dz, I16, 0, 200, "PWM", f"RC{ch} dead zone"),
        ]
    return out


SR_GROUPS = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2",
             "EXTRA3", "PARAMS", "ADSB")
"""``SRx_*`` stream-rate groups, in ArduPilot's order."""


def _sr_specs() -> list[ParamSpec]:
    return [ParamSpec(f"SR0_{g}", 0, I16, 0, 50, "Hz",
                      f"default {g} stream rate of a new link (0: nothing until asked)")
            for g in SR_GROUPS]


def copter_param_specs() -> list[ParamSpec]:
    """ArduCopter parameters the fake FCU implements (defaults as ArduCopter 4.5 / SITL).

    Values are in ArduPilot's units (the spec's ``unit``); ranges are ArduPilot's
    documented ranges where it has one.
    """
    specs = [
        # identity and frame (X8 coaxial: FRAME_CLASS 4 OctaQuad, FRAME_TYPE 1 X)
        ParamSpec("SYSID_THISMAV", 1, I16, 1, 255, "", "MAVLink system id of the vehicle",
                  read_only=True),
        ParamSpec("SYSID_MYGCS", 255, I16, 1, 255, "",
                  "system id of the ground station allowed to send RC override / sticks"),
        ParamSpec("FRAME_CLASS", 4, I8, 0, 15, "", "frame class (4 = OctaQuad)",
                  read_only=True),
        ParamSpec("FRAME_TYPE", 1, I8, 0, 19, "", "frame type (1 = X)", read_only=True),
        ParamSpec("FORMAT_VERSION", 120, I16, 0, 1000, "", "parameter format version",
                  read_only=True),
        ParamSpec("SCHED_LOOP_RATE", 400, I16, 50, 400, "Hz", "main loop rate",
                  read_only=True),
        ParamSpec("SERIAL0_PROTOCOL", 2, I8, -1, 50, "", "SERIAL0 protocol (2 = MAVLink2)",
                  read_only=True),
        ParamSpec("SERIAL0_BAUD", 115, I32, 1, 2000000, "", "SERIAL0 baud (x1000)",
                  read_only=True),
        ParamSpec("AHRS_EKF_TYPE", 3, I8, 2, 11, "", "EKF in use (3 = EKF3)",
                  read_only=True),
        ParamSpec("EK3_ENABLE", 1, I8, 0, 1, "", "EKF3 enabled", read_only=True),
        ParamSpec("GPS_TYPE", 1, I8, 0, 30, "", "GPS type (1 = auto)"),
        ParamSpec("COMPASS_USE", 1, I8, 0, 1, "", "use the compass for yaw"),
        ParamSpec("BRD_SAFETY_DEFLT", 0, I8, 0, 1, "", "safety switch default (0 = off)"),
        ParamSpec("LOG_BITMASK", 176126, I32, 0, 2**31 - 1, "", "log bitmask (not logged)"),
        # arming
        ParamSpec("ARMING_CHECK", 1, I32, 0, 2**31 - 1, "",
                  "pre-arm checks bitmask (1 = all, 0 = none)"),
        ParamSpec("ARMING_OPTIONS", 0, I32, 0, 2**31 - 1, "",
                  "bit 1: no STATUSTEXT on arm/disarm"),
        ParamSpec("DISARM_DELAY", 10, I8, 0, 127, "s",
                  "auto-disarm this long after landing with throttle low (0 = never)"),
        # GUIDED
        ParamSpec("GUID_TIMEOUT", 3.0, F, 0.1, 5.0, "s",
                  "GUIDED stops velocity setpoints not refreshed within this"),
        ParamSpec("GUID_OPTIONS", 0, I32, 0, 255, "",
                  "GUIDED options (bit 2: ignore pilot yaw)"),
        ParamSpec("WP_YAW_BEHAVIOR", 2, I8, 0, 3, "",
                  "yaw when a setpoint gives none (0 never, 1-3 face travel)"),
        ParamSpec("LAND_SPEED_HIGH", 0, I16, 0, 500, "cm/s",
                  "LAND descent above LAND_ALT_LOW (0 = WPNAV_SPEED_DN)"),
        ParamSpec("LAND_ALT_LOW", 1000, I16, 100, 10000, "cm",
                  "LAND slows to LAND_SPEED below this height"),
        ParamSpec("LAND_REPOSITION", 1, I8, 0, 1, "", "pilot may reposition during LAND"),
        # pilot input
        ParamSpec("PILOT_SPEED_UP", 250, I16, 50, 500, "cm/s", "pilot's maximum climb"),
        ParamSpec("PILOT_SPEED_DN", 0, I16, 0, 500, "cm/s",
                  "pilot's maximum descent (0 = PILOT_SPEED_UP)"),
        ParamSpec("PILOT_ACCEL_Z", 250, I16, 50, 500, "cm/s/s", "pilot vertical accel"),
        ParamSpec("PILOT_Y_RATE", 202.5, F, 1.0, 500.0, "deg/s", "pilot's maximum yaw rate"),
        ParamSpec("PILOT_TKOFF_ALT", 0, F, 0, 1000, "cm", "pilot take-off altitude"),
        ParamSpec("PILOT_THR_BHV", 0, I16, 0, 7, "", "throttle stick behaviour"),
        ParamSpec("LOIT_SPEED", 1250, F, 20, 3500, "cm/s", "LOITER maximum speed"),
        ParamSpec("LOIT_ACC_MAX", 500, F, 100, 981, "cm/s/s", "LOITER maximum accel"),
        ParamSpec("THR_DZ", 100, I16, 0, 300, "PWM", "throttle dead zone around mid stick"),
        ParamSpec("RC_OVERRIDE_TIME", 3.0, F, -1.0, 120.0, "s",
                  "RC override expiry (-1 never)"),
        ParamSpec("RCMAP_ROLL", 1, I8, 1, 16, "", "roll channel", read_only=True),
        ParamSpec("RCMAP_PITCH", 2, I8, 1, 16, "", "pitch channel", read_only=True),
        ParamSpec("RCMAP_THROTTLE", 3, I8, 1, 16, "", "throttle channel", read_only=True),
        ParamSpec("RCMAP_YAW", 4, I8, 1, 16, "", "yaw channel", read_only=True),
        ParamSpec("FLTMODE_CH", 5, I8, 0, 16, "", "flight-mode switch channel (0 = none)"),
        ParamSpec("FLTMODE1", 0, I8, 0, 28, "", "mode at switch position 1"),
        ParamSpec("FLTMODE2", 2, I8, 0, 28, "", "mode at switch position 2"),
        ParamSpec("FLTMODE3", 5, I8, 0, 28, "", "mode at switch position 3"),
        ParamSpec("FLTMODE4", 4, I8, 0, 28, "", "mode at switch position 4"),
        ParamSpec("FLTMODE5", 17, I8, 0, 28, "", "mode at switch position 5"),
        ParamSpec("FLTMODE6", 9, I8, 0, 28, "", "mode at switch position 6"),
        # RTL
        ParamSpec("RTL_ALT", 1500, I32, 200, 300000, "cm", "RTL return altitude"),
        ParamSpec("RTL_ALT_FINAL", 0, I32, 0, 1000, "cm", "RTL final altitude (0 = land)"),
        ParamSpec("RTL_CLIMB_MIN", 0, I16, 0, 3000, "cm", "RTL minimum climb"),
        ParamSpec("RTL_SPEED", 0, I16, 0, 2000, "cm/s", "RTL speed (0 = WPNAV_SPEED)"),
        ParamSpec("RTL_LOIT_TIME", 5000, I32, 0, 60000, "ms", "RTL loiter above home"),
        # failsafes
        ParamSpec("FS_GCS_ENABLE", 0, I8, 0, 7, "",
                  "GCS failsafe (0 off, 1 RTL, 5 LAND, 7 BRAKE then LAND)"),
        ParamSpec("FS_GCS_TIMEOUT", 5.0, F, 2.0, 120.0, "s", "GCS heartbeat loss timeout"),
        ParamSpec("FS_THR_ENABLE", 1, I8, 0, 7, "", "throttle (RC) failsafe"),
        ParamSpec("FS_THR_VALUE", 975, I16, 910, 1100, "PWM", "RC failsafe threshold"),
        ParamSpec("FS_OPTIONS", 16, I32, 0, 2**31 - 1, "", "failsafe options bitmask"),
        ParamSpec("FS_CRASH_CHECK", 1, I8, 0, 2, "", "disarm on crash (1 = on)"),
        ParamSpec("FS_EKF_ACTION", 1, I8, 1, 3, "", "EKF failsafe action"),
        ParamSpec("FS_EKF_THRESH", 0.8, F, 0.6, 1.0, "", "EKF failsafe variance threshold"),
        # battery (2 x 12S 22 Ah)
        ParamSpec("BATT_MONITOR", 4, I8, 0, 30, "", "battery monitor (4 = voltage+current)"),
        ParamSpec("BATT_CAPACITY", 44000, I32, 0, 1000000, "mAh", "battery capacity"),
        ParamSpec("BATT_LOW_VOLT", 42.0, F, 0, 100, "V", "low-battery voltage"),
        ParamSpec("BATT_CRT_VOLT", 40.8, F, 0, 100, "V", "critical battery voltage"),
        ParamSpec("BATT_ARM_VOLT", 0.0, F, 0, 100, "V", "minimum voltage to arm (0 = off)"),
        ParamSpec("BATT_ARM_MAH", 0, I32, 0, 1000000, "mAh",
                  "minimum remaining capacity to arm (0 = off)"),
        ParamSpec("BATT_FS_LOW_ACT", 0, I8, 0, 6, "", "low-battery failsafe action"),
        ParamSpec("BATT_FS_CRT_ACT", 0, I8, 0, 6, "", "critical-battery failsafe action"),
        # EKF drag fusion: without it a multirotor's EKF does not estimate wind
        ParamSpec("EK3_DRAG_BCOEF_X", 39.0, F, 0.0, 1000.0, "kg/m/m",
                  "ballistic coefficient along x (0 = no drag fusion: WIND stays zero)"),
        ParamSpec("EK3_DRAG_BCOEF_Y", 39.0, F, 0.0, 1000.0, "kg/m/m",
                  "ballistic coefficient along y"),
        ParamSpec("EK3_DRAG_MCOEF", 0.0, F, 0.0, 1.0, "1/s", "momentum drag coefficient"),
        # the simulated world (SITL names where SITL has one)
        ParamSpec("SIM_SPEEDUP", 1.0, F, 0.01, 100.0, "",
                  "simulation speed-up over real time (real-time mode only)"),
        ParamSpec("SIM_WIND_SPD", 0.0, F, 0.0, 40.0, "m/s", "mean wind speed"),
        ParamSpec("SIM_WIND_DIR", 90.0, F, 0.0, 360.0, "deg",
                  "direction the mean wind comes from, clockwise from north"),
        ParamSpec("SIM_WIND_TURB", 0.0, F, 0.0, 10.0, "m/s",
                  "turbulence standard deviation (Von Karman, horizontal)"),
        ParamSpec("SIM_GPS_LOCKTIME", 2.0, F, 0.0, 600.0, "s",
                  "time after boot before the GPS has a 3D fix", read_only=True),
        ParamSpec("SIM_LIDAR_RATE", 15.0, F, 10.0, 20.0, "Hz",
                  "cable-pose scan rate (set on the command line)", read_only=True),
    ]
    return specs + _rc_specs() + _sr_specs()
