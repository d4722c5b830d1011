"""Hostile MAVLink input: non-finite numbers, forged signatures, unknown ids (issue 14).

The fake vehicle is fed datagrams straight into ``handle_datagram``; the station's codec
and telemetry are fed frames and messages directly. No sockets, no timing.
"""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from drivers.mavlink.protocol import HOOK_ALPHA, MISSION_STATE
from drivers.mavlink.signing import SigningCodec
from drivers.mavlink.telemetry import TelemetryAssembler
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware

KEY = bytes(range(32))
NOW = 300_000_000_000  # a signing timestamp [10 µs] of 2024
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def codec(key: bytes | None = None, timestamp: int = NOW) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = timestamp
    return mav


def command(mav, number: int, *params: float) -> bytes:
    params = (*params, *[0.0] * (7 - len(params)))
    message = mavlink.MAVLink_command_long_message(1, 1, number, 0, *params)
    return bytes(message.pack(mav))


def unknown_frame(message_id: int = 0xABCDE, system: int = 255) -> bytes:
    payload = b"\x01\x02\x03"
    header = bytes([0xFD, len(payload), 0, 0, 7, system, 190]) + message_id.to_bytes(3, "little")
    return header + payload + b"\x00\x00"


def signed_fake() -> FakeMavlinkVehicle:
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY)
    fake._mav.signing.timestamp = NOW
    return fake


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [0, 1])
def test_a_non_finite_arm_parameter_is_refused_and_the_next_arm_in_the_datagram_runs(bad, where):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    mav = codec()
    params = [1.0, 0.0]
    params[where] = bad
    fake.handle_datagram(command(mav, ARM, *params) + command(mav, ARM, 1.0))
    assert fake.counters["commands"] == 2
    assert fake.armed


@settings(max_examples=60)
@given(st.lists(st.floats(width=32), min_size=7, max_size=7), st.sampled_from([ARM, 22, 21]))
def test_any_command_parameters_are_answered_and_never_raise(params, number):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    mav = codec()
    fake.handle_datagram(command(mav, number, *params) + command(mav, ARM, 1.0))
    assert fake.counters["commands"] == 2
    assert fake.armed


def test_a_forged_future_timestamp_does_not_lock_out_the_real_station():
    fake = signed_fake()
    forger = codec(bytes(32), timestamp=2**48 - 1)  # wrong key, far-future stamp
    fake.handle_datagram(command(forger, ARM, 1.0))
    assert not fake.armed
    assert fake.counters["refused_bad_signature"] == 1
    fake.handle_datagram(command(codec(KEY), ARM, 1.0))
    assert fake.armed


def test_unsigned_and_wrongly_signed_frames_of_unknown_ids_are_refused_by_the_fake():
    fake = signed_fake()
    fake.handle_datagram(unknown_frame())
    assert fake.counters["received"] == 0
    assert fake.last_packet == -math.inf
    assert fake.counters["refused_unsigned"] == 1


def test_the_codec_refuses_unknown_ids_unless_signed_with_the_key():
    station = SigningCodec(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = KEY
    station.signing.timestamp = NOW
    with pytest.raises(mavlink.MAVError, match="signature"):
        station.decode(bytearray(unknown_frame()))
    assert station.signing.stream_timestamps == {}
    plain = SigningCodec(None)  # without a key, unknown ids are messages as before
    assert plain.decode(bytearray(unknown_frame())).get_type().startswith("UNKNOWN")


def test_a_wrongly_signed_frame_moves_no_stream_timestamp():
    station = SigningCodec(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = KEY
    station.signing.timestamp = NOW
    forged = command(codec(bytes(32), timestamp=2**48 - 1), ARM, 1.0)
    with pytest.raises(mavlink.MAVError, match="signature"):
        station.decode(bytearray(forged))
    assert station.signing.stream_timestamps == {}
    assert station.signing.timestamp == NOW
    good = command(codec(KEY, NOW + 5), ARM, 1.0)
    assert station.decode(bytearray(good)).get_type() == "COMMAND_LONG"
    with pytest.raises(mavlink.MAVError, match="signature"):  # a replay is old
        station.decode(bytearray(good))


def position(x: float = 1.0) -> mavlink.MAVLink_local_position_ned_message:
    return mavlink.MAVLink_local_position_ned_message(1000, x, 2.0, -3.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_named_value_does_not_spoil_later_samples(bad):
    telemetry = TelemetryAssembler()
    telemetry.take(mavlink.MAVLink_named_value_float_message(1, HOOK_ALPHA.encode(), 0.25), 0)
    for name in (HOOK_ALPHA, MISSION_STATE):
        telemetry.take(mavlink.MAVLink_named_value_float_message(1, name.encode(), bad), 0)
    sample = telemetry.take(position(), 1.0)
    assert sample.hook_angles[0] == 0.25
    assert sample.mission_state == -1
    assert telemetry.refused["NAMED_VALUE_FLOAT"] == 2


def test_a_non_finite_position_makes_no_sample_and_the_next_one_does():
    telemetry = TelemetryAssembler()
    assert telemetry.take(position(math.nan), 1.0) is None
    assert telemetry.take(mavlink.MAVLink_attitude_message(1, math.inf, 0, 0, 0, 0, 0), 1) is None
    sample = telemetry.take(position(4.0), 2.0)
    assert sample.position.tolist() == [4.0, -2.0, 3.0]
    assert math.isnan(sample.attitude[0])
