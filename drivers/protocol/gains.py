"""Compression of sampled curves into bundle splines, and its measured error.

The LQR gain schedule K(t) (paper Sec. IV) and the reference ξ*(t), u*(t) arrive sampled on
the planner's grid (h = 0.05 s: 341 samples for 17 s). Both are smooth between breaks (the
grasp, where the mass switches), so each segment is fitted by least squares with a uniform
B-spline (:mod:`.spline`) whose piece count is the smallest that meets the tolerance, then
quantized per channel with a float32 offset and scale, to int8 codes where that meets the
tolerance and to int16 otherwise. A channel whose samples vary by less than its tolerance
becomes a constant channel (scale 0), which also guards the quantizer against K_max = K_min
(lab §16, pitfall 4).

Knot placement: the pieces of a segment are uniform, but a segment is split in two at a
sample near its middle, recursively up to :data:`SPLIT_DEPTH` times, keeping the cheapest
tree of halvings (in bytes), so the knots crowd where the curve needs them. For K(t) that
is the last second or so before the horizon's end, where the finite-horizon Riccati
solution runs to its terminal value: on a 16.5 s plan of the rough-terrain mission the gain
block shrinks from 10.2 KB (one segment after the grasp, 101 pieces for all 64 channels) to
2.3 KB at the same tolerance. For the reference, whose torques and body rates follow the
planner's 0.05 s stages, the hard stretches are the first second and the grasp (16.8 KB →
2.5 KB). A split adds a break where the fit may jump by up to twice the tolerance.

Samples and segments: samples with b_s ≤ t ≤ b_{s+1} belong to segment s. A time may appear
twice only at an interior break: the first sample is the left limit (segment before), the
second the right limit (segment after); a single sample at a break belongs to both.

Error is always measured on the quantized spline against the given samples, the left limit
of a break evaluated with the earlier segment (:func:`compression_error`).
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from drivers.errors import InputError
from drivers.protocol.bundle import GAIN_CHANNELS, INPUT_COUNT, STATE_COUNT
from drivers.protocol.spline import (
    CODE_LIMIT,
    DEGREES,
    MAX_PIECES,
    SHORT_CODE_LIMIT,
    Spline,
    basis_weights,
)

_TINY = 1e-300


@dataclass(frozen=True)
class CompressionError:
    """How far a compressed spline is from the samples it was made from."""

    max_abs: float
    """Largest absolute deviation over all samples and channels [channel unit]."""
    relative: float
    """``max_abs`` divided by the largest |sample| over all channels (0 if all are zero)."""
    per_channel: np.ndarray
    """Largest absolute deviation of each channel, shape (C,) [channel unit]."""


def _check_samples(times, values, breaks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    b = np.asarray(breaks, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"times: expected (N,) with N ≥ 2, got {t.shape}")
    if v.ndim != 2 or v.shape[0] != t.size:
        raise InputError(f"values: expected ({t.size}, C), got {v.shape}")
    if b.ndim != 1 or b.size < 2:
        raise InputError(f"breaks: expected (S + 1,) with S ≥ 1, got {b.shape}")
    for name, array in (("times", t), ("values", v), ("breaks", b)):
        if not np.all(np.isfinite(array)):
            raise InputError(f"{name}: not finite")
    if not np.all(np.diff(b) > 0):
        raise InputError(f"breaks: not strictly increasing: {b.tolist()}")
    if t[0] < b[0] or t[-1] > b[-1]:
        raise InputError(f"times: [{t[0]}, {t[-1]}] s leaves the breaks' span [{b[0]}, {b[-1]}] s")
    steps = np.diff(t)
    if np.any(steps < 0):
        raise InputError("times: not non-decreasing")
    repeated = t[1:][steps == 0]
    if repeated.size and (
        not np.all(np.isin(repeated, b[1:-1])) or np.unique(repeated).size != repeated.size
    ):
        raise InputError("times: a time may repeat only once, and only at an interior break")
    return t, v, b


def segment_samples(times, breaks) -> list[np.ndarray]:
    """Indices of the samples of each segment under the module's rule.

    Parameters
    ----------
    times
        Sample times (N,) [s], non-decreasing.
    breaks
        Segment boundaries (S + 1,) [s].

    Returns
    -------
    S index arrays into ``times``.
    """
    t = np.asarray(times, dtype=np.float64)
    b = np.asarray(breaks, dtype=np.float64)
    groups = []
    for s in range(b.size - 1):
        lower = np.searchsorted(t, b[s], side="left")
        upper = np.searchsorted(t, b[s + 1], side="right")
        if s > 0 and upper - lower > 1 and lower + 1 < t.size and t[lower + 1] == b[s]:
            lower += 1  # the first of two samples at b_s is the earlier segment's left limit
        if s < b.size - 2 and upper - 2 >= lower and t[upper - 2] == b[s + 1]:
            upper -= 1  # the second of two samples at b_{s+1} belongs to the next segment
        groups.append(np.arange(lower, upper))
    return groups


def _basis(times: np.ndarray, start: float, end: float, pieces: int, degree: int):
    """Piece index (N,) and the degree + 1 basis weights (N, d + 1) of each time."""
    x = (np.clip(times, start, end) - start) / (end - start) * pieces
    piece = np.clip(np.floor(x).astype(np.int64), 0, pieces - 1)
    u = np.clip(x - piece, 0.0, 1.0)
    return piece, basis_weights(degree, u)


SINGULAR_RIDGE = 1e-10
"""Relative ridge on singular normal equations of a segment's fit (:func:`_fit_segment`)."""


def _fit_segment(times, values, start, end, pieces, degree) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (pieces + degree, C) and the fit's max error per channel (C,).

    Least squares by the normal equations, which are banded (each sample touches d + 1
    coefficients), with a banded Cholesky factorization (LAPACK ``dpbsv``): O(M d²), not a
    dense SVD. Each right-hand side is summed over all channels in one ``bincount`` (bins
    coefficient × channel), in the samples' order. A basis function without samples (too
    many pieces for the samples) makes the equations singular; then a ridge of
    :data:`SINGULAR_RIDGE` times the largest diagonal entry makes them definite, which leaves
    the coefficients without samples at zero and the others at their least-squares values to
    that relative size (the minimum-norm solution, reached without a dense solve: that took
    0.5 s on a 17 s plan's reference, the most of a replan's encoding).
    """
    piece, weights = _basis(times, start, end, pieces, degree)
    size = pieces + degree
    channels = values.shape[1]
    bands = np.zeros((degree + 1, size))
    rhs = np.zeros(size * channels)
    lanes = np.arange(channels)
    for a in range(degree + 1):  # all channels in one bincount: bin (coefficient, channel)
        bins = ((piece + a) * channels)[:, None] + lanes
        rhs += np.bincount(bins.ravel(), (weights[:, a : a + 1] * values).ravel(), size * channels)
        for b in range(a, degree + 1):  # upper form: bands[d − (b − a), column]
            column = np.bincount(piece + b, weights[:, a] * weights[:, b], minlength=size)
            bands[degree - (b - a)] += column
    rhs = rhs.reshape(size, channels)
    _, coefficients, info = lapack.dpbsv(bands, rhs)
    if info != 0:
        bands[degree] += SINGULAR_RIDGE * bands[degree].max()
        _, coefficients, info = lapack.dpbsv(bands, rhs)
    if info != 0 or not np.all(np.isfinite(coefficients)):
        raise InputError("spline fit: the normal equations have no finite solution")
    fitted = sum(weights[:, a : a + 1] * coefficients[piece + a] for a in range(degree + 1))
    return coefficients, np.abs(fitted - values).max(axis=0)


def _smallest_pieces(times, values, start, end, degree, tolerance, limit) -> int:
    """The smallest piece count whose fit meets ``tolerance`` on every channel, or ``limit``."""

    def meets(pieces: int) -> bool:
        return bool(np.all(_fit_segment(times, values, start, end, pieces, degree)[1] <= tolerance))

    if values.shape[1] == 0 or meets(1):
        return 1
    low, high = 1, 2
    while high < limit and not meets(high):
        low, high = high, min(2 * high, limit)
    if high >= limit and not meets(limit):
        return limit
    while high - low > 1:  # meets(high) holds, meets(low) does not
        middle = (low + high) // 2
        if meets(middle):
            high = middle
        else:
            low = middle
    return high


class _PieceCounts:
    """:func:`_smallest_pieces` of the segments of one :func:`fit_spline` call, each once.

    The knot placement searches every segment it considers; the final fit searches those it
    kept again, with the same targets: those are looked up (the samples of a segment are a
    contiguous run, so its first and last index, span, limit and targets name it).
    """

    def __init__(self, t: np.ndarray, v: np.ndarray, varying: np.ndarray, degree: int) -> None:
        self.t, self.values, self.varying, self.degree = t, v[:, varying], varying, degree
        self._found: dict[tuple, int] = {}

    def __call__(self, index, start: float, end: float, targets, limit: int) -> int:
        key = (int(index[0]), int(index[-1]), float(start), float(end), limit, targets.tobytes())
        if key not in self._found:
            self._found[key] = _smallest_pieces(
                self.t[index],
                self.values[index],
                start,
                end,
                self.degree,
                targets[self.varying],
                limit,
            )
        return self._found[key]


def _quantize(
    coefficients: np.ndarray, limit: int = CODE_LIMIT
) -> tuple[np.float32, np.float32, np.ndarray]:
    """Per-channel quantization of one channel's coefficients (M,) to codes in ±``limit``."""
    top, bottom = float(coefficients.max()), float(coefficients.min())
    offset = np.float32((top + bottom) / 2)
    scale = np.float32((top - bottom) / 2 / limit)
    if not scale > 0:
        return offset, np.float32(0), np.zeros(coefficients.size, dtype=np.int16)
    codes = np.rint((coefficients - float(offset)) / float(scale))
    return offset, scale, np.clip(codes, -limit, limit).astype(np.int16)


SPLIT_DEPTH = 5
"""Most halvings of one segment by the knot placement (up to 32 sub-segments)."""
SPLIT_MIN_PIECES = 4
"""A segment fitted with fewer pieces than this is not split."""
_BREAK_COST = 10
"""Bytes a break costs (its f64 time and u16 piece count)."""


def _split_time(times: np.ndarray) -> float | None:
    """A sample time near the middle of ``times`` that is not repeated, or None."""
    middle = times.size // 2
    for index in sorted(range(1, times.size - 1), key=lambda i: abs(i - middle)):
        if times[index] != times[index - 1] and times[index] != times[index + 1]:
            return float(times[index])
    return None


def _placed_breaks(t, b, degree, targets, counts: _PieceCounts, cap) -> np.ndarray:
    """``b`` with breaks added where halving a segment saves bytes (module docstring)."""
    if not np.any(counts.varying):
        return b
    channels = int(np.count_nonzero(counts.varying))

    def pieces(index: np.ndarray, start: float, end: float) -> int:
        return counts(index, start, end, targets, max(1, min(cap, index.size - degree)))

    def place(index: np.ndarray, start: float, end: float, count: int, depth: int):
        """(bytes, interior breaks) of the cheapest halving of this segment, ``depth`` deep."""
        whole = 2 * channels * (count + degree)
        split = _split_time(t[index]) if count >= SPLIT_MIN_PIECES and depth else None
        if split is None:
            return whole, []
        left = index[t[index] <= split]
        right = index[t[index] >= split]
        if left.size < degree + 2 or right.size < degree + 2:
            return whole, []
        cost_left, left_breaks = place(left, start, split, pieces(left, start, split), depth - 1)
        cost_right, right_breaks = place(right, split, end, pieces(right, split, end), depth - 1)
        halves = cost_left + cost_right + _BREAK_COST
        if halves >= whole:
            return whole, []
        return halves, [*left_breaks, split, *right_breaks]

    placed = [float(b[0])]
    for s, index in enumerate(segment_samples(t, b)):
        if index.size > 2 * (degree + 2):
            count = pieces(index, b[s], b[s + 1])
            placed += place(index, float(b[s]), float(b[s + 1]), count, SPLIT_DEPTH)[1]
        placed.append(float(b[s + 1]))
    return np.asarray(placed)


def fit_spline(
    times,
    values,
    breaks: Sequence[float],
    tolerance,
    degree: int = 3,
    max_pieces: int | None = None,
    place_knots: bool = True,
) -> Spline:
    """Fit sampled channels with the smallest quantized spline that meets ``tolerance``.

    Parameters
    ----------
    times
        Sample times (N,) [s, plan time], non-decreasing; a time repeats only at a break.
    values
        Samples (N, C) [channel units].
    breaks
        Segment boundaries (S + 1,) [s], strictly increasing, covering every sample; the
        spline spans exactly [breaks[0], breaks[-1]].
    tolerance
        Allowed max absolute fit error, a scalar or per channel (C,) [channel units], > 0.
        The piece count per segment is the smallest whose quantized fit meets it at the
        samples, capped at ``max_pieces`` or at the segment's sample count minus the degree
        (where the fit may fall short).
    degree
        1 (linear between knots) or 3 (uniform cubic B-spline).
    max_pieces
        Optional cap on the pieces of each segment.
    place_knots
        Split segments where that saves bytes (module docstring); the spline's breaks are
        then a superset of ``breaks``.

    Returns
    -------
    The quantized spline; measure it with :func:`compression_error`.
    """
    t, v, b = _check_samples(times, values, breaks)
    if degree not in DEGREES:
        raise InputError(f"degree: expected one of {DEGREES}, got {degree!r}")
    tol = np.broadcast_to(np.asarray(tolerance, dtype=np.float64), (v.shape[1],))
    if not np.all(np.isfinite(tol) & (tol > 0)):
        raise InputError("tolerance: must be finite and > 0")
    if max_pieces is not None and not 1 <= max_pieces <= MAX_PIECES:
        raise InputError(f"max_pieces: expected 1 … {MAX_PIECES}, got {max_pieces}")
    cap = MAX_PIECES if max_pieces is None else max_pieces
    constant = np.ptp(v, axis=0) <= tol
    counts = _PieceCounts(t, v, ~constant, degree)
    if place_knots:
        b = _placed_breaks(t, b, degree, _MARGINS[0] * tol, counts, cap)
    spline = None
    for margin in _MARGINS:  # leave room for the quantization error, tighten if it was not
        spline = _fit_quantized(t, v, b, degree, margin * tol, counts, cap, tol)
        if np.all(compression_error(spline, t, v).per_channel <= tol):
            break
    return spline


_MARGINS = (0.95, 0.8, 0.5, 0.2)


def _fit_quantized(t, v, b, degree, targets, counts: _PieceCounts, cap, tolerance) -> Spline:
    """Fit every segment to ``targets`` (C,) on the non-constant channels, then quantize.

    Each channel gets int8 codes if that keeps it within ``tolerance`` (C,), else int16.
    """
    constant = ~counts.varying
    pieces, blocks = [], []
    for s, index in enumerate(segment_samples(t, b)):
        limit = max(1, min(cap, index.size - degree))
        count = 1
        if index.size:
            count = counts(index, b[s], b[s + 1], targets, limit)
        pieces.append(count)
        if index.size:
            blocks.append(_fit_segment(t[index], v[index], b[s], b[s + 1], count, degree)[0])
        else:  # a segment without samples holds the nearest sample's values
            nearest = v[min(np.searchsorted(t, b[s]), t.size - 1)]
            blocks.append(np.tile(nearest, (count + degree, 1)))
    coefficients = np.vstack(blocks).T  # (C, M)
    midpoints = (v.max(axis=0) + v.min(axis=0)) / 2
    channels = v.shape[1]
    offsets = np.empty(channels, dtype=np.float32)
    scales = np.empty(channels, dtype=np.float32)
    codes = np.zeros(coefficients.shape, dtype=np.int16)
    counts = np.asarray(pieces, dtype=np.int64)
    short = (offsets.copy(), scales.copy(), codes.copy())
    for c in range(channels):
        if constant[c]:
            offsets[c], scales[c] = np.float32(midpoints[c]), np.float32(0)
            short[0][c], short[1][c] = offsets[c], scales[c]
        else:
            offsets[c], scales[c], codes[c] = _quantize(coefficients[c])
            short[0][c], short[1][c], short[2][c] = _quantize(coefficients[c], SHORT_CODE_LIMIT)
    if t.size:
        error = compression_error(Spline(degree, b, counts, *short), t, v).per_channel
        fits = error <= tolerance
        offsets[fits], scales[fits], codes[fits] = short[0][fits], short[1][fits], short[2][fits]
    return Spline(degree, b, counts, offsets, scales, codes)


def compression_error(spline: Spline, times, values) -> CompressionError:
    """Error of ``spline`` against samples (N,), (N, C), with the module's sample rule.

    Parameters
    ----------
    spline
        A spline over [b_0, b_S].
    times, values
        The uncompressed samples [s], [channel units].
    """
    t, v, b = _check_samples(times, values, spline.breaks)
    if v.shape[1] != spline.channels:
        raise InputError(f"values: expected {spline.channels} channels, got {v.shape[1]}")
    per_channel = np.zeros(spline.channels)
    for s, index in enumerate(segment_samples(t, b)):
        if index.size:
            deviation = np.abs(spline.evaluate(t[index], segment=s) - v[index])
            per_channel = np.maximum(per_channel, deviation.max(axis=0))
    max_abs = float(per_channel.max())
    scale = float(np.abs(v).max())
    return CompressionError(max_abs, max_abs / scale if scale > 0 else 0.0, per_channel)


def _check_gains(times, gains) -> np.ndarray:
    k = np.asarray(gains, dtype=np.float64)
    count = np.asarray(times).shape[0] if np.ndim(times) == 1 else -1
    if k.shape != (count, INPUT_COUNT, STATE_COUNT):
        raise InputError(f"gains: expected ({count}, {INPUT_COUNT}, {STATE_COUNT}), got {k.shape}")
    return k.reshape(count, GAIN_CHANNELS)


def compress_gains(
    times, gains, breaks: Sequence[float], relative_tolerance: float = 2e-3, degree: int = 3
) -> Spline:
    """Compress a sampled gain schedule K(t) into the bundle's 64-channel gain spline.

    Parameters
    ----------
    times
        Sample times (N,) [s, plan time]; repeat the grasp time to give both one-sided gains.
    gains
        K at those times, (N, 4, 16) [input unit / state unit].
    breaks
        (0, t_grasp, …, T) [s]: a break where K jumps.
    relative_tolerance
        Allowed max |ΔK| as a fraction of max|K| over the schedule.
    degree
        1 or 3, see :func:`fit_spline`.
    """
    flat = _check_gains(times, gains)
    scale = max(float(np.abs(flat).max()), _TINY)
    return fit_spline(times, flat, breaks, relative_tolerance * scale, degree)


def gain_compression_error(spline: Spline, times, gains) -> CompressionError:
    """:func:`compression_error` of a gain spline against K samples (N, 4, 16)."""
    return compression_error(spline, times, _check_gains(times, gains))


REFERENCE_CEILINGS = (
    *(2e-4,) * 3,  # x, y, z [m]
    *(2e-3,) * 3,  # velocities [m/s]
    *(1e-3,) * 3,  # roll, pitch, yaw [rad]
    *(np.inf,) * 3,  # body rates: the relative tolerance
    *(5e-4,) * 2,  # hook angles α, β [rad]: 0.3 mm at the end of a 0.6 m rod
    *(np.inf,) * 2,  # their rates
    *(np.inf,) * 4,  # thrust and torques
)
"""Largest reference error per channel by default [channel unit]: 0.2 mm of drone position
and 0.5 mrad of hook angle keep the planned hook point within about half a millimetre."""


def compress_reference(
    times,
    states,
    inputs,
    breaks: Sequence[float],
    relative_tolerance: float = 1e-3,
    floors: Sequence[float] | None = None,
    ceilings: Sequence[float] | None = REFERENCE_CEILINGS,
) -> Spline:
    """Compress a sampled reference ξ*(t), u*(t) into the bundle's 20-channel cubic spline.

    Parameters
    ----------
    times
        Sample times (N,) [s, plan time].
    states, inputs
        ξ* (N, 16) and u* (N, 4) [SI units]; angles unwrapped (continuous through ±π), as
        a spline cannot follow a wrap; the controller wraps the yaw error (lab §10.2).
    breaks
        (0, …, T) [s].
    relative_tolerance
        Allowed max error of each channel as a fraction of that channel's max |sample|.
    floors
        Smallest absolute tolerance per channel (20,) [channel unit], for channels that stay
        near zero; default 1e-6 of each unit.
    ceilings
        Largest absolute tolerance per channel (20,) [channel unit], above ``floors``;
        default :data:`REFERENCE_CEILINGS` (what puts the hook where the plan does, to a
        fraction of a millimetre, whatever the relative tolerance); None: no ceiling.
    """
    xi = np.asarray(states, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    if xi.ndim != 2 or xi.shape[1] != STATE_COUNT or u.shape != (xi.shape[0], INPUT_COUNT):
        raise InputError(
            f"states, inputs: expected (N, {STATE_COUNT}) and (N, {INPUT_COUNT}), "
            f"got {xi.shape} and {u.shape}"
        )
    values = np.hstack([xi, u])
    floor = np.full(values.shape[1], 1e-6) if floors is None else np.asarray(floors, float)
    if floor.shape != (values.shape[1],) or not np.all(floor > 0):
        raise InputError(f"floors: expected ({values.shape[1]},) positive values")
    tolerance = np.maximum(relative_tolerance * np.abs(values).max(axis=0), floor)
    if ceilings is not None:
        ceiling = np.asarray(ceilings, dtype=np.float64)
        if ceiling.shape != (values.shape[1],) or not np.all(ceiling > 0):
            raise InputError(f"ceilings: expected ({values.shape[1]},) positive values")
        tolerance = np.maximum(np.minimum(tolerance, ceiling), floor)
    return fit_spline(times, values, breaks, tolerance, degree=3)
