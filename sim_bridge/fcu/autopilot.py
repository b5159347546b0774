"""The Copter flight logic of the fake FCU: modes, arming, take-off, GUIDED, landing.

Pure: no I/O, no clock. The endpoint calls the ``request_*`` methods when commands
arrive and ``update(snapshot)`` once per world step; ``update`` returns the
``FlightDemand`` for the low-level controller. STATUSTEXTs to broadcast collect in
``outbox``; state changes worth logging collect in ``events``; both are drained by the
owner.

What is modelled, after ArduCopter 4.5 (file names are ArduCopter's):

* Arming (``AP_Arming_Copter``): pre-arm checks unless ``ARMING_CHECK`` = 0 or forced
  (21196): position estimate for modes that need one ("PreArm: Need Position Estimate"),
  battery voltage/capacity against ``BATT_ARM_*``, simulation health; arm checks: the
  mode must allow arming ("Arm: Mode not armable": LAND, RTL, BRAKE), throttle low unless
  arming from the GCS in GUIDED ("Arm: Throttle too high"). A failing pre-arm check is
  also broadcast every 30 s while disarmed, as ArduPilot does.
* Disarming from the GCS is refused in flight unless forced.
* The land detector (``land_detector.cpp``): touching something, descent demanded,
  speed below 0.25 m/s, for ``LAND_DETECTOR_TRIGGER_SEC`` = 1 s. Disarmed ⇒ landed.
* Auto-disarm (``motors.cpp auto_disarm_check``): landed with the throttle low for
  ``DISARM_DELAY`` s; in LAND (and the last RTL stage) at once on landing.
* GUIDED (``mode_guided.cpp``): ``MAV_CMD_NAV_TAKEOFF`` climbs at ``WPNAV_SPEED_UP`` to
  the altitude above home and holds; velocity (and pos+vel) targets time out after
  ``GUID_TIMEOUT`` (velocity zeroed, yaw-rate mode falls back to hold); position targets
  do not time out; yaw from the target, else ``WP_YAW_BEHAVIOR`` (face the direction
  of travel above 5 % of ``WPNAV_SPEED``): an angle wins over a rate given with it
  (``ModeGuided::set_yaw_state_rad``: AutoYaw ``ANGLE_RATE``, the angle target moving
  at the rate, which is also the feed-forward), a rate alone is flown as a rate; after
  ``GUID_TIMEOUT`` both stop turning (HOLD); the pilot's yaw stick overrides unless
  ``GUID_OPTIONS`` bit 2. Setpoints are flown only in GUIDED; a landed vehicle
  takes off on a climbing setpoint only once auto-armed (after a take-off this arming).
* LOITER / ALT_HOLD / STABILIZE fly the pilot's sticks (RC channels): horizontal speed up
  to ``LOIT_SPEED`` in the heading frame, climb rate from the throttle around mid stick,
  yaw rate up to ``PILOT_Y_RATE``. BRAKE holds the current position; LAND descends at
  ``LAND_SPEED`` holding xy; RTL climbs to ``RTL_ALT``, returns home, loiters
  ``RTL_LOIT_TIME`` and lands.
* Crash check (``crash_check.cpp``): tilted beyond 60° for 2 s while armed ⇒ disarm.
* GCS failsafe when ``FS_GCS_ENABLE`` ≠ 0 and heartbeats from ``SYSID_MYGCS`` stop for
  ``FS_GCS_TIMEOUT`` (pilot modes continue with ``FS_OPTIONS`` bit 4).
"""

from __future__ import annotations

import math
from enum import Enum

from sim_bridge.fcu.guided import GuidedTarget, TargetKind
from sim_bridge.fcu.modes import MODE_TABLE, CopterMode
from sim_bridge.fcu.params import ParamStore
from sim_bridge.fcu.rc import RcInput
from sim_bridge.fcu.state import (
    DemandKind,
    Event,
    FlightDemand,
    MavResult,
    Severity,
    Vec3,
    VehicleSnapshot,
)

__all__ = ["Autopilot", "Event", "MavResult", "Severity"]

LAND_DETECTOR_TRIGGER_S = 1.0
LAND_DETECTOR_SPEED_MAX_M_S = 0.25
CRASH_TILT_RAD = math.radians(60.0)
CRASH_TRIGGER_S = 2.0
PREARM_DISPLAY_PERIOD_S = 30.0
TAKEOFF_DONE_M = 0.1
RTL_ARRIVE_M = 1.0
FORCE_MAGIC = 21196.0

LLFC_FALLBACK = {"WPNAV_SPEED": 1000.0, "WPNAV_SPEED_UP": 250.0, "ATC_SLEW_YAW": 6000.0,
                 "ATC_ANG_YAW_P": 4.5}
"""ArduPilot defaults of the low-level controller's parameters the flight logic reads; the
world adds the real ones (``World`` registers the LLFC's parameters)."""


class _YawMode(Enum):
    HOLD = "hold"
    RATE = "rate"
    ANGLE = "angle"
    """A fixed heading (``MAV_CMD_CONDITION_YAW``; AutoYaw ``FIXED``)."""
    ANGLE_RATE = "angle_rate"
    """The setpoint's heading, moving at its yaw rate (0 if none; AutoYaw ``ANGLE_RATE``)."""
    DEFAULT = "default"


class _RtlStage(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"
    FINAL = "final"


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def _rot_yaw(x: float, y: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


class Autopilot:
    """Copter flight logic (module docstring). Times are simulation seconds since boot."""

    def __init__(self, params: ParamStore, *, boot_mode: CopterMode = CopterMode.STABILIZE,
                 refuse_modes: frozenset[CopterMode] = frozenset()) -> None:
        self.p = params
        self.refuse_modes = frozenset(refuse_modes)
        """Fault injection (``linelander sim --refuse-mode``): mode changes to these,
        asked for over MAVLink, are refused as a real autopilot refuses one it cannot enter
        (failsafes and the RC mode switch still get them)."""
        self.rc = RcInput(params)
        self.mode = CopterMode(boot_mode)
        self.armed = False
        self.land_complete = True
        self.auto_armed = False
        self.gps_locked = False
        self.home_ned_m: Vec3 | None = None
        self.outbox: list[tuple[int, str]] = []
        self.events: list[Event] = []
        self.demand = FlightDemand(DemandKind.MOTORS_OFF)
        self.target: GuidedTarget | None = None
        self.target_t_s = -math.inf
        self._yaw_mode = _YawMode.HOLD
        self._yaw_target = 0.0
        self._takeoff: tuple[float, float, Vec3] | None = None  # (t0, z_target, start)
        self._hold_pos: Vec3 = (0.0, 0.0, 0.0)
        self._rtl_stage = _RtlStage.CLIMB
        self._rtl_z = 0.0
        self._rtl_t = 0.0
        self._landed_since: float | None = None
        self._disarm_since: float | None = None
        self._tilt_since: float | None = None
        self._descent_demanded = False
        self._last_prearm_text = -math.inf
        self._gcs_heartbeat_t: float | None = None
        self._gcs_failsafe = False
        self._t = 0.0
        self._snap: VehicleSnapshot | None = None

    # ---- helpers -----------------------------------------------------------------------

    def _pp(self, name: str) -> float:
        """A low-level controller parameter (ArduPilot default if not registered)."""
        return self.p.get(name, LLFC_FALLBACK[name])

    def _text(self, severity: int, text: str) -> None:
        self.outbox.append((severity, text[:50]))

    def _event(self, name: str, **detail: object) -> None:
        self.events.append(Event(name, self._t, detail))

    @property
    def landed_state(self) -> int:
        """``MAV_LANDED_STATE``: 1 on ground, 2 in air, 3 taking off, 4 landing."""
        if self.land_complete:
            return 1
        if self._takeoff is not None:
            return 3
        if self.mode is CopterMode.LAND or (
                self.mode is CopterMode.RTL and self._rtl_stage is _RtlStage.FINAL):
            return 4
        return 2

    @property
    def taking_off(self) -> bool:
        """A GUIDED take-off is climbing."""
        return self._takeoff is not None

    def gcs_heartbeat(self, t_s: float) -> None:
        """A heartbeat arrived from ``SYSID_MYGCS``."""
        self._gcs_heartbeat_t = t_s
        if self._gcs_failsafe:
            self._gcs_failsafe = False
            self._text(Severity.INFO, "GCS Failsafe Cleared")

    # ---- GPS / EKF / home --------------------------------------------------------------

    def _gps_update(self, snap: VehicleSnapshot) -> None:
        if self.gps_locked or snap.t_s < self.p["SIM_GPS_LOCKTIME"]:
            return
        self.gps_locked = True
        self._text(Severity.INFO, "EKF3 IMU0 origin set")
        self._text(Severity.INFO, "EKF3 IMU0 is using GPS")
        self.set_home(snap.pos_ned_m)

    def set_home(self, pos_ned_m: Vec3) -> None:
        """Move home (the endpoint broadcasts HOME_POSITION on the ``home_set`` event)."""
        self.home_ned_m = tuple(float(v) for v in pos_ned_m)  # type: ignore[assignment]
        self._event("fcu.home_set", pos_ned_m=self.home_ned_m)

    def start_in_flight(self, snap: VehicleSnapshot) -> None:
        """Begin armed and flying in GUIDED, holding ``snap``'s position (a scenario start;
        home and the EKF origin at the ground point below, GPS already locked)."""
        self._t = snap.t_s
        self.gps_locked = True
        self.set_home((snap.pos_ned_m[0], snap.pos_ned_m[1], 0.0))
        self.mode = CopterMode.GUIDED
        self.armed = True
        self.land_complete = False
        self.auto_armed = True
        self._hold_pos = snap.pos_ned_m
        self.target = GuidedTarget(TargetKind.POSITION, snap.pos_ned_m, None, None, None)
        self.target_t_s = snap.t_s
        self._event("fcu.started_in_flight", pos_ned_m=snap.pos_ned_m)

    # ---- pre-arm / arming --------------------------------------------------------------

    def prearm_failure(self, snap: VehicleSnapshot) -> str | None:
        """The first failing pre-arm check, as ArduPilot words it, or None."""
        if self.p["ARMING_CHECK"] == 0:
            return None
        if snap.diverged:
            return "PreArm: Internal errors (simulation diverged)"
        if MODE_TABLE[self.mode].requires_position and not self.gps_locked:
            return "PreArm: Need Position Estimate"
        if not self.gps_locked and self.home_ned_m is None:
            return "PreArm: AHRS: waiting for home"
        arm_v = self.p["BATT_ARM_VOLT"]
        if arm_v > 0 and snap.battery_voltage_v < arm_v:
            return "PreArm: Battery 1 below minimum arming voltage"
        arm_mah = self.p["BATT_ARM_MAH"]
        remaining_mah = self.p["BATT_CAPACITY"] - snap.battery_consumed_mah
        if arm_mah > 0 and remaining_mah < arm_mah:
            return "PreArm: Battery 1 below minimum arming capacity"
        return None

    def request_arm(self, snap: VehicleSnapshot, *, force: bool = False,
                    from_gcs: bool = True) -> int:
        """Arm; returns the MAV_RESULT (the reason goes out as STATUSTEXT)."""
        self._t = snap.t_s
        if self.armed:
            return MavResult.ACCEPTED
        if not MODE_TABLE[self.mode].allows_arming:
            self._text(Severity.CRITICAL, "Arm: Mode not armable")
            self._event("fcu.arm_refused", reason="mode not armable")
            return MavResult.FAILED
        if not force:
            why = self.prearm_failure(snap)
            if why is not None:
                self._text(Severity.CRITICAL, why)
                self._event("fcu.arm_refused", reason=why)
                return MavResult.FAILED
            if self.p["ARMING_CHECK"] != 0:
                sticks = self.rc.sticks(snap.t_s)
                autopilot_mode = self.mode is CopterMode.GUIDED
                if not (from_gcs and autopilot_mode) and (
                        sticks.climb > 0.0
                        or (MODE_TABLE[self.mode].manual_throttle and sticks.throttle > 0.0)):
                    self._text(Severity.CRITICAL, "Arm: Throttle too high")
                    self._event("fcu.arm_refused", reason="throttle too high")
                    return MavResult.FAILED
        self.armed = True
        self.land_complete = True
        self.auto_armed = False
        self._disarm_since = snap.t_s
        if self.gps_locked:
            self.set_home(snap.pos_ned_m)
        if not int(self.p["ARMING_OPTIONS"]) & 2:
            self._text(Severity.INFO, "Arming motors")
        self._event("fcu.armed", mode=self.mode.name, forced=force)
        return MavResult.ACCEPTED

    def request_disarm(self, snap: VehicleSnapshot, *, force: bool = False,
                       reason: str = "gcs") -> int:
        """Disarm; refused in flight unless forced."""
        self._t = snap.t_s
        if not self.armed:
            return MavResult.ACCEPTED
        if not force and reason == "gcs" and not self.land_complete:
            self._event("fcu.disarm_refused", reason="flying")
            return MavResult.FAILED
        self._disarm(reason)
        return MavResult.ACCEPTED

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.auto_armed = False
        self.land_complete = True
        self._takeoff = None
        self.target = None
        if not int(self.p["ARMING_OPTIONS"]) & 2:
            self._text(Severity.INFO, "Disarming motors")
        self._event("fcu.disarmed", reason=reason, mode=self.mode.name)

    # ---- modes -------------------------------------------------------------------------

    def request_mode(self, number: int, snap: VehicleSnapshot, *, reason: str = "gcs"
                     ) -> bool:
        """Change mode (ArduPilot ``Copter::set_mode``); False if refused."""
        self._t = snap.t_s
        try:
            mode = CopterMode(int(number))
        except ValueError:
            self._text(Severity.WARNING, f"No such mode {int(number)}")
            self._event("fcu.mode_refused", mode=int(number), reason="no such mode")
            return False
        if mode is self.mode:
            return True
        if mode in self.refuse_modes and reason == "gcs":
            # (STATUSTEXT carries 50 characters: this fits for every mode name)
            self._text(Severity.WARNING, f"Mode change to {mode.name} failed: fault "
                                         "injection")
            self._event("fcu.mode_refused", mode=mode.name, reason="fault injection")
            return False
        if MODE_TABLE[mode].requires_position and not self.gps_locked:
            self._text(Severity.WARNING, f"Mode change to {mode.name} failed: requires "
                                         "position")
            self._event("fcu.mode_refused", mode=mode.name, reason="requires position")
            return False
        if mode is CopterMode.RTL and self.home_ned_m is None:
            self._text(Severity.WARNING, "Mode change to RTL failed: home not set")
            return False
        old = self.mode
        self.mode = mode
        self._enter_mode(snap)
        self._event("fcu.mode_changed", old=old.name, new=mode.name, reason=reason)
        return True

    def _enter_mode(self, snap: VehicleSnapshot) -> None:
        self.target = None
        self._takeoff = None
        self._yaw_mode = _YawMode.HOLD
        self._hold_pos = snap.pos_ned_m
        if self.mode is CopterMode.RTL:
            self._rtl_stage = _RtlStage.CLIMB
            home = self.home_ned_m or snap.pos_ned_m
            climb_to = home[2] - self.p["RTL_ALT"] / 100.0
            min_climb = snap.pos_ned_m[2] - self.p["RTL_CLIMB_MIN"] / 100.0
            self._rtl_z = min(climb_to, min_climb, snap.pos_ned_m[2])

    # ---- take-off and GUIDED setpoints -------------------------------------------------

    def request_takeoff(self, alt_m: float, snap: VehicleSnapshot) -> int:
        """``MAV_CMD_NAV_TAKEOFF`` in GUIDED: climb to ``alt_m`` above home."""
        self._t = snap.t_s
        if self.mode is not CopterMode.GUIDED or not self.armed or not self.land_complete:
            return MavResult.FAILED
        if not math.isfinite(alt_m) or not 0.0 < alt_m <= 1000.0:
            return MavResult.DENIED
        home_z = (self.home_ned_m or snap.pos_ned_m)[2]
        z_target = home_z - alt_m
        if z_target >= snap.pos_ned_m[2]:
            return MavResult.FAILED  # can't take off downwards
        self._takeoff = (snap.t_s, z_target, snap.pos_ned_m)
        self.target = None
        self.land_complete = False
        self.auto_armed = True
        self._landed_since = None
        self._event("fcu.takeoff", alt_m=alt_m)
        return MavResult.ACCEPTED

    def guided_setpoint(self, target: GuidedTarget, t_s: float) -> None:
        """A new GUIDED target (already validated and in the EKF frame)."""
        self.target = target
        self.target_t_s = t_s
        self._takeoff = None
        if target.yaw_rad is not None:
            self._yaw_mode = _YawMode.ANGLE_RATE
        elif target.yaw_rate_rad_s is not None:
            self._yaw_mode = _YawMode.RATE
        else:
            self._yaw_mode = _YawMode.DEFAULT

    def guided_stop(self, snap: VehicleSnapshot) -> None:
        """ArduPilot's GUIDED re-init on an invalid setpoint: hold where it is."""
        self.target = None
        self._yaw_mode = _YawMode.HOLD
        self._hold_pos = snap.pos_ned_m

    def set_yaw_target(self, yaw_rad: float) -> None:
        """``MAV_CMD_CONDITION_YAW``: turn to an absolute heading."""
        self._yaw_mode = _YawMode.ANGLE
        self._yaw_target = _wrap(yaw_rad)

    # ---- the per-step update -----------------------------------------------------------

    def update(self, snap: VehicleSnapshot) -> FlightDemand:
        """Advance the flight logic to ``snap.t_s``; return the demand for the controller."""
        self._t = t = snap.t_s
        self._snap = snap
        self._gps_update(snap)
        switched = self.rc.mode_switch(t)
        if switched is not None:
            self.request_mode(switched, snap, reason="rc")
        if not self.armed:
            self.land_complete = True
            self._prearm_display(snap)
            self.demand = FlightDemand(DemandKind.MOTORS_OFF)
            return self.demand
        self._gcs_failsafe_check(snap)
        demand = self._mode_demand(snap)
        self._land_detector(snap)
        self._auto_disarm(snap)
        self._crash_check(snap)
        if not self.armed:
            demand = FlightDemand(DemandKind.MOTORS_OFF)
        elif self.land_complete and demand.kind not in (DemandKind.MOTORS_OFF,):
            climbing = self._takeoff is not None or (
                not self._descent_demanded and self._wants_climb(snap, demand))
            if not climbing:
                demand = FlightDemand(DemandKind.GROUND_IDLE)
        self.demand = demand
        return demand

    def _wants_climb(self, snap: VehicleSnapshot, demand: FlightDemand) -> bool:
        """A landed vehicle's demand that would lift it (takes it off)."""
        if self.mode is not CopterMode.GUIDED or not self.auto_armed:
            return False
        if demand.kind is DemandKind.VELOCITY:
            up = demand.vel_ned_m_s[2] < -0.05
        elif demand.kind is DemandKind.POSITION:
            up = demand.pos_ned_m[2] < snap.pos_ned_m[2] - 0.2
        else:
            up = False
        if up:
            self.land_complete = False
            self.auto_armed = True
            self._landed_since = None
            self._event("fcu.takeoff", mode=self.mode.name)
        return up

    def _prearm_display(self, snap: VehicleSnapshot) -> None:
        if snap.t_s - self._last_prearm_text < PREARM_DISPLAY_PERIOD_S:
            return
        why = self.prearm_failure(snap)
        if why is not None:
            self._last_prearm_text = snap.t_s
            self._text(Severity.CRITICAL, why)

    def _pilot_yaw_rate(self, t_s: float) -> float:
        return self.rc.sticks(t_s).yaw * math.radians(self.p["PILOT_Y_RATE"])

    def _yaw_rate(self, snap: VehicleSnapshot, vel_ned: Vec3 | None) -> float:
        if not int(self.p["GUID_OPTIONS"]) & 4:
            pilot = self._pilot_yaw_rate(snap.t_s)
            if pilot != 0.0:
                self._yaw_mode = _YawMode.HOLD
                return pilot
        mode = self._yaw_mode
        if mode is _YawMode.RATE:
            rate = self.target.yaw_rate_rad_s if self.target is not None else None
            return 0.0 if rate is None else rate
        if mode is _YawMode.DEFAULT and vel_ned is not None and self.p["WP_YAW_BEHAVIOR"]:
            if math.hypot(vel_ned[0], vel_ned[1]) > 0.05 * self._pp("WPNAV_SPEED") / 100.0:
                return self._yaw_towards(snap, math.atan2(vel_ned[1], vel_ned[0]))
            return 0.0
        if mode is _YawMode.ANGLE:
            return self._yaw_towards(snap, self._yaw_target)
        target = self.target
        if mode is _YawMode.ANGLE_RATE and target is not None and target.yaw_rad is not None:
            rate = target.yaw_rate_rad_s or 0.0
            yaw = target.yaw_rad + rate * (snap.t_s - self.target_t_s)
            return self._yaw_towards(snap, yaw, rate)
        return 0.0

    def _yaw_towards(self, snap: VehicleSnapshot, yaw_target: float,
                     feed_forward_rad_s: float = 0.0) -> float:
        slew = math.radians(self._pp("ATC_SLEW_YAW") / 100.0)
        gain = self._pp("ATC_ANG_YAW_P")
        err = _wrap(yaw_target - snap.yaw_rad)
        return min(max(feed_forward_rad_s + gain * err, -slew), slew)

    def _mode_demand(self, snap: VehicleSnapshot) -> FlightDemand:
        self._descent_demanded = False
        mode = self.mode
        if mode is CopterMode.GUIDED:
            return self._guided_demand(snap)
        if mode in (CopterMode.LOITER, CopterMode.ALT_HOLD, CopterMode.STABILIZE):
            return self._pilot_demand(snap)
        if mode is CopterMode.BRAKE:
            return FlightDemand(DemandKind.HOLD)
        if mode is CopterMode.LAND:
            self._descent_demanded = True
            return FlightDemand(DemandKind.LAND)
        return self._rtl_demand(snap)

    def _pilot_demand(self, snap: VehicleSnapshot) -> FlightDemand:
        s = self.rc.sticks(snap.t_s)
        speed = self.p["LOIT_SPEED"] / 100.0
        vn, ve = _rot_yaw(-s.pitch * speed, s.roll * speed, snap.yaw_rad)
        up = self.p["PILOT_SPEED_UP"] / 100.0
        dn = (self.p["PILOT_SPEED_DN"] or self.p["PILOT_SPEED_UP"]) / 100.0
        climb = s.climb * (up if s.climb > 0 else dn)
        self._descent_demanded = s.climb < 0.0 or (
            MODE_TABLE[self.mode].manual_throttle and s.throttle <= 0.0)
        if self.land_complete and s.climb > 0.0:
            self.land_complete = False
            self.auto_armed = True
            self._landed_since = None
            self._event("fcu.takeoff", mode=self.mode.name)
        return FlightDemand(DemandKind.VELOCITY, (vn, ve, -climb), s.yaw * math.radians(
            self.p["PILOT_Y_RATE"]))

    def _guided_demand(self, snap: VehicleSnapshot) -> FlightDemand:
        t = snap.t_s
        if self._takeoff is not None:
            t0, z_target, start = self._takeoff
            z = max(z_target, start[2] - self._pp("WPNAV_SPEED_UP") / 100.0 * (t - t0))
            if snap.pos_ned_m[2] <= z_target + TAKEOFF_DONE_M:
                self._takeoff = None
                self.target = GuidedTarget(TargetKind.POSITION, (start[0], start[1],
                                                                 z_target), None, None, None)
                self.target_t_s = t
                self._event("fcu.takeoff_complete", alt_m=-z_target)
            return FlightDemand(DemandKind.POSITION, yaw_rate_rad_s=self._yaw_rate(snap, None),
                                pos_ned_m=(start[0], start[1], z))
        target = self.target
        if target is None:
            return FlightDemand(DemandKind.POSITION, yaw_rate_rad_s=self._yaw_rate(snap, None),
                                pos_ned_m=self._hold_pos)
        timed_out = t - self.target_t_s > self.p["GUID_TIMEOUT"]
        if timed_out and self._yaw_mode in (_YawMode.RATE, _YawMode.ANGLE_RATE):
            self._yaw_mode = _YawMode.HOLD  # mode_guided.cpp: "stop rotating"
        if target.kind is TargetKind.VELOCITY:
            vel = (0.0, 0.0, 0.0) if timed_out else target.vel_ned_m_s
            assert vel is not None
            self._descent_demanded = vel[2] > 0.0
            return FlightDemand(DemandKind.VELOCITY, vel, self._yaw_rate(snap, vel))
        assert target.pos_ned_m is not None
        self._descent_demanded = target.pos_ned_m[2] > snap.pos_ned_m[2] + 0.2
        return FlightDemand(DemandKind.POSITION, yaw_rate_rad_s=self._yaw_rate(
            snap, None if timed_out else target.vel_ned_m_s), pos_ned_m=target.pos_ned_m)

    def _rtl_demand(self, snap: VehicleSnapshot) -> FlightDemand:
        home = self.home_ned_m or self._hold_pos
        pos = snap.pos_ned_m
        stage = self._rtl_stage
        if stage is _RtlStage.CLIMB:
            if pos[2] <= self._rtl_z + 0.5:
                self._rtl_stage = _RtlStage.RETURN
            return FlightDemand(DemandKind.POSITION,
                                pos_ned_m=(self._hold_pos[0], self._hold_pos[1], self._rtl_z))
        if stage is _RtlStage.RETURN:
            if math.hypot(pos[0] - home[0], pos[1] - home[1]) < RTL_ARRIVE_M:
                self._rtl_stage = _RtlStage.LOITER
                self._rtl_t = snap.t_s
            return FlightDemand(DemandKind.POSITION, pos_ned_m=(home[0], home[1], self._rtl_z))
        if stage is _RtlStage.LOITER:
            if snap.t_s - self._rtl_t >= self.p["RTL_LOIT_TIME"] / 1000.0:
                self._rtl_stage = _RtlStage.FINAL
            return FlightDemand(DemandKind.POSITION, pos_ned_m=(home[0], home[1], self._rtl_z))
        final_alt = self.p["RTL_ALT_FINAL"] / 100.0
        if final_alt > 0:
            return FlightDemand(DemandKind.POSITION,
                                pos_ned_m=(home[0], home[1], home[2] - final_alt))
        self._descent_demanded = True
        return FlightDemand(DemandKind.LAND)

    def _land_detector(self, snap: VehicleSnapshot) -> None:
        if self.land_complete:
            self._landed_since = None
            return
        speed = math.sqrt(sum(v * v for v in snap.vel_ned_m_s))
        if snap.touching and self._descent_demanded and speed < LAND_DETECTOR_SPEED_MAX_M_S:
            if self._landed_since is None:
                self._landed_since = snap.t_s
            elif snap.t_s - self._landed_since >= LAND_DETECTOR_TRIGGER_S:
                self.land_complete = True
                self._landed_since = None
                self._disarm_since = snap.t_s
                self._event("fcu.landed", mode=self.mode.name, on_cable=snap.contact_part != 0
                            or snap.perched)
        else:
            self._landed_since = None

    def _auto_disarm(self, snap: VehicleSnapshot) -> None:
        if not self.armed:
            return
        landing_mode = self.mode is CopterMode.LAND or (
            self.mode is CopterMode.RTL and self._rtl_stage is _RtlStage.FINAL)
        if self.land_complete and landing_mode:
            self._disarm("landed")
            return
        delay = self.p["DISARM_DELAY"]
        s = self.rc.sticks(snap.t_s)
        thr_low = s.throttle <= 0.0 if MODE_TABLE[self.mode].manual_throttle else s.climb <= 0
        if not self.land_complete or not thr_low or self._takeoff is not None:
            self._disarm_since = snap.t_s
            return
        if self._disarm_since is None:
            self._disarm_since = snap.t_s
        if delay > 0 and snap.t_s - self._disarm_since >= delay:
            self._disarm("disarm_delay")

    def _crash_check(self, snap: VehicleSnapshot) -> None:
        if not self.armed or self.land_complete or not self.p["FS_CRASH_CHECK"]:
            self._tilt_since = None
            return
        tilt = math.acos(max(-1.0, min(1.0, math.cos(snap.roll_rad) * math.cos(snap.pitch_rad))))
        if tilt > CRASH_TILT_RAD or snap.diverged:
            if self._tilt_since is None:
                self._tilt_since = snap.t_s
            elif snap.t_s - self._tilt_since >= CRASH_TRIGGER_S:
                self._text(Severity.EMERGENCY,
                           f"Crash: Disarming: AngErr={math.degrees(tilt):.0f}>30")
                self._disarm("crash")
        else:
            self._tilt_since = None

    def _gcs_failsafe_check(self, snap: VehicleSnapshot) -> None:
        action = int(self.p["FS_GCS_ENABLE"])
        if (action == 0 or self._gcs_failsafe or self._gcs_heartbeat_t is None
                or self.land_complete):
            return
        if snap.t_s - self._gcs_heartbeat_t < self.p["FS_GCS_TIMEOUT"]:
            return
        self._gcs_failsafe = True
        pilot_mode = self.mode in (CopterMode.STABILIZE, CopterMode.ALT_HOLD,
                                   CopterMode.LOITER)
        if pilot_mode and int(self.p["FS_OPTIONS"]) & 16:
            self._text(Severity.WARNING, "GCS Failsafe - Continuing Pilot Control")
            return
        self._text(Severity.CRITICAL, "GCS Failsafe")
        self._event("fcu.failsafe", kind="gcs", action=action)
        target = CopterMode.LAND if action in (4, 5, 7) else CopterMode.RTL
        if not self.request_mode(target, snap, reason="gcs_failsafe"):
            self.request_mode(CopterMode.LAND, snap, reason="gcs_failsafe")
