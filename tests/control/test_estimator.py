"""Cable-frame estimator: levelling geometry, signs, latency compensation, filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control import (
    CableMeasurement,
    EstimatorParams,
    ParameterError,
    Telemetry,
    estimate,
    init_estimator,
    level_measurement,
)


def _rot_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX Euler → rotation body FRD → NED."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _lidar(roll, pitch, yaw, cable_dir, p0_ned):
    """What a perfect LiDAR reports for a horizontal conductor through p0 (drone at 0)."""
    r = _rot_ned_frd(roll, pitch, yaw)
    u = np.array([math.cos(cable_dir), math.sin(cable_dir), 0.0])
    bx = r[:, 0]
    s = -(bx @ p0_ned) / (bx @ u)
    p_b = r.T @ (p0_ned + s * u)
    d_b = r.T @ u
    yaw_b = math.atan2(d_b[1], d_b[0])
    if yaw_b > math.pi / 2:
        yaw_b -= math.pi
    elif yaw_b <= -math.pi / 2:
        yaw_b += math.pi
    return p_b[1], p_b[2], yaw_b


def _expected(yaw, cable_dir, p0_ned):
    """Cable-frame truth: y of the drone, height above, heading − nearest cable direction."""
    err = (yaw - cable_dir + math.pi) % (2 * math.pi) - math.pi
    chi = cable_dir
    if abs(err) > math.pi / 2:
        chi += math.pi
        err = (yaw - chi + math.pi) % (2 * math.pi) - math.pi
    y_axis = np.array([-math.sin(chi), math.cos(chi), 0.0])
    return -(p0_ned @ y_axis), p0_ned[2], err


def _tel(n=1, roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0, r=0.0, vel=(0.0, 0.0, 0.0)):
    a = lambda v: np.full(n, float(v))  # noqa: E731
    return Telemetry(a(roll), a(pitch), a(yaw), a(p), a(q), a(r),
                     np.broadcast_to(np.asarray(vel, dtype=float), (n, 3)).copy())


def _meas(y, z, yaw, age=0.0, valid=True, n=1):
    a = lambda v: np.full(n, float(v))  # noqa: E731
    return CableMeasurement(a(y), a(z), a(yaw), a(age), np.full(n, valid))


class TestLevelling:
    def test_level_drone_right_of_cable_sign(self):
        """A conductor 1 m to the body's right and 2 m below puts the drone at y = −1, h = 2."""
        y, h, yaw = level_measurement(np.array([1.0]), np.array([2.0]), np.array([0.0]),
                                      np.array([0.0]), np.array([0.0]))
        assert y[0] == pytest.approx(-1.0)
        assert h[0] == pytest.approx(2.0)
        assert yaw[0] == pytest.approx(0.0)

    def test_nose_right_of_conductor_is_positive_yaw_error(self):
        """Nose turned +0.2 rad from the conductor: the LiDAR sees −0.2, the error is +0.2."""
        _, _, yaw = level_measurement(np.array([0.0]), np.array([1.0]), np.array([-0.2]),
                                      np.array([0.0]), np.array([0.0]))
        assert yaw[0] == pytest.approx(0.2)

    @pytest.mark.parametrize(("roll", "pitch", "yaw", "cable_dir", "p0"), [
        (0.0, 0.0, 0.3, 0.0, (0.0, 1.5, 2.0)),
        (0.15, 0.0, 0.0, 0.0, (0.0, -0.8, 1.7)),
        (0.0, -0.12, 0.1, 0.05, (0.5, 0.6, 2.2)),
        (0.2, 0.1, 2.9, -3.0, (1.0, -0.4, 1.2)),
        (-0.1, 0.08, -1.2, 0.4, (0.0, 0.3, 0.9)),
        (0.05, -0.05, 3.1, 0.0, (2.0, 1.0, 2.5)),
    ])
    def test_recovers_world_geometry(self, roll, pitch, yaw, cable_dir, p0):
        """Levelling a perfect LiDAR pose of a known world gives the true cable-frame state."""
        p0 = np.array(p0)
        yb, zb, yawb = _lidar(roll, pitch, yaw, cable_dir, p0)
        y, h, err = level_measurement(np.array([yb]), np.array([zb]), np.array([yawb]),
                                      np.array([roll]), np.array([pitch]))
        ey, eh, eerr = _expected(yaw, cable_dir, p0)
        assert y[0] == pytest.approx(ey, abs=1e-9)
        assert h[0] == pytest.approx(eh, abs=1e-9)
        assert err[0] == pytest.approx(eerr, abs=1e-9)

    def test_yaw_error_folds_to_half_pi(self):
        """A conductor seen at ±(π/2 − ε) folds to an error near ∓π/2, inside [−π/2, π/2)."""
        _, _, yaw = level_measurement(np.zeros(3), np.ones(3),
                                      np.array([math.pi / 2, math.pi / 2 - 1e-3, -1.2]),
                                      np.zeros(3), np.zeros(3))
        assert np.all(yaw >= -math.pi / 2)
        assert np.all(yaw < math.pi / 2)


class TestEstimate:
    def test_first_scan_is_taken_as_is(self):
        """With no fix yet, the first valid scan sets the state directly and marks it valid."""
        st = init_estimator(1)
        st, out = estimate(EstimatorParams(), st, _meas(1.0, 2.0, 0.0, age=0.0), _tel(), 0.0)
        assert out.valid[0]
        assert out.y_m[0] == pytest.approx(-1.0)
        assert out.h_m[0] == pytest.approx(2.0)
        assert out.age_s[0] == pytest.approx(0.0)

    def test_no_fix_is_invalid_and_nan(self):
        """Before any valid scan the output is invalid, its state NaN and its age infinite."""
        _, out = estimate(EstimatorParams(), init_estimator(1),
                          _meas(1.0, 2.0, 0.0, valid=False), _tel(), 0.0)
        assert not out.valid[0]
        assert math.isnan(out.y_m[0])
        assert out.age_s[0] == math.inf

    def test_latency_compensation_uses_velocity(self):
        """A scan 0.1 s old while moving right at 1 m/s is advanced by 0.1 m in y."""
        _, out = estimate(EstimatorParams(), init_estimator(1), _meas(1.0, 2.0, 0.0, age=0.1),
                          _tel(vel=(0.0, 1.0, 0.2)), 10.0)
        assert out.y_m[0] == pytest.approx(-1.0 + 0.1)
        assert out.h_m[0] == pytest.approx(2.0 - 0.02)
        assert out.y_rate_m_s[0] == pytest.approx(1.0)
        assert out.h_rate_m_s[0] == pytest.approx(-0.2)

    def test_latency_compensation_of_yaw(self):
        """A scan 0.1 s old while yawing at 0.5 rad/s is advanced by 0.05 rad."""
        _, out = estimate(EstimatorParams(), init_estimator(1), _meas(0.0, 2.0, 0.0, age=0.1),
                          _tel(r=0.5), 1.0)
        assert out.yaw_err_rad[0] == pytest.approx(0.05)
        assert out.yaw_rate_rad_s[0] == pytest.approx(0.5)

    def test_rates_in_cable_frame(self):
        """North velocity with the conductor running east is a lateral rate (y_C = south)."""
        # Heading east, conductor along the heading: x_C = east, y_C = south.
        _, out = estimate(EstimatorParams(), init_estimator(1), _meas(0.0, 2.0, 0.0),
                          _tel(yaw=math.pi / 2, vel=(1.0, 0.5, 0.0)), 0.0)
        assert out.x_rate_m_s[0] == pytest.approx(0.5)
        assert out.y_rate_m_s[0] == pytest.approx(-1.0)

    def test_repeated_scan_is_not_fused_again(self):
        """The same scan (same sensor time) is dead-reckoned, not blended in twice."""
        p = EstimatorParams(gain_y=0.5)
        st, _ = estimate(p, init_estimator(1), _meas(1.0, 2.0, 0.0, age=0.0), _tel(), 0.0)
        st, out = estimate(p, st, _meas(0.0, 2.0, 0.0, age=0.0), _tel(), 0.0)  # same stamp
        assert out.y_m[0] == pytest.approx(-1.0)
        st, out = estimate(p, st, _meas(0.0, 2.0, 0.0, age=0.0), _tel(), 0.05)  # new stamp
        assert out.y_m[0] == pytest.approx(-0.5)
        assert out.age_s[0] == pytest.approx(0.0)

    def test_dead_reckoning_between_scans(self):
        """Between scans the state moves with the velocity and the age grows."""
        st, _ = estimate(EstimatorParams(), init_estimator(1), _meas(1.0, 2.0, 0.0), _tel(), 0.0)
        st, out = estimate(EstimatorParams(), st, _meas(1.0, 2.0, 0.0, age=0.1),
                           _tel(vel=(0.0, 0.5, 0.0)), 0.1)
        assert out.y_m[0] == pytest.approx(-1.0 + 0.05)
        assert out.age_s[0] == pytest.approx(0.1)

    def test_nan_telemetry_does_not_poison_state(self):
        """A NaN attitude gives non-finite outputs that tick; the filter state survives it."""
        p = EstimatorParams()
        st, _ = estimate(p, init_estimator(1), _meas(1.0, 2.0, 0.0), _tel(), 0.0)
        st2, out = estimate(p, st, _meas(1.0, 2.0, 0.0, age=0.02), _tel(roll=math.nan), 0.02)
        assert not np.isfinite(out.yaw_rate_rad_s[0])
        assert np.isfinite(st2.y_m[0])
        assert np.isfinite(st2.h_m[0])
        _, out = estimate(p, st2, _meas(1.0, 2.0, 0.0, age=0.0), _tel(), 0.04)
        assert out.y_m[0] == pytest.approx(-1.0)

    def test_yaw_error_continuous_when_heading_crosses_pi(self):
        """Heading swinging through ±π with the conductor ahead keeps y, h, yaw continuous."""
        p = EstimatorParams()
        ys, yaws = [], []
        for k, heading in enumerate([math.pi - 0.02, math.pi - 0.01, -math.pi + 0.01,
                                     -math.pi + 0.02]):
            yb, zb, yawb = _lidar(0.0, 0.0, heading, math.pi, np.array([0.0, 0.5, 2.0]))
            _, out = estimate(p, init_estimator(1), _meas(yb, zb, yawb), _tel(yaw=heading),
                              float(k))
            ys.append(out.y_m[0])
            yaws.append(out.yaw_err_rad[0])
        assert np.max(np.abs(np.diff(yaws))) < 0.03
        assert np.max(np.abs(np.diff(ys))) < 0.03

    def test_fused_yaw_is_continuous_across_the_fold(self):
        """Blending scans on both sides of the ±π/2 fold stays at the fold, not near zero."""
        p = EstimatorParams(gain_yaw=0.5)
        st, _ = estimate(p, init_estimator(1), _meas(0.0, 1.0, math.pi / 2 - 0.01), _tel(), 0.0)
        st, out = estimate(p, st, _meas(0.0, 1.0, -math.pi / 2 + 0.01), _tel(), 0.1)
        assert abs(out.yaw_err_rad[0]) == pytest.approx(math.pi / 2, abs=0.02)

    def test_batch_equals_single_runs(self):
        """A batch of 4 gives the same outputs as 4 batches of one."""
        rng = np.random.default_rng(3)
        n = 4
        meas = CableMeasurement(rng.normal(size=n), 2 + rng.normal(size=n),
                                rng.uniform(-1, 1, n), np.abs(rng.normal(0.05, 0.02, n)),
                                np.ones(n, bool))
        tel = Telemetry(*(rng.normal(0, 0.1, n) for _ in range(6)), rng.normal(size=(n, 3)))
        _, out = estimate(EstimatorParams(), init_estimator(n), meas, tel, 1.0)
        for i in range(n):
            mi = CableMeasurement(*(a[i:i + 1] for a in meas))
            ti = Telemetry(*(a[i:i + 1] for a in tel))
            _, oi = estimate(EstimatorParams(), init_estimator(1), mi, ti, 1.0)
            for a, b in zip(out, oi, strict=True):
                np.testing.assert_allclose(a[i:i + 1], b)

    @pytest.mark.parametrize("bad", [{"gain_y": 0.0}, {"gain_h": 1.5}, {"max_dt_s": -1.0},
                                     {"gain_yaw": math.nan}])
    def test_bad_params_rejected(self, bad):
        """Out-of-range estimator parameters raise ParameterError at construction."""
        with pytest.raises(ParameterError):
            EstimatorParams(**bad)


def test_missing_scan_with_infinite_age_keeps_the_prediction_without_warnings():
    """A scan slot with age inf/NaN (no scan yet, or a dead feed) is not fused, raises no
    floating-point warning (0 × inf) and leaves the dead-reckoned estimate finite."""
    p = EstimatorParams()
    st, out = estimate(p, init_estimator(1), _meas(1.0, 2.0, 0.0, age=0.05), _tel(), 0.0)
    assert out.valid[0]
    for k, age in enumerate((np.inf, np.nan)):
        st, out = estimate(p, st, _meas(5.0, 5.0, 0.3, age=age), _tel(vel=(0.0, 0.1, 0.0)),
                           0.02 * (k + 1))
        assert np.isfinite(out.y_m[0])
        assert np.isfinite(out.h_m[0])
        assert out.h_m[0] == pytest.approx(2.0, abs=1e-9)
