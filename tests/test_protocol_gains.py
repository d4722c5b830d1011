"""Compression of sampled curves into bundle splines: sample rule, guards, error bound."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import InputError
from drivers.protocol.gains import (
    compress_gains,
    compress_reference,
    compression_error,
    fit_spline,
    gain_compression_error,
    segment_samples,
)


def test_samples_at_a_break_split_into_left_and_right_limits():
    times = np.array([0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.5, 3.0])
    groups = segment_samples(times, [0.0, 1.0, 2.0, 3.0])
    assert [g.tolist() for g in groups] == [[0, 1, 2], [3, 4, 5], [5, 6, 7]]


def test_a_step_at_the_grasp_is_kept_exactly_on_both_sides():
    left = np.linspace(0.0, 1.0, 21)
    right = np.linspace(1.0, 2.0, 21)
    times = np.concatenate([left, right])
    values = np.concatenate([np.sin(left), 5.0 + np.cos(right)])[:, None]
    spline = fit_spline(times, values, [0.0, 1.0, 2.0], tolerance=1e-4)
    error = compression_error(spline, times, values)
    assert error.max_abs <= 1e-4
    assert spline.evaluate(1.0)[0] == pytest.approx(5.0 + np.cos(1.0), abs=1e-4)
    assert spline.evaluate(1.0, segment=0)[0] == pytest.approx(np.sin(1.0), abs=1e-4)


def test_constant_and_zero_entries_are_guarded():
    times = np.linspace(0.0, 4.0, 81)
    gains = np.zeros((times.size, 4, 16))
    gains[:, 0, 2] = 4.3746  # constant: K_max = K_min
    gains[:, 1, 1] = -0.9 + 0.1 * np.sin(times)
    spline = compress_gains(times, gains, [0.0, 4.0], relative_tolerance=1e-3)
    assert np.all(np.isfinite(spline.coefficients()))
    assert np.count_nonzero(spline.scales) == 1
    k = spline.evaluate(times).reshape(-1, 4, 16)
    np.testing.assert_allclose(k[:, 0, 2], np.float32(4.3746))
    np.testing.assert_array_equal(k[:, 3, :], 0.0)
    error = gain_compression_error(spline, times, gains)
    assert error.relative <= 1e-3


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    degree=st.sampled_from((1, 3)),
    tolerance=st.sampled_from((1e-2, 1e-3, 1e-4)),
)
def test_fit_meets_its_tolerance_on_smooth_samples(seed, degree, tolerance):
    rng = np.random.default_rng(seed)
    times = np.linspace(0.0, 5.0, 101)
    frequencies = rng.uniform(0.05, 0.6, size=(1, 6))
    values = np.sin(2 * np.pi * frequencies * times[:, None] + rng.uniform(0, 6, (1, 6)))
    spline = fit_spline(times, values, [0.0, 5.0], tolerance, degree=degree)
    # the fit meets the tolerance unless it ran out of pieces (then it interpolates)
    assert compression_error(spline, times, values).max_abs <= tolerance * 1.01


def test_compress_reference_scales_tolerance_per_channel():
    times = np.linspace(0.0, 2.0, 41)
    states = np.zeros((41, 16))
    states[:, 0] = 3.0 * np.sin(times)
    states[:, 12] = 0.01 * np.sin(3 * times)
    inputs = np.column_stack([np.full(41, 6.5), np.zeros((41, 3))])
    spline = compress_reference(times, states, inputs, [0.0, 2.0], relative_tolerance=1e-3)
    error = compression_error(spline, times, np.hstack([states, inputs]))
    assert error.per_channel[0] <= 3e-3
    assert error.per_channel[12] <= 1e-5


@pytest.mark.parametrize(
    ("times", "values", "breaks", "message"),
    [
        ([0.0, 1.0], [[1.0]], [0.0, 1.0], "values"),
        ([0.0, 2.0], [[1.0], [2.0]], [0.0, 1.0], "span"),
        ([0.0, 0.5, 0.5, 1.0], [[1.0]] * 4, [0.0, 1.0], "repeat"),
        ([0.0, 1.0], [[1.0], [np.nan]], [0.0, 1.0], "finite"),
        ([0.0, 1.0], [[1.0], [2.0]], [1.0, 0.0], "increasing"),
    ],
)
def test_bad_samples_raise_input_error(times, values, breaks, message):
    with pytest.raises(InputError, match=message):
        fit_spline(times, values, breaks, tolerance=1e-3)


def test_gain_shape_is_checked():
    with pytest.raises(InputError, match=r"\(3, 4, 16\)"):
        compress_gains(np.linspace(0, 1, 3), np.zeros((3, 16, 4)), [0.0, 1.0])


def riccati_like_gains(times: np.ndarray, end: float) -> np.ndarray:
    """Smooth gains with a fast run to a terminal value in the last half second (N, 4, 16)."""
    rng = np.random.default_rng(4)
    base = rng.uniform(-2.0, 2.0, (4, 16))
    slow = 0.2 * np.sin(0.3 * times)[:, None, None] * base
    tail = np.exp(-(end - times) / 0.12)[:, None, None] * rng.uniform(-1.5, 1.5, (4, 16))
    return base + slow + tail


def test_knots_crowd_at_the_horizon_end_and_cost_fewer_bytes_at_the_same_error():
    from drivers.protocol.spline import encode_spline

    end = 16.5
    times = np.linspace(0.0, end, 661)
    gains = riccati_like_gains(times, end)
    flat = gains.reshape(times.size, -1)
    tolerance = 2e-2 * np.abs(flat).max()
    placed = fit_spline(times, flat, [0.0, end], tolerance)
    uniform = fit_spline(times, flat, [0.0, end], tolerance, place_knots=False)
    assert len(encode_spline(placed)) < 0.7 * len(encode_spline(uniform))
    assert placed.segments > 2 and placed.breaks[-2] > end - 2.1  # a short last segment
    assert compression_error(placed, times, flat).max_abs <= tolerance
    assert set(uniform.breaks.tolist()) <= set(placed.breaks.tolist())


def test_channels_go_as_int8_where_that_meets_the_tolerance():
    from drivers.protocol.spline import decode_spline, encode_spline, encoded_spline_size

    times = np.linspace(0.0, 4.0, 201)
    coarse = np.sin(times)  # tolerance 1e-2: int8 codes (step ≈ 0.008) are enough
    fine = 3.0 * np.cos(times)  # tolerance 1e-4 needs int16 (int8 steps are 0.024)
    values = np.column_stack([coarse, fine])
    spline = fit_spline(times, values, [0.0, 4.0], [1e-2, 1e-4])
    assert np.abs(spline.codes[0]).max() <= 127 < np.abs(spline.codes[1]).max()
    data = encode_spline(spline)
    assert len(data) == encoded_spline_size(spline) and decode_spline(data) == spline
    error = compression_error(spline, times, values).per_channel
    assert error[0] <= 1e-2 and error[1] <= 1e-4


def test_a_bad_code_width_is_a_protocol_error():
    from drivers.errors import ProtocolError
    from drivers.protocol.spline import decode_spline, encode_spline

    times = np.linspace(0.0, 1.0, 11)
    spline = fit_spline(times, np.sin(times)[:, None], [0.0, 1.0], 1e-3, place_knots=False)
    data = bytearray(encode_spline(spline))
    width_at = 4 + 8 * 2 + 2 + 8  # head, two breaks, one piece count, offset and scale
    assert data[width_at] in (1, 2)
    data[width_at] = 3
    with pytest.raises(ProtocolError, match="code width"):
        decode_spline(bytes(data))


def test_reference_ceilings_bound_position_and_hook_angle_errors():
    from drivers.protocol.gains import REFERENCE_CEILINGS

    times = np.linspace(0.0, 10.0, 201)
    states = np.zeros((times.size, 16))
    states[:, 0] = 1.5 * np.sin(0.4 * times)  # x [m]
    states[:, 12] = 0.3 * np.sin(1.1 * times)  # α [rad]
    inputs = np.tile([1.0, 0.0, 0.0, 0.0], (times.size, 1))
    spline = compress_reference(times, states, inputs, [0.0, 10.0], relative_tolerance=5e-2)
    error = compression_error(spline, times, np.hstack([states, inputs])).per_channel
    assert error[0] <= REFERENCE_CEILINGS[0] and error[12] <= REFERENCE_CEILINGS[12]
    loose = compress_reference(times, states, inputs, [0.0, 10.0], 5e-2, ceilings=None)
    assert compression_error(loose, times, np.hstack([states, inputs])).per_channel[0] > 2e-4


def _plan_like_samples():
    """A reference (702 × 20, a break at the grasp) and a gain schedule (662 × 4 × 16, a jump
    at the grasp and a fast run in the last half second), in arithmetic only (no libm), so
    the same bytes come out on every machine with the same LAPACK."""
    end, grasp = 16.5, 8.15
    before, after = np.linspace(0.0, grasp, 351), np.linspace(grasp, end, 351)
    k = np.arange(1, 21)[None, :]

    def curve(t, shift):
        x = t[:, None] / end
        return (k * x * (1 - x) + shift) / (1 + (k * (x - 0.3)) ** 2) + 0.01 * k * x**3

    reference = np.vstack([curve(before, 0.0), curve(after, 0.05)])
    gain_times = np.concatenate([np.linspace(0, grasp, 327), np.linspace(grasp, end, 335)])
    g = np.arange(64).reshape(4, 16) / 64.0 - 0.5
    tail = g[None] / (1 + ((end - gain_times[:, None, None]) / 0.12) ** 4)
    gains = g[None] * (1 + 0.1 * gain_times[:, None, None] / end) + tail
    gains += (gain_times >= grasp)[:, None, None] * 0.05 * g[None]
    gains[326] -= 0.05 * g  # the left limit at the grasp: the pre-grasp curve
    times = np.concatenate([before, after])
    return times, reference, gain_times, gains, (0.0, grasp, end)


def test_the_bytes_are_those_of_the_per_channel_fit():
    """The fit sums all channels in one bincount per basis function, solves with LAPACK's
    banded Cholesky directly and searches each segment once; the encoded reference and gain
    splines of this input are byte for byte those of the per-channel implementation before
    that change (digest recorded from it), and meet their tolerances."""
    import hashlib

    from drivers.protocol.spline import encode_spline

    times, reference, gain_times, gains, breaks = _plan_like_samples()
    spline = compress_reference(times, reference[:, :16], reference[:, 16:], breaks, 1e-2)
    gain_spline = compress_gains(gain_times, gains, breaks, 2e-2)
    data = encode_spline(spline) + encode_spline(gain_spline)
    assert (len(encode_spline(spline)), len(encode_spline(gain_spline))) == (1353, 2353)
    expected = "317b513bd7c7c7f3ec295b2e2dae4c4bc37aec02f7e43f2b7f03951bf460a8f0"
    assert hashlib.sha256(data).hexdigest() == expected
    error = gain_compression_error(gain_spline, gain_times, gains)
    assert error.max_abs <= 2e-2 * np.abs(gains).max()


def _design(times: np.ndarray, start: float, end: float, pieces: int, degree: int) -> np.ndarray:
    """The dense least-squares matrix: value at each time = design @ coefficients."""
    from drivers.protocol.gains import _basis

    piece, weights = _basis(times, start, end, pieces, degree)
    matrix = np.zeros((times.size, pieces + degree))
    for j in range(degree + 1):
        matrix[np.arange(times.size), piece + j] = weights[:, j]
    return matrix


def test_the_banded_fit_is_the_least_squares_solution():
    from drivers.protocol.gains import _fit_segment

    times, reference, *_ = _plan_like_samples()
    t, v = times[:351], reference[:351]
    for pieces in (1, 7, 60, 200):
        coefficients, error = _fit_segment(t, v, 0.0, t[-1], pieces, 3)
        dense = np.linalg.lstsq(_design(t, 0.0, t[-1], pieces, 3), v, rcond=None)[0]
        assert np.abs(coefficients - dense).max() < 1e-9 * np.abs(dense).max()
        fitted = _design(t, 0.0, t[-1], pieces, 3) @ coefficients
        assert error == pytest.approx(np.abs(fitted - v).max(axis=0), rel=1e-9, abs=1e-15)


def test_a_fit_with_more_pieces_than_samples_is_the_minimum_norm_solution():
    from drivers.protocol.gains import _fit_segment

    t = np.array([0.0, 0.1, 0.15, 0.5, 0.9, 1.0])
    v = np.column_stack([np.sin(3 * t), t**2])
    coefficients, error = _fit_segment(t, v, 0.0, 1.0, 12, 3)  # 15 coefficients, 6 samples
    minimum_norm = np.linalg.lstsq(_design(t, 0.0, 1.0, 12, 3), v, rcond=None)[0]
    assert np.abs(coefficients - minimum_norm).max() < 1e-5 * np.abs(minimum_norm).max()
    assert np.all(error < 1e-6)
