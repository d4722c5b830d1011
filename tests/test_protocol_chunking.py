"""Chunked, acknowledged, verified transfer: packets, lossy round trips, refusals, two slots."""

import heapq
import zlib
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import InputError, ProtocolError
from drivers.protocol.chunking import (
    CRTP_FRAMING,
    TUNNEL_FRAMING,
    TUNNEL_PAYLOAD_TYPE,
    Ack,
    Begin,
    ChunkReceiver,
    ChunkSender,
    Data,
    Framing,
    Query,
    SenderState,
    Status,
    decode_packet,
    encode_packet,
)

FRAMINGS = st.sampled_from((CRTP_FRAMING, TUNNEL_FRAMING))


@dataclass
class LossyChannel:
    """One direction of a seeded radio: Gilbert–Elliott loss bursts, duplicates, jitter.

    In the good state a packet is lost with ``good_loss``, in the bad state with
    ``bad_loss``; the chain enters the bad state with ``p_bad`` per packet and leaves it with
    ``p_good``. Every packet is late by ``latency`` plus uniform jitter, which reorders them.
    """

    rng: np.random.Generator
    good_loss: float = 0.03
    bad_loss: float = 0.7
    p_bad: float = 0.03
    p_good: float = 0.25
    duplicate: float = 0.03
    latency: float = 0.002
    jitter: float = 0.006
    corrupt: object = None
    sent: int = 0
    lost: int = 0
    _bad: bool = False
    _queue: list = field(default_factory=list)
    _order: int = 0

    def send(self, packet: bytes, now: float) -> None:
        self.sent += 1
        self._bad = self.rng.random() < (1 - self.p_good if self._bad else self.p_bad)
        if self.rng.random() < (self.bad_loss if self._bad else self.good_loss):
            self.lost += 1
            return
        if self.corrupt is not None:
            packet = self.corrupt(packet)
        copies = 2 if self.rng.random() < self.duplicate else 1
        for _ in range(copies):
            due = now + self.latency + self.jitter * self.rng.random()
            heapq.heappush(self._queue, (due, self._order, packet))
            self._order += 1

    def deliver(self, now: float) -> list[bytes]:
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        return out


def lossless(rng: np.random.Generator) -> LossyChannel:
    return LossyChannel(rng, good_loss=0.0, bad_loss=0.0, p_bad=0.0, duplicate=0.0, jitter=0.0)


def run_transfer(
    sender: ChunkSender,
    receiver: ChunkReceiver,
    uplink: LossyChannel,
    downlink: LossyChannel,
    rate: float = 500.0,
    limit: float = 30.0,
) -> float:
    """Run both state machines at ``rate`` packets/s each way; returns the time taken [s]."""
    step = 1.0 / rate
    now = 0.0
    while sender.state in (SenderState.BEGINNING, SenderState.SENDING) and now < limit:
        for packet in sender.poll(now, budget=1):
            assert len(packet) <= sender.framing.packet_size
            uplink.send(packet, now)
        for packet in uplink.deliver(now):
            for answer in receiver.feed(packet):
                assert len(answer) <= receiver.framing.packet_size
                downlink.send(answer, now)
        for packet in downlink.deliver(now):
            sender.handle(packet, now)
        now += step
    return now


@settings(max_examples=80, deadline=None)
@given(
    FRAMINGS,
    st.integers(0, 1),
    st.integers(0, 255),
    st.integers(0, 65535),
    st.binary(max_size=130),
    st.sampled_from(list(Status)),
)
def test_packet_encode_decode_is_the_identity(framing, slot, tag, word, body, status):
    chunk = body[: framing.chunk_size] or b"\x00"
    bitmap = body[: framing.chunk_size - 1]
    packets = [
        Begin(slot, tag, word + 1, zlib.crc32(body), framing.chunk_size),
        Data(slot, tag, word, chunk),
        Query(slot, tag),
        Ack(slot, tag, status, word, bitmap),
    ]
    for packet in packets:
        raw = encode_packet(packet, framing)
        assert len(raw) <= framing.packet_size
        assert decode_packet(raw, framing) == packet


@settings(max_examples=300, deadline=None)
@given(FRAMINGS, st.binary(max_size=140))
def test_random_packets_decode_or_raise_protocol_error(framing, raw):
    try:
        packet = decode_packet(raw, framing)
    except ProtocolError:
        return
    assert encode_packet(packet, framing) == raw


@settings(max_examples=100, deadline=None)
@given(st.lists(st.binary(max_size=40), max_size=40))
def test_garbage_never_breaks_either_side(packets):
    receiver = ChunkReceiver(CRTP_FRAMING)
    sender = ChunkSender(b"x" * 100, slot=0, tag=1, framing=CRTP_FRAMING)
    for raw in packets:
        for answer in receiver.feed(raw):
            decode_packet(answer, CRTP_FRAMING)
        sender.handle(raw, 0.0)
    assert sender.malformed <= len(packets)
    for bad in ("text", 5, None):
        with pytest.raises(ProtocolError):
            decode_packet(bad, CRTP_FRAMING)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    framing=FRAMINGS,
    size=st.integers(1, 8000),
    slot=st.integers(0, 1),
)
def test_round_trip_under_loss_bursts_duplicates_and_reordering(seed, framing, size, slot):
    rng = np.random.default_rng(seed)
    blob = rng.bytes(size)
    sender = ChunkSender(blob, slot=slot, tag=int(rng.integers(256)), framing=framing)
    receiver = ChunkReceiver(framing)
    uplink, downlink = LossyChannel(rng), LossyChannel(rng)
    run_transfer(sender, receiver, uplink, downlink)
    assert sender.done
    assert receiver.status(slot) is Status.VERIFIED
    assert receiver.verified(slot) == blob
    assert zlib.crc32(receiver.verified(slot)) == sender.crc
    assert receiver.verified(1 - slot) is None


def test_lossless_upload_sends_each_chunk_once():
    rng = np.random.default_rng(0)
    blob = rng.bytes(5000)
    sender = ChunkSender(blob, slot=0, tag=3, framing=CRTP_FRAMING)
    receiver = ChunkReceiver(CRTP_FRAMING)
    run_transfer(sender, receiver, lossless(rng), lossless(rng))
    assert sender.done
    assert sender.chunks_resent == 0
    assert sender.chunk_count == -(-5000 // 24)


def test_a_corrupted_chunk_is_dropped_by_its_check_and_resent():
    rng = np.random.default_rng(1)
    blob = rng.bytes(600)
    flipped = []

    def flip_data_5_once(packet: bytes) -> bytes:
        if packet[0] & 0b111 == 2 and packet[2] == 5 and not flipped:  # DATA, sequence 5
            flipped.append(packet)
            return packet[:10] + bytes([packet[10] ^ 0xFF]) + packet[11:]
        return packet

    uplink = lossless(rng)
    uplink.corrupt = flip_data_5_once
    sender = ChunkSender(blob, slot=1, tag=9, framing=CRTP_FRAMING)
    receiver = ChunkReceiver(CRTP_FRAMING)
    run_transfer(sender, receiver, uplink, lossless(rng))
    assert flipped and receiver.corrupted == 1 and receiver.malformed == 0
    assert sender.state is SenderState.VERIFIED and sender.chunks_resent >= 1
    assert receiver.verified(1) == blob


@pytest.mark.parametrize("bit_error_rate", [1e-4, 1e-3])
def test_uploads_verify_through_random_bit_errors(bit_error_rate):
    """Each bit of every packet, both ways, flips with the given probability."""
    rng = np.random.default_rng(7)
    blob = rng.bytes(4000)

    def bit_errors(packet: bytes) -> bytes:
        bits = np.unpackbits(np.frombuffer(packet, dtype=np.uint8))
        bits ^= (rng.random(bits.size) < bit_error_rate).astype(np.uint8)
        return np.packbits(bits).tobytes()

    uplink, downlink = lossless(rng), lossless(rng)
    uplink.corrupt = downlink.corrupt = bit_errors
    sender = ChunkSender(blob, slot=0, tag=2, framing=CRTP_FRAMING)
    receiver = ChunkReceiver(CRTP_FRAMING)
    clean = run_transfer(
        ChunkSender(blob, slot=0, tag=2, framing=CRTP_FRAMING),
        ChunkReceiver(CRTP_FRAMING),
        lossless(rng),
        lossless(rng),
    )
    taken = run_transfer(sender, receiver, uplink, downlink)
    assert sender.state is SenderState.VERIFIED and receiver.verified(0) == blob
    assert receiver.corrupted >= 1
    # 30-byte packets are hit with probability 1 − (1 − BER)^240: 21 % at 1e-3
    assert taken < 2.0 * clean


def test_receiver_refuses_to_complete_a_bundle_whose_crc_does_not_match():
    blob = bytes(range(200))
    receiver = ChunkReceiver(CRTP_FRAMING)
    wrong = Begin(0, 4, len(blob), zlib.crc32(blob) ^ 1, CRTP_FRAMING.chunk_size)
    receiver.feed(encode_packet(wrong, CRTP_FRAMING))
    honest = ChunkSender(blob, slot=0, tag=4, framing=CRTP_FRAMING)
    answers = []
    for seq in range(honest.chunk_count):
        answers += receiver.feed(honest.data_packet(seq))
    assert receiver.status(0) is Status.CRC_MISMATCH
    assert receiver.verified(0) is None
    assert decode_packet(answers[-1], CRTP_FRAMING).status is Status.CRC_MISMATCH


def test_double_buffering_protects_the_flying_slot():
    rng = np.random.default_rng(2)
    first, second = rng.bytes(900), rng.bytes(700)
    receiver = ChunkReceiver(TUNNEL_FRAMING)
    up, down = lossless(rng), lossless(rng)
    run_transfer(ChunkSender(first, slot=0, tag=1, framing=TUNNEL_FRAMING), receiver, up, down)
    receiver.protect(0)
    refused = ChunkSender(second, slot=0, tag=2, framing=TUNNEL_FRAMING)
    run_transfer(refused, receiver, up, down)
    assert refused.failure is Status.REFUSED
    replan = ChunkSender(second, slot=1, tag=2, framing=TUNNEL_FRAMING)
    run_transfer(replan, receiver, up, down)
    assert replan.done
    assert receiver.verified(0) == first
    assert receiver.verified(1) == second


def test_repeating_a_verified_upload_costs_one_round_trip():
    rng = np.random.default_rng(3)
    blob = rng.bytes(3000)
    receiver = ChunkReceiver(CRTP_FRAMING)
    up, down = lossless(rng), lossless(rng)
    run_transfer(ChunkSender(blob, slot=0, tag=5, framing=CRTP_FRAMING), receiver, up, down)
    again = ChunkSender(blob, slot=0, tag=5, framing=CRTP_FRAMING)
    run_transfer(again, receiver, up, down)
    assert again.done
    assert again.packets_sent == 1


def test_receiver_reboot_mid_transfer_restarts_the_upload():
    rng = np.random.default_rng(4)
    blob = rng.bytes(2000)
    sender = ChunkSender(blob, slot=0, tag=6, framing=CRTP_FRAMING)
    receiver = ChunkReceiver(CRTP_FRAMING)
    up, down = lossless(rng), lossless(rng)
    run_transfer(sender, receiver, up, down, limit=0.05)
    assert sender.state is SenderState.SENDING
    rebooted = ChunkReceiver(CRTP_FRAMING)
    run_transfer(sender, rebooted, up, down)
    assert sender.done
    assert rebooted.verified(0) == blob


def test_other_transfers_acks_are_ignored_and_malformed_counted():
    sender = ChunkSender(b"abc", slot=0, tag=1, framing=CRTP_FRAMING)
    other = encode_packet(Ack(0, 2, Status.VERIFIED, 1), CRTP_FRAMING)
    sender.handle(other, 0.0)
    sender.handle(b"\xff", 0.0)
    assert sender.state is SenderState.BEGINNING
    assert sender.malformed == 1


def test_ack_bitmap_reports_gaps():
    receiver = ChunkReceiver(CRTP_FRAMING, ack_every=1)
    blob = bytes(24 * 12)
    sender = ChunkSender(blob, slot=0, tag=1, framing=CRTP_FRAMING)
    receiver.feed(sender.poll(0.0)[0])
    answers = []
    for seq in (0, 1, 3, 4, 9):
        answers += receiver.feed(sender.data_packet(seq))
    ack = decode_packet(answers[-1], CRTP_FRAMING)
    assert ack.next_missing == 2
    np.testing.assert_array_equal(ack.received(12), [1, 1, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0])


def test_framing_and_sender_inputs_are_checked():
    assert TUNNEL_PAYLOAD_TYPE >= 32768
    assert CRTP_FRAMING.chunk_size == 24
    assert TUNNEL_FRAMING.chunk_size == 122
    with pytest.raises(InputError):
        Framing(8)
    with pytest.raises(InputError):
        ChunkSender(b"", slot=0, tag=0, framing=CRTP_FRAMING)
    with pytest.raises(InputError):
        ChunkSender(b"a", slot=2, tag=0, framing=CRTP_FRAMING)
    with pytest.raises(ProtocolError):
        encode_packet(Data(0, 0, 0, bytes(25)), CRTP_FRAMING)


@st.composite
def valid_packets(draw) -> bytes:
    slot, tag = draw(st.integers(0, 1)), draw(st.integers(0, 3))
    kind = draw(st.sampled_from(("begin", "data", "query")))
    if kind == "begin":
        length = draw(st.integers(1, 300))
        packet = Begin(slot, tag, length, draw(st.integers(0, 3)), CRTP_FRAMING.chunk_size)
    elif kind == "data":
        chunk = draw(st.binary(min_size=1, max_size=CRTP_FRAMING.chunk_size))
        packet = Data(slot, tag, draw(st.integers(0, 15)), chunk)
    else:
        packet = Query(slot, tag)
    return encode_packet(packet, CRTP_FRAMING)


@settings(max_examples=100, deadline=None)
@given(st.lists(valid_packets(), max_size=60))
def test_any_sequence_of_well_formed_packets_keeps_the_receiver_consistent(packets):
    receiver = ChunkReceiver(CRTP_FRAMING, max_length=200)
    for raw in packets:
        for answer in receiver.feed(raw):
            assert isinstance(decode_packet(answer, CRTP_FRAMING), Ack)
    for slot in (0, 1):
        blob = receiver.verified(slot)
        if blob is not None:
            assert receiver.status(slot) is Status.VERIFIED
            assert zlib.crc32(blob) in range(4)
