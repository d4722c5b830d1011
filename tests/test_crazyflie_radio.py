"""The radio model, the CRTP framing of the fake, and the mission-command wire format."""

import errno
import math
import struct
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.crazyflie.commands import (
    StartReply,
    StartRequest,
    TimeReply,
    TimeRequest,
    decode_command,
    encode_command,
    is_command,
)
from drivers.errors import InputError, ProtocolError
from drivers.protocol.start import StartStatus
from sim_bridge.crtp import (
    CrtpPacket,
    CType,
    LogBlock,
    configure_log_block,
    decode_crtp,
    encode_crtp,
)
from sim_bridge.crtp_log_param import LOG_TOC, PARAM_TOC
from sim_bridge.radio import BurstChain, RadioConfig, RadioModel

U8 = st.integers(0, 255)


def losses(channel, count: int, gap: float = 0.01) -> np.ndarray:
    """Per packet, True if lost, for ``count`` packets handed over ``gap`` [s] apart."""
    return np.array([channel.transmit(30, gap * i) is None for i in range(count)])


def runs_of_losses(lost: np.ndarray) -> np.ndarray:
    """The lengths of the runs of consecutive lost packets."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


BURSTY = RadioConfig(rate=500.0).with_bursty_loss(0.05, mean_burst=4.0)
"""5 % loss in bursts of 4 air slots (8 ms) on average, loss-free between them."""


@pytest.mark.parametrize(("gap", "count"), [(1 / 500, 100_000), (1 / 10, 20_000)])
def test_the_long_run_loss_is_the_configured_mean_at_any_traffic(gap, count):
    lost = losses(RadioModel.create(BURSTY, seed=3).uplink, count, gap)
    assert BURSTY.mean_loss == pytest.approx(0.05)
    # the standard error of a mean of a two-state chain's samples, ρ their lag-one correlation
    rho = (1 - BURSTY.p_good_to_bad - BURSTY.p_bad_to_good) ** round(gap * BURSTY.rate)
    error = math.sqrt(0.05 * 0.95 / count * (1 + rho) / (1 - rho))
    assert lost.mean() == pytest.approx(0.05, abs=5 * error)


def test_a_burst_lasts_its_mean_in_air_slots_on_a_busy_direction():
    lost = losses(RadioModel.create(BURSTY, seed=5).uplink, 100_000, 1 / 500)
    durations = runs_of_losses(lost) / 500  # [s]: one packet per 2 ms slot
    # burst lengths are geometric: standard deviation sqrt(1 - q) / q slots
    q = BURSTY.p_bad_to_good
    error = math.sqrt(1 - q) / q / 500 / math.sqrt(len(durations))
    assert durations.mean() == pytest.approx(4 / 500, abs=5 * error)


def test_consecutive_losses_are_nearly_independent_on_a_sparse_direction():
    """At 10 packets/s the chain forgets its state between packets (50 slots)."""
    lost = losses(RadioModel.create(BURSTY, seed=7).uplink, 20_000, 1 / 10)
    assert runs_of_losses(lost).max() <= 4  # at 5 % independent loss, a run of 5: p ≈ 0.006
    after_a_loss = lost[1:][lost[:-1]]
    assert after_a_loss.mean() == pytest.approx(0.05, abs=0.03)  # per packet chain: 0.75


def test_the_chain_advances_by_whole_slots_and_keeps_the_remainder():
    """A chain that flips every slot, so the state tells how many slots have passed."""
    flip = RadioConfig(rate=100.0, loss_bad=1.0, p_good_to_bad=1.0, p_bad_to_good=1.0)
    channel = RadioModel.create(flip, seed=0).uplink
    # on the air at 0 (slot 0, good), 15 ms (slot 1, bad), 30 ms (slot 3: 1.5 slots after
    # the packet before, but 2 after its slot's start)
    assert [channel.transmit(10, t) is None for t in (0.0, 0.015, 0.030)] == [False, True, True]
    # queued packets go on the air in consecutive slots, whatever the float rounding
    assert [channel.transmit(10, 0.045) is None for _ in range(6)] == [False, True] * 3


def test_packets_in_the_same_slot_share_the_burst_state():
    config = RadioConfig(rate=500.0, p_good_to_bad=0.5, p_bad_to_good=0.5)  # memoryless
    chain = BurstChain(np.random.default_rng(2))
    per_slot = []
    for slot in range(200):
        states = {chain.bad_at((slot + 0.1) / 500, config)}
        before = chain.rng.bit_generator.state
        states |= {chain.bad_at((slot + part) / 500, config) for part in (0.1, 0.5, 0.99)}
        assert len(states) == 1 and chain.rng.bit_generator.state == before  # no extra step
        per_slot.append(states.pop())
    assert 60 < sum(per_slot) < 140  # the slots themselves do change state


def test_a_chain_that_cannot_move_stays_good():
    config = RadioConfig(loss_bad=1.0, p_good_to_bad=0.0, p_bad_to_good=0.0)
    assert not losses(RadioModel.create(config, seed=1).uplink, 1000).any()
    stuck = BurstChain(np.random.default_rng(0), bad=True)
    assert stuck.bad_after(10**6, config) == 1.0


def test_the_same_seed_gives_the_same_losses_and_directions_differ():
    config = RadioConfig(jitter=0.001).with_bursty_loss(0.2, mean_burst=3.0)
    first, second = RadioModel.create(config, seed=9), RadioModel.create(config, seed=9)
    times = np.cumsum(np.random.default_rng(0).exponential(0.003, 3000))

    def pattern(channel) -> list[bool]:
        return [channel.transmit(30, t) is None for t in times]

    assert pattern(first.uplink) == pattern(second.uplink)
    assert pattern(first.downlink) != pattern(second.uplink)
    assert 0.1 < np.mean(pattern(RadioModel.create(config, seed=10).uplink)) < 0.3


@settings(max_examples=50, deadline=None)
@given(
    gaps=st.lists(st.floats(0.0, 0.01), min_size=1, max_size=200),
    latency=st.floats(0.0, 0.05),
    jitter=st.floats(0.0, 0.02),
    seed=st.integers(0, 2**32 - 1),
)
def test_delivery_is_fifo_rate_capped_and_never_early(gaps, latency, jitter, seed):
    config = RadioConfig(rate=500.0, latency=latency, jitter=jitter, queue_limit=10_000)
    channel = RadioModel.create(config, seed=seed).uplink
    sent = np.cumsum(gaps)
    arrivals = np.array([channel.transmit(31, t) for t in sent], dtype=float)
    assert np.all(np.diff(arrivals) >= 0)
    assert np.all(arrivals >= sent + 1 / 500.0 + latency - 1e-12)
    # one packet per air slot: the last cannot leave before all others had their slot
    assert arrivals[-1] >= sent[0] + len(sent) / 500.0 + latency - 1e-9


def test_a_full_queue_drops_and_a_blackout_drops_everything():
    channel = RadioModel.create(RadioConfig(rate=100.0, queue_limit=5), seed=0).uplink
    outcomes = [channel.transmit(10, 0.0) for _ in range(20)]
    assert sum(o is not None for o in outcomes) == 6 and channel.counters.overflowed == 14
    channel.blackout(10.0, 1.0)
    assert channel.transmit(10, 10.5) is None and channel.counters.blacked_out == 1
    assert channel.transmit(10, 11.0) is not None


def test_bit_errors_drop_hit_packets_but_the_undetected_fraction_arrives_flipped():
    data = bytes(range(30))
    hit = 1 - (1 - 1e-3) ** (8 * len(data))  # 21 % of 30-byte packets
    once = RadioConfig(rate=1e6, bit_error_rate=1e-3, error_retries=0)
    channel = RadioModel.create(once, seed=3).uplink
    outcomes = [channel.send(data, i * 1e-3) for i in range(4000)]
    assert all(o is None or o[1] == data for o in outcomes)
    assert channel.counters.garbled == channel.counters.lost
    assert channel.counters.garbled / 4000 == pytest.approx(hit, abs=0.02)
    channel = RadioModel.create(replace(once, undetected_errors=1.0), seed=3).uplink
    arrived = [channel.send(data, i * 1e-3)[1] for i in range(4000)]
    flipped = [a for a in arrived if a != data]
    assert len(flipped) == channel.counters.corrupted
    assert len(flipped) / 4000 == pytest.approx(hit, abs=0.02)
    assert all(len(a) == len(data) for a in flipped)


def test_the_radio_resends_a_caught_packet_one_air_slot_later():
    data = bytes(range(30))
    hit = 1 - (1 - 1e-3) ** (8 * len(data))
    config = RadioConfig(rate=500.0, latency=0.0, bit_error_rate=1e-3, error_retries=3)
    channel = RadioModel.create(config, seed=4).uplink
    sent = [(0.1 * i, channel.send(data, 0.1 * i)) for i in range(4000)]
    delays = [round((o[0] - t) * 500) for t, o in sent if o is not None]
    assert channel.counters.lost == channel.counters.garbled <= 5  # hit^4 of 4000: 8e-3
    assert channel.counters.retried / 4000 == pytest.approx(hit * (1 + hit), abs=0.03)
    assert set(delays) <= {1, 2, 3, 4} and delays.count(2) > 0  # one slot, plus one per retry


def test_without_bit_errors_send_draws_nothing_more_than_transmit():
    a, b = (RadioModel.create(RadioConfig().with_bursty_loss(0.1), seed=5).uplink for _ in "ab")
    sent = [a.send(b"x" * 20, i * 0.01) for i in range(300)]
    arrivals = [b.transmit(20, i * 0.01) for i in range(300)]
    assert [None if s is None else s[0] for s in sent] == arrivals


@pytest.mark.parametrize(
    "options",
    [
        {"rate": 0.0},
        {"latency": -1.0},
        {"queue_limit": 0},
        {"loss_bad": 1.5},
        {"bit_error_rate": -1e-3},
        {"undetected_errors": 2.0},
    ],
)
def test_bad_radio_settings_are_refused(options):
    with pytest.raises(InputError):
        RadioConfig(**options)


def test_packets_larger_than_crtp_are_refused():
    channel = RadioModel.create().uplink
    with pytest.raises(InputError):
        channel.transmit(32, 0.0)


@given(port=st.integers(0, 15), channel=st.integers(0, 3), data=st.binary(max_size=30))
def test_crtp_encode_then_decode_is_the_identity(port, channel, data):
    packet = CrtpPacket(port, channel, data)
    assert decode_crtp(encode_crtp(packet)) == packet


@given(raw=st.binary(max_size=40))
def test_any_datagram_gives_a_crtp_packet_or_protocol_error(raw):
    try:
        packet = decode_crtp(raw)
    except ProtocolError:
        assert not 1 <= len(raw) <= 31
    else:
        assert encode_crtp(packet)[1:] == raw[1:]


COMMANDS = st.one_of(
    st.builds(TimeRequest, U8),
    st.builds(TimeReply, U8, st.integers(0, 2**64 - 1)),
    st.builds(
        StartRequest,
        U8,
        st.sampled_from((0, 1)),
        st.integers(0, 2**32 - 1),
        st.integers(0, 2**64 - 1),
    ),
    st.builds(StartReply, U8, st.sampled_from(StartStatus)),
)


@given(command=COMMANDS)
def test_command_encode_then_decode_is_the_identity(command):
    raw = encode_command(command)
    assert len(raw) <= 30 and is_command(raw)
    from_drone = isinstance(command, TimeReply | StartReply)
    assert decode_command(raw, from_drone=from_drone) == command


@given(raw=st.binary(max_size=31), from_drone=st.booleans())
def test_any_bytes_give_a_command_or_protocol_error(raw, from_drone):
    try:
        command = decode_command(raw, from_drone=from_drone)
    except ProtocolError:
        return
    assert encode_command(command) == raw


def test_commands_and_chunking_do_not_share_a_first_nibble():
    assert all(not is_command(bytes([0x10 | low])) for low in range(16))


def test_toc_elements_fit_in_a_crtp_packet():
    for entry in LOG_TOC + PARAM_TOC:
        assert 3 + len(entry.describe(log=True)) <= 30


@given(data=st.binary(max_size=29), command=st.sampled_from((2, 6, 7)))
def test_log_block_commands_give_a_status_or_protocol_error(data, command):
    blocks = {1: LogBlock([(LOG_TOC[0], CType.FLOAT)])}
    before = dict(blocks)
    try:
        status = configure_log_block(blocks, LOG_TOC, command, data)
    except ProtocolError:
        assert blocks == before
        return
    assert status in (0, errno.ENOENT, errno.EEXIST, errno.E2BIG)
    if status != 0:
        assert blocks == before
    assert all(block.size() <= 26 for block in blocks.values())


@given(
    values=st.lists(st.floats(-1e6, 1e6, width=32), min_size=6, max_size=6),
    state=st.integers(0, 255),
    stamp=st.integers(0, 2**32),
)
def test_a_log_sample_unpacks_as_cflib_reads_it(values, state, stamp):
    names = [entry for entry in LOG_TOC if entry.ctype is CType.FLOAT][:6]
    block = LogBlock([(entry, CType.FLOAT) for entry in names])
    state_entry = next(entry for entry in LOG_TOC if entry.full_name == "mission.state")
    block.variables.append((state_entry, CType.UINT8))
    sample = dict(zip((e.full_name for e in names), values, strict=True))
    raw = block.pack(9, sample | {"mission.state": state}, stamp)
    assert len(raw) == 4 + block.size() <= 30
    assert raw[0] == 9 and int.from_bytes(raw[1:4], "little") == stamp % 2**24
    *floats, logged_state = struct.unpack("<6fB", raw[4:])
    assert floats == values and logged_state == state
