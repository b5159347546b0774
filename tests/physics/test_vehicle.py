"""The assembled drone: trim, batching, divergence handling and parameter validation."""

import numpy as np
import pytest

from sim_bridge.physics import geometry
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.llfc import LLFCMode
from sim_bridge.physics.propulsion import CoaxialMomentumModel, hover_omega
from sim_bridge.physics.quat import euler_from_quat_batch
from sim_bridge.physics.rigid_body import RigidBodyParams
from sim_bridge.physics.vehicle import SimInputs, SimParams, Simulator, advance
from sim_bridge.physics.wind import WindParams, draw_wind_noise


def test_hover_trim_thrust_equals_weight_within_one_percent():
    """The trimmed rotor speeds give a total thrust of m·g (within 1 %) in still air."""
    params = SimParams()
    om_u, om_l, _pwm = hover_omega(params.propulsion, params.weight_n)
    model = CoaxialMomentumModel(params.propulsion)
    total = 0.0
    for k in range(4):
        spin = geometry.MOTOR_SPIN[geometry.UPPER_MOTOR[k]]
        force, _moment = model.pair_wrench(
            np.array([om_u]), np.array([om_l]), np.zeros(1), np.zeros(1), spin, np.zeros((1, 3)))
        total += -force[0, 2]
    assert total == pytest.approx(params.weight_n, rel=0.01)


def test_hover_in_still_air_holds_altitude_and_attitude():
    """10 s of HOLD in still air: the drone stays within 5 cm and 0.5° of where it started."""
    sim = Simulator(n=1, seed=3)
    start = np.array([[5.0, -3.0, -20.0]])
    sim.reset(start, 0.3)
    sim.set_inputs(mode=LLFCMode.HOLD)
    for _ in range(100):
        st = sim.advance(40)
        assert np.linalg.norm(st.pos_ned_m[0] - start[0]) < 0.05
        rpy = euler_from_quat_batch(st.q_ned_frd)[0]
        assert abs(rpy[0]) < np.deg2rad(0.5)
        assert abs(rpy[1]) < np.deg2rad(0.5)
    assert abs(rpy[2] - 0.3) < np.deg2rad(0.5)
    assert not st.diverged[0]


def test_batch_of_n_equals_n_batches_of_one():
    """Four trajectories stepped together equal the same four stepped alone, to 1e-9."""
    n = 4
    wind = WindParams(mean_speed_m_s=15 / 3.6, sigma_m_s=1.0)
    seeds = [np.random.SeedSequence(100 + i) for i in range(n)]
    starts = np.array([[0.0, 0.0, -20.0], [1.0, 0.0, -21.0], [0.0, 2.0, -19.0],
                       [3.0, 1.0, -20.0]])
    cmd = np.array([[0.0, 0.5, 0.0], [0.2, 0.0, -0.3], [0.0, -0.4, 0.2], [0.0, 0.0, 0.0]])
    batch = Simulator(n=n, wind=wind, seeds=seeds)
    batch.reset(starts, np.array([0.0, 0.5, -0.5, 1.0]))
    batch.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=cmd, yaw_rate_cmd_rad_s=0.1)
    for _ in range(20):
        batch.advance(20)
    for i in range(n):
        one = Simulator(n=1, wind=wind, seeds=[seeds[i]])
        one.reset(starts[i:i + 1], np.array([0.0, 0.5, -0.5, 1.0])[i])
        one.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=cmd[i:i + 1],
                       yaw_rate_cmd_rad_s=0.1)
        for _ in range(20):
            one.advance(20)
        np.testing.assert_allclose(one.state.rb[0], batch.state.rb[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.state.llfc[0], batch.state.llfc[i], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("start_down_m", "vel_cmd", "airborne", "mode"), [
    (-25.0, [[0.0, 2.0, 0.0], [1.0, 0.0, -1.0]], True, LLFCMode.VELOCITY),  # sideways, climb
    (-25.0, [[0.0, 1.0, 1.5], [0.0, 0.0, 2.5]], True, LLFCMode.VELOCITY),   # descents
    (0.0, [[0.0, 0.0, -1.0], [0.5, 0.0, -2.0]], False, LLFCMode.VELOCITY),  # from the ground
])
def test_warm_started_inflow_flies_the_cold_solvers_trajectory(start_down_m, vel_cmd,
                                                               airborne, mode):
    """The rotor inflow warm-started from the last step (one Newton step) flies what a
    fully converged cold start every step flies, in gusty wind, for 2 s: sideways and
    climbing, descending (the branch where V_c + v_i can approach 0), and spinning up from
    rest on the ground; positions within 0.1 mm, rotor speeds within 0.01 rad/s."""
    wind = WindParams(mean_speed_m_s=20 / 3.6, sigma_m_s=2.0)
    sims = [Simulator(n=2, wind=wind, seed=5) for _ in range(2)]
    for sim in sims:
        sim.reset(np.array([[0.0, 0.0, start_down_m], [0.0, 3.0, start_down_m]]), 0.0,
                  airborne=airborne)
        sim.set_inputs(mode=mode, vel_cmd_ned_m_s=np.array(vel_cmd))
    warm, cold = sims
    for _ in range(800):
        warm.advance(1)
        cold.state.inflow_m_s[:] = np.nan                  # forces the cold solve
        cold.advance(1)
    assert np.all(np.isfinite(warm.state.inflow_m_s))
    np.testing.assert_allclose(warm.state.rb[:, 0:3], cold.state.rb[:, 0:3], atol=1e-4)
    np.testing.assert_allclose(warm.state.omega_rotor_rad_s, cold.state.omega_rotor_rad_s,
                               atol=1e-2)
    start = np.array([[0.0, 0.0, start_down_m], [0.0, 3.0, start_down_m]])
    moved = np.linalg.norm(warm.state.rb[:, 0:3] - start, axis=1)
    assert np.all(moved > 0.5)                             # it really manoeuvred


def test_parallel_driver_equals_serial_driver():
    """A batch large enough for the threaded driver gives the serial driver's numbers."""
    n = 80
    wind = WindParams(mean_speed_m_s=10 / 3.6)
    sim = Simulator(n=n, wind=wind, seed=5)
    sim.reset(np.tile([0.0, 0.0, -20.0], (n, 1)), 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    noise = draw_wind_noise(sim.rngs, 200)
    par = advance(sim.params, sim.wind, sim.state, sim.inputs, noise, 200)
    ser_state = sim.state
    for lo in range(0, n, 16):  # batches of 16 run the serial driver
        part = type(ser_state)(*(a[lo:lo + 16] for a in ser_state))
        inp = SimInputs(*(a[lo:lo + 16] for a in sim.inputs))
        wf = type(sim.wind)(*(a[lo:lo + 16] if np.ndim(a) else a for a in sim.wind))
        got = advance(sim.params, wf, part, inp, noise[lo:lo + 16], 200)
        np.testing.assert_allclose(got.rb, par.rb[lo:lo + 16], rtol=0, atol=1e-12)


def test_non_finite_state_is_frozen_and_flagged_without_touching_others():
    """A trajectory whose state turns NaN is frozen and flagged diverged; the rest fly on."""
    sim = Simulator(n=3, seed=1)
    sim.reset(np.tile([0.0, 0.0, -20.0], (3, 1)), 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    sim.state.rb[1, 10] = np.nan
    st = sim.advance(40)
    assert st.diverged.tolist() == [False, True, False]
    assert np.all(np.isfinite(st.rb[[0, 2]]))
    assert st.tick.tolist() == [40, 0, 40]


def test_inactive_trajectories_are_not_stepped():
    """``active = False`` leaves a trajectory's state untouched (the study's early stop)."""
    sim = Simulator(n=2, seed=1)
    sim.reset(np.tile([0.0, 0.0, -20.0], (2, 1)), 0.0)
    sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=[1.0, 0.0, 0.0],
                   active=np.array([True, False]))
    before = sim.state.copy()
    st = sim.advance(200)
    np.testing.assert_array_equal(st.rb[1], before.rb[1])
    assert st.rb[0, 0] > before.rb[0, 0]


def test_disarmed_on_the_ground_rests_on_its_feet():
    """A disarmed drone placed on the ground settles on its feet and stays there."""
    sim = Simulator(n=1, seed=1)
    feet_z = float(sim.params.ground.feet_frd_m[0, 2])
    sim.reset(np.array([[0.0, 0.0, -feet_z]]), 0.0, airborne=False)
    st = sim.advance(800)
    assert st.on_ground[0]
    assert abs(st.vel_ned_m_s[0]).max() < 1e-3
    sag = st.pos_ned_m[0, 2] + feet_z
    weight = sim.params.weight_n
    assert sag == pytest.approx(weight / (4 * sim.params.ground.stiffness_n_m), rel=0.05)


@pytest.mark.parametrize("make", [
    lambda: SimParams(dt_s=0.0),
    lambda: SimParams(dt_s=-1 / 400),
    lambda: SimParams(dt_s=float("nan")),
    lambda: SimParams(rigid=RigidBodyParams(mass_kg=-20.0)),
    lambda: SimParams(frame="hexa_x"),
    lambda: SimParams(rigid="heavy"),
])
def test_bad_simulation_parameters_are_refused(make):
    """Non-positive/NaN dt, negative mass, an unknown frame or a wrong type raise ParameterError."""
    with pytest.raises(ParameterError):
        make()
