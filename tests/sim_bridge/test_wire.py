"""The MAVLink codec and wire-unit conversions of the fake FCU."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.fcu import wire
from sim_bridge.fcu.wire import Codec


def _heartbeat(codec: Codec) -> bytes:
    return codec.encode(codec.mav.heartbeat_encode(6, 8, 0, 0, 0))


def test_roundtrip_and_sequence_numbers_per_link() -> None:
    """Each codec numbers its own frames; a peer decodes them intact."""
    a, b = Codec(1, 1), Codec(255, 190)
    frames = [_heartbeat(a) for _ in range(3)]
    msgs = b.decode(b"".join(frames))
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in msgs)
    assert frames[0][0] == 0xFD  # MAVLink 2


def test_split_frames_are_reassembled() -> None:
    """A frame split across reads is decoded once complete."""
    a, b = Codec(1, 1), Codec(255, 190)
    frame = _heartbeat(a)
    assert b.decode(frame[:7]) == []
    assert len(b.decode(frame[7:])) == 1


def test_garbage_and_bad_crc_are_counted_not_raised() -> None:
    """Noise and corrupted frames are dropped and counted; later frames still decode."""
    a, b = Codec(1, 1), Codec(255, 190)
    frame = bytearray(_heartbeat(a))
    frame[-1] ^= 0xFF
    out = b.decode(b"\x00\x01garbage" + bytes(frame))
    assert out == []
    assert b.counters["rx_bad_prefix"] > 0
    assert b.counters["rx_bad_crc"] == 1
    assert len(b.decode(_heartbeat(a))) == 1


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=8))
def test_random_bytes_never_raise(chunks: list[bytes]) -> None:
    """Arbitrary byte streams never raise and every decoded item is a real message."""
    codec = Codec(1, 1)
    for chunk in chunks:
        for msg in codec.decode(chunk):
            assert msg.get_type() not in ("BAD_DATA", "UNKNOWN")


def test_integer_conversions_clamp_and_map_nan() -> None:
    """Out-of-range and non-finite values never reach pymavlink's struct packing."""
    assert wire.cm_s(1e9) == 32767
    assert wire.cm_s(-1e9) == -32768
    assert wire.cm_s(math.nan) == 0
    assert wire.cdeg(math.nan) == 65535
    assert wire.cdeg(-math.pi / 2) == 27000
    assert wire.deg_e7(-35.3632621) == -353632621
    assert wire.mm(1.2345) == 1234 or wire.mm(1.2345) == 1235
    assert wire.clamp_int(math.inf, 0, 10) == 10
    assert wire.ms(1.5) == 1500


def test_flat_earth_offset_matches_ardupilot_scale() -> None:
    """111 km of north is one degree of latitude; east scales with cos(latitude)."""
    lat, lon, alt = wire.ned_to_geodetic(0.0, 0.0, 100.0, 111_319.49, 0.0, -10.0)
    assert abs(lat - 1.0) < 1e-4
    assert lon == 0.0
    assert alt == 110.0
    _, lon60, _ = wire.ned_to_geodetic(60.0, 0.0, 0.0, 0.0, 111_319.49 / 2, 0.0)
    assert abs(lon60 - 1.0) < 1e-3
