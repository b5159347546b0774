"""The fake ArduPilot Copter's MAVLink side, sans-IO: bytes in → actions, state → bytes out.

``FcuEndpoint`` owns the flight logic (``Autopilot``), the parameters, the telemetry
builders and any number of ``Link`` s (one per TCP client or UDP peer; each has its own
parser, sequence numbers and message intervals). The shell calls:

* ``open_link(name)`` / ``close_link(link)`` as peers come and go;
* ``receive(link, data)`` with whatever bytes arrived (any split, any garbage);
* ``tick(snapshot)`` once per world step: flight logic, then the messages due;
* ``data_to_send(link)`` to collect the bytes for that peer.

Nothing here reads a clock: time is the snapshot's ``t_s`` (simulation seconds). Every
refused input is counted in ``counters`` (``FcuEndpoint.counters``: semantic rejections;
``Link.codec.counters``: framing), and nothing a peer sends can raise out of
``receive``. Commands always get a COMMAND_ACK on the link they came from, UNSUPPORTED
for unknown ones. Heartbeats and anything else from other systems are never taken as
commands; messages addressed to another system are ignored. STATUSTEXT, PARAM_VALUE
after a set, HOME_POSITION after a change and HEARTBEAT after a mode or arming change
go to every link at once.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim_bridge.fcu.autopilot import FORCE_MAGIC, Autopilot, Event, MavResult, Severity
from sim_bridge.fcu.guided import Rejection, decode_position_target
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.params import ParamStore, SetOutcome
from sim_bridge.fcu.rc import manual_control_pwm
from sim_bridge.fcu.state import FlightDemand, VehicleSnapshot, resting_snapshot
from sim_bridge.fcu.streams import Scheduler, rate_from_interval_us
from sim_bridge.fcu.telemetry import GeoOrigin, Telemetry, WindEstimate
from sim_bridge.fcu.wire import Codec
from sim_bridge.fcu.wire import mavlink as mav

__all__ = ["Command", "FcuEndpoint", "Link"]

SYSTEM_ID = 1
COMPONENT_ID = 1
MAX_CMD_ID = 65535
MAX_MSG_ID = 16_777_215


@dataclass(slots=True)
class Link:
    """One peer: its codec, its message intervals, its pending output."""

    name: str
    codec: Codec
    scheduler: Scheduler
    out: bytearray = field(default_factory=bytearray)
    peers: set[tuple[int, int]] = field(default_factory=set)
    """(sysid, compid) seen on this link."""
    params_pending: list[int] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG and COMMAND_INT, normalised (params 5-7 float; x, y raw for INT)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int
    src: tuple[int, int]


class FcuEndpoint:
    """The fake FCU's protocol core (module docstring)."""

    def __init__(self, params: ParamStore, *, boot_mode: CopterMode = CopterMode.STABILIZE,
                 origin: GeoOrigin | None = None, epoch_unix_s: float = 0.0) -> None:
        self.params = params
        self.autopilot = Autopilot(params, boot_mode=boot_mode)
        self.wind_estimate = WindEstimate()
        self.telemetry = Telemetry(self.autopilot, params, origin or GeoOrigin(),
                                   self.wind_estimate, epoch_unix_s=epoch_unix_s)
        self.links: list[Link] = []
        self.counters: Counter[str] = Counter()
        self.events: list[Event] = []
        self.snapshot: VehicleSnapshot = resting_snapshot()
        self.telemetry.snap = self.snapshot
        self._state_key = self._heartbeat_key()
        self._handlers: dict[str, Callable[[Link, Any], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "MANUAL_CONTROL": self._on_manual_control,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "TIMESYNC": self._on_timesync,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "AUTOPILOT_VERSION_REQUEST": self._on_autopilot_version_request,
        }
        self._commands: dict[int, Callable[[Link, Command], int]] = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mav.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mav.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mav.MAV_CMD_NAV_LAND: self._cmd_mode(CopterMode.LAND),
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_mode(CopterMode.RTL),
            mav.MAV_CMD_NAV_LOITER_UNLIM: self._cmd_mode(CopterMode.LOITER),
            mav.MAV_CMD_CONDITION_YAW: self._cmd_condition_yaw,
            mav.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            mav.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mav.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            mav.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mav.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home,
        }

    # ---- links -------------------------------------------------------------------------

    def open_link(self, name: str) -> Link:
        """A new peer; it gets HEARTBEAT at 1 Hz and nothing else until it asks."""
        link = Link(name, Codec(SYSTEM_ID, COMPONENT_ID), Scheduler(self.telemetry.supported))
        self.links.append(link)
        return link

    def close_link(self, link: Link) -> None:
        """Forget a peer."""
        if link in self.links:
            self.links.remove(link)

    def data_to_send(self, link: Link) -> bytes:
        """The bytes waiting for ``link`` (and clears them)."""
        self._drain_params(link)
        data = bytes(link.out)
        link.out.clear()
        return data

    def _send(self, link: Link, msg: Any) -> None:
        link.out += link.codec.encode(msg)

    def _broadcast(self, msg: Any) -> None:
        for link in self.links:
            self._send(link, msg)

    def statustext(self, severity: int, text: str) -> None:
        """Broadcast a STATUSTEXT (≤ 50 characters) on every link."""
        self._broadcast(self.telemetry.factory.statustext_encode(
            severity, text[:50].encode("ascii", "replace")))

    # ---- the world step ----------------------------------------------------------------

    def tick(self, snapshot: VehicleSnapshot) -> FlightDemand:
        """Run the flight logic at ``snapshot.t_s`` and queue the telemetry due."""
        self.snapshot = snapshot
        self.telemetry.snap = snapshot
        demand = self.autopilot.update(snapshot)
        self.wind_estimate.update(
            snapshot, flying=not self.autopilot.land_complete,
            drag_fusion=self.params["EK3_DRAG_BCOEF_X"] > 0 and self.params[
                "EK3_DRAG_BCOEF_Y"] > 0)
        self._flush_autopilot()
        cache: dict[int, Any] = {}
        for link in self.links:
            for msg_id in link.scheduler.due(snapshot.t_s):
                if msg_id not in cache:
                    cache[msg_id] = self.telemetry.build(msg_id)
                if cache[msg_id] is not None:
                    self._send(link, cache[msg_id])
        return demand

    def _heartbeat_key(self) -> tuple[int, bool]:
        return int(self.autopilot.mode), self.autopilot.armed

    def _flush_autopilot(self) -> None:
        ap = self.autopilot
        for severity, text in ap.outbox:
            self.statustext(severity, text)
        ap.outbox.clear()
        home_changed = any(e.name == "fcu.home_set" for e in ap.events)
        self.events.extend(ap.events)
        ap.events.clear()
        key = self._heartbeat_key()
        if key != self._state_key:
            self._state_key = key
            self._broadcast(self.telemetry.heartbeat(self.snapshot))
        if home_changed:
            msg = self.telemetry.home_position(self.snapshot)
            if msg is not None:
                self._broadcast(msg)

    # ---- receiving ---------------------------------------------------------------------

    def receive(self, link: Link, data: bytes) -> None:
        """Handle whatever bytes arrived on ``link``; never raises for peer input."""
        for msg in link.codec.decode(data):
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
            link.peers.add(src)
            handler = self._handlers.get(msg.get_type())
            if handler is None:
                self.counters["msg_unhandled"] += 1
                continue
            try:
                handler(link, msg)
            except (ValueError, TypeError, OverflowError, KeyError) as exc:
                # a field no validator foresaw; refuse the message, keep the link
                self.counters["msg_handler_error"] += 1
                self.events.append(Event("fcu.input_error", self.snapshot.t_s,
                                         {"msg": msg.get_type(), "error": repr(exc)}))
        self._flush_autopilot()

    def _for_us(self, msg: Any, *, component: bool = True) -> bool:
        """Addressed to this vehicle (0 = broadcast); counts the rest."""
        ts = int(getattr(msg, "target_system", 0))
        tc = int(getattr(msg, "target_component", 0)) if component else 0
        if ts not in (0, SYSTEM_ID) or tc not in (0, COMPONENT_ID):
            self.counters["msg_other_target"] += 1
            return False
        return True

    def _from_gcs(self, msg: Any) -> bool:
        return int(msg.get_srcSystem()) == int(self.params["SYSID_MYGCS"])

    def _on_heartbeat(self, link: Link, msg: Any) -> None:
        if self._from_gcs(msg):
            self.autopilot.gcs_heartbeat(self.snapshot.t_s)

    # ---- parameters --------------------------------------------------------------------

    def _param_value(self, index: int) -> Any:
        name = self.params.names[index]
        spec = self.params.spec(name)
        return self.telemetry.factory.param_value_encode(
            name.encode("ascii"), float(self.params[name]), int(spec.type), len(self.params),
            index)

    def _drain_params(self, link: Link) -> None:
        for index in link.params_pending:
            self._send(link, self._param_value(index))
        link.params_pending.clear()

    def _on_param_request_list(self, link: Link, msg: Any) -> None:
        if self._for_us(msg):
            link.params_pending = list(range(len(self.params)))

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.split(b"\0", 1)[0].decode("ascii", "replace")
        return str(raw).split("\0", 1)[0]

    def _on_param_request_read(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(self.params):
                self.counters["param_bad_index"] += 1
                return
        else:
            name = self._param_name(msg.param_id)
            if name not in self.params:
                self.counters["param_unknown"] += 1
                return
            index = self.params.index_of(name)
        self._send(link, self._param_value(index))

    def _on_param_set(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg.param_id)
        value = float(msg.param_value)
        outcome, _ = self.params.set(name, value)
        if outcome is SetOutcome.UNKNOWN:
            self.counters["param_unknown"] += 1
            return
        index = self.params.index_of(name)
        if outcome is SetOutcome.OK:
            self.events.append(Event("fcu.param_set", self.snapshot.t_s,
                                     {"name": name, "value": self.params[name]}))
            msg_out = self._param_value(index)
            self._broadcast(msg_out)
            return
        self.counters[f"param_{outcome.name.lower()}"] += 1
        if outcome is SetOutcome.READ_ONLY:
            self.statustext(Severity.WARNING, f"Param write denied ({name})")
        else:
            why = outcome.value
            if outcome is SetOutcome.REJECTED:
                why = self.params.reason(name, value) or why
            self.statustext(Severity.WARNING, f"{name}: {why}")
        self._send(link, self._param_value(index))

    # ---- commands ----------------------------------------------------------------------

    def _ack(self, link: Link, cmd_id: int, result: int, src: tuple[int, int]) -> None:
        self._send(link, self.telemetry.factory.command_ack_encode(
            cmd_id, result, 0, 0, src[0], src[1]))

    def _on_command_long(self, link: Link, msg: Any) -> None:
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if not self._for_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(link, Command(int(msg.command), tuple(float(p) for p in params),  # type: ignore[arg-type]
                                    False, 0, src))

    def _on_command_int(self, link: Link, msg: Any) -> None:
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if not self._for_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._command(link, Command(int(msg.command), tuple(float(p) for p in params),  # type: ignore[arg-type]
                                    True, int(msg.frame), src))

    def _command(self, link: Link, cmd: Command) -> None:
        handler = self._commands.get(cmd.command)
        if handler is None:
            self.counters["cmd_unsupported"] += 1
            result = MavResult.UNSUPPORTED
        else:
            result = handler(link, cmd)
            if result != MavResult.ACCEPTED:
                self.counters[f"cmd_{cmd.command}_result_{result}"] += 1
        self._ack(link, cmd.command, result, cmd.src)

    def _cmd_arm_disarm(self, link: Link, cmd: Command) -> int:
        p1, p2 = cmd.params[0], cmd.params[1]
        force = p2 == FORCE_MAGIC
        if p1 == 1.0:
            return self.autopilot.request_arm(self.snapshot, force=force)
        if p1 == 0.0:
            return self.autopilot.request_disarm(self.snapshot, force=force)
        return MavResult.UNSUPPORTED

    def _set_mode(self, base_mode: float, custom_mode: float) -> int:
        if not (math.isfinite(base_mode) and math.isfinite(custom_mode)):
            return MavResult.DENIED
        if custom_mode != int(custom_mode) or not 0 <= custom_mode <= 2**32 - 1:
            return MavResult.DENIED
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.FAILED
        ok = self.autopilot.request_mode(int(custom_mode), self.snapshot)
        return MavResult.ACCEPTED if ok else MavResult.FAILED

    def _cmd_set_mode(self, link: Link, cmd: Command) -> int:
        return self._set_mode(cmd.params[0], cmd.params[1])

    def _cmd_mode(self, mode: CopterMode) -> Callable[[Link, Command], int]:
        def handler(link: Link, cmd: Command) -> int:
            ok = self.autopilot.request_mode(int(mode), self.snapshot)
            return MavResult.ACCEPTED if ok else MavResult.FAILED
        return handler

    def _cmd_takeoff(self, link: Link, cmd: Command) -> int:
        return self.autopilot.request_takeoff(cmd.params[6], self.snapshot)

    def _cmd_condition_yaw(self, link: Link, cmd: Command) -> int:
        angle, _, direction, relative = cmd.params[:4]
        if self.autopilot.mode is not CopterMode.GUIDED:
            return MavResult.FAILED
        if not all(math.isfinite(v) for v in (angle, direction, relative)) or abs(angle) > 360:
            return MavResult.DENIED
        yaw = math.radians(angle)
        if relative:
            yaw = self.snapshot.yaw_rad + (yaw if direction >= 0 else -yaw)
        self.autopilot.set_yaw_target(yaw)
        return MavResult.ACCEPTED

    def _cmd_set_home(self, link: Link, cmd: Command) -> int:
        if cmd.params[0] == 1.0:
            self.autopilot.set_home(self.snapshot.pos_ned_m)
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    @staticmethod
    def _msg_id(value: float) -> int | None:
        if not math.isfinite(value) or value != int(value) or not 0 <= value <= MAX_MSG_ID:
            return None
        return int(value)

    def _cmd_set_message_interval(self, link: Link, cmd: Command) -> int:
        msg_id = self._msg_id(cmd.params[0])
        interval_us = cmd.params[1]
        if msg_id is None or not math.isfinite(interval_us):
            return MavResult.DENIED
        t = self.snapshot.t_s
        sched = link.scheduler
        if interval_us == -1:
            ok = sched.set_interval(msg_id, None, t)
        elif interval_us == 0:
            ok = sched.set_default(msg_id, t)
        elif interval_us > 0:
            ok = sched.set_interval(msg_id, rate_from_interval_us(interval_us), t)
        else:
            return MavResult.DENIED
        return MavResult.ACCEPTED if ok else MavResult.FAILED

    def _cmd_get_message_interval(self, link: Link, cmd: Command) -> int:
        msg_id = self._msg_id(cmd.params[0])
        if msg_id is None:
            return MavResult.DENIED
        self._send(link, self.telemetry.factory.message_interval_encode(
            msg_id, link.scheduler.interval_us(msg_id)))
        return MavResult.ACCEPTED

    def _cmd_request_message(self, link: Link, cmd: Command) -> int:
        msg_id = self._msg_id(cmd.params[0])
        if msg_id is None:
            return MavResult.DENIED
        msg = self.telemetry.build(msg_id)
        if msg is None:
            return MavResult.FAILED
        self._send(link, msg)
        return MavResult.ACCEPTED

    def _cmd_request_capabilities(self, link: Link, cmd: Command) -> int:
        self._send(link, self.telemetry.autopilot_version(self.snapshot))
        return MavResult.ACCEPTED

    def _cmd_get_home(self, link: Link, cmd: Command) -> int:
        msg = self.telemetry.home_position(self.snapshot)
        if msg is None:
            return MavResult.FAILED
        self._send(link, msg)
        return MavResult.ACCEPTED

    def _on_set_mode(self, link: Link, msg: Any) -> None:
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if not self._for_us(msg, component=False):
            return
        result = self._set_mode(float(msg.base_mode), float(msg.custom_mode))
        if result != MavResult.ACCEPTED:
            self.counters["set_mode_refused"] += 1
        self._ack(link, mav.MAVLINK_MSG_ID_SET_MODE, result, src)

    def _on_autopilot_version_request(self, link: Link, msg: Any) -> None:
        if self._for_us(msg):
            self._send(link, self.telemetry.autopilot_version(self.snapshot))

    # ---- setpoints and sticks ----------------------------------------------------------

    def _on_position_target(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        ap = self.autopilot
        if ap.mode is not CopterMode.GUIDED:
            self.counters["setpoint_not_guided"] += 1
            return
        snap = self.snapshot
        result = decode_position_target(
            int(msg.coordinate_frame), int(msg.type_mask), (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate,
            pos_now_ned_m=snap.pos_ned_m, yaw_now_rad=snap.yaw_rad)
        if isinstance(result, Rejection):
            self.counters[result.value] += 1
            if result.stops_vehicle:
                ap.guided_stop(snap)
            return
        self.counters["setpoint_accepted"] += 1
        ap.guided_setpoint(result, snap.t_s)

    def _on_rc_override(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if not self._from_gcs(msg):
            self.counters["rc_not_from_gcs"] += 1
            return
        raw = [int(getattr(msg, f"chan{i}_raw")) for i in range(1, 19)]
        bad = self.autopilot.rc.apply_override_message(raw, self.snapshot.t_s)
        if bad:
            self.counters["rc_bad_value"] += bad

    def _on_manual_control(self, link: Link, msg: Any) -> None:
        if int(msg.target) != SYSTEM_ID:
            self.counters["msg_other_target"] += 1
            return
        if not self._from_gcs(msg):
            self.counters["rc_not_from_gcs"] += 1
            return
        x, y, z, r = int(msg.x), int(msg.y), int(msg.z), int(msg.r)
        in_range = (all(-1000 <= v <= 1000 or v == 32767 for v in (x, y, r))
                    and (0 <= z <= 1000 or z == 32767))
        if not in_range:
            self.counters["manual_control_out_of_range"] += 1
            return
        rc = self.autopilot.rc
        t = self.snapshot.t_s
        for rcmap, value, offset, scaler, rev in (
                ("RCMAP_ROLL", y, 1000, 2000, False), ("RCMAP_PITCH", x, 1000, 2000, True),
                ("RCMAP_THROTTLE", z, 0, 1000, False), ("RCMAP_YAW", r, 1000, 2000, False)):
            ch = rc.channel(rcmap)
            pwm = manual_control_pwm(value, offset, scaler, self.params[f"RC{ch}_MIN"],
                                     self.params[f"RC{ch}_MAX"], reversed_=rev)
            if pwm is not None:
                rc.set_override(ch, pwm, t)

    def _on_request_data_stream(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        rate = float(msg.req_message_rate) if int(msg.start_stop) else 0.0
        link.scheduler.set_stream(int(msg.req_stream_id), rate, self.snapshot.t_s)

    def _on_timesync(self, link: Link, msg: Any) -> None:
        if int(msg.tc1) != 0:
            return
        now_ns = int(self.snapshot.t_s * 1e9)
        self._send(link, self.telemetry.factory.timesync_encode(now_ns, int(msg.ts1)))

    def _on_mission_request_list(self, link: Link, msg: Any) -> None:
        if not self._for_us(msg):
            return
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        self._send(link, self.telemetry.factory.mission_count_encode(
            src[0], src[1], 0, int(getattr(msg, "mission_type", 0))))
