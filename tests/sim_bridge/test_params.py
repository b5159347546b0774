"""The parameter set and store behind the parameter protocol."""

from __future__ import annotations

import math

import pytest

from sim_bridge.fcu.params import ParamSpec, ParamStore, ParamType, SetOutcome, copter_param_specs


def store() -> ParamStore:
    return ParamStore(copter_param_specs())


def test_names_fit_mavlink_and_are_sorted() -> None:
    """Every name fits PARAM_VALUE's 16 characters; the index order is the name order."""
    s = store()
    assert all(0 < len(n) <= 16 for n in s.names)
    assert list(s.names) == sorted(s.names)
    assert s.index_of(s.names[5]) == 5


def test_ardupilot_defaults() -> None:
    """Key defaults are ArduCopter's (GUID_TIMEOUT 3 s, DISARM_DELAY 10 s, X8 frame)."""
    s = store()
    assert s["GUID_TIMEOUT"] == 3.0
    assert s["DISARM_DELAY"] == 10
    assert s["FRAME_CLASS"] == 4
    assert s["SYSID_MYGCS"] == 255
    assert s["SR0_EXT_STAT"] == 0  # DESIGN.md: nothing is streamed until asked


@pytest.mark.parametrize(("name", "value", "outcome"), [
    ("GUID_TIMEOUT", 1.0, SetOutcome.OK),
    ("GUID_TIMEOUT", 9.0, SetOutcome.OUT_OF_RANGE),
    ("GUID_TIMEOUT", math.nan, SetOutcome.NOT_FINITE),
    ("GUID_TIMEOUT", math.inf, SetOutcome.NOT_FINITE),
    ("SYSID_THISMAV", 2, SetOutcome.READ_ONLY),
    ("NOT_A_PARAM", 1, SetOutcome.UNKNOWN),
    ("DISARM_DELAY", 200, SetOutcome.OUT_OF_RANGE),
])
def test_set_validates_at_the_boundary(name: str, value: float, outcome: SetOutcome) -> None:
    """Sets are refused when unknown, non-finite, out of range or read-only."""
    s = store()
    before = s.values()
    got, _ = s.set(name, value)
    assert got is outcome
    if outcome is not SetOutcome.OK:
        assert s.values() == before


def test_integer_types_round() -> None:
    """Integer parameters store the rounded value (as ArduPilot casts)."""
    s = store()
    assert s.set("DISARM_DELAY", 4.6) == (SetOutcome.OK, 5.0)
    assert s.spec("DISARM_DELAY").type is ParamType.INT8


def test_veto_hook() -> None:
    """A registered check can refuse a value its model cannot take."""
    s = store()
    s.add_check(lambda n, v: "too windy" if n == "SIM_WIND_SPD" and v > 20 else None)
    assert s.set("SIM_WIND_SPD", 25.0)[0] is SetOutcome.REJECTED
    assert s.reason("SIM_WIND_SPD", 25.0) == "too windy"
    assert s.set("SIM_WIND_SPD", 5.0)[0] is SetOutcome.OK


def test_spec_validation() -> None:
    """Names longer than 16 characters and defaults outside the range are refused."""
    with pytest.raises(ValueError, match="1-16"):
        ParamSpec("A" * 17, 0.0)
    with pytest.raises(ValueError, match="outside"):
        ParamSpec("X", 5.0, lo=0.0, hi=1.0)
    with pytest.raises(ValueError, match="duplicate"):
        ParamStore([ParamSpec("X", 0.0), ParamSpec("X", 1.0)])
