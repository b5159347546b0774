"""COMMAND_LONG / COMMAND_INT handlers of the fake FCU, as a table (``COMMANDS``).

Each handler takes the endpoint, the link the command came on and the normalised
``Command``, and returns the MAV_RESULT the endpoint ACKs with; a command not in the
table is ACKed UNSUPPORTED. Parameters are validated here (finite, integral where an id,
in range); NaN in a parameter the command does not use is fine (MAVSDK sends NaN for
"unset").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim_bridge.fcu.autopilot import FORCE_MAGIC, MavResult
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.streams import rate_from_interval_us
from sim_bridge.fcu.wire import mavlink as mav

if TYPE_CHECKING:
    from sim_bridge.fcu.endpoint import FcuEndpoint, Link

__all__ = ["COMMANDS", "Command", "Handler", "set_mode"]

MAX_MSG_ID = 16_777_215
"""MAVLink 2 message ids are 24 bits."""
MAX_INTERVAL_MSG_ID = 65_535
"""MESSAGE_INTERVAL.message_id is a uint16: larger ids cannot be answered."""


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG and COMMAND_INT, normalised (params 5-7 float; x, y raw for INT)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int
    src: tuple[int, int]


Handler = Callable[["FcuEndpoint", "Link", Command], int]


def cmd_arm_disarm(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    p1, p2 = cmd.params[0], cmd.params[1]
    force = p2 == FORCE_MAGIC
    if p1 == 1.0:
        return fcu.autopilot.request_arm(fcu.snapshot, force=force)
    if p1 == 0.0:
        return fcu.autopilot.request_disarm(fcu.snapshot, force=force)
    return MavResult.UNSUPPORTED


def set_mode(fcu: FcuEndpoint, base_mode: float, custom_mode: float) -> int:
    """DO_SET_MODE and SET_MODE (``GCS_MAVLINK::_set_mode_common``): only custom modes;
    a base mode without ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` is DENIED (invalid
    parameters; the safety-switch form, base mode 128, is not modelled and DENIED too),
    a mode the vehicle will not enter is FAILED."""
    if not (math.isfinite(base_mode) and math.isfinite(custom_mode)):
        return MavResult.DENIED
    if custom_mode != int(custom_mode) or not 0 <= custom_mode <= 2**32 - 1:
        return MavResult.DENIED
    if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return MavResult.DENIED
    ok = fcu.autopilot.request_mode(int(custom_mode), fcu.snapshot)
    return MavResult.ACCEPTED if ok else MavResult.FAILED


def cmd_set_mode(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    return set_mode(fcu, cmd.params[0], cmd.params[1])


def cmd_mode(mode: CopterMode) -> Handler:
    """A command that only changes the mode (NAV_LAND, NAV_RETURN_TO_LAUNCH, ...)."""
    def handler(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
        ok = fcu.autopilot.request_mode(int(mode), fcu.snapshot)
        return MavResult.ACCEPTED if ok else MavResult.FAILED
    return handler


def cmd_takeoff(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    return fcu.autopilot.request_takeoff(cmd.params[6], fcu.snapshot)


def cmd_condition_yaw(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    angle, _, direction, relative = cmd.params[:4]
    if fcu.autopilot.mode is not CopterMode.GUIDED:
        return MavResult.FAILED
    if not all(math.isfinite(v) for v in (angle, direction, relative)) or abs(angle) > 360:
        return MavResult.DENIED
    yaw = math.radians(angle)
    if relative:
        yaw = fcu.snapshot.yaw_rad + (yaw if direction >= 0 else -yaw)
    fcu.autopilot.set_yaw_target(yaw)
    return MavResult.ACCEPTED


def cmd_set_home(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    if cmd.params[0] == 1.0:
        fcu.autopilot.set_home(fcu.snapshot.pos_ned_m)
        return MavResult.ACCEPTED
    return MavResult.UNSUPPORTED


def msg_id_param(value: float) -> int | None:
    if not math.isfinite(value) or value != int(value) or not 0 <= value <= MAX_MSG_ID:
        return None
    return int(value)


def cmd_set_message_interval(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    msg_id = msg_id_param(cmd.params[0])
    interval_us = cmd.params[1]
    if msg_id is None or not math.isfinite(interval_us):
        return MavResult.DENIED
    t = fcu.snapshot.t_s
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


def cmd_get_message_interval(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    """``GCS_MAVLINK::handle_command_get_message_interval``: MESSAGE_INTERVAL with the
    interval (−1 when not streamed); for a message this FCU does not build, interval 0
    and FAILED. An id above 65535 does not fit MESSAGE_INTERVAL's uint16 field: FAILED
    with no reply (ArduPilot also sends one with the id truncated to 16 bits, which
    answers for a different message; that is not copied)."""
    msg_id = msg_id_param(cmd.params[0])
    if msg_id is None:
        return MavResult.DENIED
    if msg_id > MAX_INTERVAL_MSG_ID:
        return MavResult.FAILED
    fcu._send(link, fcu.telemetry.factory.message_interval_encode(
        msg_id, link.scheduler.interval_us(msg_id)))
    return MavResult.ACCEPTED if msg_id in link.scheduler.supported else MavResult.FAILED


def cmd_request_message(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    msg_id = msg_id_param(cmd.params[0])
    if msg_id is None:
        return MavResult.DENIED
    msg = fcu.telemetry.build(msg_id)
    if msg is None:
        return MavResult.FAILED
    fcu._send(link, msg)
    return MavResult.ACCEPTED


def cmd_request_capabilities(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    fcu._send(link, fcu.telemetry.autopilot_version(fcu.snapshot))
    return MavResult.ACCEPTED


def cmd_get_home(fcu: FcuEndpoint, link: Link, cmd: Command) -> int:
    msg = fcu.telemetry.home_position(fcu.snapshot)
    if msg is None:
        return MavResult.FAILED
    fcu._send(link, msg)
    return MavResult.ACCEPTED


COMMANDS: dict[int, Handler] = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm_disarm,
    mav.MAV_CMD_DO_SET_MODE: cmd_set_mode,
    mav.MAV_CMD_NAV_TAKEOFF: cmd_takeoff,
    mav.MAV_CMD_NAV_LAND: cmd_mode(CopterMode.LAND),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_mode(CopterMode.RTL),
    mav.MAV_CMD_NAV_LOITER_UNLIM: cmd_mode(CopterMode.LOITER),
    mav.MAV_CMD_CONDITION_YAW: cmd_condition_yaw,
    mav.MAV_CMD_DO_SET_HOME: cmd_set_home,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_set_message_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: cmd_get_message_interval,
    mav.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_request_capabilities,
    mav.MAV_CMD_GET_HOME_POSITION: cmd_get_home,
}
"""MAV_CMD → handler; everything else is UNSUPPORTED."""
