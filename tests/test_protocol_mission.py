"""A 17 s mission bundle from synthetic samples: its size, its compression error, its upload.

The samples imitate what the planner and the LTV-LQR hand over (h = 0.05 s, 341 instants,
the grasp at 8.5 s given twice, as left and right limit): gains are sums of slow sinusoids per
entry with a step at the grasp and structural zeros; the reference is smooth with a thrust
step at the grasp. Run with ``-s`` to see the figures.
"""

import numpy as np
import pytest
from test_protocol_chunking import LossyChannel, lossless, run_transfer

from drivers.protocol.bundle import Bundle, decode_bundle, encode_bundle, gains_at, reference_at
from drivers.protocol.chunk_sender import ChunkSender
from drivers.protocol.chunking import (
    CRTP_FRAMING,
    TUNNEL_FRAMING,
    ChunkReceiver,
)
from drivers.protocol.gains import (
    compress_gains,
    compress_reference,
    compression_error,
    gain_compression_error,
)
from drivers.protocol.spline import encoded_spline_size

DURATION = 17.0
GRASP = 8.5
STEP = 0.05
GAIN_TOLERANCE = 2e-3
AUTHORS_TABLE_BYTES = 30_724
"""The authors' int16 gain table (lab §10.4)."""


def sample_times() -> tuple[np.ndarray, np.ndarray]:
    """341 grid instants with the grasp repeated; phase 0 before, 1 from the grasp on."""
    before = np.linspace(0.0, GRASP, round(GRASP / STEP) + 1)
    after = np.linspace(GRASP, DURATION, round((DURATION - GRASP) / STEP) + 1)
    times = np.concatenate([before, after])
    return times, np.concatenate([np.zeros(before.size), np.ones(after.size)])


def synthetic_gains(times: np.ndarray, phase: np.ndarray, seed: int = 1) -> np.ndarray:
    """K(t), (N, 4, 16): slow sinusoids around a base gain, a step at the grasp, zeros."""
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(4, 16)) * (rng.random((4, 16)) < 0.6)
    amplitude = rng.uniform(0.02, 0.2, (4, 16, 3))
    frequency = rng.uniform(0.05, 0.5, (4, 16, 3))
    offset = rng.uniform(0.0, 2 * np.pi, (4, 16, 3))
    step = rng.normal(scale=0.2, size=(4, 16)) * (base != 0)
    wave = amplitude * np.sin(2 * np.pi * frequency * times[:, None, None, None] + offset)
    return base * (1 + wave.sum(axis=-1)) + step * phase[:, None, None]


def synthetic_reference(times: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ξ*(t) (N, 16) and u*(t) (N, 4): a figure-of-eight pass, swinging rod, thrust step."""
    w = 2 * np.pi / DURATION
    position = np.column_stack(
        [2 * np.sin(w * times), np.sin(2 * w * times), 1 + 0.3 * np.cos(w * times)]
    )
    velocity = np.column_stack(
        [2 * w * np.cos(w * times), 2 * w * np.cos(2 * w * times), -0.3 * w * np.sin(w * times)]
    )
    rates = np.array([0.7, 0.9, 0.2])
    attitude = 0.1 * np.sin(np.outer(times, rates) + np.array([0.0, 1.0, 2.0]))
    body_rates = 0.1 * rates * np.cos(np.outer(times, rates) + np.array([0.0, 1.0, 2.0]))
    swing = np.array([1.3, 1.1])
    angles = 0.2 * np.sin(np.outer(times, swing))
    angle_rates = 0.2 * swing * np.cos(np.outer(times, swing))
    states = np.hstack([position, velocity, attitude, body_rates, angles, angle_rates])
    thrust = 6.1 + 0.75 * phase + 0.3 * np.sin(times)
    torques = 1e-3 * np.sin(np.outer(times, [1.0, 2.0, 0.5]))
    return states, np.column_stack([thrust, torques])


@pytest.fixture(scope="module")
def mission():
    times, phase = sample_times()
    gains = synthetic_gains(times, phase)
    states, inputs = synthetic_reference(times, phase)
    breaks = (0.0, GRASP, DURATION)
    bundle = Bundle(
        plan_id=42,
        start_time=1234.5,
        duration=DURATION,
        switch_time=GRASP,
        load_mass_before=0.02,
        load_mass_after=0.096,
        reference=compress_reference(times, states, inputs, breaks, relative_tolerance=1e-3),
        gains=compress_gains(times, gains, breaks, relative_tolerance=GAIN_TOLERANCE),
    )
    return times, gains, np.hstack([states, inputs]), bundle, encode_bundle(bundle)


def test_a_17_s_bundle_fits_in_a_few_kilobytes(mission):
    times, gains, reference, bundle, data = mission
    gain_error = gain_compression_error(bundle.gains, times, gains)
    reference_error = compression_error(bundle.reference, times, reference)
    relative_per_channel = reference_error.per_channel / np.abs(reference).max(axis=0)
    print(
        f"\n17 s bundle: {len(data)} bytes (authors' gain table {AUTHORS_TABLE_BYTES} bytes); "
        f"gains {bundle.gains.pieces.tolist()} pieces, "
        f"{np.count_nonzero(bundle.gains.scales)}/64 varying entries, "
        f"error {gain_error.max_abs:.3g} = {gain_error.relative:.2%} of max|K|; "
        f"reference {bundle.reference.pieces.tolist()} pieces, "
        f"worst channel error {relative_per_channel.max():.2%} of its max"
    )
    linear = compress_gains(times, gains, (0.0, GRASP, DURATION), GAIN_TOLERANCE, degree=1)
    print(
        f"the same gains linear between knots: {linear.pieces.tolist()} pieces, "
        f"{encoded_spline_size(linear)} bytes instead of {encoded_spline_size(bundle.gains)}"
    )
    assert len(data) < 8192
    assert gain_error.relative <= GAIN_TOLERANCE
    assert relative_per_channel.max() <= 1e-3 + 1e-9


def test_the_drone_sees_the_samples_within_tolerance(mission):
    times, gains, _, _, data = mission
    flown = decode_bundle(data)
    scale = np.abs(gains).max()
    inside = times[(times != GRASP)]
    worst = max(
        np.abs(gains_at(flown, t) - gains[np.flatnonzero(times == t)[-1]]).max() for t in inside
    )
    assert worst <= GAIN_TOLERANCE * scale
    # at the grasp itself the post-grasp gains apply
    assert np.abs(gains_at(flown, GRASP) - gains[times == GRASP][1]).max() <= GAIN_TOLERANCE * scale
    xi, u = reference_at(flown, DURATION + 5.0)
    assert np.all(np.isfinite(xi)) and u.shape == (4,)


@pytest.mark.parametrize("framing", [CRTP_FRAMING, TUNNEL_FRAMING], ids=["crtp", "tunnel"])
@pytest.mark.parametrize("lossy", [False, True], ids=["0%", "10%"])
def test_upload_of_the_17_s_bundle(mission, framing, lossy):
    *_, data = mission
    rng = np.random.default_rng(17)
    make = LossyChannel if lossy else lossless
    uplink, downlink = make(rng), make(rng)
    sender = ChunkSender(data, slot=0, tag=1, framing=framing)
    receiver = ChunkReceiver(framing)
    elapsed = run_transfer(sender, receiver, uplink, downlink, rate=500.0)
    print(
        f"\nupload {framing.packet_size}-byte packets, loss {uplink.lost / uplink.sent:.1%}: "
        f"{len(data)} bytes in {sender.packets_sent} packets "
        f"({sender.chunk_count} chunks, {sender.chunks_resent} resent), {elapsed:.2f} s at 500/s"
    )
    assert sender.done
    assert decode_bundle(receiver.verified(0)) == decode_bundle(data)
