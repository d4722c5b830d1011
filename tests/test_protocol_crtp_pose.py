"""The mocap pose packets of the Crazyflie link: layout, round trip and refusals."""

import math
import struct

import numpy as np
import pytest
from cflib.crazyflie.localization import Localization
from cflib.crtp.crtpstack import CRTPPort
from hypothesis import given
from hypothesis import strategies as st

from drivers.errors import ProtocolError
from drivers.protocol.crtp_pose import (
    EXTERNAL_POSE_CHANNEL,
    EXTERNAL_POSE_SIZE,
    EXTERNAL_POSE_TYPE,
    ROD_POSE_SIZE,
    decode_external_pose,
    decode_rod_pose,
    encode_external_pose,
    encode_rod_pose,
)

CODECS = {
    "external pose": (encode_external_pose, decode_external_pose, EXTERNAL_POSE_SIZE),
    "rod pose": (encode_rod_pose, decode_rod_pose, ROD_POSE_SIZE),
}
FLOAT32 = st.floats(-1e6, 1e6, width=32)
POSITION = st.lists(FLOAT32, min_size=3, max_size=3)
QUATERNION = st.lists(FLOAT32, min_size=4, max_size=4).filter(
    lambda q: sum(v * v for v in q) > 1e-12
)
BAD = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("name", list(CODECS))
@given(POSITION, QUATERNION)
def test_a_pose_round_trips_exactly_in_float32(name, position, quaternion):
    encode, decode, size = CODECS[name]
    data = encode(position, quaternion)
    assert len(data) == size
    back_position, back_quaternion = decode(data)
    assert back_position.tolist() == position and back_quaternion.tolist() == quaternion


def test_the_external_pose_is_the_packet_cflib_sends():
    sent = []

    class Radio:
        def add_port_callback(self, port, callback):
            pass

        def send_packet(self, packet):
            sent.append(packet)

    position, quaternion = [0.5, -1.25, 1.5], [0.0, 0.0, math.sin(0.25), math.cos(0.25)]
    Localization(Radio()).send_extpose(position, quaternion)
    (packet,) = sent
    assert (packet.port, packet.channel) == (CRTPPort.LOCALIZATION, EXTERNAL_POSE_CHANNEL)
    assert bytes(packet.data) == encode_external_pose(position, quaternion)
    assert packet.data[0] == EXTERNAL_POSE_TYPE


def test_the_rod_pose_is_seven_float32():
    data = encode_rod_pose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    assert data == struct.pack("<7f", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("name", list(CODECS))
def test_a_payload_of_another_size_is_refused(name):
    encode, decode, size = CODECS[name]
    data = encode([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    for wrong in (b"", data[:-1], data + b"\x00"):
        with pytest.raises(ProtocolError, match=f"{len(wrong)} bytes, expected {size}"):
            decode(wrong)


def test_an_external_pose_of_another_type_is_refused():
    data = encode_external_pose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ProtocolError, match="type 9"):
        decode_external_pose(b"\x09" + data[1:])


@pytest.mark.parametrize("name", list(CODECS))
@pytest.mark.parametrize("index", range(7))
@pytest.mark.parametrize("bad", BAD)
def test_a_non_finite_number_is_refused_both_ways(name, index, bad):
    encode, decode, size = CODECS[name]
    values = [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0]
    values[index] = bad
    with pytest.raises(ProtocolError, match="non-finite"):
        encode(values[:3], values[3:])
    header = bytes([EXTERNAL_POSE_TYPE]) if size == EXTERNAL_POSE_SIZE else b""
    with pytest.raises(ProtocolError, match="non-finite"):
        decode(header + struct.pack("<7f", *values))


@pytest.mark.parametrize("name", list(CODECS))
def test_a_number_beyond_float32_or_a_wrong_shape_is_refused(name):
    encode, _, _ = CODECS[name]
    with pytest.raises(ProtocolError, match="float"):
        encode([1e39, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ProtocolError, match="expected position"):
        encode(np.zeros(2), [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ProtocolError, match="expected position"):
        encode(np.zeros(3), [0.0, 0.0, 1.0])


@pytest.mark.parametrize("name", list(CODECS))
def test_a_quaternion_without_length_is_refused(name):
    _, decode, size = CODECS[name]
    header = bytes([EXTERNAL_POSE_TYPE]) if size == EXTERNAL_POSE_SIZE else b""
    with pytest.raises(ProtocolError, match="no length"):
        decode(header + struct.pack("<7f", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0))
