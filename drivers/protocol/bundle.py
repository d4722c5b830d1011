"""The mission bundle: everything the drone needs to fly one plan, as bytes.

A :class:`Bundle` carries the plan's id, the format version, the start time on the station
clock, the duration, the payload-mass switch (time and lumped load mass m_L before and
after, eq. (15f) of the paper), the reference ξ*(t), u*(t) and the gain schedule K(t) of the
LTV-LQR (paper Sec. IV), both as quantized B-splines of plan time (:mod:`.spline`, where the
evaluation rule is written down). The drone flies u = u*(t) − K(t)·(ξ − ξ*(t)) (lab §10.2).

Plan time t [s] is station time minus :attr:`Bundle.start_time`; both curves span exactly
[0, duration] and hold their end values outside it.

Channels:

- reference, 20 channels: ξ* in the drone representation (eq. 1, 16 states, in the model's
  order), then u* (4 inputs: total thrust [N], torques τx, τy, τz [N m]);
- gains, 64 channels: K (4 × 16) row-major, entry (input row r, state column c) at 16 r + c
  [input unit / state unit]; or none (G = 0): the bundle *borrows* its gains. While it flies
  the drone uses the gains of the plan flying when it switched in, at the same instants of
  the drone clock, K(t) = K_prev(t + s − s_prev) with s, s_prev the two plans' start times
  (offsets add up along a chain of borrowing plans); the station sends a replan's short head
  so, its tail with the plan's own gains right after (:mod:`groundstation.bundling`).

Byte layout (little-endian, no padding)::

    offset  size  type   field
    0       4     4s     magic b"HGMB"
    4       2     u16    format version (4)
    6       2     u16    header length (88)
    8       4     u32    total length L, including this header and the CRC [bytes]
    12      4     u32    reference block length R [bytes]
    16      4     u32    gain block length G [bytes], 0: borrowed gains
    20      4     u32    plan id
    24      8     f64    start time [s, station clock]
    32      8     f64    duration T [s], > 0
    40      8     f64    mass switch time [s, plan time], in [0, T]
    48      8     f64    load mass before the switch [kg], ≥ 0
    56      8     f64    load mass from the switch on [kg], ≥ 0
    64      24    3 f64  carried shift x, y, z [m, world], each within ±1 m
    88      R     block  reference spline (20 channels; layout in :mod:`.spline`)
    88 + R  G     block  gain spline (64 channels), absent when G = 0
    L − 4   4     u32    CRC-32 (zlib.crc32) of bytes 0 … L − 5

L = 88 + R + G + 4. Decoding checks, in order: length ≥ 92, magic, version, header length,
L equal to the length given, CRC, the header's numbers, each block filling exactly its
announced length, and the bundle's own consistency; any failure is a :class:`ProtocolError`.
"""

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from drivers.errors import InputError, ProtocolError
from drivers.protocol.spline import Reader, Spline, encode_spline, read_spline

MAGIC = b"HGMB"
FORMAT_VERSION = 4
"""The one format decoded: the carried shift in the header, per-channel int8 or int16 codes in
the spline blocks, and an empty gain block borrowing the gains flying."""
CARRIED_SHIFT_LIMIT_M = 1.0
"""Largest carried shift per axis a bundle may state [m]."""
STATE_COUNT = 16
INPUT_COUNT = 4
REFERENCE_CHANNELS = STATE_COUNT + INPUT_COUNT
GAIN_CHANNELS = INPUT_COUNT * STATE_COUNT
_HEADER = struct.Struct("<4sHHIIIIdddddddd")
_CRC = struct.Struct("<I")
HEADER_SIZE = _HEADER.size
MIN_SIZE = HEADER_SIZE + _CRC.size


def _plan_time(t) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)):
        raise InputError(f"t: expected a number of seconds, got {type(t).__name__}")
    if not math.isfinite(t):
        raise InputError(f"t: not finite: {t}")
    return float(t)


def _finite_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ProtocolError(f"{name}: expected a number, got {type(value).__name__}")
    number = float(value) + 0.0
    if not math.isfinite(number):
        raise ProtocolError(f"{name}: not finite: {number}")
    return number


@dataclass(frozen=True)
class Bundle:
    """One plan as the drone flies it (module docstring for channels and bytes).

    Fields are validated on construction; violations raise :class:`ProtocolError`.
    """

    plan_id: int
    """Plan identifier, uint32."""
    start_time: float
    """When plan time 0 is [s, station clock]."""
    duration: float
    """Length T of the plan [s]; both curves span [0, T]."""
    switch_time: float
    """When the modelled payload mass switches [s, plan time], in [0, T]."""
    load_mass_before: float
    """Lumped load mass m_L at the hook before the switch [kg] (hook alone)."""
    load_mass_after: float
    """Lumped load mass m_L from the switch on [kg] (hook plus payload)."""
    reference: Spline
    """ξ*(t) (16 states) then u*(t) (4 inputs), 20 channels of plan time."""
    gains: Spline | None
    """K(t), 4 × 16 row-major, 64 channels of plan time; None: borrowed (module docstring)."""
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The reference shift of the plan flown before this one that this plan's reference
    already includes [m, world]: a replan of a shifted plan starts where the shifted
    reference is, so at the switch the drone takes this off the shift it applies and the
    reference it flies stays continuous (:mod:`sim_bridge.firmware`)."""
    version: int = FORMAT_VERSION
    """Format version; only :data:`FORMAT_VERSION` exists."""

    @property
    def borrows_gains(self) -> bool:
        """The bundle has no gains of its own (module docstring)."""
        return self.gains is None

    def __post_init__(self) -> None:
        if type(self.plan_id) is not int or not 0 <= self.plan_id < 2**32:
            raise ProtocolError(f"plan_id: expected a uint32, got {self.plan_id!r}")
        if self.version != FORMAT_VERSION or type(self.version) is not int:
            raise ProtocolError(f"version: expected {FORMAT_VERSION}, got {self.version!r}")
        for name in (
            "start_time",
            "duration",
            "switch_time",
            "load_mass_before",
            "load_mass_after",
        ):
            object.__setattr__(self, name, _finite_float(name, getattr(self, name)))
        if not self.duration > 0:
            raise ProtocolError(f"duration: must be > 0 s, got {self.duration}")
        if (
            not isinstance(self.carried_shift, (tuple, list, np.ndarray))
            or len(self.carried_shift) != 3
        ):
            raise ProtocolError(f"carried_shift: expected 3 numbers, got {self.carried_shift!r}")
        carried = tuple(_finite_float("carried_shift", v) for v in self.carried_shift)
        if max(abs(v) for v in carried) > CARRIED_SHIFT_LIMIT_M:
            raise ProtocolError(
                f"carried_shift: must lie within ±{CARRIED_SHIFT_LIMIT_M} m, got {carried}"
            )
        object.__setattr__(self, "carried_shift", carried)
        if not 0 <= self.switch_time <= self.duration:
            raise ProtocolError(
                f"switch_time: must lie in [0, {self.duration}] s, got {self.switch_time}"
            )
        if self.load_mass_before < 0 or self.load_mass_after < 0:
            raise ProtocolError("load masses: must be ≥ 0 kg")
        for name, expected in (("reference", REFERENCE_CHANNELS), ("gains", GAIN_CHANNELS)):
            spline = getattr(self, name)
            if spline is None and name == "gains":
                continue
            if not isinstance(spline, Spline):
                raise ProtocolError(f"{name}: expected a Spline, got {type(spline).__name__}")
            if spline.channels != expected:
                raise ProtocolError(f"{name}: expected {expected} channels, got {spline.channels}")
            if spline.span != (0.0, self.duration):
                raise ProtocolError(
                    f"{name}: must span [0, {self.duration}] s, spans {list(spline.span)}"
                )


def encode_bundle(bundle: Bundle) -> bytes:
    """The bundle's bytes (layout in the module docstring); the same bundle gives the same bytes.

    Returns
    -------
    The encoded bundle, ending with its CRC-32.
    """
    reference = encode_spline(bundle.reference)
    gains = b"" if bundle.gains is None else encode_spline(bundle.gains)
    total = HEADER_SIZE + len(reference) + len(gains) + _CRC.size
    header = _HEADER.pack(
        MAGIC,
        bundle.version,
        HEADER_SIZE,
        total,
        len(reference),
        len(gains),
        bundle.plan_id,
        bundle.start_time,
        bundle.duration,
        bundle.switch_time,
        bundle.load_mass_before,
        bundle.load_mass_after,
        *bundle.carried_shift,
    )
    body = header + reference + gains
    return body + _CRC.pack(zlib.crc32(body))


def bundle_crc(data: bytes) -> int:
    """The CRC-32 stored in the last four bytes of an encoded bundle (not checked here)."""
    if len(data) < MIN_SIZE:
        raise ProtocolError(f"bundle: {len(data)} bytes is shorter than the minimum {MIN_SIZE}")
    return _CRC.unpack(data[-_CRC.size :])[0]


def decode_bundle(data: bytes) -> Bundle:
    """Decode bytes into a :class:`Bundle`; anything malformed raises :class:`ProtocolError`.

    Parameters
    ----------
    data
        Exactly one encoded bundle (no trailing bytes).
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"bundle: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < MIN_SIZE:
        raise ProtocolError(f"bundle: {len(data)} bytes is shorter than the minimum {MIN_SIZE}")
    if data[:4] != MAGIC:
        raise ProtocolError(f"bundle: wrong magic {data[:4]!r}, expected {MAGIC!r}")
    reader = Reader(data[: -_CRC.size], "bundle")
    fields = reader.unpack(_HEADER)
    _, version, header_size, total, reference_size, gain_size, plan_id = fields[:7]
    if version != FORMAT_VERSION:
        raise ProtocolError(f"bundle: unknown format version {version}")
    if header_size != HEADER_SIZE:
        raise ProtocolError(f"bundle: header length {header_size}, expected {HEADER_SIZE}")
    if total > len(data):
        raise ProtocolError(f"bundle: truncated: announces {total} bytes, got {len(data)}")
    if total < len(data):
        raise ProtocolError(f"bundle: {len(data) - total} trailing bytes after {total}")
    if zlib.crc32(data[: -_CRC.size]) != bundle_crc(data):
        raise ProtocolError("bundle: CRC mismatch")
    if HEADER_SIZE + reference_size + gain_size + _CRC.size != total:
        raise ProtocolError(
            f"bundle: block lengths {reference_size} + {gain_size} do not fill {total} bytes"
        )
    reference = _read_block(reader, reference_size, "reference block")
    gains = None if gain_size == 0 else _read_block(reader, gain_size, "gain block")
    reader.expect_end()
    start_time, duration, switch_time, mass_before, mass_after = fields[7:12]
    return Bundle(
        plan_id=plan_id,
        start_time=start_time,
        duration=duration,
        switch_time=switch_time,
        load_mass_before=mass_before,
        load_mass_after=mass_after,
        reference=reference,
        gains=gains,
        carried_shift=fields[12:15],
        version=version,
    )


def _read_block(reader: Reader, size: int, what: str) -> Spline:
    block = Reader(reader.take(size), what)
    spline = read_spline(block)
    block.expect_end()
    return spline


def reference_at(bundle: Bundle, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference state and input at plan time ``t``.

    Parameters
    ----------
    bundle
        The plan.
    t
        Plan time [s] (station time − ``bundle.start_time``); clamped to [0, duration].

    Returns
    -------
    xi
        ξ*(t), shape (16,), drone representation (eq. 1) [SI units of each state].
    u
        u*(t), shape (4,): thrust [N], torques [N m].

    Raises
    ------
    InputError
        If ``t`` is not a finite number.
    """
    values = bundle.reference.evaluate(_plan_time(t))
    return values[:STATE_COUNT], values[STATE_COUNT:]


def gains_at(bundle: Bundle, t: float) -> np.ndarray:
    """The LQR gain K(t), shape (4, 16), at plan time ``t`` [s], clamped to [0, duration].

    Interpolation follows the spline rule (:mod:`.spline`): within a segment the B-spline of
    the stored degree (degree 1 is linear interpolation between knot values, the weight
    u = x − ⌊x⌋ computed once), the piece index capped at the last piece, the later segment
    at a break (the post-grasp gains apply from the grasp on).

    Raises
    ------
    ProtocolError
        If the bundle borrows its gains (they are the drone's, of the plan flown before).
    """
    if bundle.gains is None:
        raise ProtocolError(f"plan {bundle.plan_id}: the bundle borrows the gains flying")
    return bundle.gains.evaluate(_plan_time(t)).reshape(INPUT_COUNT, STATE_COUNT)


def load_mass_at(bundle: Bundle, t: float) -> float:
    """Lumped load mass m_L [kg] at plan time ``t`` [s]: the "after" mass from the switch on."""
    if _plan_time(t) >= bundle.switch_time:
        return bundle.load_mass_after
    return bundle.load_mass_before
