"""Panel texts: reasons with values and limits, the gate checklist, the hold message."""

from __future__ import annotations

import math

import pytest

from companion.control import (
    GateCheck,
    LandingParams,
    Phase,
    Reason,
    describe_transition,
    gate_checklist,
    hold_message,
    step,
)
from tests.control.helpers import gate_obs, obs, start

P = LandingParams()


def test_hold_message_names_the_blocking_check():
    """In GATE with too large a yaw error the panel reads 'holding: yaw error 0.14 > 0.10 rad'."""
    state, out = step(P, start(Phase.GATE), gate_obs(yaw_err_rad=0.14), 0.0)
    assert hold_message(P, state, out, 0.0) == "holding: yaw error 0.14 > 0.10 rad"


def test_hold_message_counts_the_hold():
    """With every check passing the message shows the hold progress."""
    state, _ = step(P, start(Phase.GATE), gate_obs(), 0.0)
    state, out = step(P, state, gate_obs(), 0.4)
    assert hold_message(P, state, out, 0.4) == "holding: all checks pass, 0.4 of 1.0 s"


def test_no_hold_message_outside_gate():
    """Outside GATE there is no hold message."""
    state, out = step(P, start(Phase.ALIGN), obs(), 0.0)
    assert hold_message(P, state, out, 0.0) is None


def test_checklist_lists_every_check():
    """The checklist has one item per gate check, with value, limit, pass and held time."""
    state, _ = step(P, start(Phase.GATE), gate_obs(), 0.0)
    state, out = step(P, state, gate_obs(roll_rad=0.1), 0.3)
    items = gate_checklist(P, state, out, 0.3)
    assert [it.check for it in items] == list(GateCheck)
    roll = items[GateCheck.ROLL]
    assert (roll.passed, roll.value, roll.limit, roll.held_s) == (False, pytest.approx(0.1),
                                                                   0.08, 0.0)
    assert items[GateCheck.YAW_ERR].held_s == pytest.approx(0.3)
    assert "roll 0.10 > 0.08 rad" in str(roll)


@pytest.mark.parametrize(("reason", "kw", "text"), [
    (Reason.ROLL_LIMIT, {"roll_rad": -0.41}, "abort: roll 0.41 > 0.35 rad"),
    (Reason.ROLL_RATE_LIMIT, {"roll_rate_rad_s": 1.2}, "abort: roll rate 1.20 > 1.00 rad/s"),
    (Reason.CABLE_STALE, {"cable_age_s": 0.7}, "abort: cable estimate stale (0.70 s > 0.50 s)"),
    (Reason.LATERAL_LIMIT, {"y_m": 0.31}, "abort: lateral error 0.31 > 0.25 m during descent"),
    (Reason.INVALID_INPUT, {"roll_rad": math.nan}, "abort: invalid input (non-finite roll_rad)"),
    (Reason.PILOT_ABORT, {}, "abort: pilot abort"),
])
def test_abort_texts_carry_value_and_limit(reason, kw, text):
    """Each abort text shows the value that tripped the rule and its limit."""
    assert describe_transition(P, reason, obs(**kw)) == text


def test_timeout_text_uses_the_state_before():
    """The phase-timeout text names the phase and compares its time with its limit."""
    s = start(Phase.ALIGN, t_s=0.0)
    text = describe_transition(P, Reason.PHASE_TIMEOUT, obs(), s, 30.5)
    assert text == "abort: ALIGN timeout (30.5 > 30.0 s)"


@pytest.mark.parametrize("reason", list(Reason))
def test_every_reason_has_a_text(reason):
    """Every reason code formats to a non-empty text, with or without observations."""
    assert describe_transition(P, reason)
    assert describe_transition(P, reason, obs(), start(Phase.GATE), 1.0)


@pytest.mark.parametrize(("reason", "kw", "t_s", "text"), [
    (Reason.ABORT_ZONE, {"y_m": -0.6, "h_m": 0.5}, 1.0,
     "abort: in the abort zone (h 0.50 <= 0.80 m and |y| 0.60 > 0.25 m)"),
    (Reason.CABLE_LOST, {}, 1.0, "abort: cable lost (no valid cable estimate)"),
    (Reason.CAGE_STRIKE, {}, 1.0,
     "abort: conductor touched outside the legs zone (cage strike)"),
    (Reason.CONTACT_LOST, {}, 1.0, "abort: legs-zone contact lost during touchdown"),
    (Reason.ATTEMPT_TIMEOUT, {}, 120.5, "abort: attempt timeout (120.5 > 120.0 s)"),
    (Reason.ZONE_LEFT, {"y_m": 0.4, "h_m": 1.2}, 1.0,
     "left the target zone (y 0.40 m in [-0.15, 0.15], h 1.20 m in [1.05, 1.35]): "
     "re-aligning"),
    (Reason.INVALID_INPUT, {}, math.nan, "abort: invalid input (non-finite t_s)"),
])
def test_reason_texts_exact(reason, kw, t_s, text):
    """The panel's exact wording of these reasons, with their values and limits."""
    assert describe_transition(P, reason, obs(**kw), start(Phase.GATE, t_s=0.0), t_s) == text


def test_attempt_timeout_text_without_state():
    """Without the state, the attempt-timeout text names the rule only."""
    assert describe_transition(P, Reason.ATTEMPT_TIMEOUT) == "abort: attempt timeout"


def test_transition_text_names_an_outside_cause_and_the_real_handback_mode():
    """The service's own watchdogs abort through the core's abort input: the text names the
    cause; a handback in another mode than configured says which and why."""
    p = LandingParams()
    assert describe_transition(p, Reason.PILOT_ABORT) == "abort: pilot abort"
    assert (describe_transition(p, Reason.PILOT_ABORT, abort_cause="telemetry_stale")
            == "abort: telemetry stale (watchdog)")
    plain = describe_transition(p, Reason.CLIMB_OUT_TIMEOUT)
    assert plain.endswith("handing back (LOITER)")
    brake = describe_transition(p, Reason.CLIMB_OUT_TIMEOUT,
                                handback="BRAKE: throttle stick at 1300 µs")
    assert brake.endswith("handing back (BRAKE: throttle stick at 1300 µs)")
