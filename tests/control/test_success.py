"""Success function: each tolerance on its own, cage contact, NaN, the sim adapter."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from companion.control import (
    ParameterError,
    SuccessCheck,
    Tolerances,
    failed_checks,
    landing_success,
)
from companion.control.success import describe_result, score_touchdown

GOOD = {"cable_in_legs_zone": True, "roll_rad": 0.01, "roll_rate_rad_s": 0.02, "x_rate_m_s": 0.0,
            "y_rate_m_s": 0.0, "h_rate_m_s": -0.15, "y_m": 0.02, "h_m": 0.5, "yaw_err_rad": 0.03,
            "yaw_rate_rad_s": 0.02}


def _score(**kw):
    return landing_success(Tolerances(), **{k: np.atleast_1d(v) for k, v in
                                            dict(GOOD, **kw).items()})


def test_good_landing_succeeds():
    """A slow, level, aligned descent onto the legs zone is a success with no failed check."""
    res = _score()
    assert res.success[0]
    assert failed_checks(res) == ()
    assert describe_result(res) == "success"


@pytest.mark.parametrize(("kw", "check"), [
    ({"cable_in_legs_zone": False}, SuccessCheck.LEGS_ZONE),
    ({"roll_rad": -0.09}, SuccessCheck.ROLL),
    ({"roll_rate_rad_s": 0.09}, SuccessCheck.ROLL_RATE),
    ({"h_rate_m_s": -0.25}, SuccessCheck.SPEED),
    ({"x_rate_m_s": 0.19}, SuccessCheck.SPEED),
    ({"y_rate_m_s": 0.12}, SuccessCheck.VEL_DIRECTION),
    ({"yaw_err_rad": -0.11}, SuccessCheck.YAW_ERR),
    ({"yaw_rate_rad_s": 0.11}, SuccessCheck.YAW_RATE),
])
def test_each_tolerance_fails_alone(kw, check):
    """Exceeding one tolerance fails the landing for exactly that reason."""
    res = _score(**kw)
    assert not res.success[0]
    assert failed_checks(res) == (check,)


def test_cage_contact_is_a_failure_with_that_reason():
    """Contact with the cable outside the legs zone (cage strike) fails on LEGS_ZONE."""
    res = _score(cable_in_legs_zone=False)
    assert failed_checks(res) == (SuccessCheck.LEGS_ZONE,)
    assert "LEGS_ZONE" in describe_result(res)


def test_velocity_towards_an_offset_cable_passes():
    """Moving down and sideways straight at a cable that is off to the side is on target."""
    res = _score(y_m=-0.1, h_m=0.3, y_rate_m_s=0.05, h_rate_m_s=-0.15)
    assert res.passed[0, SuccessCheck.VEL_DIRECTION]


def test_direction_ignored_when_nearly_still():
    """Below direction_min_speed_m_s the direction check passes whatever the direction."""
    res = _score(y_rate_m_s=0.01, h_rate_m_s=0.005)
    assert res.passed[0, SuccessCheck.VEL_DIRECTION]


def test_nan_fails():
    """A NaN quantity fails its check."""
    assert not _score(roll_rad=math.nan).success[0]


def test_batched_reasons():
    """A batch gives per-trajectory verdicts and per-condition booleans."""
    res = landing_success(Tolerances(), **{
        k: np.array([v, v]) for k, v in GOOD.items()} | {"roll_rad": np.array([0.0, 0.2])})
    assert res.success.tolist() == [True, False]
    assert res.passed.shape == (2, len(SuccessCheck))
    assert res.value[1, SuccessCheck.ROLL] == pytest.approx(0.2)


def test_tolerances_are_configurable():
    """Raising a tolerance turns that failure into a pass."""
    res = landing_success(Tolerances(roll_rad=0.2), **{
        k: np.atleast_1d(v) for k, v in dict(GOOD, roll_rad=0.15).items()})
    assert res.success[0]


@pytest.mark.parametrize("bad", [{"roll_rad": 0.0}, {"speed_m_s": -1.0},
                                 {"vel_direction_rad": 4.0}, {"yaw_rate_rad_s": math.nan}])
def test_bad_tolerances_rejected(bad):
    """Non-positive or non-finite tolerances raise ParameterError."""
    with pytest.raises(ParameterError):
        Tolerances(**bad)


def test_score_touchdown_adapter():
    """The sim's TouchdownState (duck-typed) is scored with the same tolerances."""
    td = SimpleNamespace(part=SimpleNamespace(name="LEGS_ZONE"), roll_rad=0.01,
                         roll_rate_rad_s=0.0, speed_m_s=0.15, velocity_to_cable_rad=0.1,
                         yaw_error_rad=-0.02, yaw_rate_rad_s=0.0)
    assert score_touchdown(td) == (True, "success")
    ok, why = score_touchdown(SimpleNamespace(**{**vars(td), "part": SimpleNamespace(
        name="CAGE")}))
    assert not ok
    assert "LEGS_ZONE" in why


def test_describe_result_uses_each_checks_comparison():
    """The text shows the comparison that failed: ">=" for the strict tolerances, ">" for
    VEL_DIRECTION (it passes at exactly its limit)."""
    res = _score(roll_rad=0.09, y_rate_m_s=0.12)
    angle = res.value[0, SuccessCheck.VEL_DIRECTION]
    assert describe_result(res) == (f"failed: ROLL 0.090 >= 0.080, VEL_DIRECTION {angle:.3f} > "
                                    f"0.500")
    at_limit = landing_success(Tolerances(vel_direction_rad=float(angle)), **{
        k: np.atleast_1d(v) for k, v in dict(GOOD, y_rate_m_s=0.12).items()})
    assert at_limit.passed[0, SuccessCheck.VEL_DIRECTION]


_ALONG = {"part": SimpleNamespace(name="LEGS_ZONE"), "roll_rad": 0.01, "roll_rate_rad_s": 0.0,
          "speed_m_s": 0.1, "velocity_to_cable_rad": math.pi / 2, "yaw_error_rad": 0.0,
          "yaw_rate_rad_s": 0.0}
"""The sim's TouchdownState of a drone sliding onto the cable at 0.1 m/s along it: no
cross-section velocity, so its angle to the cable reads π/2."""


def test_score_touchdown_agrees_with_landing_success_along_the_cable():
    """Moving only along the conductor, score_touchdown (given the cross-section speed)
    judges the direction like landing_success: it does not apply."""
    ok, why = score_touchdown(SimpleNamespace(**_ALONG, cross_speed_m_s=0.0))
    ref = _score(x_rate_m_s=0.1, y_rate_m_s=0.0, h_rate_m_s=0.0, roll_rad=0.01,
                 roll_rate_rad_s=0.0, yaw_err_rad=0.0, yaw_rate_rad_s=0.0)
    assert (ok, why) == (bool(ref.success[0]), describe_result(ref)) == (True, "success")


def test_score_touchdown_direction_applies_above_the_cross_speed_floor():
    """With a cross-section speed above direction_min_speed_m_s the angle is judged."""
    ok, why = score_touchdown(SimpleNamespace(**_ALONG, cross_speed_m_s=0.05))
    assert not ok
    assert why == "failed: VEL_DIRECTION 1.571 > 0.500"


def test_score_touchdown_without_cross_speed_falls_back_to_3d_speed():
    """A TouchdownState without cross_speed_m_s (the old call) still scores, with the 3-D
    speed standing in for the cross-section speed (never more lenient)."""
    ok, why = score_touchdown(SimpleNamespace(**_ALONG))
    assert not ok
    assert why == "failed: VEL_DIRECTION 1.571 > 0.500"
    slow = SimpleNamespace(**{**_ALONG, "speed_m_s": 0.01})
    assert score_touchdown(slow, Tolerances()) == (True, "success")
