"""Chunked, acknowledged, verified transfer: packets, lossy round trips, refusals, two slots."""

import heapq
import subprocess
import sys
import zlib
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import InputError, ProtocolError
from drivers.protocol.chunk_sender import ChunkSender, RoundTrip, SenderState
from drivers.protocol.chunking import (
    CRTP_FRAMING,
    TUNNEL_FRAMING,
    TUNNEL_PAYLOAD_TYPE,
    Ack,
    Begin,
    ChunkReceiver,
    Data,
    Framing,
    Query,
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
    ``lose`` (packet → bool), if given, loses a packet besides (a carrier check catching bit
    errors); ``corrupt`` (packet → packet) changes those that pass.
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
    lose: object = None
    sent: int = 0
    lost: int = 0
    _bad: bool = False
    _queue: list = field(default_factory=list)
    _order: int = 0

    def send(self, packet: bytes, now: float) -> None:
        self.sent += 1
        self._bad = self.rng.random() < (1 - self.p_good if self._bad else self.p_bad)
        lost = self.rng.random() < (self.bad_loss if self._bad else self.good_loss)
        if lost or (self.lose is not None and self.lose(packet)):
            self.lost += 1
            return
        if self.corrupt is not None:
            packet = self.corrupt(packet)
        copies = 2 if self.rng.random() < self.duplicate else 1
        for _ in range(copies):
            due = now + self.latency + self.jitter * self.rng.random()
            heapq.heappush(self._queue, (due, self._order, packet))
            self._order += 1

    def deliver(self, now: float, most: float = np.inf) -> list[bytes]:
        out = []
        while self._queue and self._queue[0][0] <= now and len(out) < most:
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
    busy: tuple[float, float] = (0.0, 0.0),
    reads: float = np.inf,
) -> float:
    """Run both state machines at ``rate`` packets/s each way; returns the time taken [s].

    In ``busy`` [start, end) [s] the receiver reads nothing (a process descheduled on a
    loaded machine): what arrives meanwhile waits, in order; it reads at most ``reads``
    packets per 1 / ``rate``.
    """
    step = 1.0 / rate
    now = 0.0
    while sender.state in (SenderState.BEGINNING, SenderState.SENDING) and now < limit:
        for packet in sender.poll(now, budget=1):
            assert len(packet) <= sender.framing.packet_size
            uplink.send(packet, now)
        if not busy[0] <= now < busy[1]:
            for packet in uplink.deliver(now, reads):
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


MAVLINK_FRAME_OVERHEAD = 17
"""Bytes a MAVLink 2 ``TUNNEL`` frame adds to its payload: 10 header, 5 fields, 2 CRC."""


def frame_errors(rng: np.random.Generator, bit_error_rate: float) -> LossyChannel:
    """A radio that does not resend: a frame with any bit flipped fails its CRC and is lost."""
    channel = lossless(rng)

    def lose(packet: bytes) -> bool:
        bits = 8 * (len(packet) + MAVLINK_FRAME_OVERHEAD)
        return rng.random() > (1 - bit_error_rate) ** bits

    channel.lose = lose
    return channel


@pytest.mark.parametrize("seed", range(4))
def test_tunnel_upload_through_a_radio_that_loses_most_frames(seed):
    """At 10⁻³ a full 145-byte frame survives with (1 − 10⁻³)^1160 = 31 %: every chunk needs
    3.2 sendings on average, so the upload cannot take less than 3.2 × the clean time; the
    rounds of resends at the round trip keep it near that."""
    rng = np.random.default_rng(seed)
    blob = rng.bytes(5844)
    clean = run_transfer(
        ChunkSender(blob, slot=0, tag=1, framing=TUNNEL_FRAMING),
        ChunkReceiver(TUNNEL_FRAMING),
        lossless(rng),
        lossless(rng),
    )
    sender = ChunkSender(blob, slot=0, tag=1, framing=TUNNEL_FRAMING)
    receiver = ChunkReceiver(TUNNEL_FRAMING)
    taken = run_transfer(sender, receiver, frame_errors(rng, 1e-3), frame_errors(rng, 1e-3))
    assert sender.done and receiver.verified(0) == blob
    assert taken < 6 * clean
    assert sender.packets_sent < 1.5 * sender.chunk_count / 0.31
    if sender.round_trip.smoothed is not None:  # None if the BEGIN went twice, no QUERY alone
        assert sender.round_trip.timeout < sender.round_trip.ceiling


@pytest.mark.parametrize("framing", [CRTP_FRAMING, TUNNEL_FRAMING])
def test_a_slow_lossless_link_gets_no_spurious_resends(framing):
    """A 20 ms latency with 6 ms jitter each way: the timeout follows the round trip."""
    rng = np.random.default_rng(5)
    blob = rng.bytes(6000)
    slow = [lossless(rng), lossless(rng)]
    for channel in slow:
        channel.latency, channel.jitter = 0.02, 0.006
    sender = ChunkSender(blob, slot=0, tag=1, framing=framing)
    run_transfer(sender, ChunkReceiver(framing), *slow)
    assert sender.done and sender.chunks_resent == 0
    assert 0.04 <= sender.round_trip.smoothed <= sender.round_trip.timeout <= 0.05


@pytest.mark.parametrize("framing", [CRTP_FRAMING, TUNNEL_FRAMING])
def test_a_clean_link_resends_nothing_when_the_receiver_stalls(framing):
    """The receiver descheduled for 0.2 s (four ``resend_after``) as the first pass ends, as
    on a loaded machine: the chunks sent meanwhile wait in its queue, and each ACK it sends
    while it catches up (two packets per 2 ms) reports the chunks still queued behind it
    missing, their last sending long past; they are on their way, not lost."""
    rng = np.random.default_rng(6)
    blob = rng.bytes(24000)
    sender = ChunkSender(blob, slot=0, tag=1, framing=framing)
    receiver = ChunkReceiver(framing)
    end = sender.chunk_count / 500  # of the first pass, one packet per 2 ms
    run_transfer(
        sender, receiver, lossless(rng), lossless(rng), busy=(end - 0.17, end + 0.03), reads=2
    )
    assert sender.done and receiver.verified(0) == blob
    assert sender.chunks_resent == 0


def begun(blob: bytes, **options) -> ChunkSender:
    """A CRTP sender whose BEGIN was answered after 10 ms, at 0.01 s."""
    sender = ChunkSender(blob, slot=0, tag=1, framing=CRTP_FRAMING, **options)
    sender.poll(0.0)  # BEGIN
    sender.handle(encode_packet(Ack(0, 1, Status.RECEIVING, 0), CRTP_FRAMING), 0.01)
    return sender


def test_an_ack_the_station_reads_late_shows_chunks_on_their_way_not_lost():
    """The station busy for a second: the ACK the receiver sent after chunk 7 (0 … 7 in,
    8 … 11 on their way) is read only then. 8 … 11 are not resent on its word, only when
    the answer to a QUERY sent after them shows them missing."""
    sender = begun(bytes(24 * 12))
    assert len(sender.poll(0.01, budget=12)) == 12
    after_7 = encode_packet(Ack(0, 1, Status.RECEIVING, 8, bytes([0])), CRTP_FRAMING)
    sender.handle(after_7, 1.0)
    assert kinds_and_seqs(sender.poll(1.0, budget=20)) == [("Query", None)]  # the silence
    assert sender.chunks_resent == 0
    sender.handle(after_7, 1.01)  # the QUERY's answer: 8 … 11 are lost
    resent = kinds_and_seqs(sender.poll(1.01, budget=20))
    assert resent == [("Data", seq) for seq in (8, 9, 10, 11) * sender.copies]
    assert sender.round_trip.smoothed == pytest.approx(0.01)  # the QUERY's round trip


def test_round_trip_estimate_is_rfc_6298():
    estimate = RoundTrip(ceiling=0.1)
    assert estimate.timeout == 0.1  # before any sample
    assert estimate.reordering == 0.1 / 4
    estimate.add(0.03)
    assert (estimate.smoothed, estimate.variation) == (0.03, 0.015)
    assert estimate.timeout == pytest.approx(0.03 + 4 * 0.015)
    estimate.add(0.04)
    assert estimate.variation == pytest.approx(0.75 * 0.015 + 0.25 * 0.01)
    assert estimate.smoothed == pytest.approx(0.875 * 0.03 + 0.125 * 0.04)
    assert estimate.timeout == pytest.approx(estimate.smoothed + 4 * estimate.variation)
    assert estimate.reordering == 0.03 / 4  # a quarter of the least sample
    estimate.add(1.0)
    assert estimate.timeout == 0.1  # at most the ceiling
    steady = RoundTrip(ceiling=0.05)
    for _ in range(50):
        steady.add(0.001)
    assert 0.001 + 4 * steady.variation < RoundTrip.FLOOR * 0.05
    assert steady.timeout == pytest.approx(RoundTrip.FLOOR * 0.05)  # at least the floor


def kinds_and_seqs(packets: list[bytes]) -> list[tuple[str, int | None]]:
    decoded = [decode_packet(raw, CRTP_FRAMING) for raw in packets]
    return [(type(packet).__name__, getattr(packet, "seq", None)) for packet in decoded]


def test_lost_chunks_go_again_each_timeout_with_copies_then_a_query():
    sender = begun(bytes(24 * 7), resend_after=0.05)  # a round trip of 10 ms
    timeout = sender.round_trip.timeout
    assert timeout == pytest.approx(0.01 + 4 * 0.005)
    for seq in range(7):  # 5 ms apart, more than the reordering window of 10 / 4 ms
        assert kinds_and_seqs(sender.poll(0.01 + 0.005 * seq)) == [("Data", seq)]
    # chunks 0, 2, 4 and 6 arrived, 1, 3 and 5 did not: 6, sent after them, shows them lost
    ack = Ack(0, 1, Status.RECEIVING, 1, bytes([0b10101]))  # bit i: chunk 2 + i
    sender.handle(encode_packet(ack, CRTP_FRAMING), 0.045)
    assert sender.copies == 2  # 7 sendings for 4 deliveries
    packets = kinds_and_seqs(sender.poll(0.045, budget=10))
    assert packets == [("Data", seq) for seq in (1, 3, 5, 1, 3, 5)] + [("Query", None)]
    assert sender.chunks_resent == 6
    # no ACK comes: nothing within the timeout, then the round again, with the copies
    # of 4 deliveries in 13 sendings
    assert sender.poll(0.045 + timeout / 2, budget=20) == []
    assert sender.copies == 3
    again = kinds_and_seqs(sender.poll(0.045 + timeout, budget=20))
    assert again == [("Data", seq) for seq in (1, 3, 5) * 3] + [("Query", None)]


def test_a_query_answered_shows_the_chunks_before_it_lost_and_the_ack_it_passed_none():
    """An ACK that shows fewer than ``ack_every`` chunks new, the last not among them,
    answers the QUERY; one that shows more cannot (the receiver sends those unprompted)."""
    sender = begun(bytes(24 * 10))
    for seq in range(10):  # 0 … 9, 5 ms apart
        sender.poll(0.01 + 0.005 * seq)
    assert kinds_and_seqs(sender.poll(0.1)) == [("Query", None)]  # 55 ms of silence
    # 0 … 7 arrived, the receiver's unprompted ACK after 7 comes only now: it passed the
    # QUERY on the way, and shows nothing about 8 and 9
    after_7 = encode_packet(Ack(0, 1, Status.RECEIVING, 8, bytes([0])), CRTP_FRAMING)
    sender.handle(after_7, 0.101)
    assert sender.poll(0.101, budget=20) == []
    sender.handle(after_7, 0.11)  # the QUERY's answer: nothing new, 8 and 9 missing
    resent = kinds_and_seqs(sender.poll(0.11, budget=20))
    assert sorted(set(resent)) == [("Data", 8), ("Data", 9)]
    assert sender.round_trip.smoothed == pytest.approx(0.875 * 0.01 + 0.125 * 0.01)


def test_the_receiver_side_stands_alone():
    """drivers.protocol.chunking (packets and receiver, what the firmware mirrors) needs no
    sender, and each module split from a bigger one imports on its own."""
    code = (
        "import sys, drivers.protocol.chunking;"
        "assert 'drivers.protocol.chunk_sender' not in sys.modules;"
        "import drivers.protocol.chunk_sender, drivers.mavlink.commands;"
        "import sim_bridge.vehicle_commands"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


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
