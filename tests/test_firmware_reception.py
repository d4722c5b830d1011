"""The onboard core's bundle reception (``firmware/src/hg_receive.c``, ``hg_mission.c``,
``hg_app.c``) against the station's Python (``drivers/protocol/chunking.py``).

Every packet goes to both the C app (:class:`~sim_bridge.onboard_app.OnboardApp`) and a
:class:`~drivers.protocol.chunking.ChunkReceiver`; their replies must be the same bytes and
their verdicts (corrupted, malformed, taken) the same, on real bundles sent in order, out of
order, with duplicates, with corrupted chunks resent, truncated, and on hostile packets, in
process and in a build with AddressSanitizer and UndefinedBehaviorSanitizer. Then the slots:
the flying one refuses uploads, an upload into the pending one cancels its start, and START
answers with the statuses of :class:`~drivers.protocol.start.StartStatus`.
"""

import binascii
import struct
import subprocess
import zlib

import numpy as np
import pytest
from c_fixtures import COMPILER, CORE_SOURCES, ROOT, STRICT
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import mission_bundle_bytes

from drivers.crazyflie.commands import (
    StartReply,
    StartRequest,
    TimeReply,
    TimeRequest,
    decode_command,
    encode_command,
)
from drivers.protocol.chunk_sender import ChunkSender, SenderState
from drivers.protocol.chunking import (
    CRTP_FRAMING,
    TUNNEL_FRAMING,
    Ack,
    Begin,
    ChunkReceiver,
    Data,
    Query,
    Status,
    encode_packet,
)
from drivers.protocol.start import StartStatus
from groundstation.model.dynamics import HookedQuadrotor
from sim_bridge.firmware_config import FirmwareConfig, supervisor_config
from sim_bridge.onboard_app import AppAnswer, AppEvent, OnboardApp, Supervisor, fence

MAX_BUNDLE = 16384
"""HG_MAX_BUNDLE_SIZE: the largest bundle a slot of the C app holds [bytes]."""


def crc16(data: bytes) -> bytes:
    """The 2-byte check a packet ends with (CRC-16/CCITT-FALSE)."""
    return struct.pack("<H", binascii.crc_hqx(data, 0xFFFF))


class Pair:
    """The C app and a Python receiver fed the same upload packets."""

    def __init__(self) -> None:
        self.app = OnboardApp()
        self.python = ChunkReceiver(CRTP_FRAMING, max_length=MAX_BUNDLE)
        self.replies = 0

    def feed(self, packet: bytes) -> bytes | None:
        """Both take ``packet``; asserts the same outcome and returns the reply."""
        return self.outcome(packet)[1]

    def outcome(self, packet: bytes) -> tuple[AppEvent, bytes | None]:
        """Both take ``packet``; asserts the same outcome and returns it."""
        python = self.python
        self.python.protect(self.app.flying_slot)
        malformed, corrupted = python.malformed, python.corrupted
        replies = python.feed(packet)
        expected = AppEvent.UPLOAD
        if python.corrupted > corrupted:
            expected = AppEvent.CORRUPTED
        elif python.malformed > malformed:
            expected = AppEvent.MALFORMED
        answer = self.app.handle(packet, 0.0)
        assert answer.event is expected, packet.hex()
        assert answer.reply == (replies[0] if replies else None), packet.hex()
        self.replies += answer.reply is not None
        return answer.event, answer.reply

    def same_slots(self) -> None:
        for slot in (0, 1):
            assert self.app.upload_status(slot) == self.python.status(slot)
            assert self.app.verified(slot) == self.python.verified(slot)


def packets_of(blob: bytes, slot: int = 0, tag: int = 1) -> tuple[bytes, list[bytes]]:
    sender = ChunkSender(blob, slot=slot, tag=tag, framing=CRTP_FRAMING)
    (begin,) = sender.poll(0.0)
    return begin, [sender.data_packet(seq) for seq in range(sender.chunk_count)]


@pytest.fixture(scope="module")
def blob() -> bytes:
    return mission_bundle_bytes(plan_id=4)


def test_a_bundle_in_order_verifies_with_the_same_acks(blob):
    pair = Pair()
    begin, data = packets_of(blob)
    pair.feed(begin)
    for packet in data:
        pair.feed(packet)
    pair.same_slots()
    assert pair.app.verified(0) == blob and pair.replies > len(data) // 8


def test_out_of_order_duplicates_and_corrupted_chunks_resent(blob):
    rng = np.random.default_rng(1)
    pair = Pair()
    begin, data = packets_of(blob, slot=1, tag=7)
    pair.feed(begin)
    pair.feed(begin)  # the same BEGIN again only re-acknowledges
    order = list(rng.permutation(len(data)))
    order += list(rng.choice(len(data), 20))  # duplicates
    for seq in order:
        packet = bytearray(data[seq])
        if rng.random() < 0.2:
            packet[int(rng.integers(len(packet)))] ^= 1 << int(rng.integers(8))
        pair.feed(bytes(packet))
        if rng.random() < 0.1:
            pair.feed(encode_packet(Query(1, 7), CRTP_FRAMING))
    ack = pair.feed(encode_packet(Query(1, 7), CRTP_FRAMING))
    for seq in range(len(data)):  # resend whatever the corruption cost
        pair.feed(data[seq])
    pair.same_slots()
    assert ack is not None and pair.app.verified(1) == blob


def test_truncated_packets_and_a_wrong_crc_32_are_refused_alike(blob):
    pair = Pair()
    begin, data = packets_of(blob)
    pair.feed(begin)
    for packet in data[:5]:
        for cut in range(len(packet)):
            pair.feed(packet[:cut])
    wrong = encode_packet(Begin(1, 2, len(blob), zlib.crc32(blob) ^ 1, 24), CRTP_FRAMING)
    pair.feed(wrong)
    for packet in packets_of(blob, slot=1, tag=2)[1]:
        pair.feed(packet)
    pair.same_slots()
    assert pair.app.upload_status(1) is Status.CRC_MISMATCH
    too_long = encode_packet(Begin(0, 9, MAX_BUNDLE + 1, 0, 24), CRTP_FRAMING)
    assert pair.feed(too_long) == encode_packet(Ack(0, 9, Status.REFUSED, 0), CRTP_FRAMING)


def test_a_lossy_reordering_link_delivers_the_bundle_through_both(blob):
    """The station's sender against both receivers over a link that loses, duplicates and
    reorders: every reply agrees, so the sender's course is the same for both."""
    rng = np.random.default_rng(2)
    pair = Pair()
    sender = ChunkSender(blob, slot=0, tag=3, framing=CRTP_FRAMING, resend_after=0.03)
    held: list[bytes] = []
    for step in range(4000):
        now = step * 0.005
        for packet in sender.poll(now, budget=4):
            if rng.random() < 0.15:
                continue
            held.append(packet)
            if rng.random() < 0.1:
                held.append(packet)
        rng.shuffle(held)
        while held and rng.random() < 0.8:
            reply = pair.feed(held.pop())
            if reply is not None and rng.random() > 0.1:
                sender.handle(reply, now)
        if sender.state is SenderState.VERIFIED:
            break
    pair.same_slots()
    assert sender.state is SenderState.VERIFIED and sender.chunks_resent > 0


def hostile_packets(count: int, seed: int) -> list[bytes]:
    """Random bytes, valid headers with random bodies under a right CRC-16, and real packets
    with bytes changed behind a recomputed CRC-16 (never the command nibble 0xA)."""
    rng = np.random.default_rng(seed)
    begin, data = packets_of(bytes(rng.integers(0, 256, 300, dtype=np.uint8)), tag=5)
    packets = [begin, *data[:3]]
    for index in range(count):
        kind = index % 3
        if kind == 0:
            packet = bytearray(rng.integers(0, 256, int(rng.integers(0, 34)), dtype=np.uint8))
        elif kind == 1:
            first = 0x20 | int(rng.integers(0, 16))
            body = rng.integers(0, 256, int(rng.integers(0, 27)), dtype=np.uint8).tobytes()
            unchecked = bytes([first, 5, int(rng.integers(0, 3)), 0]) + body
            packet = bytearray(unchecked + crc16(unchecked))
        else:
            packet = bytearray(data[int(rng.integers(len(data)))] if index % 2 else begin)
            for _ in range(int(rng.integers(1, 4))):
                packet[int(rng.integers(len(packet) - 2))] = int(rng.integers(256))
            packet[-2:] = crc16(bytes(packet[:-2]))
        if packet and packet[0] >> 4 == 0xA:
            packet[0] ^= 0x80
        packets.append(bytes(packet))
    return packets


def test_hostile_packets_get_the_same_typed_verdicts():
    pair = Pair()
    for packet in hostile_packets(3000, seed=3):
        pair.feed(packet)
    pair.same_slots()


def test_the_reception_survives_hostile_packets_under_the_sanitizers(blob, tmp_path):
    harness = tmp_path / "feed_packets"
    build = subprocess.run(
        [
            *(COMPILER, *STRICT, "-g", "-O1"),
            *("-fsanitize=address,undefined", "-fno-sanitize-recover=all"),
            f"-I{CORE_SOURCES[0].parent}",
            *map(str, CORE_SOURCES),
            str(ROOT / "firmware" / "test" / "feed_packets.c"),
            *("-lm", "-o", str(harness)),
        ],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0 and "sanitize" in build.stderr:
        pytest.skip(f"no sanitizer runtime: {build.stderr[-300:]}")
    assert build.returncode == 0, build.stderr
    begin, data = packets_of(blob)
    packets = [begin, *data, *hostile_packets(2000, seed=4)]
    stream = b"".join(struct.pack("<I", len(p)) + p for p in packets)
    result = subprocess.run([str(harness)], input=stream, capture_output=True, timeout=300)
    assert result.returncode == 0, result.stderr.decode()[-3000:]
    pair = Pair()
    lines = result.stdout.decode().split("\n")[:-1]
    assert len(lines) == len(packets)
    for packet, line in zip(packets, lines, strict=True):
        event, reply = line.split()
        expected_event, expected_reply = pair.outcome(packet)
        assert AppEvent(int(event)) is expected_event
        assert reply == (expected_reply.hex() if expected_reply is not None else "-")
    print(f"\n{len(packets)} packets under ASan/UBSan, replies as the Python's")


packet_fields = st.tuples(
    st.sampled_from([Begin, Data, Query, Ack]),
    st.integers(0, 1),  # slot
    st.integers(0, 2),  # tag
    st.integers(0, 12),  # seq
    st.integers(1, 120),  # length
    st.sampled_from([24, 23, 25]),  # chunk size
    st.binary(min_size=1, max_size=24),
)


def build_packet(fields, blob: bytes) -> bytes:
    kind, slot, tag, seq, length, chunk_size, body = fields
    if kind is Begin:
        packet = Begin(slot, tag, length, zlib.crc32(blob[:length]), chunk_size)
    elif kind is Data:
        packet = Data(slot, tag, seq, blob[seq * 24 : seq * 24 + 24] or body)
    elif kind is Query:
        packet = Query(slot, tag)
    else:
        packet = Ack(slot, tag, Status.RECEIVING, seq)
    try:
        return encode_packet(packet, CRTP_FRAMING)
    except Exception:
        return body


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            packet_fields, st.sampled_from(["keep", "cut", "flip", "recheck"]), st.integers(0, 29)
        ),
        max_size=40,
    )
)
def test_any_packet_sequence_gets_the_same_answers(steps):
    blob = bytes(range(256)) * 2
    pair = Pair()
    for fields, mutation, at in steps:
        packet = bytearray(build_packet(fields, blob))
        if mutation == "cut":
            packet = packet[: at % (len(packet) + 1)]
        elif mutation in ("flip", "recheck") and packet:
            packet[at % len(packet)] ^= 0x10
            if mutation == "recheck" and len(packet) >= 3:
                packet[-2:] = crc16(bytes(packet[:-2]))
        if packet and packet[0] >> 4 == 0xA:
            packet[0] ^= 0x80
        pair.feed(bytes(packet))
    pair.same_slots()


# -- slots and START --------------------------------------------------------------------------


def uploaded(blob: bytes, slot: int, app: OnboardApp | None = None) -> OnboardApp:
    app = app or OnboardApp()
    begin, data = packets_of(blob, slot=slot, tag=slot + 1)
    for packet in (begin, *data):
        app.handle(packet, 0.0)
    assert app.upload_status(slot) is Status.VERIFIED
    return app


def start(app: OnboardApp, slot: int, crc: int, at_us: int, seq: int = 1) -> StartReply:
    request = encode_command(StartRequest(seq, slot, crc, at_us))
    return decode_command(app.handle(request, 0.0).reply, from_drone=True)


def test_start_verdicts_name_the_status_and_a_resent_start_is_answered_alike(blob):
    app = OnboardApp(fence((-0.1, -0.1, 0.0), (0.1, 0.1, 0.5), 0.0))
    crc = zlib.crc32(blob)
    assert start(app, 0, crc, 0) == StartReply(1, StartStatus.NOT_VERIFIED, "upload not verified")
    uploaded(blob, 0, app)
    assert start(app, 0, crc ^ 1, 0, seq=2) == StartReply(
        2, StartStatus.CRC_DIFFERS, f"slot holds crc {crc:08x}"
    )
    refused = start(app, 0, crc, 0, seq=3)
    assert refused.status is StartStatus.GEOFENCE and refused.reason.startswith("geofence at t=")
    garbage = bytes(np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8))
    uploaded(garbage, 1, app)
    invalid = start(app, 1, zlib.crc32(garbage), 0, seq=4)
    assert (invalid.status, invalid.reason) == (StartStatus.INVALID_BUNDLE, "wrong magic")
    open_app = uploaded(blob, 0)
    request = encode_command(StartRequest(9, 0, crc, 2_000_000))
    first, again = open_app.handle(request, 0.0), open_app.handle(request, 0.0)
    assert (first.event, again.event) == (AppEvent.START, AppEvent.START_AGAIN)
    assert first.reply == again.reply and first.reply[2] == StartStatus.ACCEPTED
    assert open_app.pending_slot == 0 and open_app.flying_slot is None


def test_the_pending_plan_switches_in_at_its_time_and_its_slot_is_then_protected(blob):
    app = uploaded(blob, 0)
    start(app, 0, zlib.crc32(blob), 2_000_000)
    assert not app.switch(1.999) and app.switch(2.0)
    assert (app.flying_slot, app.flying_start, app.plan(0).plan_id) == (0, 2.0, 4)
    begin = packets_of(blob[::-1], slot=0, tag=9)[0]
    refused = encode_packet(Ack(0, 9, Status.REFUSED, 0), CRTP_FRAMING)
    assert app.handle(begin, 0.0).reply == refused
    uploaded(blob, 1, app)  # the other slot takes the replan
    assert start(app, 1, zlib.crc32(blob), 3_000_000).status is StartStatus.ACCEPTED
    assert app.pending_slot == 1
    app.handle(packets_of(blob[::-1], slot=1, tag=4)[0], 0.0)  # a new upload into slot 1
    assert app.pending_slot is None and app.plan(1) is None  # … cancels its start
    assert not app.switch(10.0) and app.flying_slot == 0
    app.finish()
    assert app.flying_slot is None and app.handle(begin, 0.0).reply != refused


def test_an_expired_plan_is_refused_with_the_time_it_missed_by(blob):
    """The mission's now is its supervisor's last tick; before any tick nothing expires."""
    app = uploaded(blob, 0)
    supervisor = Supervisor(supervisor_config(FirmwareConfig(), HookedQuadrotor()), app)
    assert start(app, 0, zlib.crc32(blob), 1_000_000).status is StartStatus.ACCEPTED
    supervisor.step(100.0, np.inf, 0.0, np.zeros(3), 0.0)
    late = start(app, 0, zlib.crc32(blob), 1_000_000, seq=2)
    assert (late.status, late.reason) == (StartStatus.EXPIRED, "ends before now by 82.00 s")


def test_time_and_malformed_commands():
    app = OnboardApp()
    answer = app.handle(encode_command(TimeRequest(4)), 12.5)
    assert decode_command(answer.reply, from_drone=True) == TimeReply(4, 12_500_000)
    bad_slot = bytearray(encode_command(StartRequest(1, 0, 0, 0)))
    bad_slot[2] = 2
    not_finite = b"\xa3\x01" + bytes(4) + struct.pack("<3f", 0.0, np.nan, 0.0) + b"\x00"
    for bad in (b"", b"\xa1", bytes(bad_slot), bytes(bad_slot[:-1]), not_finite, b"\xaf\x00"):
        assert app.handle(bad, 0.0) == AppAnswer(AppEvent.MALFORMED, None)
    shift = b"\xa3\x01" + struct.pack("<I3fB", 7, 0.1, -0.2, 0.0, 1)
    assert app.handle(shift, 0.0).event is AppEvent.SHIFT
    plan_id, moved, unloaded = app.shift
    assert (plan_id, unloaded) == (7, True) and moved == pytest.approx([0.1, -0.2, 0.0])


def test_an_app_set_up_for_tunnel_packets_refuses_uploads_on_the_app_channel(blob):
    """The app channel's reply holds 30 bytes; an app set up for 128-byte TUNNEL packets
    (whose ACKs are longer) takes uploads only through its mission feed."""
    app = OnboardApp()
    app.set_packet_size(TUNNEL_FRAMING.packet_size)
    sender = ChunkSender(blob, slot=0, tag=1, framing=TUNNEL_FRAMING)
    (begin,) = sender.poll(0.0)
    assert app.handle(begin, 0.0).event is AppEvent.MALFORMED
    assert app.upload_status(0) is None
    assert app.feed(begin).reply  # the TUNNEL carrier's own path acknowledges it
    assert app.upload_status(0) is Status.RECEIVING
