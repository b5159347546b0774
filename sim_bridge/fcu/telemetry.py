"""Outgoing telemetry: vehicle state (SI) → ArduPilot-shaped MAVLink messages.

``Telemetry.build(msg_id)`` makes one message from the latest snapshot and flight logic;
``SUPPORTED`` lists what it can build. Wire units come from ``wire`` helpers only. Field
choices follow ArduPilot (``GCS_Common.cpp``): GLOBAL_POSITION_INT altitudes in mm
(AMSL and above home), headings in cdeg, BATTERY_STATUS with the pack voltage in the
first cell, SYS_STATUS sensor bits including ``PREARM_CHECK`` (MAVSDK reads it as
"armable"), EKF_STATUS_REPORT flags 0x33F (831) once the GPS is in use, WIND the
direction the wind comes *from*.

``WindEstimate`` is the advisory EKF wind: a 5 s low-pass of the true wind, updated only
in flight and only with drag fusion configured (``EK3_DRAG_BCOEF_X/Y`` > 0); without it a
multirotor's EKF does not estimate wind and WIND reports zero, as ArduPilot's does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sim_bridge.fcu import wire
from sim_bridge.fcu.autopilot import Autopilot
from sim_bridge.fcu.modes import MODE_TABLE
from sim_bridge.fcu.params import ParamStore
from sim_bridge.fcu.state import DemandKind, VehicleSnapshot
from sim_bridge.fcu.wire import mavlink as mav

__all__ = ["SUPPORTED", "GeoOrigin", "Telemetry", "WindEstimate"]

FIRMWARE_VERSION = (4, 5, 7)
GIT_HASH = b"linelndr"

EKF_GOOD_FLAGS = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT
                  | mav.EKF_POS_HORIZ_REL | mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS
                  | mav.EKF_PRED_POS_HORIZ_REL | mav.EKF_PRED_POS_HORIZ_ABS)
EKF_NO_GPS_FLAGS = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_VERT | mav.EKF_POS_VERT_ABS
                    | mav.EKF_CONST_POS_MODE)

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
            | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY
            | mav.MAV_SYS_STATUS_PREARM_CHECK)

CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT)


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where the EKF origin is on the Earth (the vehicle's boot position)."""

    lat_deg: float = -35.363261
    lon_deg: float = 149.165230
    alt_amsl_m: float = 584.0


class WindEstimate:
    """Advisory EKF wind (module docstring), NED air velocity m/s."""

    TAU_S = 5.0

    def __init__(self) -> None:
        self.wind_ned_m_s = (0.0, 0.0, 0.0)
        self._t: float | None = None

    def update(self, snap: VehicleSnapshot, *, flying: bool, drag_fusion: bool) -> None:
        """Low-pass the true wind while flying with drag fusion."""
        if self._t is None:
            self._t = snap.t_s
        dt = max(snap.t_s - self._t, 0.0)
        self._t = snap.t_s
        if not (flying and drag_fusion):
            if not drag_fusion:
                self.wind_ned_m_s = (0.0, 0.0, 0.0)
            return
        a = 1.0 - math.exp(-dt / self.TAU_S)
        self.wind_ned_m_s = tuple(  # type: ignore[assignment]
            e + a * (w - e) for e, w in zip(self.wind_ned_m_s, snap.wind_ned_m_s, strict=True))


def _version_int(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL


class Telemetry:
    """Builds telemetry messages from the FCU state (one shared encoder factory)."""

    def __init__(self, autopilot: Autopilot, params: ParamStore, origin: GeoOrigin,
                 wind: WindEstimate, *, epoch_unix_s: float = 0.0) -> None:
        self.ap = autopilot
        self.p = params
        self.origin = origin
        self.wind = wind
        self.epoch_unix_s = epoch_unix_s
        self.factory = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.snap: VehicleSnapshot | None = None
        self._builders: dict[int, Callable[[VehicleSnapshot], Any]] = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mav.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            mav.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            mav.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
            mav.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mav.MAVLINK_MSG_ID_WIND: self.wind_msg,
            mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status_report,
            mav.MAVLINK_MSG_ID_VIBRATION: self.vibration,
            mav.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
        }

    @property
    def supported(self) -> frozenset[int]:
        """Message ids this can build."""
        return frozenset(self._builders)

    def build(self, msg_id: int) -> Any | None:
        """The message ``msg_id`` for the latest snapshot, or None if it cannot be sent now."""
        if self.snap is None:
            return None
        builder = self._builders.get(msg_id)
        return None if builder is None else builder(self.snap)

    # ---- geometry helpers --------------------------------------------------------------

    def geodetic(self, pos_ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """EKF-frame NED → (lat_deg, lon_deg, alt_amsl_m)."""
        o = self.origin
        return wire.ned_to_geodetic(o.lat_deg, o.lon_deg, o.alt_amsl_m, *pos_ned_m)

    def _boot_ms(self, snap: VehicleSnapshot) -> int:
        return wire.ms(snap.t_s)

    # ---- builders ----------------------------------------------------------------------

    def heartbeat(self, snap: VehicleSnapshot) -> Any:
        ap = self.ap
        base = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
                | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
        if MODE_TABLE[ap.mode].guided_flag:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY
        return self.factory.heartbeat_encode(mav.MAV_TYPE_OCTOROTOR,
                                             mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                             int(ap.mode), status, 3)

    def sys_status(self, snap: VehicleSnapshot) -> Any:
        # ArduPilot reports the fence healthy whenever it is not breached, present or not
        health = _SENSORS | mav.MAV_SYS_STATUS_GEOFENCE
        if not self.ap.gps_locked:
            health &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
        if self.ap.prearm_failure(snap) is not None:
            health &= ~mav.MAV_SYS_STATUS_PREARM_CHECK
        return self.factory.sys_status_encode(
            _SENSORS, _SENSORS, health, 120,
            wire.clamp_int(snap.battery_voltage_v * 1e3, *wire.UINT16),
            wire.clamp_int(snap.battery_current_a * 1e2, -1, 32767, nan=-1),
            wire.clamp_int(snap.battery_remaining_pct, -1, 100, nan=-1), 0, 0, 0, 0, 0, 0)

    def system_time(self, snap: VehicleSnapshot) -> Any:
        unix = self.epoch_unix_s + snap.t_s if self.ap.gps_locked else 0.0
        return self.factory.system_time_encode(wire.us(unix), self._boot_ms(snap))

    def gps_raw_int(self, snap: VehicleSnapshot) -> Any:
        lat, lon, alt = self.geodetic(snap.pos_ned_m)
        vn, ve, _ = snap.vel_ned_m_s
        locked = self.ap.gps_locked
        return self.factory.gps_raw_int_encode(
            wire.us(snap.t_s), mav.GPS_FIX_TYPE_3D_FIX if locked else mav.GPS_FIX_TYPE_NO_FIX,
            wire.deg_e7(lat) if locked else 0, wire.deg_e7(lon) if locked else 0,
            wire.mm(alt) if locked else 0, 70 if locked else 9999, 110 if locked else 9999,
            wire.clamp_int(math.hypot(vn, ve) * 100.0, 0, 65534, nan=65535),
            wire.cdeg(math.atan2(ve, vn)), 12 if locked else 0, wire.mm(alt), 300, 500, 200, 0)

    def attitude(self, snap: VehicleSnapshot) -> Any:
        p, q, r = snap.rate_frd_rad_s
        return self.factory.attitude_encode(self._boot_ms(snap), snap.roll_rad, snap.pitch_rad,
                                            snap.yaw_rad, p, q, r)

    def attitude_quaternion(self, snap: VehicleSnapshot) -> Any:
        w, x, y, z = snap.q_ned_frd
        p, q, r = snap.rate_frd_rad_s
        return self.factory.attitude_quaternion_encode(self._boot_ms(snap), w, x, y, z, p, q, r)

    def local_position_ned(self, snap: VehicleSnapshot) -> Any:
        x, y, z = snap.pos_ned_m
        vx, vy, vz = snap.vel_ned_m_s
        return self.factory.local_position_ned_encode(self._boot_ms(snap), x, y, z, vx, vy, vz)

    def _rel_alt_m(self, snap: VehicleSnapshot) -> float:
        home = self.ap.home_ned_m or (0.0, 0.0, 0.0)
        return home[2] - snap.pos_ned_m[2]

    def global_position_int(self, snap: VehicleSnapshot) -> Any:
        lat, lon, alt = self.geodetic(snap.pos_ned_m)
        vx, vy, vz = snap.vel_ned_m_s
        return self.factory.global_position_int_encode(
            self._boot_ms(snap), wire.deg_e7(lat), wire.deg_e7(lon), wire.mm(alt),
            wire.mm(self._rel_alt_m(snap)), wire.cm_s(vx), wire.cm_s(vy), wire.cm_s(vz),
            wire.cdeg(snap.yaw_rad))

    def servo_output_raw(self, snap: VehicleSnapshot) -> Any:
        pwm = [wire.clamp_int(v, *wire.UINT16) for v in snap.pwm_us[:8]]
        pwm += [0] * (8 - len(pwm))
        return self.factory.servo_output_raw_encode(wire.us(snap.t_s) & 0xFFFFFFFF, 0, *pwm)

    def rc_channels(self, snap: VehicleSnapshot) -> Any:
        ch = self.ap.rc.channels(snap.t_s)
        return self.factory.rc_channels_encode(self._boot_ms(snap), 16, *ch, 65535, 65535, 255)

    def vfr_hud(self, snap: VehicleSnapshot) -> Any:
        vn, ve, vd = snap.vel_ned_m_s
        wn, we, wd = snap.wind_ned_m_s
        air = math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2)
        heading = wire.clamp_int(math.degrees(snap.yaw_rad) % 360.0, 0, 359)
        throttle = wire.clamp_int(snap.throttle * 100.0, 0, 100)
        _, _, alt = self.geodetic(snap.pos_ned_m)
        return self.factory.vfr_hud_encode(air, math.hypot(vn, ve), heading, throttle, alt, -vd)

    def position_target_local_ned(self, snap: VehicleSnapshot) -> Any:
        d = self.ap.demand
        if d.kind is DemandKind.VELOCITY:
            mask = 0b0101_1100_0111
        elif d.kind is DemandKind.POSITION:
            mask = 0b0101_1111_1000
        else:
            mask = 0b1111_1111_1111
        return self.factory.position_target_local_ned_encode(
            self._boot_ms(snap), mav.MAV_FRAME_LOCAL_NED, mask, *d.pos_ned_m, *d.vel_ned_m_s,
            0.0, 0.0, 0.0, 0.0, d.yaw_rate_rad_s)

    def battery_status(self, snap: VehicleSnapshot) -> Any:
        volt = wire.clamp_int(snap.battery_voltage_v * 1e3, 0, 65534)
        cells = [volt] + [65535] * 9
        if snap.battery_voltage_v < self.p["BATT_CRT_VOLT"]:
            charge = mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif snap.battery_voltage_v < self.p["BATT_LOW_VOLT"]:
            charge = mav.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = mav.MAV_BATTERY_CHARGE_STATE_OK
        current = max(snap.battery_current_a, 0.1)
        remaining_mah = max(self.p["BATT_CAPACITY"] - snap.battery_consumed_mah, 0.0)
        time_left = wire.clamp_int(remaining_mah / 1000.0 / current * 3600.0, 0, 2**31 - 1)
        energy_hj = snap.battery_consumed_mah / 1000.0 * snap.battery_voltage_v * 36.0
        return self.factory.battery_status_encode(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            wire.clamp_int(snap.battery_current_a * 1e2, -1, 32767, nan=-1),
            wire.clamp_int(snap.battery_consumed_mah, *wire.INT32),
            wire.clamp_int(energy_hj, *wire.INT32),
            wire.clamp_int(snap.battery_remaining_pct, -1, 100, nan=-1), time_left, charge)

    def autopilot_version(self, snap: VehicleSnapshot) -> Any:
        ver = _version_int(*FIRMWARE_VERSION)
        return self.factory.autopilot_version_encode(
            CAPABILITIES, ver, 0, 0, 0, list(GIT_HASH), [0] * 8, [0] * 8, 0, 0, 0)

    def wind_msg(self, snap: VehicleSnapshot) -> Any:
        wn, we, wd = self.wind.wind_ned_m_s
        speed = math.hypot(wn, we)
        direction = math.degrees(math.atan2(-we, -wn)) % 360.0 if speed > 0 else 0.0
        return self.factory.wind_encode(direction, speed, wd)

    def ekf_status_report(self, snap: VehicleSnapshot) -> Any:
        locked = self.ap.gps_locked
        flags = EKF_GOOD_FLAGS if locked else EKF_NO_GPS_FLAGS
        jitter = min(math.sqrt(sum(a * a for a in snap.accel_ned_m_s2)) * 0.01, 0.2)
        return self.factory.ekf_status_report_encode(
            flags, 0.02 + jitter, 0.01 + jitter if locked else 0.0, 0.01 + jitter, 0.02, 0.0,
            0.0)

    def vibration(self, snap: VehicleSnapshot) -> Any:
        level = 3.0 if self.ap.armed else 0.05
        return self.factory.vibration_encode(wire.us(snap.t_s), level, level, level * 1.3,
                                             0, 0, 0)

    def home_position(self, snap: VehicleSnapshot) -> Any | None:
        home = self.ap.home_ned_m
        if home is None:
            return None
        lat, lon, alt = self.geodetic(home)
        return self.factory.home_position_encode(
            wire.deg_e7(lat), wire.deg_e7(lon), wire.mm(alt), *home, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, wire.us(snap.t_s))

    def gps_global_origin(self, snap: VehicleSnapshot) -> Any | None:
        if not self.ap.gps_locked:
            return None
        o = self.origin
        return self.factory.gps_global_origin_encode(
            wire.deg_e7(o.lat_deg), wire.deg_e7(o.lon_deg), wire.mm(o.alt_amsl_m),
            wire.us(snap.t_s))

    def extended_sys_state(self, snap: VehicleSnapshot) -> Any:
        return self.factory.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED,
                                                      self.ap.landed_state)


SUPPORTED: frozenset[int] = frozenset({
    mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT, mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    mav.MAVLINK_MSG_ID_RC_CHANNELS, mav.MAVLINK_MSG_ID_VFR_HUD,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, mav.MAVLINK_MSG_ID_BATTERY_STATUS,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MAVLINK_MSG_ID_WIND,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_VIBRATION,
    mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
})
"""Every message id ``Telemetry`` builds (streamable and requestable)."""
