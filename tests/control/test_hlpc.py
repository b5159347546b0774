"""High-level position controller: signs, limits, derivative on the measurement, rotation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.control import (
    HLPCInput,
    HLPCParams,
    HLPCState,
    HLPCTarget,
    ParameterError,
    hlpc_step,
    init_hlpc,
)


def _inp(y=0.0, h=0.0, yaw=0.0, y_rate=0.0, yaw_rate=0.0, pilot=0.0):
    a = lambda v: np.atleast_1d(np.asarray(v, dtype=float))  # noqa: E731
    return HLPCInput(a(y), a(h), a(yaw), a(y_rate), a(yaw_rate), a(pilot))


def _once(params=None, target=None, t_s=0.0, **kw):
    p = params or HLPCParams()
    target = target if target is not None else HLPCTarget()
    return hlpc_step(p, init_hlpc(1), _inp(**kw), target, t_s)[1]


def test_left_of_cable_commands_right():
    """A drone 1 m left of the conductor (y = −1) is sent right, at kp_y m/s."""
    out = _once(y=-1.0)
    assert out.vel_cable_m_s[0, 1] == pytest.approx(0.8)
    assert out.vel_body_m_s[0, 1] == pytest.approx(0.8)


def test_above_target_commands_down():
    """Above the height target the vertical setpoint is positive (down), kp_h per metre."""
    out = _once(h=2.0, target=HLPCTarget(h_m=1.5))
    assert out.vel_body_m_s[0, 2] == pytest.approx(HLPCParams().kp_h_1_s * 0.5)


def test_positive_yaw_error_commands_left_turn():
    """Nose right of the conductor (ψ > 0) commands a negative (left) yaw rate."""
    out = _once(yaw=0.2)
    assert out.yaw_rate_rad_s[0] == pytest.approx(-0.2)


def test_derivative_acts_on_rate_and_opposes_it():
    """A lateral rate of +0.5 m/s alone gives −kd_y·0.5 (the first call takes the raw rate)."""
    out = _once(y_rate=0.5)
    assert out.vel_cable_m_s[0, 1] == pytest.approx(-0.3 * 0.5)


def test_no_derivative_kick_on_target_step():
    """Stepping the lateral target changes the output by exactly kp_y times the step."""
    p = HLPCParams()
    st = init_hlpc(1)
    st, a = hlpc_step(p, st, _inp(y=0.3, y_rate=0.1), HLPCTarget(y_m=0.0), 0.0)
    st, b = hlpc_step(p, st, _inp(y=0.3, y_rate=0.1), HLPCTarget(y_m=0.2), 0.02)
    assert b.vel_cable_m_s[0, 1] - a.vel_cable_m_s[0, 1] == pytest.approx(0.8 * 0.2)


def test_derivative_filter_lags_a_rate_step():
    """After a rate step the filtered rate follows with the filter's time constant."""
    p = HLPCParams(kp_y_1_s=0.0, kd_y=1.0, d_filter_tau_s=0.1)
    st = init_hlpc(1)
    st, _ = hlpc_step(p, st, _inp(y_rate=0.0), HLPCTarget(), 0.0)
    st, out = hlpc_step(p, st, _inp(y_rate=0.5), HLPCTarget(), 0.1)
    # backward Euler: f = r + τ/(τ+dt) (f_prev − r) = 0.5 − 0.5·0.5
    assert out.vel_cable_m_s[0, 1] == pytest.approx(-0.25)


def test_pilot_input_passes_through_along_the_conductor():
    """The pilot's along-conductor input appears unchanged as the cable-frame x velocity."""
    out = _once(pilot=1.3, yaw=0.3)
    assert out.vel_cable_m_s[0, 0] == pytest.approx(1.3)
    assert np.hypot(*out.vel_body_m_s[0, :2]) == pytest.approx(math.hypot(1.3, -0.0), abs=1e-9)


def test_rotation_into_heading_frame():
    """With the nose 90° right of the conductor, along-cable becomes body-left."""
    out = _once(pilot=1.0, yaw=math.pi / 2)
    np.testing.assert_allclose(out.vel_body_m_s[0, :2], [0.0, -1.0], atol=1e-12)


@pytest.mark.parametrize(("kw", "col", "bound"), [
    ({"y": -100.0}, 1, 1.0), ({"y": 100.0}, 1, -1.0), ({"h": 100.0}, 2, 0.5),
    ({"h": -100.0}, 2, -1.0), ({"pilot": 50.0}, 0, 3.0),
])
def test_outputs_saturate(kw, col, bound):
    """Large errors saturate each axis at its own limit (climb and descent differ)."""
    out = _once(**kw)
    assert out.vel_cable_m_s[0, col] == pytest.approx(bound)


def test_yaw_rate_saturates():
    """A large yaw error saturates the yaw rate at max_yaw_rate_rad_s."""
    assert _once(yaw=1.4).yaw_rate_rad_s[0] == pytest.approx(-0.5)


def test_yaw_command_is_two_pi_periodic():
    """ψ and ψ + 2π (and targets shifted by 2π) give the same command."""
    a = _once(yaw=0.3).yaw_rate_rad_s[0]
    b = _once(yaw=0.3 + 2 * math.pi).yaw_rate_rad_s[0]
    c = _once(yaw=0.3, target=HLPCTarget(yaw_rad=-2 * math.pi)).yaw_rate_rad_s[0]
    assert a == pytest.approx(b)
    assert a == pytest.approx(c)


def test_yaw_target_near_pi_is_continuous():
    """A target of π−0.05 and an error of −π+0.05 differ by 0.1 rad, not 2π − 0.1."""
    p = HLPCParams(kp_yaw_1_s=1.0)
    out = _once(params=p, yaw=-math.pi + 0.05, target=HLPCTarget(yaw_rad=math.pi - 0.05))
    assert out.yaw_rate_rad_s[0] == pytest.approx(-0.1)


def test_nan_input_gives_nan_and_keeps_state():
    """hlpc_step on a NaN input returns NaN setpoints and leaves that state untouched."""
    p = HLPCParams()
    st = init_hlpc(2)
    inp = HLPCInput(np.array([0.1, np.nan]), np.ones(2), np.zeros(2), np.array([0.2, 0.2]),
                    np.zeros(2), np.zeros(2))
    st2, out = hlpc_step(p, st, inp, HLPCTarget(), 0.0)
    assert np.isfinite(out.vel_body_m_s[0]).all()
    assert np.isnan(out.vel_body_m_s[1]).all()
    assert st2.t_s[1] == st.t_s[1]
    assert st2.rate_f[0, 0] == pytest.approx(0.2)


@pytest.mark.parametrize("bad", [{"kp_y_1_s": -0.1}, {"max_lateral_m_s": 0.0},
                                 {"kd_yaw": math.inf}, {"max_climb_m_s": math.nan}])
def test_bad_params_rejected(bad):
    """Negative gains and non-positive or non-finite limits raise ParameterError."""
    with pytest.raises(ParameterError):
        HLPCParams(**bad)


def test_replace_revalidates():
    """dataclasses.replace runs the same validation."""
    with pytest.raises(ValueError, match="kd_y"):
        dataclasses.replace(HLPCParams(), kd_y=-1.0)


@pytest.mark.parametrize("n", [2, 7, 64, 1000])
def test_batch_is_bit_identical_to_singles(n):
    """Each trajectory of a batch of N gets exactly the bits it gets alone (no BLAS product,
    whose summation order depends on N)."""
    rng = np.random.default_rng(n)
    p = HLPCParams(kd_y=0.37, kd_yaw=0.13)
    inp = HLPCInput(*(rng.uniform(-3.0, 3.0, n) for _ in range(6)))
    target = HLPCTarget(rng.uniform(-1, 1, n), rng.uniform(0, 2, n), rng.uniform(-4, 4, n))
    state = init_hlpc(n)._replace(rate_f=rng.uniform(-1, 1, (n, 2)), t_s=np.zeros(n))
    t = rng.uniform(0.01, 0.1, n)
    new, out = hlpc_step(p, state, inp, target, t)
    for i in range(n):
        one = slice(i, i + 1)
        ni, oi = hlpc_step(p, HLPCState(state.rate_f[one], state.t_s[one]),
                           HLPCInput(*(a[one] for a in inp)),
                           HLPCTarget(*(a[one] for a in target)), t[one])
        for a, b in zip((*new, *out), (*ni, *oi), strict=True):
            np.testing.assert_array_equal(a[one], b)
