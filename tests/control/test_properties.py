"""Property tests (hypothesis) of the landing step and the HLPC."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.control import (
    GateCheck,
    HLPCInput,
    HLPCParams,
    HLPCTarget,
    LandingParams,
    Observations,
    Phase,
    Strategy,
    hlpc_step,
    init_hlpc,
    init_state,
    step,
)
from companion.control.transitions import ACTIVE
from tests.control.helpers import BOOL_FIELDS, FLOAT_FIELDS, gate_obs, obs, start

P = LandingParams()
H = P.hlpc
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
moderate = st.floats(-50.0, 50.0, allow_nan=False)
phases = st.sampled_from(list(Phase))
strategies = st.sampled_from(list(Strategy))


@st.composite
def observation_dicts(draw, floats=finite):
    """One trajectory's observations: arbitrary floats and booleans."""
    d = {name: draw(floats) for name in FLOAT_FIELDS}
    d.update({name: draw(st.booleans()) for name in BOOL_FIELDS})
    return d


def _obs(dicts: list[dict]) -> Observations:
    return Observations(**{
        name: np.array([d[name] for d in dicts], dtype=bool if name in BOOL_FIELDS else float)
        for name in Observations._fields})


def _state(phase_codes, strategies_, t0):
    s = init_state(len(phase_codes), np.array(strategies_, dtype=np.uint8), t_s=t0)
    return s._replace(phase=np.array(phase_codes, dtype=np.uint8))


def _assert_within_limits(out):
    v = out.vel_cable_m_s
    assert np.isfinite(out.vel_body_m_s).all()
    assert np.isfinite(out.yaw_rate_rad_s).all()
    assert (np.abs(v[:, 0]) <= H.max_along_m_s).all()
    assert (np.abs(v[:, 1]) <= H.max_lateral_m_s).all()
    assert (v[:, 2] <= H.max_descent_m_s).all()
    assert (v[:, 2] >= -H.max_climb_m_s).all()
    assert (np.abs(out.yaw_rate_rad_s) <= H.max_yaw_rate_rad_s).all()
    horiz = np.hypot(out.vel_body_m_s[:, 0], out.vel_body_m_s[:, 1])
    assert (horiz <= math.hypot(H.max_along_m_s, H.max_lateral_m_s) * (1 + 1e-12)).all()
    np.testing.assert_array_equal(out.vel_body_m_s[:, 2], v[:, 2])


@settings(max_examples=200, deadline=None)
@given(d=observation_dicts(), phase=phases, strategy=strategies,
       t=st.floats(0.0, 1e4), dt=st.floats(0.0, 1.0))
def test_setpoints_within_limits_for_any_finite_input(d, phase, strategy, t, dt):
    """For any finite observations, in any phase, the setpoints are finite and within limits."""
    state = _state([phase], [strategy], t)
    for k in range(2):
        state, out = step(P, state, _obs([d]), t + k * dt)
        _assert_within_limits(out)


@settings(max_examples=200, deadline=None)
@given(d=observation_dicts(floats=st.floats(allow_nan=True, allow_infinity=True)),
       bad=st.sampled_from(FLOAT_FIELDS[:10]),
       value=st.sampled_from([math.nan, math.inf, -math.inf]),
       phase=st.sampled_from(sorted(ACTIVE)), strategy=strategies)
def test_non_finite_input_aborts_with_zero_setpoints(d, bad, value, phase, strategy):
    """Any NaN/inf input in an active phase gives ABORT and exactly zero setpoints."""
    d = dict(d, **{bad: value})
    _, out = step(P, _state([phase], [strategy], 0.0), _obs([d]), 0.0)
    assert int(out.phase[0]) == Phase.ABORT
    assert np.all(out.vel_body_m_s == 0.0)
    assert out.yaw_rate_rad_s[0] == 0.0


@settings(max_examples=100, deadline=None)
@given(d=observation_dicts(floats=st.floats(allow_nan=True, allow_infinity=True)),
       phase=phases, strategy=strategies)
def test_never_a_nan_command(d, phase, strategy):
    """Whatever the inputs (NaN, inf, any phase), the setpoints are finite."""
    _, out = step(P, _state([phase], [strategy], 0.0), _obs([d]), 0.5)
    assert np.isfinite(out.vel_body_m_s).all()
    assert np.isfinite(out.yaw_rate_rad_s).all()


@settings(max_examples=200, deadline=None)
@given(y=moderate, h=moderate, yaw=st.floats(-20, 20), yr=moderate, wr=moderate,
       pilot=moderate, yt=moderate, ht=moderate, yawt=st.floats(-20, 20))
def test_hlpc_within_limits(y, h, yaw, yr, wr, pilot, yt, ht, yawt):
    """The HLPC alone keeps every axis within its limit for finite inputs."""
    inp = HLPCInput(*(np.array([v]) for v in (y, h, yaw, yr, wr, pilot)))
    _, out = hlpc_step(H, init_hlpc(1), inp, HLPCTarget(yt, ht, yawt), 0.0)
    _assert_within_limits(out)


@settings(max_examples=200, deadline=None)
@given(target=st.floats(-math.pi, math.pi), eps=st.floats(-0.3, 0.3),
       k=st.integers(-3, 3))
def test_yaw_error_continuous_across_pi(target, eps, k):
    """The yaw command depends on ψ − ψ_t modulo 2π only: continuous across ±π."""
    p = HLPCParams(max_yaw_rate_rad_s=10.0, kd_yaw=0.0)

    def cmd(yaw):
        inp = HLPCInput(*(np.array([v]) for v in (0.0, 0.0, yaw, 0.0, 0.0, 0.0)))
        return hlpc_step(p, init_hlpc(1), inp, HLPCTarget(yaw_rad=target), 0.0)[1]

    r = cmd(target + eps + 2 * math.pi * k).yaw_rate_rad_s[0]
    assert abs(r - (-p.kp_yaw_1_s * eps)) < 1e-9


# Phases that steer the yaw, with observations under which they stay put for one tick.
_YAW_PHASES = {Phase.APPROACH: (Strategy.DLS, {}), Phase.ALIGN: (Strategy.TSLS, {}),
               Phase.GATE: (Strategy.TSLS, None),
               Phase.DESCEND: (Strategy.TSLS, {"y_m": 0.0, "h_m": 0.9})}


@settings(max_examples=200, deadline=None)
@given(yaw=st.floats(-math.pi + 1e-6, math.pi - 1e-6), k=st.integers(-3, 3),
       phase=st.sampled_from(sorted(_YAW_PHASES)))
def test_step_yaw_wrap_is_continuous_across_pi(yaw, k, phase):
    """step's yaw-rate command, body velocity and gate yaw check depend on the yaw error
    modulo 2π only (continuous where the input crosses ±π): ψ + 2πk acts as ψ, and the yaw
    command is −kp_yaw ψ."""
    params = dataclasses.replace(P, hlpc=HLPCParams(max_yaw_rate_rad_s=10.0, kd_yaw=0.0))
    strategy, quiet = _YAW_PHASES[phase]

    def run(psi):
        o = gate_obs(yaw_err_rad=psi) if quiet is None else obs(yaw_err_rad=psi, **quiet)
        return step(params, start(phase, strategy), o, 0.0)[1]

    base, wrapped = run(yaw), run(yaw + 2 * math.pi * k)
    assert int(wrapped.phase[0]) == int(base.phase[0]) == phase
    assert abs(base.yaw_rate_rad_s[0] - (-params.hlpc.kp_yaw_1_s * yaw)) < 1e-12
    assert abs(wrapped.yaw_rate_rad_s[0] - base.yaw_rate_rad_s[0]) < 1e-9
    np.testing.assert_allclose(wrapped.vel_body_m_s, base.vel_body_m_s, rtol=0, atol=1e-9)
    g = GateCheck.YAW_ERR
    assert abs(wrapped.gate_value[0, g] - abs(yaw)) < 1e-9
    assume(abs(abs(yaw) - P.gate.max_yaw_err_rad) > 1e-9)
    assert wrapped.gate_pass[0, g] == base.gate_pass[0, g]


def _assert_batch_equals_singles(ds, codes, strats, times, check_out=None):
    """Step the N trajectories of ``ds`` together and each alone at ``times``: every
    per-trajectory output and the whole state of the batch equal those of the singles."""
    n = len(ds)
    batch = _state(codes, strats, 0.0)
    singles = [_state([codes[i]], [strats[i]], 0.0) for i in range(n)]
    for t in times:
        batch, out = step(P, batch, _obs(ds), t)
        if check_out is not None:
            check_out(out)
        for i in range(n):
            singles[i], oi = step(P, singles[i], _obs([ds[i]]), t)
            for a, b in zip(out, oi, strict=True):
                a = np.asarray(a)
                b = np.asarray(b)
                if a.ndim and a.shape[0] == n:
                    np.testing.assert_array_equal(a[i:i + 1], b)
            for a, b in zip(batch, singles[i], strict=True):
                np.testing.assert_array_equal(np.asarray(a)[i:i + 1], b)


@settings(max_examples=50, deadline=None)
@given(ds=st.lists(observation_dicts(floats=st.floats(-3, 3)), min_size=2, max_size=6),
       data=st.data())
def test_batch_of_n_equals_n_batches_of_one(ds, data):
    """Stepping N trajectories together equals stepping each alone, over several ticks."""
    n = len(ds)
    codes = [data.draw(phases) for _ in range(n)]
    strats = [data.draw(strategies) for _ in range(n)]
    _assert_batch_equals_singles(ds, codes, strats, [0.3 * k for k in range(4)])


def test_large_batch_equals_singles_bit_for_bit():
    """A batch of 300 healthy trajectories in the steering phases equals 300 batches of one,
    bit for bit, over three ticks (deterministic companion of the property above, at an N
    where a BLAS product rounds differently)."""
    rng = np.random.default_rng(7)
    n = 300
    healthy = {"cable_age_s": 0.05, "roll_rad": 0.0, "roll_rate_rad_s": 0.0,
               **{b: b == "cable_valid" for b in BOOL_FIELDS}}
    ds = [{**{f: float(rng.uniform(-3, 3)) for f in FLOAT_FIELDS}, **healthy,
           "h_m": float(rng.uniform(1.0, 3.0))} for _ in range(n)]
    codes = rng.choice([Phase.APPROACH, Phase.ALIGN, Phase.GATE], n).tolist()
    strats = [Strategy.DLS if c == Phase.APPROACH else Strategy.TSLS for c in codes]

    def steering(out):
        assert np.isin(out.phase, [Phase.APPROACH, Phase.ALIGN, Phase.GATE]).mean() > 0.9

    _assert_batch_equals_singles(ds, codes, strats, [0.02 * k for k in range(3)], steering)
