"""The fake MAVLink vehicle's parser: malformed TUNNEL payloads and garbage are counted, dropped.

These feed datagrams straight into :meth:`FakeMavlinkVehicle.handle_datagram` (no socket:
the fake's answers go nowhere), so hypothesis can try many.
"""

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import ProtocolError
from drivers.mavlink.protocol import ROD_POSE_PAYLOAD_TYPE
from drivers.protocol.chunking import TUNNEL_FRAMING, TUNNEL_PAYLOAD_TYPE, Ack, decode_packet
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware

CODEC = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def tunnel_frame(payload_type: int, payload: bytes, length: int) -> bytes:
    padded = list(payload) + [0] * (128 - len(payload))
    message = mavlink.MAVLink_tunnel_message(1, 1, payload_type, length, padded)
    return bytes(message.pack(CODEC))


def arm_frame() -> bytes:
    command = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    return bytes(command.pack(CODEC))


def chunk_payload_is_valid(payload: bytes, length: int) -> bool:
    if not 0 < length <= 128:
        return False
    try:
        packet = decode_packet(payload[:length], TUNNEL_FRAMING)
    except ProtocolError:
        return False
    return not isinstance(packet, Ack)  # an ACK sent to the vehicle is malformed too


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=128), st.integers(0, 255))
def test_malformed_chunk_payloads_are_counted_and_dropped(payload, length):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    fake.handle_datagram(tunnel_frame(TUNNEL_PAYLOAD_TYPE, payload, length))
    padded = payload + bytes(128 - len(payload))
    assert fake.counters["received"] == 1
    dropped = fake.counters["malformed"] + fake.counters["corrupted"]
    assert dropped == (0 if chunk_payload_is_valid(padded, length) else 1)
    fake.handle_datagram(arm_frame())  # and the fake still works
    assert fake.armed


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=128), st.integers(0, 255))
def test_malformed_rod_poses_are_counted_and_dropped(payload, length):
    firmware = MocapEchoFirmware()
    fake = FakeMavlinkVehicle(firmware, port=0)
    fake.handle_datagram(tunnel_frame(ROD_POSE_PAYLOAD_TYPE, payload, length))
    assert fake.counters["malformed"] + fake.counters["pose_rod"] == 1
    assert firmware.poses["rod"] == fake.counters["pose_rod"]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.booleans())
def test_garbage_datagrams_never_crash_the_fake(garbage, then_a_command):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=bytes(32))
    fake.handle_datagram(garbage)
    assert fake.counters["commands"] == 0
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    fake.handle_datagram(garbage)
    if then_a_command:
        fake.handle_datagram(arm_frame())
        assert fake.armed
