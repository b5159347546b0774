"""LiDAR cable-pose sensor: timing, noise, dropouts, field of view, MQTT payload."""

import json
import math

import numpy as np
import pytest

from sim_bridge.physics.cable import CableParams
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.lidar import LidarModel, LidarParams, LidarScans, mqtt_payload
from sim_bridge.physics.quat import from_euler_t

CABLE = CableParams()
H = CABLE.height_m
DT = 1.0 / 400.0
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
EXACT = LidarParams(noise_y_m=0.0, noise_z_m=0.0, noise_yaw_rad=0.0, dropout_probability=0.0,
                    latency_s=0.0, random_phase=False)


def _rngs(n, seed=0):
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def _hover(n, y_offset_m=-1.0, dz_m=2.0):
    """N drones hovering level, dz_m above and y_offset_m east of the conductor."""
    pos = np.tile([0.0, y_offset_m, -H - dz_m], (n, 1))
    return pos, np.tile(LEVEL, (n, 1))


def _run(model, seconds, pos, q, t0=0.0):
    """Step at 400 Hz; list of (t_s, LidarScans) for the calls that delivered something."""
    out = []
    for k in range(round(seconds / DT)):
        t = t0 + k * DT
        scans = model.step(t, pos, q)
        if scans.delivered.any():
            out.append((t, scans))
    return out


def test_scans_come_at_the_configured_rate():
    """At 12 Hz with no dropout a 10 s run delivers 120 scans, stamps one period apart."""
    params = EXACT._replace(rate_hz=12.0)
    pos, q = _hover(1)
    got = _run(LidarModel(params, CABLE, _rngs(1)), 10.0, pos, q)
    stamps = np.array([s.stamp_s[0] for _, s in got])
    seqs = np.array([s.seq[0] for _, s in got])
    assert len(got) == 120
    np.testing.assert_array_equal(seqs, np.arange(120))
    assert np.all(np.abs(np.diff(stamps) - 1.0 / 12.0) <= DT + 1e-12)
    assert abs(np.mean(np.diff(stamps)) - 1.0 / 12.0) < 1e-4


def test_scans_arrive_latency_after_their_stamp():
    """Each scan is delivered latency_s (+ the jitter, + < one step) after its stamp."""
    pos, q = _hover(1)
    fixed = _run(LidarModel(EXACT._replace(latency_s=0.05), CABLE, _rngs(1)), 3.0, pos, q)
    delay = np.array([t - s.stamp_s[0] for t, s in fixed])
    assert np.all(delay >= 0.05 - 1e-12)
    assert np.all(delay < 0.05 + DT + 1e-12)
    jittery = _run(LidarModel(EXACT._replace(latency_s=0.05, latency_jitter_s=0.03), CABLE,
                              _rngs(1)), 6.0, pos, q)
    delay = np.array([t - s.stamp_s[0] for t, s in jittery])
    assert np.all(delay >= 0.05 - 1e-12)
    assert np.all(delay < 0.08 + DT + 1e-12)
    assert np.ptp(delay) > 0.02
    assert np.all(np.diff([s.seq[0] for _, s in jittery]) == 1)  # still in order


def test_stamp_carries_the_pose_sampled_at_that_time():
    """The pose in a delayed scan is the truth at its stamp, not at delivery."""
    model = LidarModel(EXACT._replace(latency_s=0.1), CABLE, _rngs(1))
    q = np.tile(LEVEL, (1, 1))
    for k in range(400):
        t = k * DT
        pos = np.array([[0.0, -0.5 * t, -H - 2.0]])  # drifting west at 0.5 m/s
        scans = model.step(t, pos, q)
        if scans.delivered[0]:
            assert scans.y_m[0, 0] == pytest.approx(0.5 * scans.stamp_s[0], abs=1e-12)
            assert t - scans.stamp_s[0] >= 0.1 - 1e-12


def test_noise_has_the_configured_standard_deviations():
    """y, z, yaw errors are zero-mean with σ = 0.02 m, 0.02 m, 0.01 rad (within 4 %)."""
    params = LidarParams(dropout_probability=0.0)
    n = 300
    pos, q = _hover(n)
    got = _run(LidarModel(params, CABLE, _rngs(n, seed=1)), 3.0, pos, q)
    valid = np.concatenate([s.valid[s.delivered, 0] for _, s in got])
    assert valid.all()
    err = {name: np.concatenate([getattr(s, name)[s.delivered, 0] for _, s in got]) - truth
           for name, truth in (("y_m", 1.0), ("z_m", 2.0), ("yaw_rad", 0.0))}
    assert err["y_m"].size > 10_000
    for name, sigma in (("y_m", 0.02), ("z_m", 0.02), ("yaw_rad", 0.01)):
        assert np.std(err[name]) == pytest.approx(sigma, rel=0.04)
        assert abs(np.mean(err[name])) < 4.0 * sigma / math.sqrt(err[name].size)


def test_noise_grows_with_range_when_asked():
    """noise_growth_per_m = 0.5 at 2 m range doubles σ_y."""
    params = LidarParams(dropout_probability=0.0, noise_growth_per_m=0.5)
    n = 200
    pos, q = _hover(n, y_offset_m=0.0)
    got = _run(LidarModel(params, CABLE, _rngs(n, seed=2)), 2.0, pos, q)
    y = np.concatenate([s.y_m[s.delivered, 0] for _, s in got])
    assert np.std(y) == pytest.approx(0.04, rel=0.06)


def test_dropout_fraction_matches_the_probability():
    """With p = 0.2 about a fifth of the scans never arrive; seq shows the gaps."""
    params = EXACT._replace(dropout_probability=0.2)
    n = 100
    pos, q = _hover(n)
    model = LidarModel(params, CABLE, _rngs(n, seed=3))
    got = _run(model, 4.0, pos, q)
    delivered = sum(int(s.delivered.sum()) for _, s in got)
    scanned = int(np.sum(model.scans_taken))
    frac = 1.0 - delivered / scanned
    assert scanned == n * 60
    assert abs(frac - 0.2) < 4.0 * math.sqrt(0.2 * 0.8 / scanned)
    one = [s.seq[0] for _, s in got if s.delivered[0]]
    assert np.all(np.diff(one) >= 1)
    assert np.any(np.diff(one) > 1)


@pytest.mark.parametrize(("y_offset_m", "dz_m", "roll_rad", "yaw_rad", "seen"), [
    (-1.0, 2.0, 0.0, 0.0, True),
    (-3.0, 2.0, 0.0, 0.0, True),  # 56° aside
    (-3.6, 2.0, 0.0, 0.0, False),  # 61° aside
    (0.0, 14.0, 0.0, 0.0, True),
    (0.0, 16.0, 0.0, 0.0, False),  # beyond 15 m
    (0.0, 0.05, 0.0, 0.0, False),  # closer than 0.1 m
    (0.0, -2.0, 0.0, 0.0, False),  # above the drone
    (0.0, 2.0, 0.0, 1.0, True),  # 57° yaw
    (0.0, 2.0, 0.0, 1.1, False),  # 63° yaw
    (0.0, 2.0, 1.1, 0.0, False),  # rolled 63°: the cable is off to the side
])
def test_field_of_view_cuts_off_conductors(y_offset_m, dz_m, roll_rad, yaw_rad, seen):
    """Conductors outside the cross-track angle, range window or yaw limit are not reported,
    yet the scan is still delivered (with an empty cables list)."""
    pos, _ = _hover(1, y_offset_m, dz_m)
    q = np.array([from_euler_t(roll_rad, 0.0, yaw_rad)])
    scans = LidarModel(EXACT, CABLE, _rngs(1)).step(0.0, pos, q)
    assert scans.delivered[0]
    assert bool(scans.valid[0, 0]) is seen
    payload = mqtt_payload(scans)
    assert len(payload["cables"]) == int(seen)
    if not seen:
        assert math.isnan(scans.y_m[0, 0])


def test_conductor_beyond_the_towers_is_not_reported():
    """Past the end of the span there is no conductor to see."""
    pos = np.array([[155.0, 0.0, -H - 2.0]])
    scans = LidarModel(EXACT, CABLE, _rngs(1)).step(0.0, pos, LEVEL[None])
    assert scans.delivered[0]
    assert not scans.valid[0, 0]


def test_quality_falls_with_range_and_stays_in_unit_interval():
    """Quality = 0.95 − 0.02/m × range, clipped to [0, 1]."""
    qualities = []
    for dz in (1.0, 5.0, 10.0):
        pos, q = _hover(1, 0.0, dz)
        qualities.append(LidarModel(EXACT, CABLE, _rngs(1)).step(0.0, pos, q).quality[0, 0])
    np.testing.assert_allclose(qualities, [0.93, 0.85, 0.75], atol=1e-12)
    steep = EXACT._replace(quality_drop_per_m=1.0)
    pos, q = _hover(1, 0.0, 5.0)
    assert LidarModel(steep, CABLE, _rngs(1)).step(0.0, pos, q).quality[0, 0] == 0.0


def test_noisy_yaw_stays_a_line_angle():
    """Yaw near 90° with noise wraps within (−π/2, π/2] instead of exceeding it."""
    params = LidarParams(noise_yaw_rad=0.2, dropout_probability=0.0,
                         fov_yaw_half_angle_rad=math.pi / 2)
    n = 200
    pos, _ = _hover(n, 0.0, 2.0)
    q = np.tile(from_euler_t(0.0, 0.0, -1.5), (n, 1))  # truth yaw_b = +1.5
    got = _run(LidarModel(params, CABLE, _rngs(n, seed=4)), 0.5, pos, q)
    yaw = np.concatenate([s.yaw_rad[s.delivered, 0] for _, s in got])
    assert np.all(yaw <= math.pi / 2)
    assert np.all(yaw > -math.pi / 2)
    assert np.any(yaw < 0.0)


def test_payload_matches_the_design_schema():
    """The payload is exactly {v, stamp, seq, cables[{id, y, z, yaw, quality}]} of plain
    JSON numbers, with each conductor's id; nothing for an undelivered trajectory."""
    cable = CableParams(conductor_offsets_m=[0.0, 1.0, 40.0], conductor_ids=[11, 12, 13])
    model = LidarModel(LidarParams(random_phase=False, dropout_probability=0.0, latency_s=0.0),
                       cable, _rngs(2))
    pos = np.array([[0.0, -0.5, -H - 2.0], [0.0, -0.5, -H - 2.0]])
    scans = model.step(0.0, pos, np.tile(LEVEL, (2, 1)))
    payload = mqtt_payload(scans, 1)
    assert set(payload) == {"v", "stamp", "seq", "cables"}
    assert payload["v"] == 1
    assert payload["seq"] == 0
    assert payload["stamp"] == 0.0
    assert [c["id"] for c in payload["cables"]] == [11, 12]  # 40 m aside is out of view
    for c in payload["cables"]:
        assert set(c) == {"id", "y", "z", "yaw", "quality"}
        assert type(c["id"]) is int
        assert all(type(c[k]) is float for k in ("y", "z", "yaw", "quality"))
        assert 0.0 <= c["quality"] <= 1.0
    assert payload["cables"][0]["y"] == pytest.approx(0.5, abs=0.1)
    assert payload["cables"][1]["y"] == pytest.approx(1.5, abs=0.1)
    assert json.loads(json.dumps(payload, allow_nan=False)) == payload
    assert mqtt_payload(model.step(DT, pos, np.tile(LEVEL, (2, 1))), 0) is None


def _record(n, seed, seconds=2.0, params=None):
    params = params or LidarParams(dropout_probability=0.3, latency_jitter_s=0.02)
    pos, q = _hover(n)
    model = LidarModel(params, CABLE, _rngs(n, seed), block_scans=5)
    rng = np.random.default_rng(99)
    rows = []
    for k in range(int(seconds / DT)):
        wobble = pos + rng.normal(0.0, 0.01, (1, 3))  # the same truth for every trajectory
        rows.append(model.step(k * DT, wobble, q))
    return rows


def test_same_seeds_reproduce_and_other_seeds_differ():
    """Identical seeds give identical scans; another seed gives other noise."""
    a, b, c = _record(3, 7), _record(3, 7), _record(3, 8)
    for x, y in zip(a, b, strict=True):
        for fx, fy in zip(x, y, strict=True):
            np.testing.assert_array_equal(fx, fy)
    ya = np.concatenate([s.y_m[s.delivered, 0] for s in a])
    yc = np.concatenate([s.y_m[s.delivered, 0] for s in c])
    assert ya.size
    assert yc.size
    assert not np.array_equal(ya[:5], yc[:5])


def test_batch_of_n_equals_n_batches_of_one():
    """A batch of 5 gives exactly what 5 single-trajectory models with the same streams give."""
    n, seed = 5, 11
    batch = _record(n, seed)
    streams = np.random.SeedSequence(seed).spawn(n)
    pos, q = _hover(1)
    params = LidarParams(dropout_probability=0.3, latency_jitter_s=0.02)
    for i in range(n):
        model = LidarModel(params, CABLE, [np.random.default_rng(streams[i])], block_scans=5)
        rng = np.random.default_rng(99)
        for k, scans in enumerate(batch):
            single = model.step(k * DT, pos + rng.normal(0.0, 0.01, (1, 3)), q)
            for name in LidarScans._fields[:-1]:
                np.testing.assert_array_equal(getattr(single, name)[0], getattr(scans, name)[i],
                                              err_msg=name)


@pytest.mark.parametrize("kwargs", [
    {"rate_hz": 9.0},
    {"rate_hz": 25.0},
    {"latency_s": -0.01},
    {"latency_jitter_s": 0.07},  # ≥ one period at 15 Hz
    {"noise_y_m": -0.1},
    {"noise_yaw_rad": math.nan},
    {"dropout_probability": 1.5},
    {"fov_cross_half_angle_rad": 0.0},
    {"fov_yaw_half_angle_rad": 2.0},
    {"min_range_m": 5.0, "max_range_m": 4.0},
    {"quality_max": 1.2},
    {"quality_drop_per_m": -0.1},
    {"random_phase": "yes"},
])
def test_bad_lidar_parameters_are_refused(kwargs):
    """Rates outside 10–20 Hz, negative noise, reordering jitter etc. raise ParameterError."""
    with pytest.raises(ParameterError):
        LidarParams(**kwargs)


def test_model_refuses_bad_arguments():
    """No generators, non-Generator streams, wrong param types or batch sizes are refused."""
    with pytest.raises(ParameterError):
        LidarModel(LidarParams(), CABLE, [])
    with pytest.raises(ParameterError):
        LidarModel(LidarParams(), CABLE, [np.random.RandomState(0)])
    with pytest.raises(ParameterError):
        LidarModel(CABLE, CABLE, _rngs(1))
    model = LidarModel(LidarParams(), CABLE, _rngs(2))
    with pytest.raises(ValueError, match="expected 2 poses"):
        model.step(0.0, *_hover(3))
    with pytest.raises(ParameterError):
        model.step(math.nan, *_hover(2))
