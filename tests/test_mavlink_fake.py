"""The fake MAVLink vehicle's parser: malformed TUNNEL payloads and garbage are counted, dropped.

These feed datagrams straight into :meth:`FakeMavlinkVehicle.handle_datagram` (no socket:
the fake's answers go nowhere), so hypothesis can try many.
"""

import zlib

from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import mission_bundle_bytes
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import ProtocolError
from drivers.mavlink.protocol import ROD_POSE_PAYLOAD_TYPE, START_PLAN, encode_start
from drivers.protocol.chunk_sender import ChunkSender
from drivers.protocol.chunking import (
    TUNNEL_FRAMING,
    TUNNEL_PAYLOAD_TYPE,
    Ack,
    Data,
    Status,
    decode_packet,
)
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


def test_a_tunnel_upload_is_verified_by_the_onboard_receiver_and_a_corrupted_chunk_resent():
    """The TUNNEL payloads go to the firmware's C receiver (128-byte packets); its ACKs come
    back as TUNNEL and drive the station's sender, which resends the chunk whose CRC-16 the
    receiver refused; the slot verifies, and START_PLAN gets the C mission layer's verdict."""
    blob = mission_bundle_bytes(plan_id=7)
    firmware = MocapEchoFirmware()
    fake = FakeMavlinkVehicle(firmware, port=0)
    out: list[bytes] = []
    fake.write = out.append  # the vehicle's frames, as the station would read them
    station = mavlink.MAVLink(None)
    sender = ChunkSender(blob, slot=0, tag=9, framing=TUNNEL_FRAMING)
    sendings: list[int] = []
    now = 0.0
    while not sender.done and now < 5.0:
        for packet in sender.poll(now, budget=4):
            decoded = decode_packet(packet, TUNNEL_FRAMING)
            if isinstance(decoded, Data):
                sendings.append(decoded.seq)
                if decoded.seq == 3 and sendings.count(3) == 1:  # one bit flipped on the air
                    packet = packet[:10] + bytes([packet[10] ^ 0x01]) + packet[11:]
            fake.handle_datagram(tunnel_frame(TUNNEL_PAYLOAD_TYPE, packet, len(packet)))
        for frame in out:
            for message in station.parse_buffer(frame) or []:
                if message.get_type() == "TUNNEL":
                    assert message.payload_type == TUNNEL_PAYLOAD_TYPE
                    sender.handle(bytes(message.payload[: message.payload_length]), now)
        out.clear()
        now += 0.01
    assert sender.done and sender.chunk_count == TUNNEL_FRAMING.chunk_count(len(blob))
    assert firmware.app.upload_status(0) is Status.VERIFIED and firmware.app.verified(0) == blob
    assert fake.verified_crc(0) == zlib.crc32(blob) and firmware.app.upload_status(1) is None
    assert fake.counters["corrupted"] == 1 and fake.counters["malformed"] == 0
    assert sendings.count(3) == 2 and sender.chunks_resent >= 1

    def start(crc: int) -> None:
        params = encode_start(0, crc, 1_000_000)
        command = mavlink.MAVLink_command_long_message(1, 1, START_PLAN, 0, *params)
        fake.handle_datagram(bytes(command.pack(CODEC)))

    start(zlib.crc32(blob) ^ 1)  # the C verdict: CRC_DIFFERS, nothing started
    start(zlib.crc32(blob))
    acks = [m for f in out for m in station.parse_buffer(f) or [] if m.get_type() == "COMMAND_ACK"]
    assert [(ack.result, ack.result_param2) for ack in acks] == [
        (mavlink.MAV_RESULT_DENIED, 2),
        (mavlink.MAV_RESULT_ACCEPTED, 0),
    ]
    assert [(slot, bundle.plan_id, t) for slot, bundle, t in firmware.started] == [(0, 7, 1.0)]
    assert firmware.app.pending_slot == 0


def test_a_stream_of_starts_keeps_only_the_last_and_a_resend_starts_nothing_new():
    """A START whose ACK was lost is sent again: it is answered again, not started twice; any
    number of different STARTs (a hostile stream) leaves one remembered, as the C app does."""
    firmware = MocapEchoFirmware()
    fake = FakeMavlinkVehicle(firmware, port=0)
    out: list[bytes] = []
    fake.write = out.append
    station = mavlink.MAVLink(None)

    def start(slot: int, crc: int, at_us: int) -> None:
        params = encode_start(slot, crc, at_us)
        command = mavlink.MAVLink_command_long_message(1, 1, START_PLAN, 0, *params)
        fake.handle_datagram(bytes(command.pack(CODEC)))

    for k in range(2000):  # nothing uploaded: each refused, each a different START
        start(k % 2, k, 1_000_000 + k)
    held = [v for v in vars(fake._commands).values() if isinstance(v, dict | list | set)]
    assert all(len(container) < 10 for container in held)  # the memory of STARTs: bounded
    out.clear()
    start(1, 1999, 1_000_000 + 1999)  # the last one again: answered as before
    acks = [m for f in out for m in station.parse_buffer(f) or [] if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].result == mavlink.MAV_RESULT_DENIED
    assert firmware.started == []
