"""The closed-loop engine: batch independence, early stops, scoring at first contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envelope.engine import ChunkTask, Outcome, run_chunk, trajectory_seeds
from envelope.world import cable_frame_truth, sim_params, trimmed_hover
from tests.envelope.conftest import tiny_study

RESULT_FIELDS = ("outcome", "abort_reason", "failed_mask", "contact_part", "align_time_s",
                 "gate_time_s", "contact_time_s", "physics_steps")


def _task(study, cells, trials, trace=()):
    return ChunkTask(study, np.asarray(cells, dtype=np.int64), np.asarray(trials, np.int64),
                     np.asarray(trace, dtype=np.int64))


def test_a_batch_equals_its_trajectories_run_one_by_one():
    """Each trajectory's numbers are the same alone as inside a batch (with compaction)."""
    st = tiny_study()
    cells, trials = [0, 2, 3, 5], [1, 0, 1, 0]
    batch = run_chunk(_task(st, cells, trials))
    for k, (c, t) in enumerate(zip(cells, trials, strict=True)):
        one = run_chunk(_task(st, [c], [t]))
        for name in RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(one, name)[0], getattr(batch, name)[k],
                                          err_msg=name)


def test_seeds_depend_on_the_trajectory_only():
    """The wind/LiDAR streams are keyed by (iz, iy, trial, stream), nothing else."""
    a = trajectory_seeds(3, np.array([0, 1]), np.array([2, 2]), np.array([0, 0]), 0)
    b = trajectory_seeds(3, np.array([1]), np.array([2]), np.array([0]), 0)
    draw = [np.random.default_rng(s).standard_normal(4) for s in (*a, *b)]
    np.testing.assert_array_equal(draw[1], draw[2])
    assert not np.array_equal(draw[0], draw[1])
    lidar = trajectory_seeds(3, np.array([1]), np.array([2]), np.array([0]), 1)
    assert not np.array_equal(np.random.default_rng(lidar[0]).standard_normal(4), draw[2])


def test_still_air_tsls_lands_and_stops_at_first_contact():
    """TSLS from 1 m aside, 2 m above, still air: success in the legs zone, stopped at the
    contact tick (not flown on), gate and alignment times recorded."""
    st = tiny_study(strategies=["TSLS"], wind={"mean_km_h": [0.0], "sigma_km_h": 0.0},
                    grid={"y0_m": [1.0], "z0_m": [2.0]}, trials=1,
                    durations={"trim_s": 1.0, "settle_s": 0.3, "max_s": 25.0})
    r = run_chunk(_task(st, [0], [0]))
    assert r.outcome[0] == Outcome.SUCCESS
    assert r.failed_mask[0] == 0
    assert r.contact_part[0] == 1
    assert 0.0 < r.align_time_s[0] < r.gate_time_s[0] < r.contact_time_s[0] < 20.0
    # stopped within one control tick of the contact
    contact_tick = (r.contact_time_s[0] + 0.3) * 400.0
    assert r.physics_steps[0] - contact_tick <= 8 + 1e-6
    assert r.physics_steps[0] < 25.0 * 400


def test_outcomes_are_consistent():
    """SUCCESS has no failed check and a legs-zone contact; FAILED has a failed check;
    ABORTED a reason; TIMEOUT neither contact nor reason."""
    st = tiny_study(wind={"mean_km_h": [15.0]})
    r = run_chunk(_task(st, np.repeat(np.arange(st.n_cells), 2), np.tile([0, 1], st.n_cells)))
    assert (r.outcome != Outcome.NOT_RUN).all()
    ok = r.outcome == Outcome.SUCCESS
    assert (r.failed_mask[ok] == 0).all()
    assert (r.contact_part[ok] == 1).all()
    failed = r.outcome == Outcome.FAILED
    assert (r.failed_mask[failed] != 0).all()
    assert ((r.abort_reason != 0) == (r.outcome == Outcome.ABORTED)).all()
    assert np.isnan(r.contact_time_s[r.outcome == Outcome.TIMEOUT]).all()


def test_align_objective_stops_when_aligned_and_times_out_when_slow():
    """align: a good gain aligns and stops early; Kp 0.05 cannot align in 5 s."""
    st = tiny_study(objective="align", strategies=["TSLS"], trials=1,
                    grid={"y0_m": [1.2], "z0_m": [2.0]},
                    gains={"kp_y": [0.05, 1.1], "kd_y": [0.3]})
    slow = run_chunk(_task(st, [0], [0]))
    fast = run_chunk(_task(st, [1], [0], trace=[0]))
    assert fast.outcome[0] == Outcome.SUCCESS
    assert fast.align_time_s[0] <= st.align.limit_s
    limit_steps = (st.durations.settle_s + st.align.limit_s + st.align.hold_s) * 400
    assert fast.physics_steps[0] < limit_steps - 400
    assert slow.outcome[0] == Outcome.TIMEOUT
    assert math.isnan(slow.align_time_s[0])
    assert slow.physics_steps[0] <= limit_steps + 16
    y = fast.trace_y_m[0]
    assert y[0] == pytest.approx(1.2, abs=0.05)
    assert abs(y[np.isfinite(y)][-1]) <= st.align.y_tol_m


def test_trimmed_hover_holds_station_in_wind():
    """The trimmed start at 20 km/h drifts less than 3 cm in 2 s of position hold (untrimmed
    it is blown tens of centimetres downwind)."""
    rb, *_ = trimmed_hover(20 / 3.6, 90.0, 0.0, 6.0)
    assert abs(rb[4]) < 0.05                                          # east velocity
    st = tiny_study(strategies=["TSLS"], grid={"y0_m": [1.0], "z0_m": [2.0]}, trials=1,
                    wind={"mean_km_h": [20.0], "sigma_km_h": 0.0},
                    durations={"trim_s": 6.0, "settle_s": 2.0, "max_s": 2.1})
    r = run_chunk(_task(st, [0], [0], trace=[0]))
    y = r.trace_y_m[0][:100]
    assert np.nanmax(np.abs(y - 1.0)) < 0.03
    st0 = tiny_study(strategies=["TSLS"], grid={"y0_m": [1.0], "z0_m": [2.0]}, trials=1,
                     wind={"mean_km_h": [20.0], "sigma_km_h": 0.0},
                     durations={"trim_s": 0.0, "settle_s": 2.0, "max_s": 2.1})
    y0 = run_chunk(_task(st0, [0], [0], trace=[0])).trace_y_m[0][:100]
    assert np.nanmax(np.abs(y0 - 1.0)) > 0.15


def test_cable_frame_truth_signs():
    """A drone 1 m east of the north–south conductor, 2 m above, nose 0.2 rad right,
    moving east and up: y = +1, h = 2, yaw error +0.2, ẏ > 0, ḣ > 0."""
    from sim_bridge.physics.quat import from_euler_t

    rb = np.zeros((1, 13))
    rb[0, 0:3] = [0.0, 1.0, -22.0]
    rb[0, 3:6] = [0.0, 0.3, -0.1]
    rb[0, 6:10] = from_euler_t(0.0, 0.0, 0.2)
    t = cable_frame_truth(sim_params().cable, rb)
    assert t.y_m[0] == pytest.approx(1.0, abs=1e-9)
    assert t.h_m[0] == pytest.approx(2.0, abs=1e-9)
    assert t.yaw_err_rad[0] == pytest.approx(0.2, abs=1e-9)
    assert t.y_rate_m_s[0] == pytest.approx(0.3, abs=1e-9)
    assert t.h_rate_m_s[0] == pytest.approx(0.1, abs=1e-9)


def test_truth_matches_the_control_harness_scoring():
    """The engine's contact quantities equal tests/control/closed_loop.contact_quantities
    (the control core's own harness) on the same snapshot."""
    from sim_bridge.physics.quat import from_euler_t
    from tests.control.closed_loop import contact_quantities

    rb = np.zeros(13)
    rb[0:3] = [0.4, -0.12, -20.5]
    rb[3:6] = [0.05, -0.08, 0.15]
    rb[6:10] = from_euler_t(0.03, -0.02, 0.05)
    rb[10:13] = [0.01, -0.02, 0.04]
    t = cable_frame_truth(sim_params().cable, rb[None])
    ref = contact_quantities(rb, -20.0)
    for name in ("roll_rad", "roll_rate_rad_s", "h_rate_m_s", "h_m", "yaw_err_rad",
                 "yaw_rate_rad_s"):
        assert getattr(t, name)[0] == pytest.approx(float(ref[name][0]), abs=1e-9), name
    # the harness ignores the small yaw when projecting velocity and position
    assert t.y_m[0] == pytest.approx(float(ref["y_m"][0]), abs=0.02)
    assert t.y_rate_m_s[0] == pytest.approx(float(ref["y_rate_m_s"][0]), abs=0.01)
