"""Landing state machine: progress of DLS and TSLS, every abort rule, the gate, commands."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.control import (
    AbortParams,
    HandbackMode,
    LandingParams,
    Phase,
    Reason,
    Strategy,
    step,
)
from tests.control.helpers import FLOAT_FIELDS, IN_GATE, gate_obs, obs, start

P = LandingParams()
SAFE = {"h_m": 3.5}  # above the default safe height: CLIMB_OUT ends on the next tick


def _phase(out) -> Phase:
    return Phase(int(out.phase[0]))


def _reason(out) -> Reason:
    return Reason(int(out.reason[0]))


def _abort_sequence(params, state, trigger, t0, after=None):
    """Trigger, then two more ticks: returns the three (state, outputs)."""
    seq = []
    state, out = step(params, state, trigger, t0)
    seq.append((state, out))
    nxt = after if after is not None else obs(**SAFE)
    for k in (1, 2):
        state, out = step(params, state, nxt, t0 + 0.02 * k)
        seq.append((state, out))
    return seq


# Each abort rule on its own: (phase, strategy, quiet observations, the trigger, reason).
_TD = {"y_m": 0.0, "h_m": 0.3, "contact": True, "cable_in_legs_zone": True}
ABORT_CASES = [
    (Phase.ALIGN, Strategy.TSLS, {}, {"pilot_abort": True}, Reason.PILOT_ABORT),
    (Phase.ALIGN, Strategy.TSLS, {}, {"cable_valid": False}, Reason.CABLE_LOST),
    (Phase.ALIGN, Strategy.TSLS, {}, {"cable_age_s": 0.8}, Reason.CABLE_STALE),
    (Phase.ALIGN, Strategy.TSLS, {}, {"cable_age_s": math.inf}, Reason.CABLE_STALE),
    (Phase.ALIGN, Strategy.TSLS, {}, {"roll_rad": 0.5}, Reason.ROLL_LIMIT),
    (Phase.ALIGN, Strategy.TSLS, {}, {"roll_rad": -0.5}, Reason.ROLL_LIMIT),
    (Phase.ALIGN, Strategy.TSLS, {}, {"roll_rate_rad_s": 1.5}, Reason.ROLL_RATE_LIMIT),
    (Phase.DESCEND, Strategy.TSLS, {"y_m": 0.1, "h_m": 0.9}, {"y_m": 0.3, "h_m": 0.9},
     Reason.LATERAL_LIMIT),
    (Phase.APPROACH, Strategy.DLS, {"y_m": -0.6, "h_m": 1.0}, {"y_m": -0.6, "h_m": 0.5},
     Reason.ABORT_ZONE),
    (Phase.DESCEND, Strategy.TSLS, {"y_m": 0.1, "h_m": 0.5},
     {"y_m": 0.1, "h_m": 0.5, "contact": True}, Reason.CAGE_STRIKE),
    (Phase.TOUCHDOWN, Strategy.TSLS, _TD, {**_TD, "contact": False}, Reason.CONTACT_LOST),
    (Phase.TOUCHDOWN, Strategy.TSLS, _TD, {**_TD, "cable_in_legs_zone": False},
     Reason.CONTACT_LOST),
    (Phase.GATE, Strategy.TSLS, IN_GATE, {**IN_GATE, "yaw_rate_rad_s": math.nan},
     Reason.INVALID_INPUT),
]


@pytest.mark.parametrize(("phase", "strategy", "quiet", "trigger", "reason"), ABORT_CASES,
                         ids=[f"{c[4].name}-{i}" for i, c in enumerate(ABORT_CASES)])
def test_abort_rule_then_climb_out_then_handback(phase, strategy, quiet, trigger, reason):
    """The rule alone sends the landing to ABORT with its reason, then CLIMB_OUT, HANDBACK."""
    state = start(phase, strategy)
    _, out = step(P, state, obs(**quiet), 0.0)
    assert _phase(out) == phase                      # without the trigger: no change
    seq = _abort_sequence(P, state, obs(**trigger), 0.0)
    (s1, o1), (_s2, o2), (s3, o3) = seq
    assert (_phase(o1), _reason(o1)) == (Phase.ABORT, reason)
    assert int(s1.abort_reason[0]) == reason
    assert (_phase(o2), _reason(o2)) == (Phase.CLIMB_OUT, Reason.CLIMB_OUT_STARTED)
    assert (_phase(o3), _reason(o3)) == (Phase.HANDBACK, Reason.SAFE_HEIGHT_REACHED)
    assert int(s3.abort_reason[0]) == reason
    assert o3.handback_mode[0] == HandbackMode.LOITER
    assert not o3.commanding[0]


@pytest.mark.parametrize("name", FLOAT_FIELDS[:10])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_field_aborts_with_zero_setpoint(name, bad):
    """Any non-finite float input aborts (INVALID_INPUT) with exactly zero setpoints."""
    _, out = step(P, start(Phase.ALIGN), obs(**{name: bad}), 0.0)
    assert (_phase(out), _reason(out)) == (Phase.ABORT, Reason.INVALID_INPUT)
    assert np.all(out.vel_body_m_s == 0.0)
    assert out.yaw_rate_rad_s[0] == 0.0
    assert out.commanding[0]


def test_phase_timeout():
    """ALIGN longer than align_timeout_s aborts with PHASE_TIMEOUT."""
    state = start(Phase.ALIGN, t_s=0.0)
    _, out = step(P, state, obs(), 29.9)
    assert _phase(out) == Phase.ALIGN
    seq = _abort_sequence(P, state, obs(), 30.1)
    assert (_phase(seq[0][1]), _reason(seq[0][1])) == (Phase.ABORT, Reason.PHASE_TIMEOUT)
    assert _phase(seq[2][1]) == Phase.HANDBACK


def test_attempt_timeout():
    """Longer than attempt_timeout_s since engagement aborts even if no phase timed out."""
    params = dataclasses.replace(P, aborts=AbortParams(align_timeout_s=math.inf,
                                                       attempt_timeout_s=50.0))
    state = start(Phase.ALIGN, t_s=0.0)
    seq = _abort_sequence(params, state, obs(), 50.5)
    assert (_phase(seq[0][1]), _reason(seq[0][1])) == (Phase.ABORT, Reason.ATTEMPT_TIMEOUT)
    assert _phase(seq[2][1]) == Phase.HANDBACK


def test_invalid_phase_code_aborts():
    """An out-of-range phase code goes to ABORT with INVALID_STATE, never falls through."""
    state = start(Phase.ALIGN)._replace(phase=np.array([200], dtype=np.uint8))
    _, out = step(P, state, obs(), 0.0)
    assert (_phase(out), _reason(out)) == (Phase.ABORT, Reason.INVALID_STATE)
    assert np.all(out.vel_body_m_s == 0.0)


def test_blind_climb_out_ends_on_time():
    """With the cable lost, CLIMB_OUT climbs blind for climb_out_max_s, then hands back."""
    state = start(Phase.ALIGN)
    state, out = step(P, state, obs(cable_valid=False), 0.0)
    state, out = step(P, state, obs(cable_valid=False), 0.02)
    assert _phase(out) == Phase.CLIMB_OUT
    np.testing.assert_allclose(out.vel_body_m_s[0], [0.0, 0.0, -P.climb_rate_m_s])
    state, out = step(P, state, obs(cable_valid=False), 0.02 + P.climb_out_max_s - 0.1)
    assert _phase(out) == Phase.CLIMB_OUT
    state, out = step(P, state, obs(cable_valid=False), 0.02 + P.climb_out_max_s + 0.01)
    assert (_phase(out), _reason(out)) == (Phase.HANDBACK, Reason.CLIMB_OUT_TIMEOUT)


def test_abort_commands_zero_then_climb():
    """ABORT commands exactly zero; CLIMB_OUT a pure climb, no yaw, no pilot input."""
    state, out = step(P, start(Phase.ALIGN), obs(pilot_abort=True, pilot_x_m_s=1.0), 0.0)
    assert np.all(out.vel_body_m_s == 0.0)
    assert out.yaw_rate_rad_s[0] == 0.0
    _, out = step(P, state, obs(pilot_x_m_s=1.0, yaw_err_rad=0.3), 0.02)
    np.testing.assert_allclose(out.vel_body_m_s[0], [0.0, 0.0, -P.climb_rate_m_s])
    assert out.yaw_rate_rad_s[0] == 0.0


def test_handback_is_terminal():
    """HANDBACK ignores everything (even engage) and never commands."""
    state = start(Phase.HANDBACK)
    for o in (obs(engage=True), obs(pilot_abort=True), obs(roll_rad=math.nan)):
        state, out = step(P, state, o, 1.0)
        assert _phase(out) == Phase.HANDBACK
        assert not out.commanding[0]
        assert out.handback_mode[0] == HandbackMode.LOITER


def test_handback_mode_is_a_parameter():
    """handback_mode = BRAKE is what HANDBACK requests."""
    params = dataclasses.replace(P, handback_mode=HandbackMode.BRAKE)
    _, out = step(params, start(Phase.HANDBACK), obs(), 0.0)
    assert out.handback_mode[0] == HandbackMode.BRAKE


class TestEngage:
    def test_idle_does_not_command(self):
        """IDLE without engage stays IDLE and does not stream setpoints."""
        _, out = step(P, start(Phase.IDLE), obs(), 0.0)
        assert _phase(out) == Phase.IDLE
        assert not out.commanding[0]

    @pytest.mark.parametrize(("strategy", "phase"), [(Strategy.DLS, Phase.APPROACH),
                                                     (Strategy.TSLS, Phase.ALIGN)])
    def test_engage_picks_the_strategy_phase(self, strategy, phase):
        """engage leaves IDLE for APPROACH (DLS) or ALIGN (TSLS), reason ENGAGED."""
        _, out = step(P, start(Phase.IDLE, strategy), obs(engage=True), 0.0)
        assert (_phase(out), _reason(out)) == (phase, Reason.ENGAGED)
        assert out.commanding[0]

    @pytest.mark.parametrize("bad", [{"cable_valid": False}, {"cable_age_s": 2.0},
                                     {"roll_rad": math.nan}, {"contact": True},
                                     {"pilot_abort": True}])
    def test_engage_refused_on_bad_inputs(self, bad):
        """engage with a lost/stale cable, a NaN, contact or abort pressed stays IDLE."""
        _, out = step(P, start(Phase.IDLE), obs(engage=True, **bad), 0.0)
        assert _phase(out) == Phase.IDLE


class TestTSLS:
    def test_align_to_gate_to_descend(self):
        """ALIGN → GATE on entering the zone; GATE → DESCEND once all checks held hold_s."""
        state, out = step(P, start(Phase.ALIGN), gate_obs(), 0.0)
        assert (_phase(out), _reason(out)) == (Phase.GATE, Reason.ZONE_REACHED)
        t = 0.0
        while _phase(out) == Phase.GATE:
            t += 0.02
            state, out = step(P, state, gate_obs(), t)
            assert t < 2.0
        assert (_phase(out), _reason(out)) == (Phase.DESCEND, Reason.GATE_PASSED)
        assert t == pytest.approx(P.gate.hold_s, abs=0.021)

    def test_gate_holds_until_every_check_held(self):
        """The gate does not pass before hold_s of continuous success of every check."""
        state = start(Phase.GATE)
        for k in range(int(P.gate.hold_s / 0.02)):
            state, out = step(P, state, gate_obs(), 0.02 * k)
            assert _phase(out) == Phase.GATE
        state, out = step(P, state, gate_obs(), P.gate.hold_s + 1e-9)
        assert _phase(out) == Phase.DESCEND

    def test_gate_rearms_after_a_violation(self):
        """A violation restarts the hold: the gate passes hold_s after the last violation."""
        state = start(Phase.GATE)
        t = 0.0
        for k in range(60):
            t = 0.02 * k
            bad = 0.5 <= t < 0.52
            state, out = step(P, state, gate_obs(yaw_err_rad=0.14 if bad else 0.0), t)
            if _phase(out) == Phase.DESCEND:
                break
            assert _phase(out) == Phase.GATE
        assert _phase(out) == Phase.GATE                       # 1.18 s: not yet
        while _phase(out) == Phase.GATE:
            t += 0.02
            state, out = step(P, state, gate_obs(), t)
        assert t == pytest.approx(0.52 + P.gate.hold_s, abs=0.021)

    def test_gate_checklist_outputs(self):
        """The outputs carry each gate check's value, limit and pass flag."""
        _, out = step(P, start(Phase.GATE), gate_obs(yaw_err_rad=0.14), 0.0)
        assert out.gate_value[0, 7] == pytest.approx(0.14)
        assert out.gate_limit[7] == pytest.approx(0.10)
        assert not out.gate_pass[0, 7]
        assert out.gate_pass[0, :7].all()

    def test_leaving_the_zone_returns_to_align(self):
        """From GATE, leaving the target zone goes back to ALIGN with ZONE_LEFT."""
        _, out = step(P, start(Phase.GATE), gate_obs(y_m=0.4), 0.0)
        assert (_phase(out), _reason(out)) == (Phase.ALIGN, Reason.ZONE_LEFT)

    def test_descend_commands_the_descent_rate_and_holds_y(self):
        """DESCEND commands descend_rate_m_s down and steers y towards the conductor."""
        _, out = step(P, start(Phase.DESCEND), obs(y_m=-0.1, h_m=1.0), 0.0)
        assert out.vel_cable_m_s[0, 2] == pytest.approx(P.descend_rate_m_s)
        assert out.vel_cable_m_s[0, 1] > 0.0

    def test_align_targets_the_intermediate_point(self):
        """ALIGN steers laterally to the target and vertically to its height."""
        _, out = step(P, start(Phase.ALIGN), obs(y_m=1.0, h_m=2.0), 0.0)
        assert out.vel_cable_m_s[0, 1] < 0.0
        assert out.vel_cable_m_s[0, 2] == pytest.approx(
            P.hlpc.kp_h_1_s * (2.0 - P.gate.target_h_m))

    def test_touchdown_then_landed(self):
        """Legs contact → TOUCHDOWN; held touchdown_hold_s → LANDED, which stops commanding."""
        touch = obs(y_m=0.0, h_m=0.3, contact=True, cable_in_legs_zone=True)
        state, out = step(P, start(Phase.DESCEND), touch, 0.0)
        assert (_phase(out), _reason(out)) == (Phase.TOUCHDOWN, Reason.LEGS_CONTACT)
        np.testing.assert_allclose(out.vel_body_m_s[0], [0.0, 0.0, P.touchdown_push_m_s])
        state, out = step(P, state, touch, P.touchdown_hold_s - 0.01)
        assert _phase(out) == Phase.TOUCHDOWN
        state, out = step(P, state, touch, P.touchdown_hold_s + 0.01)
        assert (_phase(out), _reason(out)) == (Phase.LANDED, Reason.TOUCHDOWN_COMPLETE)
        assert not out.commanding[0]

    def test_touchdown_ignores_cable_loss(self):
        """Seated on the conductor, a lost LiDAR track does not abort the touchdown."""
        touch = obs(y_m=0.0, h_m=0.3, contact=True, cable_in_legs_zone=True, cable_valid=False)
        _, out = step(P, start(Phase.TOUCHDOWN), touch, 0.0)
        assert _phase(out) == Phase.TOUCHDOWN


class TestDLS:
    def test_approach_targets_the_conductor(self):
        """APPROACH flies at the conductor: right towards y = 0 and down to dls_target_h_m."""
        _, out = step(P, start(Phase.APPROACH, Strategy.DLS), obs(y_m=-1.0, h_m=2.0), 0.0)
        assert out.vel_cable_m_s[0, 1] > 0.0
        assert out.vel_cable_m_s[0, 2] == pytest.approx(
            min(P.hlpc.kp_h_1_s * (2.0 - P.dls_target_h_m), P.hlpc.max_descent_m_s))

    def test_approach_contact_goes_to_touchdown(self):
        """DLS contact in the legs zone goes to TOUCHDOWN."""
        touch = obs(y_m=0.0, h_m=0.4, contact=True, cable_in_legs_zone=True)
        _, out = step(P, start(Phase.APPROACH, Strategy.DLS), touch, 0.0)
        assert _phase(out) == Phase.TOUCHDOWN


def test_batch_mixes_strategies_and_phases():
    """One batch may hold different strategies and phases; each follows its own rules."""
    from companion.control import init_state

    state = init_state(2, np.array([Strategy.DLS, Strategy.TSLS]))
    _, out = step(P, state, obs(2, engage=True), 0.0)
    assert [Phase(int(v)) for v in out.phase] == [Phase.APPROACH, Phase.ALIGN]


def test_per_trajectory_times():
    """t_s may be an (N,) array: each trajectory runs on its own clock, as if alone."""
    from companion.control import init_state

    times = np.array([0.0, 29.0, 31.0])
    state = init_state(3, Strategy.TSLS, phase=Phase.ALIGN)
    _, out = step(P, state, obs(3), times)
    assert [Phase(int(v)) for v in out.phase] == [Phase.ALIGN, Phase.ALIGN, Phase.ABORT]
    for i, t in enumerate(times):
        _, oi = step(P, init_state(1, Strategy.TSLS, phase=Phase.ALIGN), obs(1), float(t))
        np.testing.assert_array_equal(oi.vel_body_m_s, out.vel_body_m_s[i:i + 1])
