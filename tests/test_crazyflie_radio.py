"""The radio model, the CRTP framing of the fake, and the mission-command wire format."""

import errno
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.crazyflie.commands import (
    StartReply,
    StartRequest,
    StartStatus,
    TimeReply,
    TimeRequest,
    decode_command,
    encode_command,
    is_command,
)
from drivers.errors import InputError, ProtocolError
from sim_bridge.crtp import (
    CrtpPacket,
    CType,
    LogBlock,
    configure_log_block,
    decode_crtp,
    encode_crtp,
)
from sim_bridge.fake_crazyflie import LOG_TOC, PARAM_TOC
from sim_bridge.radio import RadioConfig, RadioModel

U8 = st.integers(0, 255)


def losses(channel, count: int) -> np.ndarray:
    """Per packet, True if lost, for ``count`` packets handed over 10 ms apart."""
    return np.array([channel.transmit(30, 0.01 * i) is None for i in range(count)])


def test_bursty_loss_has_the_configured_mean_and_burst_length():
    config = RadioConfig().with_bursty_loss(0.10, mean_burst=4.0)
    lost = losses(RadioModel.create(config, seed=1).uplink, 100_000)
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    bursts = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    assert config.mean_loss == pytest.approx(0.10)
    assert lost.mean() == pytest.approx(0.10, abs=0.01)
    assert bursts.mean() == pytest.approx(4.0, rel=0.1)


def test_the_same_seed_gives_the_same_losses_and_directions_differ():
    config = RadioConfig(jitter=0.001).with_bursty_loss(0.2, mean_burst=3.0)
    first, second = RadioModel.create(config, seed=9), RadioModel.create(config, seed=9)
    assert np.array_equal(losses(first.uplink, 2000), losses(second.uplink, 2000))
    assert not np.array_equal(losses(first.downlink, 2000), losses(first.uplink, 2000))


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


@pytest.mark.parametrize(
    "options",
    [{"rate": 0.0}, {"latency": -1.0}, {"queue_limit": 0}, {"loss_bad": 1.5}],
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
