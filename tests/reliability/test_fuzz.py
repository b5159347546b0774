"""Fuzzing (hypothesis) of the parsers that face the outside world: the companion's
cable-pose validator (MQTT payloads), the companion's MAVLink endpoint and the fake FCU's
MAVLink handlers. Inputs are random bytes and, more usefully, well-formed messages with
hostile field values (NaN, ±inf, extremes, wrong ids). Nothing may raise; an accepted
cable pose is always finite and in bounds; the fake FCU's demand stays finite."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.links.cable_pose import CablePose, CablePoseValidator, FeedLimits, Rejection
from companion.links.endpoint import Attitude, EkfStatus, LocalPosition, MavlinkEndpoint
from sim_bridge.fcu.endpoint import FcuEndpoint
from sim_bridge.fcu.params import ParamStore, copter_param_specs
from sim_bridge.fcu.state import resting_snapshot

FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])

# ---- cable pose -----------------------------------------------------------------------------

_hostile_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 2.0**53]),
    st.integers(min_value=-(2**70), max_value=2**70))
_any_value = st.recursive(
    st.one_of(st.none(), st.booleans(), _hostile_float, st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=10)
_cable = st.fixed_dictionaries(
    {"id": st.one_of(st.integers(-5, 70000), _any_value), "y": _hostile_float,
     "z": _hostile_float, "yaw": _hostile_float, "quality": _hostile_float},
    optional={"extra": _any_value})
_message = st.fixed_dictionaries(
    {"v": st.one_of(st.just(1), _any_value), "stamp": _hostile_float,
     "seq": st.one_of(st.integers(-10, 2**64), _any_value),
     "cables": st.one_of(st.lists(_cable, max_size=20), _any_value)})


def _check_pose(result: CablePose | Rejection, limits: FeedLimits) -> None:
    assert isinstance(result, CablePose | Rejection)
    if isinstance(result, CablePose):
        for name in ("t_recv_s", "t_meas_s", "stamp_s"):
            assert math.isfinite(getattr(result, name)), (name, result)
        assert len(result.conductors) <= limits.max_cables
        for c in result.conductors:
            assert isinstance(c.id, int)
            assert abs(c.y_frd_m) <= limits.max_abs_y_m
            assert limits.min_z_m <= c.z_frd_m <= limits.max_z_m
            assert math.isfinite(c.yaw_frd_rad)
            assert 0.0 <= c.quality <= 1.0


@FUZZ
@given(payloads=st.lists(st.one_of(st.binary(max_size=600), _message.map(
    lambda m: json.dumps(m, allow_nan=True).encode())), min_size=1, max_size=8))
def test_cable_pose_validator_never_raises(payloads: list[bytes]) -> None:
    """Any sequence of payloads: a pose or a rejection, counted; accepted poses sane."""
    limits = FeedLimits()
    v = CablePoseValidator(limits)
    for i, p in enumerate(payloads):
        _check_pose(v.submit(p, 100.0 + 0.07 * i, 1.7e9 + 0.07 * i), limits)
    assert v.counters["accepted"] + v.counters["rejected"] == len(payloads)


@FUZZ
@given(cables=st.lists(st.fixed_dictionaries({
    "id": st.integers(0, 3), "y": st.floats(-25, 25), "z": st.floats(-12, 35),
    "yaw": st.floats(-7, 7), "quality": st.floats(-0.5, 1.5)}), max_size=18),
    stamp=st.floats(-1e3, 1e6), seq=st.integers(-3, 10**6))
def test_nearly_valid_poses_respect_the_bounds(cables: list[dict[str, Any]], stamp: float,
                                               seq: int) -> None:
    """Plausible-looking messages near and beyond every bound: accepted only inside."""
    limits = FeedLimits()
    v = CablePoseValidator(limits)
    doc = {"v": 1, "stamp": stamp, "seq": seq, "cables": cables}
    for k in range(3):
        doc["seq"], doc["stamp"] = seq + k, stamp + 0.07 * k
        _check_pose(v.submit(json.dumps(doc), 50.0 + 0.07 * k, 1.7e9 + 0.07 * k), limits)


# ---- MAVLink messages with hostile fields -------------------------------------------------

_INT_BOUNDS = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
               "uint16_t": (0, 65535), "int32_t": (-(2**31), 2**31 - 1),
               "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
               "uint64_t": (0, 2**64 - 1)}


def _field(ftype: str, array_len: int) -> st.SearchStrategy[Any]:
    if ftype == "char":
        return st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126),
                       max_size=max(array_len, 1)).map(str.encode)
    if ftype in ("float", "double"):
        one: st.SearchStrategy[Any] = st.floats(allow_nan=True, allow_infinity=True,
                                                width=32 if ftype == "float" else 64)
    else:
        lo, hi = _INT_BOUNDS[ftype.replace("_mavlink_version", "")]
        one = st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0]))
    if array_len:
        return st.lists(one, min_size=array_len, max_size=array_len)
    return one


def _message_strategy(names: list[str]) -> st.SearchStrategy[bytes]:
    def build(name: str) -> st.SearchStrategy[bytes]:
        cls = getattr(mav, f"MAVLink_{name.lower()}_message")
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        fields = [_field(t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes,
                                                        strict=True)]
        src = st.tuples(st.sampled_from([1, 255, 42]), st.sampled_from([1, 190, 191, 0]))

        def encode(args: tuple[Any, ...]) -> bytes:
            (sysid, compid), values = args[0], args[1:]
            m = cls(*values)
            link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            return bytes(m.pack(link, force_mavlink1=False))
        return st.tuples(src, *fields).map(encode)
    return st.sampled_from(names).flatmap(build)


_TO_COMPANION = ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "RC_CHANNELS", "WIND",
                 "SYS_STATUS", "EKF_STATUS_REPORT", "COMMAND_ACK", "STATUSTEXT",
                 "EXTENDED_SYS_STATE", "HOME_POSITION", "GLOBAL_POSITION_INT"]
_TO_FCU = ["HEARTBEAT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
           "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
           "RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "REQUEST_DATA_STREAM", "TIMESYNC",
           "MISSION_REQUEST_LIST", "AUTOPILOT_VERSION_REQUEST"]


@FUZZ
@given(chunks=st.lists(st.one_of(_message_strategy(_TO_COMPANION), st.binary(max_size=300)),
                       min_size=1, max_size=10), split=st.integers(0, 40))
def test_companion_endpoint_never_raises(chunks: list[bytes], split: int) -> None:
    """Hostile frames, garbage and frames split across reads: no exception; attitude and
    position never carry an infinity (non-finite values become NaN, "unknown", which the
    core refuses) and each one holding a NaN is counted; EKF variances are never NaN (a
    NaN compares false against the start limit: non-finite ones become +inf, failing it)."""
    ep = MavlinkEndpoint(system_id=1, component_id=191, target_system=1, target_component=1)
    data = b"".join(chunks)
    with_nan = 0
    for i, part in enumerate((data[:split], data[split:])):
        got = ep.receive(part, 10.0 + i)
        assert isinstance(got.frames, list)
        for ev in got.events:
            values = [getattr(ev, f.name) for f in dataclasses.fields(ev)]
            flat = [x for v in values for x in (v if isinstance(v, tuple) else (v,))]
            floats = [v for v in flat if isinstance(v, float)]
            if isinstance(ev, (Attitude, LocalPosition)):
                assert not any(math.isinf(v) for v in floats), ev
                with_nan += any(math.isnan(v) for v in floats)
            if isinstance(ev, EkfStatus):
                assert not any(math.isnan(v) for v in floats), ev
    assert ep.counters["rx_non_finite"] == with_nan


def _demand_finite(d: Any) -> bool:
    return all(math.isfinite(x) for x in (*d.vel_ned_m_s, d.yaw_rate_rad_s, *d.pos_ned_m))


@FUZZ
@given(frames=st.lists(_message_strategy(_TO_FCU), min_size=1, max_size=8),
       garbage=st.binary(max_size=100))
def test_fake_fcu_handlers_never_raise(frames: list[bytes], garbage: bytes) -> None:
    """Every handled message type with hostile fields: the fake FCU answers, keeps
    ticking, and its demand to the flight controller stays finite."""
    fcu = FcuEndpoint(ParamStore(copter_param_specs(), {}))
    link = fcu.open_link("fuzz")
    t = 0.0
    for f in [*frames, garbage]:
        fcu.receive(link, f)
        t += 0.01
        demand = fcu.tick(dataclasses.replace(resting_snapshot(t)))
        assert _demand_finite(demand), demand
        fcu.data_to_send(link)
