"""Quantized uniform B-splines: the one curve type of the mission bundle.

A :class:`Spline` holds C channels of a piecewise polynomial of plan time t [s] (seconds since
the bundle's start). Its S segments lie between strictly increasing breaks b_0 < … < b_S; the
curve may jump at a break (the grasp), and is a uniform B-spline of degree d ∈ {1, 3} with
n_s pieces inside segment s. Coefficients are stored per channel as int16 codes with a
float32 offset and scale, c = offset + scale · code, so what is evaluated is exactly what is
on the wire.

Evaluation rule (the same function serves the station, the fake firmware and the tests):

1. clamp t to [b_0, b_S] (hold the end values; never extrapolate, never index past the end);
2. segment s = the largest s with b_s ≤ t, capped at S − 1: right-continuous, so at an
   interior break the later segment applies and t = b_S uses the last one;
3. x = (t − b_s) / (b_{s+1} − b_s) · n_s, piece i = min(⌊x⌋, n_s − 1), u = x − i ∈ [0, 1];
4. value = Σ_{j=0..d} w_j(u) · c[o_s + i + j] with o_s = Σ_{r<s} (n_r + d) and
   d = 1: w = (1 − u, u), linear interpolation between the knot values;
   d = 3: w = ((1 − u)³, 3u³ − 6u² + 4, −3u³ + 3u² + 3u + 1, u³) / 6 (uniform cubic B-spline).

The knots of segment s are τ_k = b_s + k · (b_{s+1} − b_s) / n_s, k = 0 … n_s: one grid
definition, computed from the breaks and piece counts on both sides (lab §16, pitfall 3).
Segment s owns n_s + d coefficients per channel.

Byte layout of a spline block (little-endian, no padding)::

    offset      size        type     field
    0           1           u8       degree d (1 or 3)
    1           1           u8       channel count C (1 … 255)
    2           2           u16      segment count S (1 … 65535)
    4           8 (S + 1)   f64[]    breaks b_0 … b_S [s, plan time], strictly increasing
    …           2 S         u16[]    pieces n_0 … n_{S−1} (each ≥ 1)
    then for each channel c = 0 … C − 1:
                4           f32      offset of channel c
                4           f32      scale of channel c (≥ 0; 0 marks a constant channel)
                1           u8       code width w: 1 (int8) or 2 (int16); omitted when the
                                     scale is 0
                w M         i8/i16[] codes, M = Σ (n_s + d); omitted when the scale is 0

The encoder writes a channel's codes as int8 when they all lie in −128 … 127 (the quantizer
of :mod:`.gains` aims at that range first), else as int16; in memory codes are always int16.

Limits: M ≤ 65535 and C · M ≤ 2²² (:data:`MAX_WIDTH`, :data:`MAX_CODES`).
"""

import bisect
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from drivers.errors import InputError, ProtocolError

DEGREES = (1, 3)
"""Supported B-spline degrees."""
MAX_CHANNELS = 255
MAX_SEGMENTS = 65535
MAX_PIECES = 65535
MAX_WIDTH = 65535
"""Most coefficients per channel, M = Σ (n_s + d)."""
MAX_CODES = 1 << 22
"""Most coefficients over all channels, C · M (bounds a decoder's memory to tens of MB)."""
CODE_LIMIT = 32767
"""Largest code magnitude the quantizer produces (int16 −32768 is allowed but unused)."""
SHORT_CODE_LIMIT = 127
"""Largest code magnitude of a channel the quantizer sends as int8."""
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_BLOCK_HEAD = struct.Struct("<BBH")
_CHANNEL_HEAD = struct.Struct("<ff")
_CODE_WIDTH = struct.Struct("<B")


class Reader:
    """A cursor over bytes that raises :class:`ProtocolError` instead of reading past the end.

    Parameters
    ----------
    data
        The bytes to read.
    what
        Name of the thing being decoded, used in error messages.
    """

    def __init__(self, data: bytes, what: str) -> None:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ProtocolError(f"{what}: expected bytes, got {type(data).__name__}")
        self._data = bytes(data)
        self._position = 0
        self._what = what

    @property
    def position(self) -> int:
        """Offset of the next unread byte."""
        return self._position

    @property
    def remaining(self) -> int:
        """Number of bytes not yet read."""
        return len(self._data) - self._position

    def take(self, count: int) -> bytes:
        """The next ``count`` bytes, or :class:`ProtocolError` if fewer are left."""
        if count < 0 or count > self.remaining:
            raise ProtocolError(
                f"{self._what}: truncated: needs {count} bytes at offset {self._position}, "
                f"{self.remaining} left"
            )
        start = self._position
        self._position += count
        return self._data[start : self._position]

    def unpack(self, layout: struct.Struct) -> tuple:
        """The next fields of a fixed ``struct`` layout."""
        return layout.unpack(self.take(layout.size))

    def array(self, dtype: str, count: int) -> np.ndarray:
        """The next ``count`` items of a little-endian numpy ``dtype`` such as ``"<f8"``."""
        item = np.dtype(dtype)
        return np.frombuffer(self.take(count * item.itemsize), dtype=item).copy()

    def expect_end(self) -> None:
        """Raise :class:`ProtocolError` if bytes are left over."""
        if self.remaining:
            raise ProtocolError(f"{self._what}: {self.remaining} trailing bytes")


def _as_array(name: str, value, dtype, ndim: int) -> np.ndarray:
    try:
        array = np.array(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as error:
        raise ProtocolError(f"{name}: not convertible to {np.dtype(dtype).name}: {error}") from None
    if array.ndim != ndim:
        raise ProtocolError(f"{name}: expected {ndim}-D, got shape {array.shape}")
    return array


def _as_integers(name: str, value, low: int, high: int, ndim: int) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype == bool or not np.issubdtype(array.dtype, np.integer):
        raise ProtocolError(f"{name}: expected integers, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ProtocolError(f"{name}: expected {ndim}-D, got shape {array.shape}")
    if array.size and (array.min() < low or array.max() > high):
        raise ProtocolError(f"{name}: values must lie in [{low}, {high}]")
    return array.astype(np.int64)


def _check_width(width: int, channels: int) -> None:
    if width > MAX_WIDTH or width * channels > MAX_CODES:
        raise ProtocolError(
            f"spline: {channels} channels of {width} coefficients exceed the limits "
            f"{MAX_WIDTH} per channel and {MAX_CODES} in all"
        )


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def basis_weights(degree: int, u: np.ndarray) -> np.ndarray:
    """Weights w_j(u) of the d + 1 coefficients that shape one piece (module docstring, step 4).

    Parameters
    ----------
    degree
        1 or 3.
    u
        Local coordinates in [0, 1], any shape.

    Returns
    -------
    Array of shape ``u.shape + (degree + 1,)``; each row sums to 1.
    """
    if degree == 1:
        return np.stack([1.0 - u, u], axis=-1)
    u2 = u * u
    u3 = u2 * u
    one_minus = 1.0 - u
    return (
        np.stack(
            [
                one_minus * one_minus * one_minus,
                3.0 * u3 - 6.0 * u2 + 4.0,
                -3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0,
                u3,
            ],
            axis=-1,
        )
        / 6.0
    )


@dataclass(frozen=True, eq=False)
class Spline:
    """C channels of a quantized piecewise uniform B-spline of plan time (module docstring).

    Arrays are converted, validated and made read-only on construction; any violation of the
    format's rules raises :class:`ProtocolError`. Two splines are equal when every field is.
    """

    degree: int
    """B-spline degree d: 1 (linear between knot values) or 3 (uniform cubic B-spline)."""
    breaks: np.ndarray
    """Segment boundaries b_0 … b_S, shape (S + 1,) [s, plan time], strictly increasing."""
    pieces: np.ndarray
    """Pieces n_s per segment, shape (S,), each in 1 … 65535."""
    offsets: np.ndarray
    """Per-channel offset of the coefficients, shape (C,), float32 [channel unit]."""
    scales: np.ndarray
    """Per-channel scale of the codes, shape (C,), float32 ≥ 0 [channel unit]; 0 = constant."""
    codes: np.ndarray
    """int16 codes, shape (C, M) with M = Σ (n_s + d); a constant channel's row is zero."""
    _coefficients: np.ndarray = field(init=False, repr=False)
    _segment_starts: np.ndarray = field(init=False, repr=False)
    _break_list: list[float] = field(init=False, repr=False)
    _piece_list: list[int] = field(init=False, repr=False)
    _start_list: list[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if type(self.degree) is not int or self.degree not in DEGREES:
            raise ProtocolError(f"degree: expected one of {DEGREES}, got {self.degree!r}")
        breaks = _as_array("breaks", self.breaks, np.float64, 1) + 0.0
        if not 2 <= breaks.size <= MAX_SEGMENTS + 1:
            raise ProtocolError(f"breaks: expected 2 … {MAX_SEGMENTS + 1}, got {breaks.size}")
        if not np.all(np.isfinite(breaks)):
            raise ProtocolError("breaks: not finite")
        if not np.all(np.diff(breaks) > 0):
            raise ProtocolError(f"breaks: not strictly increasing: {breaks.tolist()}")
        pieces = _as_integers("pieces", self.pieces, 1, MAX_PIECES, 1)
        if pieces.size != breaks.size - 1:
            raise ProtocolError(
                f"pieces: expected {breaks.size - 1} (one per segment), got {pieces.size}"
            )
        offsets = _as_array("offsets", self.offsets, np.float32, 1) + np.float32(0)
        scales = _as_array("scales", self.scales, np.float32, 1) + np.float32(0)
        if not 1 <= offsets.size <= MAX_CHANNELS:
            raise ProtocolError(
                f"offsets: expected 1 … {MAX_CHANNELS} channels, got {offsets.size}"
            )
        if scales.shape != offsets.shape:
            raise ProtocolError(f"scales: expected {offsets.shape}, got {scales.shape}")
        if not (np.all(np.isfinite(offsets)) and np.all(np.isfinite(scales))):
            raise ProtocolError("offsets or scales: not finite")
        if np.any(np.signbit(scales)):
            raise ProtocolError("scales: must be ≥ 0")
        width = int(pieces.sum()) + self.degree * pieces.size
        _check_width(width, offsets.size)
        codes = _as_integers("codes", self.codes, -CODE_LIMIT - 1, CODE_LIMIT, 2)
        if codes.shape != (offsets.size, width):
            raise ProtocolError(f"codes: expected shape {(offsets.size, width)}, got {codes.shape}")
        constant = scales == 0
        if np.any(codes[constant] != 0):
            raise ProtocolError("codes: a channel with scale 0 must have all-zero codes")
        coefficients = offsets.astype(np.float64)[:, None] + scales.astype(np.float64)[
            :, None
        ] * codes.astype(np.float64)
        if not np.all(np.abs(coefficients) <= _FLOAT32_MAX):
            raise ProtocolError("coefficients: offset + scale·code overflows float32")
        starts = np.concatenate([[0], np.cumsum(pieces + self.degree)[:-1]])
        object.__setattr__(self, "breaks", _frozen(breaks))
        object.__setattr__(self, "pieces", _frozen(pieces))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "scales", _frozen(scales))
        object.__setattr__(self, "codes", _frozen(codes.astype(np.int16)))
        object.__setattr__(self, "_coefficients", _frozen(coefficients))
        object.__setattr__(self, "_segment_starts", _frozen(starts))
        object.__setattr__(self, "_break_list", breaks.tolist())
        object.__setattr__(self, "_piece_list", pieces.tolist())
        object.__setattr__(self, "_start_list", starts.tolist())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Spline):
            return NotImplemented
        return self.degree == other.degree and all(
            a.shape == b.shape and np.array_equal(a, b)
            for a, b in (
                (self.breaks, other.breaks),
                (self.pieces, other.pieces),
                (self.offsets, other.offsets),
                (self.scales, other.scales),
                (self.codes, other.codes),
            )
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def channels(self) -> int:
        """Number of channels C."""
        return int(self.offsets.size)

    @property
    def segments(self) -> int:
        """Number of segments S."""
        return int(self.pieces.size)

    @property
    def span(self) -> tuple[float, float]:
        """(b_0, b_S) [s, plan time]."""
        return float(self.breaks[0]), float(self.breaks[-1])

    def coefficients(self) -> np.ndarray:
        """Decoded coefficients offset + scale·code, shape (C, M), read-only float64."""
        return self._coefficients

    def segment_of(self, times) -> np.ndarray:
        """Segment index of each time under the evaluation rule (right-continuous, clamped)."""
        t = np.clip(np.asarray(times, dtype=np.float64), self.breaks[0], self.breaks[-1])
        index = np.searchsorted(self.breaks, t, side="right") - 1
        return np.clip(index, 0, self.segments - 1)

    def evaluate(self, times, segment: int | None = None) -> np.ndarray:
        """The channels at plan times ``times`` [s] by the evaluation rule of the module.

        Parameters
        ----------
        times
            A scalar or a 1-D array of plan times [s]; non-finite times raise
            :class:`~drivers.errors.InputError`.
        segment
            If given, evaluate this segment's polynomial for every time (clamped to the
            segment); used for left limits at a break. By default the rule picks the segment.

        Returns
        -------
        Shape (C,) for a scalar time, (T, C) for T times [channel units].
        """
        if segment is not None and not 0 <= segment < self.segments:
            raise InputError(f"segment: expected 0 … {self.segments - 1}, got {segment}")
        t = np.asarray(times, dtype=np.float64)
        if t.ndim == 0:
            if not math.isfinite(t):
                raise InputError("times: not finite")
            return self._evaluate_scalar(float(t), segment)
        t = np.atleast_1d(t)
        if t.ndim != 1:
            raise InputError(f"times: expected a scalar or 1-D array, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise InputError("times: not finite")
        seg = self.segment_of(t) if segment is None else np.full(t.shape, segment, np.int64)
        lower = self.breaks[seg]
        upper = self.breaks[seg + 1]
        n = self.pieces[seg]
        x = (np.clip(t, lower, upper) - lower) / (upper - lower) * n
        piece = np.clip(np.floor(x).astype(np.int64), 0, n - 1)
        u = np.clip(x - piece, 0.0, 1.0)
        weights = basis_weights(self.degree, u)
        first = self._segment_starts[seg] + piece
        columns = first[:, None] + np.arange(self.degree + 1)[None, :]
        return np.einsum("tj,ctj->tc", weights, self._coefficients[:, columns])

    def _evaluate_scalar(self, t: float, segment: int | None) -> np.ndarray:
        """The rule of :meth:`evaluate` for one time, in scalar arithmetic (the 500 Hz path)."""
        breaks = self._break_list
        if segment is None:
            t = min(max(t, breaks[0]), breaks[-1])
            segment = max(0, min(bisect.bisect_right(breaks, t) - 1, len(breaks) - 2))
        lower, upper = breaks[segment], breaks[segment + 1]
        n = self._piece_list[segment]
        x = (min(max(t, lower), upper) - lower) / (upper - lower) * n
        piece = min(max(math.floor(x), 0), n - 1)
        weights = basis_weights(self.degree, np.array([min(max(x - piece, 0.0), 1.0)]))[0]
        first = self._start_list[segment] + piece
        return self._coefficients[:, first : first + self.degree + 1] @ weights

    def knots(self, segment: int) -> np.ndarray:
        """Knot times τ_k of ``segment`` [s], shape (n_s + 1,) (module docstring)."""
        if not 0 <= segment < self.segments:
            raise InputError(f"segment: expected 0 … {self.segments - 1}, got {segment}")
        return segment_knots(self.breaks[segment], self.breaks[segment + 1], self.pieces[segment])


def segment_knots(start: float, end: float, pieces: int) -> np.ndarray:
    """Knots τ_k = start + k · (end − start) / pieces, k = 0 … pieces [s]."""
    return start + np.arange(pieces + 1) * ((end - start) / pieces)


def _code_width(codes: np.ndarray) -> int:
    """Bytes per code of one channel's codes: 1 if they fit int8, else 2."""
    return 1 if codes.size == 0 or (codes.min() >= -128 and codes.max() <= 127) else 2


def encode_spline(spline: Spline) -> bytes:
    """The spline block's bytes (layout in the module docstring); deterministic."""
    parts = [
        _BLOCK_HEAD.pack(spline.degree, spline.channels, spline.segments),
        spline.breaks.astype("<f8").tobytes(),
        spline.pieces.astype("<u2").tobytes(),
    ]
    for channel in range(spline.channels):
        scale = spline.scales[channel]
        parts.append(_CHANNEL_HEAD.pack(spline.offsets[channel], scale))
        if scale != 0:
            codes = spline.codes[channel]
            width = _code_width(codes)
            parts.append(bytes([width]))
            parts.append(codes.astype("<i1" if width == 1 else "<i2").tobytes())
    return b"".join(parts)


def encoded_spline_size(spline: Spline) -> int:
    """Length of :func:`encode_spline`'s output [bytes], without encoding."""
    width = spline.codes.shape[1]
    codes = sum(
        1 + _code_width(spline.codes[c]) * width
        for c in range(spline.channels)
        if spline.scales[c] != 0
    )
    return 4 + 8 * (spline.segments + 1) + 2 * spline.segments + 8 * spline.channels + codes


def read_spline(reader: Reader) -> Spline:
    """Read one spline block; raises :class:`ProtocolError` on any malformed content."""
    degree, channels, segments = reader.unpack(_BLOCK_HEAD)
    if degree not in DEGREES:
        raise ProtocolError(f"spline block: unknown degree {degree}")
    if channels == 0 or segments == 0:
        raise ProtocolError("spline block: zero channels or segments")
    breaks = reader.array("<f8", segments + 1)
    pieces = reader.array("<u2", segments).astype(np.int64)
    width = int(pieces.sum()) + degree * segments
    _check_width(width, channels)
    offsets = np.empty(channels, dtype=np.float32)
    scales = np.empty(channels, dtype=np.float32)
    codes = np.zeros((channels, width), dtype=np.int16)
    for channel in range(channels):
        offsets[channel], scales[channel] = reader.unpack(_CHANNEL_HEAD)
        if math.isnan(scales[channel]) or scales[channel] != 0:
            (size,) = reader.unpack(_CODE_WIDTH)
            if size not in (1, 2):
                raise ProtocolError(f"spline block: channel {channel} code width {size}")
            codes[channel] = reader.array("<i1" if size == 1 else "<i2", width)
    return Spline(degree, breaks, pieces, offsets, scales, codes)


def decode_spline(data: bytes) -> Spline:
    """Decode a spline block that fills ``data`` exactly."""
    reader = Reader(data, "spline block")
    spline = read_spline(reader)
    reader.expect_end()
    return spline
