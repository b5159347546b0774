"""The pilot's radio: 16 RC channels, ground-station overrides, stick normalisation.

Without a transmitter the channels sit where ArduPilot SITL leaves them: 1500 µs,
throttle at 1000 µs. ``RC_CHANNELS_OVERRIDE`` and ``MANUAL_CONTROL`` (from the system id
``SYSID_MYGCS`` only, as ArduPilot) override channels (a MANUAL_CONTROL axis at
INT16_MAX releases its channel; 0 is a stick position); an override expires
``RC_OVERRIDE_TIME`` seconds after its last refresh and the channel returns to the
radio. Normalisation follows ``RC_Channel::norm_input_dz`` (roll, pitch, yaw in [−1, 1]
with the channel's dead zone) and ``get_pilot_desired_climb_rate`` (throttle around mid
stick with ``THR_DZ``). The flight-mode switch is ArduPilot's 6-position switch on
``FLTMODE_CH`` with a 0.2 s debounce; like ArduPilot it acts on a change of position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from sim_bridge.fcu.params import ParamStore

__all__ = ["INT16_MAX", "N_CHANNELS", "RcInput", "Sticks", "manual_control_pwm"]

N_CHANNELS = 16
UINT16_MAX = 65535
INT16_MAX = 32767
SWITCH_DEBOUNCE_S = 0.2


class Sticks(NamedTuple):
    """The pilot's sticks, normalised."""

    roll: float
    """[−1, 1], right positive."""
    pitch: float
    """[−1, 1], nose up (back stick, high PWM) positive."""
    yaw: float
    """[−1, 1], clockwise positive."""
    throttle: float
    """[0, 1], stick position (``control_in`` / 1000)."""
    climb: float
    """[−1, 1], climb demand around mid stick with THR_DZ (up positive)."""


def _norm_dz(pwm: float, lo: float, trim: float, hi: float, dz: float) -> float:
    if pwm < trim - dz:
        den = trim - lo - dz
        v = (pwm - (trim - dz)) / den if den > 0 else 0.0
    elif pwm > trim + dz:
        den = hi - trim - dz
        v = (pwm - (trim + dz)) / den if den > 0 else 0.0
    else:
        v = 0.0
    return min(max(v, -1.0), 1.0)


def switch_position(pwm: int) -> int | None:
    """ArduPilot's 6-position switch: 0..5, or None for an implausible pulse."""
    if pwm <= 900 or pwm >= 2200:
        return None
    for pos, top in enumerate((1231, 1361, 1491, 1621, 1750)):
        if pwm < top:
            return pos
    return 5


def manual_control_pwm(value: int, offset: int, scaler: int, lo: float, hi: float,
                       *, reversed_: bool = False) -> int:
    """``GCS_MAVLINK::manual_override``: the override for one MANUAL_CONTROL axis.

    INT16_MAX ("axis invalid") gives 0, which releases the channel back to the radio;
    any other value, 0 included, is a stick position: ``lo + (hi − lo)·(v + offset) /
    scaler`` µs, truncated as ArduPilot's int16 assignment does (so 0 is mid stick for
    roll, pitch and yaw, offset 1000 / scaler 2000, and the bottom for the throttle,
    offset 0 / scaler 1000).
    """
    if value == INT16_MAX:
        return 0
    v = -value if reversed_ else value
    return math.trunc(lo + (hi - lo) * (v + offset) / scaler)


class RcInput:
    """Radio channel values with expiring overrides (times are simulation seconds)."""

    def __init__(self, params: ParamStore) -> None:
        self._p = params
        self._radio = [1500] * N_CHANNELS
        self._radio[self.channel("RCMAP_THROTTLE") - 1] = 1000
        self._override = [0] * N_CHANNELS
        self._override_t = [-math.inf] * N_CHANNELS
        self._switch_pos: int | None = None
        self._switch_candidate: tuple[int, float] | None = None

    def channel(self, rcmap: str) -> int:
        """1-based channel number of an ``RCMAP_*`` function."""
        return int(self._p[rcmap])

    def set_override(self, ch: int, value: int, t_s: float) -> None:
        """Override channel ``ch`` (1-based) with ``value`` µs; 0 releases it."""
        self._override[ch - 1] = int(value)
        self._override_t[ch - 1] = t_s

    def apply_override_message(self, values: Sequence[int], t_s: float) -> int:
        """Apply ``RC_CHANNELS_OVERRIDE`` ``chan1_raw..chan18_raw`` (MAVLink 2 semantics).

        Channels 1-8: UINT16_MAX leaves the channel, 0 releases it. Channels 9-18: 0 and
        UINT16_MAX leave it, UINT16_MAX − 1 releases it. Pulses outside 800-2200 µs are
        ignored. Returns the number of ignored implausible values.
        """
        bad = 0
        for i, raw in enumerate(values[:N_CHANNELS]):
            if i < 8:
                if raw == UINT16_MAX:
                    continue
                value = raw
            else:
                if raw in (0, UINT16_MAX):
                    continue
                value = 0 if raw == UINT16_MAX - 1 else raw
            if value != 0 and not 800 <= value <= 2200:
                bad += 1
                continue
            self.set_override(i + 1, value, t_s)
        return bad

    def pwm(self, ch: int, t_s: float) -> int:
        """Channel ``ch`` (1-based) as the flight code sees it now."""
        timeout = self._p["RC_OVERRIDE_TIME"]
        ov = self._override[ch - 1]
        if ov > 0 and (timeout < 0 or t_s - self._override_t[ch - 1] < timeout):
            return ov
        return self._radio[ch - 1]

    def channels(self, t_s: float) -> list[int]:
        """All 16 channels now."""
        return [self.pwm(ch, t_s) for ch in range(1, N_CHANNELS + 1)]

    def _norm(self, rcmap: str, t_s: float) -> float:
        ch = self.channel(rcmap)
        p = self._p
        return _norm_dz(self.pwm(ch, t_s), p[f"RC{ch}_MIN"], p[f"RC{ch}_TRIM"],
                        p[f"RC{ch}_MAX"], p[f"RC{ch}_DZ"])

    def sticks(self, t_s: float) -> Sticks:
        """The normalised sticks now."""
        p = self._p
        ch = self.channel("RCMAP_THROTTLE")
        lo, hi = p[f"RC{ch}_MIN"], p[f"RC{ch}_MAX"]
        thr = min(max((self.pwm(ch, t_s) - lo) / max(hi - lo, 1.0), 0.0), 1.0) * 1000.0
        dz = p["THR_DZ"]
        top, bottom = 500.0 + dz, 500.0 - dz
        if thr < bottom:
            climb = (thr - bottom) / bottom if bottom > 0 else 0.0
        elif thr > top:
            climb = (thr - top) / (1000.0 - top) if top < 1000.0 else 0.0
        else:
            climb = 0.0
        return Sticks(self._norm("RCMAP_ROLL", t_s), self._norm("RCMAP_PITCH", t_s),
                      self._norm("RCMAP_YAW", t_s), thr / 1000.0,
                      min(max(climb, -1.0), 1.0))

    def mode_switch(self, t_s: float) -> int | None:
        """A debounced change of the flight-mode switch: the new FLTMODEn mode, else None."""
        ch = int(self._p["FLTMODE_CH"])
        if ch <= 0:
            return None
        pos = switch_position(self.pwm(ch, t_s))
        if pos is None:
            return None
        if self._switch_pos is None:
            self._switch_pos = pos
            return None
        if pos == self._switch_pos:
            self._switch_candidate = None
            return None
        if self._switch_candidate is None or self._switch_candidate[0] != pos:
            self._switch_candidate = (pos, t_s)
            return None
        if t_s - self._switch_candidate[1] < SWITCH_DEBOUNCE_S:
            return None
        self._switch_pos = pos
        self._switch_candidate = None
        return int(self._p[f"FLTMODE{pos + 1}"])
