"""The start checklist: may a landing start now? Pure: values in, items out.

Every item has a value, a limit and a verdict; a start request is refused, with the
failing items' texts as reasons, unless every item passes. The service evaluates it on
each request and shows it live on the panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.api import CheckItem

__all__ = ["ChecklistInputs", "ChecklistLimits", "evaluate"]


@dataclass(frozen=True, slots=True)
class ChecklistLimits:
    """The limits (from the settings and the gating table)."""

    heartbeat_timeout_s: float
    telemetry_stale_s: float
    rc_stale_s: float
    min_flying_height_m: float
    ekf_max_variance: float
    ekf_required_flags: int
    max_cable_age_s: float
    max_wind_m_s: float
    allowed_modes: tuple[str, ...]
    min_attitude_rate_hz: float
    require_ready_zone: bool
    ready_zone: tuple[float, float, float, float]
    """(y_min, y_max, h_min, h_max), m."""
    min_success_probability: float
    max_recent_overruns: int = 5
    """As many overruns within the watchdog window abort a landing: refuse to start."""


@dataclass(frozen=True, slots=True)
class ChecklistInputs:
    """The current values (NaN / None where unknown)."""

    idle: bool
    loop_running: bool
    loop_overruns_recent: int
    mavlink_connected: bool
    heartbeat_age_s: float
    mode: str
    armed: bool
    in_air: bool | None
    height_above_home_m: float
    ekf_flags: int | None
    ekf_max_variance: float
    ekf_age_s: float
    telemetry_age_s: float
    attitude_rate_hz: float
    rc_age_s: float
    mqtt_connected: bool
    publisher_online: bool | None
    cable_tracked: bool
    cable_conductor: int | None
    cable_age_s: float
    cable_plausible: bool
    y_m: float
    h_m: float
    wind_m_s: float
    success_low: float | None


def _item(name: str, passed: bool, value: float | str | bool | None,
          limit: float | str | bool | None, text: str) -> CheckItem:
    if isinstance(value, float) and not math.isfinite(value):
        value = None
    return CheckItem(name=name, passed=bool(passed), value=value, limit=limit, text=text)


def _fmt(v: float, unit: str) -> str:
    return "unknown" if not math.isfinite(v) else f"{v:.2f} {unit}"


def evaluate(x: ChecklistInputs, lim: ChecklistLimits) -> list[CheckItem]:
    """Every checklist item, in display order."""
    items = [
        _item("idle", x.idle, x.idle, True,
              "no landing in progress" if x.idle else "a landing is already in progress"),
        _item("control_loop", x.loop_running and x.loop_overruns_recent < lim.max_recent_overruns,
              x.loop_overruns_recent, lim.max_recent_overruns,
              "control loop running" if x.loop_running and x.loop_overruns_recent
              < lim.max_recent_overruns
              else f"control loop unhealthy ({x.loop_overruns_recent} recent overruns)"),
        _item("heartbeat", x.mavlink_connected and x.heartbeat_age_s <= lim.heartbeat_timeout_s,
              x.heartbeat_age_s, lim.heartbeat_timeout_s,
              f"autopilot heartbeat {_fmt(x.heartbeat_age_s, 's')} old"),
        _item("armed", x.armed, x.armed, True,
              "armed" if x.armed else "the vehicle is not armed"),
        _item("flying", x.in_air is not False and x.height_above_home_m >= lim.min_flying_height_m,
              x.height_above_home_m, lim.min_flying_height_m,
              ("flying" if x.in_air is not False else "the autopilot reports it is not in the "
               "air") + f", {_fmt(x.height_above_home_m, 'm')} above home"),
        _item("mode", x.mode in lim.allowed_modes, x.mode, ",".join(lim.allowed_modes),
              f"flight mode {x.mode}" + ("" if x.mode in lim.allowed_modes
                                          else " does not allow a start")),
        _item("ekf", x.ekf_flags is not None and (x.ekf_flags & lim.ekf_required_flags)
              == lim.ekf_required_flags and x.ekf_max_variance < lim.ekf_max_variance
              and x.ekf_age_s <= 3.0, x.ekf_max_variance, lim.ekf_max_variance,
              "EKF healthy" if x.ekf_flags is not None else "no EKF_STATUS_REPORT"),
        _item("telemetry", x.telemetry_age_s <= lim.telemetry_stale_s
              and x.attitude_rate_hz >= lim.min_attitude_rate_hz, x.telemetry_age_s,
              lim.telemetry_stale_s,
              f"attitude/position {_fmt(x.telemetry_age_s, 's')} old, ATTITUDE at "
              f"{x.attitude_rate_hz:.0f} Hz (needs {lim.min_attitude_rate_hz:.0f})"),
        _item("rc", x.rc_age_s <= lim.rc_stale_s, x.rc_age_s, lim.rc_stale_s,
              f"pilot sticks (RC_CHANNELS) {_fmt(x.rc_age_s, 's')} old"),
        _item("mqtt", x.mqtt_connected and x.publisher_online is not False, x.mqtt_connected, True,
              "cable feed connected" if x.mqtt_connected and x.publisher_online is not False
              else ("LiDAR publisher offline" if x.mqtt_connected else "MQTT broker disconnected")),
        _item("cable", x.cable_tracked and x.cable_plausible
              and x.cable_age_s <= lim.max_cable_age_s, x.cable_age_s, lim.max_cable_age_s,
              (f"conductor {x.cable_conductor} tracked, pose {_fmt(x.cable_age_s, 's')} old"
               if x.cable_tracked else "no conductor tracked")
              + ("" if x.cable_plausible else "; the feed is implausible (frozen?)")),
    ]
    y0, y1, h0, h1 = lim.ready_zone
    inside = y0 <= x.y_m <= y1 and h0 <= x.h_m <= h1
    items.append(_item(
        "ready_zone", inside or not lim.require_ready_zone,
        f"y {_fmt(x.y_m, 'm')}, h {_fmt(x.h_m, 'm')}",
        f"y {y0}..{y1} m, h {h0}..{h1} m",
        "inside the ready-to-align zone" if inside else "outside the ready-to-align zone"))
    items.append(_item("wind", x.wind_m_s <= lim.max_wind_m_s, x.wind_m_s, lim.max_wind_m_s,
                       f"wind {_fmt(x.wind_m_s, 'm/s')} (limit {lim.max_wind_m_s:.2f})"))
    if lim.min_success_probability > 0.0:
        low = x.success_low
        items.append(_item(
            "success", low is not None and low >= lim.min_success_probability,
            low, lim.min_success_probability,
            "no success data for this state and wind" if low is None
            else f"probability of success at least {low:.2f} (95 % lower bound)"))
    return items
